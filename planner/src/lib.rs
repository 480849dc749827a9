//! `planner`: the mathematics of the paper (Bowman, Zhang, Zhang), as pure computation.
//!
//! - [`task`]: the tasks and their combinations (the index k of eq. 1 is a bitmask).
//! - [`intent`]: probabilities and the intent descriptor over task combinations (eq. 1).
//! - [`schema`]: feature schemas of the human hand and the robot hands, bounds (eq. 5), and
//!   retargeting of a tracked hand into a robot's features (the one finger map).
//! - [`demonstrations`]: demonstrated grasps and their CSV form.
//! - [`gmm`]: Gaussian mixtures fitted by EM (eq. 2–3).
//! - [`grasp_model`]: a hand's fitted model (`model.json`) and its checks; [`model_error`]:
//!   why demonstrations, a model or a planner is refused ([`ModelError`]).
//! - [`divergence`]: KL divergences between hands' models (eq. 8–9).
//! - [`arbitration`]: the arbitration weights and the per-operator [`Gain`].
//! - [`planner`](mod@planner): the [`Planner`] with the Mimic, Intent Only and KNITRO
//!   controllers; its trust-region SQP on Clarabel QPs is private (`sqp`).
//!
//! Invariant: no IO of any kind here (no LCM, no files, no clock, no randomness it was not
//! handed); the nodes and the CLI wrap it.
#![forbid(unsafe_code)]

pub mod arbitration;
pub mod demonstrations;
pub mod divergence;
pub mod gmm;
pub mod grasp_model;
pub mod intent;
pub mod model_error;
pub mod planner;
pub mod schema;
mod sqp;
pub mod task;

pub use arbitration::{Arbitration, Gain, GainError, MAX_GAIN};
pub use demonstrations::Demos;
pub use grasp_model::GraspModel;
pub use intent::{descriptor, Probability, ProbabilityError};
pub use model_error::ModelError;
pub use planner::{Controller, Plan, PlanRequest, PlanStatus, Planner, Search};
pub use schema::{Hand, HandSample, Scene, Schema};
pub use sqp::Memory;
pub use task::{Combination, Task, COMBINATIONS};

/// What the benchmarks need beyond the public API (not part of it).
#[doc(hidden)]
pub mod bench {
    pub use crate::demonstrations::synthetic_demos;
    pub use crate::sqp::BoxQp;
}
