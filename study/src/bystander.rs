//! Bystander sessions. The sets are drawn once, from the committed operator trials: the same
//! operator, task and trial index under each controller of the design (for a controller with
//! several blocks, Mimic, one of its blocks is drawn), `sets_per_task` per task, chosen by a
//! seeded draw across operators. Each evaluator sees every set, in an order drawn from the
//! study's seed and their position, each set's grasps under blind labels A, B, C in a drawn
//! order, and ranks them 1–3 on every criterion (a full ranking, no ties). A set's ranking is
//! committed with what was shown in one transaction, so a restarted session resumes at the
//! first set not ranked.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::mpsc::Receiver;

use planner::{Controller, Task};
use rig::random::{uniform, SplitMix64};
use store::{Access, NewSet, Presentation, RankingRow, Role, SetMember, Store};

use crate::lock::DbLock;
use crate::participants::{Seen, SimBystander};
use crate::protocol::{Criterion, Protocol};
use crate::session::{frozen_protocol, SessionError};

/// Fisher–Yates with the seeded generator.
fn shuffle<T>(v: &mut [T], rng: &mut SplitMix64) {
    for i in (1..v.len()).rev() {
        let j = (uniform(rng) * (i + 1) as f64) as usize;
        v.swap(i, j.min(i));
    }
}

/// The distinct controllers of the design, in first-block order.
fn controllers(p: &Protocol) -> Vec<Controller> {
    let mut v = Vec::new();
    for c in &p.design.blocks {
        if !v.contains(c) {
            v.push(*c);
        }
    }
    v
}

/// Draws the study's sets from the committed trials (not stored).
pub fn draw_sets(store: &Store, p: &Protocol) -> Result<Vec<NewSet>, SessionError> {
    let wanted = controllers(p);
    let mut rng = SplitMix64::new(p.study.seed ^ 0x5e75_0000_0000_0003);
    // (task, operator position order, trial) → controller → runs (one per block).
    type Key = (Task, usize, i64, u32);
    let mut groups: BTreeMap<Key, BTreeMap<Controller, Vec<i64>>> = BTreeMap::new();
    let candidates = store.set_candidates()?;
    let mut operator_order: Vec<i64> = Vec::new();
    for c in &candidates {
        if !operator_order.contains(&c.operator_id) {
            operator_order.push(c.operator_id);
        }
    }
    for c in candidates {
        let pos = operator_order
            .iter()
            .position(|o| *o == c.operator_id)
            .unwrap_or(0);
        groups
            .entry((c.task, pos, c.operator_id, c.trial))
            .or_default()
            .entry(c.controller)
            .or_default()
            .push(c.run_id);
    }
    let mut sets = Vec::new();
    for task in &p.design.tasks {
        // (operator, trial, one run per controller)
        type Candidate = (i64, u32, Vec<(Controller, i64)>);
        let mut complete: Vec<Candidate> = Vec::new();
        for ((t, _, operator, trial), by) in &groups {
            if t != task || !wanted.iter().all(|c| by.contains_key(c)) {
                continue;
            }
            let members = wanted
                .iter()
                .map(|c| {
                    let runs = &by[c];
                    let pick =
                        ((uniform(&mut rng) * runs.len() as f64) as usize).min(runs.len() - 1);
                    (*c, runs[pick])
                })
                .collect();
            complete.push((*operator, *trial, members));
        }
        shuffle(&mut complete, &mut rng);
        complete.truncate(p.bystanders.sets_per_task as usize);
        // Stored by task, operator and trial, so set ids read in a natural order.
        complete.sort_by_key(|(o, t, _)| (operator_order.iter().position(|x| x == o), *t));
        sets.extend(
            complete
                .into_iter()
                .map(|(operator_id, trial, members)| NewSet {
                    task: *task,
                    operator_id,
                    trial,
                    members,
                }),
        );
    }
    Ok(sets)
}

/// The sets, drawn and stored on first use.
pub fn ensure_sets(store: &Store, p: &Protocol) -> Result<usize, SessionError> {
    let existing = store.set_members()?;
    if !existing.is_empty() {
        let mut ids: Vec<i64> = existing.iter().map(|m| m.set_id).collect();
        ids.dedup();
        return Ok(ids.len());
    }
    let sets = draw_sets(store, p)?;
    if sets.is_empty() {
        return Err(SessionError::Refused(
            "no bystander set can be drawn yet: it needs committed trials of the same operator, \
             task and trial index under every controller"
                .into(),
        ));
    }
    store.create_sets(&sets)?;
    Ok(sets.len())
}

/// How a bystander session is driven.
pub enum BystanderDriver {
    /// The simulated evaluator.
    Auto,
    /// Rankings typed by the evaluator: for each criterion the three labels best first.
    Commands(Receiver<Vec<Vec<char>>>),
}

/// One set as shown: its members under their labels.
#[derive(Debug, Clone, PartialEq)]
pub struct Shown {
    pub set_id: i64,
    pub task: Task,
    pub labelled: Vec<(char, SetMember)>,
}

/// Runs an evaluator's session; returns the sets ranked now.
pub fn run(
    db: &Path,
    evaluator: &str,
    driver: BystanderDriver,
    lock: bool,
    mut show: impl FnMut(&Shown, &[Criterion]),
) -> Result<u32, SessionError> {
    let _lock = if lock {
        Some(DbLock::acquire(
            db,
            &format!("bystander session {evaluator}"),
        )?)
    } else {
        None
    };
    let store = Store::open(db, Access::Existing)?;
    let protocol = frozen_protocol(&store)?;
    let e = store.participant(evaluator)?.ok_or_else(|| {
        SessionError::Refused(format!(
            "no participant {evaluator}: enrol them with `telestudy participant add --role bystander --code {evaluator}`"
        ))
    })?;
    if e.role != Role::Bystander {
        return Err(SessionError::Refused(format!(
            "{evaluator} is an operator; bystanders are other people"
        )));
    }
    ensure_sets(&store, &protocol)?;
    let members = store.set_members()?;
    let mut by_set: BTreeMap<i64, Vec<SetMember>> = BTreeMap::new();
    for m in members {
        by_set.entry(m.set_id).or_default().push(m);
    }
    let mut order: Vec<i64> = by_set.keys().copied().collect();
    let seed =
        protocol.study.seed ^ (u64::from(e.position) + 1).wrapping_mul(0x2545_f491_4f6c_dd1d);
    let mut rng = SplitMix64::new(seed);
    shuffle(&mut order, &mut rng);
    // The labels of every set, drawn up front so a resumed session shows the same.
    let mut labels: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
    for id in &order {
        let mut perm: Vec<usize> = (0..by_set[id].len()).collect();
        shuffle(&mut perm, &mut rng);
        labels.insert(*id, perm);
    }
    let done = store.evaluator_progress(e.id)?.ranked;
    let mut sim = SimBystander::for_evaluator(e.sim_seed.unwrap_or(seed));
    let criteria = protocol.bystanders.criteria.clone();
    let mut ranked = 0;
    for (position, id) in order.iter().enumerate() {
        let members = &by_set[id];
        let labelled: Vec<(char, SetMember)> = labels[id]
            .iter()
            .enumerate()
            .map(|(k, m)| ((b'A' + k as u8) as char, members[*m].clone()))
            .collect();
        if done.contains(id) {
            // Keep the draws of the simulated evaluator in step with a session that did not
            // stop.
            if matches!(driver, BystanderDriver::Auto) {
                rank_auto(&mut sim, &labelled, &criteria);
            }
            continue;
        }
        let shown = Shown {
            set_id: *id,
            task: members[0].task,
            labelled,
        };
        show(&shown, &criteria);
        let ranks: Vec<Vec<u8>> = match &driver {
            BystanderDriver::Auto => rank_auto(&mut sim, &shown.labelled, &criteria),
            BystanderDriver::Commands(rx) => loop {
                let Ok(orders) = rx.recv() else {
                    return Ok(ranked);
                };
                match ranks_from_orders(&orders, shown.labelled.len(), criteria.len()) {
                    Ok(r) => break r,
                    Err(why) => eprintln!("bystander: {why}; rank again"),
                }
            },
        };
        let presentation: Vec<Presentation> = shown
            .labelled
            .iter()
            .map(|(label, m)| Presentation {
                set_id: *id,
                position: position as u32,
                label: *label,
                member_id: m.member_id,
            })
            .collect();
        let rows: Vec<RankingRow> = criteria
            .iter()
            .zip(&ranks)
            .flat_map(|(c, r)| {
                shown
                    .labelled
                    .iter()
                    .zip(r)
                    .map(move |((_, m), rank)| RankingRow {
                        criterion: c.name().to_string(),
                        member_id: m.member_id,
                        rank: *rank,
                    })
            })
            .collect();
        store.record_ranking(e.id, &presentation, &rows)?;
        ranked += 1;
    }
    Ok(ranked)
}

fn rank_auto(
    sim: &mut SimBystander,
    labelled: &[(char, SetMember)],
    criteria: &[Criterion],
) -> Vec<Vec<u8>> {
    let empty: Vec<f64> = Vec::new();
    let seen: Vec<Seen<'_>> = labelled
        .iter()
        .map(|(_, m)| Seen {
            robot_features: m.grasp.as_ref().map_or(&empty, |g| &g.robot_features),
            human_features: m.grasp.as_ref().map_or(&empty, |g| &g.human_features),
        })
        .collect();
    sim.rank(labelled[0].1.task, &seen, criteria)
}

/// Ranks per member (in label order) from, per criterion, the labels best first; a full
/// ranking of every label, no ties.
pub fn ranks_from_orders(
    orders: &[Vec<char>],
    members: usize,
    criteria: usize,
) -> Result<Vec<Vec<u8>>, String> {
    if orders.len() != criteria {
        return Err(format!("{} rankings for {criteria} criteria", orders.len()));
    }
    orders
        .iter()
        .map(|o| {
            let mut r = vec![0u8; members];
            if o.len() != members {
                return Err(format!("rank all {members} grasps, each once"));
            }
            for (rank, label) in o.iter().enumerate() {
                let i = (label.to_ascii_uppercase() as u8).wrapping_sub(b'A') as usize;
                if i >= members || r[i] != 0 {
                    return Err(format!("{label:?} is not a label, or ranked twice"));
                }
                r[i] = rank as u8 + 1;
            }
            Ok(r)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_rankings_must_be_full_and_untied() {
        assert_eq!(
            ranks_from_orders(&[vec!['B', 'A', 'C']], 3, 1).unwrap(),
            [vec![2, 1, 3]]
        );
        assert!(ranks_from_orders(&[vec!['A', 'A', 'C']], 3, 1).is_err());
        assert!(ranks_from_orders(&[vec!['A', 'B']], 3, 1).is_err());
        assert!(ranks_from_orders(&[vec!['A', 'B', 'D']], 3, 1).is_err());
        assert!(ranks_from_orders(&[vec!['A', 'B', 'C']], 3, 2).is_err());
    }
}
