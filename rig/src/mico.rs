//! The MICO arm driver node, with kinova-ros semantics: a Cartesian target pose and finger
//! targets in turns (0 open … 6800 closed) per `MICO_COMMAND`, motion rate-limited toward the
//! target, `MICO_STATUS` at 10 Hz. Safety lives here, whatever the planner did:
//!
//! - the workspace is clamped again (reach sphere around the base, table clearance as floor);
//! - `ESTOP` latches: the arm halts and ignores every command until an explicit reset
//!   (`engage = false`), which does not resume motion;
//! - a watchdog halts the arm when no valid command came for 250 ms while it moves (the planner
//!   or the tracker died), and says so in `fault`; the next valid command clears it;
//! - a command (or an e-stop reset) whose `utime` is more than the watchdog's period from the
//!   driver's clock, after the sender's clock offset estimated from its heartbeats, is refused
//!   as stale and counted (`stale_refused` in the heartbeat): a replayed log cannot move the
//!   arm, even through a driver started after the replay;
//! - reach, then grasp: the fingers close further only once the hand is within
//!   [`ARRIVED_M`] and [`ARRIVED_RAD`] of its commanded pose (as kinova-ros users script a
//!   grasp: a closed hand swept into a cup knocks it over); they open at once when told.
//!
//! The node talks to the arm only through [`Driver`]. [`SimArm`] is the simulated MICO;
//! [`crate::kinova_arm::KinovaArm`] is the real one through Kinova's SDK: the node, its safety
//! and its tests are the same for both.

use std::time::Duration;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmCommandT, ArmStatusT, EstopT, HeartbeatT};
use planner::schema::PALM_CLEARANCE;
use planner::Scene;

use crate::bus::Node;
use crate::clock::{micros, ClockOffset};
use crate::geometry::{angle_between, norm3, normalize, slerp, sub3, Quat};
use crate::node_core::NodeCore;
use crate::outbox::Outbox;
use crate::role::Role;
use crate::wire::{ArmMode, Code};

/// The hand may close on its target once this close to the commanded position, m.
pub const ARRIVED_M: f64 = 0.02;
/// … and orientation, rad.
pub const ARRIVED_RAD: f64 = 0.25;

/// Kinova finger position of a fully closed MICO finger, in turns (kinova-ros: 0 open … ~6800).
pub const FINGER_TURNS_CLOSED: f64 = 6800.0;

/// Where the simulated MICO starts: above its base, in front of it.
pub const HOME: [f64; 3] = [0.0, 0.25, 0.30];

/// A motion target, as the node hands it to the arm (already validated and clamped).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmTarget {
    pub position: [f64; 3],
    pub orientation: Quat,
    pub finger_turns: [f64; 3],
    pub max_linear_speed: f64,
    pub max_angular_speed: f64,
}

/// What the arm reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    pub position: [f64; 3],
    pub orientation: Quat,
    pub finger_turns: [f64; 3],
    /// Still travelling toward its target (pose or fingers).
    pub moving: bool,
}

/// What an arm's driver reports when it cannot do what it was asked: said so that a person
/// can act on it (which call, the library's code and its name, what to check).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    #[error("{call} failed with {code} ({name}){}", if hint.is_empty() { String::new() } else { format!(": {hint}") })]
    Call {
        call: &'static str,
        code: i64,
        name: String,
        hint: String,
    },
    #[error("the arm stopped answering: {0}")]
    Lost(String),
    /// The driver could not be set up (its library, its configuration).
    #[error("{0}")]
    Setup(String),
}

/// The seam to the arm: the simulated MICO here, the Kinova SDK on the robot PC. Every
/// operation that talks to the arm can fail; the node above it (e-stop latch, watchdog,
/// workspace clamp) is the same for every driver, and an error stops the arm and the node.
pub trait Driver: Send {
    fn set_target(&mut self, target: &ArmTarget, now: i64) -> Result<(), DriverError>;
    /// Stop where the arm is, fingers included.
    fn halt(&mut self, now: i64) -> Result<(), DriverError>;
    /// Advance to `now` (the simulation integrates; hardware reads its state).
    fn step(&mut self, now: i64) -> Result<(), DriverError>;
    /// The state the last `step` found (no call to the arm).
    fn state(&self) -> ArmState;
    /// Let go of the arm (the node is stopping); called once, after a halt.
    fn close(&mut self) -> Result<(), DriverError> {
        Ok(())
    }
}

/// The simulated MICO: the hand moves in a straight line toward its target at no more than the
/// target's linear speed, turns along the great circle at no more than its angular speed, and
/// the fingers follow their targets as a first-order lag (time constant [`SimArm::FINGER_TAU`]).
#[derive(Debug, Clone)]
pub struct SimArm {
    state: ArmState,
    target: Option<ArmTarget>,
    last_step: Option<i64>,
}

impl SimArm {
    /// Finger time constant, seconds (a MICO finger closes fully in about a second).
    pub const FINGER_TAU: f64 = 0.25;
    /// Within this of the target the arm has arrived (m, rad, turns).
    const ARRIVED: (f64, f64, f64) = (1e-4, 1e-3, 5.0);

    /// The arm at its home pose: above the base, hand pointing forward, fingers open.
    pub fn new(home: [f64; 3]) -> SimArm {
        SimArm::at(home, [1.0, 0.0, 0.0, 0.0])
    }

    /// The arm at rest at this pose, fingers open (the Kinova stand-in's home, in its frame).
    pub fn at(position: [f64; 3], orientation: Quat) -> SimArm {
        SimArm {
            state: ArmState {
                position,
                orientation,
                finger_turns: [0.0; 3],
                moving: false,
            },
            target: None,
            last_step: None,
        }
    }
}

impl Driver for SimArm {
    fn set_target(&mut self, target: &ArmTarget, now: i64) -> Result<(), DriverError> {
        self.step(now)?;
        self.target = Some(*target);
        self.state.moving = true;
        Ok(())
    }

    fn halt(&mut self, now: i64) -> Result<(), DriverError> {
        self.step(now)?;
        self.target = None;
        self.state.moving = false;
        Ok(())
    }

    fn step(&mut self, now: i64) -> Result<(), DriverError> {
        self.integrate(now);
        Ok(())
    }

    fn state(&self) -> ArmState {
        self.state
    }
}

impl SimArm {
    fn integrate(&mut self, now: i64) {
        let dt = self
            .last_step
            .map_or(0.0, |t| (now - t).max(0) as f64 * 1e-6);
        self.last_step = Some(now);
        let Some(t) = self.target else { return };
        let s = &mut self.state;
        let d = sub3(t.position, s.position);
        let dist = norm3(d);
        let reach = t.max_linear_speed * dt;
        if dist <= reach || dist < 1e-12 {
            s.position = t.position;
        } else {
            s.position = std::array::from_fn(|i| s.position[i] + d[i] * reach / dist);
        }
        let angle = angle_between(s.orientation, t.orientation);
        let turn = t.max_angular_speed * dt;
        s.orientation = if angle <= turn || angle < 1e-12 {
            t.orientation
        } else {
            slerp(s.orientation, t.orientation, turn / angle)
        };
        let a = 1.0 - (-dt / SimArm::FINGER_TAU).exp();
        for i in 0..3 {
            s.finger_turns[i] += a * (t.finger_turns[i] - s.finger_turns[i]);
        }
        let (p, o, f) = SimArm::ARRIVED;
        s.moving = norm3(sub3(t.position, s.position)) > p
            || angle_between(s.orientation, t.orientation) > o
            || (0..3).any(|i| (t.finger_turns[i] - s.finger_turns[i]).abs() > f);
    }
}

#[derive(Debug, Clone)]
pub struct MicoConfig {
    pub scene: Scene,
    /// Period of `MICO_STATUS` (10 Hz).
    pub status_period: Duration,
    /// Period of the control loop (arm step, watchdog).
    pub control_period: Duration,
    /// No valid command for this long while moving ⇒ halt.
    pub watchdog: Duration,
    pub heartbeat_period: Duration,
    /// The driver's own speed caps; a command may ask for less, never more.
    pub max_linear_speed: f64,
    pub max_angular_speed: f64,
}

impl Default for MicoConfig {
    fn default() -> Self {
        MicoConfig {
            scene: Scene::default(),
            status_period: Duration::from_millis(100),
            control_period: Duration::from_millis(10),
            watchdog: Duration::from_millis(250),
            heartbeat_period: Duration::from_secs(1),
            max_linear_speed: 0.25,
            max_angular_speed: 1.2,
        }
    }
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    Invalid(&'static str),
    /// Its `utime`, after its sender's estimated clock offset, is this many µs from the
    /// driver's clock (positive: old): a replay, or a sender whose clock is off.
    Stale(i64),
    Latched,
    /// The driver failed: the node is stopping.
    Failed,
}

/// The driver node over any [`Driver`].
pub struct MicoNode<D: Driver> {
    driver: D,
    config: MicoConfig,
    latched: Option<String>,
    fault: String,
    last_valid: Option<i64>,
    last_command_seq: i64,
    /// The last valid command's target (fingers as asked), until a halt.
    requested: Option<ArmTarget>,
    /// The finger targets last handed to the arm.
    given_fingers: Option<[f64; 3]>,
    core: NodeCore,
    status_seq: i64,
    next_control: i64,
    next_status: i64,
    /// What the driver reported that stopped the node (the arm halted, if it still could be).
    failed: Option<DriverError>,
    closed: bool,
    /// The senders' clocks against the driver's, from their heartbeats, by node name.
    clocks: std::collections::BTreeMap<String, ClockOffset>,
    /// Commands and e-stop resets refused as stale, and the last one's age (µs).
    stale: (u64, i64),
}

/// A sender's clock offset beyond this is not corrected for: it is a broken clock (which
/// `rig check` fails), or heartbeats replayed from a log, which must not make replayed
/// commands look fresh.
pub const MAX_CLOCK_CORRECTION: Duration = Duration::from_secs(1);

/// How many senders' clocks the driver keeps.
const MAX_CLOCKS: usize = 32;

/// `p` clamped to the workspace: at least `PALM_CLEARANCE` above the table, within `reach`
/// of the base (horizontally pulled in at the clamped height).
pub fn clamp_to_workspace(p: [f64; 3], scene: &Scene) -> [f64; 3] {
    let b = scene.robot_base;
    let mut q = p;
    q[2] = q[2].clamp(PALM_CLEARANCE, b[2] + scene.reach);
    let dz = q[2] - b[2];
    let horizontal = (scene.reach * scene.reach - dz * dz).max(0.0).sqrt();
    let (dx, dy) = (q[0] - b[0], q[1] - b[1]);
    let h = (dx * dx + dy * dy).sqrt();
    if h > horizontal {
        let s = horizontal / h;
        q[0] = b[0] + dx * s;
        q[1] = b[1] + dy * s;
    }
    q
}

impl<D: Driver> MicoNode<D> {
    pub fn new(driver: D, config: MicoConfig, now: i64) -> Self {
        MicoNode {
            driver,
            core: NodeCore::new(Role::Mico.name(), now, config.heartbeat_period),
            config,
            latched: None,
            fault: String::new(),
            last_valid: None,
            last_command_seq: -1,
            requested: None,
            given_fingers: None,
            status_seq: 0,
            next_control: now,
            next_status: now,
            failed: None,
            closed: false,
            clocks: std::collections::BTreeMap::new(),
            stale: (0, 0),
        }
    }

    /// How far `utime`, sent by `sender`, is from the driver's clock at `now` after the
    /// sender's estimated offset (µs; positive: old), if further than the watchdog's period
    /// either way. A command older than that would have been halted on anyway; one from a log
    /// (a replay) is hours old, whenever the driver started.
    fn staleness(&self, utime: i64, sender: &str, now: i64) -> Option<i64> {
        let limit = micros(MAX_CLOCK_CORRECTION);
        let ahead = self
            .clocks
            .get(sender)
            .and_then(ClockOffset::ahead_us)
            .filter(|a| a.abs() <= limit)
            .unwrap_or(0);
        let age = now.saturating_sub(utime.saturating_sub(ahead));
        (age.saturating_abs() > micros(self.config.watchdog)).then_some(age)
    }

    fn refuse_stale(&mut self, age: i64) -> Refusal {
        self.stale = (self.stale.0 + 1, age);
        Refusal::Stale(age)
    }

    /// A `MICO_COMMAND` as it arrived: refused if stale ([`Refusal::Stale`], counted), else
    /// [`MicoNode::command`].
    pub fn accept(&mut self, m: &ArmCommandT, now: i64) -> Result<ArmTarget, Refusal> {
        if let Some(age) = self.staleness(m.utime, Role::Planner.name(), now) {
            return Err(self.refuse_stale(age));
        }
        self.command(m, now)
    }

    /// An `ESTOP` as it arrived: an engage always latches (stopping is always safe); a
    /// reset is refused if stale (a replayed reset must not release a latch).
    pub fn accept_estop(&mut self, m: &EstopT, now: i64) -> Result<(), Refusal> {
        if !m.engage {
            if let Some(age) = self.staleness(m.utime, &m.source, now) {
                return Err(self.refuse_stale(age));
            }
        }
        self.estop(m, now);
        Ok(())
    }

    /// Commands and e-stop resets refused as stale so far.
    pub fn stale_refused(&self) -> u64 {
        self.stale.0
    }

    /// The driver's error that stopped the node, if one did.
    pub fn failed(&self) -> Option<&DriverError> {
        self.failed.as_ref()
    }

    /// A driver call came back with `result`: on an error, the arm is halted (if it still
    /// can be), the error becomes the node's fault and the node stops. True when it failed.
    fn check(&mut self, result: Result<(), DriverError>, now: i64) -> bool {
        let Err(e) = result else {
            return false;
        };
        if self.failed.is_none() {
            self.requested = None;
            let halted = self.driver.halt(now);
            self.fault = match halted {
                Ok(()) => format!("driver: {e}"),
                Err(h) => format!("driver: {e}; halting failed too: {h}"),
            };
            self.failed = Some(e);
        }
        true
    }

    pub fn driver(&self) -> &D {
        &self.driver
    }

    pub fn latched(&self) -> bool {
        self.latched.is_some()
    }

    pub fn fault(&self) -> &str {
        &self.fault
    }

    /// Validates, clamps and hands a command to the arm.
    pub fn command(&mut self, m: &ArmCommandT, now: i64) -> Result<ArmTarget, Refusal> {
        if self.latched.is_some() {
            return Err(Refusal::Latched);
        }
        if self.failed.is_some() {
            return Err(Refusal::Failed);
        }
        let (Ok(p), Ok(q), Ok(f)) = (
            <[f64; 3]>::try_from(m.position.as_slice()),
            <[f64; 4]>::try_from(m.orientation.as_slice()),
            <[f64; 3]>::try_from(m.finger_turns.as_slice()),
        ) else {
            return Err(Refusal::Invalid("array sizes"));
        };
        if p.iter().any(|v| !v.is_finite() || v.abs() > 10.0) {
            return Err(Refusal::Invalid("position"));
        }
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let Some(q) = normalize(q).filter(|_| (norm - 1.0).abs() <= 1e-3) else {
            return Err(Refusal::Invalid("orientation is not a unit quaternion"));
        };
        if f.iter().any(|v| !(0.0..=FINGER_TURNS_CLOSED).contains(v)) {
            return Err(Refusal::Invalid("finger turns outside 0..6800"));
        }
        let speeds = [m.max_linear_speed, m.max_angular_speed];
        if speeds.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(Refusal::Invalid("speed caps must be positive"));
        }
        let target = ArmTarget {
            position: clamp_to_workspace(p, &self.config.scene),
            orientation: q,
            finger_turns: f,
            max_linear_speed: m.max_linear_speed.min(self.config.max_linear_speed),
            max_angular_speed: m.max_angular_speed.min(self.config.max_angular_speed),
        };
        self.requested = Some(target);
        // A watchdog halt ends with the first valid command (the planner is back).
        self.fault.clear();
        self.give(now, true);
        if self.failed.is_some() {
            return Err(Refusal::Failed);
        }
        self.last_valid = Some(now);
        self.last_command_seq = m.seq;
        Ok(target)
    }

    /// Hands the requested target to the arm, the fingers gated: they close further only once
    /// the hand has arrived at the commanded pose. `always`: even if the fingers are unchanged.
    fn give(&mut self, now: i64, always: bool) {
        let Some(t) = self.requested else {
            return;
        };
        let s = self.driver.state();
        let arrived = norm3(sub3(s.position, t.position)) < ARRIVED_M
            && angle_between(s.orientation, t.orientation) < ARRIVED_RAD;
        let fingers = if arrived {
            t.finger_turns
        } else {
            std::array::from_fn(|i| t.finger_turns[i].min(s.finger_turns[i]))
        };
        if always || self.given_fingers != Some(fingers) {
            self.given_fingers = Some(fingers);
            let r = self.driver.set_target(
                &ArmTarget {
                    finger_turns: fingers,
                    ..t
                },
                now,
            );
            self.check(r, now);
        }
    }

    /// `engage`: halt and latch. Otherwise a reset of the latch (the arm stays where it is).
    pub fn estop(&mut self, m: &EstopT, now: i64) {
        if m.engage {
            self.requested = None;
            let halted = self.driver.halt(now);
            let why = format!("estop from {}: {}", m.source, m.reason);
            self.fault = why.clone();
            self.latched = Some(why);
            self.check(halted, now);
        } else if self.latched.take().is_some() && self.failed.is_none() {
            self.fault.clear();
        }
    }

    fn mode(&self, s: &ArmState) -> ArmMode {
        let closed = s.finger_turns.iter().sum::<f64>() / 3.0 > 0.5 * FINGER_TURNS_CLOSED;
        if self.latched.is_some() {
            ArmMode::Stopped
        } else if !self.fault.is_empty() {
            ArmMode::Fault
        } else if s.moving && closed {
            ArmMode::Grasping
        } else if s.moving {
            ArmMode::Moving
        } else if closed {
            ArmMode::Holding
        } else {
            ArmMode::Idle
        }
    }

    pub fn status(&mut self, now: i64) -> ArmStatusT {
        self.status_seq += 1;
        let s = self.driver.state();
        ArmStatusT {
            utime: now,
            seq: self.status_seq,
            position: s.position.to_vec(),
            orientation: s.orientation.to_vec(),
            finger_turns: s.finger_turns.to_vec(),
            state: self.mode(&s).code(),
            estop_latched: self.latched.is_some(),
            last_command_seq: self.last_command_seq,
            fault: self.fault.clone(),
        }
    }

    /// One control step: advance the arm, and halt it if the watchdog fires. True when it did.
    pub fn control(&mut self, now: i64) -> bool {
        if self.failed.is_some() {
            return false;
        }
        let stepped = self.driver.step(now);
        if self.check(stepped, now) {
            return true;
        }
        let silent = self
            .last_valid
            .is_none_or(|t| now - t > micros(self.config.watchdog));
        if self.driver.state().moving && silent && self.latched.is_none() {
            self.requested = None;
            let halted = self.driver.halt(now);
            self.fault = format!(
                "watchdog: no valid command for {} ms while moving",
                self.config.watchdog.as_millis()
            );
            self.check(halted, now);
            return true;
        }
        // Arrived since the last step: the fingers may close now.
        self.give(now, false);
        false
    }
}

impl<D: Driver> Node for MicoNode<D> {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        // Heartbeats: the senders' clocks, against which a command's age is judged.
        vec![channels::MICO_COMMAND, channels::ESTOP, channels::HEARTBEAT]
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        self.core.received();
        if channel == channels::MICO_COMMAND {
            match ArmCommandT::decode(data) {
                Ok(m) => {
                    self.core.observe_seq(channel, m.seq, m.utime);
                    if self.accept(&m, now).is_err() {
                        self.core.rejected();
                    }
                }
                Err(_) => self.core.decode_error(),
            }
        } else if channel == channels::HEARTBEAT {
            match HeartbeatT::decode(data) {
                // A rig has a handful of nodes: a stream of made-up names cannot grow this.
                Ok(h) if self.clocks.len() < MAX_CLOCKS || self.clocks.contains_key(&h.node) => {
                    self.clocks.entry(h.node).or_default().observe(h.utime, now)
                }
                Ok(_) => {}
                Err(_) => self.core.decode_error(),
            }
        } else if channel == channels::ESTOP {
            match EstopT::decode(data) {
                Ok(m) => {
                    if self.accept_estop(&m, now).is_err() {
                        self.core.rejected();
                    }
                    // Report the stop (or the reset) at once, not at the next status tick.
                    let st = self.status(now);
                    out.publish(channels::MICO_STATUS, &st);
                }
                Err(_) => self.core.decode_error(),
            }
        }
    }

    fn next_wake(&self) -> i64 {
        self.next_control
            .min(self.next_status)
            .min(self.core.next_beat())
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        if now >= self.next_control {
            let halted = self.control(now);
            self.next_control = now + micros(self.config.control_period);
            if halted {
                let st = self.status(now);
                out.publish(channels::MICO_STATUS, &st);
            }
        }
        if now >= self.next_status {
            let st = self.status(now);
            out.publish(channels::MICO_STATUS, &st);
            self.next_status = now + micros(self.config.status_period);
        }
        let (latched, fault) = (self.latched.is_some(), &self.fault);
        let (stale, age) = self.stale;
        self.core.beat_if_due(now, out, |c| {
            let mut d = format!("latched={latched} fault={fault:?} rejected={}", c.rejected);
            if stale > 0 {
                // Said as long as the node runs: a replay refused is worth seeing late too.
                d.push_str(&format!(
                    " stale_refused={stale} last_stale_age_s={:.1}",
                    age as f64 / 1e6
                ));
            }
            d
        });
    }

    fn failure(&self) -> Option<String> {
        self.failed
            .as_ref()
            .map(|e| format!("the arm's driver: {e}"))
    }

    /// The arm halted (unless the driver already failed) and let go of, and the farewell
    /// heartbeat (whose counters must cover everything the node sent: no status after it is
    /// counted; a failure's status went out when it happened).
    fn stopping(&mut self, now: i64, out: &mut Outbox) {
        if !self.closed {
            self.closed = true;
            if self.failed.is_none() {
                let halted = self.driver.halt(now);
                self.check(halted, now);
            }
            if let Err(e) = self.driver.close() {
                self.fault = format!("{} closing the driver: {e}", self.fault);
                self.failed.get_or_insert(e);
            }
        }
        self.core.farewell(now, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: i64, p: [f64; 3], fingers: f64) -> ArmCommandT {
        ArmCommandT {
            utime: 0,
            seq,
            plan_seq: seq,
            position: p.to_vec(),
            orientation: vec![1.0, 0.0, 0.0, 0.0],
            finger_turns: vec![fingers; 3],
            max_linear_speed: 0.2,
            max_angular_speed: 0.6,
        }
    }

    fn node() -> MicoNode<SimArm> {
        MicoNode::new(SimArm::new([0.0, 0.2, 0.3]), MicoConfig::default(), 0)
    }

    /// `m` as it arrives on `channel` at `now`.
    fn arrive<M: Message>(n: &mut MicoNode<SimArm>, channel: &str, m: &M, now: i64) {
        n.on_message(channel, &m.encode().unwrap(), now, &mut Outbox::default());
    }

    fn planner_beat(utime: i64) -> HeartbeatT {
        HeartbeatT {
            utime,
            node: Role::Planner.name().into(),
            ..HeartbeatT::default()
        }
    }

    #[test]
    fn a_stale_command_is_refused_and_counted_after_the_senders_clock_offset() {
        let mut n = node();
        let at = |utime: i64| ArmCommandT {
            utime,
            ..cmd(1, [0.0, 0.4, 0.3], 0.0)
        };
        let t0 = 3_600_000_000; // an hour into the driver's clock
                                // A command from an hour ago (a replay): refused, counted, the arm never moves.
        assert_eq!(n.accept(&at(1_000), t0), Err(Refusal::Stale(t0 - 1_000)));
        // A fresh one 100 ms old is taken.
        assert!(n.accept(&at(t0 - 100_000), t0).is_ok());
        // The planner's host 600 ms behind: its commands look 600 ms old until its
        // heartbeats tell, then they are judged on its clock.
        assert!(matches!(
            n.accept(&at(t0 - 600_000), t0),
            Err(Refusal::Stale(600_000))
        ));
        arrive(
            &mut n,
            channels::HEARTBEAT,
            &planner_beat(t0 - 600_000 - 500),
            t0,
        );
        assert!(n.accept(&at(t0 + 10_000 - 600_000), t0 + 10_000).is_ok());
        // Heartbeats replayed from the log (an hour behind) are not a correction: they
        // cannot make the replayed commands fresh.
        let mut fresh = node();
        arrive(&mut fresh, channels::HEARTBEAT, &planner_beat(1_000), t0);
        assert!(fresh.accept(&at(2_000), t0).is_err());
        assert_eq!((n.stale_refused(), fresh.stale_refused()), (2, 1));
        // Counted by the node too, and said in its heartbeat.
        arrive(&mut fresh, channels::MICO_COMMAND, &at(3_000), t0);
        assert_eq!(fresh.core.counters.rejected, 1);
        assert_eq!(fresh.stale_refused(), 2);
    }

    #[test]
    fn a_stale_estop_still_latches_but_a_stale_reset_does_not_release() {
        let mut n = node();
        let t0 = 3_600_000_000;
        let stop = |engage: bool, utime: i64| EstopT {
            utime,
            seq: 1,
            engage,
            source: "experimenter".into(),
            reason: "replayed".into(),
        };
        assert!(n.accept_estop(&stop(true, 5), t0).is_ok());
        assert!(n.latched());
        assert!(matches!(
            n.accept_estop(&stop(false, 6), t0),
            Err(Refusal::Stale(_))
        ));
        assert!(n.latched(), "a replayed reset releases nothing");
        assert!(n.accept_estop(&stop(false, t0 - 1_000), t0).is_ok());
        assert!(!n.latched());
    }

    #[test]
    fn moves_at_the_speed_cap_and_closes_the_fingers_first_order_on_arrival() {
        let mut n = node();
        n.command(&cmd(1, [0.0, 0.4, 0.3], 6800.0), 0).unwrap();
        for t in 1..=50 {
            n.control(t * 10_000);
            n.last_valid = Some(t * 10_000); // commands keep coming
        }
        // 0.5 s at 0.2 m/s: 0.1 m of the 0.2 m; on the way the fingers wait.
        let s = n.driver.state();
        assert!((s.position[1] - 0.3).abs() < 1e-9, "{:?}", s.position);
        assert_eq!(s.finger_turns, [0.0; 3], "reach, then grasp");
        // Within 2 cm (after 0.9 s), the fingers follow first order: 1 − e^(−Δt/0.25).
        let mut arrived = None;
        for t in 51..=200 {
            n.control(t * 10_000);
            n.last_valid = Some(t * 10_000);
            if arrived.is_none() && n.driver.state().finger_turns[0] > 0.0 {
                arrived = Some(t * 10_000);
            }
        }
        let arrived = arrived.expect("the fingers close once arrived");
        assert!((900_000..=920_000).contains(&arrived), "{arrived}");
        let s = n.driver.state();
        let want = 6800.0 * (1.0 - (-((2_000_000 - arrived + 10_000) as f64 * 1e-6 / 0.25)).exp());
        assert!(
            (s.finger_turns[0] - want).abs() < 60.0,
            "{} vs {want}",
            s.finger_turns[0]
        );
        // Opening is immediate, wherever the hand is.
        n.command(&cmd(2, [0.0, 0.2, 0.3], 0.0), 2_000_000).unwrap();
        n.control(2_010_000);
        assert!(n.driver.state().finger_turns[0] < s.finger_turns[0]);
    }

    #[test]
    fn workspace_is_clamped_even_if_the_planner_forgot() {
        let scene = Scene::default();
        let mut n = node();
        let t = n.command(&cmd(1, [0.0, 2.0, -0.5], 0.0), 0).unwrap();
        assert!((t.position[2] - PALM_CLEARANCE).abs() < 1e-12);
        assert!(norm3(sub3(t.position, scene.robot_base)) <= scene.reach + 1e-12);
        let inside = clamp_to_workspace([0.1, 0.4, 0.2], &scene);
        assert_eq!(inside, [0.1, 0.4, 0.2]);
    }

    #[test]
    fn invalid_commands_are_refused() {
        let mut n = node();
        let mut bad = cmd(1, [f64::NAN, 0.0, 0.2], 0.0);
        assert!(matches!(n.command(&bad, 0), Err(Refusal::Invalid(_))));
        bad = cmd(1, [0.0, 0.4, 0.2], 7000.0);
        assert!(matches!(n.command(&bad, 0), Err(Refusal::Invalid(_))));
        bad = cmd(1, [0.0, 0.4, 0.2], 0.0);
        bad.orientation = vec![0.5, 0.0, 0.0, 0.0];
        assert!(matches!(n.command(&bad, 0), Err(Refusal::Invalid(_))));
        bad.orientation = vec![1.0, 0.0, 0.0];
        assert!(matches!(n.command(&bad, 0), Err(Refusal::Invalid(_))));
        bad = cmd(1, [0.0, 0.4, 0.2], 0.0);
        bad.max_linear_speed = 0.0;
        assert!(matches!(n.command(&bad, 0), Err(Refusal::Invalid(_))));
        assert!(!n.driver.state().moving);
    }

    #[test]
    fn estop_latches_until_reset_and_the_reset_does_not_move() {
        let mut n = node();
        n.command(&cmd(1, [0.0, 0.4, 0.3], 0.0), 0).unwrap();
        let stop = EstopT {
            utime: 0,
            seq: 1,
            engage: true,
            source: "experimenter".into(),
            reason: "test".into(),
        };
        n.estop(&stop, 10_000);
        assert!(!n.driver.state().moving);
        assert_eq!(
            n.command(&cmd(2, [0.0, 0.5, 0.3], 0.0), 20_000),
            Err(Refusal::Latched)
        );
        let st = n.status(20_000);
        assert!(st.estop_latched && st.state == ArmStatusT::STATE_STOPPED);
        assert!(st.fault.contains("experimenter"));
        n.estop(
            &EstopT {
                engage: false,
                ..stop
            },
            30_000,
        );
        assert!(
            !n.latched() && !n.driver.state().moving,
            "a reset does not resume"
        );
        assert!(n.command(&cmd(3, [0.0, 0.5, 0.3], 0.0), 40_000).is_ok());
    }

    #[test]
    fn watchdog_halts_a_moving_arm_without_commands_and_says_why() {
        let mut n = node();
        n.command(&cmd(1, [0.0, 0.5, 0.3], 0.0), 0).unwrap();
        let mut halted_at = None;
        for t in 1..=40 {
            if n.control(t * 10_000) {
                halted_at = Some(t * 10_000);
                break;
            }
        }
        // The first control step more than 250 ms after the command.
        assert_eq!(halted_at, Some(260_000));
        assert!(!n.driver.state().moving);
        let st = n.status(260_000);
        assert_eq!(st.state, ArmStatusT::STATE_FAULT);
        assert!(st.fault.starts_with("watchdog"), "{}", st.fault);
        // An arm at rest is not a watchdog case; a new command clears the fault.
        assert!(!n.control(600_000));
        n.command(&cmd(2, [0.0, 0.4, 0.3], 0.0), 600_000).unwrap();
        assert!(n.fault().is_empty());
    }

    #[test]
    fn hostile_bytes_are_counted_and_survived() {
        let mut n = node();
        let mut out = Outbox::default();
        for junk in [&b""[..], b"\x00\x01\x02", &[0xffu8; 64][..]] {
            n.on_message(channels::MICO_COMMAND, junk, 0, &mut out);
            n.on_message(channels::ESTOP, junk, 0, &mut out);
        }
        assert_eq!(n.core.counters.decode_errors, 6);
        assert!(!n.latched());
    }

    /// The simulated arm with calls that fail on purpose, and a record of every call.
    struct Flaky {
        arm: SimArm,
        fail_step_at: Option<i64>,
        fail_set_target: bool,
        fail_halt: bool,
        calls: Vec<&'static str>,
    }

    impl Flaky {
        fn new() -> Flaky {
            Flaky {
                arm: SimArm::new([0.0, 0.2, 0.3]),
                fail_step_at: None,
                fail_set_target: false,
                fail_halt: false,
                calls: Vec::new(),
            }
        }
    }

    fn sdk_error(call: &'static str) -> DriverError {
        DriverError::Call {
            call,
            code: 1015,
            name: "ERROR_NO_DEVICE_FOUND".into(),
            hint: "is the arm on USB and powered?".into(),
        }
    }

    impl Driver for Flaky {
        fn set_target(&mut self, target: &ArmTarget, now: i64) -> Result<(), DriverError> {
            self.calls.push("set_target");
            if self.fail_set_target {
                return Err(sdk_error("SendBasicTrajectory"));
            }
            self.arm.set_target(target, now)
        }

        fn halt(&mut self, now: i64) -> Result<(), DriverError> {
            self.calls.push("halt");
            if self.fail_halt {
                return Err(DriverError::Lost("USB unplugged".into()));
            }
            self.arm.halt(now)
        }

        fn step(&mut self, now: i64) -> Result<(), DriverError> {
            self.calls.push("step");
            if self.fail_step_at.is_some_and(|t| now >= t) {
                return Err(sdk_error("GetCartesianPosition"));
            }
            self.arm.step(now)
        }

        fn state(&self) -> ArmState {
            self.arm.state()
        }

        fn close(&mut self) -> Result<(), DriverError> {
            self.calls.push("close");
            Ok(())
        }
    }

    fn flaky(edit: impl FnOnce(&mut Flaky)) -> MicoNode<Flaky> {
        let mut d = Flaky::new();
        edit(&mut d);
        MicoNode::new(d, MicoConfig::default(), 0)
    }

    #[test]
    fn a_driver_error_halts_the_arm_and_stops_the_node_with_that_error() {
        let mut n = flaky(|d| d.fail_step_at = Some(50_000));
        n.command(&cmd(1, [0.0, 0.4, 0.3], 0.0), 0).unwrap();
        let mut out = Outbox::default();
        n.on_wake(10_000, &mut out);
        assert!(n.failure().is_none() && n.driver().state().moving);
        n.on_wake(60_000, &mut out);
        // Halted through the driver, right after the failed call, and said at once.
        assert_eq!(
            n.driver().calls.iter().rev().take(2).collect::<Vec<_>>(),
            [&"halt", &"step"]
        );
        assert!(!n.driver().state().moving);
        let why = n.failure().unwrap();
        assert!(
            why.contains("GetCartesianPosition failed with 1015 (ERROR_NO_DEVICE_FOUND)"),
            "{why}"
        );
        let statuses: Vec<ArmStatusT> = out
            .messages()
            .iter()
            .filter(|(c, _)| c == channels::MICO_STATUS)
            .map(|(_, d)| ArmStatusT::decode(d).unwrap())
            .collect();
        let last = statuses.last().unwrap();
        assert_eq!(last.state, ArmStatusT::STATE_FAULT);
        assert!(
            last.fault.contains("ERROR_NO_DEVICE_FOUND"),
            "{}",
            last.fault
        );
        // Nothing more is asked of the arm, and nothing moves it.
        let calls = n.driver().calls.len();
        n.on_wake(200_000, &mut out);
        assert_eq!(
            n.command(&cmd(2, [0.0, 0.5, 0.3], 0.0), 200_000),
            Err(Refusal::Failed)
        );
        assert_eq!(n.driver().calls.len(), calls);
        // Stopping lets go of the arm once, without asking the failed driver to halt again.
        let mut out = Outbox::default();
        n.stopping(300_000, &mut out);
        n.stopping(300_000, &mut out);
        assert_eq!(n.driver().calls[calls..], ["close"]);
    }

    #[test]
    fn a_refused_target_or_a_failed_halt_is_the_node_s_fault_too() {
        let mut n = flaky(|d| d.fail_set_target = true);
        assert_eq!(
            n.command(&cmd(1, [0.0, 0.4, 0.3], 0.0), 0),
            Err(Refusal::Failed)
        );
        assert!(n.failure().unwrap().contains("SendBasicTrajectory"));
        assert_eq!(n.driver().calls.last(), Some(&"halt"));
        // An e-stop whose halt fails: latched, and the node stops saying both.
        let mut n = flaky(|d| d.fail_halt = true);
        n.command(&cmd(1, [0.0, 0.4, 0.3], 0.0), 0).unwrap();
        n.estop(
            &EstopT {
                utime: 0,
                seq: 1,
                engage: true,
                source: "experimenter".into(),
                reason: "test".into(),
            },
            10_000,
        );
        assert!(n.latched());
        let st = n.status(10_000);
        assert!(st.fault.contains("USB unplugged"), "{}", st.fault);
        assert!(n
            .failure()
            .unwrap()
            .contains("the arm stopped answering: USB unplugged"));
        // A healthy stop halts, then closes.
        let mut n = flaky(|_| {});
        n.command(&cmd(1, [0.0, 0.4, 0.3], 0.0), 0).unwrap();
        n.stopping(10_000, &mut Outbox::default());
        assert_eq!(
            n.driver().calls[n.driver().calls.len() - 2..],
            ["halt", "close"]
        );
        assert!(n.failure().is_none() && !n.driver().state().moving);
    }
}
