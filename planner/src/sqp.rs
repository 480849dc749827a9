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
        let mut p = [0.0; MAX_COMPONENTS];
        let p = &mut p[..self.gmm.len()];
        self.gmm.posterior_into(r, p);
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
        let mut res = [0.0; MAX_COMPONENTS];
        for kk in 0..k {
            res[kk] = p[kk] - self.p_human[kk];
        }
        let mut second = [0.0; MAX_DIM * MAX_DIM];
        self.gmm
            .weighted_posterior_hessian(&p[..k], &u[..k * d], &res[..k], &mut second[..d * d]);
        let mut full = [0.0; MAX_DIM * MAX_DIM];
        for i in 0..d {
            for j in 0..d {
                let (a, b) = if i <= j { (i, j) } else { (j, i) };
                full[i * d + j] = h[a * d + b] + 0.5 * (second[i * d + j] + second[j * d + i]);
            }
        }
        if positive_definite(&full[..d * d], d) {
            for i in 0..d {
                for j in i..d {
                    h[i * d + j] = full[i * d + j];
                }
            }
            return f;
        }
        // Indefinite (a saddle or a ridge of the mixture): keep the curvature but make it
        // convex by taking |λ| for every eigenvalue ("saddle-free Newton"), floored at a small
        // fraction of the largest so the QP stays strictly convex.
        let eig = nalgebra::DMatrix::from_row_slice(d, d, &full[..d * d]).symmetric_eigen();
        let top = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let floor = 1e-8 * top.max(1e-12);
        let lam = eig.eigenvalues.map(|v| v.abs().max(floor));
        let model = &eig.eigenvectors
            * nalgebra::DMatrix::from_diagonal(&lam)
            * eig.eigenvectors.transpose();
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
    /// Left early: the run was heading into the basin of a better minimum already found.
    Abandoned,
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
    /// Iterations per run in one frame of [`solve_tracked`]: a run that is not done carries
    /// on from where it stopped in the next frame (it is one of the remembered points), so a
    /// frame's cost stays bounded where a valley needs many iterations.
    pub frame_iterations: u32,
    /// Initial trust-region radius, in feature scales.
    pub initial_radius: f64,
    /// Stop when the scaled projected gradient is below this.
    pub gradient_tolerance: f64,
    /// Stop when the model predicts less reduction than this (relative to 1 + f).
    pub reduction_tolerance: f64,
    /// Points sampled, after the given starts, in the region where any better minimum must lie.
    pub samples: usize,
    /// Runs from the lowest of those samples.
    pub sample_runs: usize,
    /// A run is abandoned once it is above a minimum already found and this close to it (in
    /// feature scales, every coordinate): it is descending into that minimum's basin.
    pub basin_radius: f64,
    /// Samples closer than this (in feature scales) to a minimum or a chosen sample are not run.
    pub sample_separation: f64,
}

impl Default for SqpOptions {
    fn default() -> Self {
        SqpOptions {
            max_iterations: 100,
            frame_iterations: 10,
            initial_radius: 1.0,
            gradient_tolerance: 1e-9,
            reduction_tolerance: 1e-12,
            samples: 256,
            sample_runs: 2,
            basin_radius: 0.4,
            sample_separation: 0.5,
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

/// Whether the symmetric row-major d × d matrix `a` has a Cholesky factorisation (in place on a
/// copy: the test runs every iteration and must not allocate).
fn positive_definite(a: &[f64], d: usize) -> bool {
    let mut l = [0.0; MAX_DIM * MAX_DIM];
    for j in 0..d {
        let mut diag = a[j * d + j];
        for m in 0..j {
            diag -= l[j * d + m] * l[j * d + m];
        }
        if diag.is_nan() || diag <= 0.0 {
            return false;
        }
        let ljj = diag.sqrt();
        l[j * d + j] = ljj;
        for i in j + 1..d {
            let mut v = a[i * d + j];
            for m in 0..j {
                v -= l[i * d + m] * l[j * d + m];
            }
            l[i * d + j] = v / ljj;
        }
    }
    true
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

/// Every coordinate of `a` within `radius` feature scales of `b`.
fn near(a: &[f64], b: &[f64], scale: &[f64], radius: f64) -> bool {
    a.iter()
        .zip(b)
        .zip(scale)
        .all(|((x, y), s)| (x - y).abs() < radius * s)
}

/// The `i`-th element (from 1) of the van der Corput sequence in base `b`: the radical inverse.
fn radical_inverse(mut i: u64, b: u64) -> f64 {
    let (mut inv, mut f) = (0.0, 1.0 / b as f64);
    while i > 0 {
        inv += f * (i % b) as f64;
        i /= b;
        f /= b as f64;
    }
    inv
}

const PRIMES: [u64; MAX_DIM] = [
    2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89, 97,
    101, 103, 107, 109, 113, 127, 131,
];

/// Halton points kept in a table: the integer divisions of the radical inverse would otherwise
/// cost about as much as evaluating the objective at the point.
const HALTON_TABLE: usize = 1024;

/// Coordinate `i` of the `j`-th Halton point (from 1).
fn halton(j: usize, i: usize) -> f64 {
    static TABLE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    if j > HALTON_TABLE {
        return radical_inverse(j as u64, PRIMES[i]);
    }
    let t = TABLE.get_or_init(|| {
        (1..=HALTON_TABLE as u64)
            .flat_map(|j| PRIMES.iter().map(move |b| radical_inverse(j, *b)))
            .collect()
    });
    t[(j - 1) * MAX_DIM + i]
}

/// `n` deterministic points (a Halton sequence) in the region where every point better than
/// `f_best` lies: f ≥ mimic term, so such a point has Σ c_i (R_i − H_i)² ≤ f_best, an ellipsoid
/// around the human features, intersected with the bounds. Coordinates with c_i = 0 (Intent
/// Only) are unconstrained by it and span their bounds. The cube of the Halton point is mapped
/// radially onto the unit ball, so the samples cover the ellipsoid's interior, not its corners.
fn region_samples(obj: &Objective<'_>, f_best: f64, n: usize) -> Vec<Vec<f64>> {
    let d = obj.lower.len();
    let mut out = Vec::with_capacity(n);
    let mut y = vec![0.0; d];
    for j in 1..=n {
        for i in 0..d {
            y[i] = halton(j, i);
        }
        let (mut inf, mut two) = (0.0f64, 0.0f64);
        for i in (0..d).filter(|i| obj.c[*i] > 0.0) {
            let v = 2.0 * y[i] - 1.0;
            inf = inf.max(v.abs());
            two += v * v;
        }
        let stretch = if two > 0.0 { inf / two.sqrt() } else { 0.0 };
        let x: Vec<f64> = (0..d)
            .map(|i| {
                let v = if obj.c[i] > 0.0 {
                    obj.human[i] + (2.0 * y[i] - 1.0) * stretch * (f_best / obj.c[i]).sqrt()
                } else {
                    obj.lower[i] + y[i] * (obj.upper[i] - obj.lower[i])
                };
                v.clamp(obj.lower[i], obj.upper[i])
            })
            .collect();
        out.push(x);
    }
    out
}

/// What the multistart carries from one camera frame to the next (see [`solve_tracked`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Memory {
    /// The distinct local minima of the last frame, lowest objective first.
    minima: Vec<Vec<f64>>,
    /// Which exploration start the next frame runs.
    probe: usize,
}

impl Memory {
    /// The last frame's local minima, lowest objective first.
    pub fn minima(&self) -> &[Vec<f64>] {
        &self.minima
    }
}

/// Local minima kept in [`Memory`] from frame to frame.
const REMEMBERED: usize = 4;

/// A multistart in progress: the minima found so far, against which later runs are judged.
struct Search<'a, 'b> {
    obj: &'a Objective<'b>,
    opts: &'a SqpOptions,
    qp: BoxQp,
    minima: Vec<SolveResult>,
    iterations: u32,
}

impl<'a, 'b> Search<'a, 'b> {
    fn new(obj: &'a Objective<'b>, opts: &'a SqpOptions) -> Option<Self> {
        Some(Search {
            obj,
            opts,
            qp: BoxQp::new(obj.lower.len())?,
            minima: Vec::new(),
            iterations: 0,
        })
    }

    /// Runs the method from `start` unless it is already above a known minimum and within
    /// `basin_radius` of it. The run is abandoned as soon as that holds for an iterate: it is
    /// descending into that minimum's basin, which has been paid for already.
    fn run(&mut self, start: &[f64]) {
        let (obj, opts) = (self.obj, self.opts);
        let f0 = obj.value(start);
        if self
            .minima
            .iter()
            .any(|m| f0 >= m.objective && near(start, &m.x, obj.scale, opts.basin_radius))
        {
            return;
        }
        let known = &self.minima;
        let mut abandon = |x: &[f64], f: f64| {
            known
                .iter()
                .any(|m| f > m.objective && near(x, &m.x, obj.scale, opts.basin_radius))
        };
        let r = solve_from(obj, &mut self.qp, start, opts, &mut abandon);
        self.iterations += r.iterations;
        if matches!(
            r.status,
            SolveStatus::Converged | SolveStatus::MaxIterations
        ) {
            self.minima.push(r);
        }
    }

    /// The lowest of `samples` points in the region where any minimum better than the best so
    /// far must lie, at most `count` of them, none within `sample_separation` of a known
    /// minimum or of each other, lowest first.
    fn samples(&self, count: usize) -> Vec<Vec<f64>> {
        let (obj, opts) = (self.obj, self.opts);
        let Some(f_best) = self
            .minima
            .iter()
            .map(|m| m.objective)
            .min_by(f64::total_cmp)
        else {
            return Vec::new();
        };
        let mut ranked: Vec<(f64, Vec<f64>)> = region_samples(obj, f_best, opts.samples)
            .into_iter()
            .map(|x| (obj.value(&x), x))
            .filter(|(f, _)| f.is_finite())
            .collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut chosen: Vec<Vec<f64>> = Vec::new();
        for (_, x) in ranked {
            if chosen.len() >= count {
                break;
            }
            let taken = self
                .minima
                .iter()
                .map(|m| &m.x)
                .chain(&chosen)
                .any(|m| near(&x, m, obj.scale, opts.sample_separation));
            if !taken {
                chosen.push(x);
            }
        }
        chosen
    }

    /// The lowest minimum (its `iterations` the whole search's), and the distinct minima,
    /// lowest first: of several within `basin_radius` of each other only the lowest is kept.
    fn finish(self, fallback: &[f64]) -> (SolveResult, Vec<Vec<f64>>) {
        let mut minima = self.minima;
        minima.sort_by(|a, b| a.objective.total_cmp(&b.objective));
        let mut distinct: Vec<Vec<f64>> = Vec::new();
        for m in &minima {
            if !distinct
                .iter()
                .any(|d| near(&m.x, d, self.obj.scale, self.opts.basin_radius))
            {
                distinct.push(m.x.clone());
            }
        }
        let best = match minima.into_iter().next() {
            Some(mut b) => {
                b.iterations = self.iterations;
                b
            }
            None => SolveResult {
                x: fallback.to_vec(),
                objective: f64::INFINITY,
                iterations: self.iterations,
                status: SolveStatus::Failed,
            },
        };
        (best, distinct)
    }
}

fn failed(starts: &[Vec<f64>]) -> SolveResult {
    SolveResult {
        x: starts.first().cloned().unwrap_or_default(),
        objective: f64::INFINITY,
        iterations: 0,
        status: SolveStatus::Failed,
    }
}

/// Multi-start for one problem on its own: runs the method from every start in turn, then
/// from the lowest of `samples` points in the region where any better minimum must lie, and
/// keeps the lowest objective. A run is abandoned as soon as it is above a minimum already
/// found and within `basin_radius` of it, so starts that share a basin are paid for once.
/// Deterministic for the same input.
pub fn solve(obj: &Objective<'_>, starts: &[Vec<f64>], opts: &SqpOptions) -> SolveResult {
    let Some(mut search) = Search::new(obj, opts) else {
        return failed(starts);
    };
    for s in starts {
        search.run(s);
    }
    for x in search.samples(opts.sample_runs) {
        search.run(&x);
    }
    search.finish(starts.first().map_or(&[][..], |s| &s[..])).0
}

/// Multi-start spread over a stream of camera frames, for the planner node: each frame runs
/// the first start (the clipped human input), then the previous frame's local minima (the
/// previous solution among them), then one exploration start in rotation — each later start
/// in turn, then each of the `sample_runs` best samples. A basin that [`solve`] finds in one
/// frame is found within `starts.len() − 1 + sample_runs` frames here and then tracked while
/// the hand moves, at a fraction of the cost per frame. Deterministic for the same input and
/// memory.
pub fn solve_tracked(
    obj: &Objective<'_>,
    starts: &[Vec<f64>],
    memory: &mut Memory,
    opts: &SqpOptions,
) -> SolveResult {
    let frame = SqpOptions {
        max_iterations: opts.frame_iterations.min(opts.max_iterations),
        ..*opts
    };
    let opts = &frame;
    let Some(mut search) = Search::new(obj, opts) else {
        return failed(starts);
    };
    let Some((first, others)) = starts.split_first() else {
        return failed(starts);
    };
    search.run(first);
    for m in &memory.minima {
        search.run(m);
    }
    let probes = others.len() + opts.sample_runs;
    if probes > 0 {
        let p = memory.probe % probes;
        if let Some(s) = others.get(p) {
            search.run(s);
        } else if let Some(x) = search.samples(p - others.len() + 1).pop() {
            search.run(&x);
        }
    }
    let (best, mut distinct) = search.finish(first);
    distinct.truncate(REMEMBERED);
    memory.minima = distinct;
    memory.probe = memory.probe.wrapping_add(1);
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halton_points_are_the_radical_inverses() {
        let base2: Vec<f64> = (1..=4).map(|j| halton(j, 0)).collect();
        assert_eq!(base2, [0.5, 0.25, 0.75, 0.125]);
        let base3: Vec<f64> = (1..=4).map(|j| halton(j, 1)).collect();
        let want = [1.0 / 3.0, 2.0 / 3.0, 1.0 / 9.0, 4.0 / 9.0];
        assert!(base3.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-15));
        // Past the table, the same sequence computed directly.
        assert_eq!(
            halton(HALTON_TABLE + 1, 4),
            radical_inverse(HALTON_TABLE as u64 + 1, 11)
        );
    }

    #[test]
    fn a_non_finite_objective_fails_every_start_and_says_so() {
        let comp = crate::gmm::Component {
            mean: vec![0.0; 2],
            cov: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            prior: 1.0,
        };
        let gmm = Gmm::new(vec![comp]).unwrap();
        let obj = Objective {
            gmm: &gmm,
            p_human: &[1.0],
            human: &[f64::NAN, 0.0],
            c: &[1.0, 1.0],
            lower: &[-1.0; 2],
            upper: &[1.0; 2],
            scale: &[1.0; 2],
        };
        let starts = vec![vec![0.5, 0.5], vec![-0.5, 0.0]];
        for r in [
            solve(&obj, &starts, &SqpOptions::default()),
            solve_tracked(
                &obj,
                &starts,
                &mut Memory::default(),
                &SqpOptions::default(),
            ),
        ] {
            assert_eq!(r.status, SolveStatus::Failed);
            assert_eq!(
                r.x, starts[0],
                "the caller gets a point it can fall back from"
            );
            assert!(r.objective.is_infinite());
        }
    }

    #[test]
    fn positive_definite_tells_apart_convex_and_saddle_matrices() {
        assert!(positive_definite(&[2.0, 1.0, 1.0, 2.0], 2));
        assert!(!positive_definite(&[1.0, 2.0, 2.0, 1.0], 2));
        assert!(!positive_definite(&[1.0, 0.0, 0.0, 0.0], 2));
        assert!(!positive_definite(&[f64::NAN, 0.0, 0.0, 1.0], 2));
    }

    #[test]
    fn region_samples_lie_where_a_better_minimum_can_be() {
        // One component; c > 0 on the first two features, 0 on the third.
        let comp = crate::gmm::Component {
            mean: vec![0.0; 3],
            cov: vec![
                vec![1.0, 0.0, 0.0],
                vec![0.0, 1.0, 0.0],
                vec![0.0, 0.0, 1.0],
            ],
            prior: 1.0,
        };
        let gmm = Gmm::new(vec![comp]).unwrap();
        let (c, human) = ([4.0, 1.0, 0.0], [0.1, -0.2, 0.0]);
        let (lower, upper) = ([-1.0; 3], [1.0, 1.0, 0.5]);
        let obj = Objective {
            gmm: &gmm,
            p_human: &[1.0],
            human: &human,
            c: &c,
            lower: &lower,
            upper: &upper,
            scale: &[1.0; 3],
        };
        let f_best = 0.5;
        let pts = region_samples(&obj, f_best, 300);
        assert_eq!(pts.len(), 300);
        let (mut lo3, mut hi3) = (f64::INFINITY, f64::NEG_INFINITY);
        for x in &pts {
            assert!(
                (0..3).all(|i| x[i] >= lower[i] && x[i] <= upper[i]),
                "{x:?}"
            );
            let mimic: f64 = (0..2).map(|i| c[i] * (x[i] - human[i]).powi(2)).sum();
            assert!(
                mimic <= f_best * (1.0 + 1e-12),
                "{x:?} outside the ellipsoid"
            );
            (lo3, hi3) = (lo3.min(x[2]), hi3.max(x[2]));
        }
        // The feature without a mimic term spans its bounds.
        assert!(lo3 < -0.9 && hi3 > 0.4, "{lo3} {hi3}");
    }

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
