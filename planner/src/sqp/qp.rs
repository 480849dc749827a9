//! The trust-region subproblem: a box QP on one persistent Clarabel solver.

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
        // The model's own minimiser, if it lies in the box, is the QP's solution: most steps
        // near a minimum are, and a 9 × 9 Cholesky solve costs a microsecond where the
        // interior-point method costs tens. Clarabel solves the steps where a bound binds.
        if let Some(z) = interior_minimiser(h, g, lo, hi, d) {
            return Some(z);
        }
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

/// −H⁻¹ g for the symmetric positive definite H given by its upper triangle (row-major d × d,
/// with the QP's ridge), if that point lies within [lo, hi]; `None` if it does not, or if H
/// is not positive definite.
fn interior_minimiser(h: &[f64], g: &[f64], lo: &[f64], hi: &[f64], d: usize) -> Option<Vec<f64>> {
    let mut l = [0.0; MAX_DIM * MAX_DIM];
    for j in 0..d {
        let mut diag = h[j * d + j] + 1e-12;
        for m in 0..j {
            diag -= l[j * d + m] * l[j * d + m];
        }
        if diag.is_nan() || diag <= 0.0 {
            return None;
        }
        let ljj = diag.sqrt();
        l[j * d + j] = ljj;
        for i in j + 1..d {
            // H[i][j] with i > j is the upper triangle's H[j][i].
            let mut v = h[j * d + i];
            for m in 0..j {
                v -= l[i * d + m] * l[j * d + m];
            }
            l[i * d + j] = v / ljj;
        }
    }
    // L y = −g, then Lᵀ z = y.
    let mut y = [0.0; MAX_DIM];
    for i in 0..d {
        let mut v = -g[i];
        for m in 0..i {
            v -= l[i * d + m] * y[m];
        }
        y[i] = v / l[i * d + i];
    }
    let mut z = vec![0.0; d];
    for i in (0..d).rev() {
        let mut v = y[i];
        for m in i + 1..d {
            v -= l[m * d + i] * z[m];
        }
        z[i] = v / l[i * d + i];
    }
    let inside = z
        .iter()
        .zip(lo.iter().zip(hi))
        .all(|(v, (a, b))| v.is_finite() && a <= v && v <= b);
    inside.then_some(z)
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
        let c = qp.solve(&h, &g, &[-5.0; 2], &[0.5; 2]).unwrap();
        assert!(
            (c[1] - 0.5).abs() < 1e-6 && (c[0] - 0.125).abs() < 1e-6,
            "{c:?}"
        );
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
