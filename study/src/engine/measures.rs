//! What a running trial measures from the bus: the paths of the hand and of the robot (until
//! the grasp succeeds), how closely the robot followed the hand, and its surprises (jumps while
//! the hand was still); the last plan and arm status, for the grasp committed with the trial.

use lcmtypes::telestudy::{ArmStatusT, GraspPlanT};

use super::api::Experience;

fn xyz(v: &[f64]) -> Option<[f64; 3]> {
    <[f64; 3]>::try_from(v.get(..3)?).ok()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A position worth measuring: finite and on the table's scale (a tracker's garbage is not).
fn plausible(v: &[f64]) -> Option<[f64; 3]> {
    xyz(v).filter(|p| p.iter().all(|v| v.is_finite() && v.abs() < 10.0))
}

/// One trial's measurements.
#[derive(Debug, Clone, Default)]
pub struct Measures {
    /// When the world reported the successful grasp (paths stop growing then).
    pub completed: Option<i64>,
    pub last_plan: Option<GraspPlanT>,
    pub last_arm: Option<ArmStatusT>,
    pub hand_path: f64,
    pub robot_path: f64,
    last_hand: Option<[f64; 3]>,
    last_robot: Option<[f64; 3]>,
    follow_sum: f64,
    follow_n: u64,
    surprises: u64,
    last_robot_features: Option<Vec<f64>>,
    last_human_features: Option<Vec<f64>>,
}

impl Measures {
    /// A plan: how far the robot is from the hand in feature scales (RMS), and whether it
    /// jumped by more than a scale while the hand moved less than a quarter of one.
    pub fn plan(&mut self, p: &GraspPlanT, scales: &[f64]) {
        if p.status != GraspPlanT::STATUS_HOLD && p.robot_features.len() == scales.len() {
            let rms = |a: &[f64], b: &[f64]| {
                (a.iter()
                    .zip(b)
                    .zip(scales)
                    .map(|((x, y), s)| ((x - y) / s).powi(2))
                    .sum::<f64>()
                    / scales.len() as f64)
                    .sqrt()
            };
            if p.human_features.len() == scales.len() {
                self.follow_sum += rms(&p.robot_features, &p.human_features);
                self.follow_n += 1;
                if let (Some(lr), Some(lh)) = (&self.last_robot_features, &self.last_human_features)
                {
                    if rms(&p.robot_features, lr) > 1.0 && rms(&p.human_features, lh) < 0.25 {
                        self.surprises += 1;
                    }
                }
                self.last_human_features = Some(p.human_features.clone());
            }
            self.last_robot_features = Some(p.robot_features.clone());
        }
        self.last_plan = Some(p.clone());
    }

    /// A tracked hand position: the hand's path, until the grasp.
    pub fn hand(&mut self, position: &[f64], tracking: bool) {
        if !tracking || self.completed.is_some() {
            return;
        }
        if let Some(p) = plausible(position) {
            if let Some(last) = self.last_hand {
                self.hand_path += dist(p, last);
            }
            self.last_hand = Some(p);
        }
    }

    /// The arm's status: the robot's path, until the grasp.
    pub fn arm(&mut self, a: &ArmStatusT) {
        if self.completed.is_none() {
            if let Some(p) = plausible(&a.position) {
                if let Some(last) = self.last_robot {
                    self.robot_path += dist(p, last);
                }
                self.last_robot = Some(p);
            }
        }
        self.last_arm = Some(a.clone());
    }

    /// What the trial was like for the operator.
    pub fn experience(&self, success: bool, attempts: u32, duration_s: f64) -> Experience {
        Experience {
            success,
            attempts,
            duration_s,
            following: if self.follow_n > 0 {
                self.follow_sum / self.follow_n as f64
            } else {
                0.0
            },
            surprises_per_s: self.surprises as f64 / duration_s.max(1e-3),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(robot: &[f64], human: &[f64]) -> GraspPlanT {
        GraspPlanT {
            status: GraspPlanT::STATUS_OK,
            robot_features: robot.to_vec(),
            human_features: human.to_vec(),
            ..GraspPlanT::default()
        }
    }

    #[test]
    fn paths_grow_until_the_grasp_and_ignore_garbage() {
        let mut m = Measures::default();
        m.hand(&[0.0, 0.0, 0.0], true);
        m.hand(&[3.0, 4.0, 0.0], true);
        m.hand(&[f64::NAN, 0.0, 0.0], true);
        m.hand(&[100.0, 0.0, 0.0], true);
        m.hand(&[9.0, 9.0, 9.0], false);
        assert_eq!(m.hand_path, 5.0);
        m.completed = Some(1);
        m.hand(&[3.0, 4.0, 1.0], true);
        assert_eq!(m.hand_path, 5.0);
        let arm = |x: f64| ArmStatusT {
            position: vec![x, 0.0, 0.0],
            ..ArmStatusT::default()
        };
        m.completed = None;
        m.arm(&arm(0.0));
        m.arm(&arm(0.5));
        assert_eq!(m.robot_path, 0.5);
        assert_eq!(m.last_arm.as_ref().map(|a| a.position[0]), Some(0.5));
    }

    #[test]
    fn following_and_surprises_are_in_feature_scales() {
        let mut m = Measures::default();
        let scales = [1.0, 2.0];
        m.plan(&plan(&[1.0, 0.0], &[0.0, 0.0]), &scales);
        // The robot jumps by 2 scales while the hand stays: a surprise.
        m.plan(&plan(&[1.0, 4.0], &[0.0, 0.0]), &scales);
        // A plan of the wrong shape, or a hold, is not measured but kept as the last plan.
        m.plan(&plan(&[1.0], &[0.0]), &scales);
        let e = m.experience(true, 1, 2.0);
        let first = (0.5f64).sqrt();
        let second = ((1.0 + 4.0) / 2.0f64).sqrt();
        assert!((e.following - (first + second) / 2.0).abs() < 1e-12);
        assert_eq!(e.surprises_per_s, 0.5);
        assert_eq!(m.last_plan.map(|p| p.robot_features.len()), Some(1));
    }
}
