//! The study's commands: init, protocol, participants, schedule, sessions, bystanders, SQL,
//! export and the demo.

use std::io::BufRead;
use std::path::Path;
use std::sync::mpsc;

use anyhow::Context;
use orchestrator::{models, tables};
use planner::Hand;
use rig::clock::{Clock, WallClock};
use store::{Access, MessageScope, NewParticipant, NewStudy, Role, Store, StudyKind};
use study::bystander::{self, BystanderDriver};
use study::demo::{self, DemoConfig};
use study::engine::{self, LineError};
use study::lcmlog;
use study::protocol::Protocol;
use study::schedule::{preview, schedule};
use study::session::{self, Driver, Progress, Rig, SessionSetup};

use crate::cli::{
    BystanderCommand, ConsoleArgs, DbArg, DemoArgs, LogCommand, ParticipantCommand,
    ProtocolCommand, ProtocolFormat, ReportFormat, RoleArg, SessionCommand,
};

/// The protocol in `file` (its text and its meaning), or the paper's.
fn read_protocol(file: Option<&Path>) -> anyhow::Result<(String, Protocol)> {
    Ok(match file {
        Some(f) => {
            let text = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read the protocol {}", f.display()))?;
            let p = Protocol::from_toml(&text).with_context(|| f.display().to_string())?;
            (text, p)
        }
        None => (study::protocol::DEFAULT_TOML.to_string(), Protocol::paper()),
    })
}

pub fn init(db: &DbArg, protocol: Option<&Path>) -> anyhow::Result<()> {
    let (toml, p) = read_protocol(protocol)?;
    let store = Store::open(&db.path, Access::Create)?;
    let created = store.init_study(&NewStudy {
        name: p.study.name.clone(),
        kind: StudyKind::Study,
        seed: p.study.seed,
        protocol_toml: toml,
        protocol_json: p.to_json(),
        items: p.likert_items(),
        created_utime: WallClock.now_utime(),
    })?;
    if created {
        outln!(
            "initialised {}: \"{}\", {} blocks × {} tasks × {} trials per operator, {} questionnaire items",
            db.path.display(),
            p.study.name,
            p.design.blocks.len(),
            p.design.tasks.len(),
            p.design.trials_per_task,
            p.questionnaire.items.len()
        );
        outln!(
            "next: telestudy participant add --role operator --db {}",
            db.path.display()
        );
    } else {
        outln!(
            "{} already holds this study with this protocol: nothing to do",
            db.path.display()
        );
    }
    Ok(())
}

pub fn protocol(c: ProtocolCommand) -> anyhow::Result<()> {
    let ProtocolCommand::Show { db, file, format } = c;
    let (p, whence) = if let Some(f) = file {
        let text = std::fs::read_to_string(&f)
            .with_context(|| format!("cannot read the protocol {}", f.display()))?;
        (
            Protocol::from_toml(&text).with_context(|| f.display().to_string())?,
            format!("{} (checked)", f.display()),
        )
    } else if db.path.exists() {
        let store = Store::open(&db.path, Access::ReadOnly)?;
        (
            session::frozen_protocol(&store)?,
            format!("frozen in {}", db.path.display()),
        )
    } else {
        (Protocol::paper(), "the default (the paper's)".into())
    };
    match format {
        ProtocolFormat::Toml => {
            outln!("# protocol: {whence}");
            out!("{}", p.to_toml());
        }
        ProtocolFormat::Json => outln!("{}", p.to_json()),
    }
    Ok(())
}

pub fn participant(c: ParticipantCommand) -> anyhow::Result<()> {
    match c {
        ParticipantCommand::Add {
            db,
            role,
            code,
            gain,
        } => {
            let store = Store::open(&db.path, Access::Existing)?;
            let p = session::frozen_protocol(&store)?;
            let role = match role {
                RoleArg::Operator => Role::Operator,
                RoleArg::Bystander => Role::Bystander,
            };
            anyhow::ensure!(
                role == Role::Operator || gain.is_none(),
                "--gain is an operator's arbitration gain; bystanders have none"
            );
            let position = store.next_position(role)?;
            let code = match code {
                Some(c) => c,
                None => {
                    let prefix = if role == Role::Operator { "P" } else { "B" };
                    (position + 1..)
                        .map(|i| format!("{prefix}{i:02}"))
                        .find(|c| store.participant(c).ok().flatten().is_none())
                        .unwrap_or_default()
                }
            };
            let blocks = if role == Role::Operator {
                schedule(&p, position)
            } else {
                Vec::new()
            };
            let gain = (role == Role::Operator).then(|| gain.unwrap_or(p.arbitration.gain).get());
            store.add_participant(
                &NewParticipant {
                    code: code.clone(),
                    role,
                    position,
                    gain,
                    sim_seed: None,
                    enrolled_utime: WallClock.now_utime(),
                },
                &blocks,
            )?;
            let trials: usize = blocks.iter().map(|b| b.trials.len()).sum();
            outln!(
                "enrolled {code} as {} (position {position}{})",
                role.name(),
                if role == Role::Operator {
                    format!(", {trials} trials planned")
                } else {
                    String::new()
                }
            );
        }
        ParticipantCommand::List { db } => {
            let store = Store::open(&db.path, Access::ReadOnly)?;
            outln!(
                "{:<10} {:<10} {:>8} {:>6} {:>10}  enrolled",
                "code",
                "role",
                "position",
                "gain",
                "committed"
            );
            for p in store.participants()? {
                let progress = match p.role {
                    Role::Operator => format!("{}/{}", p.committed, p.planned),
                    Role::Bystander => {
                        let done = store.evaluator_progress(p.id)?;
                        format!("{}/{} sets", done.ranked.len(), done.sets)
                    }
                };
                outln!(
                    "{:<10} {:<10} {:>8} {:>6} {:>10}  {}",
                    p.code,
                    p.role.name(),
                    p.position,
                    p.gain.map_or("-".into(), |g| format!("{g}")),
                    progress,
                    p.enrolled_at
                );
            }
        }
    }
    Ok(())
}

pub fn schedule_preview(db: &DbArg, participants: u32) -> anyhow::Result<()> {
    let p = if db.path.exists() {
        session::frozen_protocol(&Store::open(&db.path, Access::ReadOnly)?)?
    } else {
        Protocol::paper()
    };
    out!("{}", preview(&p, participants));
    Ok(())
}

/// The full-screen console: asked for (no --line) and possible (a terminal both ways).
fn full_screen(a: &ConsoleArgs) -> bool {
    use std::io::IsTerminal;
    !a.line && std::io::stdin().is_terminal() && std::io::stdout().is_terminal()
}

/// The console's key bindings: the defaults, with a `--keys` file's `[keys]` over them.
fn keymap(a: &ConsoleArgs) -> anyhow::Result<tui::Keymap> {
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
    let Some(path) = &a.keys else {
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
    eprintln!("console: {}", study::engine::LINE_COMMANDS);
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

pub fn session(c: SessionCommand) -> anyhow::Result<()> {
    match c {
        SessionCommand::Run {
            db,
            participant,
            sim,
            lockstep,
            auto,
            time_scale,
            lcm_url,
            console: console_args,
        } => {
            anyhow::ensure!(
                !auto || sim,
                "--auto needs --sim: without the simulated world nobody judges the trials"
            );
            let rig = match (sim, lockstep) {
                (true, true) => Rig::Lockstep,
                (true, false) => Rig::Sim {
                    url: lcm_url,
                    time_scale,
                },
                (false, _) => {
                    anyhow::ensure!(time_scale == 1.0, "--time-scale is for simulations (--sim)");
                    Rig::Live { url: lcm_url }
                }
            };
            let planner = if rig == Rig::Lockstep {
                Some(models::load_planner(Hand::Mico3, None, None)?)
            } else {
                None
            };
            // A bad key file is an error on a terminal or not.
            let keys = keymap(&console_args)?;
            if !auto && full_screen(&console_args) {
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

pub fn bystander_run(c: BystanderCommand) -> anyhow::Result<()> {
    let BystanderCommand::Run {
        db,
        evaluator,
        auto,
        console: console_args,
    } = c;
    let keys = keymap(&console_args)?;
    if !auto && full_screen(&console_args) {
        let n = orchestrator::console::run_bystander(&db.path, &evaluator, keys)?;
        outln!("{evaluator}: {n} sets ranked");
        return Ok(());
    }
    let (driver, interactive) = if auto {
        (BystanderDriver::Auto, false)
    } else {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut orders = Vec::new();
            for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                let labels: Vec<char> = line.chars().filter(|c| c.is_ascii_alphabetic()).collect();
                if labels.is_empty() {
                    continue;
                }
                orders.push(labels);
                if orders.len() == 3 && tx.send(std::mem::take(&mut orders)).is_err() {
                    break;
                }
            }
        });
        (BystanderDriver::Commands(rx), true)
    };
    let n = bystander::run(&db.path, &evaluator, driver, true, |shown, criteria| {
        if interactive {
            say!("set {} — task: {}", shown.set_id, shown.task.name());
            for (label, m) in &shown.labelled {
                if let Some(g) = &m.grasp {
                    say!(
                        "  {label}: robot {:?}\n     hand  {:?}",
                        g.robot_features
                            .iter()
                            .map(|v| (v * 1000.0).round() / 1000.0)
                            .collect::<Vec<_>>(),
                        g.human_features
                            .iter()
                            .map(|v| (v * 1000.0).round() / 1000.0)
                            .collect::<Vec<_>>()
                    );
                }
            }
            for c in criteria {
                say!("  rank on {}: the labels best first (e.g. B A C)", c.name());
            }
        }
    })?;
    outln!("{evaluator}: {n} sets ranked");
    Ok(())
}

pub fn sql(db: &DbArg, statement: &str, csv: bool, json: bool) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let q = store.query_read_only(statement)?;
    let out = if csv {
        tables::csv(&q)
    } else if json {
        tables::json(&q)
    } else {
        tables::table(&q)
    };
    out!("{out}");
    Ok(())
}

/// `tui`: the console's replay view (with a `--keys` file, if given).
pub fn replay(
    db: &DbArg,
    tui: Option<Option<std::path::PathBuf>>,
    c: orchestrator::replay::ReplayConfig,
) -> anyhow::Result<()> {
    use orchestrator::replay::Control;
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let r = match tui {
        Some(keys) => {
            use std::io::IsTerminal;
            anyhow::ensure!(
                std::io::stdin().is_terminal() && std::io::stdout().is_terminal(),
                "--tui needs a terminal (both ways); without one, --paused takes commands on stdin"
            );
            let keys = keymap(&ConsoleArgs { line: false, keys })?;
            orchestrator::console::run_replay(&store, &c, keys)?
        }
        None => {
            let stop = ::rig::supervisor::stop_on_signals()?;
            // Paused, it takes commands from stdin, a line each.
            let controls = c.paused.then(|| {
                let (tx, rx) = mpsc::channel();
                std::thread::spawn(move || {
                    for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                        if !line.trim().is_empty() && tx.send(Control::parse(&line)).is_err() {
                            return;
                        }
                    }
                });
                rx
            });
            let mut first = true;
            orchestrator::replay::replay(&store, &c, &stop, controls, |r, refused| {
                if std::mem::take(&mut first) {
                    eprintln!(
                        "replay: p (pause/play) | s [N] (step N frames) | b [N] (back) | +S | -S \
                         (seek S s) | g S (go to S s) | faster | slower | speed X|max | q"
                    );
                }
                match refused {
                    Some(why) => say!("refused: {why}"),
                    None => say!("{}", r.status(std::time::Instant::now())),
                }
            })?
        }
    };
    outln!(
        "trial {} (run {}): {} messages published in {} pass{}",
        c.trial,
        r.run,
        r.published,
        r.passes,
        if r.passes == 1 { "" } else { "es" }
    );
    Ok(())
}

pub fn replan(
    db: &DbArg,
    trial: i64,
    controller: Option<planner::Controller>,
    gain: Option<planner::Gain>,
    frames: bool,
) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let planner = models::load_planner(Hand::Mico3, None, None)?;
    // A gain alone re-plans with the recorded controller: the first TRIAL_CONTROL says which.
    let with = match (controller, gain) {
        (None, None) => None,
        (c, g) => {
            let recorded = orchestrator::replan::replan(&store, planner.clone(), trial, None)?;
            let c = c
                .or(recorded.recorded_controller)
                .unwrap_or(planner::Controller::Knitro);
            Some((c, g.unwrap_or(planner::Gain::ONE)))
        }
    };
    let r = orchestrator::replan::replan(&store, planner, trial, with)?;
    out!("{}", r.render(frames));
    Ok(())
}

pub fn report(
    db: &DbArg,
    format: ReportFormat,
    one_sided: bool,
    paper: bool,
    plots: Option<&Path>,
) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let sided = if one_sided {
        orchestrator::report::Sided::One
    } else {
        orchestrator::report::Sided::Two
    };
    let mut r = orchestrator::report::report(&store, sided)?;
    if paper {
        r = r.with_paper();
    }
    // The figures first: a directory that exists is refused before anything is printed.
    let drawn = match plots {
        Some(dir) => orchestrator::report::plots::write(&r, dir)?,
        None => Vec::new(),
    };
    match format {
        ReportFormat::Text => out!("{}", r.render(sided)),
        ReportFormat::Markdown => out!("{}", r.markdown(sided)),
        ReportFormat::Json => outln!("{}", serde_json::to_string_pretty(&r)?),
        ReportFormat::Csv => out!("{}", r.csv(sided)),
    }
    for p in drawn {
        eprintln!("plot: {}", p.display());
    }
    Ok(())
}

pub fn export(db: &DbArg, dir: &Path) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    std::fs::create_dir(dir).with_context(|| {
        format!(
            "{}: cannot create the export directory (it must not exist: nothing is overwritten)",
            dir.display()
        )
    })?;
    for view in store::VIEWS {
        let q = store.view_rows(view)?;
        let path = dir.join(format!("{view}.csv"));
        models::write_new(&path, &tables::csv(&q))?;
        outln!("{}: {} rows", path.display(), q.rows.len());
    }
    Ok(())
}

pub fn demo_run(db: &DbArg, a: DemoArgs) -> anyhow::Result<()> {
    let DemoArgs {
        operators,
        bystanders,
        seed,
        jobs,
        into_study,
        protocol,
        tui,
    } = a;
    if tui {
        use std::io::IsTerminal;
        anyhow::ensure!(
            std::io::stdin().is_terminal() && std::io::stdout().is_terminal(),
            "--tui needs a terminal"
        );
    }
    let (_, base) = read_protocol(protocol.as_deref())?;
    let jobs = jobs.map_or_else(
        || std::thread::available_parallelism().map_or(2, |n| n.get()),
        |j| j as usize,
    );
    let planner = models::load_planner(Hand::Mico3, None, None)?;
    let t0 = std::time::Instant::now();
    let cfg = DemoConfig {
        operators,
        bystanders,
        seed,
        jobs,
        into_study,
        // Progress bars, unless the console owns the terminal.
        progress: !tui && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        protocol: base,
        watch: tui.then(demo::Watch::default),
    };
    eprintln!(
        "demo: {operators} simulated operators ({} at a time) and {bystanders} bystanders into {}",
        jobs.min(operators as usize).max(1),
        db.path.display()
    );
    let now = WallClock.now_utime();
    let r = match cfg.watch.clone() {
        Some(w) => orchestrator::console::watch_demo(&db.path, w, tui::Keymap::default(), || {
            demo::run(&db.path, &cfg, &planner, now)
        })??,
        None => demo::run(&db.path, &cfg, &planner, now)?,
    };
    let store = Store::open(&db.path, Access::ReadOnly)?;
    out!("{}", tables::summary(&store)?);
    let size = std::fs::metadata(&db.path).map(|m| m.len()).unwrap_or(0);
    outln!(
        "\n{} in {:.1} s: {} messages logged ({} dropped, {} lost), {} bystander sets; {:.0} MB{}",
        db.path.display(),
        t0.elapsed().as_secs_f64(),
        r.messages,
        r.dropped,
        r.lost,
        r.sets,
        size as f64 / 1e6,
        if r.resumed { " (resumed)" } else { "" }
    );
    let d = db.path.display();
    outln!("\nnext:");
    outln!("  telestudy sql --db {d} \"SELECT controller, task, avg(success), count(*) FROM trial_results WHERE training = 0 GROUP BY 1, 2\"");
    outln!("  telestudy export --db {d} --csv results/");
    outln!("  telestudy session status --db {d}");
    outln!("  telestudy participant list --db {d}");
    Ok(())
}

pub fn log(c: LogCommand) -> anyhow::Result<()> {
    match c {
        LogCommand::Import { db, file, session } => {
            let n = lcmlog::import(&db.path, session, &file)?;
            outln!("imported {n} messages into session {session}");
        }
        LogCommand::Export {
            db,
            out,
            trial,
            session,
            run,
        } => {
            let store = Store::open(&db.path, Access::ReadOnly)?;
            let run = match trial {
                Some(t) => Some(
                    store
                        .committed_run(t)?
                        .ok_or(orchestrator::replay::ReplayError::NoRun(t))?,
                ),
                None => run,
            };
            let scope = match (session, run) {
                (Some(s), _) => MessageScope::Session(s),
                (None, Some(r)) => MessageScope::Run(r),
                (None, None) => MessageScope::All,
            };
            let n = lcmlog::export(&store, scope, &out)?;
            outln!("wrote {n} messages to {}", out.display());
        }
        LogCommand::Bench {
            rates,
            seconds,
            lcm_url,
            lcm_logger,
            dir,
            recv_buf_size,
        } => {
            let url = session::listening_url(lcm_url.as_ref(), recv_buf_size)?;
            let cfg = lcmlog::BenchConfig {
                rates,
                seconds,
                url: Some(url),
                lcm_logger,
                dir: dir.unwrap_or_else(std::env::temp_dir),
                seed: 1,
            };
            eprintln!(
                "log bench: {seconds} s per rate, 100-300 B messages on {}, our writer beside lcm-logger",
                cfg.url.as_ref().map_or("", |u| u.as_str())
            );
            let rows = lcmlog::bench(&cfg, |r| {
                eprintln!(
                    "  {} msg/s: {} sent, {} stored, {} by lcm-logger",
                    r.rate, r.sent, r.stored, r.lcm_logger
                );
            })?;
            out!("{}", lcmlog::render(&rows));
            match rows.iter().filter(|r| r.zero_loss()).map(|r| r.rate).max() {
                Some(best) => {
                    outln!("sustained zero-loss rate into SQLite: at least {best} msg/s")
                }
                None => outln!("no rate was stored without loss"),
            }
            let behind = rows.iter().filter(|r| r.stored < r.lcm_logger).count();
            outln!(
                "rates where lcm-logger captured more than the writer stored: {behind} of {}",
                rows.len()
            );
        }
    }
    Ok(())
}
