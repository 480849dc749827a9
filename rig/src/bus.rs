//! How nodes meet the transport. A [`Node`] is transport-free and clock-injected: it gets
//! messages as bytes with the time they are handled, is woken when it asks to be, and puts what
//! it publishes in an [`Outbox`]. Two executors run the same nodes:
//!
//! - [`run_process`]: one node per process over real LCM (udpm on a LAN, or any URL), on the
//!   wall clock or a [`ScaledClock`](crate::clock::ScaledClock);
//! - [`Lockstep`]: every node in one process on `memq://` with a virtual clock. Time jumps from
//!   one wake-up to the next and every message is delivered before time moves on, so the same
//!   nodes with the same seeds give the same message stream, byte for byte.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{Lcm, RawMessage};

use crate::clock::{Clock, ManualClock};
use crate::node_core::NodeCore;
use crate::outbox::Outbox;

/// One node of the rig. What every node shares (name, counters, heartbeats) is its
/// [`NodeCore`]; the defaults below use it.
pub trait Node: Send {
    fn core(&self) -> &NodeCore;
    fn core_mut(&mut self) -> &mut NodeCore;
    /// The name in heartbeats and logs.
    fn name(&self) -> &str {
        self.core().name()
    }
    /// The channels it listens to (exact names).
    fn channels(&self) -> Vec<&'static str>;
    /// A message arrived on `channel`; `now` is the node's clock when it is handled. Bytes
    /// that do not decode must be counted, never trusted.
    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox);
    /// When the node next wants [`Node::on_wake`], µs on its clock.
    fn next_wake(&self) -> i64;
    fn on_wake(&mut self, now: i64, out: &mut Outbox);
    /// Whether each message of the last outbox went out (for the node's counters).
    fn published(&mut self, ok: bool) {
        self.core_mut().published(ok);
    }
    /// Whether the node must get every message it subscribes to: its subscriptions then have
    /// no queue bound (liblcm's default holds 30 per subscription and silently drops the rest
    /// while the node is busy). Nodes that only want the latest sample keep the bound.
    fn keeps_every_message(&self) -> bool {
        false
    }
    /// A bounded run is over (e.g. `--heartbeats N`).
    fn finished(&self) -> bool {
        false
    }
    /// The node cannot go on (its hardware failed): the process stops with this error.
    fn failure(&self) -> Option<String> {
        None
    }
    /// The process is about to stop (a signal, or its parent died): a last word, a heartbeat
    /// in state STOPPING, so watchers know the node left on purpose.
    fn stopping(&mut self, now: i64, out: &mut Outbox) {
        self.core_mut().farewell(now, out);
    }
}

/// When a process node stops on its own.
#[derive(Debug, Clone, Default)]
pub struct StopWhen {
    /// Set by a signal handler or another thread.
    pub flag: Option<Arc<AtomicBool>>,
    /// Stop when the parent process goes away (the supervisor died without stopping us).
    pub parent_exits: bool,
}

/// Runs `node` on `lcm` until it finishes or `stop` says so. Waits are bounded (100 ms of
/// wall time), so a stop is seen promptly even on a quiet bus.
pub fn run_process(
    node: &mut dyn Node,
    lcm: &Lcm,
    clock: &dyn Clock,
    stop: &StopWhen,
) -> Result<(), lcm::Error> {
    let queue: Arc<Mutex<VecDeque<RawMessage>>> = Arc::default();
    // One subscription (so one liblcm queue) per channel: a flood on one channel, e.g. hand
    // samples faster than the node plans, must not push a TRIAL_CONTROL or ESTOP out of a
    // shared queue.
    let mut subs = Vec::new();
    for channel in node.channels() {
        let q = Arc::clone(&queue);
        let sub = lcm.subscribe_raw(channel, move |m| {
            q.lock().unwrap_or_else(|e| e.into_inner()).push_back(m);
        })?;
        if node.keeps_every_message() {
            sub.set_queue_capacity(0)?;
        }
        subs.push(sub);
    }
    let parent = std::os::unix::process::parent_id();
    let mut out = Outbox::default();
    loop {
        let stopped = stop.flag.as_ref().is_some_and(|f| f.load(Ordering::SeqCst))
            || (stop.parent_exits && std::os::unix::process::parent_id() != parent);
        if stopped || node.finished() || node.failure().is_some() {
            node.stopping(clock.now_utime(), &mut out);
            flush(lcm, node, &mut out);
            return Ok(());
        }
        let now = clock.now_utime();
        if now >= node.next_wake() {
            node.on_wake(now, &mut out);
            flush(lcm, node, &mut out);
        }
        let ahead = node.next_wake().saturating_sub(clock.now_utime()).max(0);
        let wall_us = (ahead as f64 / clock.scale()).clamp(0.0, 100_000.0);
        lcm.handle_timeout(Duration::from_micros(wall_us as u64))?;
        loop {
            let next = queue.lock().unwrap_or_else(|e| e.into_inner()).pop_front();
            let Some(m) = next else { break };
            node.on_message(&m.channel, &m.data, clock.now_utime(), &mut out);
            flush(lcm, node, &mut out);
        }
    }
}

fn flush(lcm: &Lcm, node: &mut dyn Node, out: &mut Outbox) {
    for (channel, bytes) in out.take() {
        let ok = lcm.publish_raw(&channel, &bytes).is_ok();
        node.published(ok);
    }
}

/// One message of a lockstep run, as it went over `memq://`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Logged {
    /// Virtual time when it was published.
    pub utime: i64,
    pub channel: String,
    pub data: Vec<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error("LCM")]
    Lcm(#[from] lcm::Error),
    #[error("the nodes kept publishing without letting time move ({0} messages at one instant)")]
    Storm(usize),
    #[error("node {name} stopped: {why}")]
    NodeFailed { name: String, why: String },
}

/// Every node in one process on `memq://`, driven by a virtual clock.
pub struct Lockstep {
    lcm: Lcm,
    clock: Arc<ManualClock>,
    nodes: Vec<Box<dyn Node>>,
    queue: Arc<Mutex<VecDeque<RawMessage>>>,
    _sub: lcm::Subscription,
    log: Vec<Logged>,
    /// Messages at one instant beyond which the run is refused as a feedback storm.
    pub storm_limit: usize,
    /// Keep every message in [`Lockstep::log`] (off when something else records them).
    pub keep_log: bool,
}

impl Lockstep {
    /// `clock` must be the clock the nodes were built with.
    pub fn new(
        nodes: Vec<Box<dyn Node>>,
        clock: Arc<ManualClock>,
    ) -> Result<Lockstep, LockstepError> {
        let lcm = Lcm::new(Some("memq://"))?;
        let queue: Arc<Mutex<VecDeque<RawMessage>>> = Arc::default();
        let q = Arc::clone(&queue);
        let sub = lcm.subscribe_raw(".*", move |m| {
            q.lock().unwrap_or_else(|e| e.into_inner()).push_back(m);
        })?;
        Ok(Lockstep {
            lcm,
            clock,
            nodes,
            queue,
            _sub: sub,
            log: Vec::new(),
            storm_limit: 100_000,
            keep_log: true,
        })
    }

    pub fn now(&self) -> i64 {
        self.clock.now_utime()
    }

    /// Publishes from outside the nodes (an experimenter's message, a test's hostile bytes).
    pub fn inject(&mut self, channel: &str, bytes: &[u8]) -> Result<(), LockstepError> {
        self.lcm.publish_raw(channel, bytes)?;
        self.settle()
    }

    /// Runs until virtual time `until`: wakes nodes in order of their wake times (ties: the
    /// order they were given in) and delivers every message before time moves on.
    pub fn run_until(&mut self, until: i64) -> Result<(), LockstepError> {
        loop {
            self.settle()?;
            // A node that cannot go on stops the whole in-process rig, as it stops its process.
            if let Some((name, why)) = self
                .nodes
                .iter()
                .find_map(|n| n.failure().map(|w| (n.name().to_string(), w)))
            {
                return Err(LockstepError::NodeFailed { name, why });
            }
            let Some(t) = self.nodes.iter().map(|n| n.next_wake()).min() else {
                return Ok(());
            };
            if t > until {
                self.clock.set(until.max(self.clock.now_utime()));
                return Ok(());
            }
            let now = t.max(self.clock.now_utime());
            self.clock.set(now);
            let mut out = Outbox::default();
            for i in 0..self.nodes.len() {
                if self.nodes[i].next_wake() <= now {
                    self.nodes[i].on_wake(now, &mut out);
                    self.send(i, &mut out)?;
                }
            }
        }
    }

    fn send(&mut self, from: usize, out: &mut Outbox) -> Result<(), LockstepError> {
        for (channel, bytes) in out.take() {
            let ok = self.lcm.publish_raw(&channel, &bytes).is_ok();
            self.nodes[from].published(ok);
        }
        Ok(())
    }

    /// Delivers queued messages (and what they cause) until the bus is quiet.
    fn settle(&mut self) -> Result<(), LockstepError> {
        let mut delivered = 0usize;
        loop {
            while self.lcm.handle_timeout(Duration::ZERO)? {}
            let batch: Vec<RawMessage> = self
                .queue
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .drain(..)
                .collect();
            if batch.is_empty() {
                return Ok(());
            }
            let now = self.clock.now_utime();
            for m in batch {
                delivered += 1;
                if delivered > self.storm_limit {
                    return Err(LockstepError::Storm(delivered));
                }
                let mut out = Outbox::default();
                for i in 0..self.nodes.len() {
                    if self.nodes[i].channels().contains(&m.channel.as_str()) {
                        self.nodes[i].on_message(&m.channel, &m.data, now, &mut out);
                        self.send(i, &mut out)?;
                    }
                }
                if self.keep_log {
                    self.log.push(Logged {
                        utime: now,
                        channel: m.channel,
                        data: m.data,
                    });
                }
            }
        }
    }

    /// Every message so far, in the order it went over the bus.
    pub fn log(&self) -> &[Logged] {
        &self.log
    }

    pub fn nodes(&self) -> &[Box<dyn Node>] {
        &self.nodes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mico::{ArmTarget, DriverError, MicoConfig, MicoNode, SimArm};

    /// The simulated arm whose state reads fail from `at` on.
    struct Unplugged {
        arm: SimArm,
        at: i64,
    }

    impl crate::mico::Driver for Unplugged {
        fn set_target(&mut self, t: &ArmTarget, now: i64) -> Result<(), DriverError> {
            self.arm.set_target(t, now)
        }
        fn halt(&mut self, now: i64) -> Result<(), DriverError> {
            self.arm.halt(now)
        }
        fn step(&mut self, now: i64) -> Result<(), DriverError> {
            if now >= self.at {
                return Err(DriverError::Lost("USB unplugged".into()));
            }
            self.arm.step(now)
        }
        fn state(&self) -> crate::mico::ArmState {
            self.arm.state()
        }
    }

    fn mico(at: i64) -> MicoNode<Unplugged> {
        let arm = Unplugged {
            arm: SimArm::new(crate::mico::HOME),
            at,
        };
        MicoNode::new(arm, MicoConfig::default(), 0)
    }

    #[test]
    fn a_node_that_fails_stops_its_process_and_the_lockstep_rig() {
        // A process: the loop ends by itself (no signal), the failure there to report.
        let clock = ManualClock::new(0);
        let lcm = Lcm::new(Some("memq://")).unwrap();
        let mut node = mico(0);
        run_process(&mut node, &lcm, &clock, &StopWhen::default()).unwrap();
        assert!(node.failure().unwrap().contains("USB unplugged"));
        // In one process with the others: the run ends with the node's error.
        let clock = Arc::new(ManualClock::new(0));
        let mut rig = Lockstep::new(vec![Box::new(mico(500_000))], Arc::clone(&clock)).unwrap();
        rig.run_until(400_000).unwrap();
        let e = rig.run_until(1_000_000).unwrap_err();
        assert!(
            matches!(&e, LockstepError::NodeFailed { name, why } if name == "mico" && why.contains("USB unplugged")),
            "{e}"
        );
    }
}
