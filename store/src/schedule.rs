//! Participants and their planned trials (stored at enrolment).

use planner::{Controller, Task};
use sqlx::Row;

use crate::{rfc3339, Result, Store, StoreError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    Operator,
    Bystander,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Bystander => "bystander",
        }
    }

    pub fn parse(s: &str) -> Option<Role> {
        match s {
            "operator" => Some(Role::Operator),
            "bystander" => Some(Role::Bystander),
            _ => None,
        }
    }
}

pub(crate) fn task(s: &str) -> Result<Task> {
    Task::parse(s).ok_or_else(|| StoreError::Corrupt(format!("task {s:?}")))
}

pub(crate) fn controller(s: &str) -> Result<Controller> {
    Controller::parse(s).ok_or_else(|| StoreError::Corrupt(format!("controller {s:?}")))
}

/// A new participant (its position in the role is given by the caller, who computed the
/// schedule from it).
#[derive(Debug, Clone, PartialEq)]
pub struct NewParticipant {
    pub code: String,
    pub role: Role,
    pub position: u32,
    pub gain: Option<f64>,
    pub sim_seed: Option<u64>,
    pub enrolled_utime: i64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ParticipantRow {
    pub id: i64,
    pub code: String,
    pub role: Role,
    pub position: u32,
    pub gain: Option<f64>,
    pub sim_seed: Option<u64>,
    pub enrolled_at: String,
    /// Operators: planned analysed trials, and how many are committed.
    pub planned: u32,
    pub committed: u32,
}

/// One block of an operator's schedule: its controller and its trials in session order.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedBlock {
    pub controller: Controller,
    pub trials: Vec<PlannedTrial>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlannedTrial {
    pub task: Task,
    /// This task's trial number within the block (training and analysed numbered apart).
    pub trial: u32,
    pub training: bool,
}

/// A planned trial as stored, with what became of it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRow {
    pub id: i64,
    pub ord: u32,
    /// 0-based block index.
    pub block: u32,
    pub controller: Controller,
    pub task: Task,
    pub trial: u32,
    pub training: bool,
    /// Runs so far (aborted ones included).
    pub runs: u32,
    pub committed: bool,
}

impl Store {
    /// The position the next participant of `role` gets.
    pub fn next_position(&self, role: Role) -> Result<u32> {
        let n: i64 = self.block_on(
            sqlx::query_scalar("SELECT count(*) FROM participants WHERE role = ?")
                .bind(role.name())
                .fetch_one(&self.pool),
        )?;
        Ok(n as u32)
    }

    /// Enrols a participant and stores its schedule (operators), in one transaction.
    pub fn add_participant(&self, p: &NewParticipant, schedule: &[PlannedBlock]) -> Result<i64> {
        if self.study()?.is_none() {
            return Err(StoreError::refused(format!(
                "{} holds no study yet: run `telestudy init` first",
                self.path.display()
            )));
        }
        if self.participant(&p.code)?.is_some() {
            return Err(StoreError::refused(format!(
                "participant {} is already enrolled; nothing was changed",
                p.code
            )));
        }
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO participants (code, role, position, gain, simulated, sim_seed, enrolled_at) \
                 VALUES (?, ?, ?, ?, ?, ?, ?) RETURNING id",
            )
            .bind(&p.code)
            .bind(p.role.name())
            .bind(i64::from(p.position))
            .bind(p.gain)
            .bind(i64::from(p.sim_seed.is_some()))
            .bind(p.sim_seed.map(|s| s as i64))
            .bind(rfc3339(p.enrolled_utime))
            .fetch_one(&mut *tx)
            .await?;
            let mut ord = 0i64;
            for (b, block) in schedule.iter().enumerate() {
                let block_id: i64 = sqlx::query_scalar(
                    "INSERT INTO blocks (participant_id, idx, controller) VALUES (?, ?, ?) RETURNING id",
                )
                .bind(id)
                .bind(b as i64)
                .bind(block.controller.name())
                .fetch_one(&mut *tx)
                .await?;
                for t in &block.trials {
                    sqlx::query(
                        "INSERT INTO trials (participant_id, block_id, ord, task, trial, training) \
                         VALUES (?, ?, ?, ?, ?, ?)",
                    )
                    .bind(id)
                    .bind(block_id)
                    .bind(ord)
                    .bind(t.task.name())
                    .bind(i64::from(t.trial))
                    .bind(i64::from(t.training))
                    .execute(&mut *tx)
                    .await?;
                    ord += 1;
                }
            }
            tx.commit().await?;
            Ok::<_, sqlx::Error>(id)
        })
        .map_err(StoreError::from)
    }

    pub fn participant(&self, code: &str) -> Result<Option<ParticipantRow>> {
        Ok(self.participants()?.into_iter().find(|p| p.code == code))
    }

    /// Every participant, operators first, in enrolment order.
    pub fn participants(&self) -> Result<Vec<ParticipantRow>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT p.id, p.code, p.role, p.position, p.gain, p.sim_seed, p.enrolled_at, \
                   (SELECT count(*) FROM trials t WHERE t.participant_id = p.id AND t.training = 0) AS planned, \
                   (SELECT count(*) FROM trials t JOIN runs r ON r.trial_id = t.id \
                      WHERE t.participant_id = p.id AND t.training = 0 AND r.state = 'committed') AS committed \
                 FROM participants p ORDER BY p.role DESC, p.position",
            )
            .fetch_all(&self.pool),
        )?;
        rows.into_iter()
            .map(|r| {
                let role: String = r.get("role");
                Ok(ParticipantRow {
                    id: r.get("id"),
                    code: r.get("code"),
                    role: Role::parse(&role)
                        .ok_or_else(|| StoreError::Corrupt(format!("role {role:?}")))?,
                    position: r.get::<i64, _>("position") as u32,
                    gain: r.get("gain"),
                    sim_seed: r.get::<Option<i64>, _>("sim_seed").map(|s| s as u64),
                    enrolled_at: r.get("enrolled_at"),
                    planned: r.get::<i64, _>("planned") as u32,
                    committed: r.get::<i64, _>("committed") as u32,
                })
            })
            .collect()
    }

    /// A participant's planned trials in session order, with their runs.
    pub fn schedule(&self, participant_id: i64) -> Result<Vec<TrialRow>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT t.id, t.ord, b.idx AS block, b.controller, t.task, t.trial, t.training, \
                   (SELECT count(*) FROM runs r WHERE r.trial_id = t.id) AS runs, \
                   EXISTS (SELECT 1 FROM runs r WHERE r.trial_id = t.id AND r.state = 'committed') AS committed \
                 FROM trials t JOIN blocks b ON b.id = t.block_id \
                 WHERE t.participant_id = ? ORDER BY t.ord",
            )
            .bind(participant_id)
            .fetch_all(&self.pool),
        )?;
        rows.into_iter()
            .map(|r| {
                Ok(TrialRow {
                    id: r.get("id"),
                    ord: r.get::<i64, _>("ord") as u32,
                    block: r.get::<i64, _>("block") as u32,
                    controller: controller(&r.get::<String, _>("controller"))?,
                    task: task(&r.get::<String, _>("task"))?,
                    trial: r.get::<i64, _>("trial") as u32,
                    training: r.get::<i64, _>("training") != 0,
                    runs: r.get::<i64, _>("runs") as u32,
                    committed: r.get::<bool, _>("committed"),
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::fresh;

    pub fn block(c: Controller) -> PlannedBlock {
        PlannedBlock {
            controller: c,
            trials: Task::ALL
                .iter()
                .map(|t| PlannedTrial {
                    task: *t,
                    trial: 1,
                    training: false,
                })
                .collect(),
        }
    }

    #[test]
    fn enrolment_stores_the_schedule_and_refuses_duplicates() {
        let (_d, s) = fresh();
        let p = NewParticipant {
            code: "P01".into(),
            role: Role::Operator,
            position: 0,
            gain: Some(1.0),
            sim_seed: None,
            enrolled_utime: 0,
        };
        assert!(s.add_participant(&p, &[]).is_err(), "no study yet");
        s.init_study(&crate::tests::study()).unwrap();
        let id = s
            .add_participant(&p, &[block(Controller::Mimic), block(Controller::Knitro)])
            .unwrap();
        let sched = s.schedule(id).unwrap();
        assert_eq!(sched.len(), 6);
        assert_eq!(sched[3].controller, Controller::Knitro);
        assert_eq!(sched[3].ord, 3);
        let e = s.add_participant(&p, &[]).unwrap_err().to_string();
        assert!(e.contains("already enrolled"), "{e}");
        assert_eq!(s.participants().unwrap().len(), 1);
        assert_eq!(s.participants().unwrap()[0].planned, 6);
        assert_eq!(s.next_position(Role::Operator).unwrap(), 1);
    }
}
