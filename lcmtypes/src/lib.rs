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

    /// Earlier versions of a channel's type, still found in recorded studies and logs: a
    /// reader of recorded messages accepts them (see [`crate::decode_hand_pose`]).
    pub const LEGACY: [(&str, &str); 1] = [(HAND_POSE, "telestudy.hand_pose_v1_t")];
}

/// A HAND_POSE payload of either version: version 1 (recorded before `lost` existed) comes
/// back as version 2, a sample that is not tracking marked `LOST_NO_HAND` (the only reason
/// version 1 had).
pub fn decode_hand_pose(bytes: &[u8]) -> Result<telestudy::HandPoseT, lcm::DecodeError> {
    use lcm::Message;
    telestudy::HandPoseT::decode(bytes).or_else(|e| {
        telestudy::HandPoseV1T::decode(bytes)
            .map(telestudy::HandPoseT::from)
            .map_err(|_| e)
    })
}

impl From<telestudy::HandPoseV1T> for telestudy::HandPoseT {
    /// Version 1's only reason for not tracking was "no hand".
    fn from(v1: telestudy::HandPoseV1T) -> Self {
        telestudy::HandPoseT {
            lost: if v1.tracking {
                telestudy::HandPoseT::LOST_NONE
            } else {
                telestudy::HandPoseT::LOST_NO_HAND
            },
            utime: v1.utime,
            seq: v1.seq,
            tracking: v1.tracking,
            confidence: v1.confidence,
            position: v1.position,
            orientation: v1.orientation,
            fingers: v1.fingers,
        }
    }
}
