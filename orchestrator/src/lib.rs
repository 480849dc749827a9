//! `orchestrator`: the study's brain and the `telestudy` binary.
//!
//! Owns (filled by later issues): the counterbalanced within-subject study protocol, the
//! SQLite store (`study.db`), crash recovery, replay, the bystander ranking sessions, and the
//! paper's statistics and plots. Today it holds the smoke run of the message catalogue.
#![forbid(unsafe_code)]

pub mod smoke;
