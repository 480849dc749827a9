//! View models: plain data the orchestrator fills from the engine, the store and the bus, and
//! the screens render. Nothing here knows where the numbers come from.

/// The study and its participants, before a session starts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HomeView {
    pub study: String,
    /// One line each: blocks, tasks, trials, questionnaire, trial end.
    pub protocol: Vec<String>,
    pub participants: Vec<ParticipantLine>,
    /// Who this console is for, and what it will run.
    pub next: Vec<String>,
    /// The experimenter's e-stop is engaged (the session already runs behind this screen).
    pub estop: bool,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParticipantLine {
    pub code: String,
    pub role: String,
    pub planned: u32,
    pub committed: u32,
    pub aborted: u32,
}

/// Where the session is in its state machine.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Phase {
    #[default]
    Ready,
    Running,
    Questionnaire,
    Done,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Ready => "ready",
            Phase::Running => "trial running",
            Phase::Questionnaire => "questionnaire",
            Phase::Done => "session complete",
        }
    }
}

/// One planned trial in the progress grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    Done,
    Current,
    /// Run and aborted at least once, not yet committed.
    Aborted,
    ToDo,
}

impl Cell {
    /// A mark that means the same without colour.
    pub fn mark(self) -> char {
        match self {
            Cell::Done => '#',
            Cell::Current => '>',
            Cell::Aborted => 'x',
            Cell::ToDo => '.',
        }
    }
}

/// A block of the schedule: its trials per task, training first.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockRow {
    pub label: String,
    pub tasks: Vec<TaskCells>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TaskCells {
    pub task: String,
    pub training: Vec<Cell>,
    pub trials: Vec<Cell>,
}

/// The trial under way (or about to start).
#[derive(Debug, Clone, PartialEq)]
pub struct Current {
    pub block: u32,
    pub controller: String,
    pub task: String,
    /// 1-based within its task and block.
    pub trial: u32,
    pub trials: u32,
    pub training: bool,
    pub elapsed_s: f64,
    pub timeout_s: f64,
    pub attempts: u32,
    pub max_attempts: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct HandView {
    pub tracking: bool,
    pub confidence: f64,
    pub position: [f64; 3],
    /// Curl per finger, 0 open .. 1 closed.
    pub fingers: [f64; 5],
    pub rate_hz: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlanView {
    pub controller: String,
    /// P(w) per task.
    pub p_task: Vec<(String, f64)>,
    /// Names of the task combinations, in the order of `p_human` and `p_robot`.
    pub combinations: Vec<String>,
    /// Pᴴ and Pᴿ per task combination, side by side.
    pub p_human: Vec<f64>,
    pub p_robot: Vec<f64>,
    pub weights: Vec<f64>,
    pub gamma: f64,
    pub solve_ms: f64,
    pub status: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ArmView {
    pub state: String,
    pub estop_latched: bool,
    pub position: [f64; 3],
    pub fault: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct WorldView {
    pub object: String,
    pub attempts: i32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ChannelRow {
    pub channel: String,
    pub hz: f64,
    pub kib_s: f64,
    pub gaps: u64,
    pub decode_errors: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct NodeRow {
    pub name: String,
    pub required: bool,
    pub present: bool,
    /// What the node last said (its state, its detail).
    pub detail: String,
    /// Milliseconds its clock is ahead of the orchestrator's, once a heartbeat came.
    pub clock_ahead_ms: Option<f64>,
}

/// Everything the session screen shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionView {
    pub participant: String,
    pub phase: Phase,
    pub paused: bool,
    /// The experimenter's e-stop (latched until reset).
    pub estop: bool,
    pub committed: u32,
    pub total: u32,
    pub grid: Vec<BlockRow>,
    pub current: Option<Current>,
    pub hand: Option<HandView>,
    pub plan: Option<PlanView>,
    pub arm: Option<ArmView>,
    pub world: Option<WorldView>,
    pub channels: Vec<ChannelRow>,
    pub nodes: Vec<NodeRow>,
    /// How far a node's clock may be from the orchestrator's (beyond: shown, as bad).
    pub max_clock_skew_ms: f64,
    /// Required nodes without a recent heartbeat.
    pub missing: Vec<String>,
    /// The last things that happened (refusals, commits), newest last.
    pub log: Vec<String>,
    /// Messages the session's log counted lost on the way (UDP), so far.
    pub lost: u64,
}

/// The questionnaire after a trial.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QuestionnaireView {
    pub trial: String,
    pub outcome: String,
    pub items: Vec<ItemView>,
    /// Labels of the scale's ends and middle, e.g. "Strongly disagree" … "Strongly agree".
    pub labels: Vec<String>,
    pub points: u8,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ItemView {
    pub text: String,
    pub negative: bool,
}

/// A hand seen from the side: palm centre (horizontal, vertical, metres, the cup at the
/// origin), the palm's pitch (radians, 0 = fingers pointing forward) and closure (0..1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideView {
    pub x: f64,
    pub z: f64,
    pub pitch: f64,
    pub closure: f64,
}

/// One bystander set: the operator's hand and the three blinded robot grasps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RankingView {
    pub evaluator: String,
    /// "set 3 of 54".
    pub progress: String,
    pub task: String,
    pub hand: Option<SideView>,
    pub grasps: Vec<(char, Option<SideView>)>,
    /// Cup radius and height, metres.
    pub cup: (f64, f64),
    pub criteria: Vec<String>,
}

/// A logged trial being replayed, at its position.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayView {
    /// "trial 17 · SIM-P01 · block 2 knitro · handover 3 · success in 21.4 s, 1 attempt".
    pub title: String,
    /// "playing", "paused", "at the end".
    pub state: String,
    pub playing: bool,
    /// "×1", "max".
    pub speed: String,
    pub position_s: f64,
    pub duration_s: f64,
    /// The frame last published (0 before the first), of how many.
    pub frame: (usize, usize),
    pub published: u64,
    /// The channels replayed and where they go.
    pub target: String,
    /// This console sent an e-stop on the replay's bus (and no reset since).
    pub estop: bool,
    /// The messages just before the position, oldest first.
    pub recent: Vec<String>,
    /// The streams as they were at the position.
    pub hand: Option<HandView>,
    pub plan: Option<PlanView>,
    pub arm: Option<ArmView>,
    pub world: Option<WorldView>,
}
