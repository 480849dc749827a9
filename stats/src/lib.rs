//! `stats`: the statistics of the paper's analysis, as pure functions of counts and samples
//! (those of the paper's "Experimental Results"). Distributions are statrs's.
//! Every function answers `None` when the data cannot give the number (too few values, no
//! variation): a report says so instead of printing one.
#![forbid(unsafe_code)]

use statrs::distribution::{ChiSquared, ContinuousCDF, Normal, StudentsT};

/// z for a two-sided 95 % interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A success rate: the Laplace estimate and the adjusted-Wald (Agresti–Coull) 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Proportion {
    pub n: u32,
    pub successes: u32,
    /// (x + 1) / (n + 2).
    pub laplace: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

/// `x` successes of `n` (`None` for no trials, or more successes than trials).
pub fn proportion(x: u32, n: u32) -> Option<Proportion> {
    if n == 0 || x > n {
        return None;
    }
    let (xf, nf) = (f64::from(x), f64::from(n));
    let z2 = Z95 * Z95;
    let n_adj = nf + z2;
    let p_adj = (xf + z2 / 2.0) / n_adj;
    let half = Z95 * (p_adj * (1.0 - p_adj) / n_adj).sqrt();
    Some(Proportion {
        n,
        successes: x,
        laplace: (xf + 1.0) / (nf + 2.0),
        ci_low: (p_adj - half).max(0.0),
        ci_high: (p_adj + half).min(1.0),
    })
}

/// A test statistic with its p-values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Test {
    pub statistic: f64,
    pub df: f64,
    pub p_two_sided: f64,
    /// Half the two-sided p (the direction the data point to).
    pub p_one_sided: f64,
}

fn chi2_test(statistic: f64, df: f64) -> Option<Test> {
    let d = ChiSquared::new(df).ok()?;
    let p = d.sf(statistic);
    Some(Test {
        statistic,
        df,
        p_two_sided: p,
        p_one_sided: p / 2.0,
    })
}

/// Campbell's N−1 χ² test of two proportions: Pearson's χ² of the 2×2 table without
/// continuity correction, times (N−1)/N, 1 degree of freedom. `None` when a margin is empty
/// (every trial a success, or none: no test).
pub fn n_minus_one_chi2(x1: u32, n1: u32, x2: u32, n2: u32) -> Option<Test> {
    if x1 > n1 || x2 > n2 {
        return None;
    }
    let (a, b) = (f64::from(x1), f64::from(n1 - x1));
    let (c, d) = (f64::from(x2), f64::from(n2 - x2));
    let n = a + b + c + d;
    let margins = (a + b) * (c + d) * (a + c) * (b + d);
    if n < 2.0 || margins == 0.0 {
        return None;
    }
    let pearson = n * (a * d - b * c).powi(2) / margins;
    chi2_test(pearson * (n - 1.0) / n, 1.0)
}

/// The mean and the sample standard deviation (n − 1) of `v` (`None` below two values).
pub fn mean_sd(v: &[f64]) -> Option<(f64, f64)> {
    if v.len() < 2 {
        return None;
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    Some((m, var.sqrt()))
}

fn t_quantile(df: f64) -> Option<f64> {
    StudentsT::new(0.0, 1.0, df)
        .ok()
        .map(|t| t.inverse_cdf(0.975))
}

/// The standard normal distribution function Φ(x).
pub fn normal_cdf(x: f64) -> f64 {
    Normal::standard().cdf(x)
}

/// Φ⁻¹(p): −∞ at 0, +∞ at 1 (as the thresholds of an ordinal answer need).
pub fn normal_quantile(p: f64) -> f64 {
    if p.is_nan() {
        return f64::NAN;
    }
    Normal::standard().inverse_cdf(p.clamp(0.0, 1.0))
}

/// The `q` quantile of Student's t with `df` degrees of freedom.
pub fn student_t_quantile(q: f64, df: f64) -> Option<f64> {
    StudentsT::new(0.0, 1.0, df).ok().map(|t| t.inverse_cdf(q))
}

/// A time a logarithm can take (finite and above zero; NaN is not).
fn positive(t: &f64) -> bool {
    t.is_finite() && *t > 0.0
}

/// A mean with its 95 % interval from the t distribution.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mean {
    pub n: usize,
    pub mean: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

/// The mean of `v` and its t interval (`None` below two values).
pub fn mean_ci(v: &[f64]) -> Option<Mean> {
    let (m, s) = mean_sd(v)?;
    let half = t_quantile(v.len() as f64 - 1.0)? * s / (v.len() as f64).sqrt();
    Some(Mean {
        n: v.len(),
        mean: m,
        ci_low: m - half,
        ci_high: m + half,
    })
}

/// The geometric mean of positive times and its 95 % interval: the t interval of the log
/// times, exponentiated (Sauro & Lewis). `None` below two values or for a time ≤ 0.
pub fn geometric_mean_ci(times: &[f64]) -> Option<Mean> {
    if !times.iter().all(positive) {
        return None;
    }
    let logs: Vec<f64> = times.iter().map(|t| t.ln()).collect();
    let m = mean_ci(&logs)?;
    Some(Mean {
        n: m.n,
        mean: m.mean.exp(),
        ci_low: m.ci_low.exp(),
        ci_high: m.ci_high.exp(),
    })
}

fn t_test(statistic: f64, df: f64) -> Option<Test> {
    let d = StudentsT::new(0.0, 1.0, df).ok()?;
    let p = 2.0 * d.sf(statistic.abs());
    Some(Test {
        statistic,
        df,
        p_two_sided: p.min(1.0),
        p_one_sided: (p / 2.0).min(0.5),
    })
}

/// Welch's two-sample t-test (unequal variances, Welch–Satterthwaite degrees of freedom), as
/// SciPy's `ttest_ind(a, b, equal_var=False)`. `None` below two values a side, or with no
/// variance at all.
pub fn welch_t(a: &[f64], b: &[f64]) -> Option<Test> {
    let (ma, sa) = mean_sd(a)?;
    let (mb, sb) = mean_sd(b)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (va, vb) = (sa * sa / na, sb * sb / nb);
    if va + vb == 0.0 {
        return None;
    }
    let t = (ma - mb) / (va + vb).sqrt();
    let df = (va + vb).powi(2) / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    t_test(t, df)
}

/// Welch's t-test on the log times (the paper's time comparison).
pub fn log_time_t(a: &[f64], b: &[f64]) -> Option<Test> {
    if !a.iter().chain(b).all(positive) {
        return None;
    }
    let la: Vec<f64> = a.iter().map(|t| t.ln()).collect();
    let lb: Vec<f64> = b.iter().map(|t| t.ln()).collect();
    welch_t(&la, &lb)
}

/// Student's paired t-test on `a[i] − b[i]`, as SciPy's `ttest_rel(a, b)`: n − 1 degrees of
/// freedom. `None` for samples of unequal length, below two pairs, or with no variation in the
/// differences.
pub fn paired_t(a: &[f64], b: &[f64]) -> Option<Test> {
    if a.len() != b.len() {
        return None;
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let (m, s) = mean_sd(&d)?;
    if s == 0.0 {
        return None;
    }
    let n = d.len() as f64;
    t_test(m / (s / n.sqrt()), n - 1.0)
}

/// The ranks of `row` in ascending order (1 = smallest), ties given their mean rank, as
/// SciPy's `rankdata`, into `out`.
pub fn rank_into(row: &[f64], out: &mut Vec<f64>) {
    out.clear();
    out.extend(row.iter().map(|x| {
        let below = row.iter().filter(|y| y.total_cmp(x).is_lt()).count();
        let tied = row.iter().filter(|y| y.total_cmp(x).is_eq()).count();
        // Ranks below+1 … below+tied, their mean.
        below as f64 + (tied as f64 + 1.0) / 2.0
    }));
}

/// The Friedman test of `blocks` (one row per block, one column per treatment).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Friedman {
    pub blocks: usize,
    pub treatments: usize,
    /// Rank sums per treatment (ranks within each block).
    pub rank_sums: Vec<f64>,
    pub test: Test,
    /// Fisher's LSD on rank sums, per pair (i, j), i < j: Conover's t with (b−1)(k−1) degrees
    /// of freedom and the variance 2(b·A − ΣRⱼ²)/((b−1)(k−1)), A = ΣΣ rᵢⱼ².
    pub pairs: Vec<(usize, usize, Test)>,
}

/// The Friedman test over `blocks`, each block's values ranked within it (ties as mean ranks,
/// so a block that is already a ranking is its own ranks), with the tie correction SciPy's
/// `friedmanchisquare` applies, and Fisher's LSD post-hoc on rank sums. `None` below two blocks
/// or two treatments, rows of unequal length, or when every block ties throughout (no
/// variance).
pub fn friedman<B: AsRef<[f64]>>(blocks: &[B]) -> Option<Friedman> {
    let b = blocks.len();
    let k = blocks.first()?.as_ref().len();
    if b < 2 || k < 2 || blocks.iter().any(|r| r.as_ref().len() != k) {
        return None;
    }
    let (bf, kf) = (b as f64, k as f64);
    let mut sums = vec![0.0; k];
    let mut a = 0.0;
    let mut ties = 0.0;
    let mut ranks = Vec::with_capacity(k);
    for row in blocks {
        let row = row.as_ref();
        rank_into(row, &mut ranks);
        for (j, r) in ranks.iter().enumerate() {
            sums[j] += r;
            a += r * r;
        }
        // Σ (t³ − t) over groups of tied values in the block, each group counted once.
        for (i, x) in row.iter().enumerate() {
            if row[..i].iter().any(|y| y.total_cmp(x).is_eq()) {
                continue;
            }
            let t = row.iter().filter(|y| y.total_cmp(x).is_eq()).count() as f64;
            ties += t * t * t - t;
        }
    }
    let ss: f64 = sums.iter().map(|s| s * s).sum();
    let q = 12.0 / (bf * kf * (kf + 1.0)) * ss - 3.0 * bf * (kf + 1.0);
    let correction = 1.0 - ties / (bf * kf * (kf * kf - 1.0));
    if correction <= 0.0 {
        return None;
    }
    let test = chi2_test(q / correction, kf - 1.0)?;
    let df = (bf - 1.0) * (kf - 1.0);
    let var = 2.0 * (bf * a - ss) / df;
    let mut pairs = Vec::new();
    if var > 0.0 {
        for i in 0..k {
            for j in i + 1..k {
                pairs.push((i, j, t_test((sums[i] - sums[j]) / var.sqrt(), df)?));
            }
        }
    }
    Some(Friedman {
        blocks: b,
        treatments: k,
        rank_sums: sums,
        test,
        pairs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn the_papers_table_i_and_ii_come_back_from_its_counts() {
        // Table I, all tasks: Mimic 106/180 (both blocks), KNITRO 69/90, Intent 57/90.
        let m = proportion(106, 180).unwrap();
        let k = proportion(69, 90).unwrap();
        let i = proportion(57, 90).unwrap();
        assert!(close(m.laplace, 0.588, 5e-4), "{m:?}");
        assert!(close(k.laplace, 0.761, 5e-4), "{k:?}");
        assert!(close(i.laplace, 0.630, 5e-4), "{i:?}");
        // Table II: one-sided N−1 χ² p-values; two-sided are exactly twice.
        let mut one: Vec<f64> = [(106, 180, 69, 90), (106, 180, 57, 90), (69, 90, 57, 90)]
            .iter()
            .map(|&(a, b, c, d)| {
                let t = n_minus_one_chi2(a, b, c, d).unwrap();
                assert!(close(t.p_two_sided, 2.0 * t.p_one_sided, 1e-15));
                t.p_one_sided
            })
            .collect();
        one.sort_by(f64::total_cmp);
        let rounded: Vec<f64> = one.iter().map(|p| (p * 1000.0).round() / 1000.0).collect();
        assert_eq!(rounded, vec![0.002, 0.026, 0.241], "{one:?}");
    }

    #[test]
    fn adjusted_wald_matches_the_textbook_and_clips_at_the_ends() {
        // Agresti & Coull: 0 of 10 gives [0, 0.3209] (upper bound p̃ + z·se).
        let p = proportion(0, 10).unwrap();
        assert_eq!(p.ci_low, 0.0);
        assert!(close(p.ci_high, 0.320_9, 1e-4), "{p:?}");
        let p = proportion(10, 10).unwrap();
        assert_eq!(p.ci_high, 1.0);
        assert!(close(p.laplace, 11.0 / 12.0, 1e-15));
        assert!(proportion(0, 0).is_none() && proportion(3, 2).is_none());
    }

    #[test]
    fn chi2_needs_variation_in_both_margins() {
        assert!(n_minus_one_chi2(5, 5, 4, 4).is_none());
        assert!(n_minus_one_chi2(0, 5, 0, 4).is_none());
        assert!(n_minus_one_chi2(0, 0, 1, 4).is_none());
        // Identical proportions: χ² = 0, p = 1.
        let t = n_minus_one_chi2(3, 6, 5, 10).unwrap();
        assert!(close(t.statistic, 0.0, 1e-15) && close(t.p_two_sided, 1.0, 1e-12));
    }

    #[test]
    fn geometric_means_and_log_t_tests() {
        // exp(mean(ln)) of 1, 10, 100 is 10.
        let g = geometric_mean_ci(&[1.0, 10.0, 100.0]).unwrap();
        assert!(close(g.mean, 10.0, 1e-12));
        // t(0.975, 2) = 4.302652729911275; s(ln) = ln 10.
        let half = 4.302_652_729_749_462 * 10f64.ln() / 3f64.sqrt();
        // Relative: the quantile is good to 1e-9 of itself (as the report promises).
        let (lo, hi) = ((10f64.ln() - half).exp(), (10f64.ln() + half).exp());
        assert!(close(g.ci_low, lo, 1e-8 * lo), "{g:?}");
        assert!(close(g.ci_high, hi, 1e-8 * hi), "{g:?}");
        assert!(geometric_mean_ci(&[3.0]).is_none());
        assert!(geometric_mean_ci(&[3.0, 0.0]).is_none());
        assert!(geometric_mean_ci(&[]).is_none());
        // Welch: scipy.stats.ttest_ind([1,2,3,4],[2,4,6,8,10], equal_var=False)
        // → t = -2.2514363231593695, p = 0.06913359319239237, df = 5.520787746170677.
        let t = welch_t(&[1.0, 2.0, 3.0, 4.0], &[2.0, 4.0, 6.0, 8.0, 10.0]).unwrap();
        assert!(close(t.statistic, -2.251_436_323_159_369_5, 1e-12), "{t:?}");
        assert!(
            close(t.p_two_sided, 0.069_133_593_192_392_37, 1e-12),
            "{t:?}"
        );
        assert!(close(t.df, 5.520_787_746_170_677, 1e-12), "{t:?}");
        assert!(welch_t(&[1.0, 1.0], &[1.0, 1.0]).is_none());
        assert!(welch_t(&[1.0], &[1.0, 2.0]).is_none());
    }

    #[test]
    fn friedman_matches_scipy_and_refuses_what_has_no_variance() {
        // scipy.stats.friedmanchisquare([1,1,2,1,1], [2,3,1,2,3], [3,2,3,3,2])
        // → statistic 5.200000000000003, p 0.0742735782143338.
        let blocks: Vec<Vec<f64>> = vec![
            vec![1.0, 2.0, 3.0],
            vec![1.0, 3.0, 2.0],
            vec![2.0, 1.0, 3.0],
            vec![1.0, 2.0, 3.0],
            vec![1.0, 3.0, 2.0],
        ];
        let f = friedman(&blocks).unwrap();
        assert!(close(f.test.statistic, 5.2, 1e-12), "{f:?}");
        assert!(close(f.test.p_two_sided, 0.074_273_578_214_333_8, 1e-12));
        assert_eq!(f.rank_sums, vec![6.0, 11.0, 13.0]);
        assert_eq!(f.pairs.len(), 3);
        // Every block alike: the test exists (maximal), the post-hoc variance is zero.
        let same = vec![vec![1.0, 2.0, 3.0]; 4];
        let f = friedman(&same).unwrap();
        assert!(f.pairs.is_empty());
        // All tied in every block: no test.
        assert!(friedman(&vec![vec![2.0, 2.0, 2.0]; 4]).is_none());
        assert!(friedman(&[vec![1.0, 2.0, 3.0]]).is_none());
        assert!(friedman(&[vec![1.0, 2.0], vec![1.0, 2.0, 3.0]]).is_none());
    }

    #[test]
    fn t_quantiles_are_precise() {
        // scipy.stats.t.ppf(0.975, df)
        for (df, q) in [
            (2.0, 4.302_652_729_749_462),
            (10.0, 2.228_138_851_986_274),
            (1.0, 12.706_204_736_174_694),
        ] {
            let got = t_quantile(df).unwrap();
            assert!(close(got, q, 1e-9 * q), "df {df}: {got} vs {q}");
        }
    }

    #[test]
    fn likert_means_have_t_intervals() {
        let m = mean_ci(&[4.0, 5.0, 6.0]).unwrap();
        assert!(close(m.mean, 5.0, 1e-15));
        let half = 4.302_652_729_749_462 / 3f64.sqrt();
        assert!(close(m.ci_high - m.mean, half, 1e-9 * half), "{m:?}");
        assert!(mean_ci(&[4.0]).is_none());
    }

    #[test]
    fn friedman_ranks_raw_values_within_blocks_as_scipy_does() {
        // scipy.stats.friedmanchisquare([1.5, 2, 1, 3], [2.5, 2, 2, 1], [2, 2, 3, 2])
        // → statistic 0.6666666666666666, p 0.7165313105737892 (block 2 ties throughout).
        let blocks = vec![
            vec![1.5, 2.5, 2.0],
            vec![2.0, 2.0, 2.0],
            vec![1.0, 2.0, 3.0],
            vec![3.0, 1.0, 2.0],
        ];
        let f = friedman(&blocks).unwrap();
        assert!(close(f.test.statistic, 2.0 / 3.0, 1e-12), "{f:?}");
        assert!(close(f.test.p_two_sided, 0.716_531_310_573_789_2, 1e-12));
        assert_eq!(f.rank_sums, vec![7.0, 8.0, 9.0]);
        let mut r = Vec::new();
        rank_into(&[3.0, 1.0, 3.0, 2.0], &mut r);
        assert_eq!(r, vec![3.5, 1.0, 3.5, 2.0]);
    }

    #[test]
    fn paired_t_matches_scipy() {
        // scipy.stats.ttest_rel([1, 2, 4, 7], [0.5, 2.5, 2, 3])
        // → statistic 1.5322617553657474, pvalue 0.22298109525521062.
        let t = paired_t(&[1.0, 2.0, 4.0, 7.0], &[0.5, 2.5, 2.0, 3.0]).unwrap();
        assert!(close(t.statistic, 1.532_261_755_365_747_4, 1e-12), "{t:?}");
        assert!(
            close(t.p_two_sided, 0.222_981_095_255_210_62, 1e-12),
            "{t:?}"
        );
        assert_eq!(t.df, 3.0);
        assert!(paired_t(&[1.0, 2.0], &[0.0, 1.0]).is_none());
        assert!(paired_t(&[1.0], &[0.0]).is_none());
        assert!(paired_t(&[1.0, 2.0], &[0.0]).is_none());
    }
}
