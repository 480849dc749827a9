//! `lcmtypes`: telestudy's LCM message catalogue (package `telestudy`).
//!
//! The `.lcm` files beside this crate's `Cargo.toml` are the single source of truth: the Rust
//! types below are generated from them at build time by `lcmgen`, and the same files feed
//! `lcm-gen -p` / `-j` / `-c` for Python, Java (lcm-spy) and C users. The channel names are a
//! contract: see [`channels`] and ARCHITECTURE.md.
#![forbid(unsafe_code)]

#[allow(
    clippy::all,
    clippy::pedantic,
    missing_docs,
    unused_parens,
    non_snake_case
)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/lcmtypes.rs"));
}
pub use generated::*;

/// The rig's channels. Outside tools rely on these names.
pub mod channels {
    pub const HAND_POSE: &str = "HAND_POSE";
    pub const GRASP_PLAN: &str = "GRASP_PLAN";
    pub const MICO_COMMAND: &str = "MICO_COMMAND";
    pub const MICO_STATUS: &str = "MICO_STATUS";
    pub const TRIAL_CONTROL: &str = "TRIAL_CONTROL";
    pub const ESTOP: &str = "ESTOP";
    pub const HEARTBEAT: &str = "HEARTBEAT";
    pub const WORLD_STATE: &str = "WORLD_STATE";

    /// Every channel with the LCM type it carries.
    pub const CATALOGUE: [(&str, &str); 8] = [
        (HAND_POSE, "telestudy.hand_pose_t"),
        (GRASP_PLAN, "telestudy.grasp_plan_t"),
        (MICO_COMMAND, "telestudy.arm_command_t"),
        (MICO_STATUS, "telestudy.arm_status_t"),
        (TRIAL_CONTROL, "telestudy.trial_control_t"),
        (ESTOP, "telestudy.estop_t"),
        (HEARTBEAT, "telestudy.heartbeat_t"),
        (WORLD_STATE, "telestudy.world_state_t"),
    ];
}
