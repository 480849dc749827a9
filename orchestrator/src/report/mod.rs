//! `telestudy report`: the paper's tables from the store's analysis views, through the pure
//! functions of `stats`. Analysed trials only (training never); both Mimic blocks pooled (the
//! views carry the controller, not the block). The JSON form is a contract (ARCHITECTURE.md):
//! one key per table, each a list of flat records; a number the data cannot give is `null`
//! with a `note` saying why.
//!
//! Here: the records ([`Report`]) and their computation ([`report`]). In `paper.rs` the
//! paper's published values, put beside ours by `--paper`; in `render.rs` the forms (text,
//! Markdown, CSV, JSON), every one from the same titled tables; in [`plots`] the figures.

pub mod analysis;
pub(crate) mod paper;
pub mod plots;
pub(crate) mod render;

use planner::{Controller, Task};
use serde::Serialize;
use store::{Store, StoreError};

use analysis::{
    operator_tests, ranking_tests, scope_name, scopes, trial_tests, Family, Measure, Sample,
    Tested, CONTROLLERS, PAIRS,
};
pub use analysis::{RankUnit, Unit};

use crate::planning::model_show::divergence_matrix;
use crate::planning::models::ModelsError;

/// Which p-value the pairwise tests report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Sided {
    /// The default: two-sided.
    #[default]
    Two,
    /// The paper's convention for Table II (half the two-sided p).
    One,
}

#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SuccessRow {
    pub task: String,
    pub controller: String,
    pub n: u32,
    pub successes: u32,
    pub laplace: Option<f64>,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// With `--paper`: the published Table I row.
    pub paper_laplace: Option<f64>,
    pub paper_ci_low: Option<f64>,
    pub paper_ci_high: Option<f64>,
}

/// One test.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TestRow {
    /// The task, the Likert item, the operator-level measure or the criterion the test is for.
    pub subject: String,
    /// "all" or a task, where the subject is not itself the task.
    pub task: String,
    pub test: &'static str,
    /// The compared controllers ("all" and "all" for an omnibus test).
    pub a: String,
    pub b: String,
    /// What one observation is: trial, ranking, operator or evaluator.
    pub unit: Unit,
    /// How many observations the test used.
    pub n_units: usize,
    pub statistic: Option<f64>,
    pub df: Option<f64>,
    pub p: Option<f64>,
    pub sided: Sided,
    pub note: Option<String>,
    /// With `--paper`: the published p (Tables II and IV–VII, as printed there) …
    pub paper_p: Option<f64>,
    /// … and its sidedness: "one" (Table II, reproduced from its counts), "two" (Table IV,
    /// reproduced from Tables I and III) or "unstated" (Tables V–VII).
    pub paper_sided: Option<&'static str>,
}

impl TestRow {
    fn of(t: &Tested, sided: Sided) -> TestRow {
        // Omnibus tests (Friedman) have one tail; so do the rank tests, as the paper ran them.
        let sided = if t.pair.is_none() || t.family == Family::Ranking {
            Sided::Two
        } else {
            sided
        };
        let name = |i: Option<usize>| i.map_or("all", |i| CONTROLLERS[i].name()).to_string();
        TestRow {
            subject: t.subject.clone(),
            task: t.task.clone(),
            test: t.test,
            a: name(t.pair.map(|p| p.0)),
            b: name(t.pair.map(|p| p.1)),
            unit: t.unit,
            n_units: t.n_units,
            statistic: t.result.map(|r| r.statistic),
            df: t.result.map(|r| r.df),
            p: t.result.map(|r| match sided {
                Sided::Two => r.p_two_sided,
                Sided::One => r.p_one_sided,
            }),
            sided,
            note: t.result.is_none().then(|| {
                if t.test == "friedman" {
                    "too little data for a Friedman test".to_string()
                } else {
                    "too little data (or no variation) for this test".to_string()
                }
            }),
            paper_p: None,
            paper_sided: None,
        }
    }
}

/// One operator-level measure of a controller: the mean over operators of each operator's
/// value, with its t interval.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct OperatorRow {
    /// "success" (rate), "log_time" (mean ln s of successes) or a Likert item (mean answer).
    pub measure: String,
    /// "all" or a task.
    pub task: String,
    pub controller: String,
    /// Operators with a value.
    pub operators: usize,
    pub mean: Option<f64>,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct MeanRow {
    /// The task (times) or the item (Likert).
    pub subject: String,
    pub controller: String,
    pub n: usize,
    pub mean: Option<f64>,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    /// Likert: the item's polarity; times: "seconds (geometric mean of successes)".
    pub kind: String,
    /// With `--paper`: the published Table III row.
    pub paper_mean: Option<f64>,
    pub paper_ci_low: Option<f64>,
    pub paper_ci_high: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct RankCountRow {
    pub criterion: String,
    pub task: String,
    pub controller: String,
    pub first: u32,
    pub second: u32,
    pub third: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct DivergenceRow {
    /// "overall" or a task.
    pub scope: String,
    /// KL(hand_p ‖ hand_q).
    pub hand_p: String,
    pub hand_q: String,
    pub kl: f64,
    /// With `--paper`: the published Table VIII value (its models are not ours: the trend
    /// compares, not the numbers).
    pub paper_kl: Option<f64>,
}

/// Every table, one key each (the JSON contract).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub success: Vec<SuccessRow>,
    pub success_tests: Vec<TestRow>,
    pub time: Vec<MeanRow>,
    pub time_tests: Vec<TestRow>,
    pub likert: Vec<MeanRow>,
    pub likert_tests: Vec<TestRow>,
    pub rankings: Vec<RankCountRow>,
    pub ranking_tests: Vec<TestRow>,
    /// The within-subject analysis: each operator's value per controller, summarised …
    pub operators: Vec<OperatorRow>,
    /// … and compared (unit: operator).
    pub operator_tests: Vec<TestRow>,
    pub divergence: Vec<DivergenceRow>,
    /// The unit the rank tests blocked on (their title says it; each row's `unit` too).
    #[serde(skip)]
    pub rank_unit: RankUnit,
    /// The questionnaire's items (key, text), for the readers of the text, Markdown and plots
    /// (not a table: the JSON holds the tables only).
    #[serde(skip)]
    pub items: Vec<(String, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("the divergence matrix")]
    Divergence(#[from] ModelsError),
}

/// The controllers' pairs, in the paper's order.
fn pairs() -> [(Controller, Controller); 3] {
    PAIRS.map(|(a, b)| (CONTROLLERS[a], CONTROLLERS[b]))
}

/// How the report is computed: its p-values' sides and the rank tests' unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReportOptions {
    pub sided: Sided,
    pub rank_unit: RankUnit,
}

/// Every table from `store`.
pub fn report(store: &Store, opts: ReportOptions) -> Result<Report, ReportError> {
    let ranks = store.rank_rows()?;
    let sample = Sample::from_rows(&store.analysed_trial_rows()?, &store.likert_rows()?, &ranks);
    let mut r = tables_of(&sample, opts);
    r.rankings = rank_counts(&ranks);
    let m = divergence_matrix()?;
    let mut divergence = Vec::new();
    for (block, name) in std::iter::once((None, "overall".to_string()))
        .chain(Task::ALL.map(|t| (Some(t), t.name().to_string())))
    {
        for (i, p) in m.hands.iter().enumerate() {
            for (j, q) in m.hands.iter().enumerate() {
                let d = &m.cells[i][j];
                divergence.push(DivergenceRow {
                    scope: name.clone(),
                    hand_p: p.name().to_string(),
                    hand_q: q.name().to_string(),
                    kl: block.map_or(d.overall, |t: Task| d.per_task[t.index()]),
                    paper_kl: None,
                });
            }
        }
    }
    r.divergence = divergence;
    r.items = store
        .likert_items()?
        .into_iter()
        .map(|i| (i.item, i.text))
        .collect();
    Ok(r)
}

/// The first, second and third choices per criterion, scope and controller, of every rank
/// given.
fn rank_counts(ranks: &[store::RankRow]) -> Vec<RankCountRow> {
    let mut criteria: Vec<&str> = Vec::new();
    for r in ranks {
        if !criteria.contains(&r.criterion.as_str()) {
            criteria.push(&r.criterion);
        }
    }
    let mut out = Vec::new();
    for crit in criteria {
        for scope in scopes() {
            let mut counts = [[0u32; 3]; 3];
            for r in ranks
                .iter()
                .filter(|r| r.criterion == crit && scope.is_none_or(|s| s == r.task))
            {
                let Some(ci) = CONTROLLERS.iter().position(|c| *c == r.controller) else {
                    continue;
                };
                if (1..=3).contains(&r.rank) {
                    counts[ci][usize::from(r.rank) - 1] += 1;
                }
            }
            for (ci, c) in CONTROLLERS.iter().enumerate() {
                out.push(RankCountRow {
                    criterion: crit.to_string(),
                    task: scope_name(scope),
                    controller: c.name().to_string(),
                    first: counts[ci][0],
                    second: counts[ci][1],
                    third: counts[ci][2],
                });
            }
        }
    }
    out
}

fn mean_row(
    subject: String,
    c: Controller,
    kind: &str,
    v: &[f64],
    m: Option<stats::Mean>,
) -> MeanRow {
    MeanRow {
        subject,
        controller: c.name().to_string(),
        n: v.len(),
        mean: m.map(|m| m.mean),
        ci_low: m.map(|m| m.ci_low),
        ci_high: m.map(|m| m.ci_high),
        kind: kind.to_string(),
        paper_mean: None,
        paper_ci_low: None,
        paper_ci_high: None,
    }
}

/// The tables that come from the sample (all but the rank counts, the divergence and the
/// items' texts).
fn tables_of(s: &Sample, opts: ReportOptions) -> Report {
    let mut success = Vec::new();
    let mut time = Vec::new();
    for scope in scopes() {
        for (ci, c) in CONTROLLERS.iter().enumerate() {
            let (x, n) = s.operators.iter().fold((0, 0), |(x, n), o| {
                let (a, b) = o.counts(ci, scope);
                (x + a, n + b)
            });
            let p = stats::proportion(x, n);
            success.push(SuccessRow {
                task: scope_name(scope),
                controller: c.name().to_string(),
                n,
                successes: x,
                laplace: p.map(|p| p.laplace),
                ci_low: p.map(|p| p.ci_low),
                ci_high: p.map(|p| p.ci_high),
                paper_laplace: None,
                paper_ci_low: None,
                paper_ci_high: None,
            });
            let t: Vec<f64> = s
                .operators
                .iter()
                .flat_map(|o| o.times(ci, scope))
                .collect();
            time.push(mean_row(
                scope_name(scope),
                *c,
                "seconds (geometric mean of successes)",
                &t,
                stats::geometric_mean_ci(&t),
            ));
        }
    }
    let mut likert = Vec::new();
    for (item, (key, pol)) in s.items.iter().enumerate() {
        for (ci, c) in CONTROLLERS.iter().enumerate() {
            let v: Vec<f64> = s
                .operators
                .iter()
                .flat_map(|o| o.answers[item][ci].iter().copied())
                .collect();
            likert.push(mean_row(
                key.clone(),
                *c,
                pol.name(),
                &v,
                stats::mean_ci(&v),
            ));
        }
    }
    let mut operators = Vec::new();
    for m in Measure::all(s) {
        for (ci, c) in CONTROLLERS.iter().enumerate() {
            let v: Vec<f64> = s.operators.iter().filter_map(|o| o.value(m, ci)).collect();
            let mc = stats::mean_ci(&v);
            operators.push(OperatorRow {
                measure: m.subject(s),
                task: m.task(),
                controller: c.name().to_string(),
                operators: v.len(),
                mean: mc.map(|m| m.mean),
                ci_low: mc.map(|m| m.ci_low),
                ci_high: mc.map(|m| m.ci_high),
            });
        }
    }
    let rows = |tests: &[Tested], family: &dyn Fn(Family) -> bool| -> Vec<TestRow> {
        tests
            .iter()
            .filter(|t| family(t.family))
            .map(|t| TestRow::of(t, opts.sided))
            .collect()
    };
    let trial = trial_tests(s);
    Report {
        success,
        success_tests: rows(&trial, &|f| f == Family::Success),
        time,
        time_tests: rows(&trial, &|f| f == Family::Time),
        likert,
        likert_tests: rows(&trial, &|f| f == Family::Likert),
        rankings: Vec::new(),
        ranking_tests: rows(&ranking_tests(s, opts.rank_unit), &|_| true),
        operators,
        operator_tests: rows(&operator_tests(s), &|_| true),
        divergence: Vec::new(),
        rank_unit: opts.rank_unit,
        items: Vec::new(),
    }
}
