//! The analysis views, typed: what `telestudy report` computes its tables from (the same
//! rows an analyst gets from the views).

use planner::{Controller, Task};
use sqlx::Row;

use crate::schedule::{controller, task};
use crate::{Polarity, Result, Store, StoreError};

/// An analysed (not training) committed trial.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysedTrial {
    pub participant: String,
    pub controller: Controller,
    pub task: Task,
    pub success: bool,
    pub completion_s: Option<f64>,
}

/// One Likert answer.
#[derive(Debug, Clone, PartialEq)]
pub struct LikertRow {
    pub participant: String,
    pub trial_id: i64,
    pub controller: Controller,
    pub task: Task,
    pub item: String,
    pub polarity: Polarity,
    pub value: u8,
}

/// One rank a bystander gave.
#[derive(Debug, Clone, PartialEq)]
pub struct RankRow {
    pub evaluator: String,
    pub set_id: i64,
    pub task: Task,
    pub criterion: String,
    pub controller: Controller,
    pub rank: u8,
}

/// A committed trial as `trial_results` shows it, for a replay's title.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSummary {
    pub trial_id: i64,
    pub participant: String,
    pub block: i64,
    pub controller: Controller,
    pub task: Task,
    pub trial: i64,
    pub training: bool,
    pub outcome: String,
    pub attempts: i64,
    pub completion_s: Option<f64>,
}

impl Store {
    /// One row of `trial_results`.
    pub fn trial_summary(&self, trial_id: i64) -> Result<Option<TrialSummary>> {
        let row = self.block_on(
            sqlx::query(
                "SELECT trial_id, participant, block, controller, task, trial, training, outcome, \
                 attempts, completion_s FROM trial_results WHERE trial_id = ?",
            )
            .bind(trial_id)
            .fetch_optional(&self.pool),
        )?;
        row.map(|r| {
            Ok(TrialSummary {
                trial_id: r.get("trial_id"),
                participant: r.get("participant"),
                block: r.get("block"),
                controller: controller(&r.get::<String, _>("controller"))?,
                task: task(&r.get::<String, _>("task"))?,
                trial: r.get("trial"),
                training: r.get("training"),
                outcome: r.get::<Option<String>, _>("outcome").unwrap_or_default(),
                attempts: r.get::<Option<i64>, _>("attempts").unwrap_or(0),
                completion_s: r.get("completion_s"),
            })
        })
        .transpose()
    }

    /// `trial_results` without the training trials.
    pub fn analysed_trial_rows(&self) -> Result<Vec<AnalysedTrial>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT participant, controller, task, success, completion_s FROM trial_results \
                 WHERE training = 0 ORDER BY trial_id",
            )
            .fetch_all(&self.pool),
        )?;
        rows.iter()
            .map(|r| {
                Ok(AnalysedTrial {
                    participant: r.get("participant"),
                    controller: controller(&r.get::<String, _>("controller"))?,
                    task: task(&r.get::<String, _>("task"))?,
                    success: r.get::<Option<bool>, _>("success").unwrap_or(false),
                    completion_s: r.get("completion_s"),
                })
            })
            .collect()
    }

    /// `likert_answers`.
    pub fn likert_rows(&self) -> Result<Vec<LikertRow>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT participant, trial_id, controller, task, item, polarity, value \
                 FROM likert_answers ORDER BY trial_id, item",
            )
            .fetch_all(&self.pool),
        )?;
        rows.iter()
            .map(|r| {
                let pol: String = r.get("polarity");
                let value: i64 = r.get("value");
                Ok(LikertRow {
                    participant: r.get("participant"),
                    trial_id: r.get("trial_id"),
                    controller: controller(&r.get::<String, _>("controller"))?,
                    task: task(&r.get::<String, _>("task"))?,
                    item: r.get("item"),
                    polarity: Polarity::parse(&pol)
                        .ok_or_else(|| StoreError::Corrupt(format!("polarity {pol:?}")))?,
                    value: u8::try_from(value)
                        .map_err(|_| StoreError::Corrupt(format!("answer {value}")))?,
                })
            })
            .collect()
    }

    /// `rankings_long`.
    pub fn rank_rows(&self) -> Result<Vec<RankRow>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT evaluator, set_id, task, criterion, controller, rank FROM rankings_long \
                 ORDER BY evaluator, set_id, criterion, controller",
            )
            .fetch_all(&self.pool),
        )?;
        rows.iter()
            .map(|r| {
                let rank: i64 = r.get("rank");
                Ok(RankRow {
                    evaluator: r.get("evaluator"),
                    set_id: r.get("set_id"),
                    task: task(&r.get::<String, _>("task"))?,
                    criterion: r.get("criterion"),
                    controller: controller(&r.get::<String, _>("controller"))?,
                    rank: u8::try_from(rank)
                        .map_err(|_| StoreError::Corrupt(format!("rank {rank}")))?,
                })
            })
            .collect()
    }
}
