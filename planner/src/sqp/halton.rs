//! Halton points in the region where a better minimum can lie (the multistart's samples).

// Index loops read like the formulas in these small dense kernels.
#![allow(clippy::needless_range_loop)]

use super::Objective;
use crate::gmm::MAX_DIM;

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

const PRIMES: [u64; MAX_DIM] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53];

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
pub(super) fn region_samples(obj: &Objective<'_>, f_best: f64, n: usize) -> Vec<Vec<f64>> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::Gmm;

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
}
