//! `orchestrator`: the fronts of a study and the `telestudy` binary. The study itself (its
//! protocol, schedule, engine, sessions, message log, simulated participants, bystander
//! sessions and the demo) is the `study` crate; here is what drives and shows it: the
//! experimenter's full-screen [`console`] (one frame loop under four screens: session,
//! ranking, demo watch, replay), the paper's [`report`] (tables, figures, each test at its
//! unit), the sample size a study needs ([`power`], by simulation through the report's own
//! tests), [`replay`] of
//! logged trials and counterfactual re-planning, the views as [`tables`], and the planner's
//! commands ([`planning`]: grasp models, `model show`, `telestudy plan`, the smoke run).
//! Every SQL statement is in the `store` crate.
#![forbid(unsafe_code)]

pub mod camera;
pub mod console;
pub mod export;
pub mod planning;
pub mod power;
pub mod replay;
pub mod report;
pub mod tables;
