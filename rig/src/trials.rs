//! Trials without the orchestrator: a node that publishes `TRIAL_CONTROL` start, waits for the
//! world's verdict (the cup grasped, the cup fallen, or a timeout) and publishes the end, for
//! `telestudy rig trial` (one trial) and `rig up --sim --loop-trials` (tasks and controllers in
//! turn, for soak tests).

use std::sync::{Arc, Mutex};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{TrialControlT, WorldStateT};
use serde::Serialize;

use crate::bus::{Node, Outbox};
use crate::counters::{Beat, Counters, SeqGaps};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialSpec {
    /// `TrialControlT::TASK_*`.
    pub task: i8,
    /// `TrialControlT::CONTROLLER_*`.
    pub controller: i8,
    pub gain: f64,
}

impl TrialSpec {
    /// Every task under every controller, tasks first: 9 specs.
    pub fn rotation() -> Vec<TrialSpec> {
        let mut v = Vec::new();
        for controller in [
            TrialControlT::CONTROLLER_MIMIC,
            TrialControlT::CONTROLLER_KNITRO,
            TrialControlT::CONTROLLER_INTENT,
        ] {
            for task in [
                TrialControlT::TASK_USE,
                TrialControlT::TASK_TRANSFER,
                TrialControlT::TASK_HANDOVER,
            ] {
                v.push(TrialSpec {
                    task,
                    controller,
                    gain: 1.0,
                });
            }
        }
        v
    }
}

/// The outcomes of a runner, shared with whoever watches it run.
pub type Outcomes = Arc<Mutex<Vec<TrialOutcome>>>;

/// How a trial ended, as the world reported it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialOutcome {
    pub trial: i32,
    pub task: i8,
    pub controller: i8,
    pub success: bool,
    /// "grasped", "fallen" or "timeout".
    pub end: &'static str,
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
    /// A trial with no verdict after this long ends as a timeout, µs.
    pub timeout: i64,
    /// Pause between trials, µs.
    pub pause: i64,
    session: String,
    participant: String,
    last_world: Option<WorldStateT>,
    outcomes: Outcomes,
    pub counters: Counters,
    gaps: SeqGaps,
    seq: i64,
    beat: Beat,
}

impl TrialRunner {
    /// Runs `specs` once (or in a loop when `repeat`), the first starting at `first`.
    pub fn new(specs: Vec<TrialSpec>, repeat: bool, first: i64) -> TrialRunner {
        TrialRunner {
            specs,
            repeat,
            index: 0,
            trial: 0,
            state: State::Waiting { until: first },
            timeout: 20_000_000,
            pause: 1_000_000,
            session: "rig".into(),
            participant: "sim".into(),
            last_world: None,
            outcomes: Arc::default(),
            counters: Counters::default(),
            gaps: SeqGaps::default(),
            seq: 0,
            beat: Beat::new(first, 1_000_000),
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

    fn message(&mut self, spec: &TrialSpec, phase: i8, now: i64) -> TrialControlT {
        self.seq += 1;
        TrialControlT {
            utime: now,
            seq: self.seq,
            session: self.session.clone(),
            participant: self.participant.clone(),
            block: 0,
            trial: self.trial,
            controller: spec.controller,
            task: spec.task,
            phase,
            arbitration_gain: spec.gain,
        }
    }

    fn end(&mut self, now: i64, end: &'static str, out: &mut Outbox) {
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
                success: end == "grasped",
                end,
                attempts: w.attempts,
                completion_s: (w.completion_s >= 0.0).then_some(w.completion_s),
                hand_path_m: w.hand_path_m,
                robot_path_m: w.robot_path_m,
            });
        let m = self.message(&spec, TrialControlT::PHASE_END, now);
        out.publish(channels::TRIAL_CONTROL, &m);
        self.index += 1;
        self.trial += 1;
        if self.index >= self.specs.len() && self.repeat {
            self.index = 0;
        }
        self.state = if self.index < self.specs.len() {
            State::Waiting {
                until: now + self.pause,
            }
        } else {
            State::Done
        };
    }
}

impl Node for TrialRunner {
    fn name(&self) -> &str {
        "trials"
    }

    fn channels(&self) -> Vec<&'static str> {
        vec![channels::WORLD_STATE]
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        self.counters.messages_in += 1;
        let Ok(w) = WorldStateT::decode(data) else {
            self.counters.decode_errors += 1;
            return;
        };
        self.counters.seq_gaps += self.gaps.observe(channel, w.seq);
        let State::Running { started, reset } = self.state else {
            return;
        };
        let Some(spec) = self.specs.get(self.index) else {
            return;
        };
        if w.task != spec.task {
            return;
        }
        if !reset {
            if w.object_state == WorldStateT::OBJECT_STANDING && w.attempts == 0 {
                self.state = State::Running {
                    started,
                    reset: true,
                };
            }
            return;
        }
        let verdict = match w.object_state {
            WorldStateT::OBJECT_GRASPED | WorldStateT::OBJECT_DELIVERED => Some("grasped"),
            WorldStateT::OBJECT_FALLEN => Some("fallen"),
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
            State::Running { started, .. } => started + self.timeout,
            State::Done => i64::MAX,
        };
        t.min(self.beat.next())
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        match self.state {
            State::Waiting { until } if now >= until => {
                if let Some(spec) = self.specs.get(self.index).copied() {
                    self.last_world = None;
                    let m = self.message(&spec, TrialControlT::PHASE_START, now);
                    out.publish(channels::TRIAL_CONTROL, &m);
                    self.state = State::Running {
                        started: now,
                        reset: false,
                    };
                }
            }
            State::Running { started, .. } if now >= started + self.timeout => {
                self.end(now, "timeout", out);
            }
            _ => {}
        }
        if self.beat.is_due(now) {
            let c = self.counters;
            let outcomes = self.outcomes();
            let done = outcomes.iter().filter(|o| o.success).count();
            let detail = format!("trials={} successes={done}", outcomes.len());
            let hb = self.beat.beat("trials", now, &c, detail);
            out.publish(channels::HEARTBEAT, &hb);
        }
    }

    fn published(&mut self, ok: bool) {
        self.counters.published(ok);
    }

    fn stopping(&mut self, now: i64, out: &mut Outbox) {
        let hb = self.beat.farewell("trials", now, &self.counters);
        out.publish(channels::HEARTBEAT, &hb);
    }

    fn finished(&self) -> bool {
        self.state == State::Done
    }
}
