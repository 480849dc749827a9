//! One run of the trust-region method from one start.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use super::objective::quad_term;
use super::{BoxQp, Objective, SolveResult, SolveStatus, SqpOptions};

/// Runs the trust-region method from one start (which must be inside the bounds). After every
/// accepted step `abandon(x, f)` may end the run (status `Abandoned`).
pub fn solve_from(
    obj: &Objective<'_>,
    qp: &mut BoxQp,
    start: &[f64],
    opts: &SqpOptions,
    abandon: &mut dyn FnMut(&[f64], f64) -> bool,
) -> SolveResult {
    let d = start.len();
    let mut x = start.to_vec();
    let mut grad = vec![0.0; d];
    let mut h = vec![0.0; d * d];
    let mut f = obj.model(&x, &mut grad, &mut h);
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
        let Some(z) = qp.solve(&hs, &gs, &lo, &hi) else {
            return fail(x, it);
        };
        let step: Vec<f64> = (0..d).map(|i| z[i] * sc[i]).collect();
        // Model reduction along t·δ: t·(−gᵀδ) − ½ t² δᵀHδ.
        let descent = -(0..d).map(|i| grad[i] * step[i]).sum::<f64>();
        let curvature = quad_term(&h, &step, d);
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
        // Ratio test on the QP step; when it fails, backtrack along the same step (cheap
        // objective evaluations) before paying for another subproblem, and shrink the region
        // to what was accepted.
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..6 {
            let trial: Vec<f64> = (0..d)
                .map(|i| (x[i] + t * step[i]).clamp(obj.lower[i], obj.upper[i]))
                .collect();
            let ft = obj.value(&trial);
            if !ft.is_finite() {
                return fail(x, it);
            }
            let pred_t = t * descent - 0.5 * t * t * curvature;
            let rho = (f - ft) / pred_t.max(f64::MIN_POSITIVE);
            if rho > 1e-4 {
                accepted = Some((trial, ft, rho));
                break;
            }
            t *= 0.5;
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
        x = trial;
        f = obj.model(&x, &mut grad, &mut h);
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
        if abandon(&x, f) {
            return SolveResult {
                x,
                objective: f,
                iterations: it,
                status: SolveStatus::Abandoned,
            };
        }
    }
    SolveResult {
        x,
        objective: f,
        iterations: opts.max_iterations,
        status: SolveStatus::MaxIterations,
    }
}
