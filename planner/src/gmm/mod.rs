//! Gaussian-mixture grasp models (eq. 2–3): one component per task combination, fitted by
//! Expectation Maximization with soft assignment.
//!
//! Demonstrations carry the set of tasks they satisfy. EM starts from those labels and then
//! assigns every demonstration softly: its responsibility for component k is proportional to
//! P(k) N(x | μ_k, Σ_k) times a label-noise likelihood (`label_confidence` for its own
//! combination, the rest spread evenly), so components keep their meaning while overlapping
//! task regions share demonstrations. Covariances get `regularisation × scale²` on the diagonal
//! so none goes singular; priors P(k) are the mean responsibilities.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

mod em;
pub use em::FitOptions;

/// Covariance structure of the components.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Covariance {
    /// Independent features ("naive Bayes"), as the paper's robot model.
    Diagonal,
    Full,
}

/// One mixture component as stored in model files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Component {
    pub mean: Vec<f64>,
    /// Row-major d × d.
    pub cov: Vec<Vec<f64>>,
    pub prior: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GmmError {
    #[error("no demonstrations")]
    Empty,
    #[error("demonstration {row} has {got} features, expected {expected}")]
    Dimension {
        row: usize,
        got: usize,
        expected: usize,
    },
    #[error("demonstration {row} is labelled with combination {label}, but there are only {k}")]
    Label { row: usize, label: usize, k: usize },
    #[error("demonstration {row} has a non-finite feature")]
    NotFinite { row: usize },
    #[error("component {index}: {what}")]
    Component { index: usize, what: String },
}

/// Most features a model may have (the evaluation uses fixed-size scratch space, zeroed on
/// every evaluation: the caps are what the hands need, the human's 11 features and 2^3
/// combinations, with room to spare; twice as much cost the planner's frames measurably).
pub const MAX_DIM: usize = 16;
/// Most components a model may have (2^4 task combinations).
pub const MAX_COMPONENTS: usize = 16;

#[derive(Debug, Clone)]
struct Cached {
    /// Σ_k⁻¹, row-major d × d (flat: the evaluation loops run over contiguous rows).
    precision: Vec<f64>,
    /// Σ_k is diagonal, so only the diagonal of `precision` is non-zero (the usual case: the
    /// quadratic form then costs d, not d², multiplications).
    diagonal: bool,
    /// ln P(k) − ½ (d ln 2π + ln |Σ_k|).
    log_weight: f64,
}

impl Cached {
    /// vᵀ Λ v from Λ's upper triangle (Λ is symmetric: half the products).
    fn quadratic_form(&self, v: &[f64]) -> f64 {
        let d = v.len();
        let mut quad = 0.0;
        for i in 0..d {
            let row = &self.precision[i * d..(i + 1) * d];
            let mut pi = 0.5 * row[i] * v[i];
            if !self.diagonal {
                pi += row[i + 1..d]
                    .iter()
                    .zip(&v[i + 1..d])
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
            }
            quad += 2.0 * v[i] * pi;
        }
        quad
    }
}

/// A fitted mixture, ready to evaluate.
#[derive(Debug, Clone)]
pub struct Gmm {
    dim: usize,
    components: Vec<Component>,
    cache: Vec<Cached>,
}

impl Gmm {
    /// Checks and prepares components (from a fit or a model file).
    pub fn new(components: Vec<Component>) -> Result<Gmm, GmmError> {
        let dim = components
            .first()
            .map(|c| c.mean.len())
            .ok_or(GmmError::Empty)?;
        if components.len() > MAX_COMPONENTS {
            return Err(GmmError::Component {
                index: MAX_COMPONENTS,
                what: format!(
                    "{} components; at most {MAX_COMPONENTS} are supported",
                    components.len()
                ),
            });
        }
        if dim == 0 || dim > MAX_DIM {
            return Err(GmmError::Component {
                index: 0,
                what: format!("{dim} features; 1 to {MAX_DIM} are supported"),
            });
        }
        let mut cache = Vec::with_capacity(components.len());
        let total: f64 = components.iter().map(|c| c.prior).sum();
        for (index, c) in components.iter().enumerate() {
            let bad = |what: &str| GmmError::Component {
                index,
                what: what.to_owned(),
            };
            if c.mean.len() != dim || c.cov.len() != dim || c.cov.iter().any(|r| r.len() != dim) {
                return Err(bad("dimensions disagree"));
            }
            if c.mean
                .iter()
                .chain(c.cov.iter().flatten())
                .any(|v| !v.is_finite())
            {
                return Err(bad("non-finite mean or covariance"));
            }
            if !(c.prior.is_finite() && c.prior > 0.0) || (total - 1.0).abs() > 1e-6 {
                return Err(bad("priors must be positive and sum to 1"));
            }
            let m = DMatrix::from_fn(dim, dim, |i, j| c.cov[i][j]);
            if (0..dim).any(|i| {
                (0..dim).any(|j| (m[(i, j)] - m[(j, i)]).abs() > 1e-9 * (1.0 + m[(i, j)].abs()))
            }) {
                return Err(bad("covariance is not symmetric"));
            }
            let chol = m
                .cholesky()
                .ok_or_else(|| bad("covariance is not positive definite"))?;
            let log_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
            let inverse = chol.inverse();
            if !log_det.is_finite() || inverse.iter().any(|v| !v.is_finite()) {
                return Err(bad("covariance is too close to singular"));
            }
            let diagonal = (0..dim).all(|i| (0..dim).all(|j| i == j || c.cov[i][j] == 0.0));
            cache.push(Cached {
                precision: (0..dim * dim)
                    .map(|n| {
                        let (i, j) = (n / dim, n % dim);
                        if diagonal && i != j {
                            0.0
                        } else {
                            // Exactly symmetric (the inverse is to rounding): the value
                            // reads the upper triangle only, the gradient whole rows.
                            0.5 * (inverse[(i, j)] + inverse[(j, i)])
                        }
                    })
                    .collect(),
                diagonal,
                log_weight: c.prior.ln()
                    - 0.5 * (dim as f64 * (2.0 * std::f64::consts::PI).ln() + log_det),
            });
        }
        Ok(Gmm {
            dim,
            components,
            cache,
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn len(&self) -> usize {
        self.components.len()
    }

    pub fn is_empty(&self) -> bool {
        self.components.is_empty()
    }

    pub fn components(&self) -> &[Component] {
        &self.components
    }

    /// ln P(k) + ln N(x | μ_k, Σ_k) per component, and the gradients −Σ_k⁻¹ (x − μ_k) if asked.
    fn log_joint(&self, x: &[f64], out: &mut [f64], grads: Option<&mut [f64]>) {
        let d = self.dim;
        let mut diff = [0.0f64; MAX_DIM];
        let mut grads = grads;
        for (k, (c, cache)) in self.components.iter().zip(&self.cache).enumerate() {
            for i in 0..d {
                diff[i] = x[i] - c.mean[i];
            }
            let mut quad = 0.0;
            match grads.as_deref_mut() {
                // The gradient needs every row's product Λ (x − μ).
                Some(g) => {
                    for i in 0..d {
                        let row = &cache.precision[i * d..(i + 1) * d];
                        let pi = if cache.diagonal {
                            row[i] * diff[i]
                        } else {
                            row.iter().zip(&diff[..d]).map(|(a, b)| a * b).sum()
                        };
                        quad += diff[i] * pi;
                        g[k * d + i] = -pi;
                    }
                }
                // The value alone: the multistart's samples are value calls.
                None => quad = cache.quadratic_form(&diff[..d]),
            }
            out[k] = cache.log_weight - 0.5 * quad;
        }
    }

    /// Turns ln P(k) + ln N_k into P(k | x) in place: shifted by their maximum before
    /// exponentiating, so the largest term is exp(0) = 1 and the sum never under- or
    /// overflows. A non-finite maximum (every term −∞, far beyond every component; or one +∞)
    /// gives the uniform posterior rather than NaN. Never NaN, sums to 1.
    fn normalise(p: &mut [f64]) {
        let m = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !m.is_finite() {
            let n = p.len() as f64;
            p.fill(1.0 / n);
            return;
        }
        let mut sum = 0.0;
        for v in p.iter_mut() {
            *v = (*v - m).exp();
            sum += *v;
        }
        for v in p.iter_mut() {
            *v /= sum;
        }
    }

    /// P(k | x) (eq. 3), computed in log space: never NaN, sums to 1.
    pub fn posterior(&self, x: &[f64]) -> Vec<f64> {
        let mut p = vec![0.0; self.len()];
        self.posterior_into(x, &mut p);
        p
    }

    /// [`Gmm::posterior`] into `out` (length K), without allocating.
    pub fn posterior_into(&self, x: &[f64], out: &mut [f64]) {
        self.log_joint(x, out, None);
        Self::normalise(out);
    }

    /// P(k | x) and the centred gradients u_k = g_k − Σ_j P_j g_j (row-major K × d) with
    /// g_k = ∇ ln N_k = −Σ_k⁻¹ (x − μ_k): everything the Jacobian and the Hessian are built from.
    pub fn posterior_and_centred_gradients(&self, x: &[f64], p: &mut [f64], u: &mut [f64]) {
        let (k_n, d) = (self.len(), self.dim);
        self.log_joint(x, &mut p[..k_n], Some(&mut u[..k_n * d]));
        Self::normalise(&mut p[..k_n]);
        Self::centre(&p[..k_n], &mut u[..k_n * d], d);
    }

    /// The gradients g_k (row-major K × d) minus their mean under the posterior `p`.
    fn centre(p: &[f64], g: &mut [f64], d: usize) {
        let mut gbar = [0.0f64; MAX_DIM];
        for (k, pk) in p.iter().enumerate() {
            for i in 0..d {
                gbar[i] += pk * g[k * d + i];
            }
        }
        for k in 0..p.len() {
            for i in 0..d {
                g[k * d + i] -= gbar[i];
            }
        }
    }

    /// P(k | x) and its Jacobian dP_k/dx_i (row-major K × d), analytically: dP_k/dx = P_k u_k.
    pub fn posterior_jacobian(&self, x: &[f64], p: &mut [f64], jac: &mut [f64]) {
        let (k_n, d) = (self.len(), self.dim);
        self.posterior_and_centred_gradients(x, p, jac);
        for k in 0..k_n {
            for i in 0..d {
                jac[k * d + i] *= p[k];
            }
        }
    }

    /// Σ_k w_k ∇²P_k(x), row-major d × d, from P and the centred gradients u at x (see
    /// [`Gmm::posterior_and_centred_gradients`]). With C = Σ_j P_j u_j u_jᵀ and Λ_k = Σ_k⁻¹:
    /// ∇²P_k = P_k (u_k u_kᵀ − Λ_k + Σ_j P_j Λ_j − C).
    pub fn weighted_posterior_hessian(&self, p: &[f64], u: &[f64], w: &[f64], out: &mut [f64]) {
        self.hessian_pass(p, u, w, false, out);
    }

    /// The Hessian of ½ Σ_k (P_k(x) − t_k)² at x: JᵀJ + Σ_k r_k ∇²P_k with r_k = P_k − t_k
    /// (`residuals`) and J_k = P_k u_k, row-major d × d, from P and the centred gradients u
    /// there. JᵀJ = Σ_k P_k² u_k u_kᵀ joins the u_k u_kᵀ terms of
    /// [`Gmm::weighted_posterior_hessian`]: one pass over the components, not two.
    pub fn residual_hessian(&self, p: &[f64], u: &[f64], residuals: &[f64], out: &mut [f64]) {
        self.hessian_pass(p, u, residuals, true, out);
    }

    /// Σ_k w_k ∇²P_k, plus JᵀJ if `gauss_newton`.
    fn hessian_pass(&self, p: &[f64], u: &[f64], w: &[f64], gauss_newton: bool, out: &mut [f64]) {
        let (k_n, d) = (self.len(), self.dim);
        let s: f64 = (0..k_n).map(|k| w[k] * p[k]).sum();
        out[..d * d].fill(0.0);
        for k in 0..k_n {
            let jj = if gauss_newton { p[k] * p[k] } else { 0.0 };
            let a = w[k] * p[k] - s * p[k] + jj;
            let b = s * p[k] - w[k] * p[k];
            let uk = &u[k * d..(k + 1) * d];
            let prec = &self.cache[k].precision;
            // The sum is symmetric: the upper triangle, mirrored below. By rows of slices:
            // the same products in the same order, without index checks.
            for i in 0..d {
                let aui = a * uk[i];
                let row = &mut out[i * d + i..(i + 1) * d];
                for ((o, uj), pij) in row.iter_mut().zip(&uk[i..]).zip(&prec[i * d + i..]) {
                    // w_k P_k u u' − s P_k u u'  (the second is −s C)
                    *o += aui * uj + b * pij;
                }
            }
        }
        for i in 0..d {
            for j in 0..i {
                out[i * d + j] = out[j * d + i];
            }
        }
    }

    /// The log joints along lines from `x0` (see [`Lines`]): the log joints and their
    /// gradients at x0 once (K·d² products), then K·d²/2 per line and K per point, where
    /// evaluating each point costs K·d²/2.
    pub fn lines_from(&self, x0: &[f64]) -> Lines<'_> {
        let (k_n, d) = (self.len(), self.dim);
        let mut lines = Lines {
            gmm: self,
            alpha: [0.0; MAX_COMPONENTS],
            g: [0.0; MAX_COMPONENTS * MAX_DIM],
        };
        self.log_joint(x0, &mut lines.alpha[..k_n], Some(&mut lines.g[..k_n * d]));
        lines
    }

    /// Mean and covariance of the mixture restricted to the components where `select(k)`
    /// (priors renormalised): the single Gaussian with the same first two moments.
    pub fn moments(&self, select: impl Fn(usize) -> bool) -> Option<(DVector<f64>, DMatrix<f64>)> {
        let d = self.dim;
        let total: f64 = (0..self.len())
            .filter(|k| select(*k))
            .map(|k| self.components[k].prior)
            .sum();
        if total <= 0.0 {
            return None;
        }
        let mut mean = DVector::zeros(d);
        for k in (0..self.len()).filter(|k| select(*k)) {
            mean += DVector::from_column_slice(&self.components[k].mean)
                * (self.components[k].prior / total);
        }
        let mut cov = DMatrix::zeros(d, d);
        for k in (0..self.len()).filter(|k| select(*k)) {
            let c = &self.components[k];
            let dm = DVector::from_column_slice(&c.mean) - &mean;
            let ck = DMatrix::from_fn(d, d, |i, j| c.cov[i][j]);
            cov += (ck + &dm * dm.transpose()) * (c.prior / total);
        }
        Some((mean, cov))
    }

    /// The mixture of `A x` for `x` from this one (a linear retargeting): means A μ, covariances
    /// A Σ Aᵀ.
    pub fn linear_map(&self, a: &DMatrix<f64>) -> Result<Gmm, GmmError> {
        let comps = self
            .components
            .iter()
            .map(|c| {
                let m = a * DVector::from_column_slice(&c.mean);
                let s = DMatrix::from_fn(self.dim, self.dim, |i, j| c.cov[i][j]);
                let s2 = a * s * a.transpose();
                Component {
                    mean: m.iter().copied().collect(),
                    cov: (0..s2.nrows())
                        .map(|i| {
                            (0..s2.ncols())
                                .map(|j| 0.5 * (s2[(i, j)] + s2[(j, i)]))
                                .collect()
                        })
                        .collect(),
                    prior: c.prior,
                }
            })
            .collect();
        Gmm::new(comps)
    }
}

/// A pencil of lines from one point x0: along x0 + t·v, ln P(k) + ln N_k is the quadratic
/// α_k + β_k t + γ_k t² (α_k at x0, β_k = vᵀg_k with g_k = −Λ_k(x0 − μ_k), γ_k = −½ vᵀΛ_k v),
/// so the multistart's leads try many points along many lines for little more than the lines.
pub struct Lines<'a> {
    gmm: &'a Gmm,
    alpha: [f64; MAX_COMPONENTS],
    /// g_k = ∇ ln N_k at x0, row-major K × d.
    g: [f64; MAX_COMPONENTS * MAX_DIM],
}

/// One line of a [`Lines`] pencil: the coefficients of its log joints.
pub struct Line {
    k: usize,
    alpha: [f64; MAX_COMPONENTS],
    beta: [f64; MAX_COMPONENTS],
    gamma: [f64; MAX_COMPONENTS],
}

impl Lines<'_> {
    /// The line from x0 along `v`.
    pub fn along(&self, v: &[f64]) -> Line {
        let (g, d) = (self.gmm, self.gmm.dim);
        let mut line = Line {
            k: g.len(),
            alpha: self.alpha,
            beta: [0.0; MAX_COMPONENTS],
            gamma: [0.0; MAX_COMPONENTS],
        };
        for (k, cache) in g.cache.iter().enumerate() {
            line.beta[k] = (0..d).map(|i| v[i] * self.g[k * d + i]).sum::<f64>();
            line.gamma[k] = -0.5 * cache.quadratic_form(&v[..d]);
        }
        line
    }

    /// P(k | x0) and the centred gradients there, as
    /// [`Gmm::posterior_and_centred_gradients`] gives them, from what the pencil holds.
    pub fn posterior_and_centred_gradients(&self, p: &mut [f64], u: &mut [f64]) {
        let (k_n, d) = (self.gmm.len(), self.gmm.dim);
        p[..k_n].copy_from_slice(&self.alpha[..k_n]);
        Gmm::normalise(&mut p[..k_n]);
        u[..k_n * d].copy_from_slice(&self.g[..k_n * d]);
        Gmm::centre(&p[..k_n], &mut u[..k_n * d], d);
    }
}

impl Line {
    /// P(k | x0 + t·v) into `out` (length K), as [`Gmm::posterior_into`] gives it there.
    pub fn posterior_into(&self, t: f64, out: &mut [f64]) {
        for k in 0..self.k {
            out[k] = self.alpha[k] + t * (self.beta[k] + t * self.gamma[k]);
        }
        Gmm::normalise(&mut out[..self.k]);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
    }

    fn normal(seed: &mut u64) -> f64 {
        let (u, v) = (lcg(seed).max(1e-300), lcg(seed));
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }

    pub(crate) fn two_clusters() -> (Vec<Vec<f64>>, Vec<usize>) {
        let mut s = 7;
        let mut data = Vec::new();
        let mut labels = Vec::new();
        for i in 0..400 {
            let l = i % 2;
            let c = if l == 0 { -1.0 } else { 1.0 };
            data.push(vec![
                c + 0.3 * normal(&mut s),
                2.0 * c + 0.5 * normal(&mut s),
            ]);
            labels.push(l);
        }
        (data, labels)
    }

    /// The two clusters fitted with full covariances.
    fn two_full_clusters() -> Gmm {
        let (data, labels) = two_clusters();
        let opts = FitOptions {
            covariance: Covariance::Full,
            ..Default::default()
        };
        Gmm::fit(&data, &labels, 2, &[1.0, 1.0], &opts).unwrap()
    }

    /// The value alone reads Λ's upper triangle, the gradient its rows: the same posterior.
    #[test]
    fn the_value_and_the_gradient_paths_give_the_same_posterior() {
        let g = two_full_clusters();
        for x in [[0.1, 0.2], [-0.5, 1.0], [0.9, -0.3], [3.0, -2.0]] {
            let (mut p, mut u) = ([0.0; 2], [0.0; 4]);
            g.posterior_and_centred_gradients(&x, &mut p, &mut u);
            let q = g.posterior(&x);
            for k in 0..2 {
                assert!((p[k] - q[k]).abs() <= 1e-14, "{x:?}: {p:?} vs {q:?}");
            }
        }
    }

    /// A point along a line of the pencil has the posterior the point itself has, and the
    /// pencil's centred gradients at x0 are the mixture's.
    #[test]
    fn a_line_of_the_pencil_gives_each_points_posterior() {
        let g = two_full_clusters();
        let x0 = [0.3, -0.2];
        let lines = g.lines_from(&x0);
        let (mut p, mut u, mut q, mut w) = ([0.0; 2], [0.0; 4], [0.0; 2], [0.0; 4]);
        lines.posterior_and_centred_gradients(&mut p, &mut u);
        g.posterior_and_centred_gradients(&x0, &mut q, &mut w);
        assert_eq!((p, u), (q, w));
        for v in [[1.0, 0.0], [0.4, -1.3], [-2.0, 0.7]] {
            let line = lines.along(&v);
            for t in [0.0, 0.1, 0.5, 1.7] {
                let mut p = [0.0; 2];
                line.posterior_into(t, &mut p);
                let q = g.posterior(&[x0[0] + t * v[0], x0[1] + t * v[1]]);
                for k in 0..2 {
                    assert!((p[k] - q[k]).abs() <= 1e-12, "{v:?} {t}: {p:?} vs {q:?}");
                }
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let g = two_full_clusters();
        for x in [[0.1, 0.2], [-0.5, 1.0], [0.9, -0.3]] {
            let mut p = [0.0; 2];
            let mut j = [0.0; 4];
            g.posterior_jacobian(&x, &mut p, &mut j);
            for i in 0..2 {
                let h = 1e-6;
                let mut a = x;
                let mut b = x;
                a[i] += h;
                b[i] -= h;
                let (pa, pb) = (g.posterior(&a), g.posterior(&b));
                for k in 0..2 {
                    let fd = (pa[k] - pb[k]) / (2.0 * h);
                    assert!((fd - j[k * 2 + i]).abs() < 1e-6, "{fd} vs {}", j[k * 2 + i]);
                }
            }
        }
    }

    #[test]
    fn hessian_matches_finite_differences() {
        let g = two_full_clusters();
        let w = [0.7, -0.4];
        for x in [[0.1, 0.2], [-0.5, 1.0]] {
            let mut h = [0.0; 4];
            let (mut p, mut u) = ([0.0; 2], [0.0; 4]);
            g.posterior_and_centred_gradients(&x, &mut p, &mut u);
            g.weighted_posterior_hessian(&p, &u, &w, &mut h);
            let grad = |x: [f64; 2]| {
                let mut p = [0.0; 2];
                let mut j = [0.0; 4];
                g.posterior_jacobian(&x, &mut p, &mut j);
                [w[0] * j[0] + w[1] * j[2], w[0] * j[1] + w[1] * j[3]]
            };
            for i in 0..2 {
                let e = 1e-6;
                let mut a = x;
                let mut b = x;
                a[i] += e;
                b[i] -= e;
                let (ga, gb) = (grad(a), grad(b));
                for j in 0..2 {
                    let fd = (ga[j] - gb[j]) / (2.0 * e);
                    assert!((fd - h[j * 2 + i]).abs() < 1e-5, "{fd} vs {}", h[j * 2 + i]);
                }
            }
        }
    }

    /// The least-squares Hessian in one pass is JᵀJ plus the residual-weighted second-order
    /// term, each computed on its own.
    #[test]
    fn residual_hessian_is_gauss_newton_plus_second_order() {
        let g = two_full_clusters();
        let r = [0.3, -0.25];
        for x in [[0.1, 0.2], [-0.5, 1.0], [2.0, -1.5]] {
            let (mut p, mut u, mut jac) = ([0.0; 2], [0.0; 4], [0.0; 4]);
            g.posterior_and_centred_gradients(&x, &mut p, &mut u);
            g.posterior_jacobian(&x, &mut [0.0; 2], &mut jac);
            let (mut second, mut both) = ([0.0; 4], [0.0; 4]);
            g.weighted_posterior_hessian(&p, &u, &r, &mut second);
            g.residual_hessian(&p, &u, &r, &mut both);
            for i in 0..2 {
                for j in 0..2 {
                    let jtj: f64 = (0..2).map(|k| jac[k * 2 + i] * jac[k * 2 + j]).sum();
                    let want = jtj + second[i * 2 + j];
                    assert!(
                        (both[i * 2 + j] - want).abs() <= 1e-14 * (1.0 + want.abs()),
                        "{x:?} ({i}, {j}): {} vs {want}",
                        both[i * 2 + j]
                    );
                }
            }
        }
    }

    #[test]
    fn bad_components_are_refused() {
        let c = |cov: Vec<Vec<f64>>, prior| Component {
            mean: vec![0.0, 0.0],
            cov,
            prior,
        };
        assert!(Gmm::new(vec![c(vec![vec![1.0, 0.0], vec![0.0, -1.0]], 1.0)]).is_err());
        assert!(Gmm::new(vec![c(vec![vec![1.0, 0.0], vec![0.0, 1.0]], 0.5)]).is_err());
        assert!(Gmm::new(vec![c(vec![vec![1.0, 0.5], vec![0.0, 1.0]], 1.0)]).is_err());
        assert!(Gmm::new(vec![c(vec![vec![f64::NAN, 0.0], vec![0.0, 1.0]], 1.0)]).is_err());
        assert!(Gmm::new(vec![c(vec![vec![1.0, 0.0], vec![0.0, 1.0]], 1.0)]).is_ok());
    }
}
