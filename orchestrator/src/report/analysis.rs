//! The report's tests at their units, from a study's data as a [`Sample`]: the analysed trials
//! per operator, the answers per operator, the rankings per evaluator. `telestudy report` builds
//! the sample from the store's views; `telestudy power` draws samples of a design and runs these
//! same functions on them, so a power estimate is the rejection rate of the report's own tests.
//!
//! Units (ARCHITECTURE.md, "Statistics"):
//! - `trial`: the paper's pooled tests (Tables II, IV, the Likert tests), every trial or answer
//!   an observation; reproduced as published, though an operator's trials are not independent.
//! - `operator`: the within-subject design's unit. Each operator's success rate, mean log time
//!   of successes and mean answer per controller (Mimic's blocks pooled), compared by the
//!   Friedman test (all three controllers) and paired t-tests (each pair).
//! - `evaluator` (default for the rankings): each evaluator's mean rank per controller, ranked
//!   within the evaluator, then Friedman and Fisher's LSD over evaluators, as the paper's
//!   "across 20 subjects" reads; `ranking` (each ranking a block) on request.

use planner::{Controller, Task};
use serde::Serialize;
use store::{AnalysedTrial, LikertRow, Polarity, RankRow};

/// The controllers in the paper's order: every `[_; 3]` below is indexed by it.
pub const CONTROLLERS: [Controller; 3] =
    [Controller::Mimic, Controller::Knitro, Controller::Intent];

/// The compared pairs, as indices into [`CONTROLLERS`], in the paper's order.
pub const PAIRS: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];

/// A test's scopes: each task, then all tasks together (`None`).
pub fn scopes() -> [Option<Task>; 4] {
    [
        Some(Task::ALL[0]),
        Some(Task::ALL[1]),
        Some(Task::ALL[2]),
        None,
    ]
}

pub fn scope_name(t: Option<Task>) -> String {
    t.map_or("all".to_string(), |t| t.name().to_string())
}

/// What one observation of a test is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    /// A trial (or the answer of one trial): the paper's pooled tests.
    #[default]
    Trial,
    /// One bystander's ranking of one set.
    Ranking,
    /// One operator's value per controller.
    Operator,
    /// One bystander's mean rank per controller.
    Evaluator,
}

impl Unit {
    pub fn name(self) -> &'static str {
        match self {
            Unit::Trial => "trial",
            Unit::Ranking => "ranking",
            Unit::Operator => "operator",
            Unit::Evaluator => "evaluator",
        }
    }
}

/// The unit the rank tests block on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum RankUnit {
    /// Each evaluator's mean rank per controller (the design's unit; the default).
    #[default]
    Evaluator,
    /// Each ranking a block: one person's rankings counted as independent (pseudo-replication:
    /// p far too small), for comparison only.
    Ranking,
}

/// The family a test belongs to (its table in the report).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    Success,
    Time,
    Likert,
    Ranking,
    OperatorSuccess,
    OperatorTime,
    OperatorLikert,
}

/// One operator's analysed trials of a controller and task.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cell {
    pub trials: u32,
    pub successes: u32,
    /// Completion times (s) of the successful trials that have one.
    pub times: Vec<f64>,
}

/// One operator's data.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Operator {
    /// `[controller][task index]`.
    pub cells: [[Cell; 3]; 3],
    /// `[item][controller]`: the answers.
    pub answers: Vec<[Vec<f64>; 3]>,
}

/// One evaluator's rankings: `[criterion][task index]`, each ranking the ranks of
/// [`CONTROLLERS`] (1 = first).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Evaluator {
    pub rankings: Vec<[Vec<[f64; 3]>; 3]>,
}

/// A study's analysed data, grouped by its units.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sample {
    /// The questionnaire's items (key, polarity), in the order answers were first seen.
    pub items: Vec<(String, Polarity)>,
    /// The ranking criteria, in the order first seen.
    pub criteria: Vec<String>,
    pub operators: Vec<Operator>,
    pub evaluators: Vec<Evaluator>,
}

fn controller_index(c: Controller) -> Option<usize> {
    CONTROLLERS.iter().position(|x| *x == c)
}

/// The index of the first of `v` that `is`, the one `make` makes added at the end if none is.
fn index_of<T>(v: &mut Vec<T>, is: impl Fn(&T) -> bool, make: impl FnOnce() -> T) -> usize {
    if let Some(i) = v.iter().position(is) {
        return i;
    }
    v.push(make());
    v.len() - 1
}

impl Sample {
    /// The sample of the store's views: analysed trials, answers, rankings (only complete ones:
    /// a ranking ranks all three controllers).
    pub fn from_rows(trials: &[AnalysedTrial], answers: &[LikertRow], ranks: &[RankRow]) -> Sample {
        let mut s = Sample::default();
        let mut names: Vec<String> = Vec::new();
        for t in trials {
            let Some(c) = controller_index(t.controller) else {
                continue;
            };
            let i = index_of(
                &mut names,
                |n| *n == t.participant,
                || t.participant.clone(),
            );
            if i == s.operators.len() {
                s.operators.push(Operator::default());
            }
            let cell = &mut s.operators[i].cells[c][t.task.index()];
            cell.trials += 1;
            if t.success {
                cell.successes += 1;
                cell.times.extend(t.completion_s);
            }
        }
        for a in answers {
            let Some(c) = controller_index(a.controller) else {
                continue;
            };
            let item = index_of(
                &mut s.items,
                |i| i.0 == a.item,
                || (a.item.clone(), a.polarity),
            );
            let i = index_of(
                &mut names,
                |n| *n == a.participant,
                || a.participant.clone(),
            );
            if i == s.operators.len() {
                s.operators.push(Operator::default());
            }
            let op = &mut s.operators[i];
            if op.answers.len() <= item {
                op.answers.resize_with(item + 1, Default::default);
            }
            op.answers[item][c].push(f64::from(a.value));
        }
        let n_items = s.items.len();
        for op in &mut s.operators {
            op.answers.resize_with(n_items, Default::default);
        }
        // One ranking: (evaluator, set, criterion) → its task and the rank of each controller.
        type Key<'a> = (&'a str, i64, &'a str);
        let mut sets: std::collections::BTreeMap<Key<'_>, (Task, [Option<f64>; 3])> =
            std::collections::BTreeMap::new();
        for r in ranks {
            let Some(c) = controller_index(r.controller) else {
                continue;
            };
            index_of(
                &mut s.criteria,
                |c| *c == r.criterion,
                || r.criterion.clone(),
            );
            sets.entry((&r.evaluator, r.set_id, &r.criterion))
                .or_insert((r.task, [None; 3]))
                .1[c] = Some(f64::from(r.rank));
        }
        let mut evaluators: Vec<&str> = Vec::new();
        for ((who, _, criterion), (task, ranks)) in sets {
            let Some(ranks) = ranks.iter().copied().collect::<Option<Vec<f64>>>() else {
                continue;
            };
            let e = index_of(&mut evaluators, |w| *w == who, || who);
            if e == s.evaluators.len() {
                s.evaluators.push(Evaluator::default());
            }
            let k = s.criteria.iter().position(|c| c == criterion).unwrap_or(0);
            let ev = &mut s.evaluators[e];
            if ev.rankings.len() < s.criteria.len() {
                ev.rankings.resize_with(s.criteria.len(), Default::default);
            }
            ev.rankings[k][task.index()].push([ranks[0], ranks[1], ranks[2]]);
        }
        for ev in &mut s.evaluators {
            ev.rankings.resize_with(s.criteria.len(), Default::default);
        }
        s
    }
}

impl Operator {
    /// Trials and successes of a controller in a scope.
    pub fn counts(&self, c: usize, scope: Option<Task>) -> (u32, u32) {
        self.cells_in(c, scope)
            .fold((0, 0), |(x, n), cell| (x + cell.successes, n + cell.trials))
    }

    fn cells_in(&self, c: usize, scope: Option<Task>) -> impl Iterator<Item = &Cell> {
        self.cells[c]
            .iter()
            .enumerate()
            .filter(move |(t, _)| scope.is_none_or(|s| s.index() == *t))
            .map(|(_, cell)| cell)
    }

    /// The completion times of the successes of a controller in a scope.
    pub fn times(&self, c: usize, scope: Option<Task>) -> impl Iterator<Item = f64> + '_ {
        self.cells_in(c, scope)
            .flat_map(|cell| cell.times.iter().copied())
    }

    /// The operator's value of a measure for a controller (`None` where it has none).
    pub fn value(&self, measure: Measure, c: usize) -> Option<f64> {
        match measure {
            Measure::Success(scope) => {
                let (x, n) = self.counts(c, scope);
                (n > 0).then(|| f64::from(x) / f64::from(n))
            }
            Measure::LogTime(scope) => {
                let mut n = 0usize;
                let mut sum = 0.0;
                for t in self.times(c, scope) {
                    if !(t.is_finite() && t > 0.0) {
                        return None;
                    }
                    n += 1;
                    sum += t.ln();
                }
                (n > 0).then(|| sum / n as f64)
            }
            Measure::Answer(item) => {
                let v = self.answers.get(item)?.get(c)?;
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            }
        }
    }
}

/// One operator-level measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    /// The success rate of the analysed trials in a scope.
    Success(Option<Task>),
    /// The mean log completion time (ln s) of the successes in a scope.
    LogTime(Option<Task>),
    /// The mean answer to the item of this index (all tasks).
    Answer(usize),
}

impl Measure {
    /// The measure's name in the report's `subject` column.
    pub fn subject(self, s: &Sample) -> String {
        match self {
            Measure::Success(_) => "success".into(),
            Measure::LogTime(_) => "log_time".into(),
            Measure::Answer(i) => s.items.get(i).map_or_else(String::new, |i| i.0.clone()),
        }
    }

    /// The measure's task column: its scope, or "all" for an item.
    pub fn task(self) -> String {
        match self {
            Measure::Success(t) | Measure::LogTime(t) => scope_name(t),
            Measure::Answer(_) => "all".into(),
        }
    }

    fn family(self) -> Family {
        match self {
            Measure::Success(_) => Family::OperatorSuccess,
            Measure::LogTime(_) => Family::OperatorTime,
            Measure::Answer(_) => Family::OperatorLikert,
        }
    }

    /// Every operator-level measure of `s`, in the report's order.
    pub fn all(s: &Sample) -> Vec<Measure> {
        let mut m: Vec<Measure> = scopes().into_iter().map(Measure::Success).collect();
        m.extend(scopes().into_iter().map(Measure::LogTime));
        m.extend((0..s.items.len()).map(Measure::Answer));
        m
    }
}

/// One test of the report, computed.
#[derive(Debug, Clone, PartialEq)]
pub struct Tested {
    pub family: Family,
    /// The task, the item, the measure or the criterion the test is for.
    pub subject: String,
    /// "all" or a task.
    pub task: String,
    pub test: &'static str,
    /// The compared controllers (indices into [`CONTROLLERS`]); `None`: all three at once.
    pub pair: Option<(usize, usize)>,
    pub unit: Unit,
    /// The observations the test used.
    pub n_units: usize,
    pub result: Option<stats::Test>,
    /// A number with the sign of the estimated difference a − b (of rates, mean logs, means or
    /// rank sums; the t statistics have it): the direction a one-sided test looks in.
    pub diff: Option<f64>,
}

/// The paper's pooled tests (unit: trial): success (N−1 χ²) and log time (Welch) per scope
/// and pair, then the answers per item and pair (Welch).
pub fn trial_tests(s: &Sample) -> Vec<Tested> {
    let mut success = Vec::new();
    let mut time = Vec::new();
    for scope in scopes() {
        // Each controller's counts and times once, for the three pairs.
        let counts: [(u32, u32); 3] = [0, 1, 2].map(|c| {
            s.operators.iter().fold((0, 0), |(x, n), o| {
                let (a, b) = o.counts(c, scope);
                (x + a, n + b)
            })
        });
        let times: [Vec<f64>; 3] =
            [0, 1, 2].map(|c| s.operators.iter().flat_map(|o| o.times(c, scope)).collect());
        for (a, b) in PAIRS {
            let ((xa, na), (xb, nb)) = (counts[a], counts[b]);
            success.push(Tested {
                family: Family::Success,
                subject: scope_name(scope),
                task: scope_name(scope),
                test: "n-1 chi-squared",
                pair: Some((a, b)),
                unit: Unit::Trial,
                n_units: (na + nb) as usize,
                result: stats::n_minus_one_chi2(xa, na, xb, nb),
                diff: (na > 0 && nb > 0)
                    .then(|| f64::from(xa) / f64::from(na) - f64::from(xb) / f64::from(nb)),
            });
            let t = stats::log_time_t(&times[a], &times[b]);
            time.push(Tested {
                family: Family::Time,
                subject: scope_name(scope),
                task: scope_name(scope),
                test: "welch t on log times",
                pair: Some((a, b)),
                unit: Unit::Trial,
                n_units: times[a].len() + times[b].len(),
                result: t,
                diff: t.map(|t| t.statistic),
            });
        }
    }
    let mut likert = Vec::new();
    for (item, (key, _)) in s.items.iter().enumerate() {
        let values: [Vec<f64>; 3] = [0, 1, 2].map(|c| {
            s.operators
                .iter()
                .flat_map(|o| o.answers[item][c].iter().copied())
                .collect()
        });
        for (a, b) in PAIRS {
            let t = stats::welch_t(&values[a], &values[b]);
            likert.push(Tested {
                family: Family::Likert,
                subject: key.clone(),
                task: "all".into(),
                test: "welch t",
                pair: Some((a, b)),
                unit: Unit::Trial,
                n_units: values[a].len() + values[b].len(),
                result: t,
                diff: t.map(|t| t.statistic),
            });
        }
    }
    success.extend(time);
    success.extend(likert);
    success
}

/// The within-subject tests (unit: operator): per measure, the Friedman test over the
/// operators that have all three controllers, and a paired t-test per pair over the operators
/// that have both.
pub fn operator_tests(s: &Sample) -> Vec<Tested> {
    let mut out = Vec::new();
    for m in Measure::all(s) {
        let values: Vec<[Option<f64>; 3]> = s
            .operators
            .iter()
            .map(|o| [0, 1, 2].map(|c| o.value(m, c)))
            .collect();
        let blocks: Vec<[f64; 3]> = values
            .iter()
            .filter_map(|v| Some([v[0]?, v[1]?, v[2]?]))
            .collect();
        let f = stats::friedman(&blocks);
        out.push(Tested {
            family: m.family(),
            subject: m.subject(s),
            task: m.task(),
            test: "friedman",
            pair: None,
            unit: Unit::Operator,
            n_units: blocks.len(),
            result: f.map(|f| f.test),
            diff: None,
        });
        for (a, b) in PAIRS {
            let (va, vb): (Vec<f64>, Vec<f64>) =
                values.iter().filter_map(|v| v[a].zip(v[b])).unzip();
            let t = stats::paired_t(&va, &vb);
            out.push(Tested {
                family: m.family(),
                subject: m.subject(s),
                task: m.task(),
                test: "paired t",
                pair: Some((a, b)),
                unit: Unit::Operator,
                n_units: va.len(),
                result: t,
                diff: t.map(|t| t.statistic),
            });
        }
    }
    out
}

/// An evaluator's rankings by criterion `k` in a scope.
fn rankings_in(e: &Evaluator, k: usize, scope: Option<Task>) -> impl Iterator<Item = &[f64; 3]> {
    e.rankings[k]
        .iter()
        .enumerate()
        .filter(move |(t, _)| scope.is_none_or(|s| s.index() == *t))
        .flat_map(|(_, r)| r.iter())
}

/// The rank tests per criterion and scope: the Friedman test, then Fisher's LSD per pair, over
/// evaluators (each one's mean rank per controller) or over rankings.
pub fn ranking_tests(s: &Sample, unit: RankUnit) -> Vec<Tested> {
    let mut out = Vec::new();
    for (k, criterion) in s.criteria.iter().enumerate() {
        for scope in scopes() {
            let in_scope = |e| rankings_in(e, k, scope);
            let blocks: Vec<[f64; 3]> = match unit {
                RankUnit::Ranking => s.evaluators.iter().flat_map(in_scope).copied().collect(),
                RankUnit::Evaluator => s
                    .evaluators
                    .iter()
                    .filter_map(|e| {
                        let (mut sum, mut n) = ([0.0; 3], 0usize);
                        for r in in_scope(e) {
                            for c in 0..3 {
                                sum[c] += r[c];
                            }
                            n += 1;
                        }
                        (n > 0).then(|| sum.map(|x| x / n as f64))
                    })
                    .collect(),
            };
            let unit = match unit {
                RankUnit::Ranking => Unit::Ranking,
                RankUnit::Evaluator => Unit::Evaluator,
            };
            let f = stats::friedman(&blocks);
            out.push(Tested {
                family: Family::Ranking,
                subject: criterion.clone(),
                task: scope_name(scope),
                test: "friedman",
                pair: None,
                unit,
                n_units: blocks.len(),
                result: f.as_ref().map(|f| f.test),
                diff: None,
            });
            for (a, b) in PAIRS {
                let t = f.as_ref().and_then(|f| {
                    f.pairs
                        .iter()
                        .find(|(i, j, _)| (*i, *j) == (a, b))
                        .map(|(_, _, t)| *t)
                });
                out.push(Tested {
                    family: Family::Ranking,
                    subject: criterion.clone(),
                    task: scope_name(scope),
                    test: "fisher lsd on rank sums",
                    pair: Some((a, b)),
                    unit,
                    n_units: blocks.len(),
                    result: t,
                    diff: f.as_ref().map(|f| f.rank_sums[a] - f.rank_sums[b]),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(who: &str, c: Controller, task: Task, success: bool, t: f64) -> AnalysedTrial {
        AnalysedTrial {
            participant: who.into(),
            controller: c,
            task,
            success,
            completion_s: success.then_some(t),
        }
    }

    fn rank(who: &str, set: i64, c: Controller, r: u8) -> RankRow {
        RankRow {
            evaluator: who.into(),
            set_id: set,
            task: Task::Use,
            criterion: "preference".into(),
            controller: c,
            rank: r,
        }
    }

    #[test]
    fn the_sample_groups_trials_by_operator_and_rankings_by_evaluator() {
        let trials = [
            trial("p1", Controller::Mimic, Task::Use, true, 10.0),
            trial("p2", Controller::Mimic, Task::Use, false, 0.0),
            trial("p1", Controller::Intent, Task::Handover, true, 20.0),
        ];
        let ranks = [
            rank("e1", 1, Controller::Mimic, 3),
            rank("e1", 1, Controller::Knitro, 2),
            rank("e1", 1, Controller::Intent, 1),
            // An incomplete ranking is left out.
            rank("e2", 2, Controller::Mimic, 1),
        ];
        let s = Sample::from_rows(&trials, &[], &ranks);
        assert_eq!(s.operators.len(), 2);
        assert_eq!(s.operators[0].counts(0, None), (1, 1));
        assert_eq!(s.operators[1].counts(0, Some(Task::Use)), (0, 1));
        assert_eq!(
            s.operators[0].value(Measure::LogTime(None), 2),
            Some(20f64.ln())
        );
        assert_eq!(s.operators[0].value(Measure::Success(None), 1), None);
        assert_eq!(s.evaluators.len(), 1);
        assert_eq!(s.evaluators[0].rankings[0][0], vec![[3.0, 2.0, 1.0]]);
    }

    #[test]
    fn evaluators_are_the_blocks_of_the_rank_tests_by_default() {
        // Two evaluators, 30 identical rankings each: 60 blocks at the ranking unit, 2 at the
        // evaluator's; the evaluator's is the one that does not multiply the evidence.
        let mut ranks = Vec::new();
        for (e, who) in ["e1", "e2"].iter().enumerate() {
            for set in 0..30 {
                let id = (e * 100 + set) as i64;
                ranks.push(rank(who, id, Controller::Mimic, 3));
                ranks.push(rank(who, id, Controller::Knitro, 2));
                ranks.push(rank(who, id, Controller::Intent, 1));
            }
        }
        let s = Sample::from_rows(&[], &[], &ranks);
        let by = |unit| {
            let t = ranking_tests(&s, unit);
            let all = t
                .iter()
                .find(|t| t.task == "all" && t.pair.is_none())
                .cloned();
            all.unwrap()
        };
        let e = by(RankUnit::Evaluator);
        let r = by(RankUnit::Ranking);
        assert_eq!((e.unit, e.n_units), (Unit::Evaluator, 2));
        assert_eq!((r.unit, r.n_units), (Unit::Ranking, 60));
        let (pe, pr) = (e.result.unwrap().p_two_sided, r.result.unwrap().p_two_sided);
        assert!(pr < 1e-20 && pe > 0.1, "evaluator p {pe}, ranking p {pr}");
    }

    #[test]
    fn operator_tests_pair_each_operators_values_and_say_how_many() {
        // Three operators; the third has no Intent trials: Friedman over two, the
        // Mimic–KNITRO pair over three.
        let mut trials = Vec::new();
        for (who, rates) in [("a", [1, 2, 3]), ("b", [0, 2, 2]), ("c", [1, 3, 0])] {
            for (c, ctrl) in CONTROLLERS.iter().enumerate() {
                let n = if who == "c" && c == 2 { 0 } else { 4 };
                for k in 0..n {
                    trials.push(trial(who, *ctrl, Task::Use, k < rates[c], 5.0 + k as f64));
                }
            }
        }
        let s = Sample::from_rows(&trials, &[], &[]);
        let t = operator_tests(&s);
        let find = |subject: &str, task: &str, pair| {
            t.iter()
                .find(|t| t.subject == subject && t.task == task && t.pair == pair)
                .unwrap()
        };
        let f = find("success", "use", None);
        assert_eq!((f.unit, f.n_units), (Unit::Operator, 2));
        let mk = find("success", "use", Some((0, 1)));
        assert_eq!(mk.n_units, 3);
        // Differences 1/4 − 2/4, 0 − 2/4, 1/4 − 3/4: Mimic below KNITRO, the direction
        // negative.
        assert!(mk.diff.unwrap() < 0.0);
        assert_eq!(
            mk.result,
            stats::paired_t(&[0.25, 0.0, 0.25], &[0.5, 0.5, 0.75])
        );
        // No trials in the "transfer" scope: no test, and it says so by n_units 0.
        assert_eq!(find("log_time", "transfer", None).n_units, 0);
        assert!(find("log_time", "transfer", None).result.is_none());
    }
}
