//! The command line and one function per subcommand. [`Cli`] and its [`Command`]s are the top
//! level; a group's clap types stand beside the function that runs them, one file per group:
//! `model` (model, plan), `node`, `rig`, `tracker`, `participant` (init, protocol, participant,
//! schedule), `session`, `bystander`, `data` (sql, export, log), `replay`, `report` and `demo`;
//! the smoke run is here. Each turns its parsed arguments into typed configurations and calls
//! the library (`orchestrator`, `study`, `rig`).

// Commands print through these instead of `println!`, which panics when stdout is a closed pipe
// (`telestudy sql … | head`): the error reaches `main`, which ends quietly (exit 0, as ripgrep does).
macro_rules! outln {
    ($($arg:tt)*) => { $crate::commands::write_out(format_args!("{}\n", format_args!($($arg)*)))? };
}
macro_rules! out {
    ($($arg:tt)*) => { $crate::commands::write_out(format_args!($($arg)*))? };
}
// A session's progress and prompts: a viewer that went away does not stop the session.
macro_rules! say {
    ($($arg:tt)*) => {{
        let _ = $crate::commands::write_out(format_args!("{}\n", format_args!($($arg)*)));
    }};
}

mod bystander;
mod data;
mod demo;
mod model;
mod node;
mod participant;
mod power;
mod replay;
mod report;
mod rig;
mod session;
mod tracker;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use planner::{Controller, Gain};

use ::rig::clock::{Clock, WallClock};

use crate::cli::{
    channel_regex, parse_controller, positive_scale, positive_seconds, seconds, DbArg,
};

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
        command: model::ModelCommand,
    },
    /// Run one node of the rig.
    Node {
        #[command(subcommand)]
        node: node::NodeCommand,
    },
    /// The depth camera: the marker to print, the camera's calibration, recordings.
    Tracker {
        #[command(subcommand)]
        command: tracker::TrackerCommand,
    },
    /// The rig as a whole: start it, watch the bus, run trials without the orchestrator.
    Rig {
        #[command(subcommand)]
        command: rig::RigCommand,
    },
    /// Plan JSON problems from stdin (one per line), one JSON answer per line on stdout: each
    /// problem on its own, with the global multistart (the lowest objective found).
    Plan {
        #[command(flatten)]
        planner: model::PlannerArgs,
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
        command: participant::ProtocolCommand,
    },
    /// Enrol and list participants (pseudonymous codes only).
    Participant {
        #[command(subcommand)]
        command: participant::ParticipantCommand,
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
        command: session::SessionCommand,
    },
    /// Run a bystander's ranking session.
    Bystander {
        #[command(subcommand)]
        command: bystander::BystanderCommand,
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
        command: data::LogCommand,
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
        #[arg(long, value_enum, default_value_t = report::ReportFormat::Text)]
        format: report::ReportFormat,
        /// One-sided p-values (the paper's convention in Table II); default two-sided.
        #[arg(long)]
        one_sided: bool,
        /// The rank tests' blocks: each evaluator's mean ranks (the design's unit), or each
        /// ranking (counts one person's rankings as independent: for comparison only).
        #[arg(long, value_enum, default_value_t = orchestrator::report::RankUnit::Evaluator)]
        unit: orchestrator::report::RankUnit,
        /// The published values of Tables I-VIII beside ours, for a replication.
        #[arg(long)]
        paper: bool,
        /// Also draw the figures (PNG) into this new directory.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// How many operators and bystanders a study needs: the power of every test of the
    /// report, by simulating the design from a pilot's effects or the paper's.
    Power {
        #[command(flatten)]
        args: power::PowerArgs,
    },
    /// The whole simulated study: operators, their questionnaires, bystanders' rankings.
    Demo {
        #[command(flatten)]
        db: DbArg,
        #[command(flatten)]
        args: demo::DemoArgs,
    },
}

/// Standard output was closed under us: not a failure of the command.
#[derive(Debug, thiserror::Error)]
#[error("standard output was closed")]
pub struct StdoutClosed;

/// Write to stdout and flush; a closed pipe becomes [`StdoutClosed`].
pub fn write_out(args: std::fmt::Arguments) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut o = std::io::stdout().lock();
    match o.write_fmt(args).and_then(|()| o.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
        r => Ok(r.context("writing to standard output")?),
    }
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Smoke { lcm_url, timeout } => smoke(lcm_url, timeout),
        Command::Model { command } => model::run(command),
        Command::Plan { planner } => model::plan(&planner),
        Command::Node { node } => node::run(node),
        Command::Rig { command } => rig::run(command),
        Command::Tracker { command } => tracker::run(command),
        Command::Init { db, protocol } => participant::init(&db, protocol.as_deref()),
        Command::Protocol { command } => participant::protocol(command),
        Command::Participant { command } => participant::run(command),
        Command::Schedule { db, participants } => participant::schedule_preview(&db, participants),
        Command::Session { command } => session::run(command),
        Command::Bystander { command } => bystander::run(command),
        Command::Sql {
            db,
            statement,
            csv,
            json,
        } => data::sql(&db, &statement, csv, json),
        Command::Export { db, csv } => data::export(&db, &csv),
        Command::Replay {
            db,
            trial,
            replan,
            controller,
            gain,
            frames,
            ..
        } if replan || controller.is_some() || gain.is_some() || frames => {
            replay::replan(&db, trial, controller, gain, frames)
        }
        Command::Replay {
            db,
            trial,
            speed,
            max,
            start_offset,
            channels,
            lcm_url,
            repeat,
            paused,
            tui,
            keys,
            to_live_arm,
            ..
        } => replay::run(
            &db,
            tui.then_some(keys),
            orchestrator::replay::ReplayConfig {
                trial,
                pace: if max {
                    orchestrator::replay::Pace::Max
                } else {
                    orchestrator::replay::Pace::Speed(speed)
                },
                start_offset: Duration::from_secs_f64(start_offset),
                channels,
                url: lcm_url,
                repeat,
                paused,
                to_live_arm,
            },
        ),
        Command::Report {
            db,
            format,
            one_sided,
            unit,
            paper,
            plots,
        } => report::run(&db, format, one_sided, unit, paper, plots.as_deref()),
        Command::Log { command } => data::log(command),
        Command::Power { args } => power::run(args),
        Command::Demo { db, args } => demo::run(&db, args),
    }
}

fn smoke(url: Option<lcm::Url>, timeout: f64) -> anyhow::Result<()> {
    let cfg = orchestrator::planning::smoke::SmokeConfig {
        url,
        timeout: Duration::from_secs_f64(timeout),
    };
    let report = orchestrator::planning::smoke::run(&cfg, WallClock.now_utime())?;
    out!("{}", report.render());
    anyhow::ensure!(
        report.decode_errors() == 0,
        "{} catalogue messages did not decode",
        report.decode_errors()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use ::rig::topology::{NodeSpec, TrackerSource};

    use super::*;

    /// Every node of the rig's topology, as `rig up` starts it, parses back into its own spec:
    /// the command lines the topology writes and the CLI that reads them agree.
    #[test]
    fn every_topology_command_line_parses_back_into_its_spec() {
        let mut t = ::rig::topology::Topology::sim(42, 45.0);
        // And the settings the simulated rig leaves at their defaults.
        t.nodes.extend([
            NodeSpec::Planner {
                model: Some("robot model.json".into()),
                human_model: Some("human.json".into()),
                stale_after: Duration::from_millis(150),
                heartbeat: Duration::from_millis(250),
                heartbeats: Some(3),
                search: planner::Search::Local,
            },
            NodeSpec::Tracker {
                source: TrackerSource::Landmarks,
                rate_hz: 60.0,
            },
            NodeSpec::Tracker {
                source: TrackerSource::Sim {
                    participant_seed: 7,
                    hand_in_view: true,
                },
                rate_hz: 20.0,
            },
            NodeSpec::Tracker {
                source: TrackerSource::Camera {
                    input: "realsense".into(),
                    calibration: "camera.toml".into(),
                },
                rate_hz: 30.0,
            },
            NodeSpec::Mico {
                status_hz: 12.5,
                watchdog: Duration::from_millis(300),
                arm: ::rig::topology::Arm::Kinova {
                    sdk: std::env::temp_dir().canonicalize().unwrap(),
                    base_yaw_deg: -90.0,
                    feed: ::rig::kinova_arm::Feed::Velocity,
                },
            },
        ]);
        for (child, want) in t.children(&[]).iter().zip(&t.nodes) {
            let argv = std::iter::once("telestudy".to_string()).chain(child.args.clone());
            let Command::Node { node } = Cli::try_parse_from(argv).unwrap().command else {
                panic!("{:?} is not a node command", child.args);
            };
            assert_eq!(&super::node::spec(node).unwrap().1, want, "{}", child.name);
        }
    }
}
