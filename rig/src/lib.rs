//! `rig`: the processes of the study rig and the simulated world, as transport-free nodes.
//!
//! - The rig, described once: [`topology`] (which nodes, start order, settings); the nodes'
//!   names: [`role`].
//! - How nodes meet the transport: [`bus`] (the `Node` trait, the process and lockstep
//!   executors) and [`outbox`] (what a node publishes); what every node shares: [`node_core`]
//!   (counters, sequence gaps, heartbeats); one publisher's stream read by its numbers
//!   (missing, late, duplicated, restarted): [`seq`].
//! - The wire vocabulary: [`wire`] (catalogue codes ↔ tasks, controllers, phases, states).
//! - [`repeat`]: TRIAL_CONTROL said again until the next, so one lost datagram costs no
//!   trial.
//! - The nodes: [`planner_node`], [`mico`] (the driver over the `Driver` seam, and the arm's
//!   constants), [`world`] (judged by the ground truth in [`affordance`]), [`operator`] (the
//!   simulated participant and tracker), [`landmarks`] (the camera seam), [`trials`] (trials
//!   without the orchestrator).
//! - Around them: [`supervisor`] (a node as a process, `rig up`, `rig status`), [`monitor`]
//!   (the pure bus view), [`sim`] (the lockstep rig), [`clock`], [`demonstrator`] (the seeded
//!   demonstration generator), [`geometry`], [`random`].
//!
//! The planner crate never sees the ground truth: it only gets demonstrations, as with a real
//! robot.
#![forbid(unsafe_code)]

pub mod affordance;
pub mod bus;
pub mod calibration;
pub mod camera;
pub mod check;
pub mod clock;
pub mod demonstrator;
pub mod depth;
pub mod geometry;
pub mod kinova_arm;
pub mod landmarks;
pub mod mico;
pub mod monitor;
pub mod node_core;
pub mod operator;
pub mod outbox;
pub mod planner_node;
pub mod random;
pub mod repeat;
pub mod role;
pub mod seq;
pub mod sim;
pub mod supervisor;
pub mod synthetic_camera;
pub mod topology;
pub mod trials;
pub mod wire;
pub mod world;
