//! Bystander sets (the same operator, task and trial index under each controller), what each
//! evaluator was shown, and their rankings.

use planner::{Controller, Task};
use sqlx::Row;

use crate::schedule::{controller, task};
use crate::{Grasp, Result, Store, StoreError};

/// A committed analysed run that can be a member of a set, with the grasp it ended in.
#[derive(Debug, Clone, PartialEq)]
pub struct SetCandidate {
    pub operator_id: i64,
    pub operator: String,
    pub task: Task,
    pub trial: u32,
    /// 0-based block index (a controller may have several blocks, e.g. Mimic).
    pub block: u32,
    pub controller: Controller,
    pub run_id: i64,
}

/// A set to create: one run per controller.
#[derive(Debug, Clone, PartialEq)]
pub struct NewSet {
    pub task: Task,
    pub operator_id: i64,
    pub trial: u32,
    pub members: Vec<(Controller, i64)>,
}

/// A set member as stored, with its grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct SetMember {
    pub set_id: i64,
    pub task: Task,
    pub member_id: i64,
    pub controller: Controller,
    pub run_id: i64,
    pub grasp: Option<Grasp>,
}

/// One member of a set as an evaluator saw it: at `position` in the evaluator's order, under
/// `label`.
#[derive(Debug, Clone, PartialEq)]
pub struct Presentation {
    pub set_id: i64,
    pub position: u32,
    pub label: char,
    pub member_id: i64,
}

/// One ranking: `member_id` got `rank` (1 best … 3) on `criterion`.
#[derive(Debug, Clone, PartialEq)]
pub struct RankingRow {
    pub criterion: String,
    pub member_id: i64,
    pub rank: u8,
}

/// How far an evaluator got.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluatorProgress {
    pub sets: u32,
    pub ranked: Vec<i64>,
}

fn floats(s: Option<String>) -> Result<Option<Vec<f64>>> {
    s.map(|s| serde_json::from_str(&s).map_err(|e| StoreError::Corrupt(format!("grasp: {e}"))))
        .transpose()
}

impl Store {
    /// Every committed analysed run with a grasp, by operator, task, trial and block.
    pub fn set_candidates(&self) -> Result<Vec<SetCandidate>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT p.id AS operator_id, p.code, r.task, t.trial, b.idx AS block, r.controller, r.id AS run_id \
                 FROM runs r JOIN trials t ON t.id = r.trial_id JOIN blocks b ON b.id = t.block_id \
                 JOIN participants p ON p.id = t.participant_id JOIN grasps g ON g.run_id = r.id \
                 WHERE r.state = 'committed' AND t.training = 0 \
                 ORDER BY p.position, r.task, t.trial, b.idx",
            )
            .fetch_all(&self.pool),
        )?;
        rows.into_iter()
            .map(|r| {
                Ok(SetCandidate {
                    operator_id: r.get("operator_id"),
                    operator: r.get("code"),
                    task: task(&r.get::<String, _>("task"))?,
                    trial: r.get::<i64, _>("trial") as u32,
                    block: r.get::<i64, _>("block") as u32,
                    controller: controller(&r.get::<String, _>("controller"))?,
                    run_id: r.get("run_id"),
                })
            })
            .collect()
    }

    /// Creates the study's bystander sets, once: they are frozen like the protocol.
    pub fn create_sets(&self, sets: &[NewSet]) -> Result<()> {
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            let existing: i64 = sqlx::query_scalar("SELECT count(*) FROM bystander_sets")
                .fetch_one(&mut *tx)
                .await?;
            if existing > 0 {
                return Ok(Err(StoreError::refused(
                    "the bystander sets exist already; they are never redrawn",
                )));
            }
            for s in sets {
                let id: i64 = sqlx::query_scalar(
                    "INSERT INTO bystander_sets (task, operator_id, trial) VALUES (?, ?, ?) RETURNING id",
                )
                .bind(s.task.name())
                .bind(s.operator_id)
                .bind(i64::from(s.trial))
                .fetch_one(&mut *tx)
                .await?;
                for (c, run) in &s.members {
                    sqlx::query("INSERT INTO set_members (set_id, controller, run_id) VALUES (?, ?, ?)")
                        .bind(id)
                        .bind(c.name())
                        .bind(run)
                        .execute(&mut *tx)
                        .await?;
                }
            }
            tx.commit().await?;
            Ok::<_, sqlx::Error>(Ok(()))
        })?
    }

    /// Every set member with its grasp, by set.
    pub fn set_members(&self) -> Result<Vec<SetMember>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT s.id AS set_id, s.task, m.id AS member_id, m.controller, m.run_id, \
                   g.plan_utime, g.human_features, g.robot_features, g.p_task, g.p_robot, g.objective, \
                   g.arm_position, g.arm_orientation, g.finger_turns \
                 FROM set_members m JOIN bystander_sets s ON s.id = m.set_id \
                 LEFT JOIN grasps g ON g.run_id = m.run_id ORDER BY s.id, m.id",
            )
            .fetch_all(&self.pool),
        )?;
        rows.into_iter()
            .map(|r| {
                let grasp = match r.get::<Option<i64>, _>("plan_utime") {
                    None => None,
                    Some(plan_utime) => Some(Grasp {
                        plan_utime,
                        human_features: floats(r.get("human_features"))?.unwrap_or_default(),
                        robot_features: floats(r.get("robot_features"))?.unwrap_or_default(),
                        p_task: floats(r.get("p_task"))?.unwrap_or_default(),
                        p_robot: floats(r.get("p_robot"))?.unwrap_or_default(),
                        objective: r.get("objective"),
                        arm_position: floats(r.get("arm_position"))?,
                        arm_orientation: floats(r.get("arm_orientation"))?,
                        finger_turns: floats(r.get("finger_turns"))?,
                    }),
                };
                Ok(SetMember {
                    set_id: r.get("set_id"),
                    task: task(&r.get::<String, _>("task"))?,
                    member_id: r.get("member_id"),
                    controller: controller(&r.get::<String, _>("controller"))?,
                    run_id: r.get("run_id"),
                    grasp,
                })
            })
            .collect()
    }

    /// Records what an evaluator saw of one set and how they ranked it, in one transaction.
    pub fn record_ranking(
        &self,
        evaluator_id: i64,
        shown: &[Presentation],
        rankings: &[RankingRow],
    ) -> Result<()> {
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            for p in shown {
                sqlx::query(
                    "INSERT INTO presentations (evaluator_id, set_id, position, label, member_id) \
                     VALUES (?, ?, ?, ?, ?)",
                )
                .bind(evaluator_id)
                .bind(p.set_id)
                .bind(i64::from(p.position))
                .bind(p.label.to_string())
                .bind(p.member_id)
                .execute(&mut *tx)
                .await?;
            }
            let set_id = shown.first().map(|p| p.set_id);
            for k in rankings {
                sqlx::query(
                    "INSERT INTO rankings (evaluator_id, set_id, criterion, member_id, rank) \
                     VALUES (?, ?, ?, ?, ?)",
                )
                .bind(evaluator_id)
                .bind(set_id)
                .bind(&k.criterion)
                .bind(k.member_id)
                .bind(i64::from(k.rank))
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// The sets an evaluator has ranked.
    pub fn evaluator_progress(&self, evaluator_id: i64) -> Result<EvaluatorProgress> {
        let sets: i64 = self.block_on(
            sqlx::query_scalar("SELECT count(*) FROM bystander_sets").fetch_one(&self.pool),
        )?;
        let ranked: Vec<i64> = self.block_on(
            sqlx::query_scalar(
                "SELECT DISTINCT set_id FROM rankings WHERE evaluator_id = ? ORDER BY set_id",
            )
            .bind(evaluator_id)
            .fetch_all(&self.pool),
        )?;
        Ok(EvaluatorProgress {
            sets: sets as u32,
            ranked,
        })
    }
}
