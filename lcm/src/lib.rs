//! `lcm`: telestudy's binding to liblcm and the LCM wire format.
//!
//! - [`Lcm`]: one LCM instance (publish, subscribe with guards, `handle_timeout`, fd for poll).
//! - [`Message`] / [`codec`]: the wire format that the `lcmgen` generator targets.
//! - [`eventlog`]: LCM log files, compatible with `lcm-logger` / `lcm-logplayer`.
//!
//! All `unsafe` code of the workspace is in the private `ffi` module of this crate.
#![deny(unsafe_code)]

pub mod codec;
pub mod eventlog;
mod ffi;
mod lcm;
mod message;
pub mod random;

pub use crate::codec::{Codec, DecodeError, EncodeError};
pub use crate::eventlog::{Event, EventLogReader, EventLogWriter};
pub use crate::lcm::{Lcm, RawMessage, Received, StatsSnapshot, Subscription, SubscriptionStats};
pub use crate::message::Message;
pub use crate::random::{Random, SplitMix64};

use std::path::PathBuf;

/// Errors of the binding. Decode errors of received messages are not here: they reach the
/// handler as values (see [`Received`]).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("cannot create an LCM instance for {url} (for udpm: is there a multicast route? `ip route add 224.0.0.0/4 dev lo` for one machine)")]
    Create { url: String },
    #[error("{what} contains a NUL byte")]
    Nul { what: &'static str },
    #[error("publishing {len} bytes on channel {channel:?} failed")]
    Publish { channel: String, len: usize },
    #[error("subscribing to {channel:?} failed (invalid regex?)")]
    Subscribe { channel: String },
    #[error("cannot set queue capacity {capacity}")]
    QueueCapacity { capacity: usize },
    #[error("lcm_handle_timeout failed")]
    Handle,
    #[error("handle_timeout called from inside a handler of the same LCM instance")]
    Reentrant,
    #[error("cannot encode message")]
    Encode(#[from] EncodeError),
    #[error("cannot decode message")]
    Decode(#[source] DecodeError),
    #[error("event log {}: {what}", path.display())]
    EventLog { path: PathBuf, what: String },
}
