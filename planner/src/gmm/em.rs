//! Fitting a mixture by Expectation Maximization with soft, label-initialised assignment (see
//! the module doc of [`crate::gmm`]).

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use super::{Component, Covariance, Gmm, GmmError};

/// EM settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    pub covariance: Covariance,
    pub max_iterations: usize,
    /// Stop when the mean log-likelihood improves by less than this.
    pub tolerance: f64,
    /// Added to the diagonal, times the feature's scale squared.
    pub regularisation: f64,
    /// Likelihood that a demonstration's label is right (soft assignment), in (1/K, 1].
    pub label_confidence: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            covariance: Covariance::Diagonal,
            max_iterations: 200,
            tolerance: 1e-7,
            regularisation: 1e-3,
            label_confidence: 0.9,
        }
    }
}

/// ln Σ exp(v_i), shifted by the maximum so nothing overflows; `None` when the maximum is not
/// finite (every term −∞, or one +∞), where no normalisation means anything.
fn log_sum_exp(v: &[f64]) -> Option<f64> {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    m.is_finite()
        .then(|| m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln())
}

impl Gmm {
    /// Fits `k` components to labelled demonstrations by EM (see the module doc).
    pub fn fit(
        data: &[Vec<f64>],
        labels: &[usize],
        k: usize,
        scale: &[f64],
        opts: &FitOptions,
    ) -> Result<Gmm, GmmError> {
        let n = data.len();
        let d = scale.len();
        if n == 0 || k == 0 {
            return Err(GmmError::Empty);
        }
        if labels.len() != n {
            return Err(GmmError::Label {
                row: labels.len().min(n),
                label: 0,
                k,
            });
        }
        for (row, (x, l)) in data.iter().zip(labels).enumerate() {
            if x.len() != d {
                return Err(GmmError::Dimension {
                    row,
                    got: x.len(),
                    expected: d,
                });
            }
            if x.iter().any(|v| !v.is_finite()) {
                return Err(GmmError::NotFinite { row });
            }
            if *l >= k {
                return Err(GmmError::Label { row, label: *l, k });
            }
        }
        let conf = opts.label_confidence.clamp(1.0 / k as f64, 1.0);
        let other = if k > 1 {
            (1.0 - conf) / (k - 1) as f64
        } else {
            0.0
        };
        let log_label = |l: usize, j: usize| {
            if l == j {
                conf.ln()
            } else if other > 0.0 {
                other.ln()
            } else {
                f64::NEG_INFINITY
            }
        };
        // Responsibilities start as the labels (hard), then EM softens them.
        let mut resp = vec![0.0; n * k];
        for (i, l) in labels.iter().enumerate() {
            resp[i * k + l] = 1.0;
        }
        let mut prev_ll = f64::NEG_INFINITY;
        let mut gmm = None;
        for _ in 0..opts.max_iterations.max(1) {
            let comps = m_step(data, &resp, k, scale, opts);
            let g = Gmm::new(comps)?;
            // E-step.
            let mut lj = vec![0.0; k];
            let mut ll = 0.0;
            for (i, x) in data.iter().enumerate() {
                g.log_joint(x, &mut lj, None);
                for (j, v) in lj.iter_mut().enumerate() {
                    *v += log_label(labels[i], j);
                }
                match log_sum_exp(&lj) {
                    Some(lse) => {
                        ll += lse;
                        for j in 0..k {
                            resp[i * k + j] = (lj[j] - lse).exp();
                        }
                    }
                    // A demonstration no component can explain (numerically): it carries no
                    // information, so it is shared evenly and left out of the likelihood.
                    None => resp[i * k..(i + 1) * k].fill(1.0 / k as f64),
                }
            }
            ll /= n as f64;
            gmm = Some(g);
            if (ll - prev_ll).abs() < opts.tolerance {
                break;
            }
            prev_ll = ll;
        }
        gmm.ok_or(GmmError::Empty)
    }
}

/// The M-step: priors, means and (regularised) covariances from responsibilities. A component
/// with (almost) no responsibility gets the overall moments and a tiny prior, so it stays valid.
fn m_step(
    data: &[Vec<f64>],
    resp: &[f64],
    k: usize,
    scale: &[f64],
    opts: &FitOptions,
) -> Vec<Component> {
    let (n, d) = (data.len(), scale.len());
    const MIN_PRIOR: f64 = 1e-6;
    let all_mean: Vec<f64> = (0..d)
        .map(|i| data.iter().map(|x| x[i]).sum::<f64>() / n as f64)
        .collect();
    let mut comps = Vec::with_capacity(k);
    for j in 0..k {
        let w: f64 = (0..n).map(|i| resp[i * k + j]).sum();
        let (mean, weight_of): (Vec<f64>, Box<dyn Fn(usize) -> f64>) = if w > 1e-9 {
            let mean = (0..d)
                .map(|a| (0..n).map(|i| resp[i * k + j] * data[i][a]).sum::<f64>() / w)
                .collect();
            (mean, Box::new(move |i| resp[i * k + j] / w))
        } else {
            (all_mean.clone(), Box::new(move |_| 1.0 / n as f64))
        };
        let mut cov = vec![vec![0.0; d]; d];
        for (i, x) in data.iter().enumerate() {
            let r = weight_of(i);
            if r == 0.0 {
                continue;
            }
            for a in 0..d {
                let da = x[a] - mean[a];
                for b in a..d {
                    if opts.covariance == Covariance::Diagonal && a != b {
                        continue;
                    }
                    cov[a][b] += r * da * (x[b] - mean[b]);
                }
            }
        }
        for a in 0..d {
            for b in 0..a {
                cov[a][b] = cov[b][a];
            }
            cov[a][a] += opts.regularisation * scale[a] * scale[a];
        }
        comps.push(Component {
            mean,
            cov,
            prior: (w / n as f64).max(MIN_PRIOR),
        });
    }
    let total: f64 = comps.iter().map(|c| c.prior).sum();
    for c in &mut comps {
        c.prior /= total;
    }
    comps
}

#[cfg(test)]
mod tests {
    use super::super::tests::two_clusters;
    use super::*;

    #[test]
    fn em_recovers_clusters_and_posteriors_are_sane() {
        let (data, labels) = two_clusters();
        for cov in [Covariance::Diagonal, Covariance::Full] {
            let opts = FitOptions {
                covariance: cov,
                ..Default::default()
            };
            let g = Gmm::fit(&data, &labels, 2, &[1.0, 1.0], &opts).unwrap();
            assert!((g.components()[0].mean[0] + 1.0).abs() < 0.1);
            assert!((g.components()[1].mean[1] - 2.0).abs() < 0.15);
            assert!((g.components()[0].prior - 0.5).abs() < 0.05);
            let p = g.posterior(&[1.0, 2.0]);
            assert!(p[1] > 0.99 && (p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            // Far away: no NaN, still a distribution.
            let far = g.posterior(&[1e6, -1e6]);
            assert!(
                far.iter().all(|v| v.is_finite()) && (far.iter().sum::<f64>() - 1.0).abs() < 1e-9
            );
        }
    }
}
