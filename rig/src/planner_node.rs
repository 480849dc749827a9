//! The planner node: every `HAND_POSE` sample becomes a `GRASP_PLAN` and, unless the node must
//! hold, a `MICO_COMMAND`. Controller and arbitration gain come from `TRIAL_CONTROL`.
//!
//! The node logic ([`PlannerNode`]) is transport-free and clock-injected (a [`Node`]); the
//! executors in [`crate::bus`] wire it to LCM. It holds (publishes a plan with `STATUS_HOLD`,
//! not solved: the clipped human input; commands no motion) while the tracker has lost the
//! hand or the sample is older than `stale_after`. Invalid samples (wrong
//! array sizes, NaN, a quaternion that is not unit, closures outside [0, 1]) and undecodable
//! messages are refused and counted, never planned on.
//!
//! **The grasp is the operator's.** The command's fingers close no further than the operator's
//! own (retargeted onto the MICO's fingers): the planner chooses *how* the robot grasps, the
//! operator *when*. Without this rule an assisted robot that reads an intent from a hand still
//! on its way closes on the cup before the operator has decided anything, and after a failed
//! attempt stays closed on the cup while the operator opens their hand. For Mimic the rule
//! changes nothing (the plan is the operator's hand). The plan on `GRASP_PLAN` is the planner's,
//! uncapped.

use std::sync::Arc;
use std::time::Duration;

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmCommandT, GraspPlanT, HandPoseT, HeartbeatT, TrialControlT};
use planner::schema::rotvec_to_quaternion;
use planner::{Controller, Gain, Hand, HandSample, Memory, PlanRequest, PlanStatus, Planner};

use crate::bus::Node;
use crate::clock::Clock;
use crate::mico::FINGER_TURNS_CLOSED;
use crate::node_core::NodeCore;
use crate::outbox::Outbox;
use crate::role::Role;
use crate::wire::{Code, Phase};

#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// A sample older than this (by its utime, against the node's clock) is stale.
    pub stale_after: Duration,
    /// Speed caps sent with every command.
    pub max_linear_speed: f64,
    pub max_angular_speed: f64,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            stale_after: Duration::from_millis(200),
            max_linear_speed: 0.20,
            max_angular_speed: 0.60,
        }
    }
}

/// Why a planner node cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlannerNodeError {
    #[error("the planner node commands a MICO; its model is for {0}")]
    NotMico(&'static str),
}

/// What the node publishes in answer to a sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    pub plan: GraspPlanT,
    pub command: Option<ArmCommandT>,
}

pub struct PlannerNode {
    planner: Planner,
    config: NodeConfig,
    controller: Controller,
    gain: Gain,
    /// The multistart spread over frames (the previous solution and the other local minima).
    memory: Memory,
    plan_seq: i64,
    command_seq: i64,
    core: NodeCore,
    /// Samples answered with a hold (tracking lost or input stale).
    pub holds: i64,
    /// Times the solve: the wall clock in a process, the virtual one in lockstep (where a
    /// solve takes no time, so the message stream stays reproducible).
    stopwatch: Arc<dyn Clock>,
    max_heartbeats: Option<u64>,
    heartbeats_sent: u64,
}

fn sample_of(m: &HandPoseT) -> Result<HandSample, String> {
    let (Ok(p), Ok(q), Ok(f)) = (
        <[f64; 3]>::try_from(m.position.as_slice()),
        <[f64; 4]>::try_from(m.orientation.as_slice()),
        <[f32; 5]>::try_from(m.fingers.as_slice()),
    ) else {
        return Err("array sizes".into());
    };
    HandSample::new(p, q, f.map(f64::from)).map_err(|e| e.to_string())
}

impl PlannerNode {
    /// The node drives a MICO: the planner's robot hand must be `mico3`.
    pub fn new(planner: Planner, config: NodeConfig) -> Result<PlannerNode, PlannerNodeError> {
        if planner.model().hand != Hand::Mico3 {
            return Err(PlannerNodeError::NotMico(planner.model().hand.name()));
        }
        Ok(PlannerNode {
            planner,
            config,
            controller: Controller::Knitro,
            gain: Gain::ONE,
            memory: Memory::default(),
            plan_seq: 0,
            command_seq: 0,
            core: NodeCore::new(Role::Planner.name(), 0, Duration::from_millis(500)),
            holds: 0,
            stopwatch: Arc::new(crate::clock::WallClock),
            max_heartbeats: None,
            heartbeats_sent: 0,
        })
    }

    /// The clock that times solves (default: the wall clock).
    pub fn with_stopwatch(mut self, clock: Arc<dyn Clock>) -> Self {
        self.stopwatch = clock;
        self
    }

    /// Heartbeats every `period`; after `max` of them the node is finished (bounded runs).
    pub fn with_heartbeats(mut self, period: Duration, max: Option<u64>) -> Self {
        self.core.reschedule(0, period);
        self.max_heartbeats = max;
        self
    }

    /// Plan with `controller` and `gain` from now on (re-planning a logged trial otherwise).
    pub fn set_controller(&mut self, controller: Controller, gain: Gain) {
        self.controller = controller;
        self.gain = gain;
    }

    pub fn controller(&self) -> Controller {
        self.controller
    }

    pub fn on_trial_control(&mut self, m: &TrialControlT) {
        self.core.received();
        let arrival = self
            .core
            .observe_seq(channels::TRIAL_CONTROL, m.seq, m.utime);
        // The orchestrator repeats each TRIAL_CONTROL until the next: once is enough, and one
        // older than what was acted on is superseded.
        if !arrival.is_newest() {
            return;
        }
        match (
            Controller::from_code(m.controller),
            Gain::new(m.arbitration_gain),
        ) {
            (Ok(c), Ok(g)) => {
                self.controller = c;
                self.gain = g;
            }
            _ => {
                self.core.rejected();
                return;
            }
        }
        // Every phase starts, restarts or ends an attempt, and a new attempt does not continue
        // from the last one's grasp.
        if Phase::from_code(m.phase).is_ok() {
            self.memory = Memory::default();
        }
    }

    pub fn on_decode_error(&mut self) {
        self.core.received();
        self.core.decode_error();
    }

    /// Plans one sample; `None` if it is refused (counted).
    pub fn on_hand_pose(&mut self, m: &HandPoseT, now: i64) -> Option<Outputs> {
        self.core.received();
        self.core.observe_seq(channels::HAND_POSE, m.seq, m.utime);
        let sample = match sample_of(m) {
            Ok(s) => s,
            Err(_) => {
                self.core.rejected();
                return None;
            }
        };
        // Stale when too old, and also when dated too far in the future (a broken clock is no
        // reason to move).
        let tolerance = i64::try_from(self.config.stale_after.as_micros()).unwrap_or(i64::MAX);
        let age = now.saturating_sub(m.utime);
        let stale = age > tolerance || age < -tolerance;
        // A sample that says why it is lost is not data, whatever its `tracking` claims.
        let hold = !m.tracking || m.lost != HandPoseT::LOST_NONE || stale;
        // A hold is not solved (its plan is the clipped human input, and nothing moves): an
        // overloaded node that falls behind catches up instead of solving stale samples.
        let req = PlanRequest {
            controller: if hold {
                Controller::Mimic
            } else {
                self.controller
            },
            sample,
            intent: None,
            gain: self.gain,
        };
        let t0 = self.stopwatch.now_utime();
        let plan = self.planner.plan_tracked(&req, &mut self.memory);
        let solve_us = (self.stopwatch.now_utime() - t0).clamp(0, i64::from(i32::MAX)) as i32;
        self.plan_seq += 1;
        let (status, text) = if hold {
            self.holds += 1;
            (
                GraspPlanT::STATUS_HOLD,
                if stale {
                    "hold: stale input"
                } else {
                    "hold: tracking lost"
                },
            )
        } else {
            match plan.status {
                PlanStatus::Ok => (GraspPlanT::STATUS_OK, "ok"),
                PlanStatus::MaxIterations => (
                    GraspPlanT::STATUS_MAX_ITERATIONS,
                    "iteration budget reached",
                ),
                PlanStatus::FallbackMimic => {
                    (GraspPlanT::STATUS_FALLBACK_MIMIC, "solver failed: mimic")
                }
            }
        };
        let n = |v: usize| v as i16;
        let out_plan = GraspPlanT {
            utime: now,
            seq: self.plan_seq,
            hand_seq: m.seq,
            hand_utime: m.utime,
            controller: self.controller.code(),
            num_tasks: 3,
            p_task: plan.intent.to_vec(),
            num_combinations: n(plan.p_human.len()),
            p_human: plan.p_human.clone(),
            p_robot: plan.p_robot.clone(),
            num_human_features: n(plan.human_features.len()),
            human_features: plan.human_features.clone(),
            num_robot_features: n(plan.robot.len()),
            robot_features: plan.robot.clone(),
            num_weights: n(plan.weights.len()),
            weights: plan.weights.clone(),
            gamma: plan.gamma,
            objective: plan.objective,
            iterations: plan.iterations as i32,
            solve_us,
            status,
            status_text: text.into(),
        };
        if hold {
            return Some(Outputs {
                plan: out_plan,
                command: None,
            });
        }
        let r = &plan.robot;
        let object = self.planner.model().scene.object;
        self.command_seq += 1;
        let command = ArmCommandT {
            utime: now,
            seq: self.command_seq,
            plan_seq: self.plan_seq,
            position: (0..3).map(|i| r[i] + object[i]).collect(),
            orientation: rotvec_to_quaternion([r[3], r[4], r[5]]).to_vec(),
            finger_turns: finger_turns(&r[6..9], &plan.human_features[6..]),
            max_linear_speed: self.config.max_linear_speed,
            max_angular_speed: self.config.max_angular_speed,
        };
        Some(Outputs {
            plan: out_plan,
            command: Some(command),
        })
    }

    /// The next heartbeat: counters since start; DEGRADED if anything was refused or failed
    /// since the previous heartbeat.
    pub fn heartbeat(&mut self, now: i64) -> HeartbeatT {
        let c = self.core.counters;
        let detail = format!(
            "controller={} rejected={} holds={} publish_errors={}",
            self.controller.name(),
            c.rejected,
            self.holds,
            c.publish_errors
        );
        self.core.heartbeat(now, detail)
    }
}

impl Node for PlannerNode {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        vec![channels::HAND_POSE, channels::TRIAL_CONTROL]
    }

    fn on_message(&mut self, channel: &str, data: &[u8], now: i64, out: &mut Outbox) {
        if channel == channels::HAND_POSE {
            match lcmtypes::decode_hand_pose(data) {
                Ok(m) => {
                    if let Some(o) = self.on_hand_pose(&m, now) {
                        out.publish(channels::GRASP_PLAN, &o.plan);
                        if let Some(cmd) = o.command {
                            out.publish(channels::MICO_COMMAND, &cmd);
                        }
                    }
                }
                Err(_) => self.on_decode_error(),
            }
        } else if channel == channels::TRIAL_CONTROL {
            match TrialControlT::decode(data) {
                Ok(m) => self.on_trial_control(&m),
                Err(_) => self.on_decode_error(),
            }
        }
    }

    fn next_wake(&self) -> i64 {
        self.core.next_beat()
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        let hb = self.heartbeat(now);
        out.publish(channels::HEARTBEAT, &hb);
        self.heartbeats_sent += 1;
    }

    fn finished(&self) -> bool {
        self.max_heartbeats
            .is_some_and(|m| self.heartbeats_sent >= m)
    }
}

/// The command's finger turns from the plan's closures and the operator's (features in
/// [0, 1], 1 closed): the planner chooses how the robot grasps, the operator when, so no
/// finger closes further than the operator's.
fn finger_turns(plan: &[f64], human: &[f64]) -> Vec<f64> {
    plan.iter()
        .zip(human)
        .map(|(c, h)| c.min(*h) * FINGER_TURNS_CLOSED)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::gmm::FitOptions;
    use planner::{GraspModel, Scene};

    fn node() -> PlannerNode {
        node_with(planner::Search::Global)
    }

    fn node_with(search: planner::Search) -> PlannerNode {
        let scene = Scene::default();
        let fit = |h| {
            GraspModel::fit(
                &crate::demonstrator::generate(h, &scene, 1, 40),
                &scene,
                &FitOptions::default(),
            )
            .unwrap()
        };
        let p = Planner::new(fit(Hand::Mico3), &fit(Hand::Human))
            .unwrap()
            .with_search(search);
        PlannerNode::new(p, NodeConfig::default()).unwrap()
    }

    fn pose(seq: i64, utime: i64) -> HandPoseT {
        HandPoseT {
            utime,
            seq,
            tracking: true,
            confidence: 0.9,
            position: vec![-0.06, 0.45, 0.06],
            orientation: vec![0.8253, 0.0, 0.5646, 0.0],
            fingers: vec![0.8; 5],
            lost: HandPoseT::LOST_NONE,
        }
    }

    #[test]
    fn plans_and_commands_every_valid_sample() {
        let mut n = node();
        let out = n.on_hand_pose(&pose(1, 1_000_000), 1_010_000).unwrap();
        let cmd = out.command.unwrap();
        assert_eq!(out.plan.hand_seq, 1);
        assert_eq!(cmd.plan_seq, out.plan.seq);
        assert_eq!(out.plan.status, GraspPlanT::STATUS_OK);
        assert!(cmd
            .finger_turns
            .iter()
            .all(|t| (0.0..=FINGER_TURNS_CLOSED).contains(t)));
        for i in 0..3 {
            assert!(
                (cmd.position[i] - (out.plan.robot_features[i] + [0.0, 0.45, 0.0][i])).abs()
                    < 1e-12
            );
        }
        let q: f64 = cmd.orientation.iter().map(|v| v * v).sum();
        assert!((q - 1.0).abs() < 1e-9);
        // Encodable as the catalogue says (array sizes agree with their length members).
        lcm::Message::encode(&out.plan).unwrap();
        lcm::Message::encode(&cmd).unwrap();
    }

    /// The planner chooses how the robot grasps, the operator when: with the hand partly open
    /// the command's fingers close no further than the operator's, whatever the plan says;
    /// with the hand closed the plan's own closures go through.
    #[test]
    fn the_commanded_fingers_close_no_further_than_the_operator_s() {
        for search in [planner::Search::Global, planner::Search::Local] {
            let mut n = node_with(search);
            // Intent Only: the plan's closures are the model's, not the hand's.
            n.on_trial_control(&TrialControlT {
                controller: TrialControlT::CONTROLLER_INTENT,
                arbitration_gain: 1.0,
                phase: TrialControlT::PHASE_START,
                ..Default::default()
            });
            // Which openings' plans close further than the hand depends on where on eq. 4's
            // flat set of minima the search stops (rounding decides it): the cap itself is
            // tested on plans that do, in `a_plan_closing_further_than_the_hand_is_capped`.
            for (seq, open) in [(1, 0.2f32), (2, 0.3), (3, 0.4), (4, 0.5), (5, 0.95)] {
                let mut m = pose(seq, seq * 1_000_000);
                m.fingers = vec![open; 5];
                let out = n.on_hand_pose(&m, seq * 1_000_000).unwrap();
                let cmd = out.command.unwrap();
                let plan = &out.plan.robot_features[6..9];
                let human = &out.plan.human_features[6..9];
                for i in 0..3 {
                    let want = plan[i].min(human[i]) * FINGER_TURNS_CLOSED;
                    assert!(
                        (cmd.finger_turns[i] - want).abs() < 1e-9,
                        "{search:?} {seq}: finger {i}"
                    );
                }
                if open > 0.9 {
                    assert!(
                        plan.iter().zip(human).all(|(p, h)| p <= h),
                        "{search:?}: the plan went through"
                    );
                }
            }
        }
    }

    #[test]
    fn a_plan_closing_further_than_the_hand_is_capped() {
        let c = FINGER_TURNS_CLOSED;
        // Thumb and index close further than the hand: capped; the third less: through.
        assert_eq!(
            finger_turns(&[0.9, 0.6, 0.1], &[0.3, 0.5, 0.4]),
            vec![0.3 * c, 0.5 * c, 0.1 * c]
        );
        assert_eq!(
            finger_turns(&[1.0; 3], &[0.0; 3]),
            vec![0.0; 3],
            "an open hand"
        );
        assert_eq!(
            finger_turns(&[0.7; 3], &[1.0; 3]),
            vec![0.7 * c; 3],
            "a closed hand"
        );
    }

    #[test]
    fn holds_when_tracking_is_lost_or_input_is_stale() {
        let mut n = node();
        let mut lost = pose(1, 1_000_000);
        lost.tracking = false;
        let out = n.on_hand_pose(&lost, 1_000_000).unwrap();
        assert!(out.command.is_none());
        assert_eq!(out.plan.status, GraspPlanT::STATUS_HOLD);
        let out = n
            .on_hand_pose(&pose(2, 1_000_000), 1_000_000 + 300_000)
            .unwrap();
        assert!(out.command.is_none());
        assert_eq!(out.plan.status_text, "hold: stale input");
        assert_eq!(out.plan.iterations, 0, "a hold is not solved");
        assert_eq!(
            out.plan.controller,
            GraspPlanT::CONTROLLER_KNITRO,
            "the trial's controller"
        );
        assert_eq!(n.holds, 2);
    }

    #[test]
    fn invalid_samples_are_refused_and_counted() {
        let mut n = node();
        let mut bad = vec![];
        let mut p = pose(1, 0);
        p.position[0] = f64::NAN;
        bad.push(p);
        let mut p = pose(2, 0);
        p.orientation = vec![1.0, 1.0, 0.0, 0.0];
        bad.push(p);
        let mut p = pose(3, 0);
        p.fingers[2] = 1.5;
        bad.push(p);
        let mut p = pose(4, 0);
        p.fingers.pop();
        bad.push(p);
        for b in &bad {
            assert!(n.on_hand_pose(b, 0).is_none());
        }
        n.on_decode_error();
        assert_eq!(n.core().counters.rejected, 4);
        assert_eq!(n.core().counters.decode_errors, 1);
        let hb = n.heartbeat(5);
        assert_eq!(hb.state, HeartbeatT::STATE_DEGRADED);
        assert!(hb.detail.contains("rejected=4"));
        assert_eq!(
            n.heartbeat(6).state,
            HeartbeatT::STATE_RUNNING,
            "degraded reports recent trouble only"
        );
        // Hostile sequence numbers and timestamps: no overflow, and a far-future sample holds.
        let mut p = pose(i64::MAX, i64::MIN);
        assert!(n.on_hand_pose(&p, 0).unwrap().command.is_none());
        p.seq = i64::MIN;
        p.utime = i64::MAX;
        assert!(n.on_hand_pose(&p, 0).unwrap().command.is_none());
        // Gaps in the tracker's sequence are counted.
        let before = n.core().counters.seq_gaps;
        n.on_hand_pose(&pose(3, 0), 0);
        n.on_hand_pose(&pose(10, 0), 0);
        assert_eq!(n.core().counters.seq_gaps - before, 6);
    }

    #[test]
    fn trial_control_sets_the_controller() {
        let mut n = node();
        n.on_trial_control(&TrialControlT {
            controller: TrialControlT::CONTROLLER_MIMIC,
            arbitration_gain: 1.0,
            phase: TrialControlT::PHASE_START,
            ..Default::default()
        });
        assert_eq!(n.controller(), Controller::Mimic);
        let out = n.on_hand_pose(&pose(1, 0), 0).unwrap();
        assert_eq!(out.plan.controller, GraspPlanT::CONTROLLER_MIMIC);
        n.on_trial_control(&TrialControlT {
            seq: 1,
            controller: 9,
            ..Default::default()
        });
        assert_eq!(n.controller(), Controller::Mimic);
        assert_eq!(n.core().counters.rejected, 1);
        // The orchestrator's repeat of a message is acted on once.
        let repeat = TrialControlT {
            seq: 2,
            controller: TrialControlT::CONTROLLER_KNITRO,
            arbitration_gain: 1.0,
            ..Default::default()
        };
        n.on_trial_control(&repeat);
        n.on_trial_control(&TrialControlT {
            controller: TrialControlT::CONTROLLER_MIMIC,
            ..repeat.clone()
        });
        assert_eq!(n.controller(), Controller::Knitro);
        // One that was overtaken (4 arrived before 3) is superseded: not acted on.
        n.on_trial_control(&TrialControlT {
            seq: 4,
            utime: 40,
            ..repeat.clone()
        });
        n.on_trial_control(&TrialControlT {
            seq: 3,
            utime: 30,
            controller: TrialControlT::CONTROLLER_MIMIC,
            ..repeat.clone()
        });
        assert_eq!(n.controller(), Controller::Knitro);
        assert_eq!(n.core().counters.seq_gaps, 0);
        assert!(PlannerNode::new(
            Planner::new(
                GraspModel::fit(
                    &crate::demonstrator::generate(Hand::Gripper2, &Scene::default(), 1, 30),
                    &Scene::default(),
                    &FitOptions::default()
                )
                .unwrap(),
                &GraspModel::fit(
                    &crate::demonstrator::generate(Hand::Human, &Scene::default(), 1, 30),
                    &Scene::default(),
                    &FitOptions::default()
                )
                .unwrap()
            )
            .unwrap(),
            NodeConfig::default()
        )
        .is_err());
    }
}
