//! The session's live picture: what a console shows of a running session. The session node
//! publishes it (`SessionNode::show_to`, refreshed at 10 Hz, and the streams
//! as they come); the console and the demo's watcher read it; the replay screen rebuilds one
//! from a recorded run. It is a copy of what the engine and the bus say, never a record:
//! nothing in it is stored.

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, GraspPlanT, HandPoseT, WorldStateT};
use rig::monitor::Snapshot;

use crate::engine::{PlanItem, State};

/// The session as a console sees it (written by the session node, read by the console).
#[derive(Debug, Clone, Default)]
pub struct Live {
    /// Bumped on every refresh.
    pub version: u64,
    /// The session's clock, µs.
    pub now: i64,
    pub state: Option<State>,
    pub paused: bool,
    pub estop: bool,
    pub committed: u32,
    pub current: Option<PlanItem>,
    /// The running trial's start and attempts.
    pub trial: Option<(i64, u32)>,
    pub missing: Vec<String>,
    pub bus: Option<Snapshot>,
    pub hand: Option<HandPoseT>,
    pub plan: Option<GraspPlanT>,
    pub arm: Option<ArmStatusT>,
    pub world: Option<WorldStateT>,
    /// Messages the session's log counted lost so far (sequence gaps, heartbeats' counts).
    pub lost: u64,
}

impl Live {
    /// Keeps the latest of the streams the console shows.
    pub fn observe(&mut self, channel: &str, data: &[u8]) {
        match channel {
            channels::HAND_POSE => {
                self.hand = lcmtypes::decode_hand_pose(data).ok().or(self.hand.take())
            }
            channels::GRASP_PLAN => self.plan = GraspPlanT::decode(data).ok().or(self.plan.take()),
            channels::MICO_STATUS => self.arm = ArmStatusT::decode(data).ok().or(self.arm.take()),
            channels::WORLD_STATE => {
                self.world = WorldStateT::decode(data).ok().or(self.world.take())
            }
            _ => {}
        }
    }
}
