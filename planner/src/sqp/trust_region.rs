//! One run of the trust-region method from one start.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use super::objective::{quad_term, Point};
use super::qp::solve_block;
use super::{BoxQp, Objective, SolveResult, SolveStatus, SqpOptions};
use crate::gmm::MAX_DIM;

/// Whether a run at x, f(x) and P^R(x) is to end (see [`solve_from`]).
pub type Abandon<'a> = dyn FnMut(&[f64], f64, &[f64]) -> bool + 'a;

/// Runs the trust-region method from one start (which must be inside the bounds). After every
/// accepted step `abandon(x, f, P^R(x))` may end the run (status `Abandoned`); the posterior is
/// the model's, evaluated there already.
pub fn solve_from(
    obj: &Objective<'_>,
    qp: &mut BoxQp,
    start: &[f64],
    opts: &SqpOptions,
    abandon: &mut Abandon<'_>,
) -> SolveResult {
    let d = start.len();
    let mut x = start.to_vec();
    let mut grad = vec![0.0; d];
    let mut h = vec![0.0; d * d];
    let mut at = Point::new();
    let mut f = obj.model(&x, &mut grad, &mut h, &mut at, opts.negative_curvature);
    // The model's own minimiser, from the factorisation it was built from (see `BoxQp::solve`).
    let mut newton = [0.0; MAX_DIM];
    let mut has_newton = obj.newton_step(&at, &grad, &mut newton[..d]);
    let fail = |x: Vec<f64>, it| SolveResult {
        x,
        objective: f64::INFINITY,
        iterations: it,
        status: SolveStatus::Failed,
    };
    if !f.is_finite() {
        return fail(x, 0);
    }
    // A sum of squares this small is a global minimum: nothing to improve.
    let optimal = |x: Vec<f64>, f: f64, it| SolveResult {
        x,
        objective: f,
        iterations: it,
        status: SolveStatus::Converged,
    };
    if f <= opts.optimal_floor {
        return optimal(x, f, 0);
    }
    let mut radius = opts.initial_radius;
    let mut lo = vec![0.0; d];
    let mut hi = vec![0.0; d];
    let mut gs = vec![0.0; d];
    let mut hs = vec![0.0; d * d];
    for it in 1..=opts.max_iterations {
        if grad.iter().chain(&h).any(|v| !v.is_finite()) {
            return fail(x, it - 1);
        }
        // Converged when the projected gradient step (in scales) vanishes.
        let pg = (0..d)
            .map(|i| {
                ((x[i] - grad[i]).clamp(obj.lower[i], obj.upper[i]) - x[i]).abs() / obj.scale[i]
            })
            .fold(0.0, f64::max);
        if pg < opts.gradient_tolerance {
            return SolveResult {
                x,
                objective: f,
                iterations: it - 1,
                status: SolveStatus::Converged,
            };
        }
        // The QP is posed in scaled steps z = δ / s, so every variable and its trust region
        // are of order one whatever the feature's unit (positions in m, angles in rad).
        let sc = obj.scale;
        for i in 0..d {
            lo[i] = ((obj.lower[i] - x[i]) / sc[i]).max(-radius);
            hi[i] = ((obj.upper[i] - x[i]) / sc[i]).min(radius);
            gs[i] = grad[i] * sc[i];
            for j in i..d {
                hs[i * d + j] = h[i * d + j] * sc[i] * sc[j];
            }
        }
        let mut zn = [0.0; MAX_DIM];
        for i in 0..d {
            zn[i] = newton[i] / sc[i];
        }
        let Some(z) = qp.solve(&hs, &gs, &lo, &hi, has_newton.then_some(&zn[..d])) else {
            return fail(x, it);
        };
        let mut step = [0.0; MAX_DIM];
        for i in 0..d {
            step[i] = z[i] * sc[i];
        }
        let step = &step[..d];
        let accel = if opts.geodesic {
            geodesic(obj, &at, &x, step, &z, &lo, &hi, &h)
        } else {
            [0.0; MAX_DIM]
        };
        // Model reduction along t·δ: t·(−gᵀδ) − ½ t² δᵀHδ.
        let descent = -(0..d).map(|i| grad[i] * step[i]).sum::<f64>();
        let curvature = quad_term(&h, step, d);
        let predicted = descent - 0.5 * curvature;
        let step_norm = (0..d)
            .map(|i| step[i].abs() / obj.scale[i])
            .fold(0.0, f64::max);
        if predicted.is_nan() || predicted <= opts.reduction_tolerance * (1.0 + f.abs()) {
            // The model sees no descent inside the region: a stationary point.
            return SolveResult {
                x,
                objective: f,
                iterations: it,
                status: SolveStatus::Converged,
            };
        }
        // Ratio test on the QP step, bent by the acceleration (the prediction is the model's
        // along δ: the bend corrects what the model misses); when it fails, backtrack along
        // the same curve x + tδ + ½t²a (cheap objective evaluations) before paying for
        // another subproblem, and shrink the region to what was accepted.
        // On the stack: several points a step, none allocated.
        let point = |t: f64| -> [f64; MAX_DIM] {
            let mut p = [0.0; MAX_DIM];
            for i in 0..d {
                p[i] =
                    (x[i] + t * step[i] + 0.5 * t * t * accel[i]).clamp(obj.lower[i], obj.upper[i]);
            }
            p
        };
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..6 {
            let trial = point(t);
            let ft = obj.value(&trial[..d]);
            if !ft.is_finite() {
                return fail(x, it);
            }
            let pred_t = t * descent - 0.5 * t * t * curvature;
            let rho = (f - ft) / pred_t.max(f64::MIN_POSITIVE);
            // A step that climbs over a ridge into another basin is not taken, however low it
            // lands: halfway along it the objective is above both ends. The run stays in the
            // basin it descends (the local search follows the hand's, and a multistart's runs
            // are judged by their basins); the convex model's long steps along negative
            // curvature would otherwise cross. One point is looked at: a long step that
            // passes a minimum before it climbs is not caught.
            if rho > 1e-4 && obj.value(&point(0.5 * t)[..d]) <= f.max(ft) {
                accepted = Some((trial, ft, rho));
                break;
            }
            t *= 0.5;
        }
        // A full step that did much better than the model said (ρ > 1.2: the valley falls
        // away faster than the model's curvature allows, as where a component's posterior
        // grows from nothing) is extended along the same curve, doubling while the objective
        // keeps falling and no ridge is crossed on the added stretch (its midpoint no higher
        // than its ends): `extrapolation` doublings at most, each two objective evaluations
        // instead of an iteration. Measured on `bench/`: Intent Only problems 184 → 139 iterations
        // (median), the same minima.
        if let Some((tr, ftr, rho)) = accepted.as_mut() {
            if t == 1.0 && *rho > 1.2 {
                let mut te = 2.0;
                for _ in 0..opts.extrapolation {
                    let cand = point(te);
                    let fc = obj.value(&cand[..d]);
                    if !(fc < *ftr && obj.value(&point(0.75 * te)[..d]) <= ftr.max(fc)) {
                        break;
                    }
                    (*tr, *ftr) = (cand, fc);
                    te *= 2.0;
                }
            }
        }
        let Some((trial, ft, rho)) = accepted else {
            radius = 0.25 * t * step_norm;
            if radius < 1e-9 {
                return SolveResult {
                    x,
                    objective: f,
                    iterations: it,
                    status: SolveStatus::Converged,
                };
            }
            continue;
        };
        let small = (f - ft) <= 1e-15 * (1.0 + f.abs());
        x.copy_from_slice(&trial[..d]);
        // f and P^R first: the tests below may end the run here, and then the gradient and
        // the convex model (its eigendecomposition) would be waste.
        f = obj.value_at(&x, &mut at);
        if !f.is_finite() {
            return fail(x, it);
        }
        if f <= opts.optimal_floor {
            return optimal(x, f, it);
        }
        if t < 1.0 {
            // The model was too optimistic that far: shrink, but not below what worked.
            radius = (t * step_norm).max(0.5 * radius.min(step_norm));
        } else if rho > 0.75 && step_norm > 0.99 * radius {
            radius = (2.0 * radius).min(8.0);
        }
        if small {
            return SolveResult {
                x,
                objective: f,
                iterations: it,
                status: SolveStatus::Converged,
            };
        }
        if abandon(&x, f, at.posterior(obj.gmm.len())) {
            return SolveResult {
                x,
                objective: f,
                iterations: it,
                status: SolveStatus::Abandoned,
            };
        }
        if it < opts.max_iterations {
            obj.model_at(&x, &mut at, &mut grad, &mut h, opts.negative_curvature);
            has_newton = obj.newton_step(&at, &grad, &mut newton[..d]);
        }
    }
    SolveResult {
        x,
        objective: f,
        iterations: opts.max_iterations,
        status: SolveStatus::MaxIterations,
    }
}

/// The geodesic acceleration of the step δ (Transtrum & Sethna, "Geodesic acceleration and the
/// small-curvature approximation for nonlinear least squares", 2012): a = −B⁻¹ Jᵀ r_vv on the
/// variables the step moves freely (the others are at a bound or at the region's edge), so
/// x + δ + ½a follows a valley that curves, where x + δ leaves it along its tangent: the
/// valleys of eq. 4 curve, and along them the steps shrank to a few hundredths of the region.
/// Zero where it would not be a small correction (2‖a‖ > 0.75 ‖δ‖ in scales, their α).
#[allow(clippy::too_many_arguments)]
fn geodesic(
    obj: &Objective<'_>,
    at: &Point,
    x: &[f64],
    step: &[f64],
    z: &[f64],
    lo: &[f64],
    hi: &[f64],
    h: &[f64],
) -> [f64; MAX_DIM] {
    let d = x.len();
    let mut accel = [0.0; MAX_DIM];
    let mut free = [0usize; MAX_DIM];
    let mut n = 0;
    for i in 0..d {
        if z[i] > lo[i] + 1e-12 && z[i] < hi[i] - 1e-12 {
            free[n] = i;
            n += 1;
        }
    }
    if n == 0 {
        return accel;
    }
    let mut rhs = [0.0; MAX_DIM];
    obj.curvature(at, x, step, &mut rhs);
    let mut neg = [0.0; MAX_DIM];
    for (a, &i) in free[..n].iter().enumerate() {
        neg[a] = -rhs[i];
    }
    let mut sol = [0.0; MAX_DIM];
    if solve_block(h, d, &free[..n], &neg[..n], &mut sol[..n]).is_none() {
        return accel;
    }
    for (a, &i) in free[..n].iter().enumerate() {
        accel[i] = sol[a];
    }
    let norm = |v: &[f64]| {
        (0..d)
            .map(|i| v[i].abs() / obj.scale[i])
            .fold(0.0, f64::max)
    };
    if !accel[..d].iter().all(|a| a.is_finite()) || 2.0 * norm(&accel[..d]) > 0.75 * norm(step) {
        return [0.0; MAX_DIM];
    }
    accel
}

#[cfg(test)]
mod tests {
    use super::super::three_components;
    use super::*;
    use crate::gmm::Gmm;

    /// Eq. 7 on three components, wanting the outer two at ½ each: a ridge at the middle one
    /// and a minimum on each side of it.
    fn run(gmm: &Gmm, human: f64, c: f64, start: f64, opts: &SqpOptions) -> SolveResult {
        let human = [human];
        let c = [c];
        let obj = Objective {
            gmm,
            p_human: &[0.5, 0.0, 0.5],
            human: &human,
            c: &c,
            lower: &[-3.0],
            upper: &[3.0],
            scale: &[1.0],
        };
        let mut qp = BoxQp::new(1).unwrap();
        solve_from(&obj, &mut qp, &[start], opts, &mut |_, _, _| false)
    }

    /// With the multistart's long steps a run started just left of the ridge jumps it (to
    /// 0.71, lower where it lands) unless the midpoint test keeps it left.
    #[test]
    fn a_step_does_not_climb_over_a_ridge() {
        let r = run(
            &three_components(),
            -0.1,
            0.05,
            -0.1,
            &SqpOptions::default(),
        );
        assert_eq!(r.status, SolveStatus::Converged);
        assert!(r.x[0] < 0.0, "{r:?}");
    }

    /// From far out, where the posterior is saturated and the valley falls faster the
    /// further one goes, extending the steps reaches the same minimum in fewer iterations.
    #[test]
    fn extending_steps_that_beat_their_model_saves_iterations() {
        let gmm = three_components();
        let with = SqpOptions::default();
        let without = SqpOptions {
            extrapolation: 0,
            ..with
        };
        let (a, b) = (
            run(&gmm, 0.0, 0.0, -2.9, &with),
            run(&gmm, 0.0, 0.0, -2.9, &without),
        );
        assert!((a.objective - b.objective).abs() < 1e-9, "{a:?} {b:?}");
        assert!(a.iterations < b.iterations, "{a:?} {b:?}");
    }
}
