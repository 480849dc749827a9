//! Sessions, runs of planned trials, their commits (outcome, attempts, grasp, answers, node
//! health, per-channel counts in one transaction), and experimenter events.

use planner::{Controller, Gain, Task};
use sqlx::Row;

use crate::schedule::{controller, task};
use crate::{rfc3339, Result, Store, StoreError};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionMode {
    /// Against nodes already on the LAN.
    Live,
    /// The simulated rig as processes (`--sim`).
    Sim,
    /// The simulated rig in this process, virtual time.
    Lockstep,
    /// A bystander ranking session.
    Bystander,
}

impl SessionMode {
    pub fn name(self) -> &'static str {
        match self {
            SessionMode::Live => "live",
            SessionMode::Sim => "sim",
            SessionMode::Lockstep => "lockstep",
            SessionMode::Bystander => "bystander",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    Running,
    Aborted,
    Committed,
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Outcome {
    Success,
    /// The cup fell.
    Fell,
    /// The protocol's attempt limit was reached without success.
    AttemptLimit,
    /// The protocol's time limit was reached without success.
    Timeout,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Fell => "fell",
            Outcome::AttemptLimit => "attempt_limit",
            Outcome::Timeout => "timeout",
        }
    }

    pub fn parse(s: &str) -> Option<Outcome> {
        [
            Outcome::Success,
            Outcome::Fell,
            Outcome::AttemptLimit,
            Outcome::Timeout,
        ]
        .into_iter()
        .find(|o| o.name() == s)
    }
}

/// Who decided the outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decider {
    /// The simulated world's verdict (or the protocol's limits).
    World,
    /// The experimenter's mark.
    Experimenter,
}

impl Decider {
    fn name(self) -> &'static str {
        match self {
            Decider::World => "world",
            Decider::Experimenter => "experimenter",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttemptResult {
    Success,
    Slip,
    Fell,
}

impl AttemptResult {
    fn name(self) -> &'static str {
        match self {
            AttemptResult::Success => "success",
            AttemptResult::Slip => "slip",
            AttemptResult::Fell => "fell",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attempt {
    pub idx: u32,
    pub utime: i64,
    pub result: AttemptResult,
}

/// The grasp at the end of a run (see the `grasps` table).
#[derive(Debug, Clone, PartialEq)]
pub struct Grasp {
    pub plan_utime: i64,
    pub human_features: Vec<f64>,
    pub robot_features: Vec<f64>,
    pub p_task: Vec<f64>,
    pub p_robot: Vec<f64>,
    pub objective: f64,
    pub arm_position: Option<Vec<f64>>,
    pub arm_orientation: Option<Vec<f64>>,
    pub finger_turns: Option<Vec<f64>>,
}

/// A node's last heartbeat during a run.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeHealth {
    pub node: String,
    pub state: i8,
    pub messages_in: i64,
    pub messages_out: i64,
    pub decode_errors: i64,
    pub seq_gaps: i64,
    pub detail: String,
    pub beat_utime: i64,
}

/// What one channel carried during a run.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelStat {
    pub channel: String,
    pub messages: u64,
    pub bytes: u64,
    pub seq_gaps: i64,
    pub decode_errors: u64,
}

/// Everything a finished trial records, committed in one transaction.
#[derive(Debug, Clone, PartialEq)]
pub struct RunCommit {
    pub run_id: i64,
    pub end_utime: i64,
    pub outcome: Outcome,
    pub decided_by: Decider,
    pub attempts: Vec<Attempt>,
    pub completion_s: Option<f64>,
    pub hand_path_m: f64,
    pub robot_path_m: f64,
    pub grasp: Option<Grasp>,
    /// One value per questionnaire item, in order; none for training trials.
    pub answers: Vec<u8>,
    pub health: Vec<NodeHealth>,
    pub channels: Vec<ChannelStat>,
}

/// An executed run, as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    pub id: i64,
    pub trial_id: i64,
    pub run: u32,
    pub state: RunState,
    pub controller: Controller,
    pub task: Task,
    pub outcome: Option<Outcome>,
    pub attempts: Option<u32>,
    pub completion_s: Option<f64>,
    pub abort_reason: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    Note,
    Pause,
    Resume,
    /// The experimenter decided an outcome (or overrode the world's).
    Override,
    /// Another attempt: the cup stood up again.
    Retry,
    Estop,
    EstopReset,
    Abort,
    /// This orchestrator took over from one that died.
    Takeover,
    /// A trial started without every required stream, confirmed by the experimenter.
    MissingStreams,
    Quit,
}

impl EventKind {
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Note => "note",
            EventKind::Pause => "pause",
            EventKind::Resume => "resume",
            EventKind::Override => "override",
            EventKind::Retry => "retry",
            EventKind::Estop => "estop",
            EventKind::EstopReset => "estop_reset",
            EventKind::Abort => "abort",
            EventKind::Takeover => "takeover",
            EventKind::MissingStreams => "missing_streams",
            EventKind::Quit => "quit",
        }
    }
}

fn json(v: &[f64]) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "[]".into())
}

impl Store {
    pub fn begin_session(
        &self,
        participant_id: i64,
        mode: SessionMode,
        host: &str,
        pid: u32,
        utime: i64,
    ) -> Result<i64> {
        Ok(self.block_on(
            sqlx::query_scalar(
                "INSERT INTO sessions (participant_id, mode, host, pid, started_at) \
                 VALUES (?, ?, ?, ?, ?) RETURNING id",
            )
            .bind(participant_id)
            .bind(mode.name())
            .bind(host)
            .bind(i64::from(pid))
            .bind(rfc3339(utime))
            .fetch_one(&self.pool),
        )?)
    }

    pub fn end_session(&self, session_id: i64, reason: &str, utime: i64) -> Result<()> {
        self.block_on(
            sqlx::query(
                "UPDATE sessions SET ended_at = ?, end_reason = ? WHERE id = ? AND ended_at IS NULL",
            )
            .bind(rfc3339(utime))
            .bind(reason)
            .bind(session_id)
            .execute(&self.pool),
        )?;
        Ok(())
    }

    /// Cleans up after an orchestrator that died (the caller holds the database's lock, so no
    /// other one is alive): its sessions end as 'crashed' and its running runs become aborted,
    /// each with a `takeover` event in `session_id`. Returns the aborted runs.
    pub fn take_over(&self, session_id: i64, utime: i64) -> Result<Vec<i64>> {
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            let runs: Vec<i64> =
                sqlx::query_scalar("SELECT id FROM runs WHERE state = 'running' ORDER BY id")
                    .fetch_all(&mut *tx)
                    .await?;
            for r in &runs {
                sqlx::query(
                    "UPDATE runs SET state = 'aborted', ended_at = ?, \
                       abort_reason = 'the orchestrator stopped during the trial' WHERE id = ?",
                )
                .bind(rfc3339(utime))
                .bind(r)
                .execute(&mut *tx)
                .await?;
                sqlx::query(
                    "INSERT INTO events (session_id, run_id, at, utime, kind, detail) \
                     VALUES (?, ?, ?, ?, 'takeover', 'run aborted: its orchestrator stopped')",
                )
                .bind(session_id)
                .bind(r)
                .bind(rfc3339(utime))
                .bind(utime)
                .execute(&mut *tx)
                .await?;
            }
            sqlx::query(
                "UPDATE sessions SET ended_at = ?, end_reason = 'crashed' \
                 WHERE ended_at IS NULL AND id != ?",
            )
            .bind(rfc3339(utime))
            .bind(session_id)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok::<_, sqlx::Error>(runs)
        })
        .map_err(StoreError::from)
    }

    /// Starts a run of a planned trial (refused when the trial is committed already).
    pub fn begin_run(
        &self,
        session_id: i64,
        trial_id: i64,
        (controller, task, gain): (Controller, Task, Gain),
        utime: i64,
    ) -> Result<i64> {
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            let (runs, committed): (i64, bool) = sqlx::query_as(
                "SELECT count(*), coalesce(max(state = 'committed'), 0) FROM runs WHERE trial_id = ?",
            )
            .bind(trial_id)
            .fetch_one(&mut *tx)
            .await?;
            if committed {
                return Ok(Err(StoreError::refused(format!(
                    "trial {trial_id} is committed already"
                ))));
            }
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO runs (trial_id, session_id, run, state, controller, task, gain, \
                   started_at, start_utime) VALUES (?, ?, ?, 'running', ?, ?, ?, ?, ?) RETURNING id",
            )
            .bind(trial_id)
            .bind(session_id)
            .bind(runs + 1)
            .bind(controller.name())
            .bind(task.name())
            .bind(gain.get())
            .bind(rfc3339(utime))
            .bind(utime)
            .fetch_one(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok::<_, sqlx::Error>(Ok(id))
        })?
    }

    /// Abandons a running run (it stays, with its messages; the trial is run again).
    /// Marks a running run aborted with its reason, and what its channels carried up to then
    /// (`channel_stats`, as a committed run's: gaps are counted per channel and run either way).
    pub fn abort_run(
        &self,
        run_id: i64,
        reason: &str,
        utime: i64,
        channels: &[ChannelStat],
    ) -> Result<()> {
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            let done = sqlx::query(
                "UPDATE runs SET state = 'aborted', ended_at = ?, end_utime = ?, abort_reason = ? \
                 WHERE id = ? AND state = 'running'",
            )
            .bind(rfc3339(utime))
            .bind(utime)
            .bind(reason)
            .bind(run_id)
            .execute(&mut *tx)
            .await?;
            if done.rows_affected() == 1 {
                insert_channel_stats(&mut tx, run_id, channels).await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// Commits a finished run: outcome, attempts, grasp, answers, node health and channel
    /// counts, all or nothing. Answers must cover every item, within its scale.
    pub fn commit_run(&self, c: &RunCommit) -> Result<()> {
        let items = self.block_on(
            sqlx::query("SELECT id, points FROM likert_items ORDER BY idx").fetch_all(&self.pool),
        )?;
        let training: bool = self.block_on(
            sqlx::query_scalar(
                "SELECT t.training FROM runs r JOIN trials t ON t.id = r.trial_id WHERE r.id = ?",
            )
            .bind(c.run_id)
            .fetch_optional(&self.pool),
        )?
        .ok_or_else(|| StoreError::refused(format!("no run {}", c.run_id)))?;
        let want = if training { 0 } else { items.len() };
        if c.answers.len() != want {
            return Err(StoreError::refused(format!(
                "{} answers for {want} questionnaire items",
                c.answers.len()
            )));
        }
        for (a, item) in c.answers.iter().zip(&items) {
            let points: i64 = item.get("points");
            if !(1..=points).contains(&i64::from(*a)) {
                return Err(StoreError::refused(format!(
                    "answer {a} is outside the scale 1..{points}"
                )));
            }
        }
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            let done = sqlx::query(
                "UPDATE runs SET state = 'committed', ended_at = ?, end_utime = ?, outcome = ?, \
                   decided_by = ?, attempts = ?, completion_s = ?, hand_path_m = ?, robot_path_m = ? \
                 WHERE id = ? AND state = 'running'",
            )
            .bind(rfc3339(c.end_utime))
            .bind(c.end_utime)
            .bind(c.outcome.name())
            .bind(c.decided_by.name())
            .bind(c.attempts.len() as i64)
            .bind(c.completion_s)
            .bind(c.hand_path_m)
            .bind(c.robot_path_m)
            .bind(c.run_id)
            .execute(&mut *tx)
            .await?;
            if done.rows_affected() != 1 {
                return Ok(Err(StoreError::refused(format!(
                    "run {} is not running (committed or aborted already)",
                    c.run_id
                ))));
            }
            for a in &c.attempts {
                sqlx::query("INSERT INTO attempts (run_id, idx, utime, result) VALUES (?, ?, ?, ?)")
                    .bind(c.run_id)
                    .bind(i64::from(a.idx))
                    .bind(a.utime)
                    .bind(a.result.name())
                    .execute(&mut *tx)
                    .await?;
            }
            if let Some(g) = &c.grasp {
                sqlx::query(
                    "INSERT INTO grasps (run_id, plan_utime, human_features, robot_features, p_task, \
                       p_robot, objective, arm_position, arm_orientation, finger_turns) \
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(c.run_id)
                .bind(g.plan_utime)
                .bind(json(&g.human_features))
                .bind(json(&g.robot_features))
                .bind(json(&g.p_task))
                .bind(json(&g.p_robot))
                .bind(g.objective)
                .bind(g.arm_position.as_deref().map(json))
                .bind(g.arm_orientation.as_deref().map(json))
                .bind(g.finger_turns.as_deref().map(json))
                .execute(&mut *tx)
                .await?;
            }
            for (a, item) in c.answers.iter().zip(&items) {
                sqlx::query("INSERT INTO answers (run_id, item_id, value) VALUES (?, ?, ?)")
                    .bind(c.run_id)
                    .bind(item.get::<i64, _>("id"))
                    .bind(i64::from(*a))
                    .execute(&mut *tx)
                    .await?;
            }
            for h in &c.health {
                sqlx::query(
                    "INSERT INTO node_health (run_id, node, state, messages_in, messages_out, \
                       decode_errors, seq_gaps, detail, beat_utime) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(c.run_id)
                .bind(&h.node)
                .bind(i64::from(h.state))
                .bind(h.messages_in)
                .bind(h.messages_out)
                .bind(h.decode_errors)
                .bind(h.seq_gaps)
                .bind(&h.detail)
                .bind(h.beat_utime)
                .execute(&mut *tx)
                .await?;
            }
            insert_channel_stats(&mut tx, c.run_id, &c.channels).await?;
            tx.commit().await?;
            Ok::<_, sqlx::Error>(Ok(()))
        })?
    }

    /// Records an experimenter (or orchestrator) event.
    pub fn event(
        &self,
        session_id: i64,
        run_id: Option<i64>,
        kind: EventKind,
        detail: &str,
        utime: i64,
    ) -> Result<()> {
        self.block_on(
            sqlx::query(
                "INSERT INTO events (session_id, run_id, at, utime, kind, detail) VALUES (?, ?, ?, ?, ?, ?)",
            )
            .bind(session_id)
            .bind(run_id)
            .bind(rfc3339(utime))
            .bind(utime)
            .bind(kind.name())
            .bind(detail)
            .execute(&self.pool),
        )?;
        Ok(())
    }

    /// Every run of a participant's trials, in the order they were started.
    pub fn runs(&self, participant_id: i64) -> Result<Vec<RunRow>> {
        let rows = self.block_on(
            sqlx::query(
                "SELECT r.id, r.trial_id, r.run, r.state, r.controller, r.task, r.outcome, \
                   r.attempts, r.completion_s, r.abort_reason \
                 FROM runs r JOIN trials t ON t.id = r.trial_id \
                 WHERE t.participant_id = ? ORDER BY r.id",
            )
            .bind(participant_id)
            .fetch_all(&self.pool),
        )?;
        rows.into_iter()
            .map(|r| {
                let state = match r.get::<String, _>("state").as_str() {
                    "running" => RunState::Running,
                    "aborted" => RunState::Aborted,
                    "committed" => RunState::Committed,
                    other => return Err(StoreError::Corrupt(format!("run state {other:?}"))),
                };
                let outcome = r
                    .get::<Option<String>, _>("outcome")
                    .map(|o| {
                        Outcome::parse(&o)
                            .ok_or_else(|| StoreError::Corrupt(format!("outcome {o:?}")))
                    })
                    .transpose()?;
                Ok(RunRow {
                    id: r.get("id"),
                    trial_id: r.get("trial_id"),
                    run: r.get::<i64, _>("run") as u32,
                    state,
                    controller: controller(&r.get::<String, _>("controller"))?,
                    task: task(&r.get::<String, _>("task"))?,
                    outcome,
                    attempts: r.get::<Option<i64>, _>("attempts").map(|a| a as u32),
                    completion_s: r.get("completion_s"),
                    abort_reason: r.get("abort_reason"),
                })
            })
            .collect()
    }
}

/// A run's `channel_stats` rows (committed or aborted alike), in the caller's transaction.
async fn insert_channel_stats(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    run_id: i64,
    channels: &[ChannelStat],
) -> Result<(), sqlx::Error> {
    for s in channels {
        sqlx::query(
            "INSERT INTO channel_stats (run_id, channel, messages, bytes, seq_gaps, decode_errors) \
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(run_id)
        .bind(&s.channel)
        .bind(s.messages as i64)
        .bind(s.bytes as i64)
        .bind(s.seq_gaps)
        .bind(s.decode_errors as i64)
        .execute(&mut **tx)
        .await?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::{NewParticipant, PlannedBlock, PlannedTrial, Role};
    use crate::tests::{fresh, study};

    fn enrolled() -> (tempfile::TempDir, Store, i64, Vec<i64>) {
        let (d, s) = fresh();
        s.init_study(&study()).unwrap();
        let trials = [(Task::Use, false), (Task::Use, true)]
            .map(|(task, training)| PlannedTrial {
                task,
                trial: 1,
                training,
            })
            .to_vec();
        let p = s
            .add_participant(
                &NewParticipant {
                    code: "P01".into(),
                    role: Role::Operator,
                    position: 0,
                    gain: None,
                    sim_seed: None,
                    enrolled_utime: 0,
                },
                &[PlannedBlock {
                    controller: Controller::Knitro,
                    trials,
                }],
            )
            .unwrap();
        let ids = s.schedule(p).unwrap().iter().map(|t| t.id).collect();
        (d, s, p, ids)
    }

    fn commit(run_id: i64, answers: Vec<u8>) -> RunCommit {
        RunCommit {
            run_id,
            end_utime: 10,
            outcome: Outcome::Success,
            decided_by: Decider::World,
            attempts: vec![Attempt {
                idx: 1,
                utime: 5,
                result: AttemptResult::Success,
            }],
            completion_s: Some(1.0),
            hand_path_m: 0.5,
            robot_path_m: 0.4,
            grasp: None,
            answers,
            health: vec![],
            channels: vec![],
        }
    }

    #[test]
    fn a_trial_commits_once_with_every_answer_in_range() {
        let (_d, s, p, trials) = enrolled();
        let sess = s
            .begin_session(p, SessionMode::Lockstep, "h", 1, 0)
            .unwrap();
        let key = (Controller::Knitro, Task::Use, Gain::ONE);
        let r1 = s.begin_run(sess, trials[0], key, 1).unwrap();
        s.abort_run(r1, "test", 2, &[]).unwrap();
        let r2 = s.begin_run(sess, trials[0], key, 3).unwrap();
        for bad in [vec![], vec![4], vec![4, 8], vec![0, 3]] {
            assert!(s.commit_run(&commit(r2, bad)).is_err());
        }
        s.commit_run(&commit(r2, vec![7, 1])).unwrap();
        assert!(s.commit_run(&commit(r2, vec![7, 1])).is_err(), "once");
        assert!(s.begin_run(sess, trials[0], key, 4).is_err());
        let runs = s.runs(p).unwrap();
        assert_eq!(runs.len(), 2);
        assert_eq!((runs[0].state, runs[0].run), (RunState::Aborted, 1));
        assert_eq!((runs[1].state, runs[1].run), (RunState::Committed, 2));
        // A training trial takes no answers.
        let t = s.begin_run(sess, trials[1], key, 5).unwrap();
        assert!(s.commit_run(&commit(t, vec![1, 1])).is_err());
        s.commit_run(&commit(t, vec![])).unwrap();
        let q = s
            .query_read_only("SELECT count(*) FROM likert_answers")
            .unwrap();
        assert_eq!(q.rows[0][0], crate::Value::Integer(2));
    }

    #[test]
    fn a_takeover_aborts_what_a_dead_orchestrator_left_running() {
        let (_d, s, p, trials) = enrolled();
        let dead = s.begin_session(p, SessionMode::Sim, "h", 1, 0).unwrap();
        let r = s
            .begin_run(
                dead,
                trials[0],
                (Controller::Knitro, Task::Use, Gain::ONE),
                1,
            )
            .unwrap();
        let next = s.begin_session(p, SessionMode::Sim, "h", 2, 5).unwrap();
        assert_eq!(s.take_over(next, 6).unwrap(), vec![r]);
        assert_eq!(s.runs(p).unwrap()[0].state, RunState::Aborted);
        let ev = s
            .query_read_only("SELECT kind, run_id FROM events")
            .unwrap();
        assert_eq!(ev.rows.len(), 1);
        let ended = s
            .query_read_only("SELECT end_reason FROM sessions ORDER BY id")
            .unwrap();
        assert_eq!(ended.rows[0][0], crate::Value::Text("crashed".into()));
        assert_eq!(ended.rows[1][0], crate::Value::Null);
    }
}
