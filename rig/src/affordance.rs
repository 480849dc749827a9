//! Ground truth of the simulated world: which grasps of the cup satisfy which task, per hand.
//!
//! A task's region is an axis-aligned Gaussian bump over a hand's features, judged per feature
//! group: for the position, the orientation and the fingers, q̄_g = mean_i ((x_i − c_i) / w_i)²
//! over the group's features; the score at x is exp(−½ max_g q̄_g), and a grasp satisfies the
//! task when the score is above [`SATISFIED`] (every group within one width in the
//! root-mean-square sense). Per group, because a grasp is only as good as its worst part: a
//! palm 4 cm from where the fingers can wrap the cup does not hold it, however well the hand
//! is turned and closed. The regions overlap (a side grasp at mid height can serve use and
//! handover),
//! so every combination of tasks has grasps. Hands differ physically, so their regions differ:
//! the operator's hand wraps the cup (closures ~0.8) and holds it more upright, the MICO's three
//! fingers close less and approach from a steeper angle, the gripper pinches near the rim. Tasks
//! differ in how precise a grasp they need, a factor on every width ([`tolerance`]): drinking
//! 0.9 (the rim stays free of the palm), transferring 0.85 (a full cup lifted without
//! spilling), handing over 0.86 (the far side left to the receiver). These factors and the
//! MICO's widths are calibrated once, for every controller alike, so that the simulated study
//! is neither trivial nor hopeless (ARCHITECTURE.md, "Simulated participants"); changing them
//! means regenerating `data/demos` (`telestudy model demos`).

use planner::{Combination, Hand, Schema, Task};

/// Closure of a relaxed, open hand (human or robot), 0 = flat … 1 = fist.
pub const OPEN: f64 = 0.1;

/// Score above which a grasp satisfies a task.
pub const SATISFIED: f64 = 0.606_530_659_712_633_4; // exp(-1/2)

/// One task region: centre and half-widths per feature.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub centre: Vec<f64>,
    pub width: Vec<f64>,
}

impl Region {
    /// exp(−½ q̄) with q̄ the worst of the three feature groups' mean squared distances in
    /// widths (position, orientation, fingers; see the module doc).
    pub fn score(&self, x: &[f64]) -> f64 {
        let dist = |range: std::ops::Range<usize>| -> f64 {
            let n = range.len().max(1) as f64;
            range
                .filter_map(|i| {
                    Some(((x.get(i)? - self.centre.get(i)?) / self.width.get(i)?).powi(2))
                })
                .sum::<f64>()
                / n
        };
        let q = dist(0..3).max(dist(3..6)).max(dist(6..self.centre.len()));
        (-0.5 * q).exp()
    }
}

/// The three task regions (use, transfer, handover) of one hand.
#[derive(Debug, Clone, PartialEq)]
pub struct Affordance {
    pub hand: Hand,
    pub tasks: [Region; 3],
}

/// How much a task tolerates, as a factor on every width (see the module doc).
pub fn tolerance(task: Task) -> f64 {
    match task {
        Task::Use => 0.9,
        Task::Transfer => 0.85,
        Task::Handover => 0.86,
    }
}

#[allow(clippy::too_many_arguments)]
fn region(
    task: Task,
    pos: [f64; 3],
    ori: [f64; 3],
    closure: f64,
    hand: Hand,
    pos_w: f64,
    ori_w: f64,
    clo_w: f64,
) -> Region {
    let k = tolerance(task);
    let mut centre: Vec<f64> = pos.into_iter().chain(ori).collect();
    centre.extend(std::iter::repeat_n(closure, hand.fingers()));
    let mut width = vec![pos_w * k; 3];
    width.extend([ori_w * k; 3]);
    width.extend(std::iter::repeat_n(clo_w * k, hand.fingers()));
    Region { centre, width }
}

impl Affordance {
    pub fn for_hand(hand: Hand) -> Affordance {
        // Position relative to the cup (m), orientation as a rotation vector (rad), closure.
        // Widths are in the same units; the per-hand style is in centres and widths.
        let (closure, tilt, height, pos_w, ori_w, clo_w) = match hand {
            Hand::Human => (0.80, 1.20, 0.00, 0.045, 0.45, 0.20),
            Hand::Hand5 => (0.72, 1.30, 0.01, 0.040, 0.40, 0.18),
            Hand::Mico3 => (0.60, 1.55, 0.02, 0.026, 0.36, 0.22),
            Hand::Gripper2 => (0.52, 1.70, 0.04, 0.028, 0.34, 0.18),
        };
        let tasks = [
            // Use / drink: side grasp below the rim, palm facing the cup.
            region(
                Task::Use,
                [-0.070, 0.000, 0.050 + height],
                [0.0, tilt, 0.0],
                closure,
                hand,
                pos_w,
                ori_w,
                clo_w,
            ),
            // Transfer: higher, from above and behind, closed firmly.
            region(
                Task::Transfer,
                [-0.040, -0.020, 0.110 + height],
                [0.0, tilt + 0.35, 0.15],
                (closure + 0.12).min(1.0),
                hand,
                pos_w,
                ori_w,
                clo_w,
            ),
            // Handover: side grasp near the top, leaving the body free for the receiver.
            region(
                Task::Handover,
                [-0.060, 0.025, 0.090 + height],
                [0.25, tilt + 0.15, 0.0],
                (closure - 0.08).max(0.0),
                hand,
                pos_w,
                ori_w,
                clo_w,
            ),
        ];
        Affordance { hand, tasks }
    }

    /// The region of `task`.
    pub fn region(&self, task: Task) -> &Region {
        &self.tasks[task.index()]
    }

    /// The combination of tasks the grasp `x` satisfies.
    pub fn combination(&self, x: &[f64]) -> Combination {
        Task::ALL
            .into_iter()
            .filter(|t| self.satisfies(*t, x))
            .fold(Combination::NONE, Combination::with)
    }

    /// Whether `x` satisfies `task`.
    pub fn satisfies(&self, task: Task, x: &[f64]) -> bool {
        self.region(task).score(x) > SATISFIED
    }

    /// Every region lies inside the schema's bounds (so demonstrations can be valid grasps).
    pub fn inside(&self, schema: &Schema) -> bool {
        self.tasks.iter().all(|r| schema.contains(&r.centre))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::Scene;

    #[test]
    fn regions_overlap_and_stay_in_bounds() {
        for hand in Hand::ALL {
            let a = Affordance::for_hand(hand);
            assert!(a.inside(&Schema::new(hand, &Scene::default())), "{hand:?}");
            for t in Task::ALL {
                assert!(a.combination(&a.region(t).centre).contains(t));
            }
        }
    }

    /// A grasp is only as good as its worst part: a palm 1.2 widths off in every coordinate
    /// fails however exact the orientation and the fingers are; 0.9 widths passes.
    #[test]
    fn every_feature_group_must_be_within_its_widths() {
        let a = Affordance::for_hand(Hand::Mico3);
        let r = a.region(Task::Use);
        let shifted = |k: f64| -> Vec<f64> {
            r.centre
                .iter()
                .zip(&r.width)
                .enumerate()
                .map(|(i, (c, w))| if i < 3 { c + k * w } else { *c })
                .collect()
        };
        assert!(!a.satisfies(Task::Use, &shifted(1.2)));
        assert!(a.satisfies(Task::Use, &shifted(0.9)));
        // The mean over all nine features would have passed the first one.
        let q_all = 3.0 * 1.2f64.powi(2) / 9.0;
        assert!(q_all < 1.0);
    }
}
