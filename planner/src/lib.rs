//! `planner`: the mathematics of the paper (Bowman, Zhang, Zhang), as pure computation.
//!
//! Owns (filled by the planner issue): the feature schemas of the human hand and the robot
//! hands, retargeting, Gaussian-mixture grasp models fitted by EM, the KL-divergence arbitration
//! weights (eq. 8–9), and the Mimic (eq. 6), Intent Only (eq. 4) and KNITRO (eq. 7) controllers
//! under bounds (eq. 5). Today it holds the typed probability and the intent descriptor (eq. 1).
//!
//! Invariant: no IO of any kind here (no LCM, no files, no clock); the nodes and the CLI wrap it.
#![forbid(unsafe_code)]

pub mod intent;

pub use intent::{descriptor, Probability, ProbabilityError};
