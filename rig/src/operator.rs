//! The simulated operator and tracker (`telestudy node tracker --source sim`): a participant
//! whose hand is published as `HAND_POSE` at 30 Hz, driven by `TRIAL_CONTROL` (the task the
//! operator was told), watching the robot on the screen (`MICO_STATUS`) and the cup
//! (`WORLD_STATE`). The mechanisms, per trial:
//!
//! 1. **Between trials** the hand rests off the table, out of the camera's view (samples say
//!    `tracking = false`, so the planner holds). At the start the operator reads the task
//!    (a reaction time), brings the hand into view and starts toward the cup.
//! 2. **Sub-movements, no depth perception.** The operator steers the *robot* by eye, in
//!    sub-movements: look at the screen, judge how far the robot's palm is from where they
//!    want it (their own grasp for the task: the human hand's ground-truth region plus their
//!    bias and a per-attempt variation: the physical discrepancy the paper is about), move the
//!    hand a fraction of that (their gain) in a minimum-jerk movement whose duration follows
//!    Fitts' law, wait for the robot to settle, look again. Seen through a camera the robot's
//!    depth (the axis away from the operator) is misjudged by several centimetres per look,
//!    the other axes by millimetres; movements land with an error that grows with their
//!    length. Close enough (as they see it), or out of patience, they close the hand: the
//!    grasp is theirs to trigger (the planner node never closes the robot's fingers further
//!    than the operator's).
//! 3. **Over-reaction, and letting the robot do it.** When the robot is visibly not where their
//!    hand is (the controller took over), operators correct more than needed: the gain is
//!    multiplied by their over-reaction factor (≥ 1), so autonomy can make them fight the
//!    robot. They also watch whether the robot follows their sub-movements at all; one that
//!    does not is not theirs to steer, and their corrections fade back to their own grasp.
//!    A robot doing its own thing within [`TRUST_NEAR`] of where they want it has, as they see
//!    it, found its grasp: they close.
//! 4. **Without haptics** the operator only learns the result from the cup: a slip (the
//!    attempts rose, the cup still stands) makes them open, back off, think, change their grasp
//!    a little (exploring: position, tilt and closure) and approach again; a fallen cup ends
//!    the effort; success holds until the trial ends.
//!
//! Every sample adds the tracker's noise (white on the palm, larger on the fingers' curl) and a
//! physiological tremor (8–12 Hz). A [`Profile`] is drawn
//! from the participant's seed, so a participant is reproducible; nothing in it depends on the
//! controller.

use std::time::Duration;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, HandPoseT, TrialControlT, WorldStateT};
use planner::schema::rotvec_to_quaternion;
use planner::{Hand, Scene, Task};

use crate::affordance::{Affordance, OPEN};
use crate::bus::Node;
use crate::geometry::{add3, norm3, scale3, sub3};
use crate::node_core::NodeCore;
use crate::outbox::Outbox;
use crate::random::{normal, uniform, SplitMix64};
use crate::role::Role;
use crate::wire::{Code, ObjectState, Phase};

/// One simulated participant.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub seed: u64,
    /// Offset of this participant's grasp from the human region's centre (m, rad, closure).
    pub bias_position: [f64; 3],
    pub bias_rotation: [f64; 3],
    pub bias_closure: f64,
    /// 0.3 (novice) … 1 (expert): movement time, gain and precision.
    pub skill: f64,
    /// White noise on the palm position, m (σ).
    pub noise: f64,
    pub tremor_amplitude: f64,
    pub tremor_hz: f64,
    /// ≥ 1: how much more than needed the operator corrects a robot that does its own thing.
    pub overreaction: f64,
    /// Seconds from the start of a trial to the first movement (reading the task).
    pub reaction: f64,
    /// Fraction of the perceived error one sub-movement corrects.
    pub gain: f64,
    /// Seconds spent looking between sub-movements.
    pub dwell: f64,
    /// Misjudged depth of the robot per look, m (σ).
    pub depth_error: f64,
    /// How close (as seen) is close enough to close the hand, m.
    pub tolerance: f64,
    /// Seconds to close the hand.
    pub close: f64,
}

/// Keeps profile draws apart from the other seeded streams of the same participant seed.
const PROFILE_SALT: u64 = 0x0be7_a70f_5eed_0001;

impl Profile {
    /// The participant drawn from `seed` (the same seed, the same participant).
    pub fn for_participant(seed: u64) -> Profile {
        let mut r = SplitMix64::new(seed ^ PROFILE_SALT);
        let mut n = |sd: f64| sd * normal(&mut r);
        let bias_position = [n(0.012), n(0.012), n(0.010)];
        let bias_rotation = [n(0.08), n(0.08), n(0.08)];
        let bias_closure = n(0.05);
        let mut u = SplitMix64::new(seed.wrapping_add(0x9e37_79b9_7f4a_7c15));
        let mut uni = |lo: f64, hi: f64| lo + (hi - lo) * uniform(&mut u);
        let skill = uni(0.3, 1.0);
        Profile {
            seed,
            bias_position,
            bias_rotation,
            bias_closure,
            skill,
            noise: uni(0.001, 0.004),
            tremor_amplitude: uni(0.0005, 0.003),
            tremor_hz: uni(8.0, 12.0),
            overreaction: uni(1.2, 2.5),
            reaction: uni(1.5, 3.0),
            gain: 0.5 + 0.3 * skill + uni(-0.05, 0.05),
            dwell: uni(1.0, 2.0),
            depth_error: uni(0.012, 0.03),
            tolerance: uni(0.008, 0.016),
            close: uni(0.8, 1.6),
        }
    }
}

#[derive(Debug, Clone)]
pub struct OperatorConfig {
    pub scene: Scene,
    /// HAND_POSE rate, Hz.
    pub rate_hz: f64,
    pub heartbeat_period: Duration,
    /// Where the hand comes into view (table frame, m).
    pub rest: [f64; 3],
    /// Between trials the hand stays in view at `rest` instead of leaving the table: the
    /// experimenter holding a hand over the table for `rig check`.
    pub idle_in_view: bool,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            scene: Scene::default(),
            rate_hz: 30.0,
            heartbeat_period: Duration::from_secs(1),
            rest: [-0.25, 0.25, 0.30],
            idle_in_view: false,
        }
    }
}

/// Where the operator's hand is in its movement.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Off the table, out of view.
    Away,
    /// In view at rest, reading the task.
    Reading { until: i64 },
    /// A sub-movement of the palm.
    Move {
        from: [f64; 3],
        to: [f64; 3],
        t0: i64,
        duration: i64,
    },
    /// Looking at the screen before the next sub-movement.
    Dwell { until: i64 },
    /// Closing the hand.
    Close { t0: i64 },
    /// Closed, waiting to see what the cup does.
    Wait { until: i64 },
    /// Opening and backing off after a slip.
    Retreat { from: [f64; 3], t0: i64 },
    /// Success: holding until the trial ends.
    Hold,
    /// The cup fell: the hand goes back.
    GiveUp { from: [f64; 3], t0: i64 },
}

/// The simulated operator and tracker.
pub struct Operator {
    profile: Profile,
    config: OperatorConfig,
    rng: SplitMix64,
    motion: Motion,
    task: Option<Task>,
    /// This attempt's grasp: palm relative to the cup, rotation vector, closure.
    goal: ([f64; 3], [f64; 3], f64),
    /// Where the palm is (without noise), table frame.
    palm: [f64; 3],
    /// The hand's rotation vector now, and at the start of the current movement.
    rotation: [f64; 3],
    rotation_from: [f64; 3],
    closure: f64,
    /// The operator's belief of the robot's offset from their hand, m.
    correction: [f64; 3],
    /// How much the robot has followed the hand's sub-movements in this trial, 0 … 1.
    response: f64,
    /// Palm and robot (as seen) at the last look.
    last_look: Option<([f64; 3], [f64; 3])>,
    attempts_seen: i32,
    /// The world has reported this trial's fresh start: what it says next is about this
    /// trial, not a late report on the last one.
    fresh: bool,
    /// Looks in this approach.
    looks: u32,
    last_robot: Option<([f64; 3], i64)>,
    robot_moving: bool,
    tremor_phase: [f64; 3],
    core: NodeCore,
    seq: i64,
    next_sample: i64,
}

/// Minimum-jerk profile: 0 → 1 with zero velocity and acceleration at both ends.
fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// Tracking noise per sample on the palm's rotation (rad) and on each finger's closure: a
/// camera tracker's estimates of finger curl are far noisier than of the palm.
const ROTATION_NOISE: f64 = 0.02;
const FINGER_NOISE: f64 = 0.04;
/// How far toward their grasp's closure the fingers pre-shape near the cup.
const PRESHAPE: f64 = 0.35;
const RETREAT_S: f64 = 1.2;
/// After a slip, seconds spent working out what to do differently.
const THINK_S: f64 = 1.5;
/// Seconds waiting, hand closed, for the cup's verdict.
const WAIT_S: f64 = 1.0;
/// Looks before an operator closes the hand anyway.
const PATIENCE: u32 = 6;
/// The robot is "not where my hand is" beyond this, m.
const AUTONOMY_SEEN: f64 = 0.03;
/// A robot doing its own thing this close (as seen) to the operator's grasp is let close, m.
pub const TRUST_NEAR: f64 = 0.06;
/// Sub-movements shorter than this (m) say nothing about whether the robot follows.
const RESPONSE_MIN_MOVE: f64 = 0.005;
/// The farthest an operator shifts their hand from their own grasp to correct the robot, m.
const MAX_CORRECTION: f64 = 0.06;

fn us(s: f64) -> i64 {
    (s * 1e6).round() as i64
}

impl Operator {
    pub fn new(profile: Profile, config: OperatorConfig, now: i64) -> Operator {
        let mut rng = SplitMix64::new(profile.seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 1);
        let tremor_phase = std::array::from_fn(|_| uniform(&mut rng) * std::f64::consts::TAU);
        Operator {
            rng,
            motion: Motion::Away,
            task: None,
            goal: ([0.0; 3], [0.0; 3], 0.0),
            palm: config.rest,
            rotation: [0.0; 3],
            rotation_from: [0.0; 3],
            closure: OPEN,
            correction: [0.0; 3],
            response: 1.0,
            last_look: None,
            attempts_seen: 0,
            fresh: false,
            looks: 0,
            last_robot: None,
            robot_moving: false,
            tremor_phase,
            core: NodeCore::new(Role::Tracker.name(), now, config.heartbeat_period),
            seq: 0,
            next_sample: now,
            profile,
            config,
        }
    }

    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    fn period(&self) -> i64 {
        (1e6 / self.config.rate_hz).round().max(1.0) as i64
    }

    fn gauss(&mut self, sd: f64) -> f64 {
        sd * normal(&mut self.rng)
    }

    /// The participant's own grasp for `task` (before this attempt's variation).
    fn goal_for(&self, task: Task) -> ([f64; 3], [f64; 3], f64) {
        let human = Affordance::for_hand(Hand::Human);
        let c = &human.region(task).centre;
        let p = &self.profile;
        (
            std::array::from_fn(|i| c[i] + p.bias_position[i]),
            std::array::from_fn(|i| c[3 + i] + p.bias_rotation[i]),
            (c[6] + p.bias_closure).clamp(0.0, 1.0),
        )
    }

    /// Where the operator wants the robot's palm (table frame).
    fn target(&self) -> [f64; 3] {
        add3(self.config.scene.object, self.goal.0)
    }

    /// Varies this attempt's grasp: people do not grasp the same way twice, and after a
    /// failure they try something a little different.
    fn vary_goal(&mut self, scale: f64) {
        let (mut p, mut r, mut c) = self.goal;
        for v in &mut p {
            *v += self.gauss(0.008 * scale);
        }
        for v in &mut r {
            *v += self.gauss(0.10 * scale);
        }
        c = (c + self.gauss(0.06 * scale)).clamp(0.0, 1.0);
        self.goal = (p, r, c);
    }

    /// A sub-movement from the palm to `to`: Fitts' law, slower for the less skilled.
    fn move_to(&mut self, to: [f64; 3], now: i64) {
        let d = norm3(sub3(to, self.palm));
        let bits = (1.0 + d / 0.01).log2();
        let slow = 1.6 - 0.6 * self.profile.skill;
        let seconds = (0.45 + 0.3 * bits) * slow;
        self.rotation_from = self.rotation;
        self.motion = Motion::Move {
            from: self.palm,
            to,
            t0: now,
            duration: us(seconds),
        };
    }

    /// A look at the screen: close the hand, or plan the next sub-movement. The operator aims
    /// their hand at their own grasp, shifted by what they believe the robot's offset from
    /// their hand to be (`correction`), which each look updates from what they see.
    fn look(&mut self, now: i64) {
        self.looks += 1;
        let target = self.target();
        let aim = add3(target, self.correction);
        let far = norm3(sub3(aim, self.palm)) > 0.10;
        let robot = match self.last_robot {
            Some((r, _)) if !far => r,
            // On the way to the cup, or nothing on the screen yet: head for it.
            _ => {
                self.move_to(aim, now);
                return;
            }
        };
        // The camera shows depth (y, away from the operator) poorly.
        let depth = self.profile.depth_error;
        let seen = [
            robot[0] + self.gauss(0.003),
            robot[1] + self.gauss(depth),
            robot[2] + self.gauss(0.003),
        ];
        // A robot visibly doing its own thing (not where the hand is) that has come to rest
        // near the operator's grasp has, as they see it, found its grasp: they let it close.
        let autonomy = norm3(sub3(robot, self.palm)) > AUTONOMY_SEEN;
        let miss = norm3(sub3(target, seen));
        let let_it = autonomy && miss < TRUST_NEAR;
        if miss < self.profile.tolerance || let_it || self.looks > PATIENCE {
            self.motion = Motion::Close { t0: now };
            return;
        }
        // Where the robot sits relative to the hand, as seen; a robot visibly doing its own
        // thing makes the operator over-correct.
        let offset = sub3(self.palm, seen);
        let k = self.profile.gain
            * if autonomy {
                self.profile.overreaction
            } else {
                1.0
            };
        // How much the robot followed the hand since the last look: corrections only make
        // sense for a robot that follows. One that does not is, in the operator's eyes, not
        // theirs to steer, and they fall back to their own grasp.
        if let Some((palm0, seen0)) = self.last_look {
            let moved = sub3(self.palm, palm0);
            let m2 = moved.iter().map(|v| v * v).sum::<f64>();
            if m2 > RESPONSE_MIN_MOVE * RESPONSE_MIN_MOVE {
                let along = sub3(seen, seen0)
                    .iter()
                    .zip(&moved)
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
                let r = (along / m2).clamp(0.0, 1.0);
                self.response = 0.5 * self.response + 0.5 * r;
            }
        }
        self.last_look = Some((self.palm, seen));
        let c = add3(self.correction, scale3(sub3(offset, self.correction), k));
        let n = norm3(c);
        let c = if n > MAX_CORRECTION {
            scale3(c, MAX_CORRECTION / n)
        } else {
            c
        };
        self.correction = scale3(c, self.response);
        let aim = add3(target, self.correction);
        let len = norm3(sub3(aim, self.palm));
        let sd = 0.002 + 0.06 * len * (1.3 - 0.3 * self.profile.skill);
        let mut to: [f64; 3] = std::array::from_fn(|i| aim[i] + self.gauss(sd));
        // A hand stays above the table.
        to[2] = to[2].max(self.config.scene.object[2] + 0.01);
        self.move_to(to, now);
    }

    pub fn trial(&mut self, m: &TrialControlT, now: i64) {
        match Phase::from_code(m.phase) {
            Ok(Phase::Start | Phase::Training) => {
                let Ok(task) = Task::from_code(m.task) else {
                    self.core.rejected();
                    return;
                };
                self.task = Some(task);
                self.goal = self.goal_for(task);
                self.vary_goal(1.0);
                self.attempts_seen = 0;
                self.correction = [0.0; 3];
                self.response = 1.0;
                self.last_look = None;
                self.fresh = false;
                self.looks = 0;
                self.palm = self.config.rest;
                self.closure = OPEN;
                self.rotation = scale3(self.goal.1, 0.5);
                let reading = self.profile.reaction + uniform(&mut self.rng) * 0.5;
                self.motion = Motion::Reading {
                    until: now + us(reading),
                };
            }
            Ok(Phase::AttemptReset) => {
                // The experimenter stood the cup up again: approach anew.
                if self.task.is_some() {
                    self.motion = Motion::Retreat {
                        from: self.palm,
                        t0: now,
                    };
                }
            }
            Ok(Phase::End | Phase::Abort) => {
                self.task = None;
                self.motion = Motion::Away;
            }
            Err(_) => {}
        }
    }

    /// The robot as the screen shows it.
    pub fn robot(&mut self, m: &ArmStatusT, now: i64) {
        let Ok(p) = <[f64; 3]>::try_from(m.position.as_slice()) else {
            self.core.rejected();
            return;
        };
        if p.iter()
            .any(|v| !v.is_finite() || v.abs() > planner::schema::MAX_POSITION)
        {
            self.core.rejected();
            return;
        }
        self.robot_moving = self
            .last_robot
            .is_some_and(|(q, t)| now > t && norm3(sub3(p, q)) / ((now - t) as f64 * 1e-6) > 0.02);
        self.last_robot = Some((p, now));
    }

    pub fn world(&mut self, m: &WorldStateT, now: i64) {
        if self.task.is_none() || crate::wire::world_task(m.task) != Ok(self.task) {
            return;
        }
        let state = ObjectState::from_code(m.object_state);
        if !self.fresh {
            self.fresh = state == Ok(ObjectState::Standing) && m.attempts == 0;
            return;
        }
        match state {
            Ok(ObjectState::Fallen) if !matches!(self.motion, Motion::GiveUp { .. }) => {
                self.motion = Motion::GiveUp {
                    from: self.palm,
                    t0: now,
                };
            }
            Ok(ObjectState::Grasped | ObjectState::Delivered) => self.motion = Motion::Hold,
            Ok(ObjectState::Standing) if m.attempts > self.attempts_seen => {
                self.attempts_seen = m.attempts;
                self.motion = Motion::Retreat {
                    from: self.palm,
                    t0: now,
                };
            }
            _ => {}
        }
    }

    /// Advances the hand to `now` and returns the sample the tracker sees.
    pub fn sample(&mut self, now: i64) -> HandPoseT {
        let mut tracking = true;
        match self.motion {
            Motion::Away if self.config.idle_in_view => self.palm = self.config.rest,
            Motion::Away => tracking = false,
            Motion::Reading { until } => {
                self.palm = self.config.rest;
                if now >= until {
                    self.look(now);
                }
            }
            Motion::Move {
                from,
                to,
                t0,
                duration,
            } => {
                let tau = (now - t0) as f64 / duration.max(1) as f64;
                let s = min_jerk(tau);
                self.palm = std::array::from_fn(|i| from[i] + s * (to[i] - from[i]));
                // The hand shapes its grasp's orientation on the way.
                let goal = self.goal.1;
                self.rotation = std::array::from_fn(|i| {
                    self.rotation_from[i] + s * (goal[i] - self.rotation_from[i])
                });
                // Near the cup the hand pre-shapes, half-way to its grasp, below a grip.
                let near = norm3(sub3(self.palm, self.target())) < 0.10;
                let shaped = OPEN + PRESHAPE * (self.goal.2 - OPEN);
                let want = if near { shaped } else { OPEN };
                self.closure += (want - self.closure) * 0.1;
                if tau >= 1.0 {
                    let dwell = self.profile.dwell * (0.7 + 0.6 * uniform(&mut self.rng));
                    self.motion = Motion::Dwell {
                        until: now + us(dwell),
                    };
                }
            }
            Motion::Dwell { until } => {
                // Looks once the robot has (nearly) settled, or after a while anyway.
                if now >= until && (!self.robot_moving || now >= until + 1_500_000) {
                    self.look(now);
                }
            }
            Motion::Close { t0 } => {
                let s = ((now - t0) as f64 * 1e-6 / self.profile.close).clamp(0.0, 1.0);
                let from = OPEN + PRESHAPE * (self.goal.2 - OPEN);
                self.closure = from + s * (self.goal.2 - from);
                if s >= 1.0 {
                    self.motion = Motion::Wait {
                        until: now + us(WAIT_S),
                    };
                }
            }
            Motion::Wait { until } => {
                if now >= until {
                    // Nothing happened: not in contact, as it turns out. Look again.
                    self.looks = 0;
                    self.closure = OPEN;
                    self.look(now);
                }
            }
            Motion::Retreat { from, t0 } => {
                let s = (now - t0) as f64 * 1e-6;
                self.closure = OPEN;
                // Back and up, away from the cup.
                let back = [-0.05, 0.0, 0.04];
                self.palm = add3(from, scale3(back, min_jerk(s / RETREAT_S)));
                if s >= RETREAT_S + THINK_S {
                    self.vary_goal(1.0);
                    self.looks = 0;
                    self.look(now);
                }
            }
            Motion::Hold => {}
            Motion::GiveUp { from, t0 } => {
                let s = min_jerk((now - t0) as f64 * 1e-6 / 1.5);
                let rest = self.config.rest;
                self.palm = std::array::from_fn(|i| from[i] + s * (rest[i] - from[i]));
                self.closure = OPEN;
            }
        }
        let t = now as f64 * 1e-6;
        let p = &self.profile;
        let shaky: [f64; 3] = std::array::from_fn(|i| {
            let tremor = p.tremor_amplitude
                * (std::f64::consts::TAU * p.tremor_hz * t + self.tremor_phase[i]).sin();
            self.palm[i] + tremor + p.noise * normal(&mut self.rng)
        });
        let rot: [f64; 3] =
            std::array::from_fn(|i| self.rotation[i] + ROTATION_NOISE * normal(&mut self.rng));
        let fingers: Vec<f32> = (0..5)
            .map(|k| {
                // The thumb closes a little less than the others.
                let own = if k == 0 { -0.05 } else { 0.0 };
                (self.closure + own + FINGER_NOISE * normal(&mut self.rng)).clamp(0.0, 1.0) as f32
            })
            .collect();
        self.seq += 1;
        if !tracking {
            return HandPoseT {
                utime: now,
                seq: self.seq,
                tracking: false,
                confidence: 0.0,
                position: vec![0.0; 3],
                orientation: vec![1.0, 0.0, 0.0, 0.0],
                fingers: vec![0.0; 5],
                lost: HandPoseT::LOST_NO_HAND,
            };
        }
        HandPoseT {
            utime: now,
            seq: self.seq,
            tracking: true,
            confidence: 0.95,
            position: shaky.to_vec(),
            orientation: rotvec_to_quaternion(rot).to_vec(),
            fingers,
            lost: HandPoseT::LOST_NONE,
        }
    }
}

impl Node for Operator {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        vec![
            channels::TRIAL_CONTROL,
            channels::MICO_STATUS,
            channels::WORLD_STATE,
        ]
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, _out: &mut Outbox) {
        self.core.received();
        let seq = match channel {
            c if c == channels::TRIAL_CONTROL => {
                match TrialControlT::decode(data) {
                    // The orchestrator repeats each TRIAL_CONTROL until the next: once is
                    // enough, and one older than what was acted on is superseded.
                    Ok(m) => {
                        if self.core.observe_seq(channel, m.seq, m.utime).is_newest() {
                            self.trial(&m, now);
                        }
                    }
                    Err(_) => self.core.decode_error(),
                }
                return;
            }
            c if c == channels::MICO_STATUS => ArmStatusT::decode(data).map(|m| {
                self.robot(&m, now);
                (m.seq, m.utime)
            }),
            c if c == channels::WORLD_STATE => WorldStateT::decode(data).map(|m| {
                self.world(&m, now);
                (m.seq, m.utime)
            }),
            _ => return,
        };
        match seq {
            Ok((seq, utime)) => {
                self.core.observe_seq(channel, seq, utime);
            }
            Err(_) => self.core.decode_error(),
        }
    }

    fn next_wake(&self) -> i64 {
        self.next_sample.min(self.core.next_beat())
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        if now >= self.next_sample {
            let m = self.sample(now);
            out.publish(channels::HAND_POSE, &m);
            // On schedule, not drifting with late wake-ups.
            self.next_sample += self.period();
            if self.next_sample <= now {
                self.next_sample = now + self.period();
            }
        }
        let motion = match self.motion {
            Motion::Away => "away",
            Motion::Reading { .. } => "reading",
            Motion::Move { .. } => "move",
            Motion::Dwell { .. } => "look",
            Motion::Close { .. } => "close",
            Motion::Wait { .. } => "wait",
            Motion::Retreat { .. } => "retreat",
            Motion::Hold => "hold",
            Motion::GiveUp { .. } => "give-up",
        };
        let seed = self.profile.seed;
        self.core.beat_if_due(now, out, |_| {
            format!("source=sim participant_seed={seed} phase={motion}")
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start(task: i8) -> TrialControlT {
        TrialControlT {
            task,
            phase: TrialControlT::PHASE_START,
            ..Default::default()
        }
    }

    fn status(p: [f64; 3]) -> ArmStatusT {
        ArmStatusT {
            position: p.to_vec(),
            ..Default::default()
        }
    }

    #[test]
    fn participants_are_reproducible_and_differ() {
        assert_eq!(Profile::for_participant(7), Profile::for_participant(7));
        assert_ne!(Profile::for_participant(7), Profile::for_participant(8));
        let p = Profile::for_participant(7);
        assert!((0.3..=1.0).contains(&p.skill) && p.overreaction >= 1.0);
    }

    #[test]
    fn out_of_view_between_trials_and_steering_a_mimicking_robot_to_the_cup() {
        let mut op = Operator::new(Profile::for_participant(3), OperatorConfig::default(), 0);
        assert!(
            !op.sample(0).tracking,
            "no trial: the hand is off the table"
        );
        op.trial(&start(TrialControlT::TASK_USE), 0);
        // A robot that mimics the hand (status at 10 Hz), until the hand closes.
        let mut last = op.sample(0);
        let mut closed_at = None;
        for i in 1..=900 {
            let t = i * 33_333;
            if i % 3 == 0 {
                let p = [last.position[0], last.position[1], last.position[2]];
                op.robot(&status(p), t);
            }
            last = op.sample(t);
            if closed_at.is_none() && last.fingers[1] > 0.4 {
                closed_at = Some(t);
            }
        }
        assert!(last.tracking);
        let closed_at = closed_at.expect("the hand closes");
        // Sub-movements and looks take seconds, as people need.
        assert!(
            (3_000_000..25_000_000).contains(&closed_at),
            "closed after {closed_at} µs"
        );
        let p = [last.position[0], last.position[1], last.position[2]];
        assert!(
            norm3(sub3(p, op.target())) < 0.06,
            "{p:?} vs {:?}",
            op.target()
        );
    }

    #[test]
    fn retreats_after_a_slip_and_gives_up_when_the_cup_falls() {
        let mut op = Operator::new(Profile::for_participant(3), OperatorConfig::default(), 0);
        op.trial(&start(TrialControlT::TASK_USE), 0);
        // A late report on the last trial is not believed; the fresh start is.
        op.world(
            &WorldStateT {
                object_state: WorldStateT::OBJECT_GRASPED,
                attempts: 1,
                ..Default::default()
            },
            10,
        );
        assert!(matches!(op.motion, Motion::Reading { .. }));
        op.world(&WorldStateT::default(), 20);
        op.closure = 0.8;
        op.world(
            &WorldStateT {
                object_state: WorldStateT::OBJECT_STANDING,
                attempts: 1,
                ..Default::default()
            },
            1_000_000,
        );
        let s = op.sample(1_100_000);
        assert!(f64::from(s.fingers[1]) < 0.2, "opens to try again");
        assert!(matches!(op.motion, Motion::Retreat { .. }));
        op.world(
            &WorldStateT {
                object_state: WorldStateT::OBJECT_FALLEN,
                attempts: 2,
                ..Default::default()
            },
            2_000_000,
        );
        assert!(matches!(op.motion, Motion::GiveUp { .. }));
    }
}
