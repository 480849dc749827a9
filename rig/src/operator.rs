//! The simulated operator and tracker (`telestudy node tracker --source sim`): a participant
//! whose hand is published as `HAND_POSE` at 30 Hz, driven by `TRIAL_CONTROL` (the task the
//! operator was told), watching `MICO_STATUS` and `WORLD_STATE`.
//!
//! The operator model, per trial:
//! 1. At rest until the trial starts; then, after a reaction time, a minimum-jerk reach from
//!    the rest pose toward the participant's **own** preferred grasp for the task: the human
//!    hand's ground-truth task region (which differs from the MICO's: the physical discrepancy
//!    the paper is about) plus the participant's bias. Slower for less skilled participants.
//! 2. At the cup the hand closes over 0.6 s and holds.
//! 3. Throughout the end of the reach and the hold the operator watches the robot: where it is
//!    away from where the operator wants it, they shift their own hand the other way, by
//!    their gain times an over-reaction factor (≥ 1: operators fight too much autonomy).
//! 4. A failed attempt (attempts rose, cup still standing): open, back off, re-approach. A
//!    fallen cup ends the effort; success holds until the trial ends.
//!
//! Every sample adds white noise and a physiological tremor (8–12 Hz). A [`Profile`] is drawn
//! from the participant's seed, so a participant is reproducible.

use std::time::Duration;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, HandPoseT, TrialControlT, WorldStateT};
use planner::schema::rotvec_to_quaternion;
use planner::{Hand, Scene, Task};

use crate::affordance::Affordance;
use crate::bus::{Node, Outbox};
use crate::geometry::{add3, norm3, scale3, sub3};
use crate::node_core::NodeCore;
use crate::random::{normal, uniform, SplitMix64};
use crate::topology::Role;
use crate::wire::{Code, ObjectState, Phase};

/// One simulated participant.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub seed: u64,
    /// Offset of this participant's grasp from the human region's centre (m, rad, closure).
    pub bias_position: [f64; 3],
    pub bias_rotation: [f64; 3],
    pub bias_closure: f64,
    /// 0.3 (novice) … 1 (expert): reach speed and correction gain.
    pub skill: f64,
    /// White noise on the palm position, m (σ).
    pub noise: f64,
    pub tremor_amplitude: f64,
    pub tremor_hz: f64,
    /// ≥ 1: how much more than needed the operator corrects.
    pub overreaction: f64,
    /// Seconds from the start of a trial to the start of the reach.
    pub reaction: f64,
}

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
        Profile {
            seed,
            bias_position,
            bias_rotation,
            bias_closure,
            skill: uni(0.3, 1.0),
            noise: uni(0.0005, 0.002),
            tremor_amplitude: uni(0.0005, 0.003),
            tremor_hz: uni(8.0, 12.0),
            overreaction: uni(1.0, 2.5),
            reaction: uni(0.2, 0.5),
        }
    }
}

/// Keeps profile draws apart from the other seeded streams of the same participant seed.
const PROFILE_SALT: u64 = 0x0be7_a70f_5eed_0001;

#[derive(Debug, Clone)]
pub struct OperatorConfig {
    pub scene: Scene,
    /// HAND_POSE rate, Hz.
    pub rate_hz: f64,
    pub heartbeat_period: Duration,
    /// Where the hand waits between trials (table frame, m).
    pub rest: [f64; 3],
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            scene: Scene::default(),
            rate_hz: 30.0,
            heartbeat_period: Duration::from_secs(1),
            rest: [-0.25, 0.25, 0.30],
        }
    }
}

/// Where the operator's hand is in its movement.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Rest,
    Reach { from: [f64; 3], t0: i64 },
    Close { t0: i64 },
    Hold,
    Retreat { t0: i64 },
}

/// The simulated operator and tracker.
pub struct Operator {
    profile: Profile,
    config: OperatorConfig,
    rng: SplitMix64,
    phase: Motion,
    task: Option<Task>,
    /// The participant's preferred grasp for the task: palm relative to the cup, rotation
    /// vector, closure.
    goal: ([f64; 3], [f64; 3], f64),
    /// Where the palm is (without noise), table frame.
    palm: [f64; 3],
    closure: f64,
    /// The operator's compensation for the robot's deviation, m.
    correction: [f64; 3],
    attempts_seen: i32,
    gave_up: bool,
    tremor_phase: [f64; 3],
    last_status: Option<i64>,
    core: NodeCore,
    seq: i64,
    next_sample: i64,
}

/// Minimum-jerk profile: 0 → 1 with zero velocity and acceleration at both ends.
fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

const OPEN: f64 = 0.1;
const CLOSE_S: f64 = 0.6;
const RETREAT_S: f64 = 0.8;
/// The farthest the operator will push their hand away from their own grasp, m.
const MAX_CORRECTION: f64 = 0.08;

impl Operator {
    pub fn new(profile: Profile, config: OperatorConfig, now: i64) -> Operator {
        let mut rng = SplitMix64::new(profile.seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 1);
        let tremor_phase = std::array::from_fn(|_| uniform(&mut rng) * std::f64::consts::TAU);
        Operator {
            rng,
            phase: Motion::Rest,
            task: None,
            goal: ([0.0; 3], [0.0; 3], 0.0),
            palm: config.rest,
            closure: OPEN,
            correction: [0.0; 3],
            attempts_seen: 0,
            gave_up: false,
            tremor_phase,
            last_status: None,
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

    /// The participant's own grasp for `task`.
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

    fn target_palm(&self) -> [f64; 3] {
        add3(add3(self.config.scene.object, self.goal.0), self.correction)
    }

    fn reach_seconds(&self) -> f64 {
        1.2 + 1.6 * (1.0 - self.profile.skill)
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
                self.correction = [0.0; 3];
                self.attempts_seen = 0;
                self.gave_up = false;
                let delay = (self.profile.reaction * 1e6) as i64;
                self.phase = Motion::Reach {
                    from: self.palm,
                    t0: now + delay,
                };
            }
            Ok(Phase::End | Phase::Abort) => {
                self.task = None;
                self.phase = Motion::Reach {
                    from: self.palm,
                    t0: now,
                };
            }
            _ => {}
        }
    }

    /// The robot's report: correct for its deviation from where the operator wants it.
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
        let dt = self
            .last_status
            .map_or(0.0, |t| ((now - t).max(0) as f64 * 1e-6).min(0.5));
        self.last_status = Some(now);
        let watching = match self.phase {
            Motion::Reach { t0, .. } => {
                (now - t0) as f64 * 1e-6 > 0.8 * self.reach_seconds() && self.task.is_some()
            }
            Motion::Close { .. } | Motion::Hold => self.task.is_some(),
            _ => false,
        };
        if !watching || self.gave_up {
            return;
        }
        // Where the operator wants the robot: at their own grasp (they do not know the robot's).
        let wanted = add3(self.config.scene.object, self.goal.0);
        let error = sub3(p, wanted);
        let gain = 1.5 * self.profile.skill * self.profile.overreaction;
        let step = scale3(error, -gain * dt);
        let c = add3(self.correction, step);
        let n = norm3(c);
        self.correction = if n > MAX_CORRECTION {
            scale3(c, MAX_CORRECTION / n)
        } else {
            c
        };
    }

    pub fn world(&mut self, m: &WorldStateT, now: i64) {
        if self.task.is_none() {
            return;
        }
        match ObjectState::from_code(m.object_state) {
            Ok(ObjectState::Fallen) => {
                self.gave_up = true;
                self.phase = Motion::Retreat { t0: now };
            }
            Ok(ObjectState::Standing) if m.attempts > self.attempts_seen => {
                self.attempts_seen = m.attempts;
                self.phase = Motion::Retreat { t0: now };
            }
            _ => {}
        }
    }

    /// Advances the hand to `now` and returns the sample the tracker sees.
    pub fn sample(&mut self, now: i64) -> HandPoseT {
        let dt_reach = self.reach_seconds();
        let rest = self.config.rest;
        match self.phase {
            Motion::Rest => {
                self.palm = rest;
                self.closure = OPEN;
            }
            Motion::Reach { from, t0 } => {
                let tau = (now - t0) as f64 * 1e-6 / dt_reach;
                let goal = if self.task.is_some() && !self.gave_up {
                    self.target_palm()
                } else {
                    rest
                };
                let s = min_jerk(tau);
                self.palm = std::array::from_fn(|i| from[i] + s * (goal[i] - from[i]));
                self.closure = OPEN;
                if tau >= 1.0 {
                    self.phase = if self.task.is_some() && !self.gave_up {
                        Motion::Close { t0: now }
                    } else {
                        Motion::Rest
                    };
                }
            }
            Motion::Close { t0 } => {
                let s = ((now - t0) as f64 * 1e-6 / CLOSE_S).clamp(0.0, 1.0);
                self.palm = self.target_palm();
                self.closure = OPEN + s * (self.goal.2 - OPEN);
                if s >= 1.0 {
                    self.phase = Motion::Hold;
                }
            }
            Motion::Hold => {
                self.palm = self.target_palm();
                self.closure = self.goal.2;
            }
            Motion::Retreat { t0 } => {
                let s = (now - t0) as f64 * 1e-6 / RETREAT_S;
                self.closure = OPEN;
                if s >= 1.0 {
                    let from = add3(self.palm, [-0.05, 0.0, 0.03]);
                    self.palm = from;
                    self.phase = Motion::Reach { from, t0: now };
                }
            }
        }
        let t = now as f64 * 1e-6;
        let p = &self.profile;
        let shaky: [f64; 3] = std::array::from_fn(|i| {
            let tremor = p.tremor_amplitude
                * (std::f64::consts::TAU * p.tremor_hz * t + self.tremor_phase[i]).sin();
            self.palm[i] + tremor + p.noise * normal(&mut self.rng)
        });
        // The participant's rotation at rest is half-turned toward the grasp.
        let share = if self.phase == Motion::Rest { 0.5 } else { 1.0 };
        let rot: [f64; 3] =
            std::array::from_fn(|i| share * self.goal.1[i] + 0.01 * normal(&mut self.rng));
        let fingers: Vec<f32> = (0..5)
            .map(|k| {
                // The thumb closes a little less than the others.
                let own = if k == 0 { -0.05 } else { 0.0 };
                (self.closure + own + 0.01 * normal(&mut self.rng)).clamp(0.0, 1.0) as f32
            })
            .collect();
        self.seq += 1;
        HandPoseT {
            utime: now,
            seq: self.seq,
            tracking: true,
            confidence: 0.95,
            position: shaky.to_vec(),
            orientation: rotvec_to_quaternion(rot).to_vec(),
            fingers,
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
            c if c == channels::TRIAL_CONTROL => TrialControlT::decode(data).map(|m| {
                self.trial(&m, now);
                m.seq
            }),
            c if c == channels::MICO_STATUS => ArmStatusT::decode(data).map(|m| {
                self.robot(&m, now);
                m.seq
            }),
            c if c == channels::WORLD_STATE => WorldStateT::decode(data).map(|m| {
                self.world(&m, now);
                m.seq
            }),
            _ => return,
        };
        match seq {
            Ok(s) => self.core.observe_seq(channel, s),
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
        let phase = match self.phase {
            Motion::Rest => "rest",
            Motion::Reach { .. } => "reach",
            Motion::Close { .. } => "close",
            Motion::Hold => "hold",
            Motion::Retreat { .. } => "retreat",
        };
        let seed = self.profile.seed;
        self.core.beat_if_due(now, out, |_| {
            format!("source=sim participant_seed={seed} phase={phase}")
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

    #[test]
    fn participants_are_reproducible_and_differ() {
        assert_eq!(Profile::for_participant(7), Profile::for_participant(7));
        assert_ne!(Profile::for_participant(7), Profile::for_participant(8));
        let p = Profile::for_participant(7);
        assert!((0.3..=1.0).contains(&p.skill) && p.overreaction >= 1.0);
    }

    #[test]
    fn reaches_its_own_grasp_and_closes_the_hand() {
        let mut op = Operator::new(Profile::for_participant(3), OperatorConfig::default(), 0);
        op.trial(&start(TrialControlT::TASK_USE), 0);
        let mut last = op.sample(0);
        for i in 1..=150 {
            last = op.sample(i * 33_333);
        }
        // 5 s later: at the participant's grasp (noise and tremor aside), hand closed.
        let (goal, _, closure) = op.goal_for(Task::Use);
        let want = add3(Scene::default().object, goal);
        let p = [last.position[0], last.position[1], last.position[2]];
        assert!(norm3(sub3(p, want)) < 0.01, "{p:?} vs {want:?}");
        assert!((f64::from(last.fingers[1]) - closure).abs() < 0.05);
        assert_eq!(last.seq, 151);
        let q: f64 = last.orientation.iter().map(|v| v * v).sum();
        assert!((q - 1.0).abs() < 1e-9);
    }

    #[test]
    fn corrects_against_a_deviating_robot_and_retreats_after_a_slip() {
        let mut op = Operator::new(Profile::for_participant(3), OperatorConfig::default(), 0);
        op.trial(&start(TrialControlT::TASK_USE), 0);
        for i in 0..150 {
            op.sample(i * 33_333);
        }
        let wanted = add3(Scene::default().object, op.goal.0);
        // The robot sits 3 cm to the right of where the operator wants it.
        for i in 0..10 {
            let m = ArmStatusT {
                position: add3(wanted, [0.03, 0.0, 0.0]).to_vec(),
                ..Default::default()
            };
            op.robot(&m, 5_000_000 + i * 100_000);
        }
        assert!(
            op.correction[0] < -0.01,
            "moves the other way: {:?}",
            op.correction
        );
        op.world(
            &WorldStateT {
                object_state: WorldStateT::OBJECT_STANDING,
                attempts: 1,
                ..Default::default()
            },
            6_000_000,
        );
        let s = op.sample(6_100_000);
        assert!(f64::from(s.fingers[1]) < 0.2, "opens to try again");
        assert!(matches!(op.phase, Motion::Retreat { .. }));
    }
}
