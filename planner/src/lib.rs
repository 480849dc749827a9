//! `planner`: the mathematics of the paper (Bowman, Zhang, Zhang), as pure computation.
//!
//! - [`schema`]: feature schemas of the human hand and the robot hands, bounds (eq. 5),
//!   retargeting of a tracked hand into a robot's features.
//! - [`gmm`]: Gaussian-mixture grasp models fitted by EM (eq. 2–3), KL divergences (eq. 8–9).
//! - [`intent`]: probabilities and the intent descriptor over task combinations (eq. 1).
//! - [`sqp`]: the bounded trust-region Gauss–Newton solver on Clarabel QPs.
//! - [`model`]: demonstrations, grasp models, arbitration (eq. 8–9), and the [`model::Planner`]
//!   with the Mimic, Intent Only and KNITRO controllers.
//!
//! Invariant: no IO of any kind here (no LCM, no files, no clock, no randomness it was not
//! handed); the nodes and the CLI wrap it.
#![forbid(unsafe_code)]

pub mod gmm;
pub mod intent;
pub mod model;
pub mod schema;
pub mod sqp;

pub use intent::{descriptor, Probability, ProbabilityError};
pub use model::{Controller, GraspModel, Plan, PlanRequest, PlanStatus, Planner};
pub use schema::{Hand, HandSample, Scene, Schema};
pub use sqp::Memory;
