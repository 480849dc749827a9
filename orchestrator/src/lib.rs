//! `orchestrator`: the study's brain and the `telestudy` binary.
//!
//! Owns (filled by later issues): the counterbalanced within-subject study protocol, the
//! SQLite store (`study.db`), crash recovery, replay, the bystander ranking sessions, and the
//! paper's statistics and plots. Today: the catalogue smoke run ([`smoke`]) and the grasp
//! models and batch planner behind `telestudy model` and `telestudy plan` ([`models`]).
#![forbid(unsafe_code)]

pub mod models;
pub mod smoke;
