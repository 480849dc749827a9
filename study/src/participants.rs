//! Simulated participants' judgements, for `--auto` sessions and the demo. Their hands are
//! `rig::operator` (motor behaviour, perception, adaptation); here is what they say about it.
//! Neither model has a parameter per controller: operators answer from what they experienced,
//! bystanders rank what they see.
//!
//! **Operators** answer each questionnaire item from a latent score built from the trial's
//! [`Experience`]: success (±1), failed attempts, log duration relative to 20 s, how far the
//! robot was from their hand (RMS over features in feature scales) and how often it jumped
//! while their hand was still. Each default item (q1 … q8) weighs those as its wording says
//! (control, intent, predictability, trust, reuse; frustration, effort, surprise; an item of
//! another protocol counts as overall satisfaction or, if negative, dissatisfaction). The
//! answer is 4 + 1.5 × sensitivity × latent + leniency + noise, rounded and clipped to the
//! scale; sensitivity, leniency and noise are the operator's, drawn from their seed.
//!
//! **Bystanders** see the target task, the operator's hand and the three final robot grasps.
//! Task completion: the ground-truth score of the robot's grasp for the target task (what a
//! person who knows cups sees) plus perception noise; following: minus the scaled distance
//! between the robot's and the hand's configuration, plus noise; preference: a mix of the two
//! standardised within the set, weight on completion drawn per evaluator in [0.55, 0.9] (the
//! paper's bystanders valued completion), plus noise. Ranks sort the three, best first.

use planner::{Hand, Scene, Schema, Task};
use rig::affordance::Affordance;
use rig::random::{normal, uniform, SplitMix64};

use crate::engine::Experience;
use crate::protocol::{Criterion, Polarity};

/// A simulated operator's way of answering.
#[derive(Debug, Clone)]
pub struct SimOperator {
    /// Added to every answer (some people agree more readily).
    pub leniency: f64,
    /// How strongly experiences move the answers.
    pub sensitivity: f64,
    /// Standard deviation of the answer noise, points.
    pub noise: f64,
    rng: SplitMix64,
}

/// Keeps the questionnaire's draws apart from the same seed's motor draws.
const ANSWER_SALT: u64 = 0x11ce_7a75_0000_0001;

impl SimOperator {
    pub fn for_participant(seed: u64) -> SimOperator {
        let mut rng = SplitMix64::new(seed ^ ANSWER_SALT);
        let leniency = 0.5 * normal(&mut rng);
        let sensitivity = 0.7 + 0.6 * uniform(&mut rng);
        let noise = 0.5 + 0.4 * uniform(&mut rng);
        SimOperator {
            leniency,
            sensitivity,
            noise,
            rng,
        }
    }

    /// The latent score of the item with `key` (and `polarity`) after `e`: positive means
    /// agree.
    fn latent(key: &str, polarity: Polarity, e: &Experience) -> f64 {
        let s = if e.success { 1.0 } else { -1.0 };
        let a = f64::from(e.attempts.saturating_sub(1));
        let t = (e.duration_s.max(1.0) / 20.0).ln();
        let f = e.following;
        let u = (10.0 * e.surprises_per_s).min(3.0);
        match key {
            "q1" => 0.6 * s - 1.0 * f - 0.2 * a,
            "q2" => 0.9 * s - 0.5 * f - 0.3 * a,
            "q3" => 0.3 * s - 0.9 * f - 1.2 * u,
            "q4" => 0.9 * s - 0.4 * a - 0.3 * t,
            "q5" => 0.7 * s - 0.3 * t - 0.3 * f - 0.2 * a,
            "q6" => -0.8 * s + 0.4 * a + 0.4 * t + 0.3 * f,
            "q7" => 0.6 * t + 0.4 * a - 0.3 * s,
            "q8" => 1.2 * u + 0.6 * f,
            _ => {
                let overall = 0.8 * s - 0.3 * t - 0.3 * f - 0.2 * a;
                match polarity {
                    Polarity::Positive => overall,
                    Polarity::Negative => -overall,
                }
            }
        }
    }

    /// Answers to every item (key, polarity) on a `points` scale.
    pub fn answers(&mut self, items: &[(&str, Polarity)], points: u8, e: &Experience) -> Vec<u8> {
        let top = f64::from(points);
        let mid = (top + 1.0) / 2.0;
        items
            .iter()
            .map(|(k, p)| {
                let v = mid
                    + 1.5 * self.sensitivity * Self::latent(k, *p, e)
                    + self.leniency
                    + self.noise * normal(&mut self.rng);
                v.round().clamp(1.0, top) as u8
            })
            .collect()
    }
}

/// A simulated bystander.
#[derive(Debug, Clone)]
pub struct SimBystander {
    /// Weight of task completion in overall preference.
    pub completion_weight: f64,
    /// Perception noise on each judgement.
    pub noise: f64,
    rng: SplitMix64,
}

/// What a bystander sees of one member of a set.
#[derive(Debug, Clone, PartialEq)]
pub struct Seen<'a> {
    pub robot_features: &'a [f64],
    pub human_features: &'a [f64],
}

impl SimBystander {
    pub fn for_evaluator(seed: u64) -> SimBystander {
        let mut rng = SplitMix64::new(seed ^ 0xb757_a4de_0000_0002);
        SimBystander {
            completion_weight: 0.55 + 0.35 * uniform(&mut rng),
            noise: 0.15 + 0.2 * uniform(&mut rng),
            rng,
        }
    }

    /// Ranks (1 best) of the members on each criterion.
    pub fn rank(
        &mut self,
        task: Task,
        members: &[Seen<'_>],
        criteria: &[Criterion],
    ) -> Vec<Vec<u8>> {
        let truth = Affordance::for_hand(Hand::Mico3);
        let scales = Schema::new(Hand::Mico3, &Scene::default()).scale;
        let completion: Vec<f64> = members
            .iter()
            .map(|m| {
                let x: Vec<f64> = m.robot_features.to_vec();
                let ok = x.len() == scales.len();
                let score = if ok {
                    truth.region(task).score(&x)
                } else {
                    0.0
                };
                score + self.noise * normal(&mut self.rng)
            })
            .collect();
        let following: Vec<f64> = members
            .iter()
            .map(|m| {
                let d = m
                    .robot_features
                    .iter()
                    .zip(m.human_features)
                    .zip(&scales)
                    .map(|((r, h), s)| ((r - h) / s).powi(2))
                    .sum::<f64>()
                    / scales.len() as f64;
                -d.sqrt() + self.noise * normal(&mut self.rng)
            })
            .collect();
        let z = |v: &[f64]| -> Vec<f64> {
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
            v.iter()
                .map(|x| if sd > 1e-12 { (x - mean) / sd } else { 0.0 })
                .collect()
        };
        let (zc, zf) = (z(&completion), z(&following));
        let w = self.completion_weight;
        let preference: Vec<f64> = zc
            .iter()
            .zip(&zf)
            .map(|(c, f)| w * c + (1.0 - w) * f + 0.3 * normal(&mut self.rng))
            .collect();
        criteria
            .iter()
            .map(|c| {
                let utility = match c {
                    Criterion::TaskCompletion => &completion,
                    Criterion::Following => &following,
                    Criterion::Preference => &preference,
                };
                ranks(utility)
            })
            .collect()
    }
}

/// Ranks 1 (highest utility) … n; equal utilities go to the earlier member (no ties).
pub fn ranks(utility: &[f64]) -> Vec<u8> {
    let mut order: Vec<usize> = (0..utility.len()).collect();
    order.sort_by(|a, b| utility[*b].total_cmp(&utility[*a]).then(a.cmp(b)));
    let mut r = vec![0u8; utility.len()];
    for (rank, i) in order.into_iter().enumerate() {
        r[i] = rank as u8 + 1;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exp(success: bool, attempts: u32, following: f64) -> Experience {
        Experience {
            success,
            attempts,
            duration_s: 20.0,
            following,
            surprises_per_s: 0.0,
        }
    }

    #[test]
    fn operators_answer_from_experience_within_the_scale() {
        let items = [("q1", Polarity::Positive), ("q6", Polarity::Negative)];
        let mut op = SimOperator::for_participant(3);
        let (mut good, mut bad) = (0.0, 0.0);
        for _ in 0..200 {
            let g = op.answers(&items, 7, &exp(true, 1, 0.0));
            let b = op.answers(&items, 7, &exp(false, 4, 2.0));
            assert!(g.iter().chain(&b).all(|v| (1..=7).contains(v)));
            good += f64::from(g[0]) - f64::from(g[1]);
            bad += f64::from(b[0]) - f64::from(b[1]);
        }
        assert!(
            good > bad + 200.0,
            "control up, frustration down: {good} vs {bad}"
        );
        let (a, b) = (
            SimOperator::for_participant(3),
            SimOperator::for_participant(3),
        );
        assert_eq!(
            (a.leniency, a.sensitivity, a.noise),
            (b.leniency, b.sensitivity, b.noise)
        );
    }

    #[test]
    fn ranks_are_a_full_ranking() {
        assert_eq!(ranks(&[0.2, 0.9, 0.5]), [3, 1, 2]);
        assert_eq!(ranks(&[0.5, 0.5, 0.5]), [1, 2, 3]);
        let truth = Affordance::for_hand(Hand::Mico3);
        let good = truth.region(Task::Use).centre.clone();
        let mut bad = good.clone();
        bad[0] += 0.2;
        let mut b = SimBystander::for_evaluator(1);
        let mut first = 0;
        for _ in 0..100 {
            let r = b.rank(
                Task::Use,
                &[
                    Seen {
                        robot_features: &bad,
                        human_features: &bad,
                    },
                    Seen {
                        robot_features: &good,
                        human_features: &bad,
                    },
                ],
                &[Criterion::TaskCompletion, Criterion::Following],
            );
            first += usize::from(r[0][1] == 1);
            assert_eq!(r[1][0], 1, "the one on the hand follows it best");
        }
        assert!(first > 90, "{first}");
    }
}
