//! An operator's session: the [`Engine`] as a rig node ([`SessionNode`]), driven by the `--auto`
//! pilot or by commands (the line console, the terminal UI), logging every message, on one of
//! three rigs: nodes already on the LAN (`Live`), the simulated rig as child processes
//! (`Sim`), or the simulated rig in this process in virtual time (`Lockstep`).
//!
//! Resume: a session continues at the participant's first trial not committed; a run left
//! `running` by an orchestrator that died is marked aborted (its messages stay) and the trial
//! runs again. The database lock ([`crate::lock`]) keeps a second orchestrator out.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use lcmtypes::channels::CATALOGUE;
use planner::{Gain, Hand, Planner, Scene, Schema};
use rig::bus::Node;
use rig::clock::{micros, Clock, ManualClock};
use rig::monitor::BusMonitor;
use rig::node_core::NodeCore;
use rig::outbox::Outbox;
use rig::role::Role;
use rig::topology::Topology;
use rig::wire::NodeState;
use store::{Access, EventKind, ParticipantRow, RunCommit, SessionMode, Store};

use crate::engine::{Command, Engine, Experience, Recorder, Refused, Rules, State};
use crate::lock::DbLock;
use crate::logger::{Backpressure, LogSink, LogWriter};
use crate::participants::SimOperator;
use crate::protocol::{Polarity, Protocol};

/// Where the session's messages and commits go.
pub struct StoreRecorder {
    pub store: Store,
    pub session_id: i64,
}

impl Recorder for StoreRecorder {
    fn begin_run(
        &mut self,
        trial_id: i64,
        key: (planner::Controller, planner::Task, Gain),
        utime: i64,
    ) -> Result<i64, String> {
        self.store
            .begin_run(self.session_id, trial_id, key, utime)
            .map_err(|e| format!("{e:#}"))
    }

    fn abort_run(&mut self, run_id: i64, reason: &str, utime: i64) -> Result<(), String> {
        self.store
            .abort_run(run_id, reason, utime)
            .map_err(|e| format!("{e:#}"))
    }

    fn commit_run(&mut self, commit: &RunCommit) -> Result<(), String> {
        self.store.commit_run(commit).map_err(|e| format!("{e:#}"))
    }

    fn event(
        &mut self,
        run_id: Option<i64>,
        kind: EventKind,
        detail: &str,
        utime: i64,
    ) -> Result<(), String> {
        self.store
            .event(self.session_id, run_id, kind, detail, utime)
            .map_err(|e| format!("{e:#}"))
    }
}

/// What a session reports as it goes (printed by the CLI, shown by the UI and the demo).
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    Started {
        ord: u32,
        block: u32,
        controller: planner::Controller,
        task: planner::Task,
        training: bool,
    },
    Ended {
        ord: u32,
        outcome: store::Outcome,
        experience: Experience,
    },
    Committed {
        ord: u32,
    },
    Refused(String),
    /// The required nodes without a recent heartbeat changed (empty: all present).
    Rig {
        missing: Vec<String>,
    },
    Done,
}

/// The `--auto` pilot: starts trials after a pause, answers the questionnaire as the simulated
/// operator would. Both take a few seconds of rig time only: between trials nothing happens on
/// the rig (the hand is out of view), and every second of it is logged.
pub struct Pilot {
    operator: SimOperator,
    items: Vec<(String, Polarity)>,
    points: u8,
    next: Option<i64>,
    /// Between trials (the experimenter stands the cup, reads the next task out).
    pub pause: i64,
    /// To answer the questionnaire.
    pub answering: i64,
}

impl Pilot {
    pub fn new(protocol: &Protocol, sim_seed: u64) -> Pilot {
        Pilot {
            operator: SimOperator::for_participant(sim_seed),
            items: protocol
                .questionnaire
                .items
                .iter()
                .map(|i| (i.key.clone(), i.polarity))
                .collect(),
            points: protocol.questionnaire.points,
            next: None,
            pause: 2_000_000,
            answering: 4_000_000,
        }
    }
}

/// The engine as a node of the rig.
pub struct SessionNode {
    core: NodeCore,
    engine: Engine<StoreRecorder>,
    bus: BusMonitor,
    log: Arc<LogSink>,
    required: Vec<String>,
    heartbeat_timeout: i64,
    pilot: Option<Pilot>,
    commands: Option<Receiver<Command>>,
    progress: Option<Sender<Progress>>,
    /// How often commands are looked for, µs (live).
    poll: i64,
    next_poll: i64,
    last_state: State,
    last_missing: Option<Vec<String>>,
    done: Arc<AtomicBool>,
    /// What a console shows, refreshed every [`LIVE_EVERY`] µs.
    live: Option<LiveFeed>,
    /// Over LCM the session's catch-all subscription logs every message as liblcm delivers it
    /// (it needs the run under way: 0 = none); in lockstep the node logs what it is handed.
    logged_outside: Option<Arc<AtomicI64>>,
}

/// How often the console's picture of the session is refreshed, µs (10 Hz: a person reads no
/// faster, and the bus's rates are averaged over it).
const LIVE_EVERY: i64 = 100_000;

/// The session as a console sees it, shared with the console's thread.
struct LiveFeed {
    shared: Arc<std::sync::Mutex<crate::live::Live>>,
    latest: crate::live::Live,
    next: i64,
}

impl SessionNode {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        engine: Engine<StoreRecorder>,
        log: Arc<LogSink>,
        protocol: &Protocol,
        pilot: Option<Pilot>,
        commands: Option<Receiver<Command>>,
        progress: Option<Sender<Progress>>,
        now: i64,
    ) -> SessionNode {
        SessionNode {
            core: NodeCore::new(Role::Orchestrator.name(), now, Duration::from_secs(1)),
            engine,
            bus: BusMonitor::default(),
            log,
            required: protocol.rig.required_nodes.clone(),
            heartbeat_timeout: micros(Duration::from_secs_f64(protocol.rig.heartbeat_timeout_s)),
            pilot,
            commands,
            progress,
            poll: 20_000,
            next_poll: now,
            last_state: State::Ready,
            last_missing: None,
            done: Arc::default(),
            live: None,
            logged_outside: None,
        }
    }

    /// From now on messages are logged by the transport's own subscription, not by this node;
    /// it keeps `run` up to date with the run under way (0 between trials).
    pub fn log_outside(&mut self, run: Arc<AtomicI64>) {
        self.logged_outside = Some(run);
        self.share_run();
    }

    fn share_run(&self) {
        if let Some(run) = &self.logged_outside {
            run.store(self.engine.run_id().unwrap_or(0), Ordering::SeqCst);
        }
    }

    /// Keeps `shared` up to date with the session, for a console.
    pub fn show_to(&mut self, shared: Arc<std::sync::Mutex<crate::live::Live>>) {
        self.live = Some(LiveFeed {
            shared,
            latest: crate::live::Live::default(),
            next: 0,
        });
    }

    /// Refreshes the console's picture when due, or now with `force` (a state change: the
    /// session may end before the next wake).
    fn refresh_live(&mut self, now: i64, force: bool) {
        let missing = self.missing(now);
        let Some(f) = self.live.as_mut() else {
            return;
        };
        if now < f.next && !force {
            return;
        }
        f.next = now + LIVE_EVERY;
        let l = &mut f.latest;
        l.version += 1;
        l.now = now;
        l.state = Some(self.engine.state());
        l.paused = self.engine.paused();
        l.estop = self.engine.estop_engaged();
        l.committed = self.engine.committed();
        l.current = self.engine.current().cloned();
        l.trial = self.engine.progress().map(|(t, a)| (t, a as u32));
        l.missing = missing;
        l.bus = Some(self.bus.snapshot(now));
        l.lost = self.log.lost();
        let copy = l.clone();
        *f.shared.lock().unwrap_or_else(|e| e.into_inner()) = copy;
    }

    /// Set once the session is over.
    pub fn done_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.done)
    }

    pub fn engine(&self) -> &Engine<StoreRecorder> {
        &self.engine
    }

    /// Required nodes without a recent heartbeat (or that said they are stopping).
    pub fn missing(&self, now: i64) -> Vec<String> {
        self.required
            .iter()
            .filter(|n| {
                self.bus.node(n).is_none_or(|b| {
                    now.saturating_sub(b.recv_utime) > self.heartbeat_timeout
                        || b.state() == Some(NodeState::Stopping)
                })
            })
            .cloned()
            .collect()
    }

    fn say(&self, p: Progress) {
        if let Some(tx) = &self.progress {
            let _ = tx.send(p);
        }
    }

    /// The trial under way and the commits so far: [`Self::said_commit`] compares.
    fn mark(&self) -> (u32, Option<u32>) {
        (
            self.engine.committed(),
            self.engine.current().map(|i| i.ord),
        )
    }

    /// Says so if the trial that was under way at `mark` has been committed since.
    fn said_commit(&self, (before, ord): (u32, Option<u32>)) {
        if self.engine.committed() > before {
            if let Some(ord) = ord {
                self.say(Progress::Committed { ord });
            }
        }
    }

    fn run(&mut self, cmd: Command, now: i64, out: &mut Outbox) {
        let missing = self.missing(now);
        let mark = self.mark();
        match self.engine.command(cmd, &missing, now, out) {
            Ok(()) => self.said_commit(mark),
            Err(e) => self.say(Progress::Refused(e.to_string())),
        }
        self.report(now);
    }

    /// Progress lines for what changed since the last look.
    fn report(&mut self, now: i64) {
        let missing = self.missing(now);
        if self.last_missing.as_ref() != Some(&missing) {
            self.say(Progress::Rig {
                missing: missing.clone(),
            });
            self.last_missing = Some(missing);
        }
        let state = self.engine.state();
        if state == self.last_state {
            return;
        }
        let prev = std::mem::replace(&mut self.last_state, state.clone());
        self.refresh_live(now, true);
        if state == State::Running {
            if let Some(i) = self.engine.current() {
                let p = Progress::Started {
                    ord: i.ord,
                    block: i.block,
                    controller: i.controller,
                    task: i.task,
                    training: i.training,
                };
                self.say(p);
            }
        }
        if prev == State::Running && state == State::Questionnaire {
            if let (Some(i), Some((outcome, e))) = (self.engine.current(), self.engine.pending()) {
                let p = Progress::Ended {
                    ord: i.ord,
                    outcome,
                    experience: e.clone(),
                };
                self.say(p);
            }
        }
        if state == State::Done {
            self.say(Progress::Done);
            self.done.store(true, Ordering::SeqCst);
        }
    }

    fn pilot(&mut self, now: i64, out: &mut Outbox) {
        let Some(p) = self.pilot.as_mut() else {
            return;
        };
        match self.engine.state() {
            State::Ready => {
                let at = *p.next.get_or_insert(now + p.pause);
                if now >= at {
                    p.next = None;
                    let missing = self.missing(now);
                    match self.engine.command(
                        Command::StartTrial {
                            confirm_missing: false,
                        },
                        &missing,
                        now,
                        out,
                    ) {
                        Ok(()) => {}
                        // Live: wait for the nodes (every second).
                        Err(Refused::MissingNodes(_)) => {
                            if let Some(p) = self.pilot.as_mut() {
                                p.next = Some(now + 1_000_000);
                            }
                        }
                        Err(e) => self.say(Progress::Refused(e.to_string())),
                    }
                }
            }
            State::Questionnaire => {
                let at = *p.next.get_or_insert(now + p.answering);
                if now >= at {
                    p.next = None;
                    let Some((_, e)) = self.engine.pending() else {
                        return;
                    };
                    let e = e.clone();
                    let items: Vec<(&str, Polarity)> =
                        p.items.iter().map(|(k, pol)| (k.as_str(), *pol)).collect();
                    let answers = p.operator.answers(&items, p.points, &e);
                    let mark = self.mark();
                    match self.engine.command(Command::Submit(answers), &[], now, out) {
                        Ok(()) => self.said_commit(mark),
                        Err(e) => self.say(Progress::Refused(e.to_string())),
                    }
                }
            }
            State::Running | State::Done => p.next = None,
        }
    }
}

impl Node for SessionNode {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        CATALOGUE.iter().map(|(c, _)| *c).collect()
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        self.core.received();
        if self.logged_outside.is_none() {
            self.log.log(channel, data, now, self.engine.run_id());
        }
        if self.bus.observe(channel, data, now) == rig::monitor::Verdict::DecodeError {
            self.core.decode_error();
        }
        if let Some(f) = self.live.as_mut() {
            f.latest.observe(channel, data);
        }
        // A training trial commits as soon as it ends.
        let mark = self.mark();
        self.engine.observe(channel, data, now, out);
        self.said_commit(mark);
        self.report(now);
        self.share_run();
    }

    fn keeps_every_message(&self) -> bool {
        // The engine judges trials from what it hears: none of it may be dropped by liblcm.
        true
    }

    fn next_wake(&self) -> i64 {
        let mut t = self.core.next_beat();
        if let Some(d) = self.engine.next_deadline() {
            t = t.min(d);
        }
        if let Some(p) = &self.pilot {
            match (self.engine.state(), p.next) {
                (_, Some(at)) => t = t.min(at),
                // The pilot has to decide when to act next.
                (State::Ready | State::Questionnaire, None) => t = t.min(self.next_poll),
                _ => {}
            }
        }
        if self.commands.is_some() {
            t = t.min(self.next_poll);
        }
        t
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        let mark = self.mark();
        self.engine.tick(now, out);
        self.said_commit(mark);
        self.report(now);
        let cmds: Vec<Command> = self
            .commands
            .as_ref()
            .map(|rx| rx.try_iter().collect())
            .unwrap_or_default();
        for c in cmds {
            self.run(c, now, out);
        }
        self.pilot(now, out);
        self.report(now);
        self.refresh_live(now, false);
        self.next_poll = now + self.poll;
        let state = format!("{:?}", self.engine.state()).to_lowercase();
        let remaining = self.engine.remaining();
        let committed = self.engine.committed();
        self.core.beat_if_due(now, out, |_| {
            format!("state={state} committed={committed} remaining={remaining}")
        });
        self.share_run();
    }

    fn finished(&self) -> bool {
        self.engine.state() == State::Done
    }

    fn stopping(&mut self, now: i64, out: &mut Outbox) {
        // Stopped from outside (a signal, the parent): nothing committed is touched; a
        // running trial is aborted and runs again next time.
        if self.engine.state() != State::Done {
            let missing = self.missing(now);
            let _ = self.engine.command(Command::Quit, &missing, now, out);
        }
        self.refresh_live(now, true);
        self.share_run();
        self.core.farewell(now, out);
    }
}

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

/// What the socket dropped since `before` (both counts from [`lcm::Lcm::socket_drops`]).
fn overflow_since(lcm: &lcm::Lcm, before: Option<u64>) -> Option<u64> {
    Some(lcm.socket_drops()?.saturating_sub(before.unwrap_or(0)))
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
}

impl SessionSummary {
    /// "N messages logged (D dropped, L lost[, of which the socket dropped O])".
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

/// Logs every message the session hears, as liblcm delivers it, from the start of the rig
/// to the last farewell: one subscription with no queue bound (liblcm's default of 30
/// silently drops what a busy listener has not dispatched yet), tagged with the run `run`
/// says is under way (0: none).
fn log_everything(
    lcm: &lcm::Lcm,
    sink: &Arc<LogSink>,
    clock: &Arc<dyn Clock>,
    run: &Arc<AtomicI64>,
) -> Result<lcm::Subscription, lcm::Error> {
    let (sink, clock, run) = (Arc::clone(sink), Arc::clone(clock), Arc::clone(run));
    let sub = lcm.subscribe_raw(".*", move |m| {
        let r = run.load(Ordering::SeqCst);
        sink.log(&m.channel, &m.data, clock.now_utime(), (r > 0).then_some(r));
    })?;
    sub.set_queue_capacity(0)?;
    Ok(sub)
}

/// After the session node has stopped: dispatches what is still on its way until every node
/// heard has said farewell (`Live`: until the orchestrator's own farewell is heard back, since
/// the LAN's nodes stay up), or until nothing has arrived for [`DRAIN_QUIET`]. Everything a
/// node published before its farewell is then in the log or counted lost.
fn drain_farewells(lcm: &lcm::Lcm, sink: &LogSink, live: bool) -> Result<(), lcm::Error> {
    let me = Role::Orchestrator.name();
    let mut quiet_since = std::time::Instant::now();
    loop {
        let done = sink.ledger(|l| {
            if live {
                l.said_farewell(me)
            } else {
                l.all_farewells(&[])
            }
        });
        if done || quiet_since.elapsed() >= DRAIN_QUIET {
            return Ok(());
        }
        if lcm.handle_timeout(Duration::from_millis(100))? {
            quiet_since = std::time::Instant::now();
        }
    }
}

/// How long the drain waits for a farewell on a silent bus.
const DRAIN_QUIET: Duration = Duration::from_secs(3);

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
    if node.engine().state() == State::Done {
        node.say(Progress::Done);
        node.done.store(true, Ordering::SeqCst);
    }
    let done = node.done_flag();
    // Datagrams the socket dropped during the session (over LCM).
    let mut overflow = None;
    let outcome = match rig {
        Rig::Lockstep => {
            let planner = planner.ok_or_else(|| SessionError::Refused("no planner".into()))?;
            let manual = Arc::new(ManualClock::new(rig::sim::EPOCH));
            let mut ls = Topology::sim(seed, 30.0).lockstep(
                (Role::Orchestrator, Box::new(node)),
                planner,
                manual,
            )?;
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
                children: Topology::sim(seed, 30.0).children(&shared),
                duration: None,
                report_every: Duration::from_secs(2),
                silent_after: Duration::from_secs(3),
                start_timeout: Duration::from_secs(15),
                child_stderr: rig_log.clone(),
            };
            // One subscription logs everything, from the children's start to their
            // farewells: every message a node reports having published is in the log or
            // counted lost.
            let run = Arc::new(AtomicI64::new(0));
            let _everything = log_everything(&lcm, &sink, &clock, &run)?;
            node.log_outside(run);
            let overflow_before = lcm.socket_drops();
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
            children.stop(&mut *err)?;
            // liblcm's thread keeps reading while the children stop; take the rest.
            drain_farewells(&lcm, &sink, false)?;
            overflow = overflow_since(&lcm, overflow_before);
            result.map_err(SessionError::from)
        }
        Rig::Live { url } => {
            let lcm = lcm::Lcm::new(Some(listening_url(url.as_ref(), RECV_BUF_SIZE)?.as_str()))?;
            let stop_when = rig::bus::StopWhen {
                flag: Some(rig::supervisor::stop_on_signals()?),
                parent_exits: false,
            };
            let run = Arc::new(AtomicI64::new(0));
            let _everything = log_everything(&lcm, &sink, &clock, &run)?;
            node.log_outside(run);
            let overflow_before = lcm.socket_drops();
            let result = rig::bus::run_process(&mut node, &lcm, clock.as_ref(), &stop_when);
            drop(node);
            drain_farewells(&lcm, &sink, true)?;
            overflow = overflow_since(&lcm, overflow_before);
            result.map_err(SessionError::from)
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
        messages: logged.logged,
        dropped: logged.dropped,
        lost: logged.lost,
        socket_overflow: logged.socket_overflow,
    })
}
