//! `telestudy power`: how many operators and bystanders a study needs. For each test of the
//! report, the share of simulated studies of the design in which it rejects at α (its power),
//! at each number of operators (the operator tests) or evaluators (the rank tests), with the
//! adjusted-Wald 95 % interval of that share, and the smallest n that reaches 80 % and 90 %.
//!
//! Each replicate draws a study ([`draw`]) from the effects ([`effects`]) and runs the report's
//! own tests on it ([`crate::report::analysis`]): no second implementation of a statistic.
//! Replicate r at n has its own seed (of the seed, the side, n and r), so the numbers do not
//! depend on how many threads share the work.

pub mod draw;
pub mod effects;
mod render;

use serde::Serialize;

use crate::report::analysis::{
    operator_tests, ranking_tests, trial_tests, Family, RankUnit, Sample, Tested, Unit, CONTROLLERS,
};
use crate::report::Sided;
use draw::Gauss;
use effects::{Design, Effects};

/// The grid and the test's settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PowerConfig {
    /// Numbers of operators (the operator tests).
    pub operators: Vec<usize>,
    /// Numbers of evaluators (the rank tests).
    pub bystanders: Vec<usize>,
    pub replicates: usize,
    pub alpha: f64,
    pub sided: Sided,
    pub seed: u64,
    /// Worker threads (the numbers do not depend on it).
    #[serde(skip)]
    pub threads: usize,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PowerError {
    #[error("alpha {0} is not a level (it must lie strictly between 0 and 1)")]
    Alpha(f64),
    #[error("{0}: it needs at least one value, each at least 2")]
    Grid(&'static str),
    #[error("replicates must be at least 1")]
    Replicates,
}

impl PowerConfig {
    pub fn validate(&self) -> Result<(), PowerError> {
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(PowerError::Alpha(self.alpha));
        }
        for (name, grid) in [
            ("operators", &self.operators),
            ("bystanders", &self.bystanders),
        ] {
            if grid.is_empty() || grid.iter().any(|n| *n < 2) {
                return Err(PowerError::Grid(name));
            }
        }
        if self.replicates == 0 {
            return Err(PowerError::Replicates);
        }
        Ok(())
    }
}

/// Which participants a test's n counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Operators,
    Bystanders,
}

/// Which test of the report a row is of.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Default)]
pub struct TestKey {
    /// The report's table the test is in.
    pub table: &'static str,
    pub subject: String,
    pub task: String,
    pub test: &'static str,
    pub a: String,
    pub b: String,
    pub unit: Unit,
}

impl TestKey {
    fn of(t: &Tested) -> TestKey {
        TestKey {
            table: table(t),
            subject: t.subject.clone(),
            task: t.task.clone(),
            test: t.test,
            a: name(t.pair.map(|p| p.0)),
            b: name(t.pair.map(|p| p.1)),
            unit: t.unit,
        }
    }
}

/// A test's power at one n.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct PowerRow {
    #[serde(flatten)]
    pub key: TestKey,
    /// Operators or evaluators.
    pub n: usize,
    pub replicates: usize,
    pub rejected: u32,
    pub power: f64,
    /// The adjusted-Wald 95 % interval of the Monte-Carlo estimate.
    pub ci_low: f64,
    pub ci_high: f64,
}

/// A test's smallest n of the grid that reaches 80 % and 90 % power.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SmallestRow {
    #[serde(flatten)]
    pub key: TestKey,
    pub n_80: Option<usize>,
    pub n_90: Option<usize>,
    /// With `--paper`: the published p of this test and its sidedness, for comparison with
    /// the power at the paper's n (5 operators, 20 evaluators).
    pub paper_p: Option<f64>,
    pub paper_sided: Option<&'static str>,
    pub note: Option<String>,
}

/// Everything `telestudy power` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PowerReport {
    pub config: PowerConfig,
    pub design: Design,
    pub effects: Effects,
    pub power: Vec<PowerRow>,
    pub smallest_n: Vec<SmallestRow>,
}

/// The report table of a test.
fn table(t: &Tested) -> &'static str {
    use crate::report::analysis::Family::*;
    match t.family {
        Success => "success_tests",
        Time => "time_tests",
        Likert => "likert_tests",
        Ranking => "ranking_tests",
        OperatorSuccess | OperatorTime | OperatorLikert => "operator_tests",
    }
}

fn name(i: Option<usize>) -> String {
    i.map_or("all", |i| CONTROLLERS[i].name()).to_string()
}

/// The tests of a side, on a sample of it.
fn tests_of(side: Side, s: &Sample) -> Vec<Tested> {
    match side {
        Side::Operators => {
            let mut t = trial_tests(s);
            t.extend(operator_tests(s));
            t
        }
        Side::Bystanders => ranking_tests(s, RankUnit::Evaluator),
    }
}

/// A study of `n` participants of a side into `s` (its buffers reused).
fn sample(side: Side, e: &Effects, d: &Design, n: usize, g: &mut Gauss, s: &mut Sample) {
    match side {
        Side::Operators => draw::operators_into(e, d, n, g, s),
        Side::Bystanders => draw::evaluators_into(e, d, n, g, s),
    }
}

/// The seed of replicate `r` at `n` on a side (SplitMix64's finaliser over the four).
fn replicate_seed(seed: u64, side: Side, n: usize, r: usize) -> u64 {
    let mut x = seed ^ 0x5851_f42d_4c95_7f2d;
    for v in [side as u64 + 1, n as u64, r as u64] {
        x = rig::random::SplitMix64::new(x ^ v.wrapping_mul(0x9e37_79b9_7f4a_7c15)).next_u64();
    }
    x
}

/// Does `t` reject? Two-sided: p < α. One-sided (pairs): half the two-sided p < α and the
/// estimate in the hypothesised direction (`dir`, the sign a − b has in a very large study).
/// As in the report, an omnibus test has one tail either way and the rank tests are always
/// two-sided. A test the data cannot give does not reject.
fn rejects(t: &Tested, alpha: f64, sided: Sided, dir: f64) -> bool {
    let Some(r) = t.result else {
        return false;
    };
    let one_sided = sided == Sided::One && t.pair.is_some() && t.family != Family::Ranking;
    if one_sided {
        r.p_one_sided < alpha && t.diff.is_some_and(|d| d * dir > 0.0)
    } else {
        r.p_two_sided < alpha
    }
}

/// The power of every test of the report for the design and the effects, over the grid.
/// `progress` is told of every replicate done.
pub fn simulate(
    e: &Effects,
    d: &Design,
    cfg: &PowerConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<PowerReport, PowerError> {
    cfg.validate()?;
    let mut power = Vec::new();
    let mut smallest = Vec::new();
    for (side, grid) in [
        (Side::Operators, &cfg.operators),
        (Side::Bystanders, &cfg.bystanders),
    ] {
        // The tests (their list depends on the effects only) in a very large study: the
        // direction of each (for one-sided tests), and whether the source gives it any data.
        let mut probe_sample = Sample::default();
        let mut g = Gauss::new(replicate_seed(cfg.seed, side, 0, 0));
        sample(side, e, d, 2_000, &mut g, &mut probe_sample);
        let probe = tests_of(side, &probe_sample);
        let dirs: Vec<f64> = probe
            .iter()
            .map(|t| t.diff.map_or(1.0, |d| if d < 0.0 { -1.0 } else { 1.0 }))
            .collect();
        let mut counts: Vec<Vec<u32>> = Vec::new();
        for &n in grid {
            let workers = cfg.threads.clamp(1, cfg.replicates);
            let per = cfg.replicates.div_ceil(workers);
            let sums: Vec<Vec<u32>> = std::thread::scope(|scope| {
                let handles: Vec<_> = (0..workers)
                    .map(|w| {
                        let dirs = &dirs;
                        let probe = &probe;
                        scope.spawn(move || {
                            let mut c = vec![0u32; probe.len()];
                            let mut s = Sample::default();
                            for r in (w * per)..((w + 1) * per).min(cfg.replicates) {
                                let mut g = Gauss::new(replicate_seed(cfg.seed, side, n, r + 1));
                                sample(side, e, d, n, &mut g, &mut s);
                                for (i, t) in tests_of(side, &s).iter().enumerate() {
                                    if rejects(t, cfg.alpha, cfg.sided, dirs[i]) {
                                        c[i] += 1;
                                    }
                                }
                                progress();
                            }
                            c
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    // A worker that panicked is a bug: its share is not counted as "did not
                    // reject", the panic goes on.
                    .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                    .collect()
            });
            let mut total = vec![0u32; probe.len()];
            for s in sums {
                for (t, c) in total.iter_mut().zip(s) {
                    *t += c;
                }
            }
            counts.push(total);
        }
        for (i, t) in probe.iter().enumerate() {
            let key = TestKey::of(t);
            let mut reach = [None, None];
            for (k, &n) in grid.iter().enumerate() {
                let x = counts[k][i];
                let ci = stats::proportion(x, cfg.replicates as u32);
                let p = f64::from(x) / cfg.replicates as f64;
                for (slot, target) in reach.iter_mut().zip([0.8, 0.9]) {
                    if slot.is_none() && p >= target {
                        *slot = Some(n);
                    }
                }
                power.push(PowerRow {
                    key: key.clone(),
                    n,
                    replicates: cfg.replicates,
                    rejected: x,
                    power: p,
                    ci_low: ci.map_or(0.0, |c| c.ci_low),
                    ci_high: ci.map_or(1.0, |c| c.ci_high),
                });
            }
            smallest.push(SmallestRow {
                key,
                n_80: reach[0],
                n_90: reach[1],
                paper_p: None,
                paper_sided: None,
                note: reach[0].is_none().then(|| {
                    if t.n_units == 0 {
                        return "the source has no data for this test".to_string();
                    }
                    format!(
                        "under 80 % up to {} {}",
                        grid.iter().max().copied().unwrap_or(0),
                        match side {
                            Side::Operators => "operators",
                            Side::Bystanders => "evaluators",
                        }
                    )
                }),
            });
        }
    }
    Ok(PowerReport {
        config: cfg.clone(),
        design: d.clone(),
        effects: e.clone(),
        power,
        smallest_n: smallest,
    })
}

impl PowerReport {
    /// The published p beside each test the paper has one for (`--paper`).
    pub fn with_paper(mut self) -> PowerReport {
        for r in &mut self.smallest_n {
            let k = &r.key;
            let p = crate::report::paper::published_p(k.table, &k.subject, &k.task, &k.a, &k.b)
                .filter(|_| k.test != "friedman");
            r.paper_p = p.map(|p| p.0);
            r.paper_sided = p.map(|p| p.1);
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use effects::Shares;

    fn config(n: Vec<usize>, replicates: usize) -> PowerConfig {
        PowerConfig {
            operators: n,
            bystanders: vec![10],
            replicates,
            alpha: 0.05,
            sided: Sided::Two,
            seed: 11,
            threads: 2,
        }
    }

    /// No difference between controllers anywhere: every success rate 0.6, every log time
    /// alike, every ranking utility 0.
    fn null(icc: f64) -> Effects {
        let mut e = Effects::paper(0.2);
        e.success = [[Some(0.6); 3]; 3];
        e.log_time = [[(3.0, 0.4); 3]; 3];
        e.success_shares = Shares::split(icc);
        e.time_shares = Shares::split(icc);
        for r in &mut e.ranks {
            r.utility = [[0.0; 3]; 3];
        }
        e
    }

    fn power_of<'a>(r: &'a PowerReport, table: &str, test: &str, task: &str) -> Vec<&'a PowerRow> {
        r.power
            .iter()
            .filter(|p| p.key.table == table && p.key.test == test && p.key.task == task)
            .collect()
    }

    /// Is α inside every row's Monte-Carlo interval, the intervals simultaneous over the rows
    /// (adjusted Wald at 1 − 0.05/k, Bonferroni: k intervals at 95 % each would miss one in
    /// twenty by chance alone)?
    fn alpha_inside_all(rows: &[&PowerRow], alpha: f64) -> Result<(), String> {
        let z = stats::normal_quantile(1.0 - 0.025 / rows.len() as f64);
        for p in rows {
            let n = p.replicates as f64 + z * z;
            let c = (f64::from(p.rejected) + z * z / 2.0) / n;
            let half = z * (c * (1.0 - c) / n).sqrt();
            if !(c - half <= alpha && alpha <= c + half) {
                return Err(format!("{p:?}: outside [{}, {}]", c - half, c + half));
            }
        }
        Ok(())
    }

    #[test]
    fn a_zero_effect_rejects_at_alpha_within_its_interval() {
        let d = Design::of(&study::protocol::Protocol::paper());
        let cfg = config(vec![10], 2_000);
        // Independent trials: the trial-level tests have their size.
        let r = simulate(&null(0.0), &d, &cfg, &|| ()).unwrap();
        let mut rows = power_of(&r, "success_tests", "n-1 chi-squared", "all");
        rows.extend(power_of(&r, "time_tests", "welch t on log times", "all"));
        alpha_inside_all(&rows, 0.05).unwrap();
        // Operators that differ: the operator-level tests keep their size; the trial-level
        // time test, which counts an operator's trials as independent, rejects far more often
        // than α (pseudo-replication).
        let r = simulate(&null(0.4), &d, &cfg, &|| ()).unwrap();
        let mut rows = power_of(&r, "operator_tests", "paired t", "all");
        rows.extend(power_of(
            &r,
            "ranking_tests",
            "fisher lsd on rank sums",
            "all",
        ));
        alpha_inside_all(&rows, 0.05).unwrap();
        for p in power_of(&r, "time_tests", "welch t on log times", "all") {
            assert!(p.ci_low > 0.1, "{p:?}");
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_numbers_whatever_the_threads() {
        let d = Design::of(&study::protocol::Protocol::paper());
        let e = Effects::paper(0.2);
        let mut cfg = config(vec![4, 6], 40);
        let a = simulate(&e, &d, &cfg, &|| ()).unwrap();
        cfg.threads = 3;
        let b = simulate(&e, &d, &cfg, &|| ()).unwrap();
        assert_eq!(a.power, b.power);
        cfg.seed = 12;
        let c = simulate(&e, &d, &cfg, &|| ()).unwrap();
        assert_ne!(a.power, c.power);
    }

    #[test]
    fn bad_settings_are_refused() {
        let d = Design::of(&study::protocol::Protocol::paper());
        let e = Effects::paper(0.2);
        let mut cfg = config(vec![5], 10);
        cfg.alpha = 1.0;
        assert_eq!(
            simulate(&e, &d, &cfg, &|| ()).unwrap_err(),
            PowerError::Alpha(1.0)
        );
        let cfg = config(vec![1], 10);
        assert_eq!(
            simulate(&e, &d, &cfg, &|| ()).unwrap_err(),
            PowerError::Grid("operators")
        );
    }
}
