//! `study`: telestudy's core, what a study is and does whatever front drives it.
//!
//! Its [`protocol`], the counterbalanced [`schedule`], the session [`engine`] (a state machine
//! behind one command API, no IO of its own), the [`session`] that runs it as a rig node
//! (lockstep, simulated processes, or live nodes) and publishes its [`live`] picture, the
//! message log (the writer, [`logger`]; what it could not hold, [`loss`]; LCM log files,
//! [`lcmlog`]), the single-orchestrator [`lock`], the simulated [`participants`], the
//! [`bystander`] ranking sessions and the [`demo`]. Every SQL statement is in the `store`
//! crate.
//!
//! Invariant: the core knows none of its fronts (the console, the report, replay, the command
//! line: the `orchestrator` crate); being a crate of its own, the compiler holds it to that.
#![forbid(unsafe_code)]

pub mod bystander;
pub mod demo;
pub mod engine;
pub mod lcmlog;
pub mod live;
pub mod lock;
pub mod logger;
pub mod loss;
pub mod participants;
pub mod protocol;
pub mod rows;
pub mod schedule;
pub mod session;
