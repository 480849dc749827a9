//! The engine's command API and what it is built from: the plan it runs ([`PlanItem`],
//! [`resume_plan`]), the protocol's [`Rules`], the [`Command`]s and why one is [`Refused`],
//! what it records through ([`Recorder`]), the [`Experience`] of a trial and the [`State`] its
//! users see.

use planner::{Controller, Gain, Task};
use store::{EventKind, RunCommit, TrialRow};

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
    /// `channels`: what each channel carried during the run, up to the abort.
    fn abort_run(
        &mut self,
        run_id: i64,
        reason: &str,
        utime: i64,
        channels: &[store::ChannelStat],
    ) -> Result<(), String>;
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
    /// How often the last TRIAL_CONTROL is said again until the next (`rig::repeat`: one
    /// lost datagram must not cost a trial); `None` in lockstep, which loses nothing.
    pub repeat_control: Option<std::time::Duration>,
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

/// The state the engine is in, as its users see it (the engine's phase without its data; a trial just
/// committed is `Ready`: the next one may start).
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    Ready,
    Running,
    Questionnaire,
    Done,
}

/// The trials a session over `schedule` runs, in order: every one not committed yet (resume
/// starts at the first of them; a trial left running by a dead session runs again).
pub fn resume_plan(schedule: &[TrialRow]) -> Vec<PlanItem> {
    schedule
        .iter()
        .filter(|t| !t.committed)
        .map(PlanItem::from)
        .collect()
}
