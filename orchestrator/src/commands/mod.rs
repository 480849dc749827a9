//! One function per subcommand: each turns its parsed arguments into typed configurations and
//! calls the library (`orchestrator`, `rig`).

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

mod model;
mod node;
mod rig;
mod study;

use std::time::Duration;

use anyhow::Context as _;

use ::rig::clock::{Clock, WallClock};

use crate::cli::Command;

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
        Command::Init { db, protocol } => study::init(&db, protocol.as_deref()),
        Command::Protocol { command } => study::protocol(command),
        Command::Participant { command } => study::participant(command),
        Command::Schedule { db, participants } => study::schedule_preview(&db, participants),
        Command::Session { command } => study::session(command),
        Command::Bystander { command } => study::bystander_run(command),
        Command::Sql {
            db,
            statement,
            csv,
            json,
        } => study::sql(&db, &statement, csv, json),
        Command::Export { db, csv } => study::export(&db, &csv),
        Command::Replay {
            db,
            trial,
            replan,
            controller,
            gain,
            frames,
            ..
        } if replan || controller.is_some() || gain.is_some() || frames => {
            study::replan(&db, trial, controller, gain, frames)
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
        } => study::replay(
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
            paper,
            plots,
        } => study::report(&db, format, one_sided, paper, plots.as_deref()),
        Command::Log { command } => study::log(command),
        Command::Demo { db, args } => study::demo_run(&db, args),
    }
}

fn smoke(url: Option<lcm::Url>, timeout: f64) -> anyhow::Result<()> {
    let cfg = orchestrator::smoke::SmokeConfig {
        url,
        timeout: Duration::from_secs_f64(timeout),
    };
    let report = orchestrator::smoke::run(&cfg, WallClock.now_utime())?;
    out!("{}", report.render());
    anyhow::ensure!(
        report.decode_errors() == 0,
        "{} catalogue messages did not decode",
        report.decode_errors()
    );
    Ok(())
}
