//! An operator's session: the [`Engine`] as a rig node ([`SessionNode`]), driven by the `--auto`
//! pilot or by commands (the line console, the terminal UI), logging every message, on one of
//! four rigs: nodes already on the LAN (`Live`), the simulated rig's nodes already on the LAN
//! (`Remote`), the simulated rig as child processes (`Sim`), or the simulated rig in this
//! process in virtual time (`Lockstep`).
//!
//! Resume: a session continues at the participant's first trial not committed; a run left
//! `running` by an orchestrator that died is marked aborted (its messages stay) and the trial
//! runs again. The database lock ([`crate::lock`]) keeps a second orchestrator out.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use lcmtypes::channels::CATALOGUE;
use planner::{Gain, Hand, Planner, Scene, Schema};
use rig::clock::{micros, Clock, ManualClock};
use rig::role::Role;
use rig::topology::Topology;
use store::{Access, ParticipantRow, SessionMode, Store};

use crate::engine::{Command, Engine, Rules};
use crate::lock::DbLock;
use crate::logger::{Backpressure, LogSink, LogWriter};
use crate::protocol::Protocol;

mod node;

pub use node::{Pilot, Progress, SessionNode, StoreRecorder};

/// Which rig a session runs on.
#[derive(Debug, Clone, PartialEq)]
pub enum Rig {
    /// The simulated rig in this process, virtual time.
    Lockstep,
    /// The simulated rig as child processes over LCM.
    Sim {
        url: Option<lcm::Url>,
        time_scale: f64,
    },
    /// Nodes already on the LAN.
    Live { url: Option<lcm::Url> },
    /// The simulated rig's nodes already on the LAN (`rig up --sim` or `node …` on other
    /// hosts): the simulated world judges, the simulated operator may answer, and this
    /// process starts no node. Their scaled clocks must share `epoch` (µs since the epoch).
    Remote {
        url: Option<lcm::Url>,
        time_scale: f64,
        epoch: Option<i64>,
    },
}

/// How a session is driven.
pub enum Driver {
    /// The simulated operator answers; trials start by themselves.
    Auto,
    /// Commands from a console or the terminal UI.
    Commands(Receiver<Command>),
}

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error(transparent)]
    Lock(#[from] crate::lock::LockError),
    #[error("the study's protocol in the database does not parse")]
    Protocol(#[source] crate::protocol::ProtocolError),
    #[error("{0}")]
    Refused(String),
    #[error("the rig")]
    Topology(#[from] rig::topology::TopologyError),
    #[error("the rig")]
    Lockstep(#[from] rig::bus::LockstepError),
    #[error("the rig")]
    Supervisor(#[from] rig::supervisor::SupervisorError),
    #[error("LCM")]
    Lcm(#[from] lcm::Error),
    #[error("the message log: {0}")]
    Log(String),
    #[error(transparent)]
    Url(#[from] lcm::UrlError),
}

/// The orchestrator hears every channel: on UDP multicast its socket gets a receive buffer of
/// `recv_buf_size` bytes ([`RECV_BUF_SIZE`] in sessions) unless the URL says otherwise (the
/// kernel caps it at net.core.rmem_max), so bursts wait in the socket instead of being lost.
pub fn listening_url(
    url: Option<&lcm::Url>,
    recv_buf_size: u32,
) -> Result<lcm::Url, lcm::UrlError> {
    let u = lcm::Url::effective(url)?;
    Ok(if u.as_str().starts_with("udpm://") {
        u.with_default_option("recv_buf_size", &recv_buf_size.to_string())
    } else {
        u
    })
}

/// Bytes; see [`listening_url`].
pub const RECV_BUF_SIZE: u32 = 4 << 20;

/// The study's protocol as frozen in `store`.
pub fn frozen_protocol(store: &Store) -> Result<Protocol, SessionError> {
    let study = store.study()?.ok_or_else(|| {
        SessionError::Refused(format!(
            "{} holds no study: run `telestudy init` first",
            store.path().display()
        ))
    })?;
    let p: Protocol = serde_json::from_str(&study.protocol_json)
        .map_err(|e| SessionError::Protocol(crate::protocol::ProtocolError::Toml(e.to_string())))?;
    Ok(p)
}

/// The simulated operator of a participant: its own seed, or one drawn from the study's seed
/// and the participant's position.
pub fn sim_seed(protocol: &Protocol, p: &ParticipantRow) -> u64 {
    p.sim_seed.unwrap_or_else(|| {
        protocol
            .study
            .seed
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .wrapping_add(u64::from(p.position) + 1)
    })
}

/// What a finished session did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionSummary {
    pub committed: u32,
    pub remaining: usize,
    pub aborted_on_takeover: usize,
    pub messages: u64,
    pub dropped: u64,
    /// Published but never received (sequence gaps, heartbeats' counts).
    pub lost: u64,
    /// Datagrams the listening socket dropped; `None` without a socket (lockstep).
    pub socket_overflow: Option<u64>,
    /// Nodes whose clock was off from this host's beyond `rig::check::MAX_CLOCK_SKEW_MS`,
    /// with how far (µs ahead; negative: behind): see [`clocks_off`].
    pub clocks_off: Vec<(String, i64)>,
}

impl SessionSummary {
    /// "clock: tracker was 79.1 ms ahead of this host, …", if a node's clock was off.
    pub fn clock_line(&self) -> Option<String> {
        (!self.clocks_off.is_empty()).then(|| {
            let each: Vec<String> = self
                .clocks_off
                .iter()
                .map(|(node, us)| {
                    let ms = *us as f64 / 1000.0;
                    let way = if ms >= 0.0 { "ahead of" } else { "behind" };
                    format!("{node} was {:.1} ms {way} this host", ms.abs())
                })
                .collect();
            format!(
                "clock: {} (beyond ± {} ms: its utimes in the log, and what the planner judged \
                 stale, are off by as much; see log_nodes.clock_ahead_us)",
                each.join(", "),
                rig::check::MAX_CLOCK_SKEW_MS
            )
        })
    }

    /// "N messages logged (D dropped, L lost[; the socket overflowed O times])".
    pub fn log_line(&self) -> String {
        format!(
            "{} messages logged ({} dropped, {} lost{})",
            self.messages,
            self.dropped,
            self.lost,
            match self.socket_overflow {
                Some(o) => format!("; the socket overflowed {o} times"),
                None => String::new(),
            }
        )
    }
}

/// A session listening over LCM: every catalogue message it hears logged as liblcm delivers
/// it, from one subscription with no queue bound (liblcm's default of 30 silently drops what
/// a busy listener has not dispatched yet), tagged with the run the node says is under way;
/// and the socket's overflow count from the start.
struct Listening {
    _everything: lcm::Subscription,
    /// The run under way (0: none), kept by the node.
    run: Arc<AtomicI64>,
    overflow_before: Option<u64>,
}

impl Listening {
    fn start(
        lcm: &lcm::Lcm,
        sink: &Arc<LogSink>,
        clock: &Arc<dyn Clock>,
        node: &mut SessionNode,
    ) -> Result<Listening, lcm::Error> {
        let run = Arc::new(AtomicI64::new(0));
        let (log, clock, tag) = (Arc::clone(sink), Arc::clone(clock), Arc::clone(&run));
        // The catalogue's channels, as the session node hears them (foreign traffic on the
        // group is not the study's).
        let channels: Vec<&str> = CATALOGUE.iter().map(|(c, _)| *c).collect();
        let sub = lcm.subscribe_raw(&channels.join("|"), move |m| {
            let r = tag.load(Ordering::SeqCst);
            // Stamped when it arrived (liblcm's receive time on the session's clock), not when
            // dispatched: the nodes' clock figures would count a busy session's lag as delay.
            let recv = rig::clock::arrival(&*clock, m.recv_utime, clock.now_utime());
            log.log(&m.channel, &m.data, recv, (r > 0).then_some(r));
        })?;
        sub.set_queue_capacity(0)?;
        node.log_outside(Arc::clone(&run));
        Ok(Listening {
            _everything: sub,
            run,
            // After subscribing: liblcm opens its socket then.
            overflow_before: lcm.socket_drops(),
        })
    }

    /// What arrives from now on belongs to no trial, whatever the node left behind.
    fn node_stopped(&self) {
        self.run.store(0, Ordering::SeqCst);
    }

    /// Drains until the farewells of `nodes` ([`drain_farewells`]); then what the socket
    /// dropped during the session.
    fn finish(
        self,
        lcm: &lcm::Lcm,
        sink: &LogSink,
        nodes: &[String],
    ) -> (Result<(), lcm::Error>, Option<u64>) {
        let drained = drain_farewells(lcm, sink, nodes);
        let overflow = lcm
            .socket_drops()
            .map(|d| d.saturating_sub(self.overflow_before.unwrap_or(0)));
        (drained, overflow)
    }
}

/// After the session node has stopped: dispatches what is still on its way until each of
/// `nodes` has said farewell (`Sim`: the rig's children and the orchestrator itself; `Live`:
/// the orchestrator's own farewell heard back, since the LAN's nodes stay up), or until nothing
/// has arrived for [`DRAIN_QUIET`], and never longer than [`DRAIN_LIMIT`] (other traffic may
/// share the bus). Everything a node published before its farewell is then in the log or
/// counted lost.
fn drain_farewells(lcm: &lcm::Lcm, sink: &LogSink, nodes: &[String]) -> Result<(), lcm::Error> {
    let started = std::time::Instant::now();
    let mut quiet_since = started;
    loop {
        let done = sink.ledger(|l| nodes.iter().all(|n| l.said_farewell(n)));
        if done || quiet_since.elapsed() >= DRAIN_QUIET || started.elapsed() >= DRAIN_LIMIT {
            return Ok(());
        }
        if lcm.handle_timeout(Duration::from_millis(100))? {
            quiet_since = std::time::Instant::now();
        }
    }
}

/// The nodes whose clock was off beyond the bound, with how far. An estimate is the node's
/// lead less a delay (`ClockOffset`), so the session's most is the surest: above the bound
/// the node was ahead whatever the delays; below minus the bound it was behind even in the
/// window of least delay. (The least is a delay spike as often as a clock: a LAN busy for a
/// moment is not a clock off.)
fn clocks_off(nodes: &[store::NodeLoss]) -> Vec<(String, i64)> {
    let bound = (rig::check::MAX_CLOCK_SKEW_MS * 1000.0) as i64;
    nodes
        .iter()
        .filter_map(|n| {
            let most = n.clock_ahead_most_us?;
            (most.abs() > bound).then(|| (n.node.clone(), most))
        })
        .collect()
}

/// How long the drain waits for a farewell on a silent bus.
const DRAIN_QUIET: Duration = Duration::from_secs(3);
/// How long the drain waits at most.
const DRAIN_LIMIT: Duration = Duration::from_secs(10);

/// Everything a session needs.
pub struct SessionSetup<'a> {
    pub db: &'a Path,
    pub participant: &'a str,
    pub rig: Rig,
    pub driver: Driver,
    pub progress: Option<Sender<Progress>>,
    /// The planner (lockstep: in this process).
    pub planner: Option<Planner>,
    /// A shared message writer (the demo's); else the session starts its own.
    pub writer: Option<&'a LogWriter>,
    /// Take the database lock (the demo holds it for all its sessions).
    pub lock: bool,
    /// The `telestudy` binary, for `Rig::Sim`'s children.
    pub exe: Option<PathBuf>,
    /// A console's picture of the session, kept up to date.
    pub live: Option<Arc<std::sync::Mutex<crate::live::Live>>>,
    /// Where `Rig::Sim` writes its children's stderr and its own reports (default: stderr), for
    /// a console that owns the terminal.
    pub rig_log: Option<PathBuf>,
}

/// Runs an operator's session to its end (or until stopped).
pub fn run(setup: SessionSetup<'_>) -> Result<SessionSummary, SessionError> {
    let SessionSetup {
        db,
        participant,
        rig,
        driver,
        progress,
        planner,
        writer,
        lock,
        exe,
        live,
        rig_log,
    } = setup;
    let _lock = if lock {
        Some(DbLock::acquire(db, &format!("session {participant}"))?)
    } else {
        None
    };
    let store = Store::open(db, Access::Existing)?;
    let protocol = frozen_protocol(&store)?;
    let p = store.participant(participant)?.ok_or_else(|| {
        SessionError::Refused(format!(
            "no participant {participant}: enrol them with `telestudy participant add --role operator --code {participant}`"
        ))
    })?;
    if p.role != store::Role::Operator {
        return Err(SessionError::Refused(format!(
            "{participant} is a bystander: run `telestudy bystander run --evaluator {participant}`"
        )));
    }
    let plan = crate::engine::resume_plan(&store.schedule(p.id)?);
    let seed = sim_seed(&protocol, &p);
    let wall = rig::clock::WallClock.now_utime();
    let (mode, clock): (SessionMode, Arc<dyn Clock>) = match &rig {
        Rig::Lockstep => (
            SessionMode::Lockstep,
            Arc::new(ManualClock::new(rig::sim::EPOCH)),
        ),
        Rig::Sim { time_scale, .. } if *time_scale != 1.0 => (
            SessionMode::Sim,
            // The children get the same epoch, so every process agrees on the time.
            Arc::new(
                rig::clock::ScaledClock::new(wall, *time_scale)
                    .ok_or_else(|| SessionError::Refused("invalid time scale".into()))?,
            ),
        ),
        Rig::Sim { .. } => (SessionMode::Sim, Arc::new(rig::clock::WallClock)),
        Rig::Remote {
            time_scale, epoch, ..
        } if *time_scale != 1.0 || epoch.is_some() => (
            SessionMode::Sim,
            Arc::new(
                rig::clock::ScaledClock::new(epoch.unwrap_or(wall), *time_scale)
                    .ok_or_else(|| SessionError::Refused("invalid time scale".into()))?,
            ),
        ),
        Rig::Remote { .. } => (SessionMode::Sim, Arc::new(rig::clock::WallClock)),
        Rig::Live { .. } => (SessionMode::Live, Arc::new(rig::clock::WallClock)),
    };
    let now = clock.now_utime();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_default();
    let session_id = store.begin_session(p.id, mode, &host, std::process::id(), now)?;
    let aborted = if lock {
        store.take_over(session_id, now)?
    } else {
        Vec::new()
    };
    let own_writer = match writer {
        Some(_) => None,
        None => Some(LogWriter::start(db, 1 << 16)?),
    };
    let writer = writer.or(own_writer.as_ref()).expect("one of them");
    let backpressure = if rig == Rig::Lockstep {
        Backpressure::Block
    } else {
        Backpressure::Drop
    };
    let sink = Arc::new(writer.sink(session_id, backpressure));
    let rules = Rules {
        session: session_id.to_string(),
        participant: p.code.clone(),
        gain: p
            .gain
            .and_then(|g| Gain::new(g).ok())
            .unwrap_or(protocol.arbitration.gain),
        end_on_fall: protocol.trial.end_on_fall,
        max_attempts: protocol.trial.max_attempts,
        timeout: micros(protocol.timeout()),
        items: protocol.questionnaire.items.len(),
        points: protocol.questionnaire.points,
        world_decides: !matches!(rig, Rig::Live { .. }),
        repeat_control: (rig != Rig::Lockstep).then_some(rig::repeat::EVERY),
        scales: Schema::new(Hand::Mico3, &Scene::default()).scale,
    };
    let engine = Engine::new(
        rules,
        plan,
        StoreRecorder {
            store: Store::open(db, Access::Existing)?,
            session_id,
        },
    );
    // An experimenter at the console lives in wall-clock time: a lockstep rig they drive runs
    // at its pace, not as fast as it can (which is for --auto and the demo).
    let paced = matches!(driver, Driver::Commands(_));
    let (pilot, commands) = match driver {
        Driver::Auto => (Some(Pilot::new(&protocol, seed)), None),
        Driver::Commands(rx) => (None, Some(rx)),
    };
    let mut node = SessionNode::new(
        engine,
        Arc::clone(&sink),
        &protocol,
        pilot,
        commands,
        progress,
        now,
    );
    if let Some(shared) = live {
        node.show_to(shared);
    }
    node.done_if_nothing_to_run();
    let done = node.done_flag();
    // Datagrams the socket dropped during the session (over LCM).
    let mut overflow = None;
    let outcome = match rig {
        Rig::Lockstep => {
            let planner = planner.ok_or_else(|| SessionError::Refused("no planner".into()))?;
            let manual = Arc::new(ManualClock::new(rig::sim::EPOCH));
            let mut ls = Topology::sim(seed, 30.0)
                .with_search(protocol.planner.search)
                .lockstep((Role::Orchestrator, Box::new(node)), planner, manual)?;
            // The message log is the database's; the rig need not keep a copy.
            ls.keep_log = false;
            let mut t = rig::sim::EPOCH;
            let (step, wall0) = if paced {
                (50_000, Some(std::time::Instant::now()))
            } else {
                (1_000_000, None)
            };
            while !done.load(Ordering::SeqCst) {
                t += step;
                ls.run_until(t)?;
                if let Some(w) = wall0 {
                    let due = Duration::from_micros((t - rig::sim::EPOCH).unsigned_abs());
                    if let Some(wait) = due.checked_sub(w.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
            }
            Ok(())
        }
        Rig::Sim { url, time_scale } => {
            let lcm = lcm::Lcm::new(Some(listening_url(url.as_ref(), RECV_BUF_SIZE)?.as_str()))?;
            let stop = rig::supervisor::stop_on_signals()?;
            let mut shared = Vec::new();
            if let Some(u) = &url {
                shared.extend(["--lcm-url".to_string(), u.as_str().to_string()]);
            }
            if time_scale != 1.0 {
                shared.extend([
                    "--time-scale".to_string(),
                    time_scale.to_string(),
                    "--time-epoch".to_string(),
                    wall.to_string(),
                ]);
            }
            let cfg = rig::supervisor::SupervisorConfig {
                exe: exe.ok_or_else(|| SessionError::Refused("no telestudy binary".into()))?,
                children: Topology::sim(seed, 30.0)
                    .with_search(protocol.planner.search)
                    .children(&shared),
                duration: None,
                report_every: Duration::from_secs(2),
                silent_after: Duration::from_secs(3),
                start_timeout: Duration::from_secs(15),
                // The session's own children are watched by their heartbeats, not reaped: a
                // dead one aborts the trial (`rig up` is the supervisor that restarts).
                restarts: 0,
                child_stderr: rig_log.clone(),
            };
            // Listening from before the children start to their farewells: every message a
            // node reports having published is in the log or counted lost.
            let listening = Listening::start(&lcm, &sink, &clock, &mut node)?;
            let mut farewells: Vec<String> = cfg.children.iter().map(|c| c.name.clone()).collect();
            farewells.push(Role::Orchestrator.name().to_string());
            let mut err: Box<dyn std::io::Write> = match &rig_log {
                Some(path) => Box::new(
                    std::fs::OpenOptions::new()
                        .create(true)
                        .append(true)
                        .open(path)
                        .map_err(|e| SessionError::Refused(format!("{}: {e}", path.display())))?,
                ),
                None => Box::new(std::io::stderr()),
            };
            let children = rig::supervisor::Children::start(&cfg, &lcm, &stop, &mut *err)?;
            let stop_when = rig::bus::StopWhen {
                flag: Some(stop),
                parent_exits: false,
            };
            let result = rig::bus::run_process(&mut node, &lcm, clock.as_ref(), &stop_when);
            drop(node);
            listening.node_stopped();
            let stopped = children.stop(&mut *err);
            // liblcm's thread keeps reading while the children stop; take the rest.
            let (drained, dropped) = listening.finish(&lcm, &sink, &farewells);
            overflow = dropped;
            result
                .map_err(SessionError::from)
                .and(stopped.map_err(SessionError::from))
                .and(drained.map_err(SessionError::from))
        }
        Rig::Live { url } | Rig::Remote { url, .. } => {
            let lcm = lcm::Lcm::new(Some(listening_url(url.as_ref(), RECV_BUF_SIZE)?.as_str()))?;
            let stop_when = rig::bus::StopWhen {
                flag: Some(rig::supervisor::stop_on_signals()?),
                parent_exits: false,
            };
            let listening = Listening::start(&lcm, &sink, &clock, &mut node)?;
            let result = rig::bus::run_process(&mut node, &lcm, clock.as_ref(), &stop_when);
            drop(node);
            listening.node_stopped();
            let me = [Role::Orchestrator.name().to_string()];
            let (drained, dropped) = listening.finish(&lcm, &sink, &me);
            overflow = dropped;
            result
                .map_err(SessionError::from)
                .and(drained.map_err(SessionError::from))
        }
    };
    let logged = match sink.flush(overflow) {
        Ok(s) => s,
        // The writer stopped: its own error says why.
        Err(e) => {
            drop(sink);
            return Err(match own_writer.map(LogWriter::finish) {
                Some(Err(why)) => SessionError::Store(why),
                _ => SessionError::Log(e),
            });
        }
    };
    drop(sink);
    let end = clock.now_utime();
    let schedule = store.schedule(p.id)?;
    let remaining = schedule.iter().filter(|t| !t.committed).count();
    let reason = match (&outcome, remaining) {
        (Err(_), _) => "failed",
        (Ok(()), 0) => "completed",
        (Ok(()), _) => "quit",
    };
    store.end_session(session_id, reason, end)?;
    if let Some(w) = own_writer {
        w.finish()?;
    }
    outcome?;
    Ok(SessionSummary {
        committed: schedule.iter().filter(|t| t.committed).count() as u32,
        remaining,
        aborted_on_takeover: aborted.len(),
        clocks_off: clocks_off(&logged.nodes),
        messages: logged.logged,
        dropped: logged.dropped,
        lost: logged.lost,
        socket_overflow: logged.socket_overflow,
    })
}
