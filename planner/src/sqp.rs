//! The bounded trust-region SQP solver for eq. 4 and eq. 7.
//!
//! Both objectives are half a sum of squares, f(R) = ½‖r(R)‖², with residuals
//! r_k = P_k^R(R) − P_k^H for every combination k and, for eq. 7, r_{K+i} = √(2 c_i)(R_i − H_i)
//! where c_i is the effective mimic coefficient of feature i. Each iteration solves the convex
//! QP  min ½ δᵀ B δ + ∇fᵀ δ  subject to the bounds (eq. 5) intersected with the trust region
//! |δ_i / s_i| ≤ Δ, with Clarabel: P upper-triangular CSC, the box as rows [I; −I] in a
//! nonnegative cone. B is the exact Hessian where it is positive definite, else the same matrix
//! with its eigenvalues replaced by their absolute values. A step is accepted by the ratio of
//! actual to predicted reduction; a rejected step is backtracked along before Δ shrinks.
//! Several starts are raced and the best point kept (the mixture makes f nonconvex).

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::gmm::{Gmm, MAX_COMPONENTS, MAX_DIM};

/// The problem: eq. 7 with coefficients `c`, eq. 4 when every `c_i` is 0.
pub struct Objective<'a> {
    pub gmm: &'a Gmm,
    pub p_human: &'a [f64],
    pub human: &'a [f64],
    /// Effective mimic coefficients c_i ≥ 0 (already divided by scale²).
    pub c: &'a [f64],
    pub lower: &'a [f64],
    pub upper: &'a [f64],
    /// Feature scales: the trust region is measured in them.
    pub scale: &'a [f64],
}

impl Objective<'_> {
    /// f(R), exactly as the report's `objective`.
    pub fn value(&self, r: &[f64]) -> f64 {
        let p = self.gmm.posterior(r);
        let intent: f64 = p
            .iter()
            .zip(self.p_human)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        // Terms with c_i = 0 (Intent Only) are absent, not 0 · ∞.
        let mimic: f64 = (0..r.len())
            .filter(|i| self.c[*i] != 0.0)
            .map(|i| self.c[i] * (r[i] - self.human[i]) * (r[i] - self.human[i]))
            .sum();
        0.5 * intent + mimic
    }

    /// f, gradient and a positive definite model Hessian (row-major d × d, upper triangle used)
    /// at R: the exact Hessian JᵀJ + Σ_k r_k ∇²P_k + 2 diag(c) where it is positive definite
    /// (Newton steps converge quadratically near a minimum), else the same matrix with its
    /// eigenvalues replaced by their absolute values.
    fn model(&self, r: &[f64], grad: &mut [f64], h: &mut [f64]) -> f64 {
        // One evaluation of the mixture serves f, the gradient, JᵀJ and the second-order term.
        let (k, d) = (self.gmm.len(), r.len());
        let mut p = [0.0; MAX_COMPONENTS];
        let mut u = [0.0; MAX_COMPONENTS * MAX_DIM];
        self.gmm
            .posterior_and_centred_gradients(r, &mut p[..k], &mut u[..k * d]);
        let f = self.gauss_newton(r, &p[..k], &u[..k * d], grad, h);
        let res: Vec<f64> = (0..k).map(|kk| p[kk] - self.p_human[kk]).collect();
        let mut second = [0.0; MAX_DIM * MAX_DIM];
        self.gmm
            .weighted_posterior_hessian(&p[..k], &u[..k * d], &res, &mut second[..d * d]);
        let full = nalgebra::DMatrix::from_fn(d, d, |i, j| {
            let (a, b) = if i <= j { (i, j) } else { (j, i) };
            h[a * d + b] + 0.5 * (second[i * d + j] + second[j * d + i])
        });
        let model = if full.clone().cholesky().is_some() {
            full
        } else {
            // Indefinite (a saddle or a ridge of the mixture): keep the curvature but make it
            // convex by taking |λ| for every eigenvalue ("saddle-free Newton"), floored at a
            // small fraction of the largest so the QP stays strictly convex.
            let eig = full.symmetric_eigen();
            let top = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let floor = 1e-8 * top.max(1e-12);
            let lam = eig.eigenvalues.map(|v| v.abs().max(floor));
            &eig.eigenvectors
                * nalgebra::DMatrix::from_diagonal(&lam)
                * eig.eigenvectors.transpose()
        };
        for i in 0..d {
            for j in i..d {
                h[i * d + j] = model[(i, j)];
            }
        }
        f
    }

    /// f, gradient Jᵀr and Gauss–Newton matrix JᵀJ + 2 diag(c) (upper triangle) at R, from
    /// the posterior p and centred gradients u there (Jacobian row k = p_k u_k).
    fn gauss_newton(
        &self,
        r: &[f64],
        p: &[f64],
        u: &[f64],
        grad: &mut [f64],
        h: &mut [f64],
    ) -> f64 {
        let (k, d) = (p.len(), r.len());
        let mut row = [0.0; MAX_DIM];
        let mut f = 0.0;
        grad[..d].fill(0.0);
        h[..d * d].fill(0.0);
        for kk in 0..k {
            let res = p[kk] - self.p_human[kk];
            f += 0.5 * res * res;
            for i in 0..d {
                row[i] = p[kk] * u[kk * d + i];
            }
            for i in 0..d {
                grad[i] += row[i] * res;
                for j in i..d {
                    h[i * d + j] += row[i] * row[j];
                }
            }
        }
        for i in (0..d).filter(|i| self.c[*i] != 0.0) {
            let dr = r[i] - self.human[i];
            f += self.c[i] * dr * dr;
            grad[i] += 2.0 * self.c[i] * dr;
            h[i * d + i] += 2.0 * self.c[i];
        }
        f
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// A stationary point of the bounded problem (projected gradient ~ 0, or no progress).
    Converged,
    /// The iteration budget ran out; the best point found is returned.
    MaxIterations,
    /// Every start failed (QP failure or non-finite values): the caller falls back to Mimic.
    Failed,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SolveResult {
    pub x: Vec<f64>,
    pub objective: f64,
    pub iterations: u32,
    pub status: SolveStatus,
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpOptions {
    pub max_iterations: u32,
    /// Initial trust-region radius, in feature scales.
    pub initial_radius: f64,
    /// Stop when the scaled projected gradient is below this.
    pub gradient_tolerance: f64,
    /// Stop when the model predicts less reduction than this (relative to 1 + f).
    pub reduction_tolerance: f64,
    /// Runs from the best-ranked optional candidates, beyond the required starts.
    pub extra_runs: usize,
    /// Iterations every start gets before the race is judged.
    pub scout_iterations: u32,
    /// Distinct points continued to convergence after the race.
    pub finalists: usize,
}

impl Default for SqpOptions {
    fn default() -> Self {
        SqpOptions {
            max_iterations: 100,
            initial_radius: 1.0,
            gradient_tolerance: 1e-9,
            reduction_tolerance: 1e-12,
            extra_runs: 1,
            scout_iterations: 4,
            finalists: 4,
        }
    }
}

fn qp_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(50)
        // Data updates need both off; the problem is tiny and well scaled anyway.
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        // The subproblem only proposes a step that the ratio test then checks: 1e-7 gaps and no
        // iterative refinement are enough (26 → 19 µs per 9-variable QP, measured), and
        // equilibration buys nothing for scale-normalised variables.
        .equilibrate_enable(false)
        .tol_gap_abs(1e-7)
        .tol_gap_rel(1e-6)
        .tol_feas(1e-7)
        .tol_ktratio(1e-5)
        .iterative_refinement_enable(false)
        .build()
        .unwrap_or_default()
}

/// A box QP  min ½ δᵀ H δ + gᵀ δ,  lo ≤ δ ≤ hi  on one persistent Clarabel solver: the
/// sparsity (dense upper triangle of H, A = [I; −I]) never changes, so each iteration only
/// updates the numbers and skips Clarabel's setup and symbolic factorisation.
pub struct BoxQp {
    d: usize,
    solver: DefaultSolver<f64>,
    p_values: Vec<f64>,
    b: Vec<f64>,
}

impl BoxQp {
    pub fn new(d: usize) -> Option<BoxQp> {
        let mut colptr = Vec::with_capacity(d + 1);
        let mut rowval = Vec::with_capacity(d * (d + 1) / 2);
        colptr.push(0);
        for j in 0..d {
            rowval.extend(0..=j);
            colptr.push(rowval.len());
        }
        let nz = rowval.len();
        let p = CscMatrix::new(d, d, colptr, rowval, vec![0.0; nz]);
        let a = CscMatrix::new(
            2 * d,
            d,
            (0..=d).map(|j| 2 * j).collect(),
            (0..d).flat_map(|j| [j, d + j]).collect(),
            (0..d).flat_map(|_| [1.0, -1.0]).collect(),
        );
        let b = vec![1.0; 2 * d];
        let cones = [SupportedConeT::NonnegativeConeT(2 * d)];
        let solver = DefaultSolver::new(&p, &vec![0.0; d], &a, &b, &cones, qp_settings()).ok()?;
        Some(BoxQp {
            d,
            solver,
            p_values: vec![0.0; nz],
            b,
        })
    }

    /// `None` unless Clarabel reports Solved or AlmostSolved.
    pub fn solve(&mut self, h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> Option<Vec<f64>> {
        let d = self.d;
        let mut n = 0;
        for j in 0..d {
            for i in 0..=j {
                // A tiny ridge keeps the QP strictly convex where the model is flat.
                self.p_values[n] = h[i * d + j] + if i == j { 1e-12 } else { 0.0 };
                n += 1;
            }
        }
        for i in 0..d {
            self.b[i] = hi[i];
            self.b[d + i] = -lo[i];
        }
        self.solver.update_P(&self.p_values).ok()?;
        self.solver.update_q(&g.to_vec()).ok()?;
        self.solver.update_b(&self.b).ok()?;
        self.solver.solve();
        match self.solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = &self.solver.solution.x;
                // Interior-point: project the last rounding error back into the box.
                Some(
                    x.iter()
                        .zip(lo.iter().zip(hi))
                        .map(|(v, (l, u))| v.clamp(*l, *u))
                        .collect(),
                )
            }
            _ => None,
        }
    }
}

/// Runs the trust-region method from one start (which must be inside the bounds).
pub fn solve_from(
    obj: &Objective<'_>,
    qp: &mut BoxQp,
    start: &[f64],
    opts: &SqpOptions,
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
    let mut radius = opts.initial_radius;
    let mut lo = vec![0.0; d];
    let mut hi = vec![0.0; d];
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
        for i in 0..d {
            lo[i] = (obj.lower[i] - x[i]).max(-radius * obj.scale[i]);
            hi[i] = (obj.upper[i] - x[i]).min(radius * obj.scale[i]);
        }
        let Some(step) = qp.solve(&h, &grad, &lo, &hi) else {
            return fail(x, it);
        };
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
    }
    SolveResult {
        x,
        objective: f,
        iterations: opts.max_iterations,
        status: SolveStatus::MaxIterations,
    }
}

/// δᵀ H δ with H given by its upper triangle.
fn quad_term(h: &[f64], v: &[f64], d: usize) -> f64 {
    let mut q = 0.0;
    for i in 0..d {
        q += h[i * d + i] * v[i] * v[i];
        for j in i + 1..d {
            q += 2.0 * h[i * d + j] * v[i] * v[j];
        }
    }
    q
}

/// Multi-start: runs the method from each of the first `required` candidates (the caller puts
/// the starts that must always run first), then from the `extra` best of the others ranked by
/// objective (ties: the earlier candidate), and keeps the lowest objective found.
/// Deterministic for the same input.
pub fn solve(
    obj: &Objective<'_>,
    candidates: &[Vec<f64>],
    required: usize,
    opts: &SqpOptions,
) -> SolveResult {
    let d = obj.lower.len();
    let fail = |x: Vec<f64>, it| SolveResult {
        x,
        objective: f64::INFINITY,
        iterations: it,
        status: SolveStatus::Failed,
    };
    let Some(mut qp) = BoxQp::new(d) else {
        return fail(candidates.first().cloned().unwrap_or_default(), 0);
    };
    let required = required.min(candidates.len());
    let mut ranked: Vec<(f64, usize)> = candidates
        .iter()
        .enumerate()
        .skip(required)
        .map(|(i, c)| (obj.value(c), i))
        .filter(|(f, _)| f.is_finite())
        .collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let order = (0..required).chain(ranked.into_iter().take(opts.extra_runs).map(|(_, i)| i));
    // Race: a few iterations from every start, then only the most promising distinct points
    // are continued to convergence. Starts that fall into the same basin are not paid twice.
    let mut iterations = 0;
    let scout = SqpOptions {
        max_iterations: opts.scout_iterations,
        ..*opts
    };
    let mut scouts: Vec<SolveResult> = Vec::new();
    for i in order {
        let r = solve_from(obj, &mut qp, &candidates[i], &scout);
        iterations += r.iterations;
        if r.status != SolveStatus::Failed {
            scouts.push(r);
        }
    }
    scouts.sort_by(|a, b| a.objective.total_cmp(&b.objective));
    let mut best: Option<SolveResult> = None;
    let mut continued: Vec<Vec<f64>> = Vec::new();
    for r in scouts {
        let same_basin = continued.iter().any(|c| {
            c.iter()
                .zip(&r.x)
                .zip(obj.scale)
                .all(|((a, b), s)| (a - b).abs() < 1e-3 * s)
        });
        if same_basin || continued.len() >= opts.finalists {
            continue;
        }
        continued.push(r.x.clone());
        let r = if r.status == SolveStatus::MaxIterations {
            let f = solve_from(obj, &mut qp, &r.x, opts);
            iterations += f.iterations;
            if f.status == SolveStatus::Failed {
                r
            } else {
                f
            }
        } else {
            r
        };
        if best.as_ref().is_none_or(|b| r.objective < b.objective) {
            best = Some(r);
        }
    }
    match best {
        Some(mut b) => {
            b.iterations = iterations;
            b
        }
        None => fail(candidates.first().cloned().unwrap_or_default(), iterations),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_qp_solves_a_known_problem() {
        // min ½ (δ0² + δ1²) − 2 δ0 − 4 δ1, δ in [−1, 1] × [−1, 2]: unconstrained (2, 4) → (1, 2).
        let mut qp = BoxQp::new(2).unwrap();
        let x = qp
            .solve(
                &[1.0, 0.0, 0.0, 1.0],
                &[-2.0, -4.0],
                &[-1.0, -1.0],
                &[1.0, 2.0],
            )
            .unwrap();
        assert!(
            (x[0] - 1.0).abs() < 1e-6 && (x[1] - 2.0).abs() < 1e-6,
            "{x:?}"
        );
        // Reused with other numbers: the persistent solver really updates.
        let x = qp
            .solve(
                &[2.0, 0.0, 0.0, 2.0],
                &[2.0, 0.0],
                &[-5.0, -5.0],
                &[5.0, 5.0],
            )
            .unwrap();
        assert!((x[0] + 1.0).abs() < 1e-6 && x[1].abs() < 1e-6, "{x:?}");
    }
}
