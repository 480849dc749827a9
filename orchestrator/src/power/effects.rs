//! The effects a power simulation draws studies from, and the design it draws them in: from a
//! pilot's data (its [`Sample`], as the report groups it) or from the paper's published
//! Tables I, III and V–VII.
//!
//! The model (ARCHITECTURE.md, "Power"): every operator measure is a latent standard normal per
//! observation, `z = √ρₒ·η + √ρ_g·ζ_c + √(1−ρₒ−ρ_g)·ε`, with η the operator's own effect
//! (shared by all its trials, of every controller), ζ_c the operator's effect under controller c
//! (the operator × controller interaction: what the within-subject tests see) and ε the trial's
//! own. A trial succeeds when z < Φ⁻¹(π) (its cell's success rate π: marginal rates are the
//! source's exactly); a success's log time is μ + σ·z' (a second latent of the same form); an
//! answer is the category its latent falls in between the cell's thresholds Φ⁻¹(F(k)) (F the
//! source's cumulative answer distribution), the operator's effects signed by the item's
//! polarity. A bystander's ranking orders utilities `μ_c + v_c + ε_c` (Thurstone's case V, ε
//! standard normal per set and controller, v ~ N(0, σ_v²) the evaluator's own taste per
//! controller, shared by all its sets).

use planner::{Controller, Task};
use serde::Serialize;
use store::Polarity;

use crate::report::analysis::{Sample, CONTROLLERS, PAIRS};

/// Shares of a measure's latent variance: the operator's own, and the operator × controller's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Shares {
    pub operator: f64,
    pub operator_controller: f64,
}

impl Shares {
    /// `icc` between operators, half of it shared by the controllers, half not.
    pub fn split(icc: f64) -> Shares {
        Shares {
            operator: icc / 2.0,
            operator_controller: icc / 2.0,
        }
    }
}

/// One Likert item's answer distributions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ItemEffect {
    pub key: String,
    pub polarity: Polarity,
    /// Per controller, the source's cumulative answer distribution P(answer ≤ k), k = 1 …
    /// points − 1 (`None`: no answers in the source, none drawn) …
    pub cumulative: [Option<Vec<f64>>; 3],
    /// … and the latent thresholds Φ⁻¹ of it (±∞ for a category never used: not in the JSON,
    /// which has no infinities).
    #[serde(skip)]
    pub thresholds: [Option<Vec<f64>>; 3],
}

/// One ranking criterion's utilities.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CriterionEffect {
    pub criterion: String,
    /// `[task index][controller]`, utility units (the per-set noise has variance 1).
    pub utility: [[f64; 3]; 3],
    /// The between-evaluator standard deviation of a controller's utility.
    pub sigma_v: f64,
}

/// Everything a simulated study is drawn from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Effects {
    /// Where the numbers come from.
    pub source: String,
    /// `[controller][task index]`: the success rate (`None`: no trials in the source, none
    /// drawn).
    pub success: [[Option<f64>; 3]; 3],
    /// `[controller][task index]`: mean and SD of the log completion time (ln s) of successes.
    pub log_time: [[(f64, f64); 3]; 3],
    pub success_shares: Shares,
    pub time_shares: Shares,
    pub likert: Vec<ItemEffect>,
    pub likert_shares: Shares,
    pub ranks: Vec<CriterionEffect>,
    /// What had to be assumed, said where the numbers are printed.
    pub assumptions: Vec<String>,
}

/// The design a study is drawn in: the protocol's, analysed trials only.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Design {
    /// Analysed trials per operator, controller ([`CONTROLLERS`]) and task: trials per task
    /// times the controller's blocks (Mimic's two).
    pub trials: [u32; 3],
    /// The protocol's tasks (the others get no trials and no sets).
    pub tasks: Vec<Task>,
    /// Sets per task each evaluator ranks.
    pub sets_per_task: u32,
}

impl Design {
    pub fn of(p: &study::protocol::Protocol) -> Design {
        let blocks = |c: Controller| p.design.blocks.iter().filter(|b| **b == c).count() as u32;
        Design {
            trials: CONTROLLERS.map(|c| blocks(c) * p.design.trials_per_task),
            tasks: p.design.tasks.clone(),
            sets_per_task: p.bystanders.sets_per_task,
        }
    }

    pub fn has(&self, t: usize) -> bool {
        self.tasks.iter().any(|x| x.index() == t)
    }
}

/// The mean and the sample variance of `v` (`None` below two values).
fn mean_var(v: &[f64]) -> Option<(f64, f64)> {
    stats::mean_sd(v).map(|(m, s)| (m, s * s))
}

/// One observation of a measure: operator, controller, cell (task or item), value.
type Obs = (usize, usize, usize, f64);

/// The shares of between-operator variance of `obs` by moments: σ_e² the pooled variance within
/// (operator, controller, cell); per operator and controller the mean residual from the cell
/// means, R_ic; σₒ² the mean covariance across operators of R_ic and R_ic' (c ≠ c'); σ_g² the
/// mean variance of R_ic less σₒ² and σ_e²'s share of it. Negative estimates are 0. On the
/// observed scale: for 0/1 outcomes see [`latent_of_binary`]; for answers on 7 points it is
/// used for the latent scale as it is (it understates that a little).
fn shares(obs: &[Obs], operators: usize) -> Shares {
    let cells = obs.iter().map(|o| o.2).max().map_or(0, |m| m + 1);
    let mut cell_sum = vec![[(0.0, 0usize); 3]; cells];
    for &(_, c, k, y) in obs {
        cell_sum[k][c].0 += y;
        cell_sum[k][c].1 += 1;
    }
    let cell_mean = |c: usize, k: usize| cell_sum[k][c].0 / cell_sum[k][c].1.max(1) as f64;
    // Within (operator, controller, cell).
    let mut within: std::collections::BTreeMap<(usize, usize, usize), Vec<f64>> =
        std::collections::BTreeMap::new();
    let mut resid = vec![[(0.0, 0usize); 3]; operators];
    for &(i, c, k, y) in obs {
        within.entry((i, c, k)).or_default().push(y);
        resid[i][c].0 += y - cell_mean(c, k);
        resid[i][c].1 += 1;
    }
    let (mut ss, mut df) = (0.0, 0usize);
    for v in within.values() {
        if let Some((_, var)) = mean_var(v) {
            ss += var * (v.len() - 1) as f64;
            df += v.len() - 1;
        }
    }
    let e2 = if df > 0 { ss / df as f64 } else { 0.0 };
    let r = |i: usize, c: usize| (resid[i][c].1 > 0).then(|| resid[i][c].0 / resid[i][c].1 as f64);
    let mut covs = Vec::new();
    for (a, b) in PAIRS {
        let (x, y): (Vec<f64>, Vec<f64>) =
            (0..operators).filter_map(|i| r(i, a).zip(r(i, b))).unzip();
        if x.len() >= 2 {
            let (mx, my) = (
                x.iter().sum::<f64>() / x.len() as f64,
                y.iter().sum::<f64>() / y.len() as f64,
            );
            let cov = x
                .iter()
                .zip(&y)
                .map(|(p, q)| (p - mx) * (q - my))
                .sum::<f64>()
                / (x.len() - 1) as f64;
            covs.push(cov);
        }
    }
    let mut vars = Vec::new();
    let mut inv_n = Vec::new();
    for c in 0..3 {
        let v: Vec<f64> = (0..operators).filter_map(|i| r(i, c)).collect();
        if let Some((_, var)) = mean_var(&v) {
            vars.push(var);
        }
        inv_n.extend(
            resid
                .iter()
                .filter(|r| r[c].1 > 0)
                .map(|r| 1.0 / r[c].1 as f64),
        );
    }
    let avg = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let o2 = avg(&covs).max(0.0);
    let g2 = (avg(&vars) - o2 - e2 * avg(&inv_n)).max(0.0);
    let total = o2 + g2 + e2;
    if total <= 0.0 {
        return Shares::default();
    }
    Shares {
        operator: o2 / total,
        operator_controller: g2 / total,
    }
}

/// Observed-scale shares of 0/1 outcomes on the probit scale the draws use: two trials of one
/// operator covary by φ(Φ⁻¹(π))²·ρ on the observed scale (to first order in the latent share
/// ρ), of a variance π(1 − π); so ρ ≈ ρ_observed·π(1 − π)/φ(Φ⁻¹(π))², averaged over the
/// observations' cells. The two shares keep their ratio and sum to at most 0.9.
fn latent_of_binary(s: Shares, obs: &[Obs], rates: &[[Option<f64>; 3]; 3]) -> Shares {
    let phi = |z: f64| (-z * z / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let factors: Vec<f64> = obs
        .iter()
        .filter_map(|&(_, c, t, _)| rates[c][t])
        .filter(|p| *p > 0.0 && *p < 1.0)
        .map(|p| p * (1.0 - p) / phi(stats::normal_quantile(p)).powi(2))
        .collect();
    if factors.is_empty() {
        return s;
    }
    let f = factors.iter().sum::<f64>() / factors.len() as f64;
    let (o, g) = (s.operator * f, s.operator_controller * f);
    let cap = if o + g > 0.9 { 0.9 / (o + g) } else { 1.0 };
    Shares {
        operator: o * cap,
        operator_controller: g * cap,
    }
}

/// Φ⁻¹ of the proportion `q` of `n`, kept off 0 and 1 by half an observation.
fn probit(q: f64, n: f64) -> f64 {
    let lo = 0.5 / n.max(1.0);
    stats::normal_quantile(q.clamp(lo, 1.0 - lo))
}

/// Each controller's utility from the pairwise proportions `above[c][d]` (c ranked above d):
/// μ_c − μ_d = √(2(1 + σ_v²))·Φ⁻¹(p_cd), least squares with Σμ = 0.
fn utilities(above: &[[f64; 3]; 3], n: f64, sigma_v: f64) -> [f64; 3] {
    let scale = (2.0 * (1.0 + sigma_v * sigma_v)).sqrt();
    let delta = |c: usize, d: usize| scale * probit(above[c][d] / n.max(1.0), n);
    [0, 1, 2].map(|c| (0..3).filter(|d| *d != c).map(|d| delta(c, d)).sum::<f64>() / 3.0)
}

impl Effects {
    /// The effects a pilot shows: its success rates and log times per controller and task, its
    /// answer distributions per item and controller, its rank preferences per criterion and
    /// task; the between-operator and between-evaluator shares by moments. `icc` replaces the
    /// operators' estimated shares and the evaluators' σ_v.
    pub fn from_pilot(s: &Sample, icc: Option<f64>, points: u8) -> Effects {
        let mut assumptions = Vec::new();
        let n_ops = s.operators.len();
        let mut success = [[None; 3]; 3];
        let mut log_time = [[(0.0, 0.0); 3]; 3];
        let mut all_logs = Vec::new();
        let mut success_obs = Vec::new();
        let mut time_obs = Vec::new();
        for (i, o) in s.operators.iter().enumerate() {
            for c in 0..3 {
                for t in 0..3 {
                    let cell = &o.cells[c][t];
                    for k in 0..cell.trials {
                        success_obs.push((i, c, t, f64::from(u8::from(k < cell.successes))));
                    }
                    for x in cell.times.iter().filter(|x| x.is_finite() && **x > 0.0) {
                        time_obs.push((i, c, t, x.ln()));
                        all_logs.push(x.ln());
                    }
                }
            }
        }
        let pooled = mean_var(&all_logs).map_or_else(
            || {
                assumptions.push(
                    "fewer than 2 timed successes in the whole pilot: log times of mean 3 (20 s) and SD 0.4"
                        .into(),
                );
                (3.0, 0.4)
            },
            |(m, v)| (m, v.sqrt()),
        );
        for c in 0..3 {
            for t in 0..3 {
                let (x, n) = s.operators.iter().fold((0, 0), |(x, n), o| {
                    (x + o.cells[c][t].successes, n + o.cells[c][t].trials)
                });
                if n > 0 {
                    success[c][t] = Some(f64::from(x) / f64::from(n));
                }
                let logs: Vec<f64> = time_obs
                    .iter()
                    .filter(|o| o.1 == c && o.2 == t)
                    .map(|o| o.3)
                    .collect();
                log_time[c][t] = match mean_var(&logs) {
                    Some((m, v)) => (m, v.sqrt()),
                    None => {
                        if x > 0 {
                            assumptions.push(format!(
                                "{} {}: fewer than 2 timed successes, the pilot's pooled log-time mean and SD",
                                CONTROLLERS[c].name(),
                                Task::ALL[t].name()
                            ));
                        }
                        pooled
                    }
                };
            }
        }
        let mut likert = Vec::new();
        let mut likert_obs = Vec::new();
        for (j, (key, polarity)) in s.items.iter().enumerate() {
            let mut cumulative: [Option<Vec<f64>>; 3] = [None, None, None];
            for (c, cum_c) in cumulative.iter_mut().enumerate() {
                let mut counts = vec![0usize; usize::from(points)];
                for (i, o) in s.operators.iter().enumerate() {
                    for a in &o.answers[j][c] {
                        let k = (*a as usize).clamp(1, usize::from(points)) - 1;
                        counts[k] += 1;
                        let oriented = match polarity {
                            Polarity::Positive => *a,
                            Polarity::Negative => f64::from(points) + 1.0 - a,
                        };
                        likert_obs.push((i, c, j, oriented));
                    }
                }
                let n: usize = counts.iter().sum();
                if n > 0 {
                    let mut cum = 0usize;
                    *cum_c = Some(
                        counts[..counts.len() - 1]
                            .iter()
                            .map(|k| {
                                cum += k;
                                cum as f64 / n as f64
                            })
                            .collect(),
                    );
                }
            }
            let thresholds = cumulative.each_ref().map(|f| {
                f.as_ref()
                    .map(|f| f.iter().map(|p| stats::normal_quantile(*p)).collect())
            });
            likert.push(ItemEffect {
                key: key.clone(),
                polarity: *polarity,
                cumulative,
                thresholds,
            });
        }
        let (success_shares, time_shares, likert_shares) = match icc {
            Some(r) => (Shares::split(r), Shares::split(r), Shares::split(r)),
            None if n_ops < 3 => {
                assumptions.push(format!(
                    "{n_ops} operators: too few to estimate their spread (0 here); give --icc"
                ));
                (Shares::default(), Shares::default(), Shares::default())
            }
            None => (
                latent_of_binary(shares(&success_obs, n_ops), &success_obs, &success),
                shares(&time_obs, n_ops),
                shares(&likert_obs, n_ops),
            ),
        };
        let mut ranks = Vec::new();
        let few_evaluators = s.evaluators.len() < 3;
        if icc.is_none() && few_evaluators && !s.criteria.is_empty() {
            assumptions.push(format!(
                "{} evaluators: too few to estimate their spread (0 here); give --icc",
                s.evaluators.len()
            ));
        }
        for (k, criterion) in s.criteria.iter().enumerate() {
            let sigma_v = match icc {
                Some(r) => (r / (1.0 - r)).sqrt(),
                None if few_evaluators => 0.0,
                None => evaluator_sd(s, k),
            };
            let mut utility = [[0.0; 3]; 3];
            for (t, u) in utility.iter_mut().enumerate() {
                let mut above = [[0.0; 3]; 3];
                let mut n = 0.0;
                for e in &s.evaluators {
                    for r in &e.rankings[k][t] {
                        n += 1.0;
                        for c in 0..3 {
                            for d in 0..3 {
                                if r[c] < r[d] {
                                    above[c][d] += 1.0;
                                }
                            }
                        }
                    }
                }
                if n > 0.0 {
                    *u = utilities(&above, n, sigma_v);
                }
            }
            ranks.push(CriterionEffect {
                criterion: criterion.clone(),
                utility,
                sigma_v,
            });
        }
        if let Some(r) = icc {
            assumptions.push(format!(
                "--icc {r}: the operators' and evaluators' share of variance, not the pilot's"
            ));
        }
        Effects {
            source: format!(
                "pilot: {} operators, {} evaluators",
                n_ops,
                s.evaluators.len()
            ),
            success,
            log_time,
            success_shares,
            time_shares,
            likert,
            likert_shares,
            ranks,
            assumptions,
        }
    }

    /// The effects the paper publishes: Table I's success rates (its counts: Mimic 60 trials a
    /// task, the others 30), Table III's geometric means and intervals (the SD of the log times
    /// from the interval and the successes), and utilities that give Tables V–VII's per-task
    /// LSD p at 20 evaluators of 18 sets a task. The paper publishes no between-operator or
    /// between-evaluator spread, and no Likert means: `icc` is assumed, the Likert tests are
    /// left out.
    pub fn paper(icc: f64) -> Effects {
        let mut success = [[None; 3]; 3];
        let mut log_time = [[(0.0, 0.0); 3]; 3];
        for (task, rates) in super::super::report::paper::table_i() {
            let Some(t) = Task::parse(task) else { continue };
            for c in 0..3 {
                let n = if c == 0 { 60.0 } else { 30.0 };
                let x = (rates[c] * (n + 2.0) - 1.0).round();
                success[c][t.index()] = Some(x / n);
                let (gm, lo, hi) = super::super::report::paper::table_iii(task, c);
                let q = stats::student_t_quantile(0.975, x - 1.0).unwrap_or(2.0);
                log_time[c][t.index()] = (gm.ln(), (hi / lo).ln() / (2.0 * q) * x.sqrt());
            }
        }
        let sigma_v = (icc / (1.0 - icc)).sqrt();
        let mut ranks = Vec::new();
        for (criterion, rows) in super::super::report::paper::tables_v_vii() {
            let mut utility = [[0.0; 3]; 3];
            for (task, p) in rows.iter() {
                let Some(t) = Task::parse(task) else { continue };
                utility[t.index()] = calibrate(criterion, *p, sigma_v, 20, 18);
            }
            ranks.push(CriterionEffect {
                criterion: criterion.to_string(),
                utility,
                sigma_v,
            });
        }
        Effects {
            source: "the paper: Tables I, III and V-VII (5 operators, 20 evaluators)".into(),
            success,
            log_time,
            success_shares: Shares::split(icc),
            time_shares: Shares::split(icc),
            likert: Vec::new(),
            likert_shares: Shares::default(),
            ranks,
            assumptions: vec![
                format!(
                    "--icc {icc}: the paper publishes no spread between operators or evaluators; \
                     half of the operators' share is shared by the controllers"
                ),
                "the paper publishes no Likert means: no Likert tests".into(),
                "rank orders per criterion as the paper describes them: task completion and \
                 preference intent, knitro, mimic; following mimic, knitro, intent"
                    .into(),
                "Tables V-VII's p read as two-sided evaluator-level LSD p (the paper does not say)"
                    .into(),
            ],
        }
    }
}

/// The variance across evaluators of q = Φ((δ + w)/√2), w ~ N(0, 2σ²), δ such that the mean
/// of q is `mean`: an evaluator's chance of ranking c above d when its own tastes differ by w.
fn spread_of_q(mean: f64, sigma: f64) -> f64 {
    if sigma <= 0.0 {
        return 0.0;
    }
    let delta = (2.0 + 2.0 * sigma * sigma).sqrt() * stats::normal_quantile(mean);
    let sd_w = std::f64::consts::SQRT_2 * sigma;
    // The trapezoid rule over ±8 SD of w.
    let steps = 400;
    let (mut m1, mut m2, mut wsum) = (0.0, 0.0, 0.0);
    for i in 0..=steps {
        let x = -8.0 + 16.0 * f64::from(i) / f64::from(steps);
        let weight = (-x * x / 2.0).exp() * if i == 0 || i == steps { 0.5 } else { 1.0 };
        let q = stats::normal_cdf((delta + sd_w * x) / std::f64::consts::SQRT_2);
        m1 += weight * q;
        m2 += weight * q * q;
        wsum += weight;
    }
    let (m1, m2) = (m1 / wsum, m2 / wsum);
    (m2 - m1 * m1).max(0.0)
}

/// The evaluators' σ_v for criterion `k`, by moments on the proportion scale: per task and
/// pair, the variance across evaluators of their own share of rankings with c above d, less its
/// binomial part (E[q̂(1 − q̂)]/(n − 1)), is the spread of their true shares; the σ_v whose
/// model gives that spread at the observed mean share ([`spread_of_q`], bisection); the mean
/// of σ_v² over tasks and pairs.
fn evaluator_sd(s: &Sample, k: usize) -> f64 {
    let mut est = Vec::new();
    for t in 0..3 {
        for (c, d) in PAIRS {
            let mut q = Vec::new();
            let mut binomial = Vec::new();
            for e in &s.evaluators {
                let r = &e.rankings[k][t];
                if r.len() < 2 {
                    continue;
                }
                let n = r.len() as f64;
                let x = r.iter().filter(|x| x[c] < x[d]).count() as f64 / n;
                q.push(x);
                binomial.push(x * (1.0 - x) / (n - 1.0));
            }
            let Some((mean, var)) = mean_var(&q) else {
                continue;
            };
            let target = var - binomial.iter().sum::<f64>() / binomial.len() as f64;
            // A mean share of 0 or 1 says nothing about the spread.
            if !(mean > 0.0 && mean < 1.0) {
                continue;
            }
            if target <= 0.0 {
                est.push(0.0);
                continue;
            }
            let (mut lo, mut hi) = (0.0, 6.0);
            if spread_of_q(mean, hi) < target {
                est.push(hi * hi);
                continue;
            }
            for _ in 0..50 {
                let mid = (lo + hi) / 2.0;
                if spread_of_q(mean, mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let sigma: f64 = (lo + hi) / 2.0;
            est.push(sigma * sigma);
        }
    }
    if est.is_empty() {
        return 0.0;
    }
    (est.iter().sum::<f64>() / est.len() as f64).sqrt()
}

/// The order the paper describes per criterion, best first, as indices into [`CONTROLLERS`].
fn paper_order(criterion: &str) -> [usize; 3] {
    match criterion {
        "following" => [0, 1, 2],
        _ => [2, 1, 0],
    }
}

/// Utilities that make the evaluator-level LSD statistics at `b` evaluators of `m` sets what
/// the paper's p (intent–mimic, intent–knitro, mimic–knitro) say, in the paper's order. An
/// evaluator's ranking of its mean ranks is taken as Thurstone's with noise s² = 2(σ_v² + 1/m)
/// per difference; then E[rᶜ] = 1 + Σ_d Φ((μ_d − μ_c)/s) and the LSD t of (c, d) is
/// √(b−1)·(E rᶜ − E r_d)/√(14 − Σ E[r]²). Least squares over a grid, then a finer one.
pub fn calibrate(criterion: &str, p: [f64; 3], sigma_v: f64, b: u32, m: u32) -> [f64; 3] {
    let df = f64::from((b - 1) * 2);
    let order = paper_order(criterion);
    let pos = |c: usize| order.iter().position(|x| *x == c).unwrap_or(0);
    // Signed targets for (intent, mimic), (intent, knitro), (mimic, knitro): R_c − R_d > 0
    // when c comes after d.
    let pairs = [(2usize, 0usize), (2, 1), (0, 1)];
    let target: Vec<f64> = pairs
        .iter()
        .zip(p)
        .map(|(&(c, d), p)| {
            let t = stats::student_t_quantile(1.0 - p / 2.0, df).unwrap_or(0.0);
            if pos(c) > pos(d) {
                t
            } else {
                -t
            }
        })
        .collect();
    let s = (2.0 * (sigma_v * sigma_v + 1.0 / f64::from(m.max(1)))).sqrt();
    let model = |mu: [f64; 3]| -> f64 {
        let er = [0, 1, 2].map(|c| {
            1.0 + (0..3)
                .filter(|d| *d != c)
                .map(|d| stats::normal_cdf((mu[d] - mu[c]) / s))
                .sum::<f64>()
        });
        let spread = (14.0 - er.iter().map(|r| r * r).sum::<f64>()).max(1e-12);
        pairs
            .iter()
            .zip(&target)
            .map(|(&(c, d), t)| {
                let got = (f64::from(b) - 1.0).sqrt() * (er[c] - er[d]) / spread.sqrt();
                (got - t).powi(2)
            })
            .sum()
    };
    // μ_mimic = 0; search μ_knitro, μ_intent.
    let (mut best, mut err) = ([0.0; 3], f64::INFINITY);
    let mut centre = (0.0, 0.0);
    for (half, steps) in [(4.0, 160), (0.1, 100)] {
        let step = 2.0 * half / f64::from(steps);
        let (ck, ci) = centre;
        for i in 0..=steps {
            for j in 0..=steps {
                let mu = [
                    0.0,
                    ck - half + step * f64::from(i),
                    ci - half + step * f64::from(j),
                ];
                let e = model(mu);
                if e < err {
                    (best, err) = (mu, e);
                }
            }
        }
        centre = (best[1], best[2]);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_are_zero_without_operator_effects_and_found_with_them() {
        // Identical operators: residuals have no operator structure.
        let mut obs = Vec::new();
        for i in 0..6 {
            for c in 0..3 {
                for k in 0..10 {
                    obs.push((i, c, 0, f64::from(k % 2)));
                }
            }
        }
        let s = shares(&obs, 6);
        assert_eq!(s, Shares::default());
        // Each operator shifted by its own constant across controllers: all of the
        // between-operator variance is shared.
        let obs: Vec<Obs> = obs
            .iter()
            .map(|&(i, c, k, y)| (i, c, k, y + i as f64))
            .collect();
        let s = shares(&obs, 6);
        assert!(s.operator > 0.8 && s.operator_controller < 0.05, "{s:?}");
    }

    #[test]
    fn the_spreads_of_a_large_drawn_pilot_come_back() {
        use crate::power::draw::{evaluators, operators, Gauss};
        let mut e = Effects::paper(0.2);
        e.success_shares = Shares::split(0.3);
        let d = Design::of(&study::protocol::Protocol::paper());
        let mut g = Gauss::new(9);
        let pilot = Effects::from_pilot(&operators(&e, &d, 600, &mut g), None, 7);
        // Latent 0.15 + 0.15, back within a few hundredths (the first-order scaling).
        let s = pilot.success_shares;
        assert!((s.operator - 0.15).abs() < 0.05, "{s:?}");
        assert!((s.operator_controller - 0.15).abs() < 0.05, "{s:?}");
        // σ_v 0.5 under the paper's strong rank preferences.
        let pilot = Effects::from_pilot(&evaluators(&e, &d, 600, &mut g), None, 7);
        for r in &pilot.ranks {
            assert!(
                (r.sigma_v - 0.5).abs() < 0.08,
                "{}: {}",
                r.criterion,
                r.sigma_v
            );
        }
    }

    #[test]
    fn the_papers_success_rates_and_log_time_spreads_come_back_from_its_tables() {
        let e = Effects::paper(0.2);
        // Table I: handover Mimic 27 of 60, KNITRO 24 of 30.
        assert_eq!(e.success[0][Task::Handover.index()], Some(27.0 / 60.0));
        assert_eq!(e.success[1][Task::Handover.index()], Some(24.0 / 30.0));
        // Table III, use, Mimic: ln 24.31; the SD its interval and 28 successes imply, 0.37.
        let (m, sd) = e.log_time[0][Task::Use.index()];
        assert!((m - 24.31f64.ln()).abs() < 1e-12);
        assert!((sd - 0.370).abs() < 0.005, "{sd}");
        assert!(e.likert.is_empty());
        assert_eq!(e.ranks.len(), 3);
    }

    #[test]
    fn calibrated_utilities_follow_the_papers_order() {
        // Task completion, use: intent first, then knitro, then mimic.
        let mu = calibrate("task_completion", [5.12e-4, 2.45e-1, 2.07e-2], 0.5, 20, 18);
        assert!(mu[2] > mu[1] && mu[1] > mu[0], "{mu:?}");
        let mu = calibrate("following", [0.0015, 0.7360, 0.0622], 0.5, 20, 18);
        assert!(mu[0] > mu[1] && mu[1] > mu[2], "{mu:?}");
    }
}
