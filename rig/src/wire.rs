//! The one place where the catalogue's integer codes become types and back: tasks,
//! controllers and phases of `trial_control_t` (and `grasp_plan_t`'s controller), the cup's
//! state in `world_state_t`, a node's state in `heartbeat_t`, the arm's in `arm_status_t`.
//! Everything past the decoder works with the enums; a code no enum has is a [`WireError`],
//! counted by the receiver as refused.

use lcmtypes::telestudy::{ArmStatusT, HeartbeatT, TrialControlT, WorldStateT};
use planner::{Controller, Task};

/// A code that is not one of the catalogue's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{what} code {code} is not one the message catalogue defines")]
pub struct WireError {
    pub what: &'static str,
    pub code: i8,
}

/// A value carried on the wire as one of the catalogue's `int8_t` codes.
pub trait Code: Sized + Copy {
    fn code(self) -> i8;
    fn from_code(code: i8) -> Result<Self, WireError>;
}

/// Implements [`Code`] from one table of (variant, catalogue constant) pairs, so the two
/// directions cannot disagree.
macro_rules! codes {
    ($ty:ty, $what:literal, [$(($variant:expr, $code:expr)),+ $(,)?]) => {
        impl Code for $ty {
            fn code(self) -> i8 {
                $(if self == $variant { return $code; })+
                unreachable!("every variant is in the table")
            }
            fn from_code(code: i8) -> Result<Self, WireError> {
                $(if code == $code { return Ok($variant); })+
                Err(WireError { what: $what, code })
            }
        }
    };
}

codes!(
    Task,
    "task",
    [
        (Task::Use, TrialControlT::TASK_USE),
        (Task::Transfer, TrialControlT::TASK_TRANSFER),
        (Task::Handover, TrialControlT::TASK_HANDOVER),
    ]
);

// `grasp_plan_t` repeats these codes (a test checks they agree).
codes!(
    Controller,
    "controller",
    [
        (Controller::Mimic, TrialControlT::CONTROLLER_MIMIC),
        (Controller::Intent, TrialControlT::CONTROLLER_INTENT),
        (Controller::Knitro, TrialControlT::CONTROLLER_KNITRO),
    ]
);

/// What a `trial_control_t` announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// A training trial starts (flagged, never analysed).
    Training,
    /// A trial starts.
    Start,
    /// The experimenter stood the cup up again for another attempt.
    AttemptReset,
    /// The trial is over.
    End,
    /// The trial was abandoned (it is run again).
    Abort,
}

impl Phase {
    /// A trial (training or not) begins with this phase.
    pub fn starts_trial(self) -> bool {
        matches!(self, Phase::Training | Phase::Start)
    }

    /// The trial is over with this phase.
    pub fn ends_trial(self) -> bool {
        matches!(self, Phase::End | Phase::Abort)
    }
}

codes!(
    Phase,
    "phase",
    [
        (Phase::Training, TrialControlT::PHASE_TRAINING),
        (Phase::Start, TrialControlT::PHASE_START),
        (Phase::AttemptReset, TrialControlT::PHASE_ATTEMPT_RESET),
        (Phase::End, TrialControlT::PHASE_END),
        (Phase::Abort, TrialControlT::PHASE_ABORT),
    ]
);

/// The cup, as the world reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectState {
    Standing,
    Grasped,
    Fallen,
    Delivered,
}

codes!(
    ObjectState,
    "object state",
    [
        (ObjectState::Standing, WorldStateT::OBJECT_STANDING),
        (ObjectState::Grasped, WorldStateT::OBJECT_GRASPED),
        (ObjectState::Fallen, WorldStateT::OBJECT_FALLEN),
        (ObjectState::Delivered, WorldStateT::OBJECT_DELIVERED),
    ]
);

/// A node, as its heartbeat reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeState {
    Starting,
    Running,
    /// Something was refused, undecodable or unsent since the previous heartbeat.
    Degraded,
    /// Its last word: it is leaving on purpose.
    Stopping,
}

impl NodeState {
    pub fn name(self) -> &'static str {
        match self {
            NodeState::Starting => "starting",
            NodeState::Running => "running",
            NodeState::Degraded => "DEGRADED",
            NodeState::Stopping => "stopping",
        }
    }
}

codes!(
    NodeState,
    "node state",
    [
        (NodeState::Starting, HeartbeatT::STATE_STARTING),
        (NodeState::Running, HeartbeatT::STATE_RUNNING),
        (NodeState::Degraded, HeartbeatT::STATE_DEGRADED),
        (NodeState::Stopping, HeartbeatT::STATE_STOPPING),
    ]
);

/// The arm, as its driver reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArmMode {
    Idle,
    Moving,
    Grasping,
    Holding,
    /// The e-stop is latched.
    Stopped,
    /// The watchdog halted it (see `fault`).
    Fault,
}

impl ArmMode {
    pub fn name(self) -> &'static str {
        match self {
            ArmMode::Idle => "idle",
            ArmMode::Moving => "moving",
            ArmMode::Grasping => "grasping",
            ArmMode::Holding => "holding",
            ArmMode::Stopped => "STOPPED",
            ArmMode::Fault => "FAULT",
        }
    }
}

codes!(
    ArmMode,
    "arm state",
    [
        (ArmMode::Idle, ArmStatusT::STATE_IDLE),
        (ArmMode::Moving, ArmStatusT::STATE_MOVING),
        (ArmMode::Grasping, ArmStatusT::STATE_GRASPING),
        (ArmMode::Holding, ArmStatusT::STATE_HOLDING),
        (ArmMode::Stopped, ArmStatusT::STATE_STOPPED),
        (ArmMode::Fault, ArmStatusT::STATE_FAULT),
    ]
);

/// Serialises a [`Code`] value as its catalogue code (for JSON outputs that carry codes).
pub fn serialize_code<T: Code, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_i8(v.code())
}

/// `world_state_t.task`: a task during a trial, −1 between trials.
pub fn world_task(code: i8) -> Result<Option<Task>, WireError> {
    if code == -1 {
        Ok(None)
    } else {
        Task::from_code(code).map(Some)
    }
}

/// The `world_state_t.task` code of `task` (−1 for none).
pub fn world_task_code(task: Option<Task>) -> i8 {
    task.map_or(-1, Code::code)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::telestudy::GraspPlanT;

    fn round_trips<T: Code + PartialEq + std::fmt::Debug>(all: &[T]) {
        for v in all {
            assert_eq!(T::from_code(v.code()), Ok(*v));
        }
        let codes: std::collections::HashSet<i8> = all.iter().map(|v| v.code()).collect();
        assert_eq!(codes.len(), all.len(), "codes are distinct");
        for c in i8::MIN..=i8::MAX {
            if !codes.contains(&c) {
                assert!(T::from_code(c).is_err(), "{c}");
            }
        }
    }

    #[test]
    fn every_code_round_trips_and_nothing_else_decodes() {
        round_trips(&Task::ALL);
        round_trips(&Controller::ALL);
        use Phase::*;
        round_trips(&[Training, Start, AttemptReset, End, Abort]);
        use ObjectState::*;
        round_trips(&[Standing, Grasped, Fallen, Delivered]);
        use NodeState::*;
        round_trips(&[Starting, Running, Degraded, Stopping]);
        use ArmMode::*;
        round_trips(&[Idle, Moving, Grasping, Holding, Stopped, Fault]);
        assert_eq!(world_task(-1), Ok(None));
        assert_eq!(world_task(2), Ok(Some(Task::Handover)));
        assert!(world_task(3).is_err());
        assert_eq!(world_task_code(None), -1);
    }

    #[test]
    fn grasp_plans_use_the_trial_controller_codes() {
        assert_eq!(
            [
                GraspPlanT::CONTROLLER_MIMIC,
                GraspPlanT::CONTROLLER_INTENT,
                GraspPlanT::CONTROLLER_KNITRO
            ],
            Controller::ALL.map(Code::code)
        );
    }
}
