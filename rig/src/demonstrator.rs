//! The demonstration generator: seeded samples of successful (and failed) grasps of the cup,
//! labelled by the ground truth, as a lab would record them with its own robot.
//!
//! Proposal: with probability 0.8 a grasp near one task's centre (Gaussian, 0.9 × the region's
//! widths), else uniform in the schema's bounds. Each sample is labelled with the combination
//! of tasks it satisfies, and kept until every combination has `per_combination` samples or the
//! attempt budget is spent; "none" (combination 0) keeps the failed grasps. A combination still
//! short then (narrow regions that barely overlap) gets proposals around the mean of its tasks'
//! centres (0.5 × their mean widths) until it is full.

use planner::{Combination, Demos, Hand, Scene, Schema, COMBINATIONS};

use crate::affordance::Affordance;
use crate::random::{normal, uniform, SplitMix64};

/// Generates demonstrations for `hand`, reproducibly from `seed`.
pub fn generate(hand: Hand, scene: &Scene, seed: u64, per_combination: usize) -> Demos {
    let schema = Schema::new(hand, scene);
    let truth = Affordance::for_hand(hand);
    let mut rng = SplitMix64::new(seed ^ (hand as u64).wrapping_mul(0x9e37_79b9));
    let mut counts = [0usize; COMBINATIONS];
    let mut demos = Demos {
        hand,
        features: Vec::new(),
        combinations: Vec::new(),
    };
    let budget = per_combination.saturating_mul(COMBINATIONS * 1000);
    let keep = |demos: &mut Demos, counts: &mut [usize; COMBINATIONS], x: Vec<f64>| {
        let k = truth.combination(&x);
        if counts[k.index()] < per_combination {
            counts[k.index()] += 1;
            demos.features.push(x);
            demos.combinations.push(k);
        }
    };
    for _ in 0..budget {
        if counts.iter().all(|c| *c >= per_combination) {
            break;
        }
        let x: Vec<f64> = if uniform(&mut rng) < 0.8 {
            let r = &truth.tasks[(rng.next_u64() % 3) as usize];
            r.centre
                .iter()
                .zip(&r.width)
                .map(|(c, w)| c + 0.9 * w * normal(&mut rng))
                .collect()
        } else {
            schema
                .lower
                .iter()
                .zip(&schema.upper)
                .map(|(l, u)| l + (u - l) * uniform(&mut rng))
                .collect()
        };
        keep(&mut demos, &mut counts, schema.clip(&x));
    }
    // Combinations the proposal rarely reaches (where narrow regions barely overlap): propose
    // around the mean of their tasks' centres until they are full too.
    for k in Combination::all().filter(|k| *k != Combination::NONE) {
        let tasks: Vec<&crate::affordance::Region> = k.tasks().map(|t| truth.region(t)).collect();
        let n = tasks.len() as f64;
        for _ in 0..budget {
            if counts[k.index()] >= per_combination {
                break;
            }
            let x: Vec<f64> = (0..schema.dim())
                .map(|i| {
                    let c = tasks.iter().map(|r| r.centre[i]).sum::<f64>() / n;
                    let w = tasks.iter().map(|r| r.width[i]).sum::<f64>() / n;
                    c + 0.5 * w * normal(&mut rng)
                })
                .collect();
            keep(&mut demos, &mut counts, schema.clip(&x));
        }
    }
    demos
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_combination_is_demonstrated_reproducibly() {
        for hand in Hand::ALL {
            let d = generate(hand, &Scene::default(), 1, 60);
            let mut counts = [0; COMBINATIONS];
            for k in &d.combinations {
                counts[k.index()] += 1;
            }
            assert!(counts.iter().all(|c| *c == 60), "{hand:?}: {counts:?}");
            assert_eq!(d, generate(hand, &Scene::default(), 1, 60));
            assert_ne!(d, generate(hand, &Scene::default(), 2, 60));
        }
    }
}
