//! The message log: every LCM message of a session, as received, written in batches of
//! multi-row INSERTs (one transaction per batch); HAND_POSE and GRASP_PLAN during runs are
//! also decoded into rows (the `hand_samples` and `plans` views). A message whose row
//! re-encodes to exactly its payload (the writer checks, byte for byte) is stored once, as
//! the row, with an empty payload: readers get the bytes back through the caller's
//! [`Encode`], which is where the LCM types live (the store knows none).

use sqlx::sqlite::SqliteRow;
use sqlx::{QueryBuilder, Row};

use crate::{Result, Store, StoreError};

/// Rows per INSERT statement: well below SQLite's 32 766 bound variables for the widest table.
const ROWS_PER_STATEMENT: usize = 400;

/// One received message.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedMessage {
    pub session_id: i64,
    /// The run it arrived during; `None` between trials.
    pub run_id: Option<i64>,
    pub recv_utime: i64,
    /// The message's own `utime`, if it decoded far enough to have one.
    pub utime: Option<i64>,
    pub channel: String,
    pub payload: Vec<u8>,
    pub decoded: Option<Decoded>,
    /// `decoded` re-encodes to exactly `payload` (checked by whoever set it): the payload is
    /// stored as the row alone (ignored without a `decoded` row).
    pub payload_in_row: bool,
}

/// Re-encodes a decoded row into the message it came from (`None`: this row cannot be).
pub type Encode = fn(&Decoded) -> Option<Vec<u8>>;

/// Which messages: every one, a session's, or a run's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageScope {
    All,
    Session(i64),
    Run(i64),
}

/// A run's time span: (run id, start µs, end µs if it ended).
pub type RunSpan = (i64, i64, Option<i64>);

/// A message as stored.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StoredMessage {
    pub id: i64,
    pub session_id: i64,
    pub run_id: Option<i64>,
    pub recv_utime: i64,
    pub channel: String,
    pub payload: Vec<u8>,
}

/// What a session's message log holds and what it could not hold (`log_stats`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LogStats {
    /// Messages written.
    pub logged: u64,
    /// Received but refused by the writer's full queue.
    pub dropped: u64,
    pub batches: u64,
    /// Published but never received, as counted from sequence numbers and heartbeats.
    pub lost: u64,
    /// Datagrams the listening socket dropped (the kernel's count); `None` where there is no
    /// socket to ask (memq://).
    pub socket_overflow: Option<u64>,
    pub publishers: Vec<PublisherLoss>,
    pub nodes: Vec<NodeLoss>,
}

/// One publisher's messages on one channel (`log_publishers`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PublisherLoss {
    pub publisher: String,
    pub channel: String,
    pub received: u64,
    /// Messages missing in its sequence numbers (net of those that arrived late).
    pub seq_gaps: u64,
    /// Messages that arrived after later ones (a reordering link).
    pub late: u64,
    /// Messages received twice (a duplicating link).
    pub duplicates: u64,
}

/// One node's heartbeats against what was received from it (`log_nodes`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeLoss {
    pub node: String,
    pub heartbeats: u64,
    /// `messages_out` of its first heartbeat heard.
    pub first_out: i64,
    /// `messages_out` of its last heartbeat heard.
    pub messages_out: i64,
    /// Its messages received from its first heartbeat up to (not including) its last.
    pub received: u64,
    /// `messages_out - first_out - received`, at least 0, plus what earlier lives of the node
    /// lost (a node that restarted counts from zero again).
    pub lost: u64,
    /// Its last heartbeat heard said STOPPING.
    pub farewell: bool,
    /// µs its clock was ahead of the orchestrator's at the end (less the least delay, over its
    /// last eight heartbeats: `rig::clock::ClockOffset`), and the least and the most over the
    /// session.
    pub clock_ahead_us: Option<i64>,
    pub clock_ahead_least_us: Option<i64>,
    pub clock_ahead_most_us: Option<i64>,
}

/// The decoded columns of a message during a run.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    Hand(Box<HandRow>),
    Plan(Box<PlanRow>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct HandRow {
    pub utime: i64,
    pub seq: i64,
    pub tracking: bool,
    pub confidence: f64,
    /// x, y, z; quaternion w, x, y, z; thumb … little (missing values are NULL).
    pub position: [Option<f64>; 3],
    pub orientation: [Option<f64>; 4],
    pub fingers: [Option<f64>; 5],
    /// `hand_pose_t.lost`; `None` for a version-1 message (schema 4 on), which had no reason.
    pub lost: Option<i64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlanRow {
    pub utime: i64,
    pub seq: i64,
    pub hand_seq: i64,
    pub controller: Option<String>,
    pub status: i8,
    pub objective: f64,
    pub iterations: i32,
    pub solve_us: i32,
    pub gamma: f64,
    pub p_task: [Option<f64>; 3],
    pub robot: [Option<f64>; 9],
    pub human: [Option<f64>; 9],
    /// P^R per task combination.
    pub p_robot: [Option<f64>; 8],
    /// The hand sample's own utime, the arbitration weights and the status text: only what
    /// it takes to re-encode the message (NULL in rows logged before schema 3).
    pub hand_utime: Option<i64>,
    pub weights: [Option<f64>; 9],
    pub status_text: Option<String>,
}

impl LoggedMessage {
    /// The payload's fingerprint (its first 8 bytes, big-endian), as SQLite's signed integer.
    fn fingerprint(&self) -> Option<i64> {
        self.payload
            .get(..8)
            .and_then(|b| b.try_into().ok())
            .map(i64::from_be_bytes)
    }
}

impl Store {
    /// Appends a batch of messages in one transaction; returns how many were written.
    pub fn insert_messages(&self, batch: &[LoggedMessage]) -> Result<usize> {
        if batch.is_empty() {
            return Ok(0);
        }
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            // One writer appends messages (the session's, under the database lock), so ids
            // can be given here and the decoded rows can refer to them.
            let last: Option<i64> = sqlx::query_scalar("SELECT max(id) FROM messages")
                .fetch_one(&mut *tx)
                .await?;
            let first = last.unwrap_or(0) + 1;
            let ids: Vec<i64> = (first..first + batch.len() as i64).collect();
            for (chunk, ids) in batch
                .chunks(ROWS_PER_STATEMENT)
                .zip(ids.chunks(ROWS_PER_STATEMENT))
            {
                let mut q = QueryBuilder::new(
                    "INSERT INTO messages (id, session_id, run_id, recv_utime, utime, channel, fingerprint, payload) ",
                );
                q.push_values(chunk.iter().zip(ids), |mut b, (m, id)| {
                    b.push_bind(*id)
                        .push_bind(m.session_id)
                        .push_bind(m.run_id)
                        .push_bind(m.recv_utime)
                        .push_bind(m.utime)
                        .push_bind(m.channel.clone())
                        .push_bind(m.fingerprint())
                        .push_bind(if m.payload_in_row && m.decoded.is_some() {
                            Vec::new()
                        } else {
                            m.payload.clone()
                        });
                });
                q.build().execute(&mut *tx).await?;
                let hands: Vec<(i64, i64, &HandRow)> = chunk
                    .iter()
                    .zip(ids)
                    .filter_map(|(m, id)| match (&m.decoded, m.run_id) {
                        (Some(Decoded::Hand(h)), Some(run)) => Some((*id, run, h.as_ref())),
                        _ => None,
                    })
                    .collect();
                if !hands.is_empty() {
                    let mut q = QueryBuilder::new(
                        "INSERT INTO hand_pose_rows (message_id, run_id, utime, seq, tracking, confidence, \
                         x, y, z, qw, qx, qy, qz, thumb, index_finger, middle, ring, little, lost) ",
                    );
                    q.push_values(hands, |mut b, (id, run, h)| {
                        b.push_bind(id)
                            .push_bind(run)
                            .push_bind(h.utime)
                            .push_bind(h.seq)
                            .push_bind(h.tracking)
                            .push_bind(h.confidence);
                        for v in h.position.iter().chain(&h.orientation).chain(&h.fingers) {
                            b.push_bind(*v);
                        }
                        b.push_bind(h.lost);
                    });
                    q.build().execute(&mut *tx).await?;
                }
                let plans: Vec<(i64, i64, &PlanRow)> = chunk
                    .iter()
                    .zip(ids)
                    .filter_map(|(m, id)| match (&m.decoded, m.run_id) {
                        (Some(Decoded::Plan(p)), Some(run)) => Some((*id, run, p.as_ref())),
                        _ => None,
                    })
                    .collect();
                if !plans.is_empty() {
                    let mut q = QueryBuilder::new(
                        "INSERT INTO plan_rows (message_id, run_id, utime, seq, hand_seq, controller, \
                         status, objective, iterations, solve_us, gamma, p_use, p_transfer, p_handover, \
                         r_x, r_y, r_z, r_rx, r_ry, r_rz, r_f1, r_f2, r_f3, \
                         h_x, h_y, h_z, h_rx, h_ry, h_rz, h_f1, h_f2, h_f3, \
                         pr_0, pr_1, pr_2, pr_3, pr_4, pr_5, pr_6, pr_7, hand_utime, status_text, \
                         w_0, w_1, w_2, w_3, w_4, w_5, w_6, w_7, w_8) ",
                    );
                    q.push_values(plans, |mut b, (id, run, p)| {
                        b.push_bind(id)
                            .push_bind(run)
                            .push_bind(p.utime)
                            .push_bind(p.seq)
                            .push_bind(p.hand_seq)
                            .push_bind(p.controller.clone())
                            .push_bind(i64::from(p.status))
                            .push_bind(p.objective)
                            .push_bind(i64::from(p.iterations))
                            .push_bind(i64::from(p.solve_us))
                            .push_bind(p.gamma);
                        for v in p
                            .p_task
                            .iter()
                            .chain(&p.robot)
                            .chain(&p.human)
                            .chain(&p.p_robot)
                        {
                            b.push_bind(*v);
                        }
                        b.push_bind(p.hand_utime).push_bind(p.status_text.clone());
                        for v in &p.weights {
                            b.push_bind(*v);
                        }
                    });
                    q.build().execute(&mut *tx).await?;
                }
            }
            tx.commit().await?;
            Ok::<_, sqlx::Error>(batch.len())
        })
        .map_err(Into::into)
    }

    /// What the message writer did in a session (kept up to date as it goes).
    /// The session's log accounting, replacing what was stored before (one transaction):
    /// `log_stats` and its `log_publishers` and `log_nodes` rows.
    pub fn log_stats(&self, session_id: i64, s: &LogStats) -> Result<()> {
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            sqlx::query(
                "INSERT INTO log_stats (session_id, logged, dropped, batches, lost, socket_overflow) \
                 VALUES (?, ?, ?, ?, ?, ?) \
                 ON CONFLICT (session_id) DO UPDATE SET logged = excluded.logged, \
                   dropped = excluded.dropped, batches = excluded.batches, lost = excluded.lost, \
                   socket_overflow = excluded.socket_overflow",
            )
            .bind(session_id)
            .bind(s.logged as i64)
            .bind(s.dropped as i64)
            .bind(s.batches as i64)
            .bind(s.lost as i64)
            .bind(s.socket_overflow.map(|v| v as i64))
            .execute(&mut *tx)
            .await?;
            sqlx::query("DELETE FROM log_publishers WHERE session_id = ?")
                .bind(session_id)
                .execute(&mut *tx)
                .await?;
            sqlx::query("DELETE FROM log_nodes WHERE session_id = ?")
                .bind(session_id)
                .execute(&mut *tx)
                .await?;
            for p in &s.publishers {
                sqlx::query(
                    "INSERT INTO log_publishers (session_id, publisher, channel, received, seq_gaps, \
                     late, duplicates) VALUES (?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(session_id)
                .bind(&p.publisher)
                .bind(&p.channel)
                .bind(p.received as i64)
                .bind(p.seq_gaps as i64)
                .bind(p.late as i64)
                .bind(p.duplicates as i64)
                .execute(&mut *tx)
                .await?;
            }
            for n in &s.nodes {
                sqlx::query(
                    "INSERT INTO log_nodes (session_id, node, heartbeats, first_out, messages_out, \
                     received, lost, farewell, clock_ahead_us, clock_ahead_least_us, \
                     clock_ahead_most_us) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(session_id)
                .bind(&n.node)
                .bind(n.heartbeats as i64)
                .bind(n.first_out)
                .bind(n.messages_out)
                .bind(n.received as i64)
                .bind(n.lost as i64)
                .bind(n.farewell)
                .bind(n.clock_ahead_us)
                .bind(n.clock_ahead_least_us)
                .bind(n.clock_ahead_most_us)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await
        })?;
        Ok(())
    }

    /// A session's runs, by start; `None` for no such session.
    pub fn session_runs(&self, session_id: i64) -> Result<Option<Vec<RunSpan>>> {
        let exists: Option<i64> = self.block_on(
            sqlx::query_scalar("SELECT id FROM sessions WHERE id = ?")
                .bind(session_id)
                .fetch_optional(&self.pool),
        )?;
        if exists.is_none() {
            return Ok(None);
        }
        let rows: Vec<RunSpan> = self.block_on(
            sqlx::query_as(
                "SELECT id, start_utime, end_utime FROM runs WHERE session_id = ? ORDER BY start_utime",
            )
            .bind(session_id)
            .fetch_all(&self.pool),
        )?;
        Ok(Some(rows))
    }

    /// Whether `session_id` holds a message of `channel` received at `recv_utime` with these
    /// bytes (an import that is already there).
    pub fn holds_message(
        &self,
        session_id: i64,
        recv_utime: i64,
        channel: &str,
        payload: &[u8],
        encode: Encode,
    ) -> Result<bool> {
        let mut found: Vec<StoredMessage> = self.block_on(
            sqlx::query_as(
                "SELECT id, session_id, run_id, recv_utime, channel, payload FROM messages \
                 WHERE session_id = ? AND recv_utime = ? AND channel = ?",
            )
            .bind(session_id)
            .bind(recv_utime)
            .bind(channel)
            .fetch_all(&self.pool),
        )?;
        self.give_back_payloads(&mut found, encode)?;
        Ok(found.iter().any(|m| m.payload == payload))
    }

    /// The committed run of a trial (`trial_results.trial_id`), if it has one.
    pub fn committed_run(&self, trial_id: i64) -> Result<Option<i64>> {
        Ok(self.block_on(
            sqlx::query_scalar::<_, i64>(
                "SELECT id FROM runs WHERE trial_id = ? AND state = 'committed'",
            )
            .bind(trial_id)
            .fetch_optional(&self.pool),
        )?)
    }

    /// Up to `limit` messages with ids above `after` (in id order: the order received),
    /// restricted to one session or one run, each with its payload byte for byte (re-encoded
    /// by `encode` where only its row is stored): for reading a log of any size page by page.
    pub fn messages_after(
        &self,
        scope: MessageScope,
        after: i64,
        limit: u32,
        encode: Encode,
    ) -> Result<Vec<StoredMessage>> {
        let (sql, value) = match scope {
            MessageScope::All => (
                "SELECT id, session_id, run_id, recv_utime, channel, payload FROM messages \
                 WHERE id > ? ORDER BY id LIMIT ?",
                None,
            ),
            MessageScope::Session(s) => (
                "SELECT id, session_id, run_id, recv_utime, channel, payload FROM messages \
                 WHERE id > ? AND session_id = ? ORDER BY id LIMIT ?",
                Some(s),
            ),
            MessageScope::Run(r) => (
                "SELECT id, session_id, run_id, recv_utime, channel, payload FROM messages \
                 WHERE id > ? AND run_id = ? ORDER BY id LIMIT ?",
                Some(r),
            ),
        };
        let mut q = sqlx::query_as::<_, StoredMessage>(sql).bind(after);
        if let Some(v) = value {
            q = q.bind(v);
        }
        let mut page = self.block_on(q.bind(i64::from(limit)).fetch_all(&self.pool))?;
        self.give_back_payloads(&mut page, encode)?;
        Ok(page)
    }

    /// Fills in the payloads that are stored as their rows: the rows of those messages alone,
    /// looked up by id (a JSON array bound as one value, so the statement stays static) and
    /// re-encoded as they stream.
    fn give_back_payloads(&self, page: &mut [StoredMessage], encode: Encode) -> Result<()> {
        use futures_util::TryStreamExt;
        let held: Vec<i64> = page
            .iter()
            .filter(|m| m.payload.is_empty())
            .map(|m| m.id)
            .collect();
        if held.is_empty() {
            return Ok(());
        }
        let ids = serde_json::to_string(&held).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        let mut bytes: std::collections::HashMap<i64, Option<Vec<u8>>> =
            std::collections::HashMap::with_capacity(held.len());
        self.block_on(async {
            for (sql, row_of) in [
                (
                    HAND_ROWS,
                    hand_row as fn(&SqliteRow) -> Result<Decoded, sqlx::Error>,
                ),
                (PLAN_ROWS, plan_row),
            ] {
                let mut rows = sqlx::query(sql).bind(&ids).fetch(&self.pool);
                while let Some(row) = rows.try_next().await? {
                    bytes.insert(row.try_get(0)?, encode(&row_of(&row)?));
                }
            }
            Ok::<_, StoreError>(())
        })?;
        // A row exists only for a payload that decoded (8 bytes of fingerprint at least): an
        // empty payload without one is an empty message, as received.
        for m in page.iter_mut().filter(|m| m.payload.is_empty()) {
            if let Some(again) = bytes.remove(&m.id) {
                m.payload = again.ok_or_else(|| {
                    StoreError::Corrupt(format!(
                        "message {} ({}) is stored as a row that does not re-encode",
                        m.id, m.channel
                    ))
                })?;
            }
        }
        Ok(())
    }
}

/// The rows of the messages whose ids are in the JSON array bound, in the order
/// [`hand_row`] and [`plan_row`] read them (the message id first).
const HAND_ROWS: &str = "SELECT message_id, utime, seq, tracking, confidence, x, y, z, \
     qw, qx, qy, qz, thumb, index_finger, middle, ring, little, lost \
     FROM hand_pose_rows WHERE message_id IN (SELECT value FROM json_each(?))";
const PLAN_ROWS: &str = "SELECT message_id, utime, seq, hand_seq, controller, status, \
     objective, iterations, solve_us, gamma, p_use, p_transfer, p_handover, \
     r_x, r_y, r_z, r_rx, r_ry, r_rz, r_f1, r_f2, r_f3, \
     h_x, h_y, h_z, h_rx, h_ry, h_rz, h_f1, h_f2, h_f3, \
     pr_0, pr_1, pr_2, pr_3, pr_4, pr_5, pr_6, pr_7, hand_utime, status_text, \
     w_0, w_1, w_2, w_3, w_4, w_5, w_6, w_7, w_8 \
     FROM plan_rows WHERE message_id IN (SELECT value FROM json_each(?))";

fn hand_row(row: &SqliteRow) -> Result<Decoded, sqlx::Error> {
    let v: [_; 12] = reals(row, 5)?;
    Ok(Decoded::Hand(Box::new(HandRow {
        utime: row.try_get(1)?,
        seq: row.try_get(2)?,
        tracking: row.try_get(3)?,
        confidence: row.try_get(4)?,
        position: [v[0], v[1], v[2]],
        orientation: [v[3], v[4], v[5], v[6]],
        fingers: [v[7], v[8], v[9], v[10], v[11]],
        lost: row.try_get(17)?,
    })))
}

fn plan_row(row: &SqliteRow) -> Result<Decoded, sqlx::Error> {
    Ok(Decoded::Plan(Box::new(PlanRow {
        utime: row.try_get(1)?,
        seq: row.try_get(2)?,
        hand_seq: row.try_get(3)?,
        controller: row.try_get(4)?,
        status: row.try_get(5)?,
        objective: row.try_get(6)?,
        iterations: row.try_get(7)?,
        solve_us: row.try_get(8)?,
        gamma: row.try_get(9)?,
        p_task: reals(row, 10)?,
        robot: reals(row, 13)?,
        human: reals(row, 22)?,
        p_robot: reals(row, 31)?,
        hand_utime: row.try_get(39)?,
        status_text: row.try_get(40)?,
        weights: reals(row, 41)?,
    })))
}

/// `N` nullable REAL columns from `from` on.
fn reals<const N: usize>(row: &SqliteRow, from: usize) -> Result<[Option<f64>; N], sqlx::Error> {
    let mut a = [None; N];
    for (k, v) in a.iter_mut().enumerate() {
        *v = row.try_get(from + k)?;
    }
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::fresh;
    use crate::{NewParticipant, PlannedBlock, PlannedTrial, Role};
    use planner::{Controller, Gain, Task};

    /// A study with one operator planned `blocks`, and a session of theirs: (participant, session).
    fn session(s: &Store, blocks: &[PlannedBlock]) -> (i64, i64) {
        s.init_study(&crate::tests::study()).unwrap();
        let p = s
            .add_participant(
                &NewParticipant {
                    code: "P".into(),
                    role: Role::Operator,
                    position: 0,
                    gain: None,
                    sim_seed: None,
                    enrolled_utime: 0,
                },
                blocks,
            )
            .unwrap();
        let sess = s
            .begin_session(p, crate::SessionMode::Lockstep, "h", 1, 0)
            .unwrap();
        (p, sess)
    }

    fn no_rows(_: &Decoded) -> Option<Vec<u8>> {
        None
    }

    /// A stand-in codec: what matters is that the store hands back what it gives.
    fn toy(d: &Decoded) -> Option<Vec<u8>> {
        Some(
            match d {
                Decoded::Hand(h) => format!(
                    "hand {} {} {:?} {:?}",
                    h.utime, h.seq, h.position, h.fingers
                ),
                Decoded::Plan(p) => format!(
                    "plan {} {:?} {:?} {:?} {:?}",
                    p.utime, p.hand_utime, p.weights, p.status_text, p.p_robot
                ),
            }
            .into_bytes(),
        )
    }

    #[test]
    fn rows_stand_in_for_their_payloads_and_come_back_byte_for_byte() {
        let (_d, s) = fresh();
        let (p, sess) = session(
            &s,
            &[PlannedBlock {
                controller: Controller::Knitro,
                trials: vec![PlannedTrial {
                    task: Task::Use,
                    trial: 1,
                    training: false,
                }],
            }],
        );
        let trial_id = s.schedule(p).unwrap()[0].id;
        let run = s
            .begin_run(
                sess,
                trial_id,
                (Controller::Knitro, Task::Use, Gain::ONE),
                1,
            )
            .unwrap();
        let hand = Decoded::Hand(Box::new(HandRow {
            utime: 7,
            seq: 3,
            tracking: true,
            confidence: 0.5,
            position: [Some(0.1), Some(-0.2), Some(1e-300)],
            orientation: [Some(1.0), Some(0.0), Some(0.0), Some(0.0)],
            fingers: [Some(0.25); 5],
            lost: Some(0),
        }));
        let plan = |hand_utime| {
            Decoded::Plan(Box::new(PlanRow {
                utime: 9,
                seq: 4,
                hand_seq: 3,
                controller: Some("knitro".into()),
                status: 0,
                objective: 0.125,
                iterations: 12,
                solve_us: 300,
                gamma: 0.3,
                p_task: [Some(0.8), Some(0.1), Some(0.1)],
                robot: [Some(1.0 / 3.0); 9],
                human: [Some(2.0); 9],
                p_robot: [Some(0.125); 8],
                hand_utime,
                weights: [Some(0.9); 9],
                status_text: Some("ok".into()),
            }))
        };
        let message = |channel: &str, decoded: Option<Decoded>, in_row: bool| {
            let payload = decoded
                .as_ref()
                .and_then(toy)
                .unwrap_or_else(|| b"raw bytes".to_vec());
            LoggedMessage {
                session_id: sess,
                run_id: Some(run),
                recv_utime: 100,
                utime: None,
                channel: channel.into(),
                payload,
                decoded,
                payload_in_row: in_row,
            }
        };
        let batch = vec![
            message("HAND_POSE", Some(hand.clone()), true),
            message("GRASP_PLAN", Some(plan(Some(7))), true),
            message("GRASP_PLAN", Some(plan(None)), false),
            // Without a row there is nothing to stand in: the payload is kept.
            message("OTHER", None, true),
        ];
        s.insert_messages(&batch).unwrap();
        let q = s
            .query_read_only("SELECT length(payload) FROM messages ORDER BY id")
            .unwrap();
        let lengths: Vec<_> = q.rows.iter().map(|r| r[0].clone()).collect();
        use crate::Value::Integer;
        let len = |m: &LoggedMessage| Integer(m.payload.len() as i64);
        assert_eq!(
            lengths,
            vec![Integer(0), Integer(0), len(&batch[2]), len(&batch[3])]
        );
        let back = s
            .messages_after(MessageScope::Run(run), 0, 10, toy)
            .unwrap();
        assert_eq!(back.len(), 4);
        for (m, b) in batch.iter().zip(&back) {
            assert_eq!((&m.channel, &m.payload), (&b.channel, &b.payload));
        }
        assert!(s
            .holds_message(sess, 100, "HAND_POSE", &batch[0].payload, toy)
            .unwrap());
        assert!(!s
            .holds_message(sess, 100, "HAND_POSE", b"other bytes", toy)
            .unwrap());
        // A codec that cannot re-encode the row: a clear error, not made-up bytes.
        let e = s
            .messages_after(MessageScope::Run(run), 0, 10, no_rows)
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("message 1 (HAND_POSE) is stored as a row that does not re-encode"),
            "{e}"
        );
    }

    #[test]
    fn messages_come_back_byte_for_byte() {
        let (_d, s) = fresh();
        let (_, sess) = session(&s, &[]);
        let batch: Vec<LoggedMessage> = (0..1000u32)
            .map(|i| LoggedMessage {
                session_id: sess,
                run_id: None,
                recv_utime: i64::from(i),
                utime: Some(i64::from(i)),
                channel: if i % 2 == 0 { "A" } else { "B" }.into(),
                payload: (0..(i % 300)).map(|b| (b * 7 + i) as u8).collect(),
                decoded: None,
                payload_in_row: false,
            })
            .collect();
        assert_eq!(s.insert_messages(&batch[..600]).unwrap(), 600);
        assert_eq!(s.insert_messages(&batch[600..]).unwrap(), 400);
        // Page by page, for an export: the same messages, none twice, none missed.
        for scope in [MessageScope::All, MessageScope::Session(sess)] {
            let (mut after, mut paged) = (0, Vec::new());
            loop {
                let page = s.messages_after(scope, after, 333, no_rows).unwrap();
                let Some(last) = page.last() else { break };
                after = last.id;
                paged.extend(page);
            }
            assert_eq!(paged.len(), 1000);
            for (m, p) in batch.iter().zip(&paged) {
                assert_eq!(
                    (m.recv_utime, &m.channel, &m.payload),
                    (p.recv_utime, &p.channel, &p.payload)
                );
            }
        }
        assert!(s
            .messages_after(MessageScope::Session(sess + 1), 0, 10, no_rows)
            .unwrap()
            .is_empty());
        assert!(s
            .messages_after(MessageScope::Run(1), 0, 10, no_rows)
            .unwrap()
            .is_empty());
        let stats = |logged, dropped, batches| LogStats {
            logged,
            dropped,
            batches,
            ..LogStats::default()
        };
        s.log_stats(sess, &stats(1000, 0, 2)).unwrap();
        s.log_stats(sess, &stats(1001, 3, 3)).unwrap();
        let q = s.query_read_only("SELECT dropped FROM log_stats").unwrap();
        assert_eq!(q.rows[0][0], crate::Value::Integer(3));
        // The loss accounting replaces the session's rows; an unmeasured overflow is NULL.
        let lossy = |lost, socket_overflow| LogStats {
            logged: 10,
            lost,
            socket_overflow,
            publishers: vec![PublisherLoss {
                publisher: "planner".into(),
                channel: "GRASP_PLAN".into(),
                received: 9,
                seq_gaps: lost,
                late: 1,
                duplicates: 2,
            }],
            nodes: vec![NodeLoss {
                node: "planner".into(),
                heartbeats: 3,
                first_out: 0,
                messages_out: 12,
                received: 11,
                lost: 1,
                farewell: true,
                clock_ahead_us: Some(80_000),
                clock_ahead_least_us: Some(-3),
                clock_ahead_most_us: None,
            }],
            ..LogStats::default()
        };
        s.log_stats(sess, &lossy(2, Some(5))).unwrap();
        s.log_stats(sess, &lossy(1, None)).unwrap();
        let q = s
            .query_read_only(
                "SELECT l.lost, l.socket_overflow IS NULL, (SELECT count(*) FROM log_publishers), \
                 (SELECT sum(seq_gaps) FROM log_publishers), (SELECT lost FROM log_nodes), \
                 (SELECT late + 10 * duplicates FROM log_publishers), \
                 (SELECT clock_ahead_us FROM log_nodes), \
                 (SELECT clock_ahead_most_us IS NULL FROM log_nodes) \
                 FROM log_stats l",
            )
            .unwrap();
        use crate::Value::Integer;
        assert_eq!(
            q.rows[0],
            vec![
                Integer(1),
                Integer(1),
                Integer(1),
                Integer(1),
                Integer(1),
                Integer(21),
                Integer(80_000),
                Integer(1)
            ]
        );
    }
}
