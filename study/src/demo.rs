//! `telestudy demo`: the whole simulated study into a database. Operators run in lockstep
//! (virtual time), `jobs` at a time, sharing one message writer; then the bystander sets are
//! drawn and every simulated evaluator ranks them. A demo database is resumable: run it again
//! and it continues where it stopped (or, complete, reports). It never writes into a database
//! that holds a real study unless told to (`--into-study`).

use std::path::Path;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use store::{Access, NewParticipant, NewStudy, Role, Store, StudyKind};

use crate::bystander::{self, BystanderDriver};
use crate::lock::DbLock;
use crate::logger::LogWriter;
use crate::protocol::Protocol;
use crate::schedule::schedule;
use crate::session::{self, Driver, Progress, Rig, SessionError, SessionSetup};

#[derive(Debug, Clone)]
pub struct DemoConfig {
    pub operators: u32,
    pub bystanders: u32,
    pub seed: u64,
    pub jobs: usize,
    /// Add simulated participants to a database holding a real study.
    pub into_study: bool,
    /// Progress bars (on a terminal).
    pub progress: bool,
    /// The protocol rehearsed (the paper's by default); the demo sets its seed and evaluators.
    pub protocol: Protocol,
    /// A console watching: the first job's sessions keep it up to date, and say whose.
    pub watch: Option<Watch>,
}

/// What a console watching the demo sees: the session of the operator in `who`.
#[derive(Debug, Clone, Default)]
pub struct Watch {
    pub live: Arc<Mutex<crate::live::Live>>,
    pub who: Arc<Mutex<Option<String>>>,
}

/// What the demo did.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoReport {
    pub resumed: bool,
    pub operators: u32,
    pub bystanders: u32,
    pub sets: usize,
    pub messages: u64,
    pub dropped: u64,
    /// Counted lost before the log (0 in lockstep, where memq:// delivers everything; counted
    /// all the same).
    pub lost: u64,
}

/// The demo's protocol: the one rehearsed, with the demo's seed and number of evaluators.
pub fn protocol(c: &DemoConfig) -> Protocol {
    let mut p = c.protocol.clone();
    p.study.seed = c.seed;
    p.study.name = format!("{} (simulated)", p.study.name);
    p.bystanders.evaluators = c.bystanders;
    p
}

fn code(role: Role, position: u32) -> String {
    match role {
        Role::Operator => format!("SIM-P{:02}", position + 1),
        Role::Bystander => format!("SIM-B{:02}", position + 1),
    }
}

/// Runs (or resumes) the demo into `db`.
pub fn run(
    db: &Path,
    c: &DemoConfig,
    planner: &planner::Planner,
    utime: i64,
) -> Result<DemoReport, SessionError> {
    let _lock = DbLock::acquire(db, "telestudy demo")?;
    let store = Store::open(db, Access::Create)?;
    let p = protocol(c);
    let resumed = match store.study()? {
        None => {
            store.init_study(&NewStudy {
                name: p.study.name.clone(),
                kind: StudyKind::Demo,
                seed: p.study.seed,
                protocol_toml: p.to_toml(),
                protocol_json: p.to_json(),
                items: p.likert_items(),
                created_utime: utime,
            })?;
            false
        }
        Some(s) if s.kind == StudyKind::Demo && s.protocol_json == p.to_json() => true,
        Some(s) if s.kind == StudyKind::Demo => {
            return Err(SessionError::Refused(format!(
                "{} holds a demo with other settings (seed {}); use another --db, or the same --seed, --bystanders and --protocol",
                db.display(),
                s.seed
            )))
        }
        Some(s) if !c.into_study => {
            return Err(SessionError::Refused(format!(
                "{} holds the study \"{}\"; the demo never writes into a study unless told to \
                 (--into-study adds simulated participants to it): use another --db",
                db.display(),
                s.name
            )))
        }
        Some(_) => true,
    };
    let p = session::frozen_protocol(&store)?;
    // Enrol whoever is missing (a resumed demo has them already).
    for (role, n) in [
        (Role::Operator, c.operators),
        (Role::Bystander, c.bystanders),
    ] {
        for i in 0..n {
            let code = code(role, i);
            if store.participant(&code)?.is_some() {
                continue;
            }
            let position = store.next_position(role)?;
            let blocks = if role == Role::Operator {
                schedule(&p, position)
            } else {
                Vec::new()
            };
            store.add_participant(
                &NewParticipant {
                    code,
                    role,
                    position,
                    gain: (role == Role::Operator).then(|| p.arbitration.gain.get()),
                    sim_seed: Some(
                        c.seed
                            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
                            .wrapping_add(u64::from(i) * 2 + u64::from(role == Role::Bystander)),
                    ),
                    enrolled_utime: utime,
                },
                &blocks,
            )?;
        }
    }
    // Any run a killed demo left running is aborted before the sessions resume.
    let takeover = store.begin_session(
        store
            .participants()?
            .first()
            .map(|p| p.id)
            .ok_or_else(|| SessionError::Refused("no participants".into()))?,
        store::SessionMode::Lockstep,
        "demo",
        std::process::id(),
        utime,
    )?;
    store.take_over(takeover, utime)?;
    store.end_session(takeover, "takeover", utime)?;

    let operators: Vec<store::ParticipantRow> = store
        .participants()?
        .into_iter()
        .filter(|x| x.role == Role::Operator && x.committed < x.planned)
        .collect();
    let multi = MultiProgress::with_draw_target(if c.progress {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let style = ProgressStyle::with_template("{prefix:>9} [{bar:30}] {pos:>3}/{len} trials {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    let writer = LogWriter::start(db, 1 << 16)?;
    let queue = Arc::new(Mutex::new(operators.into_iter()));
    let totals = Arc::new(Mutex::new((0u64, 0u64, 0u64)));
    let errors: Arc<Mutex<Vec<SessionError>>> = Arc::default();
    std::thread::scope(|scope| {
        for job in 0..c.jobs.max(1) {
            let watch = c.watch.as_ref().filter(|_| job == 0);
            let (queue, totals, errors, writer, multi, style) = (
                Arc::clone(&queue),
                Arc::clone(&totals),
                Arc::clone(&errors),
                &writer,
                &multi,
                &style,
            );
            scope.spawn(move || loop {
                let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
                let Some(op) = next else { break };
                let bar = multi.add(ProgressBar::new(u64::from(op.planned + 12)));
                bar.set_style(style.clone());
                bar.set_prefix(op.code.clone());
                let (tx, rx) = mpsc::channel();
                let bar2 = bar.clone();
                let watcher = std::thread::spawn(move || {
                    for pr in rx {
                        match pr {
                            Progress::Committed { .. } => bar2.inc(1),
                            Progress::Ended { outcome, .. } => bar2.set_message(outcome.name()),
                            _ => {}
                        }
                    }
                });
                if let Some(w) = watch {
                    *w.who.lock().unwrap_or_else(|e| e.into_inner()) = Some(op.code.clone());
                }
                let r = session::run(SessionSetup {
                    db,
                    participant: &op.code,
                    rig: Rig::Lockstep,
                    driver: Driver::Auto,
                    progress: Some(tx),
                    planner: Some(planner.clone()),
                    writer: Some(writer),
                    lock: false,
                    exe: None,
                    live: watch.map(|w| Arc::clone(&w.live)),
                    rig_log: None,
                });
                let _ = watcher.join();
                bar.finish_with_message("done");
                match r {
                    Ok(s) => {
                        let mut t = totals.lock().unwrap_or_else(|e| e.into_inner());
                        t.0 += s.messages;
                        t.1 += s.dropped;
                        t.2 += s.lost;
                    }
                    Err(e) => errors.lock().unwrap_or_else(|e| e.into_inner()).push(e),
                }
            });
        }
    });
    writer.finish()?;
    if let Some(e) = errors
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .drain(..)
        .next()
    {
        return Err(e);
    }
    let sets = bystander::ensure_sets(&store, &p)?;
    let bystanders: Vec<store::ParticipantRow> = store
        .participants()?
        .into_iter()
        .filter(|x| x.role == Role::Bystander)
        .collect();
    let bar = multi.add(ProgressBar::new(bystanders.len() as u64));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>9} [{bar:30}] {pos:>3}/{len} evaluators")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix("bystanders");
    for b in &bystanders {
        bystander::run(db, &b.code, BystanderDriver::Auto, false, |_, _| {})?;
        bar.inc(1);
    }
    bar.finish();
    let (messages, dropped, lost) = *totals.lock().unwrap_or_else(|e| e.into_inner());
    store.checkpoint()?;
    Ok(DemoReport {
        resumed,
        operators: c.operators,
        bystanders: c.bystanders,
        sets,
        messages,
        dropped,
        lost,
    })
}
