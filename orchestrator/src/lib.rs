//! `orchestrator`: the study's brain and the `telestudy` binary.
//!
//! Owns (filled by later issues): the counterbalanced within-subject study protocol, the
//! SQLite store (`study.db`), crash recovery, replay, the bystander ranking sessions, and the
//! paper's statistics and plots. Today: the catalogue smoke run ([`smoke`]), the grasp
//! models ([`models`]) and their reports ([`reports`]) behind `telestudy model`, and the
//! batch planner behind `telestudy plan` ([`batch`]).
#![forbid(unsafe_code)]

pub mod batch;
pub mod bystander;
pub mod demo;
pub mod engine;
pub mod lock;
pub mod logger;
pub mod models;
pub mod participants;
pub mod protocol;
pub mod reports;
pub mod schedule;
pub mod session;
pub mod smoke;
pub mod tables;
