//! The rig's nodes by what they do ([`Role`]), and the name each goes by: in its heartbeats,
//! in `rig status`, and the one the supervisor waits for.

/// A node of the rig (or a driver of it), by what it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// The MICO arm driver.
    Mico,
    /// The simulated world (the cup and its ground truth).
    World,
    /// The planner node.
    Planner,
    /// The hand tracker: the simulated operator, or the camera bridge.
    Tracker,
    /// Trials without the orchestrator (`rig trial`, `rig up --loop-trials`, lockstep runs).
    Trials,
    /// The study's session engine (`telestudy session run`, `telestudy demo`).
    Orchestrator,
}

impl Role {
    /// The node's name: in its heartbeats, in `rig status`, and the name the supervisor
    /// waits for when it starts the node.
    pub const fn name(self) -> &'static str {
        match self {
            Role::Mico => "mico",
            Role::World => "world",
            Role::Planner => "planner",
            Role::Tracker => "tracker",
            Role::Trials => "trials",
            Role::Orchestrator => "orchestrator",
        }
    }

    /// In lockstep, nodes woken at the same instant run in the order a command flows through
    /// the rig: the trial driver, the tracker, the planner, the arm, the world.
    pub(crate) fn flow_rank(self) -> u8 {
        match self {
            Role::Trials | Role::Orchestrator => 0,
            Role::Tracker => 1,
            Role::Planner => 2,
            Role::Mico => 3,
            Role::World => 4,
        }
    }
}
