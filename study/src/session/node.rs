//! The session's engine as a node of the rig ([`SessionNode`]): it logs and observes every
//! message, runs the commands of a console or the `--auto` pilot ([`Pilot`]), reports its
//! [`Progress`], keeps a console's live picture, and records through the store
//! ([`StoreRecorder`]).

use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use lcmtypes::channels::CATALOGUE;
use planner::Gain;
use rig::bus::Node;
use rig::clock::micros;
use rig::monitor::BusMonitor;
use rig::node_core::NodeCore;
use rig::outbox::Outbox;
use rig::role::Role;
use rig::wire::NodeState;
use store::{EventKind, RunCommit, Store};

use crate::engine::{Command, Engine, Experience, Recorder, Refused, State};
use crate::live::Live;
use crate::logger::LogSink;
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

    fn abort_run(
        &mut self,
        run_id: i64,
        reason: &str,
        utime: i64,
        channels: &[store::ChannelStat],
    ) -> Result<(), String> {
        self.store
            .abort_run(run_id, reason, utime, channels)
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
    /// The nodes a running trial needs: the required ones, and the world where it judges.
    needed: Vec<String>,
    /// Each needed node's restarts (`NodeBeat::restarts`), in `needed`'s order, when no trial
    /// was under way: more during a trial is a restart mid-trial.
    restarts_before: Vec<u64>,
}

/// How often the console's picture of the session is refreshed, µs (10 Hz: a person reads no
/// faster, and the bus's rates are averaged over it).
const LIVE_EVERY: i64 = 100_000;

/// The session as a console sees it, shared with the console's thread.
struct LiveFeed {
    shared: Arc<std::sync::Mutex<Live>>,
    latest: Live,
    next: i64,
}

/// The nodes of `needed` silent for `timeout` at `now` (the session's clock; `own`: the
/// session's node, whose heartbeats come back to it). Silent: no heartbeat of it handled for
/// the timeout, and either the session has handled no other node's heartbeat for half of it
/// (this host cut off, or the rig gone) or another needed node's heartbeat it handled was sent
/// more than the timeout after this one's last. Behind a flood the session handles heartbeats late, further
/// apart than they were sent: timed by handling alone, a 10 kHz flood on a slow 2-core machine
/// aborted 3–7 trials as "no heartbeat" while every heartbeat arrived (`faults`). The nodes'
/// clocks agree within what `rig check` allows (20 ms), far below the timeout; if every needed
/// node dies while a flood keeps the session busy, that is seen once the flood ends.
fn silent<'a>(
    needed: &'a [String],
    bus: &BusMonitor,
    (now, own): (i64, &str),
    timeout: i64,
) -> Vec<&'a str> {
    let newest_sent = needed
        .iter()
        .filter_map(|n| bus.node(n))
        .map(|b| b.heartbeat.utime)
        .max();
    let last_heard = bus
        .nodes()
        .iter()
        .filter(|(n, _)| n.as_str() != own)
        .map(|(_, b)| b.recv_utime)
        .max();
    let hearing = last_heard.is_some_and(|t| now.saturating_sub(t) <= timeout / 2);
    needed
        .iter()
        .filter(|n| match bus.node(n) {
            None => true,
            Some(b) => {
                now.saturating_sub(b.recv_utime) > timeout
                    && (!hearing
                        || newest_sent
                            .is_some_and(|t| t.saturating_sub(b.heartbeat.utime) > timeout))
            }
        })
        .map(String::as_str)
        .collect()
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
        let mut needed = protocol.rig.required_nodes.clone();
        let world = Role::World.name().to_string();
        if engine.world_decides() && !needed.contains(&world) {
            needed.push(world);
        }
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
            restarts_before: vec![0; needed.len()],
            needed,
        }
    }

    /// Why the trial under way cannot be judged, if it cannot: a node it needs restarted (its
    /// state, e.g. the planner's controller or the simulated arm, is gone), or has been silent
    /// for the heartbeat timeout (dead, or this host cut off: then all of them are).
    /// Such a trial is aborted (its messages kept) and runs again.
    fn unjudgeable(&self, now: i64) -> Option<String> {
        let restarted = self
            .needed
            .iter()
            .zip(&self.restarts_before)
            .find(|(n, before)| self.bus.node(n).map_or(0, |b| b.restarts) > **before)
            .map(|(n, _)| n);
        if let Some(n) = restarted {
            return Some(format!("the {n} restarted mid-trial"));
        }
        let timeout_s = self.heartbeat_timeout as f64 / 1e6;
        let silent = silent(
            &self.needed,
            &self.bus,
            (now, Role::Orchestrator.name()),
            self.heartbeat_timeout,
        );
        (!silent.is_empty()).then(|| {
            // All of them quiet at once (the last for half the timeout) is more likely this
            // host's link than every node dying.
            let quiet = |n: &String| {
                self.bus
                    .node(n)
                    .is_none_or(|b| now.saturating_sub(b.recv_utime) > self.heartbeat_timeout / 2)
            };
            let hint = if self.needed.iter().all(quiet) {
                " (this host's link?)"
            } else {
                ""
            };
            format!(
                "no heartbeat from {} for {timeout_s} s mid-trial{hint}",
                silent.join(", ")
            )
        })
    }

    /// Aborts the trial under way if it cannot be judged ([`Self::unjudgeable`]).
    fn watch_rig(&mut self, now: i64, out: &mut Outbox) {
        if self.engine.state() != State::Running {
            // Every message passes here: no allocation.
            for (n, before) in self.needed.iter().zip(&mut self.restarts_before) {
                *before = self.bus.node(n).map_or(0, |b| b.restarts);
            }
            return;
        }
        if let Some(reason) = self.unjudgeable(now) {
            self.run(Command::AbortTrial { reason }, now, out);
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
    pub fn show_to(&mut self, shared: Arc<std::sync::Mutex<Live>>) {
        self.live = Some(LiveFeed {
            shared,
            latest: Live::default(),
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

    /// A session whose every trial is committed is over before it starts: it says so.
    pub(super) fn done_if_nothing_to_run(&self) {
        if self.engine.state() == State::Done {
            self.say(Progress::Done);
            self.done.store(true, Ordering::SeqCst);
        }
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
        self.watch_rig(now, out);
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
        self.watch_rig(now, out);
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

#[cfg(test)]
mod tests {
    use super::*;
    use lcm::Message;
    use lcmtypes::channels;
    use lcmtypes::telestudy::HeartbeatT;

    const S: i64 = 1_000_000;
    const TIMEOUT: i64 = 3 * S;
    const OWN: &str = "orchestrator";

    fn beat(bus: &mut BusMonitor, node: &str, seq: i64, sent: i64, handled: i64) {
        let h = HeartbeatT {
            node: node.into(),
            seq,
            utime: sent,
            ..HeartbeatT::default()
        };
        bus.observe(channels::HEARTBEAT, &h.encode().unwrap(), handled);
    }

    fn needed() -> Vec<String> {
        ["tracker", "mico"].map(String::from).to_vec()
    }

    /// Behind a flood: both nodes beat every second, the session handles each beat 4 s after
    /// the one before (a backlog) while it handles the flood's. Nobody is silent; with the
    /// flood's last handled long ago, both are (timed by handling alone).
    #[test]
    fn heartbeats_handled_late_behind_a_backlog_are_not_silence() {
        let mut bus = BusMonitor::default();
        let needed = needed();
        for (i, t) in [(1, S), (2, 2 * S)] {
            beat(&mut bus, "tracker", i, t, t + 4 * S * i);
            beat(&mut bus, "mico", i, t, t + 4 * S * i);
        }
        let now = 2 * S + 8 * S + 3 * S + 1;
        let mut flooded = bus.clone();
        beat(&mut flooded, "flood", 1, 2 * S, now);
        assert!(silent(&needed, &flooded, (now, OWN), TIMEOUT).is_empty());
        beat(&mut bus, "flood", 1, 2 * S, now - 2 * S);
        assert_eq!(
            silent(&needed, &bus, (now, OWN), TIMEOUT),
            ["tracker", "mico"]
        );
    }

    /// A node that stopped while the other beats on is silent once the other's heartbeats
    /// were sent more than the timeout after its last; before, it is not.
    #[test]
    fn a_node_that_stopped_is_silent_while_the_others_beat() {
        let mut bus = BusMonitor::default();
        let needed = needed();
        beat(&mut bus, "tracker", 1, S, S);
        for i in 1..=4 {
            beat(&mut bus, "mico", i, i * S, i * S);
        }
        assert!(silent(&needed, &bus, (4 * S + 1, OWN), TIMEOUT).is_empty());
        beat(&mut bus, "mico", 5, 5 * S, 5 * S);
        assert_eq!(silent(&needed, &bus, (5 * S, OWN), TIMEOUT), ["tracker"]);
    }

    /// The rig gone (or this host cut off): only the session's own heartbeats come back, and
    /// every node is silent once its last heartbeat is older than the timeout; a node never
    /// heard is silent.
    #[test]
    fn only_the_session_s_own_heartbeats_is_silence() {
        let mut bus = BusMonitor::default();
        let needed = needed();
        beat(&mut bus, "tracker", 1, S, S);
        beat(&mut bus, "mico", 1, S, S);
        beat(&mut bus, OWN, 4, 4 * S, 4 * S);
        assert!(silent(&needed, &bus, (4 * S, OWN), TIMEOUT).is_empty());
        beat(&mut bus, OWN, 5, 4 * S + 1, 4 * S + 1);
        assert_eq!(
            silent(&needed, &bus, (4 * S + 1, OWN), TIMEOUT),
            ["tracker", "mico"]
        );
        let mut lone = BusMonitor::default();
        beat(&mut lone, "mico", 1, S, S);
        assert_eq!(silent(&needed, &lone, (S, OWN), TIMEOUT), ["tracker"]);
    }
}
