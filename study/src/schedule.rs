//! The counterbalanced schedule: an operator's blocks and trials from the protocol and the
//! operator's enrolment position.
//!
//! - Block order: the protocol's, or (`assisted_order = "alternate"`) for odd positions the
//!   blocks whose controller is not the first block's in reverse order (ABAC, then ACAB).
//! - Task order in block b of the operator at position p: row (p + b) mod R of a balanced
//!   Latin square over the tasks (Williams' design: R = n rows for an even number n of tasks,
//!   2n for odd n, the square and its mirror), so every task comes first, second, … equally
//!   often and follows every other task equally often across participants, and one operator
//!   sees different orders in different blocks.
//! - Within a block: the training trials (one round of the tasks per training trial), then the
//!   analysed ones, each task's trials together ("blocked") or the tasks in turn
//!   ("interleaved").

use planner::Task;
use store::{PlannedBlock, PlannedTrial};

use crate::protocol::{AssistedOrder, Grouping, Protocol, TaskOrder};

/// Williams' balanced Latin square over `n` items: each row is an order of 0..n.
pub fn williams(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return Vec::new();
    }
    // First row 0, 1, n−1, 2, n−2, …; the others add i mod n.
    let mut first = vec![0usize];
    let (mut lo, mut hi) = (1usize, n - 1);
    while first.len() < n {
        first.push(lo);
        lo += 1;
        if first.len() < n {
            first.push(hi);
            hi = hi.saturating_sub(1);
        }
    }
    let mut rows: Vec<Vec<usize>> = (0..n)
        .map(|i| first.iter().map(|v| (v + i) % n).collect())
        .collect();
    if n % 2 == 1 {
        let mirrored: Vec<Vec<usize>> = rows
            .iter()
            .map(|r| r.iter().rev().copied().collect())
            .collect();
        rows.extend(mirrored);
    }
    rows
}

/// The blocks and trials of the operator at enrolment `position`.
pub fn schedule(p: &Protocol, position: u32) -> Vec<PlannedBlock> {
    let d = &p.design;
    let mut blocks = d.blocks.clone();
    if d.assisted_order == AssistedOrder::Alternate && position % 2 == 1 {
        let first = blocks[0];
        let assisted: Vec<usize> = (0..blocks.len()).filter(|i| blocks[*i] != first).collect();
        let reversed: Vec<_> = assisted.iter().rev().map(|i| blocks[*i]).collect();
        for (i, c) in assisted.iter().zip(reversed) {
            blocks[*i] = c;
        }
    }
    let square = williams(d.tasks.len());
    blocks
        .into_iter()
        .enumerate()
        .map(|(b, controller)| {
            let order: Vec<Task> = match d.task_order {
                TaskOrder::Fixed => d.tasks.clone(),
                TaskOrder::LatinSquare => square[(position as usize + b) % square.len()]
                    .iter()
                    .map(|i| d.tasks[*i])
                    .collect(),
            };
            let mut trials = Vec::new();
            for k in 1..=d.training_per_task {
                for t in &order {
                    trials.push(PlannedTrial {
                        task: *t,
                        trial: k,
                        training: true,
                    });
                }
            }
            match d.grouping {
                Grouping::Blocked => {
                    for t in &order {
                        for k in 1..=d.trials_per_task {
                            trials.push(PlannedTrial {
                                task: *t,
                                trial: k,
                                training: false,
                            });
                        }
                    }
                }
                Grouping::Interleaved => {
                    for k in 1..=d.trials_per_task {
                        for t in &order {
                            trials.push(PlannedTrial {
                                task: *t,
                                trial: k,
                                training: false,
                            });
                        }
                    }
                }
            }
            PlannedBlock { controller, trials }
        })
        .collect()
}

/// `telestudy schedule`: the plan of the first `participants` operators, one line per block.
pub fn preview(p: &Protocol, participants: u32) -> String {
    let mut out = String::new();
    for pos in 0..participants {
        out.push_str(&format!("operator at position {pos}:\n"));
        for (b, block) in schedule(p, pos).iter().enumerate() {
            let train = block.trials.iter().filter(|t| t.training).count();
            let mut order: Vec<&str> = Vec::new();
            for t in block.trials.iter().filter(|t| !t.training) {
                if order.last() != Some(&t.task.name()) {
                    order.push(t.task.name());
                }
            }
            out.push_str(&format!(
                "  block {} {:<7} {} training, then {} trials: {}\n",
                b + 1,
                block.controller.name(),
                train,
                block.trials.len() - train,
                order.join(" ")
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::Controller;

    /// Every item comes at every position equally often, and every ordered pair of neighbours
    /// equally often: the square is balanced.
    #[test]
    fn williams_squares_are_balanced() {
        for n in 2..=6 {
            let rows = williams(n);
            assert_eq!(rows.len(), if n % 2 == 0 { n } else { 2 * n });
            let per_position = rows.len() / n;
            for pos in 0..n {
                for item in 0..n {
                    assert_eq!(
                        rows.iter().filter(|r| r[pos] == item).count(),
                        per_position,
                        "n={n}"
                    );
                }
            }
            let mut pairs = std::collections::HashMap::new();
            for r in &rows {
                for w in r.windows(2) {
                    *pairs.entry((w[0], w[1])).or_insert(0) += 1;
                }
            }
            assert_eq!(pairs.len(), n * (n - 1), "n={n}");
            assert!(pairs.values().all(|c| *c == pairs[&(0, 1)]), "n={n}");
        }
    }

    #[test]
    fn an_operator_gets_the_papers_blocks_with_training_first() {
        let p = Protocol::paper();
        let s = schedule(&p, 0);
        let controllers: Vec<Controller> = s.iter().map(|b| b.controller).collect();
        use Controller::*;
        assert_eq!(controllers, [Mimic, Knitro, Mimic, Intent]);
        for b in &s {
            assert_eq!(b.trials.len(), 3 + 18);
            assert!(b.trials[..3].iter().all(|t| t.training));
            assert!(b.trials[3..].iter().all(|t| !t.training));
        }
        let analysed: usize = s
            .iter()
            .map(|b| b.trials.iter().filter(|t| !t.training).count())
            .sum();
        assert_eq!(analysed, 72);
        // Successive participants take successive rows; ABAC/ACAB when asked.
        assert_ne!(schedule(&p, 1)[0].trials[3].task, s[0].trials[3].task);
        let mut alt = p.clone();
        alt.design.assisted_order = AssistedOrder::Alternate;
        let odd: Vec<Controller> = schedule(&alt, 1).iter().map(|b| b.controller).collect();
        assert_eq!(odd, [Mimic, Intent, Mimic, Knitro]);
        assert!(preview(&p, 2).contains("block 4 intent"));
    }
}
