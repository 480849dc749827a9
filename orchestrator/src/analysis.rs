//! `telestudy report`: the paper's tables from the store's analysis views, through the pure
//! functions of `stats`. Analysed trials only (training never); both Mimic blocks pooled (the
//! views carry the controller, not the block). The JSON form is a contract (ARCHITECTURE.md):
//! one key per table, each a list of flat records; a number the data cannot give is `null`
//! with a `note` saying why.

use std::collections::BTreeMap;

use planner::{Controller, Task};
use serde::Serialize;
use store::{Polarity, Store, StoreError};

use crate::reports::divergence_matrix;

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
    Divergence(#[from] crate::models::ModelsError),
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

/// The paper's Tables I–IV (`../shared/paper.md`): per scope, per controller (mimic, knitro,
/// intent) the Laplace estimate and CI, or the geometric mean and CI; per scope the p-values
/// of (mimic, knitro), (mimic, intent), (knitro, intent). Table II's are one-sided (they are
/// reproduced from the counts that way); Table IV's as printed.
const PAPER_I: [(&str, [[f64; 3]; 3]); 4] = [
    (
        "all",
        [
            [0.588, 0.516, 0.658],
            [0.761, 0.669, 0.843],
            [0.630, 0.530, 0.726],
        ],
    ),
    (
        "transfer",
        [
            [0.838, 0.737, 0.921],
            [0.843, 0.697, 0.953],
            [0.75, 0.588, 0.885],
        ],
    ),
    (
        "use",
        [
            [0.468, 0.346, 0.591],
            [0.625, 0.455, 0.782],
            [0.563, 0.392, 0.726],
        ],
    ),
    (
        "handover",
        [
            [0.452, 0.331, 0.575],
            [0.781, 0.623, 0.909],
            [0.563, 0.392, 0.726],
        ],
    ),
];
/// Per scope, the published p of three controller pairs.
type PaperPs = [(&'static str, [f64; 3]); 4];

const PAPER_II: PaperPs = [
    ("all", [0.002, 0.241, 0.026]),
    ("transfer", [0.417, 0.166, 0.160]),
    ("use", [0.069, 0.187, 0.300]),
    ("handover", [0.0013, 0.189, 0.027]),
];
const PAPER_III: [(&str, [[f64; 3]; 3]); 4] = [
    (
        "all",
        [
            [27.34, 25.26, 29.67],
            [23.62, 21.24, 26.26],
            [21.25, 19.26, 23.45],
        ],
    ),
    (
        "transfer",
        [
            [27.65, 24.22, 31.57],
            [26.66, 22.42, 31.70],
            [23.42, 19.40, 28.27],
        ],
    ),
    (
        "use",
        [
            [24.31, 21.06, 28.06],
            [20.34, 16.78, 24.67],
            [19.79, 16.87, 23.22],
        ],
    ),
    (
        "handover",
        [
            [30.39, 26.69, 34.59],
            [23.31, 19.16, 28.37],
            [20.01, 17.00, 23.55],
        ],
    ),
];
const PAPER_IV: PaperPs = [
    ("all", [0.0284, 0.0002, 0.1452]),
    ("transfer", [0.7306, 0.1460, 0.3028]),
    ("use", [0.1314, 0.0522, 0.8150]),
    ("handover", [0.0252, 0.0002, 0.2178]),
];

/// Tables V–VII (`../shared/paper.md`): per criterion and scope, Fisher's LSD p of
/// (intent, mimic), (intent, knitro), (mimic, knitro), as printed ("Relocate" is transfer).
const PAPER_V_VII: [(&str, PaperPs); 3] = [
    (
        "task_completion",
        [
            ("all", [4.53e-4, 3.95e-2, 1.48e-1]),
            ("use", [5.12e-4, 2.45e-1, 2.07e-2]),
            ("handover", [4.89e-5, 1.03e-1, 1.51e-2]),
            ("transfer", [8.03e-5, 8.05e-2, 2.81e-2]),
        ],
    ),
    (
        "following",
        [
            ("all", [0.0014, 0.1184, 0.4430]),
            ("use", [0.0015, 0.7360, 0.0622]),
            ("handover", [1.46e-4, 0.3089, 0.0453]),
            ("transfer", [2.41e-4, 0.2414, 0.0844]),
        ],
    ),
    (
        "preference",
        [
            ("all", [4.48e-3, 7.16e-2, 2.98e-1]),
            ("use", [8.21e-3, 2.87e-1, 1.15e-1]),
            ("handover", [6.74e-4, 1.72e-1, 4.18e-2]),
            ("transfer", [2.84e-3, 1.53e-1, 1.20e-1]),
        ],
    ),
];

/// Table VIII: KL(P ‖ Q), P the row; the diagonal is not printed. Human, two-finger,
/// three-finger (the MICO), five-finger.
const PAPER_VIII: [(&str, [Option<f64>; 4]); 4] = [
    ("human", [None, Some(1.18e6), Some(9.6e5), Some(122.49)]),
    ("gripper2", [Some(1.79e3), None, Some(52.66), Some(9.85e3)]),
    ("mico3", [Some(1.29e3), Some(1.18e6), None, Some(3.26e3)]),
    ("hand5", [Some(14.14), Some(1.14e6), Some(9.0e5), None]),
];

impl Report {
    /// The published values of Tables I–VIII beside ours (`--paper`).
    pub fn with_paper(mut self) -> Report {
        let ci = |c: &str| CONTROLLERS.iter().position(|x| x.name() == c);
        let pair = |a: &str, b: &str| {
            pairs()
                .iter()
                .position(|(x, y)| x.name() == a && y.name() == b)
        };
        for r in &mut self.success {
            let row = PAPER_I.iter().find(|(t, _)| *t == r.task);
            let v = row.zip(ci(&r.controller)).map(|((_, v), i)| v[i]);
            [r.paper_laplace, r.paper_ci_low, r.paper_ci_high] =
                v.map_or([None; 3], |v| v.map(Some));
        }
        for r in &mut self.time {
            let row = PAPER_III.iter().find(|(t, _)| *t == r.subject);
            let v = row.zip(ci(&r.controller)).map(|((_, v), i)| v[i]);
            [r.paper_mean, r.paper_ci_low, r.paper_ci_high] = v.map_or([None; 3], |v| v.map(Some));
        }
        for (rows, table) in [
            (&mut self.success_tests, &PAPER_II),
            (&mut self.time_tests, &PAPER_IV),
        ] {
            for r in rows.iter_mut() {
                let row = table.iter().find(|(t, _)| *t == r.task);
                r.paper_p = row.zip(pair(&r.a, &r.b)).map(|((_, v), i)| v[i]);
            }
        }
        for r in &mut self.ranking_tests {
            let pairs = [
                ("intent", "mimic"),
                ("intent", "knitro"),
                ("mimic", "knitro"),
            ];
            let column = pairs
                .iter()
                .position(|(x, y)| (r.a == *x && r.b == *y) || (r.a == *y && r.b == *x));
            let row = PAPER_V_VII
                .iter()
                .find(|(c, _)| *c == r.subject)
                .and_then(|(_, rows)| rows.iter().find(|(t, _)| *t == r.task));
            if r.test == "fisher lsd on rank sums" {
                r.paper_p = row.zip(column).map(|((_, v), i)| v[i]);
            }
        }
        let hands = PAPER_VIII.map(|(h, _)| h);
        for d in &mut self.divergence {
            let column = hands.iter().position(|h| *h == d.hand_q);
            let row = PAPER_VIII.iter().find(|(h, _)| *h == d.hand_p);
            if d.scope == "overall" {
                d.paper_kl = row.zip(column).and_then(|((_, v), i)| v[i]);
            }
        }
        self
    }
}

fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.digits$}"))
}

/// "   paper 0.588 [0.516, 0.658]" where the published row is known.
fn paper_text(v: Option<f64>, low: Option<f64>, high: Option<f64>, d: usize) -> String {
    match (v, low, high) {
        (Some(v), Some(a), Some(b)) => format!("   paper {v:.d$} [{a:.d$}, {b:.d$}]"),
        _ => String::new(),
    }
}

fn tests_text(out: &mut String, title: &str, rows: &[TestRow]) {
    out.push_str(&format!("\n{title}\n"));
    out.push_str(&format!(
        "{:<22} {:<9} {:<8} {:<8} {:>10} {:>8} {:>9}\n",
        "subject", "task", "a", "b", "statistic", "df", "p"
    ));
    for r in rows {
        out.push_str(&format!(
            "{:<22} {:<9} {:<8} {:<8} {:>10} {:>8} {:>9}{}{}\n",
            r.subject,
            r.task,
            r.a,
            r.b,
            num(r.statistic, 3),
            num(r.df, 1),
            num(r.p, 4),
            r.paper_p.map_or(String::new(), |p| format!("  paper {p}")),
            r.note
                .as_ref()
                .map_or(String::new(), |n| format!("  ({n})"))
        ));
    }
}

impl Report {
    /// The tables as text.
    pub fn render(&self, sided: Sided) -> String {
        let side = match sided {
            Sided::Two => "two-sided",
            Sided::One => "one-sided (the paper's convention)",
        };
        let mut out = String::from(
            "Table I: success (analysed trials; both Mimic blocks pooled)\n\
             task      controller     n  succ.  laplace  95% CI (adjusted Wald)\n",
        );
        for r in &self.success {
            out.push_str(&format!(
                "{:<9} {:<10} {:>5} {:>6}  {:>7}  [{}, {}]{}\n",
                r.task,
                r.controller,
                r.n,
                r.successes,
                num(r.laplace, 3),
                num(r.ci_low, 3),
                num(r.ci_high, 3),
                paper_text(r.paper_laplace, r.paper_ci_low, r.paper_ci_high, 3)
            ));
        }
        tests_text(
            &mut out,
            &format!("Table II: N-1 chi-squared tests of success, {side} p"),
            &self.success_tests,
        );
        out.push_str(
            "\nTable III: geometric mean completion time of successes, s\n\
             task      controller     n     mean  95% CI (t on log times)\n",
        );
        for r in &self.time {
            out.push_str(&format!(
                "{:<9} {:<10} {:>5} {:>8}  [{}, {}]{}\n",
                r.subject,
                r.controller,
                r.n,
                num(r.mean, 2),
                num(r.ci_low, 2),
                num(r.ci_high, 2),
                paper_text(r.paper_mean, r.paper_ci_low, r.paper_ci_high, 2)
            ));
        }
        tests_text(
            &mut out,
            &format!("Table IV: Welch t-tests on log times (unequal variances), {side} p"),
            &self.time_tests,
        );
        out.push_str(
            "\nLikert: mean answer per item (1..7; (-) negative items, as answered), 95% t CI\n",
        );
        for r in &self.likert {
            out.push_str(&format!(
                "{:<22}{} {:<10} {:>5} {:>6}  [{}, {}]\n",
                r.subject,
                if r.kind == "negative" { " (-)" } else { "    " },
                r.controller,
                r.n,
                num(r.mean, 2),
                num(r.ci_low, 2),
                num(r.ci_high, 2)
            ));
        }
        for (key, text) in &self.items {
            out.push_str(&format!("  {key}: {text}\n"));
        }
        tests_text(
            &mut out,
            &format!("Likert: Welch t-tests per item, {side} p"),
            &self.likert_tests,
        );
        out.push_str("\nTables V-VII: bystander choices (first / second / third)\n");
        for r in &self.rankings {
            out.push_str(&format!(
                "{:<16} {:<9} {:<10} {:>5} {:>5} {:>5}\n",
                r.criterion, r.task, r.controller, r.first, r.second, r.third
            ));
        }
        tests_text(
            &mut out,
            "Tables V-VII: Friedman tests and Fisher's LSD on rank sums (two-sided p)",
            &self.ranking_tests,
        );
        out.push_str("\nTable VIII: KL(P || Q) over the hand structures\n");
        let mut scope = "";
        for d in &self.divergence {
            if d.scope != scope {
                scope = &d.scope;
                out.push_str(&format!("{scope}:\n"));
            }
            out.push_str(&format!(
                "  {:<9} {:<9} {:>9.3}{}\n",
                d.hand_p,
                d.hand_q,
                d.kl,
                d.paper_kl
                    .map_or(String::new(), |p| format!("   paper {p:.4e}"))
            ));
        }
        out
    }
}

/// The report's tables in the JSON contract's order: key, title, and the records as rows.
pub struct Table {
    pub key: &'static str,
    pub title: String,
    pub rows: store::QueryResult,
}

/// Flat records (the contract's) as columns and rows; the columns are the record's fields
/// whatever the data (an empty table has them too).
fn records<T: Serialize + Default>(rows: &[T]) -> store::QueryResult {
    use serde_json::Value as J;
    use store::Value as V;
    let columns: Vec<String> = match serde_json::to_value(T::default()) {
        Ok(J::Object(m)) => m.keys().cloned().collect(),
        _ => Vec::new(),
    };
    let mut out = Vec::new();
    for r in rows {
        let J::Object(m) = serde_json::to_value(r).unwrap_or(J::Null) else {
            continue;
        };
        out.push(
            columns
                .iter()
                .map(|c| match m.get(c) {
                    None | Some(J::Null) => V::Null,
                    Some(J::Number(n)) => n
                        .as_i64()
                        .map_or_else(|| V::Real(n.as_f64().unwrap_or(f64::NAN)), V::Integer),
                    Some(J::String(s)) => V::Text(s.clone()),
                    Some(J::Bool(b)) => V::Integer(i64::from(*b)),
                    Some(other) => V::Text(other.to_string()),
                })
                .collect(),
        );
    }
    store::QueryResult { columns, rows: out }
}

/// The items of `v` where `keep` says so.
fn kept<T>(v: Vec<T>, keep: &[bool]) -> Vec<T> {
    v.into_iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(x, _)| x)
        .collect()
}

impl Report {
    /// Every table, titled, in the contract's order.
    pub fn tables(&self, sided: Sided) -> Vec<Table> {
        let side = match sided {
            Sided::Two => "two-sided p",
            Sided::One => "one-sided p, the paper's convention",
        };
        let t = |key, title: String, rows| Table { key, title, rows };
        vec![
            t(
                "success",
                "Table I: success of analysed trials (Laplace estimate, adjusted-Wald 95 % CI; both Mimic blocks pooled)".into(),
                records(&self.success),
            ),
            t(
                "success_tests",
                format!("Table II: N-1 chi-squared tests of success ({side})"),
                records(&self.success_tests),
            ),
            t(
                "time",
                "Table III: geometric mean completion time of successful trials, s (95 % CI, t on log times)".into(),
                records(&self.time),
            ),
            t(
                "time_tests",
                format!("Table IV: Welch t-tests on log completion times (unequal variances; {side})"),
                records(&self.time_tests),
            ),
            t(
                "likert",
                "Likert: mean answer per item and controller (1-7; negative items as answered), 95 % t CI".into(),
                records(&self.likert),
            ),
            t(
                "likert_tests",
                format!("Likert: Welch t-tests per item ({side})"),
                records(&self.likert_tests),
            ),
            t(
                "rankings",
                "Tables V-VII: bystanders' first, second and third choices".into(),
                records(&self.rankings),
            ),
            t(
                "ranking_tests",
                "Tables V-VII: Friedman tests and Fisher's LSD on rank sums (two-sided p)".into(),
                records(&self.ranking_tests),
            ),
            t(
                "divergence",
                "Table VIII: KL(P || Q) over the hand structures".into(),
                records(&self.divergence),
            ),
        ]
    }

    /// The tables as Markdown: a heading and a pipe table each, without the columns that are
    /// empty throughout (the published values without `--paper`, notes where none is needed).
    pub fn markdown(&self, sided: Sided) -> String {
        let mut out = String::from("# telestudy report\n");
        for mut t in self.tables(sided) {
            let keep: Vec<bool> = (0..t.rows.columns.len())
                .map(|i| t.rows.rows.iter().any(|r| r[i] != store::Value::Null))
                .collect();
            if t.rows.rows.is_empty() {
                out.push_str(&format!("\n## {}\n\n`{}`\n\nno data\n", t.title, t.key));
                continue;
            }
            t.rows.columns = kept(std::mem::take(&mut t.rows.columns), &keep);
            t.rows.rows = std::mem::take(&mut t.rows.rows)
                .into_iter()
                .map(|r| kept(r, &keep))
                .collect();
            out.push_str(&format!(
                "\n## {}\n\n`{}`\n\n{}",
                t.title,
                t.key,
                crate::tables::markdown(&t.rows)
            ));
            if t.key == "likert" {
                out.push('\n');
                for (key, text) in &self.items {
                    out.push_str(&format!("- `{key}`: {text}\n"));
                }
            }
        }
        out
    }

    /// One CSV of every table: a leading `table` column (the JSON key), then the union of the
    /// tables' fields, empty where a table has no such field: one file, one read in R or pandas.
    pub fn csv(&self, sided: Sided) -> String {
        let tables = self.tables(sided);
        let mut columns = vec!["table".to_string()];
        for t in &tables {
            for c in &t.rows.columns {
                if !columns.contains(c) {
                    columns.push(c.clone());
                }
            }
        }
        let mut rows = Vec::new();
        for t in &tables {
            for r in &t.rows.rows {
                let mut row = vec![store::Value::Null; columns.len()];
                row[0] = store::Value::Text(t.key.into());
                for (c, v) in t.rows.columns.iter().zip(r) {
                    if let Some(i) = columns.iter().position(|x| x == c) {
                        row[i] = v.clone();
                    }
                }
                rows.push(row);
            }
        }
        crate::tables::csv(&store::QueryResult { columns, rows })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> Report {
        let success = |task: &str, laplace| SuccessRow {
            task: task.into(),
            controller: "mimic".into(),
            n: 10,
            successes: 5,
            laplace,
            ci_low: laplace.map(|l| l - 0.1),
            ci_high: laplace.map(|l| l + 0.1),
            paper_laplace: None,
            paper_ci_low: None,
            paper_ci_high: None,
        };
        Report {
            success: vec![success("use", Some(0.5)), success("all", None)],
            success_tests: Vec::new(),
            time: Vec::new(),
            time_tests: Vec::new(),
            likert: Vec::new(),
            likert_tests: Vec::new(),
            rankings: Vec::new(),
            ranking_tests: Vec::new(),
            divergence: vec![DivergenceRow {
                scope: "overall".into(),
                hand_p: "human, a".into(),
                hand_q: "mico".into(),
                kl: 0.25,
                paper_kl: None,
            }],
            items: Vec::new(),
        }
    }

    #[test]
    fn one_csv_holds_every_table_under_the_union_of_their_fields() {
        let csv = report().csv(Sided::Two);
        let lines: Vec<&str> = csv.lines().collect();
        // Every table's fields, the empty tables' too: the same columns whatever the data.
        assert_eq!(
            lines[0],
            "table,task,controller,n,successes,laplace,ci_low,ci_high,paper_laplace,\
             paper_ci_low,paper_ci_high,subject,test,a,b,statistic,df,p,sided,note,paper_p,\
             mean,kind,paper_mean,criterion,first,second,third,scope,hand_p,hand_q,kl,paper_kl"
        );
        let empty = ",".repeat(25);
        assert_eq!(
            lines[1],
            format!("success,use,mimic,10,5,0.5,0.4,0.6{empty}")
        );
        assert_eq!(lines[2], format!("success,all,mimic,10,5,,,{empty}"));
        assert!(lines[3].starts_with("divergence,,,,"), "{}", lines[3]);
        assert!(
            lines[3].ends_with(",overall,\"human, a\",mico,0.25,"),
            "{}",
            lines[3]
        );
        assert_eq!(lines[3].matches(',').count(), 33, "{}", lines[3]);
        assert_eq!(lines.len(), 4);
    }

    #[test]
    fn markdown_heads_every_table_and_drops_columns_empty_throughout() {
        let md = report().markdown(Sided::One);
        assert!(md.contains("## Table II: N-1 chi-squared tests of success (one-sided p"));
        assert!(md.contains("| task | controller | n | successes | laplace | ci_low | ci_high |\n"));
        assert!(md.contains("| all | mimic | 10 | 5 | – | – | – |\n"));
        assert!(!md.contains("paper_"));
        assert_eq!(md.matches("\n## ").count(), 9);
        assert!(md.contains("`time`\n\nno data\n"));
    }
}
