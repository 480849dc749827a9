//! `telestudy session …`: an operator's session, driven by the full-screen console, the line
//! console (one command per line on stdin) or the `--auto` pilot; and how the sessions stand.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc;

use anyhow::Context;
use clap::Subcommand;
use orchestrator::planning::models;
use orchestrator::tables;
use planner::Hand;
use store::{Access, Store};
use study::engine::{self, LineError};
use study::session::{self, Driver, Progress, Rig, SessionSetup};

use crate::cli::{parse_code, positive_scale, DbArg};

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
        /// With --sim: the simulated rig's nodes already run on the LAN (`rig up --sim` or
        /// `node …` on the other hosts, with the same --time-scale and --time-epoch); start
        /// none here.
        #[arg(long, requires = "sim", conflicts_with = "lockstep")]
        remote: bool,
        /// Run time this many times faster than the wall clock (--sim).
        #[arg(long, default_value_t = 1.0, value_parser = positive_scale)]
        time_scale: f64,
        /// With --remote: the instant (µs since the epoch) the rig's scaled clocks agree on.
        #[arg(long, requires = "remote")]
        time_epoch: Option<i64>,
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// On a live rig: start without `rig check` first.
        #[arg(long)]
        skip_rig_check: bool,
        #[command(flatten)]
        console: ConsoleArgs,
    },
    /// How every operator's session stands.
    Status {
        #[command(flatten)]
        db: DbArg,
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

impl ConsoleArgs {
    /// The full-screen console: asked for (no --line) and possible (a terminal both ways).
    pub fn full_screen(&self) -> bool {
        use std::io::IsTerminal;
        !self.line && std::io::stdin().is_terminal() && std::io::stdout().is_terminal()
    }

    /// The console's key bindings: the defaults, with a `--keys` file's `[keys]` over them.
    pub fn keymap(&self) -> anyhow::Result<tui::Keymap> {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct KeyFile {
            keys: std::collections::BTreeMap<String, OneOrMany>,
        }
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum OneOrMany {
            One(String),
            Many(Vec<String>),
        }
        let Some(path) = &self.keys else {
            return Ok(tui::Keymap::default());
        };
        let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
        let f: KeyFile = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
        let overrides = f
            .keys
            .into_iter()
            .map(|(k, v)| match v {
                OneOrMany::One(s) => (k, vec![s]),
                OneOrMany::Many(v) => (k, v),
            })
            .collect();
        tui::Keymap::with_overrides(&overrides).with_context(|| format!("{}", path.display()))
    }
}

/// One line per event; trials are numbered from 1 in the participant's schedule.
fn print_progress(p: &Progress) {
    match p {
        Progress::Started {
            ord,
            block,
            controller,
            task,
            training,
        } => say!(
            "trial {}: block {} {} {}{}: started",
            ord + 1,
            block + 1,
            controller.name(),
            task.name(),
            if *training { " (training)" } else { "" }
        ),
        Progress::Ended {
            ord,
            outcome,
            experience,
        } => say!(
            "trial {}: {} after {:.1} s, {} attempts",
            ord + 1,
            outcome.name(),
            experience.duration_s,
            experience.attempts
        ),
        Progress::Committed { ord } => say!("trial {}: committed", ord + 1),
        Progress::Refused(why) => say!("refused: {why}"),
        Progress::Rig { missing } if missing.is_empty() => {
            say!("rig: every required node is present")
        }
        Progress::Rig { missing } => say!("rig: waiting for {}", missing.join(", ")),
        Progress::Done => say!("session complete"),
    }
}

/// The line console: one command per line on stdin (the grammar is the engine's).
fn console() -> mpsc::Receiver<engine::Command> {
    eprintln!("console: {}", engine::LINE_COMMANDS);
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines().map_while(Result::ok) {
            let cmd = match line.parse::<engine::Command>() {
                Ok(cmd) => cmd,
                Err(LineError::Empty) => continue,
                Err(e) => {
                    eprintln!("console: {e}");
                    continue;
                }
            };
            if tx.send(cmd).is_err() {
                return;
            }
        }
        // End of input (^D, or the pipe closed) ends the session as `quit` does.
        let _ = tx.send(engine::Command::Quit);
    });
    rx
}

/// `rig check` (expecting `required`) before the first trial on a live rig; on a failure, the
/// experimenter decides (one line on stdin: `y` goes on, anything else, or none, stops before
/// anything is recorded).
fn preflight(url: Option<lcm::Url>, required: Vec<String>) -> anyhow::Result<()> {
    use std::io::{BufRead as _, Write as _};
    eprintln!("rig check: hold a hand over the table, in the camera's view");
    let args = super::rig::CheckArgs {
        expect: required,
        ..super::rig::CheckArgs::on(url)
    };
    let lines = super::rig::check(&args)?;
    for l in &lines {
        outln!("{l}");
    }
    let failed = rig::check::failed(&lines);
    if failed.is_empty() {
        outln!("rig check: all {} checks passed", lines.len());
        return Ok(());
    }
    out!(
        "rig check: {} failed ({}). Run the session anyway? [y/N] ",
        failed.len(),
        failed.join(", ")
    );
    std::io::stdout().flush()?;
    let mut answer = String::new();
    std::io::stdin().lock().read_line(&mut answer)?;
    let answer = answer.trim();
    anyhow::ensure!(
        answer.eq_ignore_ascii_case("y") || answer.eq_ignore_ascii_case("yes"),
        "stopped before the session: rig check failed ({}); fix the rig, or pass --skip-rig-check",
        failed.join(", ")
    );
    Ok(())
}

pub fn run(c: SessionCommand) -> anyhow::Result<()> {
    match c {
        SessionCommand::Run {
            db,
            participant,
            sim,
            lockstep,
            remote,
            auto,
            time_scale,
            time_epoch,
            lcm_url,
            skip_rig_check,
            console: console_args,
        } => {
            anyhow::ensure!(
                !auto || sim,
                "--auto needs --sim: without the simulated world nobody judges the trials"
            );
            let rig = match (sim, lockstep) {
                (true, true) => Rig::Lockstep,
                (true, false) if remote => {
                    anyhow::ensure!(
                        time_scale == 1.0 || time_epoch.is_some(),
                        "--remote with --time-scale needs the rig's --time-epoch (the instant its \
                         scaled clocks agree on)"
                    );
                    Rig::Remote {
                        url: lcm_url,
                        time_scale,
                        epoch: time_epoch,
                    }
                }
                (true, false) => Rig::Sim {
                    url: lcm_url,
                    time_scale,
                },
                (false, _) => {
                    anyhow::ensure!(time_scale == 1.0, "--time-scale is for simulations (--sim)");
                    if !skip_rig_check {
                        // The nodes the study's frozen protocol requires (`[rig] required_nodes`).
                        let store = Store::open(&db.path, Access::ReadOnly)?;
                        let required = study::session::frozen_protocol(&store)?.rig.required_nodes;
                        drop(store);
                        preflight(lcm_url.clone(), required)?;
                    }
                    Rig::Live { url: lcm_url }
                }
            };
            let planner = if rig == Rig::Lockstep {
                Some(models::load_planner(Hand::Mico3, None, None)?)
            } else {
                None
            };
            // A bad key file is an error on a terminal or not.
            let keys = console_args.keymap()?;
            if !auto && console_args.full_screen() {
                let s = orchestrator::console::run_session(orchestrator::console::ConsoleSetup {
                    db: db.path.clone(),
                    participant: participant.clone(),
                    rig,
                    planner,
                    exe: Some(std::env::current_exe()?),
                    keys,
                })?;
                outln!(
                    "{participant}: {} trials committed, {} to go; {}",
                    s.committed,
                    s.remaining,
                    s.log_line()
                );
                return Ok(());
            }
            let driver = if auto {
                Driver::Auto
            } else {
                Driver::Commands(console())
            };
            let (tx, rx) = mpsc::channel();
            let printer = std::thread::spawn(move || {
                for p in rx {
                    print_progress(&p);
                }
            });
            let r = session::run(SessionSetup {
                db: &db.path,
                participant: &participant,
                rig,
                driver,
                progress: Some(tx),
                planner,
                writer: None,
                lock: true,
                exe: Some(std::env::current_exe()?),
                live: None,
                rig_log: None,
            });
            let _ = printer.join();
            let s = r?;
            if let Some(line) = s.clock_line() {
                outln!("{line}");
            }
            outln!(
                "{participant}: {} trials committed, {} to go; {}{}",
                s.committed,
                s.remaining,
                s.log_line(),
                if s.aborted_on_takeover > 0 {
                    format!(
                        "; {} run(s) a stopped orchestrator left were marked aborted",
                        s.aborted_on_takeover
                    )
                } else {
                    String::new()
                }
            );
            anyhow::ensure!(
                s.dropped == 0,
                "{} messages could not be logged (the writer fell behind); they are counted in log_stats",
                s.dropped
            );
        }
        SessionCommand::Status { db } => {
            let store = Store::open(&db.path, Access::ReadOnly)?;
            let q = store.session_status()?;
            out!("{}", tables::table(&q));
        }
    }
    Ok(())
}
