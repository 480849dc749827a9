//! The session engine: a closed state machine behind one command API, which the headless
//! `--auto` pilot, the line console and the terminal UI all drive.
//!
//! ```text
//!            StartTrial                world verdict / Mark*        Submit (all items)
//!   Ready ─────────────────▶ Running ─────────────────────▶ Questionnaire ─────────▶ Ready
//!     ▲   (begin_run, TRIAL_CONTROL      │ (TRIAL_CONTROL end;        (commit: run, attempts,
//!     │    start)                        │  training: commit now)      grasp, answers)
//!     └──────────── Abort (run aborted, TRIAL_CONTROL abort; the trial runs again) ◀──┘
//! ```
//!
//! A trial ends at the first success, when the cup falls (`end_on_fall`), after
//! `max_attempts` failed attempts, or after `timeout_s`; in simulation the world's
//! `WORLD_STATE` decides, live the experimenter marks it. The engine does no IO of its own but
//! through a [`Recorder`] (the store) and the [`Outbox`] it is handed: the same code runs live
//! over LCM and in lockstep on `memq://`.

use lcm::Message;
use lcmtypes::telestudy::{ArmStatusT, EstopT, GraspPlanT, HandPoseT, TrialControlT, WorldStateT};
use planner::{Controller, Gain, Task};
use rig::monitor::{BusMonitor, Verdict};
use rig::outbox::Outbox;
use rig::wire::{self, Code, ObjectState, Phase};
use store::{
    Attempt, AttemptResult, ChannelStat, Decider, EventKind, Grasp, NodeHealth, Outcome, RunCommit,
    TrialRow,
};

use lcmtypes::channels;

/// The `source` of the engine's ESTOP messages.
pub const ESTOP_SOURCE: &str = "experimenter";

/// What the engine records, and where (the store, in every real use).
pub trait Recorder {
    fn begin_run(
        &mut self,
        trial_id: i64,
        key: (Controller, Task, Gain),
        utime: i64,
    ) -> Result<i64, String>;
    fn abort_run(&mut self, run_id: i64, reason: &str, utime: i64) -> Result<(), String>;
    fn commit_run(&mut self, commit: &RunCommit) -> Result<(), String>;
    fn event(
        &mut self,
        run_id: Option<i64>,
        kind: EventKind,
        detail: &str,
        utime: i64,
    ) -> Result<(), String>;
}

/// A planned trial, as the engine runs it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanItem {
    pub trial_id: i64,
    pub ord: u32,
    pub block: u32,
    pub controller: Controller,
    pub task: Task,
    pub trial: u32,
    pub training: bool,
}

impl From<&TrialRow> for PlanItem {
    fn from(t: &TrialRow) -> Self {
        PlanItem {
            trial_id: t.id,
            ord: t.ord,
            block: t.block,
            controller: t.controller,
            task: t.task,
            trial: t.trial,
            training: t.training,
        }
    }
}

/// The protocol's rules for one session.
#[derive(Debug, Clone, PartialEq)]
pub struct Rules {
    pub session: String,
    pub participant: String,
    pub gain: Gain,
    pub end_on_fall: bool,
    pub max_attempts: u32,
    /// µs.
    pub timeout: i64,
    /// Questionnaire items and the points of their scale.
    pub items: usize,
    pub points: u8,
    /// The simulated world decides outcomes (sim and lockstep runs).
    pub world_decides: bool,
    /// Features' scales in the robot's schema (for "how closely the robot followed").
    pub scales: Vec<f64>,
}

/// What the experimenter (or a pilot) can ask for.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Start the next trial; `confirm_missing`: even without every required node.
    StartTrial {
        confirm_missing: bool,
    },
    MarkSuccess,
    MarkFell,
    /// A failed attempt; the cup stands again.
    RetryAttempt,
    AbortTrial {
        reason: String,
    },
    Submit(Vec<u8>),
    Pause,
    Resume,
    Note(String),
    EStop,
    ResetEStop,
    Quit,
}

/// Why a command was not carried out (nothing changed).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    #[error("not now: {0}")]
    NotNow(&'static str),
    #[error("required nodes missing: {0} (start the trial anyway only when you are sure)")]
    MissingNodes(String),
    #[error("answers: {0}")]
    Answers(String),
    #[error("recording failed: {0}")]
    Store(String),
}

/// What a finished trial was like for the operator: what a simulated participant answers
/// from.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Experience {
    pub success: bool,
    pub attempts: u32,
    pub duration_s: f64,
    /// Mean scaled distance between the robot's and the hand's configuration (RMS over
    /// features, in feature scales).
    pub following: f64,
    /// Frames where the robot's plan jumped by more than a feature scale while the hand did
    /// not, per second.
    pub surprises_per_s: f64,
}

/// The state the engine is in.
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    Ready,
    Running,
    Questionnaire,
    Done,
}

#[derive(Debug, Clone)]
struct Running {
    item: PlanItem,
    run_id: i64,
    started: i64,
    attempts: Vec<Attempt>,
    world_attempts: i32,
    seen_fresh_world: bool,
    completed: Option<i64>,
    last_plan: Option<GraspPlanT>,
    last_arm: Option<ArmStatusT>,
    hand_path: f64,
    robot_path: f64,
    last_hand: Option<[f64; 3]>,
    last_robot: Option<[f64; 3]>,
    follow_sum: f64,
    follow_n: u64,
    surprises: u64,
    last_robot_features: Option<Vec<f64>>,
    last_human_features: Option<Vec<f64>>,
}

#[derive(Debug, Clone)]
struct Finished {
    running: Running,
    outcome: Outcome,
    decided_by: Decider,
    ended: i64,
}

/// The session engine.
pub struct Engine<R: Recorder> {
    rules: Rules,
    plan: Vec<PlanItem>,
    next: usize,
    running: Option<Running>,
    finished: Option<Finished>,
    recorder: R,
    paused: bool,
    estop: bool,
    seq: i64,
    estop_seq: i64,
    committed: u32,
    quit: bool,
    /// The last trial's experience, for the questionnaire.
    experience: Option<Experience>,
    /// The bus during the running trial (per-channel counts, node health at its end).
    run_bus: BusMonitor,
}

fn xyz(v: &[f64]) -> Option<[f64; 3]> {
    <[f64; 3]>::try_from(v.get(..3)?).ok()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl<R: Recorder> Engine<R> {
    /// A session over `plan` (the participant's trials not committed yet, in order).
    pub fn new(rules: Rules, plan: Vec<PlanItem>, recorder: R) -> Engine<R> {
        Engine {
            rules,
            plan,
            next: 0,
            running: None,
            finished: None,
            recorder,
            paused: false,
            estop: false,
            seq: 0,
            estop_seq: 0,
            committed: 0,
            quit: false,
            experience: None,
            run_bus: BusMonitor::default(),
        }
    }

    /// Every message the session receives, at `now`: counted for the running trial, and
    /// what the engine watches (the world, plans, the arm, the hand) taken in.
    pub fn observe(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        if self.running.is_none() {
            return;
        }
        if self.run_bus.observe(channel, data, now) != Verdict::Decoded {
            return;
        }
        match channel {
            c if c == channels::WORLD_STATE => {
                if let Ok(w) = WorldStateT::decode(data) {
                    self.on_world(&w, now, out);
                }
            }
            c if c == channels::GRASP_PLAN => {
                if let Ok(p) = GraspPlanT::decode(data) {
                    self.on_plan(&p);
                }
            }
            c if c == channels::MICO_STATUS => {
                if let Ok(a) = ArmStatusT::decode(data) {
                    self.on_arm(&a);
                }
            }
            c if c == channels::HAND_POSE => {
                if let Ok(h) = HandPoseT::decode(data) {
                    self.on_hand(&h.position, h.tracking);
                }
            }
            _ => {}
        }
    }

    pub fn state(&self) -> State {
        if self.running.is_some() {
            State::Running
        } else if self.finished.is_some() {
            State::Questionnaire
        } else if self.quit || self.next >= self.plan.len() {
            State::Done
        } else {
            State::Ready
        }
    }

    pub fn paused(&self) -> bool {
        self.paused
    }

    pub fn estop_engaged(&self) -> bool {
        self.estop
    }

    /// Trials committed in this session.
    pub fn committed(&self) -> u32 {
        self.committed
    }

    /// The trial that runs next (or is running, or awaits its questionnaire).
    pub fn current(&self) -> Option<&PlanItem> {
        self.running
            .as_ref()
            .map(|r| &r.item)
            .or(self.finished.as_ref().map(|f| &f.running.item))
            .or(self.plan.get(self.next))
    }

    pub fn remaining(&self) -> usize {
        self.plan.len().saturating_sub(self.next)
    }

    /// The run in progress (messages are logged with it).
    pub fn run_id(&self) -> Option<i64> {
        self.running.as_ref().map(|r| r.run_id)
    }

    /// When the running trial started, and its attempts so far.
    pub fn progress(&self) -> Option<(i64, usize)> {
        self.running.as_ref().map(|r| (r.started, r.attempts.len()))
    }

    /// The finished trial's outcome while its questionnaire is open.
    pub fn pending(&self) -> Option<(Outcome, &Experience)> {
        Some((self.finished.as_ref()?.outcome, self.experience.as_ref()?))
    }

    pub fn recorder(&self) -> &R {
        &self.recorder
    }

    fn control(&mut self, item: &PlanItem, phase: Phase, now: i64) -> TrialControlT {
        self.seq += 1;
        TrialControlT {
            utime: now,
            seq: self.seq,
            session: self.rules.session.clone(),
            participant: self.rules.participant.clone(),
            block: item.block as i32,
            trial: item.ord as i32,
            controller: item.controller.code(),
            task: item.task.code(),
            phase: phase.code(),
            arbitration_gain: self.rules.gain.get(),
        }
    }

    fn record(&mut self, r: Result<(), String>) -> Result<(), Refused> {
        r.map_err(Refused::Store)
    }

    /// Carries out a command at `now`; what it publishes goes into `out`.
    /// `missing`: the required nodes without a recent heartbeat.
    pub fn command(
        &mut self,
        cmd: Command,
        missing: &[String],
        now: i64,
        out: &mut Outbox,
    ) -> Result<(), Refused> {
        match cmd {
            Command::StartTrial { confirm_missing } => {
                if self.state() != State::Ready {
                    return Err(Refused::NotNow(
                        "a trial starts only when the session is ready",
                    ));
                }
                if self.paused {
                    return Err(Refused::NotNow("the session is paused"));
                }
                if self.estop {
                    return Err(Refused::NotNow("the e-stop is engaged: reset it first"));
                }
                if !missing.is_empty() && !confirm_missing {
                    return Err(Refused::MissingNodes(missing.join(", ")));
                }
                let item = self.plan[self.next].clone();
                let run_id = self
                    .recorder
                    .begin_run(
                        item.trial_id,
                        (item.controller, item.task, self.rules.gain),
                        now,
                    )
                    .map_err(Refused::Store)?;
                if !missing.is_empty() {
                    let r = self.recorder.event(
                        Some(run_id),
                        EventKind::MissingStreams,
                        &format!("started without {}", missing.join(", ")),
                        now,
                    );
                    self.record(r)?;
                }
                let phase = if item.training {
                    Phase::Training
                } else {
                    Phase::Start
                };
                let m = self.control(&item, phase, now);
                out.publish(channels::TRIAL_CONTROL, &m);
                self.run_bus = BusMonitor::default();
                self.running = Some(Running {
                    item,
                    run_id,
                    started: now,
                    attempts: Vec::new(),
                    world_attempts: 0,
                    seen_fresh_world: false,
                    completed: None,
                    last_plan: None,
                    last_arm: None,
                    hand_path: 0.0,
                    robot_path: 0.0,
                    last_hand: None,
                    last_robot: None,
                    follow_sum: 0.0,
                    follow_n: 0,
                    surprises: 0,
                    last_robot_features: None,
                    last_human_features: None,
                });
                Ok(())
            }
            Command::MarkSuccess | Command::MarkFell => {
                let Some(r) = self.running.as_mut() else {
                    return Err(Refused::NotNow("no trial is running"));
                };
                let result = if cmd == Command::MarkSuccess {
                    AttemptResult::Success
                } else {
                    AttemptResult::Fell
                };
                r.attempts.push(Attempt {
                    idx: r.attempts.len() as u32 + 1,
                    utime: now,
                    result,
                });
                let run = r.run_id;
                let detail = format!("marked {:?}", result).to_lowercase();
                let e = self
                    .recorder
                    .event(Some(run), EventKind::Override, &detail, now);
                self.record(e)?;
                self.judge(Decider::Experimenter, now, out);
                Ok(())
            }
            Command::RetryAttempt => {
                let Some(r) = self.running.as_mut() else {
                    return Err(Refused::NotNow("no trial is running"));
                };
                // In simulation the world counts attempts; live the experimenter does.
                if !self.rules.world_decides {
                    r.attempts.push(Attempt {
                        idx: r.attempts.len() as u32 + 1,
                        utime: now,
                        result: AttemptResult::Slip,
                    });
                }
                let (run, item) = (r.run_id, r.item.clone());
                let e = self.recorder.event(Some(run), EventKind::Retry, "", now);
                self.record(e)?;
                let m = self.control(&item, Phase::AttemptReset, now);
                out.publish(channels::TRIAL_CONTROL, &m);
                self.judge(Decider::Experimenter, now, out);
                Ok(())
            }
            Command::AbortTrial { reason } => {
                let Some(r) = self.running.take() else {
                    return Err(Refused::NotNow("no trial is running"));
                };
                self.abort(r, &reason, now, out)
            }
            Command::Submit(answers) => {
                if self.finished.is_none() {
                    return Err(Refused::NotNow("no questionnaire is open"));
                }
                let training = self
                    .finished
                    .as_ref()
                    .is_some_and(|f| f.running.item.training);
                let items = if training { 0 } else { self.rules.items };
                if answers.len() != items {
                    return Err(Refused::Answers(format!(
                        "{} answers for {items} items: every item must be answered",
                        answers.len()
                    )));
                }
                if let Some(a) = answers
                    .iter()
                    .find(|a| !(1..=self.rules.points).contains(a))
                {
                    return Err(Refused::Answers(format!(
                        "{a} is outside the scale 1..{}",
                        self.rules.points
                    )));
                }
                let f = self.finished.take().expect("checked above");
                if let Err(e) = self.commit(&f, answers) {
                    self.finished = Some(f);
                    return Err(e);
                }
                Ok(())
            }
            Command::Pause | Command::Resume => {
                if self.running.is_some() {
                    return Err(Refused::NotNow(
                        "a running trial cannot be paused: finish or abort it",
                    ));
                }
                let pause = cmd == Command::Pause;
                if self.paused == pause {
                    return Ok(());
                }
                self.paused = pause;
                let kind = if pause {
                    EventKind::Pause
                } else {
                    EventKind::Resume
                };
                let e = self.recorder.event(None, kind, "", now);
                self.record(e)
            }
            Command::Note(text) => {
                let run = self.run_id();
                let e = self.recorder.event(run, EventKind::Note, &text, now);
                self.record(e)
            }
            Command::EStop | Command::ResetEStop => {
                let engage = cmd == Command::EStop;
                self.estop_seq += 1;
                out.publish(
                    channels::ESTOP,
                    &EstopT {
                        utime: now,
                        seq: self.estop_seq,
                        engage,
                        source: ESTOP_SOURCE.into(),
                        reason: if engage {
                            "e-stop from the console".into()
                        } else {
                            "reset from the console".into()
                        },
                    },
                );
                self.estop = engage;
                let kind = if engage {
                    EventKind::Estop
                } else {
                    EventKind::EstopReset
                };
                let run = self.run_id();
                let e = self.recorder.event(run, kind, "", now);
                self.record(e)
            }
            Command::Quit => {
                if let Some(r) = self.running.take() {
                    self.abort(r, "the experimenter quit the session", now, out)?;
                }
                // An open questionnaire is not lost: its trial was not committed, so it runs
                // again next time.
                self.finished = None;
                self.quit = true;
                let e = self.recorder.event(None, EventKind::Quit, "", now);
                self.record(e)
            }
        }
    }

    fn abort(
        &mut self,
        r: Running,
        reason: &str,
        now: i64,
        out: &mut Outbox,
    ) -> Result<(), Refused> {
        let a = self.recorder.abort_run(r.run_id, reason, now);
        self.record(a)?;
        let e = self
            .recorder
            .event(Some(r.run_id), EventKind::Abort, reason, now);
        self.record(e)?;
        let m = self.control(&r.item, Phase::Abort, now);
        out.publish(channels::TRIAL_CONTROL, &m);
        Ok(())
    }

    /// Time passes: a running trial may time out.
    pub fn tick(&mut self, now: i64, out: &mut Outbox) {
        self.judge(Decider::World, now, out);
    }

    /// When the engine next needs [`Engine::tick`].
    pub fn next_deadline(&self) -> Option<i64> {
        self.running
            .as_ref()
            .map(|r| r.started.saturating_add(self.rules.timeout))
    }

    /// The simulated world's report.
    fn on_world(&mut self, w: &WorldStateT, now: i64, out: &mut Outbox) {
        if !self.rules.world_decides {
            return;
        }
        let Some(r) = self.running.as_mut() else {
            return;
        };
        if wire::world_task(w.task) != Ok(Some(r.item.task)) {
            return;
        }
        let object = ObjectState::from_code(w.object_state);
        // A report on the previous trial may still be on its way: wait for this trial's
        // fresh start (cup standing, no attempt) before believing the world.
        if !r.seen_fresh_world {
            if object == Ok(ObjectState::Standing) && w.attempts == 0 {
                r.seen_fresh_world = true;
            }
            return;
        }
        while r.world_attempts < w.attempts {
            r.world_attempts += 1;
            let result = match object {
                Ok(ObjectState::Grasped | ObjectState::Delivered)
                    if r.world_attempts == w.attempts =>
                {
                    AttemptResult::Success
                }
                Ok(ObjectState::Fallen) if r.world_attempts == w.attempts => AttemptResult::Fell,
                _ => AttemptResult::Slip,
            };
            if result == AttemptResult::Success && w.completion_s >= 0.0 {
                r.completed = Some(now);
            }
            r.attempts.push(Attempt {
                idx: r.attempts.len() as u32 + 1,
                utime: now,
                result,
            });
        }
        self.judge(Decider::World, now, out);
    }

    fn on_plan(&mut self, p: &GraspPlanT) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        if p.status != GraspPlanT::STATUS_HOLD && p.robot_features.len() == self.rules.scales.len()
        {
            let d = &self.rules.scales;
            let rms = |a: &[f64], b: &[f64]| {
                (a.iter()
                    .zip(b)
                    .zip(d)
                    .map(|((x, y), s)| ((x - y) / s).powi(2))
                    .sum::<f64>()
                    / d.len() as f64)
                    .sqrt()
            };
            if p.human_features.len() == d.len() {
                r.follow_sum += rms(&p.robot_features, &p.human_features);
                r.follow_n += 1;
                if let (Some(lr), Some(lh)) = (&r.last_robot_features, &r.last_human_features) {
                    // The robot jumped by more than a scale while the hand moved little.
                    if rms(&p.robot_features, lr) > 1.0 && rms(&p.human_features, lh) < 0.25 {
                        r.surprises += 1;
                    }
                }
                r.last_human_features = Some(p.human_features.clone());
            }
            r.last_robot_features = Some(p.robot_features.clone());
        }
        r.last_plan = Some(p.clone());
    }

    fn on_hand(&mut self, position: &[f64], tracking: bool) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        if !tracking || r.completed.is_some() {
            return;
        }
        if let Some(p) = xyz(position).filter(|p| p.iter().all(|v| v.is_finite() && v.abs() < 10.0))
        {
            if let Some(last) = r.last_hand {
                r.hand_path += dist(p, last);
            }
            r.last_hand = Some(p);
        }
    }

    fn on_arm(&mut self, a: &ArmStatusT) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        if r.completed.is_none() {
            if let Some(p) =
                xyz(&a.position).filter(|p| p.iter().all(|v| v.is_finite() && v.abs() < 10.0))
            {
                if let Some(last) = r.last_robot {
                    r.robot_path += dist(p, last);
                }
                r.last_robot = Some(p);
            }
        }
        r.last_arm = Some(a.clone());
    }

    /// Ends the running trial if its attempts, the time or a mark say so.
    fn judge(&mut self, by: Decider, now: i64, out: &mut Outbox) {
        let Some(r) = self.running.as_ref() else {
            return;
        };
        let rules = &self.rules;
        let failed = r
            .attempts
            .iter()
            .filter(|a| a.result != AttemptResult::Success)
            .count() as u32;
        let last = r.attempts.last().map(|a| a.result);
        let outcome = if last == Some(AttemptResult::Success) {
            Some(Outcome::Success)
        } else if last == Some(AttemptResult::Fell)
            && (rules.end_on_fall || by == Decider::Experimenter)
        {
            Some(Outcome::Fell)
        } else if failed >= rules.max_attempts {
            Some(Outcome::AttemptLimit)
        } else if now.saturating_sub(r.started) >= rules.timeout {
            Some(Outcome::Timeout)
        } else {
            None
        };
        let Some(outcome) = outcome else {
            return;
        };
        let r = self.running.take().expect("checked above");
        let m = self.control(&r.item, Phase::End, now);
        out.publish(channels::TRIAL_CONTROL, &m);
        let duration_s = (now - r.started) as f64 * 1e-6;
        self.experience = Some(Experience {
            success: outcome == Outcome::Success,
            attempts: r.attempts.len() as u32,
            duration_s,
            following: if r.follow_n > 0 {
                r.follow_sum / r.follow_n as f64
            } else {
                0.0
            },
            surprises_per_s: r.surprises as f64 / duration_s.max(1e-3),
        });
        let f = Finished {
            running: r,
            outcome,
            decided_by: by,
            ended: now,
        };
        if f.running.item.training {
            // Training trials take no questionnaire: committed at once.
            if self.commit(&f, Vec::new()).is_err() {
                // Kept open: the commit is retried by a submit (of no answers).
                self.finished = Some(f);
            }
        } else {
            self.finished = Some(f);
        }
    }

    fn commit(&mut self, f: &Finished, answers: Vec<u8>) -> Result<(), Refused> {
        let r = &f.running;
        let grasp = r.last_plan.as_ref().map(|p| Grasp {
            plan_utime: p.utime,
            human_features: p.human_features.clone(),
            robot_features: p.robot_features.clone(),
            p_task: p.p_task.clone(),
            p_robot: p.p_robot.clone(),
            objective: p.objective,
            arm_position: r.last_arm.as_ref().map(|a| a.position.clone()),
            arm_orientation: r.last_arm.as_ref().map(|a| a.orientation.clone()),
            finger_turns: r.last_arm.as_ref().map(|a| a.finger_turns.clone()),
        });
        let commit = RunCommit {
            run_id: r.run_id,
            end_utime: f.ended,
            outcome: f.outcome,
            decided_by: f.decided_by,
            attempts: r.attempts.clone(),
            completion_s: (f.outcome == Outcome::Success)
                .then(|| (r.completed.unwrap_or(f.ended) - r.started) as f64 * 1e-6),
            hand_path_m: r.hand_path,
            robot_path_m: r.robot_path,
            grasp,
            answers,
            health: self
                .run_bus
                .nodes()
                .iter()
                .map(|(node, b)| NodeHealth {
                    node: node.clone(),
                    state: b.heartbeat.state,
                    messages_in: b.heartbeat.messages_in,
                    messages_out: b.heartbeat.messages_out,
                    decode_errors: b.heartbeat.decode_errors,
                    seq_gaps: b.heartbeat.seq_gaps,
                    detail: b.heartbeat.detail.clone(),
                    beat_utime: b.recv_utime,
                })
                .collect(),
            channels: self
                .run_bus
                .snapshot(f.ended)
                .channels
                .into_iter()
                .map(|c| ChannelStat {
                    channel: c.channel,
                    messages: c.messages,
                    bytes: c.bytes,
                    seq_gaps: c.seq_gaps,
                    decode_errors: c.decode_errors,
                })
                .collect(),
        };
        self.recorder.commit_run(&commit).map_err(Refused::Store)?;
        self.committed += 1;
        self.next += 1;
        Ok(())
    }
}
