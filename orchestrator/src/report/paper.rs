//! The paper's published values (Bowman, Zhang and Zhang), Tables I–VIII, put beside ours by
//! `telestudy report --paper`.

use super::{pairs, Report, CONTROLLERS};

/// The paper's Tables I–IV (Bowman, Zhang and Zhang): per scope, per controller (mimic, knitro,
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

/// Tables V–VII (Bowman, Zhang and Zhang): per criterion and scope, Fisher's LSD p of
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

/// Table I's Laplace estimates per scope, (mimic, knitro, intent).
pub(crate) fn table_i() -> impl Iterator<Item = (&'static str, [f64; 3])> {
    PAPER_I.iter().map(|(t, v)| (*t, v.map(|r| r[0])))
}

/// Table III's geometric mean and interval of a scope and controller (index into CONTROLLERS).
pub(crate) fn table_iii(task: &str, c: usize) -> (f64, f64, f64) {
    let v = PAPER_III
        .iter()
        .find(|(t, _)| *t == task)
        .map_or([f64::NAN; 3], |(_, v)| v[c]);
    (v[0], v[1], v[2])
}

/// Tables V–VII per criterion: per scope, the LSD p of (intent, mimic), (intent, knitro),
/// (mimic, knitro).
pub(crate) fn tables_v_vii() -> impl Iterator<Item = (&'static str, &'static PaperPs)> {
    PAPER_V_VII.iter().map(|(c, rows)| (*c, rows))
}

/// The published p of a test and its sidedness (`None`: the paper has no such number). The
/// rank tables order their columns (intent, mimic), (intent, knitro), (mimic, knitro).
pub(crate) fn published_p(
    table: &str,
    subject: &str,
    task: &str,
    a: &str,
    b: &str,
) -> Option<(f64, &'static str)> {
    let pair = pairs()
        .iter()
        .position(|(x, y)| x.name() == a && y.name() == b);
    match table {
        // Table II's p are one-sided (its counts give them so), Table IV's two-sided (Welch's
        // t on the log times that Tables I and III imply gives them so, to ±0.004).
        "success_tests" => {
            let row = PAPER_II.iter().find(|(t, _)| *t == task)?;
            Some((row.1[pair?], "one"))
        }
        "time_tests" => {
            let row = PAPER_IV.iter().find(|(t, _)| *t == task)?;
            Some((row.1[pair?], "two"))
        }
        "ranking_tests" => {
            let columns = [
                ("intent", "mimic"),
                ("intent", "knitro"),
                ("mimic", "knitro"),
            ];
            let column = columns
                .iter()
                .position(|(x, y)| (a == *x && b == *y) || (a == *y && b == *x))?;
            let rows = PAPER_V_VII.iter().find(|(c, _)| *c == subject)?;
            let row = rows.1.iter().find(|(t, _)| *t == task)?;
            // The paper does not say (Fisher's LSD is usually two-sided).
            Some((row.1[column], "unstated"))
        }
        _ => None,
    }
}

impl Report {
    /// The published values of Tables I–VIII beside ours (`--paper`).
    pub fn with_paper(mut self) -> Report {
        let ci = |c: &str| CONTROLLERS.iter().position(|x| x.name() == c);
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
        for (table, rows) in [
            ("success_tests", &mut self.success_tests),
            ("time_tests", &mut self.time_tests),
            ("ranking_tests", &mut self.ranking_tests),
        ] {
            for r in rows.iter_mut() {
                // The rank tables publish Fisher's LSD only, not the Friedman test.
                if table == "ranking_tests" && r.test != "fisher lsd on rank sums" {
                    continue;
                }
                let published = published_p(table, &r.subject, &r.task, &r.a, &r.b);
                r.paper_p = published.map(|p| p.0);
                r.paper_sided = published.map(|p| p.1);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::{DivergenceRow, MeanRow, RankUnit, SuccessRow, TestRow};

    #[test]
    fn the_published_values_land_in_their_rows_and_nowhere_else() {
        let row = |subject: &str, task: &str, test, a: &str, b: &str| TestRow {
            subject: subject.into(),
            task: task.into(),
            test,
            a: a.into(),
            b: b.into(),
            ..TestRow::default()
        };
        let kl = |scope: &str| DivergenceRow {
            scope: scope.into(),
            hand_p: "hand5".into(),
            hand_q: "human".into(),
            kl: 1.0,
            paper_kl: None,
        };
        let r = Report {
            success: vec![SuccessRow {
                task: "all".into(),
                controller: "mimic".into(),
                ..SuccessRow::default()
            }],
            success_tests: vec![row("all", "all", "n-1 chi-squared", "mimic", "knitro")],
            time: vec![MeanRow {
                subject: "handover".into(),
                controller: "intent".into(),
                ..MeanRow::default()
            }],
            time_tests: Vec::new(),
            likert: Vec::new(),
            likert_tests: Vec::new(),
            rankings: Vec::new(),
            operators: Vec::new(),
            operator_tests: Vec::new(),
            ranking_tests: vec![
                row(
                    "preference",
                    "handover",
                    "fisher lsd on rank sums",
                    "mimic",
                    "knitro",
                ),
                row("preference", "handover", "friedman", "all", "all"),
            ],
            divergence: vec![kl("overall"), kl("use")],
            rank_unit: RankUnit::Evaluator,
            items: Vec::new(),
        }
        .with_paper();
        let s = &r.success[0];
        assert_eq!(
            [s.paper_laplace, s.paper_ci_low, s.paper_ci_high],
            [Some(0.588), Some(0.516), Some(0.658)]
        );
        assert_eq!(r.success_tests[0].paper_p, Some(0.002));
        assert_eq!(r.success_tests[0].paper_sided, Some("one"));
        let t = &r.time[0];
        assert_eq!(
            [t.paper_mean, t.paper_ci_low, t.paper_ci_high],
            [Some(20.01), Some(17.00), Some(23.55)]
        );
        assert_eq!(r.ranking_tests[0].paper_p, Some(4.18e-2));
        assert_eq!(r.ranking_tests[0].paper_sided, Some("unstated"));
        assert_eq!(r.ranking_tests[1].paper_p, None);
        assert_eq!(r.ranking_tests[1].paper_sided, None);
        assert_eq!(r.divergence[0].paper_kl, Some(14.14));
        assert_eq!(r.divergence[1].paper_kl, None);
    }
}
