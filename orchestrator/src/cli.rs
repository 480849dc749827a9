//! The command line: clap types and the parsers that turn text into checked values. Nothing
//! here runs anything; `commands` does.

use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};
use orchestrator::models;
use planner::{Controller, Gain, Hand, Task};

/// telestudy: run, record, replay and analyse a shared-control telemanipulation study.
#[derive(Debug, Parser)]
#[command(version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Publish one message on every catalogue channel over LCM and print what came back.
    Smoke {
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Seconds to wait for the messages to come back.
        #[arg(long, default_value_t = 5.0, value_parser = positive_seconds)]
        timeout: f64,
    },
    /// Grasp models: demonstrations, fitting, inspection, divergences.
    Model {
        #[command(subcommand)]
        command: ModelCommand,
    },
    /// Run one node of the rig.
    Node {
        #[command(subcommand)]
        node: NodeCommand,
    },
    /// The rig as a whole: start it, watch the bus, run trials without the orchestrator.
    Rig {
        #[command(subcommand)]
        command: RigCommand,
    },
    /// Plan JSON problems from stdin (one per line), one JSON answer per line on stdout.
    Plan {
        #[command(flatten)]
        planner: PlannerArgs,
    },
    /// Freeze the protocol (default: the paper's) into a new study database.
    Init {
        #[command(flatten)]
        db: DbArg,
        /// Protocol file (TOML; see `telestudy protocol show`).
        #[arg(long)]
        protocol: Option<PathBuf>,
    },
    /// The study protocol.
    Protocol {
        #[command(subcommand)]
        command: ProtocolCommand,
    },
    /// Enrol and list participants (pseudonymous codes only).
    Participant {
        #[command(subcommand)]
        command: ParticipantCommand,
    },
    /// Preview the counterbalanced plan of the first N operators.
    Schedule {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u32).range(1..=1000))]
        participants: u32,
    },
    /// Run an operator's session, or show how the sessions stand.
    Session {
        #[command(subcommand)]
        command: SessionCommand,
    },
    /// Run a bystander's ranking session.
    Bystander {
        #[command(subcommand)]
        command: BystanderCommand,
    },
    /// Run one SQL statement on the database, read-only.
    Sql {
        #[command(flatten)]
        db: DbArg,
        /// The statement, e.g. "SELECT controller, avg(success) FROM trial_results GROUP BY 1".
        statement: String,
        /// Comma-separated values with a header.
        #[arg(long, conflicts_with = "json")]
        csv: bool,
        /// One JSON object per row, in a JSON array.
        #[arg(long)]
        json: bool,
    },
    /// Write the analysis views as tidy CSV files into a new directory.
    Export {
        #[command(flatten)]
        db: DbArg,
        /// Directory to create (must not exist).
        #[arg(long)]
        csv: PathBuf,
    },
    /// The message log: export it as an LCM log, or benchmark the writer.
    Log {
        #[command(subcommand)]
        command: LogCommand,
    },
    /// Publish a logged trial's messages again over LCM, with their recorded timing.
    Replay {
        #[command(flatten)]
        db: DbArg,
        /// The trial (`trial_results.trial_id`); its committed run is replayed.
        #[arg(long)]
        trial: i64,
        /// Times the recorded speed.
        #[arg(long, default_value_t = 1.0, value_parser = positive_scale, conflicts_with = "max")]
        speed: f64,
        /// As fast as possible.
        #[arg(long)]
        max: bool,
        /// Seconds into the trial to start from.
        #[arg(long, default_value_t = 0.0, value_parser = seconds)]
        start_offset: f64,
        /// Only the channels this regular expression matches (whole names, as lcm-logplayer).
        #[arg(long, value_parser = channel_regex)]
        channels: Option<regex::Regex>,
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Again from the start, until interrupted.
        #[arg(long = "loop")]
        repeat: bool,
        /// Start paused, and take commands: the console's keys with --tui, else one per line
        /// on stdin (`p`, `play`, `pause`, `s [N]`, `b [N]`, `+S`, `-S`, `g S`, `faster`,
        /// `slower`, `speed X|max`, `q`; at the end of input it plays on to the end, or stops if
        /// paused).
        #[arg(long, conflicts_with_all = ["replan", "controller", "gain", "frames"])]
        paused: bool,
        /// The console's replay view: the trial's hand, plan, arm and cup as they were at the
        /// position, with pause, step, seek and speed keys (`?` lists them).
        #[arg(long, conflicts_with_all = ["replan", "controller", "gain", "frames"])]
        tui: bool,
        /// Key bindings for --tui (as `session run --keys`).
        #[arg(long, requires = "tui")]
        keys: Option<PathBuf>,
        /// Replay MICO_COMMAND and ESTOP even where an arm driver answers (its MICO_STATUS is
        /// heard within half a second when the replay starts): by default such a replay is
        /// refused.
        #[arg(long, conflicts_with_all = ["replan", "controller", "gain", "frames"])]
        to_live_arm: bool,
        /// Re-plan instead of publishing: run the planner again on the logged HAND_POSE
        /// stream with the recorded controller and gain (record == re-plan) …
        #[arg(long)]
        replan: bool,
        /// … or with this controller (what it would have done).
        #[arg(long, value_parser = parse_controller)]
        controller: Option<Controller>,
        /// … and this arbitration gain (default: the recorded one, or 1 with --controller).
        #[arg(long)]
        gain: Option<Gain>,
        /// Re-planning: one line per frame.
        #[arg(long)]
        frames: bool,
    },
    /// The paper's tables from the analysed trials, answers and rankings.
    Report {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
        format: ReportFormat,
        /// One-sided p-values (the paper's convention in Table II); default two-sided.
        #[arg(long)]
        one_sided: bool,
        /// The published values of Tables I-VIII beside ours, for a replication.
        #[arg(long)]
        paper: bool,
        /// Also draw the figures (PNG) into this new directory.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// The whole simulated study: operators, their questionnaires, bystanders' rankings.
    Demo {
        #[command(flatten)]
        db: DbArg,
        #[command(flatten)]
        args: DemoArgs,
    },
}

#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Append an LCM log's events to a session's message log (each in the run whose time span
    /// holds it); nothing already stored is touched, and a log imported already is refused.
    Import {
        #[command(flatten)]
        db: DbArg,
        /// The LCM log (lcm-logger's format).
        file: PathBuf,
        /// The session (see `telestudy sql "SELECT * FROM sessions"`).
        #[arg(long)]
        session: i64,
    },
    /// Write stored messages to a new LCM log (lcm-logger's format: lcm-logplayer replays it),
    /// byte for byte, in the order received, stamped with their receive time.
    Export {
        #[command(flatten)]
        db: DbArg,
        /// The log to create (an existing file is never overwritten).
        #[arg(long)]
        out: PathBuf,
        /// Only this trial's messages (`trial_results.trial_id`: its committed run).
        #[arg(long, conflicts_with_all = ["session", "run"])]
        trial: Option<i64>,
        /// Only this session's messages (see `telestudy sql "SELECT * FROM sessions"`).
        #[arg(long, conflicts_with = "run")]
        session: Option<i64>,
        /// Only this run's messages (one execution of a trial, aborted ones too; `runs.id`).
        #[arg(long)]
        run: Option<i64>,
    },
    /// The sustained zero-loss rate of the session's message writer into SQLite, beside
    /// lcm-logger on the same stream in the same run (100–300 B messages).
    Bench {
        /// Messages per second to try, in turn.
        #[arg(long, value_delimiter = ',', default_value = "25000,50000,100000,200000",
              value_parser = clap::value_parser!(u32).range(1..))]
        rates: Vec<u32>,
        /// Seconds of stream per rate.
        #[arg(long, default_value_t = 10.0, value_parser = positive_seconds)]
        seconds: f64,
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Socket receive buffer (bytes) for both loggers' subscriptions, as the URL option
        /// `recv_buf_size` (unless the URL sets it); the kernel caps it at net.core.rmem_max.
        #[arg(long, default_value_t = study::session::RECV_BUF_SIZE)]
        recv_buf_size: u32,
        /// The lcm-logger to compare with.
        #[arg(long, default_value = "lcm-logger")]
        lcm_logger: PathBuf,
        /// Where the scratch database and log go (removed afterwards; default: $TMPDIR or /tmp).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
}

/// The study database.
#[derive(Debug, Clone, clap::Args)]
pub struct DbArg {
    /// The study database (SQLite).
    #[arg(long = "db", env = "TELESTUDY_DB", default_value = "study.db")]
    pub path: PathBuf,
}

#[derive(Debug, Subcommand)]
pub enum ProtocolCommand {
    /// Print the protocol: the study's (frozen in --db), else the default.
    Show {
        #[command(flatten)]
        db: DbArg,
        /// A protocol file to check and print instead.
        #[arg(long)]
        file: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = ProtocolFormat::Toml)]
        format: ProtocolFormat,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProtocolFormat {
    Toml,
    Json,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RoleArg {
    Operator,
    Bystander,
}

#[derive(Debug, Subcommand)]
pub enum ParticipantCommand {
    /// Enrol a participant; an operator's planned trials are stored at once.
    Add {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, value_enum)]
        role: RoleArg,
        /// Pseudonymous code (default: the next P01, P02 … or B01, B02 …).
        #[arg(long, value_parser = parse_code)]
        code: Option<String>,
        /// Operators: the arbitration gain on the mimic term (default: the protocol's).
        #[arg(long)]
        gain: Option<Gain>,
    },
    /// Every participant and their progress.
    List {
        #[command(flatten)]
        db: DbArg,
    },
}

#[derive(Debug, Subcommand)]
pub enum SessionCommand {
    /// Run (or resume) an operator's session.
    Run {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, value_parser = parse_code)]
        participant: String,
        /// The simulated rig (simulated operator, MICO and world) as child processes.
        #[arg(long)]
        sim: bool,
        /// With --sim: the whole rig in this process, in virtual time (as the demo runs).
        #[arg(long, requires = "sim")]
        lockstep: bool,
        /// Headless: trials start by themselves and the simulated operator answers (--sim).
        #[arg(long)]
        auto: bool,
        /// Run time this many times faster than the wall clock (--sim).
        #[arg(long, default_value_t = 1.0, value_parser = positive_scale)]
        time_scale: f64,
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        #[command(flatten)]
        console: ConsoleArgs,
    },
    /// How every operator's session stands.
    Status {
        #[command(flatten)]
        db: DbArg,
    },
}

#[derive(Debug, Subcommand)]
pub enum BystanderCommand {
    /// Run (or resume) an evaluator's ranking session.
    Run {
        #[command(flatten)]
        db: DbArg,
        #[arg(long, value_parser = parse_code)]
        evaluator: String,
        /// The simulated evaluator ranks.
        #[arg(long)]
        auto: bool,
        #[command(flatten)]
        console: ConsoleArgs,
    },
}

/// How a session without --auto is driven: the full-screen console on a terminal, else (or
/// with --line) one command per line on stdin.
#[derive(Debug, Clone, clap::Args)]
pub struct ConsoleArgs {
    /// The line console even on a terminal (scripts, screen readers).
    #[arg(long)]
    pub line: bool,
    /// Key bindings (TOML: `[keys]` with command = "key" or ["key", …]; `?` in the console
    /// lists the commands).
    #[arg(long)]
    pub keys: Option<PathBuf>,
}

/// A participant code: 1 to 32 letters, digits, `-` or `_`.
fn parse_code(s: &str) -> Result<String, String> {
    let ok = !s.is_empty()
        && s.len() <= 32
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(s.to_string())
    } else {
        Err(format!(
            "{s:?} is not a participant code (1 to 32 letters, digits, - or _; pseudonymous: no names)"
        ))
    }
}

/// Which planner: the robot hand and its model files.
#[derive(Debug, Clone, clap::Args)]
pub struct PlannerArgs {
    /// Robot hand: human, mico3, gripper2, hand5.
    #[arg(long, value_parser = parse_hand)]
    pub hand: Hand,
    /// Robot model file (default: fitted from the shipped demonstrations).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Human model file, for intent inference and arbitration (default: shipped).
    #[arg(long)]
    pub human_model: Option<PathBuf>,
}

/// What every node process takes: where the bus is, and how time runs.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
    #[arg(long, value_parser = lcm::Url::parse)]
    pub lcm_url: Option<lcm::Url>,
    /// Run time this many times faster than the wall clock (simulations only).
    #[arg(long, default_value_t = 1.0, value_parser = positive_scale)]
    pub time_scale: f64,
    /// The instant (µs since the epoch) the scaled clocks of a rig agree on; default: now.
    #[arg(long)]
    pub time_epoch: Option<i64>,
    /// Exit when the parent process goes away (the supervisor passes it to its children).
    #[arg(long)]
    pub exit_with_parent: bool,
}

#[derive(Debug, Subcommand)]
pub enum NodeCommand {
    /// HAND_POSE + TRIAL_CONTROL in; GRASP_PLAN, MICO_COMMAND and HEARTBEAT out.
    Planner {
        #[command(flatten)]
        common: NodeArgs,
        /// MICO model file (default: fitted from the shipped demonstrations).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        human_model: Option<PathBuf>,
        /// Milliseconds after which a hand sample is stale (the node then holds).
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
        stale_ms: u64,
        /// Heartbeat period in milliseconds (200 to 1000: 1 to 5 Hz).
        #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(200..=1000))]
        heartbeat_ms: u64,
        /// Stop after this many heartbeats (bounded runs); default: run until stopped.
        #[arg(long)]
        heartbeats: Option<u64>,
    },
    /// The MICO driver: MICO_COMMAND + ESTOP in, MICO_STATUS out (watchdog, e-stop latch).
    Mico {
        #[command(flatten)]
        common: NodeArgs,
        /// The simulated arm (the only backend built in; hardware implements rig::mico::Driver).
        #[arg(long, required = true)]
        sim: bool,
        /// MICO_STATUS rate, Hz.
        #[arg(long, default_value_t = 10.0, value_parser = positive_rate)]
        status_hz: f64,
        /// Halt when no valid command came for this long while moving, ms.
        #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(20..=5_000))]
        watchdog_ms: u64,
    },
    /// The simulated world: the cup, judged by the ground-truth affordances; WORLD_STATE out.
    World {
        #[command(flatten)]
        common: NodeArgs,
    },
    /// The hand tracker: HAND_POSE out.
    Tracker {
        #[command(flatten)]
        common: NodeArgs,
        #[arg(long, value_enum)]
        source: Source,
        /// The simulated participant (the same seed, the same participant).
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        /// HAND_POSE rate, Hz.
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        rate_hz: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Source {
    /// The simulated operator.
    Sim,
    /// MediaPipe-Hands-style landmarks as JSON lines on stdin (scripts/camera_landmarks.py).
    Landmarks,
}

#[derive(Debug, Subcommand)]
pub enum RigCommand {
    /// Start the rig's nodes as child processes, print their heartbeats, stop them on Ctrl-C.
    Up {
        #[command(flatten)]
        common: NodeArgs,
        /// The simulated rig: simulated operator, MICO and world (required until hardware).
        #[arg(long, required = true)]
        sim: bool,
        /// Also run trials back to back (tasks and controllers in turn), for soak tests.
        #[arg(long)]
        loop_trials: bool,
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        tracker_hz: f64,
        /// Stop after this many seconds; default: until Ctrl-C/SIGTERM.
        #[arg(long, value_parser = positive_seconds)]
        duration_s: Option<f64>,
    },
    /// A live view of the bus, like lcm-spy: per channel rate, bytes/s, last seen, sequence
    /// gaps and decode errors, and the nodes' heartbeats.
    Status {
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Print every this many seconds.
        #[arg(long, default_value_t = 1.0, value_parser = positive_seconds)]
        every_s: f64,
        /// Stop after this many seconds; default: until Ctrl-C/SIGTERM.
        #[arg(long, value_parser = positive_seconds)]
        duration_s: Option<f64>,
    },
    /// Publish one trial's TRIAL_CONTROL start, wait for the world's verdict, publish the end
    /// and print the outcome as JSON (or, with --loop, trials in turn until stopped).
    Trial {
        #[command(flatten)]
        common: NodeArgs,
        /// use, transfer or handover.
        #[arg(long, default_value = "use", value_parser = parse_task)]
        task: Task,
        /// mimic, intent or knitro.
        #[arg(long, default_value = "knitro", value_parser = parse_controller)]
        controller: Controller,
        /// Arbitration gain on the mimic term (1 = as fitted).
        #[arg(long, default_value = "1")]
        gain: Gain,
        /// A trial without a verdict ends as a timeout after this many seconds.
        #[arg(long, default_value_t = 20.0, value_parser = positive_seconds)]
        timeout_s: f64,
        /// Every task under every controller in turn, until stopped.
        #[arg(long = "loop")]
        repeat: bool,
    },
    /// The whole simulated rig in this process on memq:// with a virtual clock: the same
    /// seed gives the same message stream, byte for byte. Writes it as an LCM event log.
    Lockstep {
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        /// Trials of the rotation (every task under every controller) to run.
        #[arg(long, default_value_t = 9, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        trials: u64,
        /// Virtual seconds to run.
        #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
        seconds: f64,
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        tracker_hz: f64,
        /// A trial without a verdict ends as a timeout after this many (virtual) seconds.
        #[arg(long, default_value_t = 20.0, value_parser = positive_seconds)]
        timeout_s: f64,
        /// Event log to write (must not exist); readable by lcm-logplayer and lcm-spy.
        #[arg(long)]
        log: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Generate seeded demonstrations from the simulated world's ground truth (CSV).
    Demos {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        #[arg(long, default_value_t = models::SHIPPED_SEED)]
        seed: u64,
        #[arg(long, default_value_t = models::SHIPPED_PER_COMBINATION)]
        per_combination: usize,
        /// Output CSV (must not exist).
        #[arg(long)]
        out: PathBuf,
    },
    /// Fit a grasp model (EM) to demonstrations.
    Fit {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        /// CSV: the schema's feature columns and `tasks`.
        #[arg(long)]
        demos: PathBuf,
        /// Output model file (must not exist).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Cov::Diagonal)]
        covariance: Cov,
    },
    /// Print everything needed to rebuild the planner's objective.
    Show {
        #[command(flatten)]
        planner: PlannerArgs,
        #[arg(long, value_enum, default_value_t = Format::Json)]
        format: Format,
    },
    /// The KL divergence matrix over the four hand structures (rows P, columns Q).
    Divergence {
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Cov {
    Diagonal,
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Json,
    Text,
}

fn parse_hand(s: &str) -> Result<Hand, String> {
    Hand::parse(s).ok_or_else(|| format!("unknown hand {s:?} (human, mico3, gripper2, hand5)"))
}

fn parse_task(s: &str) -> Result<Task, String> {
    Task::parse(s).ok_or_else(|| format!("unknown task {s:?} (use, transfer, handover)"))
}

fn parse_controller(s: &str) -> Result<Controller, String> {
    Controller::parse(s).ok_or_else(|| format!("unknown controller {s:?} (mimic, intent, knitro)"))
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

fn positive_scale(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(v),
        _ => Err(format!("{s:?} is not a time scale in (0, 1000]")),
    }
}

fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=86_400.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a number of seconds in [0, 86400]")),
    }
}

/// Anchored: a pattern names whole channels, as liblcm's subscriptions do.
fn channel_regex(s: &str) -> Result<regex::Regex, String> {
    regex::Regex::new(&format!("^(?:{s})$")).map_err(|e| format!("{s:?}: {e}"))
}

fn positive_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 100_000.0 => Ok(v),
        _ => Err(format!("{s:?} is not a rate in (0, 100000] Hz")),
    }
}

/// `telestudy demo`'s options.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Simulated operators (each runs the whole protocol).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub operators: u32,
    /// Simulated bystanders (each ranks every set).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=10_000))]
    pub bystanders: u32,
    /// The seed of every random draw: the same seed gives the same study.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Operators simulated at once (default: the machine's cores).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub jobs: Option<u32>,
    /// Add the simulated participants to a database that holds a real study.
    #[arg(long)]
    pub into_study: bool,
    /// The protocol to rehearse (TOML; default: the paper's). --seed and --bystanders
    /// override its seed and number of evaluators.
    #[arg(long)]
    pub protocol: Option<PathBuf>,
    /// Watch it: the console's session screen, live, for the operator being simulated.
    #[arg(long)]
    pub tui: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReportFormat {
    /// Aligned tables, with the paper's values beside ours under --paper.
    Text,
    /// A heading and a pipe table per table.
    Markdown,
    /// The contract (ARCHITECTURE.md): one key per table, flat records.
    Json,
    /// One CSV of every table: a leading `table` column (the JSON key), then the fields.
    Csv,
}
