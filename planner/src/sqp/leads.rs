//! Leads: two starts for eq. 7 toward the minima that neither the hand's run nor the means'
//! reach.
//!
//! Where the robot's posterior saturates at the hand, eq. 7 is locally flat there: the hand's
//! own run stops at once, and a lower minimum lies on the edge of another component's region
//! a few centimetres away (where P^R mixes the components P^H wants). A run from a
//! component's mean is pulled by the mimic term straight toward the hand and crosses those
//! edges; on `bench/`'s held-out mixes such minima were the KNITRO problems SciPy's nine
//! starts beat by up to 0.26. A better point than the hand has a mimic term below f(hand), so
//! each lead is the lowest of a few points, within that bound, along one family of lines
//! from the hand: toward every component's mean, and along every component's mimic-metric
//! steepest ascent of ln P_k (d = C⁻¹ ∇ ln P_k), the cheapest way out of the hand's region
//! into component k's.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use super::Objective;
use crate::gmm::{MAX_COMPONENTS, MAX_DIM};

/// At most two starts for eq. 7 from the clipped hand `hand` and the clipped means `means`:
/// the lowest of `points` points along the segments toward the means, and the lowest along
/// the rays of steepest ascent; each within the bounds and where the mimic term measured from
/// `hand` is no more than f(hand) (the bound every better point obeys when the hand is inside
/// the box; for a hand outside it, the same region around its clipped image). None for eq. 4
/// (a zero `c_i`: no mimic metric) or a non-finite f(hand).
pub fn leads(obj: &Objective<'_>, hand: &[f64], means: &[&[f64]], points: usize) -> Vec<Vec<f64>> {
    // Eq. 4 first: Intent Only pays nothing for the leads it does not have.
    if points == 0 || !obj.mimic_metric() {
        return Vec::new();
    }
    let f_hand = obj.value(hand);
    if !f_hand.is_finite() {
        return Vec::new();
    }
    let d = hand.len();
    let k_n = obj.gmm.len();
    let pencil = obj.gmm.lines_from(hand);
    // The lowest of the points along the lines hand + t·dir, 0 < t ≤ t_max, where t_max is
    // the least of `cap`, the box's edge and where the mimic term alone reaches f(hand).
    let lowest = |dirs: &mut dyn Iterator<Item = [f64; MAX_DIM]>, cap: f64| {
        let mut best: Option<(f64, f64, [f64; MAX_DIM])> = None;
        let mut p = [0.0; MAX_COMPONENTS];
        for dir in dirs {
            let cost: f64 = (0..d).map(|i| obj.c[i] * dir[i] * dir[i]).sum();
            if cost.is_nan() || cost <= 0.0 {
                continue;
            }
            let mut t_max = (f_hand / cost).sqrt().min(cap);
            for i in 0..d {
                if dir[i] > 0.0 {
                    t_max = t_max.min((obj.upper[i] - hand[i]) / dir[i]);
                } else if dir[i] < 0.0 {
                    t_max = t_max.min((obj.lower[i] - hand[i]) / dir[i]);
                }
            }
            let line = pencil.along(&dir[..d]);
            for j in 1..=points {
                let t = t_max * j as f64 / points as f64;
                let f = obj.value_along(&line, (hand, &dir[..d], t), &mut p[..k_n]);
                if f.is_finite() && best.as_ref().is_none_or(|b| f < b.0) {
                    best = Some((f, t, dir));
                }
            }
        }
        best.map(|(_, t, dir)| {
            (0..d)
                .map(|i| (hand[i] + t * dir[i]).clamp(obj.lower[i], obj.upper[i]))
                .collect::<Vec<f64>>()
        })
    };
    // Toward each mean, no farther than the mean itself.
    let mut segments = means.iter().map(|m| {
        let mut dir = [0.0; MAX_DIM];
        for i in 0..d {
            dir[i] = m[i] - hand[i];
        }
        dir
    });
    // Along C⁻¹ u_k, u_k = ∇ ln P_k at the hand (the centred gradient, from the pencil).
    let mut p = [0.0; MAX_COMPONENTS];
    let mut u = [0.0; MAX_COMPONENTS * MAX_DIM];
    pencil.posterior_and_centred_gradients(&mut p, &mut u);
    let mut rays = (0..k_n).map(|k| {
        let mut dir = [0.0; MAX_DIM];
        for i in 0..d {
            dir[i] = u[k * d + i] / obj.c[i];
        }
        dir
    });
    lowest(&mut segments, 1.0)
        .into_iter()
        .chain(lowest(&mut rays, f64::INFINITY))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::{solve_from, BoxQp, SqpOptions};
    use super::*;
    use crate::gmm::{Component, Gmm};

    /// Two components far apart (means 0 and 4, σ = 0.5), the hand on the first one's mean, P^H
    /// wanting both equally, a weak mimic term: the lowest minimum is near the edge between
    /// them (x ≈ 2, f ≈ 0.04); at the hand the posterior is saturated and f = 0.25 is flat.
    fn edge_problem<'a>(gmm: &'a Gmm, c: &'a [f64]) -> Objective<'a> {
        Objective {
            gmm,
            p_human: &[0.5, 0.5],
            human: &[0.0],
            c,
            lower: &[-5.0],
            upper: &[5.0],
            scale: &[1.0],
        }
    }

    fn two_far() -> Gmm {
        let comp = |m: f64| Component {
            mean: vec![m],
            cov: vec![vec![0.25]],
            prior: 0.5,
        };
        Gmm::new(vec![comp(0.0), comp(4.0)]).unwrap()
    }

    #[test]
    fn each_lead_starts_where_the_hands_run_cannot_go() {
        let gmm = two_far();
        let obj = edge_problem(&gmm, &[0.01]);
        let opts = SqpOptions::default();
        let mut qp = BoxQp::new(1).unwrap();
        let run = |qp: &mut BoxQp, x: &[f64]| solve_from(&obj, qp, x, &opts, &mut |_, _, _| false);
        let from_hand = run(&mut qp, &[0.0]);
        assert!((from_hand.objective - 0.25).abs() < 1e-6, "{from_hand:?}");
        let leads = leads(&obj, &[0.0], &[&[0.0][..], &[4.0][..]], 8);
        assert_eq!(leads.len(), 2, "a segment's and a ray's: {leads:?}");
        for lead in &leads {
            let r = run(&mut qp, lead);
            assert!(r.objective < 0.05, "from {lead:?}: {r:?}");
            assert!((r.x[0] - 2.0).abs() < 0.5, "{r:?}");
        }
    }

    /// Every lead is inside the bounds and where the mimic term alone is at most f(hand) (a
    /// better point cannot lie farther out), and eq. 4 has none.
    #[test]
    fn leads_lie_where_a_better_point_can_lie_and_eq4_has_none() {
        let gmm = two_far();
        for c in [0.01, 0.2, 3.0] {
            let obj = edge_problem(&gmm, std::slice::from_ref(&c));
            let f_hand = obj.value(&[0.0]);
            for lead in leads(&obj, &[0.0], &[&[0.0][..], &[4.0][..]], 8) {
                assert!((-5.0..=5.0).contains(&lead[0]));
                assert!(
                    c * lead[0] * lead[0] <= f_hand * (1.0 + 1e-12),
                    "{c} {lead:?}"
                );
            }
        }
        let obj = edge_problem(&gmm, &[0.0]);
        assert!(leads(&obj, &[0.0], &[&[0.0][..], &[4.0][..]], 8).is_empty());
    }
}
