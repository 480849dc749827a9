//! `orchestrator`: the study's brain and the `telestudy` binary.
//!
//! The study: its [`protocol`], the counterbalanced [`schedule`], the session [`engine`] (a
//! closed state machine behind one command API) and the [`session`] that runs it as a rig node
//! (lockstep, simulated processes, or live nodes) and publishes its [`live`] picture, the
//! message writer ([`logger`]) and the LCM log export and bench ([`lcmlog`]), the
//! single-orchestrator [`lock`], the simulated [`participants`], [`bystander`] sessions, the
//! [`demo`], the experimenter's full-screen [`console`] (one frame loop under four screens:
//! session, ranking, demo watch, replay), and the views as tables ([`tables`]). Around it: the
//! [`replay`] of a trial's committed run and its counterfactual re-planning, and [`planning`]
//! (the grasp models and their reports, the batch planner, the catalogue smoke run). Every SQL
//! statement is in the `store` crate. Replay, the statistics and the plots come with the report
//! issue.
#![forbid(unsafe_code)]

pub mod analysis;
pub mod bystander;
pub mod console;
pub mod demo;
pub mod engine;
pub mod lcmlog;
pub mod live;
pub mod lock;
pub mod logger;
pub mod loss;
pub mod participants;
pub mod planning;
pub mod plots;
pub mod protocol;
pub mod replay;
pub mod schedule;
pub mod session;
pub mod tables;
