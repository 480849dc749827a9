//! The next edge: one more start for eq. 7, beyond a ridge from the lowest minimum found.
//!
//! Under eq. 7 a minimum often lies on the edge between two components' regions, where P^R
//! mixes the two that P^H wants most; a lower one can lie a few centimetres on, where a third
//! component's region meets those two (a junction), behind a ridge that no start's run
//! crosses. On `bench/`'s seed 4 SciPy's nine starts found two such junctions, lower by 0.020
//! and 0.012, that neither the hand's run, the means' nor the [`leads`](super::leads) reached:
//! their runs ended on the neighbouring two-component edge. Walking from that edge into each
//! component's region (along the mimic-metric ascent of ln P_k, as the leads do from the
//! hand), the objective rises, then falls again where P^R passes the next edge: the lowest such
//! line-local minimum is the start. No point along the rays was lower than the minimum itself,
//! so no cheaper test could tell when to look: the run is paid for wherever the minimum is an
//! edge.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use super::Objective;
use crate::gmm::{MAX_COMPONENTS, MAX_DIM};

/// A start beyond the next edge from the minimum `x` (objective `f`), or `None`: for eq. 4 (a
/// zero `c_i`: no mimic metric, and its problems lost no basin this way), where `points` is 0,
/// and where `x` is not on an edge (the second largest P^R at most `mix`). Along the ray
/// x + t·C⁻¹∇ln P_k of every component k, scaled to one feature scale at t = 1 (every
/// coordinate within one, one of them at it), at `points` evenly spaced t in (0, 1] and inside
/// the bounds: the first line-local minimum after the objective rose; the lowest over the rays.
pub fn next_edge(
    obj: &Objective<'_>,
    x: &[f64],
    f: f64,
    points: usize,
    mix: f64,
) -> Option<Vec<f64>> {
    if points == 0 || !obj.mimic_metric() || !f.is_finite() {
        return None;
    }
    let (d, k_n) = (x.len(), obj.gmm.len());
    let pencil = obj.gmm.lines_from(x);
    let mut p = [0.0; MAX_COMPONENTS];
    let mut u = [0.0; MAX_COMPONENTS * MAX_DIM];
    pencil.posterior_and_centred_gradients(&mut p, &mut u);
    let mut ranked = p;
    ranked[..k_n].sort_by(|a, b| b.total_cmp(a));
    if k_n < 2 || ranked[1] <= mix {
        return None;
    }
    let mut best: Option<(f64, Vec<f64>)> = None;
    for k in 0..k_n {
        let mut dir = [0.0; MAX_DIM];
        for i in 0..d {
            dir[i] = u[k * d + i] / obj.c[i];
        }
        let norm = (0..d)
            .map(|i| dir[i].abs() / obj.scale[i])
            .fold(0.0, f64::max);
        if !(norm > 0.0 && norm.is_finite()) {
            continue;
        }
        for v in &mut dir[..d] {
            *v /= norm;
        }
        let line = pencil.along(&dir[..d]);
        let (mut prev, mut rose, mut found) = (f, false, None);
        for j in 1..=points {
            let t = j as f64 / points as f64;
            let at = |i: usize| x[i] + t * dir[i];
            if (0..d).any(|i| at(i) < obj.lower[i] || at(i) > obj.upper[i]) {
                break;
            }
            let ft = obj.value_along(&line, (x, &dir[..d], t), &mut p[..k_n]);
            if !ft.is_finite() {
                break;
            }
            if ft > prev {
                // Rising again after a fall: the line-local minimum is behind.
                if found.is_some() {
                    break;
                }
                rose = true;
            } else if rose {
                found = Some((ft, t));
            }
            prev = ft;
        }
        if let Some((ft, t)) = found {
            if best.as_ref().is_none_or(|b| ft < b.0) {
                best = Some((ft, (0..d).map(|i| x[i] + t * dir[i]).collect()));
            }
        }
    }
    best.map(|b| b.1)
}

#[cfg(test)]
mod tests {
    use super::super::{solve, solve_from, BoxQp, SqpOptions};
    use super::*;
    use crate::gmm::{Component, Gmm};

    /// Three components on a line (means 0, 2 and 4, σ = 0.5), P^H wanting the first at 0.3
    /// and the third at 0.7, a weak mimic term toward the hand at 0: the hand's run ends on
    /// the near edge (x ≈ 1, f ≈ 0.37, where only the first two mix) and a lower minimum lies
    /// on the far one (x ≈ 3.2, f ≈ 0.09), behind the middle component's region.
    fn line3() -> Gmm {
        let comp = |m: f64| Component {
            mean: vec![m],
            cov: vec![vec![0.25]],
            prior: 1.0 / 3.0,
        };
        Gmm::new(vec![comp(0.0), comp(2.0), comp(4.0)]).unwrap()
    }

    fn problem<'a>(gmm: &'a Gmm, p_human: &'a [f64], c: &'a [f64]) -> Objective<'a> {
        Objective {
            gmm,
            p_human,
            human: &[0.0],
            c,
            lower: &[-5.0],
            upper: &[6.0],
            scale: &[2.0],
        }
    }

    #[test]
    fn the_next_edge_is_beyond_the_ridge_and_its_run_finds_the_lower_minimum() {
        let gmm = line3();
        let p_human = [0.3, 0.0, 0.7];
        let c = [0.002];
        let obj = problem(&gmm, &p_human, &c);
        let opts = SqpOptions::default();
        let mut qp = BoxQp::new(1).unwrap();
        let mut run = |x: &[f64]| solve_from(&obj, &mut qp, x, &opts, &mut |_, _, _| false);
        // From the hand: the near edge.
        let near = run(&[0.0]);
        assert!(near.x[0] > 0.5 && near.x[0] < 1.5, "{near:?}");
        let start = next_edge(&obj, &near.x, near.objective, 16, 0.2).expect("an edge");
        // Beyond the ridge (the middle component's region) and inside the bounds.
        assert!(start[0] > 2.0 && start[0] <= 6.0, "{start:?}");
        let far = run(&start);
        assert!(far.objective < near.objective - 0.2, "{near:?} {far:?}");
        assert!(far.x[0] > 3.0 && far.x[0] < 3.5, "{far:?}");
    }

    /// The multistart runs it (here with no samples, which could find the far edge too), and
    /// without it stays on the near one.
    #[test]
    fn the_multistart_runs_from_the_next_edge() {
        let gmm = line3();
        let p_human = [0.3, 0.0, 0.7];
        let c = [0.002];
        let obj = problem(&gmm, &p_human, &c);
        let opts = SqpOptions {
            sample_runs: 0,
            ..SqpOptions::default()
        };
        let with = solve(&obj, &[vec![0.0]], &opts);
        let without = solve(
            &obj,
            &[vec![0.0]],
            &SqpOptions {
                edge_points: 0,
                ..opts
            },
        );
        assert!(
            with.x[0] > 3.0 && without.x[0] < 1.5,
            "{with:?} {without:?}"
        );
    }

    #[test]
    fn no_edge_for_eq4_off_an_edge_or_without_points() {
        let gmm = line3();
        let p_human = [0.3, 0.0, 0.7];
        // Eq. 4: no mimic metric.
        let obj = problem(&gmm, &p_human, &[0.0]);
        assert_eq!(next_edge(&obj, &[1.0], obj.value(&[1.0]), 16, 0.2), None);
        let c = [0.002];
        let obj = problem(&gmm, &p_human, &c);
        // At a component's mean P^R is one component's: not an edge.
        assert_eq!(next_edge(&obj, &[0.0], obj.value(&[0.0]), 16, 0.2), None);
        assert_eq!(next_edge(&obj, &[1.0], obj.value(&[1.0]), 0, 0.2), None);
    }
}
