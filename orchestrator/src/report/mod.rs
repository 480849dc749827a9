//! `telestudy report`: the paper's tables from the store's analysis views, through the pure
//! functions of `stats`. Analysed trials only (training never); both Mimic blocks pooled (the
//! views carry the controller, not the block). The JSON form is a contract (ARCHITECTURE.md):
//! one key per table, each a list of flat records; a number the data cannot give is `null`
//! with a `note` saying why.
//!
//! Here: the records ([`Report`]) and their computation ([`report`]). In `paper.rs` the
//! paper's published values, put beside ours by `--paper`; in `render.rs` the forms (text,
//! Markdown, CSV, JSON), every one from the same titled tables; in [`plots`] the figures.

mod paper;
pub mod plots;
mod render;

use std::collections::BTreeMap;

use planner::{Controller, Task};
use serde::Serialize;
use store::{Polarity, Store, StoreError};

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

/// One pairwise test.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TestRow {
    /// The task, the Likert item or the criterion the test is for.
    pub subject: String,
    /// "all" or a task, where the subject is not itself the task.
    pub task: String,
    pub test: &'static str,
    pub a: String,
    pub b: String,
    pub statistic: Option<f64>,
    pub df: Option<f64>,
    pub p: Option<f64>,
    pub sided: Sided,
    pub note: Option<String>,
    /// With `--paper`: the published p (Tables II and IV, as printed there).
    pub paper_p: Option<f64>,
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
    pub divergence: Vec<DivergenceRow>,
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

/// The controllers in the paper's order.
const CONTROLLERS: [Controller; 3] = [Controller::Mimic, Controller::Knitro, Controller::Intent];

fn pairs() -> [(Controller, Controller); 3] {
    [
        (Controller::Mimic, Controller::Knitro),
        (Controller::Mimic, Controller::Intent),
        (Controller::Knitro, Controller::Intent),
    ]
}

fn scopes() -> Vec<Option<Task>> {
    Task::ALL.iter().copied().map(Some).chain([None]).collect()
}

fn scope_name(t: Option<Task>) -> String {
    t.map_or("all".to_string(), |t| t.name().to_string())
}

fn test_row(
    subject: String,
    task: String,
    test: &'static str,
    (a, b): (Controller, Controller),
    t: Option<stats::Test>,
    sided: Sided,
) -> TestRow {
    TestRow {
        subject,
        task,
        test,
        a: a.name().to_string(),
        b: b.name().to_string(),
        statistic: t.map(|t| t.statistic),
        df: t.map(|t| t.df),
        p: t.map(|t| match sided {
            Sided::Two => t.p_two_sided,
            Sided::One => t.p_one_sided,
        }),
        sided,
        note: t
            .is_none()
            .then(|| "too little data (or no variation) for this test".to_string()),
        paper_p: None,
    }
}

/// Every table from `store`.
pub fn report(store: &Store, sided: Sided) -> Result<Report, ReportError> {
    let trials = store.analysed_trial_rows()?;
    let mut success = Vec::new();
    let mut success_tests = Vec::new();
    let mut time = Vec::new();
    let mut time_tests = Vec::new();
    for scope in scopes() {
        let of = |c: Controller| {
            trials
                .iter()
                .filter(move |t| t.controller == c && scope.is_none_or(|s| s == t.task))
        };
        let counts = |c: Controller| {
            let n = of(c).count() as u32;
            let x = of(c).filter(|t| t.success).count() as u32;
            (x, n)
        };
        let times = |c: Controller| -> Vec<f64> {
            of(c)
                .filter(|t| t.success)
                .filter_map(|t| t.completion_s)
                .collect()
        };
        for c in CONTROLLERS {
            let (x, n) = counts(c);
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
            let t = times(c);
            let g = stats::geometric_mean_ci(&t);
            time.push(MeanRow {
                subject: scope_name(scope),
                controller: c.name().to_string(),
                n: t.len(),
                mean: g.map(|g| g.mean),
                ci_low: g.map(|g| g.ci_low),
                ci_high: g.map(|g| g.ci_high),
                kind: "seconds (geometric mean of successes)".into(),
                paper_mean: None,
                paper_ci_low: None,
                paper_ci_high: None,
            });
        }
        for (a, b) in pairs() {
            let ((xa, na), (xb, nb)) = (counts(a), counts(b));
            success_tests.push(test_row(
                scope_name(scope),
                scope_name(scope),
                "n-1 chi-squared",
                (a, b),
                stats::n_minus_one_chi2(xa, na, xb, nb),
                sided,
            ));
            time_tests.push(test_row(
                scope_name(scope),
                scope_name(scope),
                "welch t on log times",
                (a, b),
                stats::log_time_t(&times(a), &times(b)),
                sided,
            ));
        }
    }
    // Likert, per item (negative items as answered, marked), all tasks.
    let answers = store.likert_rows()?;
    let mut items: Vec<(String, Polarity)> = Vec::new();
    for a in &answers {
        if !items.iter().any(|(i, _)| *i == a.item) {
            items.push((a.item.clone(), a.polarity));
        }
    }
    let mut likert = Vec::new();
    let mut likert_tests = Vec::new();
    for (item, pol) in &items {
        let values = |c: Controller| -> Vec<f64> {
            answers
                .iter()
                .filter(|a| a.controller == c && a.item == *item)
                .map(|a| f64::from(a.value))
                .collect()
        };
        for c in CONTROLLERS {
            let v = values(c);
            let m = stats::mean_ci(&v);
            likert.push(MeanRow {
                subject: item.clone(),
                controller: c.name().to_string(),
                n: v.len(),
                mean: m.map(|m| m.mean),
                ci_low: m.map(|m| m.ci_low),
                ci_high: m.map(|m| m.ci_high),
                kind: pol.name().to_string(),
                paper_mean: None,
                paper_ci_low: None,
                paper_ci_high: None,
            });
        }
        for pair in pairs() {
            likert_tests.push(test_row(
                item.clone(),
                "all".into(),
                "welch t",
                pair,
                stats::welch_t(&values(pair.0), &values(pair.1)),
                sided,
            ));
        }
    }
    // Rankings: counts of first/second/third choices, Friedman over (evaluator, set) blocks,
    // Fisher's LSD on rank sums.
    let ranks = store.rank_rows()?;
    let mut criteria: Vec<String> = Vec::new();
    for r in &ranks {
        if !criteria.contains(&r.criterion) {
            criteria.push(r.criterion.clone());
        }
    }
    let mut rankings = Vec::new();
    let mut ranking_tests = Vec::new();
    for crit in &criteria {
        for scope in scopes() {
            let mut blocks: BTreeMap<(&str, i64), [Option<f64>; 3]> = BTreeMap::new();
            let mut counts = [[0u32; 3]; 3];
            for r in ranks
                .iter()
                .filter(|r| r.criterion == *crit && scope.is_none_or(|s| s == r.task))
            {
                let Some(ci) = CONTROLLERS.iter().position(|c| *c == r.controller) else {
                    continue;
                };
                if (1..=3).contains(&r.rank) {
                    counts[ci][usize::from(r.rank) - 1] += 1;
                }
                blocks.entry((&r.evaluator, r.set_id)).or_default()[ci] = Some(f64::from(r.rank));
            }
            for (ci, c) in CONTROLLERS.iter().enumerate() {
                rankings.push(RankCountRow {
                    criterion: crit.clone(),
                    task: scope_name(scope),
                    controller: c.name().to_string(),
                    first: counts[ci][0],
                    second: counts[ci][1],
                    third: counts[ci][2],
                });
            }
            let full: Vec<Vec<f64>> = blocks
                .values()
                .filter_map(|b| b.iter().copied().collect::<Option<Vec<f64>>>())
                .collect();
            let f = stats::friedman(&full);
            ranking_tests.push(TestRow {
                subject: crit.clone(),
                task: scope_name(scope),
                test: "friedman",
                a: "all".into(),
                b: "all".into(),
                statistic: f.as_ref().map(|f| f.test.statistic),
                df: f.as_ref().map(|f| f.test.df),
                p: f.as_ref().map(|f| f.test.p_two_sided),
                sided: Sided::Two,
                note: f
                    .is_none()
                    .then(|| "too little data for a Friedman test".into()),
                paper_p: None,
            });
            for pair in pairs().iter() {
                let (i, j) = (
                    CONTROLLERS.iter().position(|c| *c == pair.0).unwrap_or(0),
                    CONTROLLERS.iter().position(|c| *c == pair.1).unwrap_or(0),
                );
                let t = f.as_ref().and_then(|f| {
                    f.pairs
                        .iter()
                        .find(|(a, b, _)| (*a, *b) == (i.min(j), i.max(j)))
                        .map(|(_, _, t)| *t)
                });
                ranking_tests.push(test_row(
                    crit.clone(),
                    scope_name(scope),
                    "fisher lsd on rank sums",
                    *pair,
                    t,
                    Sided::Two,
                ));
            }
        }
    }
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
    Ok(Report {
        success,
        success_tests,
        time,
        time_tests,
        likert,
        likert_tests,
        rankings,
        ranking_tests,
        divergence,
        items: store
            .likert_items()?
            .into_iter()
            .map(|i| (i.item, i.text))
            .collect(),
    })
}
