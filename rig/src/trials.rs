//! Trials without the orchestrator: a node that publishes `TRIAL_CONTROL` start, waits for the
//! world's verdict (the cup grasped, the cup fallen, or a timeout) and publishes the end, for
//! `telestudy rig trial` (one trial) and `rig up --sim --loop-trials` (tasks and controllers in
//! turn, for soak tests).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{TrialControlT, WorldStateT};
use planner::{Controller, Gain, Task};
use serde::Serialize;

use crate::bus::Node;
use crate::clock::micros;
use crate::node_core::NodeCore;
use crate::outbox::Outbox;
use crate::repeat::Repeater;
use crate::role::Role;
use crate::supervisor::ChildSpec;
use crate::wire::{self, Code, ObjectState, Phase};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialSpec {
    pub task: Task,
    pub controller: Controller,
    pub gain: Gain,
}

impl TrialSpec {
    /// Every task under every controller, tasks first: 9 specs.
    pub fn rotation() -> Vec<TrialSpec> {
        let mut v = Vec::new();
        for controller in [Controller::Mimic, Controller::Knitro, Controller::Intent] {
            for task in Task::ALL {
                v.push(TrialSpec {
                    task,
                    controller,
                    gain: Gain::ONE,
                });
            }
        }
        v
    }
}

/// The child that `rig up --loop-trials` adds: trials in rotation until stopped.
pub fn loop_child() -> ChildSpec {
    ChildSpec {
        name: Role::Trials.name().to_string(),
        args: ["rig", "trial", "--loop"].map(String::from).to_vec(),
    }
}

/// The outcomes of a runner, shared with whoever watches it run.
pub type Outcomes = Arc<Mutex<Vec<TrialOutcome>>>;

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialEnd {
    /// The world reported the cup grasped (or delivered).
    Grasped,
    /// The world reported the cup fallen.
    Fallen,
    /// No verdict in time.
    Timeout,
}

/// How a trial ended, as the world reported it. In JSON the task and controller are their
/// `trial_control_t` codes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialOutcome {
    pub trial: i32,
    #[serde(serialize_with = "wire::serialize_code")]
    pub task: Task,
    #[serde(serialize_with = "wire::serialize_code")]
    pub controller: Controller,
    pub success: bool,
    pub end: TrialEnd,
    pub attempts: i32,
    pub completion_s: Option<f64>,
    pub hand_path_m: f64,
    pub robot_path_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Waiting {
        until: i64,
    },
    /// `reset`: the world has reported this trial's fresh start (cup standing, no attempt), so
    /// what it says next is about this trial, not a late report on the previous one.
    Running {
        started: i64,
        reset: bool,
    },
    Done,
}

pub struct TrialRunner {
    specs: Vec<TrialSpec>,
    repeat: bool,
    index: usize,
    trial: i32,
    state: State,
    /// A trial with no verdict after this long ends as a timeout.
    pub timeout: Duration,
    /// Pause between trials.
    pub pause: Duration,
    session: String,
    participant: String,
    last_world: Option<WorldStateT>,
    outcomes: Outcomes,
    core: NodeCore,
    seq: i64,
    /// The last TRIAL_CONTROL, said again until the next.
    repeater: Repeater,
}

impl TrialRunner {
    /// Runs `specs` once (or in a loop when `repeat`), the first starting at `first`.
    /// `announce`: how often a TRIAL_CONTROL is said again until the next ([`Repeater`];
    /// `None` in lockstep, which loses nothing).
    pub fn new(
        specs: Vec<TrialSpec>,
        repeat: bool,
        first: i64,
        announce: Option<Duration>,
    ) -> TrialRunner {
        TrialRunner {
            repeater: Repeater::new(announce),
            specs,
            repeat,
            index: 0,
            trial: 0,
            state: State::Waiting { until: first },
            timeout: Duration::from_secs(20),
            pause: Duration::from_secs(1),
            session: "rig".into(),
            participant: "sim".into(),
            last_world: None,
            outcomes: Arc::default(),
            core: NodeCore::new(Role::Trials.name(), first, Duration::from_secs(1)),
            seq: 0,
        }
    }

    pub fn outcomes(&self) -> Vec<TrialOutcome> {
        self.outcomes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// The outcomes as they come, readable while the runner is owned by an executor.
    pub fn outcomes_handle(&self) -> Outcomes {
        Arc::clone(&self.outcomes)
    }

    fn message(&mut self, spec: &TrialSpec, phase: Phase, now: i64) -> TrialControlT {
        self.seq += 1;
        TrialControlT {
            utime: now,
            seq: self.seq,
            session: self.session.clone(),
            participant: self.participant.clone(),
            block: 0,
            trial: self.trial,
            controller: spec.controller.code(),
            task: spec.task.code(),
            phase: phase.code(),
            arbitration_gain: spec.gain.get(),
        }
    }

    fn end(&mut self, now: i64, end: TrialEnd, out: &mut Outbox) {
        let Some(spec) = self.specs.get(self.index).copied() else {
            return;
        };
        let w = self.last_world.take().unwrap_or_default();
        self.outcomes
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(TrialOutcome {
                trial: self.trial,
                task: spec.task,
                controller: spec.controller,
                success: end == TrialEnd::Grasped,
                end,
                attempts: w.attempts,
                completion_s: (w.completion_s >= 0.0).then_some(w.completion_s),
                hand_path_m: w.hand_path_m,
                robot_path_m: w.robot_path_m,
            });
        let m = self.message(&spec, Phase::End, now);
        self.repeater.say(m, now, out);
        self.index += 1;
        self.trial += 1;
        if self.index >= self.specs.len() && self.repeat {
            self.index = 0;
        }
        self.state = if self.index < self.specs.len() {
            State::Waiting {
                until: now + micros(self.pause),
            }
        } else {
            State::Done
        };
    }
}

impl Node for TrialRunner {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        vec![channels::WORLD_STATE]
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        self.core.received();
        let Ok(w) = WorldStateT::decode(data) else {
            self.core.decode_error();
            return;
        };
        self.core.observe_seq(channel, w.seq, w.utime);
        let State::Running { started, reset } = self.state else {
            return;
        };
        let Some(spec) = self.specs.get(self.index) else {
            return;
        };
        if wire::world_task(w.task) != Ok(Some(spec.task)) {
            return;
        }
        let object = ObjectState::from_code(w.object_state);
        if !reset {
            if object == Ok(ObjectState::Standing) && w.attempts == 0 {
                self.state = State::Running {
                    started,
                    reset: true,
                };
            }
            return;
        }
        let verdict = match object {
            Ok(ObjectState::Grasped | ObjectState::Delivered) => Some(TrialEnd::Grasped),
            Ok(ObjectState::Fallen) => Some(TrialEnd::Fallen),
            _ => None,
        };
        self.last_world = Some(w);
        if let Some(v) = verdict {
            self.end(now, v, out);
        }
    }

    fn next_wake(&self) -> i64 {
        let t = match self.state {
            State::Waiting { until } => until,
            State::Running { started, .. } => started + micros(self.timeout),
            State::Done => i64::MAX,
        };
        t.min(self.core.next_beat())
            .min(self.repeater.next().unwrap_or(i64::MAX))
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        self.repeater.tick(now, out);
        match self.state {
            State::Waiting { until } if now >= until => {
                if let Some(spec) = self.specs.get(self.index).copied() {
                    self.last_world = None;
                    let m = self.message(&spec, Phase::Start, now);
                    self.repeater.say(m, now, out);
                    self.state = State::Running {
                        started: now,
                        reset: false,
                    };
                }
            }
            State::Running { started, .. } if now >= started + micros(self.timeout) => {
                self.end(now, TrialEnd::Timeout, out);
            }
            _ => {}
        }
        if self.core.beat_due(now) {
            let outcomes = self.outcomes();
            let done = outcomes.iter().filter(|o| o.success).count();
            let detail = format!("trials={} successes={done}", outcomes.len());
            let hb = self.core.heartbeat(now, detail);
            out.publish(channels::HEARTBEAT, &hb);
        }
    }

    fn finished(&self) -> bool {
        self.state == State::Done
    }
}
