//! The simulated world: one cup on the table. When the MICO's fingers close around it, the
//! grasp is judged by the ground-truth affordance model ([`crate::affordance`], the one that
//! generated the demonstrations; never the planner's learned model) for the trial's task:
//!
//! - the grasp satisfies the task (score above [`SATISFIED`](crate::affordance::SATISFIED)):
//!   success, the cup is `GRASPED` and moves with the hand;
//! - close to the task's region (score above [`WorldConfig::slip_score`]): a slip, the cup
//!   stays standing and the operator may try again once the fingers have opened;
//! - anything worse knocks the cup over: `FALLEN`, the trial is over and failed.
//!
//! An attempt is the fingers closed (past `close_at`) with the palm within `grasp_radius` of the
//! cup's centre, whichever came first; it is judged on the grip the fingers settle into (they
//! stop closing, or `settle` after contact), not on the first touch; it ends when the fingers
//! open (below `open_at`) or the hand moves away. Fingers closing away from the cup grasp air and count for nothing. `WORLD_STATE` carries the trial's attempts, completion time and the hand
//! and robot path lengths, which the orchestrator records.

use std::time::Duration;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, HandPoseT, TrialControlT, WorldStateT};
use planner::schema::quaternion_to_rotvec;
use planner::{Hand, Scene, Task};

use crate::affordance::Affordance;
use crate::bus::Node;
use crate::clock::micros;
use crate::geometry::{add3, norm3, normalize, sub3};
use crate::mico::FINGER_TURNS_CLOSED;
use crate::node_core::NodeCore;
use crate::outbox::Outbox;
use crate::role::Role;
use crate::wire::{world_task_code, Code, ObjectState, Phase};

#[derive(Debug, Clone)]
pub struct WorldConfig {
    pub scene: Scene,
    /// Mean finger closure (0 … 1) above which the hand has closed, and below which it has
    /// opened again (hysteresis: one closing is one attempt).
    pub close_at: f64,
    pub open_at: f64,
    /// Farthest palm-to-cup-centre distance at which closing fingers touch the cup, m.
    pub grasp_radius: f64,
    /// Height of the cup's centre above its base, m.
    pub cup_centre_height: f64,
    /// Score above which a failed grasp only slips (exp(−2): within two widths, RMS).
    pub slip_score: f64,
    /// The longest the fingers take to settle on the cup after contact.
    pub settle: Duration,
    pub status_period: Duration,
    pub heartbeat_period: Duration,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            scene: Scene::default(),
            close_at: 0.45,
            open_at: 0.25,
            grasp_radius: 0.15,
            cup_centre_height: 0.05,
            slip_score: (-2.0f64).exp(),
            settle: Duration::from_millis(800),
            status_period: Duration::from_millis(100),
            heartbeat_period: Duration::from_secs(1),
        }
    }
}

/// What became of one closing of the fingers around the cup.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspOutcome {
    Success,
    Slip,
    Fell,
}

pub struct World {
    config: WorldConfig,
    affordance: Affordance,
    object_state: ObjectState,
    object_position: [f64; 3],
    /// Cup position relative to the hand while it is grasped.
    held_offset: [f64; 3],
    attempts: i32,
    task: Option<Task>,
    trial_start: i64,
    completed: Option<i64>,
    hand_path: f64,
    robot_path: f64,
    last_hand: Option<[f64; 3]>,
    last_robot: Option<[f64; 3]>,
    closed: bool,
    /// The engagement not judged yet: since when, and the closure at the last report.
    contact: Option<(i64, f64)>,
    core: NodeCore,
    seq: i64,
    next_status: i64,
}

impl World {
    pub fn new(config: WorldConfig, now: i64) -> World {
        World {
            affordance: Affordance::for_hand(Hand::Mico3),
            object_state: ObjectState::Standing,
            object_position: config.scene.object,
            held_offset: [0.0; 3],
            attempts: 0,
            task: None,
            trial_start: 0,
            completed: None,
            hand_path: 0.0,
            robot_path: 0.0,
            last_hand: None,
            last_robot: None,
            closed: false,
            contact: None,
            core: NodeCore::new(Role::World.name(), now, config.heartbeat_period),
            seq: 0,
            next_status: now,
            config,
        }
    }

    pub fn object_state(&self) -> ObjectState {
        self.object_state
    }

    pub fn attempts(&self) -> i32 {
        self.attempts
    }

    pub fn trial(&mut self, m: &TrialControlT, now: i64) {
        let Ok(phase) = Phase::from_code(m.phase) else {
            self.core.rejected();
            return;
        };
        match phase {
            Phase::Start | Phase::Training => {
                let Ok(task) = Task::from_code(m.task) else {
                    self.core.rejected();
                    return;
                };
                let core = self.core.clone();
                *self = World {
                    core,
                    // An arm still closed at the cup from the last trial must open (or leave)
                    // before its next attempt: a new trial is not a grasp.
                    closed: self.closed,
                    seq: self.seq,
                    next_status: self.next_status,
                    ..World::new(self.config.clone(), now)
                };
                self.task = Some(task);
                self.trial_start = now;
            }
            Phase::AttemptReset => {
                // The experimenter stood the cup up again.
                self.object_state = ObjectState::Standing;
                self.object_position = self.config.scene.object;
            }
            Phase::End | Phase::Abort => self.task = None,
        }
    }

    pub fn hand(&mut self, m: &HandPoseT) {
        let Ok(p) = <[f64; 3]>::try_from(m.position.as_slice()) else {
            self.core.rejected();
            return;
        };
        if !m.tracking || p.iter().any(|v| !v.is_finite()) {
            return;
        }
        if self.task.is_some() && self.completed.is_none() {
            if let Some(last) = self.last_hand {
                self.hand_path += norm3(sub3(p, last));
            }
        }
        self.last_hand = Some(p);
    }

    /// The arm moved: paths, the cup in hand, and whether the fingers just closed on the cup.
    pub fn arm(&mut self, m: &ArmStatusT, now: i64) -> Option<GraspOutcome> {
        let (Ok(p), Ok(q), Ok(f)) = (
            <[f64; 3]>::try_from(m.position.as_slice()),
            <[f64; 4]>::try_from(m.orientation.as_slice()),
            <[f64; 3]>::try_from(m.finger_turns.as_slice()),
        ) else {
            self.core.rejected();
            return None;
        };
        let sane = p.iter().all(|v| v.abs() <= planner::schema::MAX_POSITION)
            && f.iter().all(|v| v.is_finite());
        let Some(q) = normalize(q).filter(|_| sane) else {
            self.core.rejected();
            return None;
        };
        if self.task.is_some() && self.completed.is_none() {
            if let Some(last) = self.last_robot {
                self.robot_path += norm3(sub3(p, last));
            }
        }
        self.last_robot = Some(p);
        if self.object_state == ObjectState::Grasped {
            self.object_position = add3(p, self.held_offset);
        }
        let closure = f.iter().sum::<f64>() / 3.0 / FINGER_TURNS_CLOSED;
        let centre = add3(
            self.object_position,
            [0.0, 0.0, self.config.cup_centre_height],
        );
        let dist = norm3(sub3(p, centre));
        // One attempt per engagement: the fingers closed with the palm at the cup, in either
        // order (a hand that arrives already closed meets the cup too), judged once the
        // fingers have settled. It ends when the fingers open or the hand leaves.
        let released = closure < self.config.open_at || dist > 1.5 * self.config.grasp_radius;
        if self.closed {
            if released {
                // Let go before the grip settled: no attempt.
                self.closed = false;
                self.contact = None;
                return None;
            }
            let (since, last) = self.contact?;
            let settled = (closure - last).abs() < 0.01
                || now.saturating_sub(since) >= crate::clock::micros(self.config.settle);
            if !settled {
                self.contact = Some((since, closure));
                return None;
            }
            self.contact = None;
        } else {
            if closure <= self.config.close_at || dist > self.config.grasp_radius {
                return None;
            }
            self.closed = true;
            if self.task.is_some() && self.object_state == ObjectState::Standing {
                self.contact = Some((now, closure));
            }
            return None;
        }
        let task = self.task?;
        if self.object_state != ObjectState::Standing {
            return None;
        }
        self.attempts += 1;
        let mut x: Vec<f64> = sub3(p, self.config.scene.object).to_vec();
        x.extend(quaternion_to_rotvec(q));
        x.extend(f.iter().map(|t| (t / FINGER_TURNS_CLOSED).clamp(0.0, 1.0)));
        let score = self.affordance.region(task).score(&x);
        let outcome = if self.affordance.satisfies(task, &x) {
            self.object_state = ObjectState::Grasped;
            self.held_offset = sub3(self.object_position, p);
            self.completed = Some(now);
            GraspOutcome::Success
        } else if score > self.config.slip_score {
            GraspOutcome::Slip
        } else {
            self.object_state = ObjectState::Fallen;
            GraspOutcome::Fell
        };
        Some(outcome)
    }

    pub fn state(&mut self, now: i64) -> WorldStateT {
        self.seq += 1;
        WorldStateT {
            utime: now,
            seq: self.seq,
            object_state: self.object_state.code(),
            object_position: self.object_position.to_vec(),
            object_orientation: if self.object_state == ObjectState::Fallen {
                // Lying on its side.
                vec![
                    std::f64::consts::FRAC_1_SQRT_2,
                    std::f64::consts::FRAC_1_SQRT_2,
                    0.0,
                    0.0,
                ]
            } else {
                vec![1.0, 0.0, 0.0, 0.0]
            },
            attempts: self.attempts,
            task: world_task_code(self.task),
            trial_start_utime: if self.task.is_some() {
                self.trial_start
            } else {
                0
            },
            completion_s: self
                .completed
                .map_or(-1.0, |t| (t - self.trial_start) as f64 * 1e-6),
            hand_path_m: self.hand_path,
            robot_path_m: self.robot_path,
        }
    }
}

impl Node for World {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        vec![
            channels::TRIAL_CONTROL,
            channels::HAND_POSE,
            channels::MICO_STATUS,
        ]
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        self.core.received();
        let changed = match channel {
            c if c == channels::TRIAL_CONTROL => match TrialControlT::decode(data) {
                // The orchestrator repeats each TRIAL_CONTROL until the next: once is enough, and
                // one older than what was acted on is superseded.
                Ok(m) => {
                    let newest = self.core.observe_seq(channel, m.seq, m.utime).is_newest();
                    if newest {
                        self.trial(&m, now);
                    }
                    newest
                }
                Err(_) => {
                    self.core.decode_error();
                    false
                }
            },
            c if c == channels::HAND_POSE => match lcmtypes::decode_hand_pose(data) {
                Ok(m) => {
                    self.core.observe_seq(channel, m.seq, m.utime);
                    self.hand(&m);
                    false
                }
                Err(_) => {
                    self.core.decode_error();
                    false
                }
            },
            c if c == channels::MICO_STATUS => match ArmStatusT::decode(data) {
                Ok(m) => {
                    self.core.observe_seq(channel, m.seq, m.utime);
                    self.arm(&m, now).is_some()
                }
                Err(_) => {
                    self.core.decode_error();
                    false
                }
            },
            _ => false,
        };
        if changed {
            // Grasp outcomes and trial changes go out at once, not at the next tick.
            let st = self.state(now);
            out.publish(channels::WORLD_STATE, &st);
        }
    }

    fn next_wake(&self) -> i64 {
        self.next_status.min(self.core.next_beat())
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        if now >= self.next_status {
            let st = self.state(now);
            out.publish(channels::WORLD_STATE, &st);
            self.next_status = now + micros(self.config.status_period);
        }
        let (state, attempts) = (self.object_state.code(), self.attempts);
        self.core.beat_if_due(now, out, |_| {
            format!("object_state={state} attempts={attempts}")
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::schema::rotvec_to_quaternion;

    fn start(task: i8) -> TrialControlT {
        TrialControlT {
            task,
            phase: TrialControlT::PHASE_START,
            controller: TrialControlT::CONTROLLER_KNITRO,
            arbitration_gain: 1.0,
            ..Default::default()
        }
    }

    /// Closes at `x` with closure `c` at `t`: contact, then the grip settled 0.1 s later.
    fn grasp(w: &mut World, x: &[f64], c: f64, t: i64) -> Option<GraspOutcome> {
        assert_eq!(
            w.arm(&arm_at(x, c), t),
            None,
            "contact is not yet a verdict"
        );
        w.arm(&arm_at(x, c), t + 100_000)
    }

    /// The arm at features `x` (relative to the cup) with the fingers at closure `c`.
    fn arm_at(x: &[f64], c: f64) -> ArmStatusT {
        let o = Scene::default().object;
        ArmStatusT {
            position: (0..3).map(|i| x[i] + o[i]).collect(),
            orientation: rotvec_to_quaternion([x[3], x[4], x[5]]).to_vec(),
            finger_turns: vec![c * FINGER_TURNS_CLOSED; 3],
            ..Default::default()
        }
    }

    #[test]
    fn a_grasp_in_the_task_region_succeeds_and_the_cup_moves_with_the_hand() {
        let mut w = World::new(WorldConfig::default(), 0);
        w.trial(&start(TrialControlT::TASK_USE), 0);
        let centre = Affordance::for_hand(Hand::Mico3).tasks[0].centre.clone();
        let mut back = centre.clone();
        back[0] -= 0.05;
        w.arm(&arm_at(&back, 0.1), 50);
        assert_eq!(w.arm(&arm_at(&centre, 0.1), 100), None, "open: nothing yet");
        let closure = centre[6];
        assert_eq!(
            grasp(&mut w, &centre, closure, 1_900_000),
            Some(GraspOutcome::Success)
        );
        assert_eq!(w.object_state(), ObjectState::Grasped);
        let mut lifted = centre.clone();
        lifted[2] += 0.1;
        w.arm(&arm_at(&lifted, closure), 2_100_000);
        let st = w.state(2_100_000);
        assert!(
            (st.object_position[2] - 0.1).abs() < 1e-9,
            "{:?}",
            st.object_position
        );
        assert_eq!((st.attempts, st.task), (1, 0));
        assert!((st.completion_s - 2.0).abs() < 1e-9);
        // The approach counts, the lift after success does not.
        assert!((st.robot_path_m - 0.05).abs() < 1e-9, "{}", st.robot_path_m);
    }

    #[test]
    fn near_misses_slip_and_bad_grasps_knock_the_cup_over() {
        let mut w = World::new(WorldConfig::default(), 0);
        w.trial(&start(TrialControlT::TASK_USE), 0);
        let aff = Affordance::for_hand(Hand::Mico3);
        let r = &aff.tasks[0];
        // 1.5 widths off in every feature: not satisfied (q̄ = 2.25 > 1), but a slip (< 4).
        let near: Vec<f64> = r
            .centre
            .iter()
            .zip(&r.width)
            .map(|(c, w)| c + 1.5 * w)
            .collect();
        let fingers = near[6].min(1.0);
        assert_eq!(grasp(&mut w, &near, fingers, 1), Some(GraspOutcome::Slip));
        // The fingers must open before the next attempt counts.
        assert_eq!(w.arm(&arm_at(&near, fingers), 200_000), None);
        w.arm(&arm_at(&near, 0.0), 300_000);
        // At the cup but turned 3 widths away and squeezing: q̄ ≈ 4.8, beyond a slip.
        let mut far = r.centre.clone();
        (3..6).for_each(|i| far[i] -= 3.0 * r.width[i]);
        far[6..].iter_mut().for_each(|v| *v = 0.9);
        assert_eq!(grasp(&mut w, &far, 0.9, 400_000), Some(GraspOutcome::Fell));
        assert_eq!((w.object_state(), w.attempts()), (ObjectState::Fallen, 2));
        // A fallen cup is not grasped; the experimenter can stand it up again.
        w.arm(&arm_at(&far, 0.0), 600_000);
        assert_eq!(w.arm(&arm_at(&r.centre, 0.9), 700_000), None);
        assert_eq!(w.arm(&arm_at(&r.centre, 0.9), 800_000), None);
        w.trial(
            &TrialControlT {
                phase: TrialControlT::PHASE_ATTEMPT_RESET,
                ..start(0)
            },
            7,
        );
        assert_eq!(w.object_state(), ObjectState::Standing);
    }

    #[test]
    fn an_arm_still_closed_at_the_cup_when_a_trial_starts_is_no_attempt() {
        let mut w = World::new(WorldConfig::default(), 0);
        let centre = Affordance::for_hand(Hand::Mico3).tasks[0].centre.clone();
        w.trial(&start(TrialControlT::TASK_USE), 0);
        w.arm(&arm_at(&centre, 0.9), 1);
        w.trial(&start(TrialControlT::TASK_USE), 2);
        assert_eq!(w.arm(&arm_at(&centre, 0.9), 3), None);
        assert_eq!(w.attempts(), 0);
        w.arm(&arm_at(&centre, 0.0), 4);
        assert!(grasp(&mut w, &centre, centre[6], 5).is_some());
    }

    #[test]
    fn the_grip_is_judged_where_the_fingers_settle_not_at_first_touch() {
        let mut w = World::new(WorldConfig::default(), 0);
        w.trial(&start(TrialControlT::TASK_USE), 0);
        let centre = Affordance::for_hand(Hand::Mico3).tasks[0].centre.clone();
        // First touch at a good closure, but the fingers keep squeezing far past it.
        assert_eq!(w.arm(&arm_at(&centre, centre[6]), 100_000), None);
        assert_eq!(
            w.arm(&arm_at(&centre, 0.95), 200_000),
            None,
            "still closing"
        );
        assert_eq!(w.arm(&arm_at(&centre, 1.0), 300_000), None, "still closing");
        let verdict = w.arm(&arm_at(&centre, 1.0), 400_000);
        assert!(
            matches!(verdict, Some(GraspOutcome::Slip | GraspOutcome::Fell)),
            "{verdict:?}"
        );
        // Letting go before the grip settles is no attempt.
        let mut w = World::new(WorldConfig::default(), 0);
        w.trial(&start(TrialControlT::TASK_USE), 0);
        w.arm(&arm_at(&centre, centre[6]), 100_000);
        w.arm(&arm_at(&centre, 0.1), 150_000);
        assert_eq!(w.attempts(), 0);
    }

    #[test]
    fn closing_in_the_air_or_between_trials_is_no_attempt() {
        let mut w = World::new(WorldConfig::default(), 0);
        let centre = Affordance::for_hand(Hand::Mico3).tasks[0].centre.clone();
        assert_eq!(w.arm(&arm_at(&centre, 0.9), 1), None, "no trial running");
        w.trial(&start(TrialControlT::TASK_USE), 2);
        w.arm(&arm_at(&centre, 0.0), 3);
        let mut away = centre.clone();
        away[1] += 0.4;
        assert_eq!(w.arm(&arm_at(&away, 0.9), 4), None);
        assert_eq!(w.attempts(), 0);
        // Arriving with the fingers already closed meets the cup: that is an attempt.
        let closure = centre[6];
        assert_eq!(
            grasp(&mut w, &centre, closure, 5),
            Some(GraspOutcome::Success)
        );
        let mut out = Outbox::default();
        w.on_message(channels::MICO_STATUS, b"junk", 6, &mut out);
        w.on_message(channels::TRIAL_CONTROL, &[0; 8], 6, &mut out);
        assert_eq!(w.core.counters.decode_errors, 2);
    }
}
