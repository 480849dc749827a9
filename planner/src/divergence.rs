//! How far apart two hands' grasp models are: KL divergences between normals (eq. 8–9), over
//! the features the hands share.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::gmm::Gmm;
use crate::model_error::ModelError;
use crate::schema::Hand;
use crate::task::{Combination, Task};

/// The linear map of features of `from` into the schema of `to` (finger averaging), as a matrix.
pub fn projection_matrix(from: Hand, to: Hand) -> Option<DMatrix<f64>> {
    let (n, m) = (from.dim(), to.dim());
    let mut a = DMatrix::zeros(m, n);
    for j in 0..n {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        let col = from.project(to, &e)?;
        for i in 0..m {
            a[(i, j)] = col[i];
        }
    }
    Some(a)
}

/// Divergences between a human (or other) model `p` and a robot model `q` over the features
/// they share, computed from the models' moments (a mixture has no closed-form KL: each side
/// is replaced by the Gaussian with its mean and covariance, overall or restricted to the
/// combinations that include a task).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    /// Whole configuration (eq. 9).
    pub overall: f64,
    /// Per task (use, transfer, handover).
    pub per_task: Vec<f64>,
    /// Per feature (eq. 8), overall.
    pub per_feature: Vec<f64>,
}

/// KL(P ‖ Q) in standard notation, E_P[ln P/Q], between two models on the same features.
pub fn divergence(p: &Gmm, q: &Gmm) -> Result<Divergence, ModelError> {
    if p.dim() != q.dim() {
        return Err(ModelError::Divergence);
    }
    let whole = |pm: &Gmm, qm: &Gmm, sel: &dyn Fn(usize) -> bool| -> Result<f64, ModelError> {
        let (mp, sp) = pm.moments(sel).ok_or(ModelError::Divergence)?;
        let (mq, sq) = qm.moments(sel).ok_or(ModelError::Divergence)?;
        kl_normal(&mp, &sp, &mq, &sq).ok_or(ModelError::Divergence)
    };
    let overall = whole(p, q, &|_| true)?;
    // Component k of a grasp model is combination k.
    let per_task = Task::ALL
        .iter()
        .map(|t| {
            whole(p, q, &|k| {
                Combination::from_index(k).is_some_and(|c| c.contains(*t))
            })
        })
        .collect::<Result<_, _>>()?;
    let (mp, sp) = p.moments(|_| true).ok_or(ModelError::Divergence)?;
    let (mq, sq) = q.moments(|_| true).ok_or(ModelError::Divergence)?;
    let per_feature = (0..p.dim())
        .map(|i| kl_normal_1d(mp[i], sp[(i, i)], mq[i], sq[(i, i)]).ok_or(ModelError::Divergence))
        .collect::<Result<_, _>>()?;
    Ok(Divergence {
        overall,
        per_task,
        per_feature,
    })
}

/// KL(P ‖ Q) between multivariate normals, in nats:
/// ½ (tr(Σ_Q⁻¹ Σ_P) + (μ_Q − μ_P)ᵀ Σ_Q⁻¹ (μ_Q − μ_P) − d + ln(|Σ_Q| / |Σ_P|)).
pub fn kl_normal(
    mp: &DVector<f64>,
    sp: &DMatrix<f64>,
    mq: &DVector<f64>,
    sq: &DMatrix<f64>,
) -> Option<f64> {
    let d = mp.len() as f64;
    let cq = sq.clone().cholesky()?;
    let cp = sp.clone().cholesky()?;
    let ld = |c: &nalgebra::Cholesky<f64, nalgebra::Dyn>| {
        2.0 * c.l().diagonal().iter().map(|v| v.ln()).sum::<f64>()
    };
    let dm = mq - mp;
    let tr = cq.solve(sp).trace();
    let quad = dm.dot(&cq.solve(&dm));
    let kl = 0.5 * (tr + quad - d + ld(&cq) - ld(&cp));
    kl.is_finite().then_some(kl.max(0.0))
}

/// KL(P ‖ Q) between univariate normals given means and variances; `None` if not finite.
pub fn kl_normal_1d(mp: f64, vp: f64, mq: f64, vq: f64) -> Option<f64> {
    let kl = 0.5 * (vq / vp).ln() + (vp + (mp - mq).powi(2)) / (2.0 * vq) - 0.5;
    kl.is_finite().then_some(kl.max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kl_is_zero_for_identical_and_asymmetric_otherwise() {
        let m = DVector::from_vec(vec![0.0, 0.0]);
        let s = DMatrix::identity(2, 2);
        assert!(kl_normal(&m, &s, &m, &s).unwrap().abs() < 1e-12);
        let m2 = DVector::from_vec(vec![1.0, 0.0]);
        let s2 = DMatrix::identity(2, 2) * 4.0;
        let a = kl_normal(&m, &s, &m2, &s2).unwrap();
        let b = kl_normal(&m2, &s2, &m, &s).unwrap();
        assert!((a - b).abs() > 0.1);
        // Univariate agrees with the multivariate formula in 1-d.
        let one = kl_normal(
            &DVector::from_vec(vec![0.3]),
            &DMatrix::from_element(1, 1, 0.5),
            &DVector::from_vec(vec![-0.2]),
            &DMatrix::from_element(1, 1, 2.0),
        )
        .unwrap();
        assert!((one - kl_normal_1d(0.3, 0.5, -0.2, 2.0).unwrap()).abs() < 1e-12);
    }
}
