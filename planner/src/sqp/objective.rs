//! The objective of eq. 4 and eq. 7 as the solver sees it: value, gradient and a convex model.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use super::eigen::symmetric_eigen;
use super::qp::{cholesky, cholesky_solve, PACKED};
use crate::gmm::{Gmm, Line, MAX_COMPONENTS, MAX_DIM};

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
    /// Eq. 7: every feature has a mimic term, so C = diag(c) is a metric (the leads' and the
    /// next edge's rays are measured in it). Eq. 4 has none.
    pub fn mimic_metric(&self) -> bool {
        self.c.iter().all(|c| *c > 0.0)
    }

    /// Eq. 4: no mimic term, f depends on R only through P^R.
    pub fn posterior_only(&self) -> bool {
        self.c.iter().all(|c| *c == 0.0)
    }

    /// f at x0 + t·dir, from `line`, the line of a pencil from x0 along `dir`
    /// ([`Gmm::lines_from`]): K products for the posterior instead of an evaluation. `p` is
    /// scratch of K. Eq. 7 (every c_i > 0), as the leads and the next edge walk it.
    pub(super) fn value_along(
        &self,
        line: &Line,
        (x0, dir, t): (&[f64], &[f64], f64),
        p: &mut [f64],
    ) -> f64 {
        line.posterior_into(t, p);
        let intent: f64 = p
            .iter()
            .zip(self.p_human)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let mimic: f64 = (0..x0.len())
            .map(|i| self.c[i] * (x0[i] + t * dir[i] - self.human[i]).powi(2))
            .sum();
        0.5 * intent + mimic
    }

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

    /// f, gradient and a positive definite model Hessian at R: [`Objective::value_at`], then
    /// [`Objective::model_at`].
    pub(super) fn model(
        &self,
        r: &[f64],
        grad: &mut [f64],
        h: &mut [f64],
        at: &mut Point,
        negative_curvature: f64,
    ) -> f64 {
        let f = self.value_at(r, at);
        self.model_at(r, at, grad, h, negative_curvature);
        f
    }

    /// f at R, with the posterior and its centred gradients there left in `at` (for
    /// [`Objective::model_at`] and [`Objective::curvature`]): one evaluation of the mixture
    /// serves f, the gradient, JᵀJ and the second-order term. A run asks for the rest of the
    /// model only once it knows it goes on from R (see `solve_from`).
    pub(super) fn value_at(&self, r: &[f64], at: &mut Point) -> f64 {
        let (k, d) = (self.gmm.len(), r.len());
        self.gmm
            .posterior_and_centred_gradients(r, &mut at.p[..k], &mut at.u[..k * d]);
        self.residual_value(r, &at.p[..k])
    }

    /// The gradient and a positive definite model Hessian (row-major d × d, upper triangle
    /// used) at R, the point of `at` ([`Objective::value_at`]): the exact Hessian
    /// JᵀJ + Σ_k r_k ∇²P_k + 2 diag(c) where it is positive definite (Newton steps converge
    /// quadratically near a minimum), else the same matrix with every negative eigenvalue
    /// replaced by the share `negative_curvature` of its magnitude ([`convex_model`],
    /// `SqpOptions::negative_curvature`).
    pub(super) fn model_at(
        &self,
        r: &[f64],
        at: &mut Point,
        grad: &mut [f64],
        h: &mut [f64],
        negative_curvature: f64,
    ) {
        let (k, d) = (self.gmm.len(), r.len());
        let Point {
            p,
            u,
            full,
            values,
            vectors,
            cholesky: l,
            factor,
        } = at;
        let mut res = [0.0; MAX_COMPONENTS];
        for kk in 0..k {
            res[kk] = p[kk] - self.p_human[kk];
        }
        // ∇f = Jᵀr + 2 c (R − H), Jacobian row k = p_k u_k; terms with c_i = 0 are absent.
        for i in 0..d {
            grad[i] = (0..k).map(|kk| p[kk] * u[kk * d + i] * res[kk]).sum();
            if self.c[i] != 0.0 {
                grad[i] += 2.0 * self.c[i] * (r[i] - self.human[i]);
            }
        }
        self.gmm
            .residual_hessian(&p[..k], &u[..k * d], &res[..k], &mut full[..d * d]);
        for i in (0..d).filter(|i| self.c[*i] != 0.0) {
            full[i * d + i] += 2.0 * self.c[i];
        }
        let full = &full[..d * d];
        if cholesky(d, |i, j| full[i * d + j], l) {
            for i in 0..d {
                for j in i..d {
                    h[i * d + j] = full[i * d + j];
                }
            }
            *factor = Factor::Cholesky;
            return;
        }
        // Indefinite (a saddle or a ridge of the mixture): keep the curvature but make it
        // convex eigenvalue by eigenvalue (see `convex_model`). Where the eigensolver refuses
        // (only a non-finite matrix makes it), `h` is the Gauss–Newton matrix, convex too.
        if symmetric_eigen(full, d, values, vectors) {
            convex_model(&mut values[..d], vectors, d, h, negative_curvature);
            *factor = Factor::Eigen;
        } else {
            self.gauss_newton(&p[..k], &u[..k * d], h, d);
            *factor = Factor::None;
        }
    }

    /// The model's own minimiser −B⁻¹∇f (unscaled) into `step`, from the factorisation
    /// [`Objective::model_at`] left in `at` (B's Cholesky factor or its eigendecomposition):
    /// the trust-region subproblem's answer whenever it lies inside the region, and then no
    /// second factorisation is paid for. False where the model has neither (the Gauss–Newton
    /// fallback) or the step is not finite.
    pub(super) fn newton_step(&self, at: &Point, grad: &[f64], step: &mut [f64]) -> bool {
        let d = grad.len();
        match at.factor {
            Factor::None => return false,
            Factor::Cholesky => {
                let mut rhs = [0.0; MAX_DIM];
                for (r, g) in rhs.iter_mut().zip(grad) {
                    *r = -g;
                }
                cholesky_solve(&at.cholesky, d, &rhs[..d], step);
            }
            Factor::Eigen => {
                step[..d].fill(0.0);
                for (v, lam) in at.vectors[..d].iter().zip(&at.values[..d]) {
                    let w = -(0..d).map(|i| v[i] * grad[i]).sum::<f64>() / lam;
                    for i in 0..d {
                        step[i] += w * v[i];
                    }
                }
            }
        }
        step[..d].iter().all(|v| v.is_finite())
    }

    /// f at R from the posterior p there: half the squared residuals, then the mimic terms.
    fn residual_value(&self, r: &[f64], p: &[f64]) -> f64 {
        let mut f = 0.0;
        for (pk, hk) in p.iter().zip(self.p_human) {
            let res = pk - hk;
            f += 0.5 * res * res;
        }
        for i in (0..r.len()).filter(|i| self.c[*i] != 0.0) {
            let dr = r[i] - self.human[i];
            f += self.c[i] * dr * dr;
        }
        f
    }

    /// The Gauss–Newton matrix JᵀJ + 2 diag(c) (upper triangle), from the posterior p and
    /// centred gradients u (Jacobian row k = p_k u_k).
    fn gauss_newton(&self, p: &[f64], u: &[f64], h: &mut [f64], d: usize) {
        let k = p.len();
        let mut row = [0.0; MAX_DIM];
        h[..d * d].fill(0.0);
        for kk in 0..k {
            for i in 0..d {
                row[i] = p[kk] * u[kk * d + i];
            }
            for i in 0..d {
                let ri = row[i];
                for (hij, rj) in h[i * d + i..(i + 1) * d].iter_mut().zip(&row[i..d]) {
                    *hij += ri * rj;
                }
            }
        }
        for i in (0..d).filter(|i| self.c[*i] != 0.0) {
            h[i * d + i] += 2.0 * self.c[i];
        }
    }
}

/// The posterior and its centred gradients at the point [`Objective::model`] was last
/// evaluated at (the caller's scratch: nothing is allocated per iteration).
pub(super) struct Point {
    p: [f64; MAX_COMPONENTS],
    u: [f64; MAX_COMPONENTS * MAX_DIM],
    /// Scratch of the model's Hessian (zeroed once a run, not once an iteration): the exact
    /// one, and the factorisation the model was made from (see [`Objective::newton_step`]):
    /// its Cholesky factor, or its eigenvectors and the model's (lifted) eigenvalues.
    full: [f64; MAX_DIM * MAX_DIM],
    values: [f64; MAX_DIM],
    vectors: [[f64; MAX_DIM]; MAX_DIM],
    cholesky: [f64; PACKED],
    factor: Factor,
}

/// Which factorisation of the model a [`Point`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Factor {
    None,
    Cholesky,
    Eigen,
}

impl Point {
    /// P^R there (K components).
    pub(super) fn posterior(&self, k: usize) -> &[f64] {
        &self.p[..k]
    }

    pub(super) fn new() -> Self {
        Point {
            p: [0.0; MAX_COMPONENTS],
            u: [0.0; MAX_COMPONENTS * MAX_DIM],
            full: [0.0; MAX_DIM * MAX_DIM],
            values: [0.0; MAX_DIM],
            vectors: [[0.0; MAX_DIM]; MAX_DIM],
            cholesky: [0.0; PACKED],
            factor: Factor::None,
        }
    }
}

impl Objective<'_> {
    /// Jᵀ r_vv at x, the point of `at`: the residuals' second directional derivative along
    /// the step `v`, mapped through the Jacobian (the right-hand side of the geodesic
    /// acceleration). r_vv of the posterior by a one-sided difference against the exact
    /// first derivative, r_vv ≈ (2/t²) (P(x + t v) − P(x) − t J v), t = 0.1, as Transtrum and
    /// Sethna take it; the mimic residuals are linear, their r_vv is 0.
    pub(super) fn curvature(&self, at: &Point, x: &[f64], v: &[f64], out: &mut [f64]) {
        const T: f64 = 0.1;
        let (k, d) = (self.gmm.len(), x.len());
        let mut xt = [0.0; MAX_DIM];
        for i in 0..d {
            xt[i] = x[i] + T * v[i];
        }
        let mut pt = [0.0; MAX_COMPONENTS];
        self.gmm.posterior_into(&xt[..d], &mut pt[..k]);
        out[..d].fill(0.0);
        for kk in 0..k {
            let row = &at.u[kk * d..(kk + 1) * d];
            let jv = at.p[kk] * (0..d).map(|i| row[i] * v[i]).sum::<f64>();
            let rvv = 2.0 * (pt[kk] - at.p[kk] - T * jv) / (T * T);
            for i in 0..d {
                out[i] += at.p[kk] * row[i] * rvv;
            }
        }
    }
}

/// The upper triangle of V Λ' Vᵀ into `h`, where Λ' keeps the positive eigenvalues and turns
/// each negative one into the share `negative` of its magnitude (all floored at 1e-8 of the
/// largest, so the QP stays strictly convex), from the eigenvalues `lambda` (replaced by Λ')
/// and the eigenvectors `v[k]`.
fn convex_model(
    lambda: &mut [f64],
    v: &[[f64; MAX_DIM]; MAX_DIM],
    d: usize,
    h: &mut [f64],
    negative: f64,
) {
    let top = lambda.iter().fold(0.0f64, |m, l| m.max(l.abs()));
    let floor = 1e-8 * top.max(1e-12);
    for l in lambda.iter_mut() {
        let curvature = if *l < 0.0 { negative * -*l } else { *l };
        *l = curvature.max(floor);
    }
    for i in 0..d {
        h[i * d + i..(i + 1) * d].fill(0.0);
    }
    // Eigenvector by eigenvector: each adds λ'_k v_k v_kᵀ along contiguous rows.
    for (vk, lam) in v[..d].iter().zip(lambda.iter()) {
        for i in 0..d {
            let a = vk[i] * lam;
            for (hij, vj) in h[i * d + i..(i + 1) * d].iter_mut().zip(&vk[i..d]) {
                *hij += a * vj;
            }
        }
    }
}

/// δᵀ H δ with H given by its upper triangle.
pub(super) fn quad_term(h: &[f64], v: &[f64], d: usize) -> f64 {
    let mut q = 0.0;
    for i in 0..d {
        q += h[i * d + i] * v[i] * v[i];
        for j in i + 1..d {
            q += 2.0 * h[i * d + j] * v[i] * v[j];
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The model is the exact Hessian where its Cholesky factorisation exists.
    #[test]
    fn cholesky_tells_apart_convex_and_saddle_matrices() {
        let positive_definite = |a: [f64; 4]| cholesky(2, |i, j| a[i * 2 + j], &mut [0.0; PACKED]);
        assert!(positive_definite([2.0, 1.0, 1.0, 2.0]));
        assert!(!positive_definite([1.0, 2.0, 2.0, 1.0]));
        assert!(!positive_definite([1.0, 0.0, 0.0, 0.0]));
        assert!(!positive_definite([f64::NAN, 0.0, 0.0, 1.0]));
    }

    /// A saddle's model keeps its positive curvature and the given share of its negative
    /// one's magnitude.
    #[test]
    fn the_convex_model_keeps_a_share_of_negative_curvature() {
        let mut axes = [[0.0; MAX_DIM]; MAX_DIM];
        (axes[0][0], axes[1][1]) = (1.0, 1.0);
        // Eigenvalues 2 and −4 on the axes.
        for (share, want) in [(0.1, 0.4), (1.0, 4.0)] {
            let (mut h, mut lambda) = ([0.0; 4], [2.0, -4.0]);
            convex_model(&mut lambda, &axes, 2, &mut h, share);
            assert_eq!([h[0], h[1], h[3]], [2.0, 0.0, want]);
            assert_eq!(
                lambda,
                [2.0, want],
                "the model's eigenvalues are left for its steps"
            );
        }
    }

    fn three_full_components() -> Gmm {
        let comp = |mean: [f64; 2], cov: [[f64; 2]; 2], prior: f64| crate::gmm::Component {
            mean: mean.to_vec(),
            cov: cov.iter().map(|r| r.to_vec()).collect(),
            prior,
        };
        Gmm::new(vec![
            comp([0.0, 0.0], [[0.3, 0.1], [0.1, 0.2]], 0.5),
            comp([1.0, 0.5], [[0.2, -0.05], [-0.05, 0.4]], 0.3),
            comp([-0.5, 1.0], [[0.5, 0.0], [0.0, 0.1]], 0.2),
        ])
        .unwrap()
    }

    /// A run takes f and P^R at an accepted point from `value_at` and the rest of the model
    /// only if it goes on: they must be the whole model's to the bit, or where the run stops
    /// would depend on which was asked for.
    #[test]
    fn value_at_is_the_model_s_value_and_posterior() {
        let gmm = three_full_components();
        for c in [[0.0, 0.0], [0.3, 0.05]] {
            let obj = Objective {
                gmm: &gmm,
                p_human: &[0.2, 0.5, 0.3],
                human: &[0.1, -0.2],
                c: &c,
                lower: &[-5.0; 2],
                upper: &[5.0; 2],
                scale: &[1.0; 2],
            };
            for x in [[0.3, 0.2], [0.5, 0.6], [-2.0, 3.0]] {
                let (mut g, mut h, mut at) = ([0.0; 2], [0.0; 4], Point::new());
                let f = obj.model(&x, &mut g, &mut h, &mut at, 0.1);
                let mut alone = Point::new();
                assert_eq!(obj.value_at(&x, &mut alone).to_bits(), f.to_bits());
                assert_eq!(alone.posterior(3), at.posterior(3));
                assert!(
                    (f - obj.value(&x)).abs() <= 1e-15,
                    "{f} vs {}",
                    obj.value(&x)
                );
            }
        }
    }

    /// Eq. 4 on the three components, wanting them at 0.2, 0.5 and 0.3.
    fn eq4(gmm: &Gmm) -> Objective<'_> {
        Objective {
            gmm,
            p_human: &[0.2, 0.5, 0.3],
            human: &[0.0, 0.0],
            c: &[0.0, 0.0],
            lower: &[-5.0; 2],
            upper: &[5.0; 2],
            scale: &[1.0; 2],
        }
    }

    /// The model's minimiser from the factorisation it was built from solves B δ = −∇f, both
    /// where B is the exact Hessian (its Cholesky factor) and where it is the convex model of
    /// an indefinite one (its eigendecomposition).
    #[test]
    fn the_newton_step_solves_the_model() {
        let gmm = three_full_components();
        let obj = eq4(&gmm);
        let mut seen = [false; 2];
        for i in -8..=8 {
            for j in -8..=8 {
                let x = [0.25 * f64::from(i), 0.25 * f64::from(j)];
                let (mut g, mut h, mut at) = ([0.0; 2], [0.0; 4], Point::new());
                obj.model(&x, &mut g, &mut h, &mut at, 0.1);
                let mut step = [0.0; 2];
                assert!(obj.newton_step(&at, &g, &mut step), "{x:?}");
                seen[usize::from(at.factor == Factor::Eigen)] = true;
                let bd = [
                    h[0] * step[0] + h[1] * step[1],
                    h[1] * step[0] + h[3] * step[1],
                ];
                for k in 0..2 {
                    assert!(
                        (bd[k] + g[k]).abs() <= 1e-9 * (g[0].abs() + g[1].abs()) + 1e-300,
                        "{x:?} {:?}: B δ = {bd:?}, ∇f = {g:?}",
                        at.factor
                    );
                }
            }
        }
        assert_eq!(seen, [true, true], "both factorisations met on the grid");
    }

    /// The acceleration's right-hand side Jᵀ r_vv against the exact second directional
    /// derivatives vᵀ ∇²P_k v (from the posterior's Hessian), on a mixture with full
    /// covariances, at two points.
    #[test]
    fn curvature_is_the_jacobian_times_the_second_directional_derivative() {
        let gmm = three_full_components();
        let obj = eq4(&gmm);
        for (x, v) in [([0.3, 0.2], [0.01, -0.02]), ([0.5, 0.6], [-0.03, 0.01])] {
            let (mut g, mut h, mut at) = ([0.0; 2], [0.0; 4], Point::new());
            obj.model(&x, &mut g, &mut h, &mut at, 0.1);
            let mut got = [0.0; 2];
            obj.curvature(&at, &x, &v, &mut got);
            let (mut p, mut u, mut jac) = ([0.0; 3], [0.0; 6], [0.0; 6]);
            gmm.posterior_and_centred_gradients(&x, &mut p, &mut u);
            gmm.posterior_jacobian(&x, &mut p, &mut jac);
            let mut want = [0.0; 2];
            for k in 0..3 {
                let mut e = [0.0; 3];
                e[k] = 1.0;
                let mut hk = [0.0; 4];
                gmm.weighted_posterior_hessian(&p, &u, &e, &mut hk);
                let rvv = (0..2)
                    .map(|i| (0..2).map(|j| v[i] * hk[i * 2 + j] * v[j]).sum::<f64>())
                    .sum::<f64>();
                for i in 0..2 {
                    want[i] += jac[k * 2 + i] * rvv;
                }
            }
            for i in 0..2 {
                // The one-sided difference is off by O(t) (here 0.1–0.2 %); a wrong factor or
                // sign would be off by half or more.
                assert!(
                    (got[i] - want[i]).abs() <= 1e-2 * want[i].abs() + 1e-12,
                    "{x:?} {v:?}: {got:?} vs {want:?}"
                );
            }
        }
    }
}
