//! `rig`: the processes of the study rig and the simulated world.
//!
//! Owns (the rig issue fills most of it): the hand tracker (simulated operator, camera bridge),
//! the planner node, the MICO driver (simulated), the supervisor, and the simulated world.
//! Today: the world's ground-truth grasp affordances ([`affordance`]), the demonstration
//! generator built on them ([`demos`]), the clock abstraction ([`clock`]) and the planner node
//! ([`planner_node`]). The planner crate never sees the ground truth: it only
//! gets demonstrations, as with a real robot.
#![forbid(unsafe_code)]

pub mod affordance;
pub mod bus;
pub mod clock;
pub mod counters;
pub mod demos;
pub mod geometry;
pub mod landmarks;
pub mod mico;
pub mod operator;
pub mod planner_node;
pub mod random;
pub mod sim;
pub mod supervisor;
pub mod trials;
pub mod world;
