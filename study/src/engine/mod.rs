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
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, EstopT, GraspPlanT, TrialControlT, WorldStateT};
use rig::monitor::{BusMonitor, Verdict};
use rig::outbox::Outbox;
use rig::wire::{self, Code, ObjectState};
use store::{Attempt, AttemptResult, Decider, EventKind, Outcome};

mod api;
mod line;
mod measures;
mod trial;

pub use api::{
    resume_plan, Command, Experience, PlanItem, Recorder, Refused, Rules, State, ESTOP_SOURCE,
};
pub use line::{LineError, LINE_COMMANDS};
pub use measures::Measures;
use trial::{Finished, Running};

/// Where the session is, with what that phase needs; nothing outside its phase.
#[derive(Debug, Clone)]
enum Phase {
    /// The next trial may start (none has been committed in this session yet).
    Ready,
    Running(Box<Running>),
    Questionnaire(Box<Finished>),
    /// The trial `ord` was committed; the next one may start.
    Committed {
        ord: u32,
    },
    /// Every trial is committed, or the experimenter quit.
    Done,
}

/// The session engine.
pub struct Engine<R: Recorder> {
    rules: Rules,
    plan: Vec<PlanItem>,
    next: usize,
    phase: Phase,
    recorder: R,
    paused: bool,
    estop: bool,
    seq: i64,
    estop_seq: i64,
    committed: u32,
    /// The last TRIAL_CONTROL, said again until the next.
    announcer: rig::repeat::Repeater,
}

impl<R: Recorder> Engine<R> {
    /// Whether the simulated world's verdict ends trials (else the experimenter marks them).
    pub fn world_decides(&self) -> bool {
        self.rules.world_decides
    }

    /// A session over `plan` (the participant's trials not committed yet, in order: see
    /// [`resume_plan`]).
    pub fn new(rules: Rules, plan: Vec<PlanItem>, recorder: R) -> Engine<R> {
        let phase = if plan.is_empty() {
            Phase::Done
        } else {
            Phase::Ready
        };
        Engine {
            announcer: rig::repeat::Repeater::new(rules.repeat_control),
            rules,
            plan,
            next: 0,
            phase,
            recorder,
            paused: false,
            estop: false,
            seq: 0,
            estop_seq: 0,
            committed: 0,
        }
    }

    /// Every message the session receives, at `now`: counted for the running trial, and
    /// what the engine watches (the world, plans, the arm, the hand) taken in.
    pub fn observe(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        let Phase::Running(r) = &mut self.phase else {
            return;
        };
        if r.bus.observe(channel, data, now) != Verdict::Decoded {
            return;
        }
        let scales = &self.rules.scales;
        match channel {
            c if c == channels::WORLD_STATE => {
                if let Ok(w) = WorldStateT::decode(data) {
                    self.on_world(&w, now, out);
                }
            }
            c if c == channels::GRASP_PLAN => {
                if let Ok(p) = GraspPlanT::decode(data) {
                    r.measures.plan(&p, scales);
                }
            }
            c if c == channels::MICO_STATUS => {
                if let Ok(a) = ArmStatusT::decode(data) {
                    r.measures.arm(&a);
                }
            }
            c if c == channels::HAND_POSE => {
                if let Ok(h) = lcmtypes::decode_hand_pose(data) {
                    r.measures.hand(&h.position, h.tracking);
                }
            }
            _ => {}
        }
    }

    pub fn state(&self) -> State {
        match self.phase {
            Phase::Ready | Phase::Committed { .. } => State::Ready,
            Phase::Running(_) => State::Running,
            Phase::Questionnaire(_) => State::Questionnaire,
            Phase::Done => State::Done,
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
        match &self.phase {
            Phase::Running(r) => Some(&r.item),
            Phase::Questionnaire(f) => Some(&f.running.item),
            Phase::Ready | Phase::Committed { .. } | Phase::Done => self.plan.get(self.next),
        }
    }

    /// The trial committed last, until the next one starts.
    pub fn just_committed(&self) -> Option<u32> {
        match self.phase {
            Phase::Committed { ord } => Some(ord),
            _ => None,
        }
    }

    pub fn remaining(&self) -> usize {
        self.plan.len().saturating_sub(self.next)
    }

    /// The run in progress (messages are logged with it).
    pub fn run_id(&self) -> Option<i64> {
        match &self.phase {
            Phase::Running(r) => Some(r.run_id),
            _ => None,
        }
    }

    /// When the running trial started, and its attempts so far.
    pub fn progress(&self) -> Option<(i64, usize)> {
        match &self.phase {
            Phase::Running(r) => Some((r.started, r.attempts.len())),
            _ => None,
        }
    }

    /// The finished trial's outcome while its questionnaire is open.
    pub fn pending(&self) -> Option<(Outcome, &Experience)> {
        match &self.phase {
            Phase::Questionnaire(f) => Some((f.outcome, &f.experience)),
            _ => None,
        }
    }

    pub fn recorder(&self) -> &R {
        &self.recorder
    }

    fn control(&mut self, item: &PlanItem, phase: wire::Phase, now: i64) -> TrialControlT {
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

    fn event(
        &mut self,
        run: Option<i64>,
        kind: EventKind,
        detail: &str,
        now: i64,
    ) -> Result<(), Refused> {
        self.recorder
            .event(run, kind, detail, now)
            .map_err(Refused::Store)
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
                self.start(confirm_missing, missing, now, out)
            }
            Command::MarkSuccess | Command::MarkFell => {
                let Phase::Running(r) = &mut self.phase else {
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
                self.event(Some(run), EventKind::Override, &detail, now)?;
                self.judge(Decider::Experimenter, now, out);
                Ok(())
            }
            Command::RetryAttempt => {
                let Phase::Running(r) = &mut self.phase else {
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
                self.event(Some(run), EventKind::Retry, "", now)?;
                let m = self.control(&item, wire::Phase::AttemptReset, now);
                self.announcer.say(m, now, out);
                self.judge(Decider::Experimenter, now, out);
                Ok(())
            }
            Command::AbortTrial { reason } => {
                if !matches!(self.phase, Phase::Running(_)) {
                    return Err(Refused::NotNow("no trial is running"));
                }
                self.abort(&reason, now, out)
            }
            Command::Submit(answers) => self.submit(answers),
            Command::Pause | Command::Resume => {
                if matches!(self.phase, Phase::Running(_)) {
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
                self.event(None, kind, "", now)
            }
            Command::Note(text) => {
                let run = self.run_id();
                self.event(run, EventKind::Note, &text, now)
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
                self.event(run, kind, "", now)
            }
            Command::Quit => {
                if matches!(self.phase, Phase::Running(_)) {
                    self.abort("the experimenter quit the session", now, out)?;
                }
                // An open questionnaire is not lost: its trial was not committed, so it runs
                // again next time.
                self.phase = Phase::Done;
                self.event(None, EventKind::Quit, "", now)
            }
        }
    }

    fn start(
        &mut self,
        confirm_missing: bool,
        missing: &[String],
        now: i64,
        out: &mut Outbox,
    ) -> Result<(), Refused> {
        let item = match (&self.phase, self.plan.get(self.next)) {
            (Phase::Ready | Phase::Committed { .. }, Some(item)) => item.clone(),
            _ => {
                return Err(Refused::NotNow(
                    "a trial starts only when the session is ready",
                ))
            }
        };
        if self.paused {
            return Err(Refused::NotNow("the session is paused"));
        }
        if self.estop {
            return Err(Refused::NotNow("the e-stop is engaged: reset it first"));
        }
        if !missing.is_empty() && !confirm_missing {
            return Err(Refused::MissingNodes(missing.join(", ")));
        }
        let run_id = self
            .recorder
            .begin_run(
                item.trial_id,
                (item.controller, item.task, self.rules.gain),
                now,
            )
            .map_err(Refused::Store)?;
        if !missing.is_empty() {
            let detail = format!("started without {}", missing.join(", "));
            if let Err(e) = self.event(Some(run_id), EventKind::MissingStreams, &detail, now) {
                // Not started after all: the run just begun is closed, nothing was published.
                let _ =
                    self.recorder
                        .abort_run(run_id, "its start could not be recorded", now, &[]);
                return Err(e);
            }
        }
        let phase = if item.training {
            wire::Phase::Training
        } else {
            wire::Phase::Start
        };
        let m = self.control(&item, phase, now);
        self.announcer.say(m, now, out);
        self.phase = Phase::Running(Box::new(Running {
            item,
            run_id,
            started: now,
            attempts: Vec::new(),
            world_attempts: 0,
            seen_fresh_world: false,
            measures: Measures::default(),
            bus: BusMonitor::default(),
        }));
        Ok(())
    }

    fn submit(&mut self, answers: Vec<u8>) -> Result<(), Refused> {
        let Phase::Questionnaire(f) = &self.phase else {
            return Err(Refused::NotNow("no questionnaire is open"));
        };
        let items = if f.running.item.training {
            0
        } else {
            self.rules.items
        };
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
        let f = f.clone();
        self.commit(&f, answers)
    }

    /// Aborts the running trial (the caller checked that one runs): the run is marked
    /// aborted and the trial runs again.
    fn abort(&mut self, reason: &str, now: i64, out: &mut Outbox) -> Result<(), Refused> {
        let Phase::Running(r) = &self.phase else {
            return Err(Refused::NotNow("no trial is running"));
        };
        let (run_id, item) = (r.run_id, r.item.clone());
        let channels = r.channel_stats(now);
        self.recorder
            .abort_run(run_id, reason, now, &channels)
            .map_err(Refused::Store)?;
        self.phase = self.after_trial();
        let recorded = self.event(Some(run_id), EventKind::Abort, reason, now);
        // The run is aborted in the store: the rig is told so even if the event was not kept.
        let m = self.control(&item, wire::Phase::Abort, now);
        self.announcer.say(m, now, out);
        recorded
    }

    /// Where a session is once no trial is running or open: ready for the next, or done.
    fn after_trial(&self) -> Phase {
        if self.next >= self.plan.len() {
            Phase::Done
        } else {
            Phase::Ready
        }
    }

    /// Time passes: a running trial may time out.
    pub fn tick(&mut self, now: i64, out: &mut Outbox) {
        self.judge(Decider::World, now, out);
        if matches!(self.phase, Phase::Done) {
            self.announcer.stop();
        }
        self.announcer.tick(now, out);
    }

    /// When the engine next needs [`Engine::tick`].
    pub fn next_deadline(&self) -> Option<i64> {
        let timeout = match &self.phase {
            Phase::Running(r) => Some(r.started.saturating_add(self.rules.timeout)),
            _ => None,
        };
        match (timeout, self.announcer.next()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The simulated world's report.
    fn on_world(&mut self, w: &WorldStateT, now: i64, out: &mut Outbox) {
        if !self.rules.world_decides {
            return;
        }
        let Phase::Running(r) = &mut self.phase else {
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
                r.measures.completed = Some(now);
            }
            r.attempts.push(Attempt {
                idx: r.attempts.len() as u32 + 1,
                utime: now,
                result,
            });
        }
        self.judge(Decider::World, now, out);
    }

    /// Ends the running trial if its attempts, the time or a mark say so.
    fn judge(&mut self, by: Decider, now: i64, out: &mut Outbox) {
        let Phase::Running(r) = &self.phase else {
            return;
        };
        let Some(outcome) = r.verdict(&self.rules, by, now) else {
            return;
        };
        let Phase::Running(r) = std::mem::replace(&mut self.phase, Phase::Ready) else {
            return;
        };
        let m = self.control(&r.item, wire::Phase::End, now);
        self.announcer.say(m, now, out);
        let duration_s = (now - r.started) as f64 * 1e-6;
        let experience = r.measures.experience(
            outcome == Outcome::Success,
            r.attempts.len() as u32,
            duration_s,
        );
        let f = Finished {
            running: *r,
            outcome,
            decided_by: by,
            ended: now,
            experience,
        };
        let training = f.running.item.training;
        self.phase = Phase::Questionnaire(Box::new(f.clone()));
        // Training trials take no questionnaire: committed at once (if that fails the
        // questionnaire stays open, and a submit of no answers retries the commit).
        if training {
            let _ = self.commit(&f, Vec::new());
        }
    }

    /// Commits the finished trial `f` with its answers in one transaction: then the session
    /// moves on; if recording fails, nothing changed and the questionnaire stays open.
    fn commit(&mut self, f: &Finished, answers: Vec<u8>) -> Result<(), Refused> {
        let commit = f.record(answers);
        self.recorder.commit_run(&commit).map_err(Refused::Store)?;
        self.committed += 1;
        self.next += 1;
        self.phase = match self.after_trial() {
            Phase::Done => Phase::Done,
            _ => Phase::Committed {
                ord: f.running.item.ord,
            },
        };
        Ok(())
    }
}

#[cfg(test)]
mod tests;
