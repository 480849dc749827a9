//! The trust-region subproblem, a box QP: the model's own minimiser when it is inside, else an
//! exact active set, else Clarabel's interior point on a persistent solver.

use std::cell::RefCell;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::gmm::MAX_DIM;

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
        BoxQp::with_settings(d, qp_settings())
    }

    fn with_settings(d: usize, settings: DefaultSettings<f64>) -> Option<BoxQp> {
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
        let solver = DefaultSolver::new(&p, &vec![0.0; d], &a, &b, &cones, settings).ok()?;
        Some(BoxQp {
            d,
            solver,
            p_values: vec![0.0; nz],
            b,
        })
    }

    /// `None` unless Clarabel reports Solved or AlmostSolved. `newton`: the model's own
    /// minimiser −H⁻¹g where the caller has it already (from the factorisation it built H
    /// from), else it is solved for here.
    pub fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        newton: Option<&[f64]>,
    ) -> Option<Vec<f64>> {
        let d = self.d;
        // The model's own minimiser, if it lies in the box, is the QP's solution: most steps
        // near a minimum are, and a 9 × 9 Cholesky solve costs a microsecond where the
        // interior-point method costs tens. Clarabel solves the steps where a bound binds.
        match newton {
            Some(z) if inside(z, lo, hi) => return Some(z.to_vec()),
            Some(_) => {}
            None => {
                if let Some(z) = interior_minimiser(h, g, lo, hi, d) {
                    return Some(z);
                }
            }
        }
        // Where bounds bind, an exact active-set method on the few variables usually finishes
        // in a handful of small Cholesky solves; Clarabel takes the rest (a cycle, a matrix
        // Cholesky refuses).
        if let Some(z) = active_set(h, g, lo, hi, d) {
            return Some(z);
        }
        self.clarabel(h, g, lo, hi)
    }

    /// The QP by Clarabel's interior-point method.
    fn clarabel(&mut self, h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> Option<Vec<f64>> {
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

thread_local! {
    /// Solvers set up before, for reuse by the next search on this thread: a planner node
    /// plans every frame, and setting up Clarabel's solver (its KKT system, the symbolic
    /// factorisation) cost about 10 µs of a 190 µs Intent Only frame, measured. Each `solve`
    /// sets every number anew.
    static POOL: RefCell<Vec<BoxQp>> = const { RefCell::new(Vec::new()) };
}

/// A [`BoxQp`] taken from this thread's pool (or set up if none of its size is there), given
/// back when dropped.
pub struct PooledQp(Option<BoxQp>);

impl PooledQp {
    pub fn new(d: usize) -> Option<PooledQp> {
        let pooled = POOL
            .try_with(|pool| {
                let mut pool = pool.borrow_mut();
                let i = pool.iter().position(|q| q.d == d)?;
                Some(pool.swap_remove(i))
            })
            .ok()
            .flatten();
        Some(PooledQp(Some(match pooled {
            Some(qp) => qp,
            None => BoxQp::new(d)?,
        })))
    }

    pub fn qp(&mut self) -> &mut BoxQp {
        self.0.as_mut().expect("held until dropped")
    }
}

impl Drop for PooledQp {
    fn drop(&mut self) {
        if let Some(qp) = self.0.take() {
            // A thread being torn down has no pool left: the solver is simply freed.
            let _ = POOL.try_with(|pool| pool.borrow_mut().push(qp));
        }
    }
}

/// Entries of a lower triangle packed by rows (row i starts at i(i+1)/2): a 9 × 9 factor
/// needs 45, half a square MAX_DIM² buffer, on the stack of every call.
pub(super) const PACKED: usize = MAX_DIM * (MAX_DIM + 1) / 2;

fn row_start(i: usize) -> usize {
    i * (i + 1) / 2
}

/// The Cholesky factor L of the symmetric n × n matrix with entries `a(i, j)` (asked for
/// i ≥ j only) into `l`, packed by rows; false if the matrix is not positive definite.
pub(super) fn cholesky(n: usize, a: impl Fn(usize, usize) -> f64, l: &mut [f64; PACKED]) -> bool {
    for j in 0..n {
        let rj = row_start(j);
        let mut diag = a(j, j);
        for v in &l[rj..rj + j] {
            diag -= v * v;
        }
        if diag.is_nan() || diag <= 0.0 {
            return false;
        }
        let ljj = diag.sqrt();
        l[rj + j] = ljj;
        for i in j + 1..n {
            let ri = row_start(i);
            // Row j lies before row i: split there to read one while writing the other.
            let (before, from_i) = l.split_at_mut(ri);
            let mut v = a(i, j);
            for (x, y) in from_i[..j].iter().zip(&before[rj..rj + j]) {
                v -= x * y;
            }
            from_i[j] = v / ljj;
        }
    }
    true
}

/// Solves H_FF z_F = rhs_F on the variables `free` (ascending indices into the row-major upper
/// triangle `h`, with the QP's ridge) by Cholesky; `None` if that block is not positive definite.
pub(super) fn solve_block(
    h: &[f64],
    d: usize,
    free: &[usize],
    rhs: &[f64],
    out: &mut [f64],
) -> Option<()> {
    let n = free.len();
    // `free` ascends, so the smaller position (the column, asked for j ≤ i) is the upper
    // triangle's row.
    let at = |i: usize, j: usize| {
        let (r, c) = (free[j], free[i]);
        h[r * d + c] + if r == c { 1e-12 } else { 0.0 }
    };
    let mut l = [0.0; PACKED];
    if !cholesky(n, at, &mut l) {
        return None;
    }
    cholesky_solve(&l, n, rhs, out);
    Some(())
}

/// Solves L Lᵀ z = rhs for the packed lower factor `l` of order `n` that [`cholesky`] made:
/// forward substitution, then back.
pub(super) fn cholesky_solve(l: &[f64], n: usize, rhs: &[f64], out: &mut [f64]) {
    let mut y = [0.0; MAX_DIM];
    for i in 0..n {
        let ri = row_start(i);
        let mut v = rhs[i];
        for (lm, ym) in l[ri..ri + i].iter().zip(&y[..i]) {
            v -= lm * ym;
        }
        y[i] = v / l[ri + i];
    }
    for i in (0..n).rev() {
        let mut v = y[i];
        for m in i + 1..n {
            v -= l[row_start(m) + i] * out[m];
        }
        out[i] = v / l[row_start(i) + i];
    }
}

/// The box QP by a primal active-set method (Nocedal & Wright, Alg. 16.3, for bounds): from
/// the feasible δ = 0, minimise over the free variables with the others held at their bounds,
/// step until a bound blocks (it joins the set), and release the bound whose multiplier has
/// the wrong sign, until none has. Exact for a positive definite H; `None` if a block is not
/// positive definite, 0 is not in the box, or it has not finished in 4 d rounds.
fn active_set(h: &[f64], g: &[f64], lo: &[f64], hi: &[f64], d: usize) -> Option<Vec<f64>> {
    if (0..d).any(|i| !(lo[i] <= 0.0 && 0.0 <= hi[i])) {
        return None;
    }
    let hij = |i: usize, j: usize| {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        h[a * d + b] + if a == b { 1e-12 } else { 0.0 }
    };
    let mut z = vec![0.0; d];
    // 0: free, −1: held at lo, +1: held at hi.
    let mut held = [0i8; MAX_DIM];
    let mut free = [0usize; MAX_DIM];
    let mut rhs = [0.0; MAX_DIM];
    let mut target = [0.0; MAX_DIM];
    for _ in 0..4 * d {
        let n = (0..d).filter(|&i| held[i] == 0).fold(0, |n, i| {
            free[n] = i;
            n + 1
        });
        // The free variables' minimiser: H_FF z_F = −(g_F + H_FA z_A).
        for a in 0..n {
            let i = free[a];
            rhs[a] = -g[i]
                - (0..d)
                    .filter(|&j| held[j] != 0)
                    .map(|j| hij(i, j) * z[j])
                    .sum::<f64>();
        }
        solve_block(h, d, &free[..n], &rhs[..n], &mut target[..n])?;
        // The longest step toward it that stays in the box; the first bound met blocks.
        let mut alpha = 1.0;
        let mut block = None;
        for a in 0..n {
            let (i, step) = (free[a], target[a] - z[free[a]]);
            let room = if step > 0.0 {
                hi[i] - z[i]
            } else if step < 0.0 {
                lo[i] - z[i]
            } else {
                continue;
            };
            let t = room / step;
            if t < alpha {
                alpha = t.max(0.0);
                block = Some((i, if step > 0.0 { 1 } else { -1 }));
            }
        }
        for a in 0..n {
            let i = free[a];
            z[i] += alpha * (target[a] - z[i]);
        }
        if let Some((i, side)) = block {
            z[i] = if side > 0 { hi[i] } else { lo[i] };
            held[i] = side;
            continue;
        }
        // At the free minimiser: a held bound whose gradient pulls into the box is released
        // (the most negative multiplier first); none: optimal.
        let mut release = None;
        let mut worst = 0.0;
        for i in (0..d).filter(|&i| held[i] != 0) {
            let grad = g[i] + (0..d).map(|j| hij(i, j) * z[j]).sum::<f64>();
            // Held at lo wants grad ≥ 0, at hi grad ≤ 0; the multiplier is that amount.
            let multiplier = f64::from(-held[i]) * grad;
            if multiplier < worst {
                worst = multiplier;
                release = Some(i);
            }
        }
        match release {
            Some(i) => held[i] = 0,
            None => return z.iter().all(|v| v.is_finite()).then_some(z),
        }
    }
    None
}

/// −H⁻¹ g for the symmetric positive definite H given by its upper triangle (row-major d × d,
/// with the QP's ridge), if that point lies within [lo, hi]; `None` if it does not, or if H
/// is not positive definite.
fn interior_minimiser(h: &[f64], g: &[f64], lo: &[f64], hi: &[f64], d: usize) -> Option<Vec<f64>> {
    let (mut all, mut rhs) = ([0usize; MAX_DIM], [0.0; MAX_DIM]);
    for i in 0..d {
        (all[i], rhs[i]) = (i, -g[i]);
    }
    let mut z = vec![0.0; d];
    solve_block(h, d, &all[..d], &rhs[..d], &mut z)?;
    inside(&z, lo, hi).then_some(z)
}

/// Whether every entry of `z` is finite and within [lo, hi].
fn inside(z: &[f64], lo: &[f64], hi: &[f64]) -> bool {
    z.iter()
        .zip(lo.iter().zip(hi))
        .all(|(v, (a, b))| v.is_finite() && a <= v && v <= b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interior_steps_equal_clarabels() {
        // An unconstrained minimiser inside the box: the shortcut and Clarabel agree.
        let h = [4.0, 1.0, 0.0, 3.0];
        let g = [-1.0, -2.0];
        let z = interior_minimiser(&h, &g, &[-5.0; 2], &[5.0; 2], 2).unwrap();
        let want = [1.0 / 11.0, 7.0 / 11.0];
        assert!(
            z.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9),
            "{z:?}"
        );
        assert_eq!(
            interior_minimiser(&h, &g, &[-5.0; 2], &[0.5; 2], 2),
            None,
            "a bound binds"
        );
        assert_eq!(
            interior_minimiser(&[1.0, 2.0, 0.0, 1.0], &g, &[-5.0; 2], &[5.0; 2], 2),
            None,
            "indefinite"
        );
        let mut qp = BoxQp::new(2).unwrap();
        let c = qp.solve(&h, &g, &[-5.0; 2], &[0.5; 2], None).unwrap();
        assert!(
            (c[1] - 0.5).abs() < 1e-6 && (c[0] - 0.125).abs() < 1e-6,
            "{c:?}"
        );
    }

    proptest::proptest! {
        /// The active set and Clarabel agree on random convex box QPs (bounds binding or not).
        #[test]
        fn the_active_set_agrees_with_clarabel(
            seed in proptest::collection::vec(-1.0f64..1.0, 9 * 9 + 9 + 18),
            d in 2usize..=9,
        ) {
            // H = M Mᵀ + 0.1 I, g and the box (around 0) from the seed.
            let m = &seed[..81];
            let mut h = vec![0.0; d * d];
            for i in 0..d {
                for j in i..d {
                    h[i * d + j] = (0..d).map(|k| m[i * 9 + k] * m[j * 9 + k]).sum::<f64>()
                        + if i == j { 0.1 } else { 0.0 };
                }
            }
            let g: Vec<f64> = seed[81..81 + d].iter().map(|v| 3.0 * v).collect();
            let lo: Vec<f64> = seed[90..90 + d].iter().map(|v| -0.05 - v.abs()).collect();
            let hi: Vec<f64> = seed[99..99 + d].iter().map(|v| 0.05 + v.abs()).collect();
            let ours = active_set(&h, &g, &lo, &hi, d).expect("a convex box QP is solved");
            let tight = DefaultSettingsBuilder::default()
                .verbose(false)
                .presolve_enable(false)
                .tol_gap_abs(1e-11)
                .tol_gap_rel(1e-11)
                .tol_feas(1e-11)
                .build()
                .unwrap();
            let mut clarabel = BoxQp::with_settings(d, tight).unwrap();
            let theirs = clarabel.clarabel(&h, &g, &lo, &hi).expect("Clarabel solves it");
            let value = |z: &[f64]| {
                (0..d).map(|i| g[i] * z[i] + 0.5 * h[i * d + i] * z[i] * z[i]
                    + (i + 1..d).map(|j| h[i * d + j] * z[i] * z[j]).sum::<f64>()).sum::<f64>()
            };
            proptest::prop_assert!(ours.iter().zip(lo.iter().zip(&hi)).all(|(v, (l, u))| l <= v && v <= u));
            proptest::prop_assert!(value(&ours) <= value(&theirs) + 1e-7, "{} vs {}", value(&ours), value(&theirs));
            proptest::prop_assert!(ours.iter().zip(&theirs).all(|(a, b)| (a - b).abs() < 1e-4), "{ours:?} vs {theirs:?}");
        }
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
                None,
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
                None,
            )
            .unwrap();
        assert!((x[0] + 1.0).abs() < 1e-6 && x[1].abs() < 1e-6, "{x:?}");
    }
}
