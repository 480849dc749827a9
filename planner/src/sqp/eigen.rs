//! Eigenvalues and eigenvectors of the small symmetric matrices of the convex model: Householder
//! reduction to tridiagonal form, then the implicit QL method with Wilkinson's shift, the
//! orthogonal transformations accumulated (Golub & Van Loan, §8.3; Wilkinson & Reinsch's
//! tred2/tql2). nalgebra's `symmetric_eigen` computes the same decomposition; its generic
//! kernels were 35 % of a local Intent Only frame (perf, the default demo's stream); with these
//! loops on fixed arrays on the stack those frames take 0.924 of the time (median ratio, every
//! frame of that stream planned by both, alternately first). The QL sweep is bound by the
//! latency of its chain (a square root and a division per rotation): the eigenvectors are rows,
//! so that each rotation's update of them is two contiguous rows beside that chain.

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use crate::gmm::MAX_DIM;

/// √(a² + b²): glibc's `hypot`, careful about overflow, was 40 % of this solver's time
/// (perf, Intent Only problems); the plain formula serves wherever it neither over- nor
/// underflows, which the model's entries are far from.
fn hypot(a: f64, b: f64) -> f64 {
    let r = (a * a + b * b).sqrt();
    if r.is_finite() && r > 1e-150 {
        r
    } else {
        a.hypot(b)
    }
}

/// QL sweeps allowed per eigenvalue (two or three are usual): beyond, the input was not finite.
const SWEEPS: usize = 60;

/// The eigenvalues `values[k]` and orthonormal eigenvectors (`vectors[k]`: the k-th, its
/// first d entries) of the symmetric d × d matrix `a` (row-major, both triangles; the lower is
/// read). False if the iteration did not converge, which only non-finite entries cause.
pub(super) fn symmetric_eigen(
    a: &[f64],
    d: usize,
    values: &mut [f64; MAX_DIM],
    vectors: &mut [[f64; MAX_DIM]; MAX_DIM],
) -> bool {
    let mut off = [0.0; MAX_DIM];
    for i in 0..d {
        for j in 0..d {
            vectors[i][j] = a[i * d + j];
        }
    }
    tridiagonalise(vectors, d, values, &mut off);
    // Q's columns become rows: each QL rotation then combines two contiguous rows.
    for i in 0..d {
        for j in 0..i {
            let v = vectors[i][j];
            vectors[i][j] = vectors[j][i];
            vectors[j][i] = v;
        }
    }
    tridiagonal_ql(vectors, d, values, &mut off)
}

/// Reduces the symmetric matrix in `z` (lower triangle) to tridiagonal form Qᵀ A Q by
/// Householder reflections, from the last row up: the diagonal into `diag`, the subdiagonal
/// into `off[1..d]` (`off[i]` couples i − 1 and i), and Q into `z`.
fn tridiagonalise(
    z: &mut [[f64; MAX_DIM]; MAX_DIM],
    d: usize,
    diag: &mut [f64; MAX_DIM],
    off: &mut [f64; MAX_DIM],
) {
    for i in (1..d).rev() {
        let l = i - 1;
        // h = |u|²/2 of the reflection that zeroes row i left of its subdiagonal.
        let mut h = 0.0;
        if l > 0 {
            // Scaled first: the squares neither under- nor overflow.
            let scale: f64 = (0..=l).map(|k| z[i][k].abs()).sum();
            if scale == 0.0 {
                off[i] = z[i][l];
            } else {
                for k in 0..=l {
                    z[i][k] /= scale;
                    h += z[i][k] * z[i][k];
                }
                let f = z[i][l];
                // The sign that avoids cancellation in f − g.
                let g = if f >= 0.0 { -h.sqrt() } else { h.sqrt() };
                off[i] = scale * g;
                h -= f * g;
                z[i][l] = f - g;
                // p = A u / h into off[..=l]; u / h kept in column i for the accumulation.
                let mut f = 0.0;
                for j in 0..=l {
                    z[j][i] = z[i][j] / h;
                    let mut g = 0.0;
                    for k in 0..=j {
                        g += z[j][k] * z[i][k];
                    }
                    for k in j + 1..=l {
                        g += z[k][j] * z[i][k];
                    }
                    off[j] = g / h;
                    f += off[j] * z[i][j];
                }
                // A ← A − u qᵀ − q uᵀ with q = p − (uᵀp / 2h) u (lower triangle).
                let hh = f / (h + h);
                for j in 0..=l {
                    let f = z[i][j];
                    let g = off[j] - hh * f;
                    off[j] = g;
                    for k in 0..=j {
                        z[j][k] -= f * off[k] + g * z[i][k];
                    }
                }
            }
        } else {
            off[i] = z[i][l];
        }
        diag[i] = h;
    }
    diag[0] = 0.0;
    off[0] = 0.0;
    // Q as the product of the reflections, applied from the first row down.
    for i in 0..d {
        if diag[i] != 0.0 {
            for j in 0..i {
                let mut g = 0.0;
                for k in 0..i {
                    g += z[i][k] * z[k][j];
                }
                for k in 0..i {
                    z[k][j] -= g * z[k][i];
                }
            }
        }
        diag[i] = z[i][i];
        z[i][i] = 1.0;
        for j in 0..i {
            z[j][i] = 0.0;
            z[i][j] = 0.0;
        }
    }
}

/// The implicit QL method on the tridiagonal matrix (`diag`, `off` as [`tridiagonalise`]
/// leaves them), each rotation applied to the rows of `z` (Qᵀ): `diag` becomes the
/// eigenvalues and `z`'s rows the eigenvectors. False if an eigenvalue did not converge.
fn tridiagonal_ql(
    z: &mut [[f64; MAX_DIM]; MAX_DIM],
    d: usize,
    diag: &mut [f64; MAX_DIM],
    off: &mut [f64; MAX_DIM],
) -> bool {
    // off[i] couples i and i + 1 from here on.
    for i in 1..d {
        off[i - 1] = off[i];
    }
    if d > 0 {
        off[d - 1] = 0.0;
    }
    for l in 0..d {
        let mut sweeps = 0;
        loop {
            // The first negligible coupling at or after l splits off the block l..=m.
            let mut m = l;
            while m + 1 < d {
                let scale = diag[m].abs() + diag[m + 1].abs();
                if off[m].abs() <= f64::EPSILON * scale {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            if sweeps == SWEEPS {
                return false;
            }
            sweeps += 1;
            // Wilkinson's shift: the eigenvalue of the leading 2 × 2 nearer diag[l].
            let mut g = (diag[l + 1] - diag[l]) / (2.0 * off[l]);
            let mut r = hypot(g, 1.0);
            g = diag[m] - diag[l] + off[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0, 1.0, 0.0);
            let mut i = m;
            let mut deflated = false;
            while i > l {
                i -= 1;
                let f = s * off[i];
                let b = c * off[i];
                r = hypot(f, g);
                off[i + 1] = r;
                if r == 0.0 {
                    // Underflow: the block splits here; the sweep starts again.
                    diag[i + 1] -= p;
                    off[m] = 0.0;
                    deflated = true;
                    break;
                }
                // One division, not two: the rotation's chain waits on it.
                let inv = 1.0 / r;
                s = f * inv;
                c = g * inv;
                g = diag[i + 1] - p;
                r = (diag[i] - g) * s + 2.0 * c * b;
                p = s * r;
                diag[i + 1] = g + p;
                g = c * r - b;
                let (upper, lower) = z.split_at_mut(i + 1);
                for (a, b) in upper[i][..d].iter_mut().zip(&mut lower[0][..d]) {
                    let f = *b;
                    *b = s * *a + c * f;
                    *a = c * *a - s * f;
                }
            }
            if deflated {
                continue;
            }
            diag[l] -= p;
            off[l] = g;
            off[m] = 0.0;
        }
    }
    diag[..d].iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ‖A − V Λ Vᵀ‖ and ‖VᵀV − I‖ (largest entries), and the eigenvalues sorted.
    fn check(a: &[f64], d: usize) -> (f64, f64, Vec<f64>) {
        let (mut values, mut vectors) = ([0.0; MAX_DIM], [[0.0; MAX_DIM]; MAX_DIM]);
        assert!(symmetric_eigen(a, d, &mut values, &mut vectors));
        let (mut rec, mut orth) = (0.0f64, 0.0f64);
        for i in 0..d {
            for j in 0..d {
                let avl: f64 = (0..d)
                    .map(|k| vectors[k][i] * values[k] * vectors[k][j])
                    .sum();
                rec = rec.max((avl - a[i * d + j]).abs());
                let vv: f64 = (0..d).map(|k| vectors[i][k] * vectors[j][k]).sum();
                orth = orth.max((vv - f64::from(u8::from(i == j))).abs());
            }
        }
        let mut sorted = values[..d].to_vec();
        sorted.sort_by(f64::total_cmp);
        (rec, orth, sorted)
    }

    #[test]
    fn known_spectra() {
        // diag(3, −1, 2): the eigenvalues are the diagonal.
        let (rec, orth, v) = check(&[3.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 2.0], 3);
        assert!(rec < 1e-14 && orth < 1e-14);
        assert_eq!(v, [-1.0, 2.0, 3.0]);
        // [[2, 1], [1, 2]]: 1 and 3.
        let (_, _, v) = check(&[2.0, 1.0, 1.0, 2.0], 2);
        assert!(
            (v[0] - 1.0).abs() < 1e-14 && (v[1] - 3.0).abs() < 1e-14,
            "{v:?}"
        );
        // A repeated eigenvalue (all ones: 0 twice and 3), one by one, and zero.
        let (rec, orth, v) = check(&[1.0; 9], 3);
        assert!(
            rec < 1e-14 && orth < 1e-14 && (v[2] - 3.0).abs() < 1e-14,
            "{v:?}"
        );
        assert_eq!(check(&[5.0], 1).2, [5.0]);
        assert_eq!(check(&[0.0; 16], 4).2, [0.0; 4]);
    }

    #[test]
    fn a_non_finite_matrix_is_refused_not_looped_on() {
        let (mut values, mut vectors) = ([0.0; MAX_DIM], [[0.0; MAX_DIM]; MAX_DIM]);
        let a = [1.0, f64::NAN, f64::NAN, 1.0];
        assert!(!symmetric_eigen(&a, 2, &mut values, &mut vectors));
        let a = [1.0, f64::INFINITY, f64::INFINITY, 1.0];
        assert!(!symmetric_eigen(&a, 2, &mut values, &mut vectors));
    }

    proptest::proptest! {
        /// On random symmetric matrices of every size up to the cap (entries across many
        /// orders of magnitude, some rows zero), the decomposition reconstructs the matrix,
        /// its vectors are orthonormal, and its eigenvalues are nalgebra's.
        #[test]
        fn agrees_with_nalgebra(
            seed in proptest::collection::vec(-1.0f64..1.0, MAX_DIM * MAX_DIM),
            d in 1usize..=MAX_DIM,
            magnitude in -6i32..6,
            zero_row in proptest::option::of(0usize..MAX_DIM),
        ) {
            let scale = 10f64.powi(magnitude);
            let mut a = vec![0.0; d * d];
            for i in 0..d {
                for j in 0..=i {
                    let v = seed[i * MAX_DIM + j] * scale;
                    a[i * d + j] = v;
                    a[j * d + i] = v;
                }
            }
            if let Some(r) = zero_row.filter(|r| *r < d) {
                for j in 0..d {
                    a[r * d + j] = 0.0;
                    a[j * d + r] = 0.0;
                }
            }
            let norm = a.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(f64::MIN_POSITIVE);
            let (rec, orth, ours) = check(&a, d);
            proptest::prop_assert!(rec <= 1e-13 * norm * d as f64, "reconstruction {rec:e}");
            proptest::prop_assert!(orth <= 1e-13 * d as f64, "orthogonality {orth:e}");
            let mut theirs: Vec<f64> =
                nalgebra::DMatrix::from_row_slice(d, d, &a).symmetric_eigen().eigenvalues.iter().copied().collect();
            theirs.sort_by(f64::total_cmp);
            for (x, y) in ours.iter().zip(&theirs) {
                proptest::prop_assert!((x - y).abs() <= 1e-13 * norm * d as f64, "{ours:?} vs {theirs:?}");
            }
        }
    }
}
