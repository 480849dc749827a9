//! Kinova's USB SDK, the one kinova-ros ships (`USBCommandLayerUbuntu.so`, which itself
//! `dlopen`s `USBCommLayerUbuntu.so` by bare name), loaded at run time.
//!
//! - [`types`]: the C structs and enums of `KinovaTypes.h`, written from the published header
//!   (field order and types), their layout pinned by a test against numbers measured once with
//!   g++ on the header;
//! - [`codes`]: every error code of the SDK's headers, by number and name;
//! - [`frames`]: the one place where the study's table frame and units meet Kinova's base frame,
//!   its Euler-XYZ angles and its finger units;
//! - [`Sdk`]: the library and the functions the MICO driver calls, as safe methods returning
//!   [`SdkError`] (the call, the code and its name).
//!
//! Nothing here talks LCM or knows the study; `rig` builds its MICO driver on it.

pub mod codes;
pub mod frames;
mod sdk;
pub mod types;

pub use sdk::{search_path_holds, Sdk, SdkError, COMMAND_LAYER, COMM_LAYER};
