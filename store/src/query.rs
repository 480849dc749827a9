//! Arbitrary read-only SQL (`telestudy sql`, `telestudy export`): whatever the statement,
//! nothing can be written (the connection runs with `PRAGMA query_only`).

use sqlx::{Column, Row, TypeInfo, ValueRef};

use crate::{Result, Store, StoreError};

/// One SQLite value, as stored.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Null,
    Integer(i64),
    Real(f64),
    Text(String),
    Blob(Vec<u8>),
}

/// Column names and rows of a query.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QueryResult {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Value>>,
}

/// The views that are a contract for analysis tools (ARCHITECTURE.md, "The store").
pub const VIEWS: [&str; 5] = [
    "trial_results",
    "likert_answers",
    "rankings_long",
    "hand_samples",
    "plans",
];

impl Store {
    /// A contract view (one of [`VIEWS`]), ordered by its first three columns.
    pub fn view_rows(&self, view: &str) -> Result<QueryResult> {
        if !VIEWS.contains(&view) {
            return Err(StoreError::refused(format!(
                "{view} is not one of the views ({})",
                VIEWS.join(", ")
            )));
        }
        self.query_read_only(&format!("SELECT * FROM {view} ORDER BY 1, 2, 3"))
    }

    /// How every participant's sessions stand (`telestudy session status`).
    pub fn session_status(&self) -> Result<QueryResult> {
        self.query_read_only(
            "SELECT p.code, p.role, \
               (SELECT count(*) FROM trials t WHERE t.participant_id = p.id) AS planned, \
               (SELECT count(*) FROM trials t JOIN runs r ON r.trial_id = t.id \
                  WHERE t.participant_id = p.id AND r.state = 'committed') AS committed, \
               (SELECT count(*) FROM trials t JOIN runs r ON r.trial_id = t.id \
                  WHERE t.participant_id = p.id AND r.state = 'aborted') AS aborted, \
               (SELECT count(*) FROM sessions s WHERE s.participant_id = p.id) AS sessions, \
               (SELECT coalesce(s.end_reason, 'running') FROM sessions s \
                  WHERE s.participant_id = p.id ORDER BY s.id DESC LIMIT 1) AS last \
             FROM participants p ORDER BY p.role DESC, p.position",
        )
    }

    /// The analysed trials: controller, task, success, completion_s.
    pub fn analysed_trials(&self) -> Result<QueryResult> {
        self.query_read_only(
            "SELECT controller, task, success, completion_s FROM trial_results WHERE training = 0",
        )
    }

    /// Per controller: the mean answer (negative items reversed on the scale) and the count.
    pub fn likert_means(&self, points: u8) -> Result<QueryResult> {
        self.query_read_only(&format!(
            "SELECT controller, avg(CASE polarity WHEN 'negative' THEN {} - value ELSE value END), count(*) \
             FROM likert_answers GROUP BY controller ORDER BY controller",
            u32::from(points) + 1
        ))
    }

    /// Per criterion and controller: the mean bystander rank and the count.
    pub fn mean_ranks(&self) -> Result<QueryResult> {
        self.query_read_only(
            "SELECT criterion, controller, avg(rank), count(*) FROM rankings_long GROUP BY 1, 2 ORDER BY 1, 2",
        )
    }

    /// Runs one statement with writes forbidden, whatever it says.
    pub fn query_read_only(&self, sql: &str) -> Result<QueryResult> {
        self.block_on(async {
            let mut conn = self.pool.acquire().await?;
            sqlx::query("PRAGMA query_only = ON")
                .execute(&mut *conn)
                .await?;
            let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
                .fetch_all(&mut *conn)
                .await;
            // Back to how the pool's connection was (read-only stores keep it on anyway).
            let reset = sqlx::query("PRAGMA query_only = OFF")
                .execute(&mut *conn)
                .await;
            let rows = rows?;
            if !self.read_only {
                reset?;
            }
            let columns = match rows.first() {
                Some(r) => r.columns().iter().map(|c| c.name().to_string()).collect(),
                // No rows: the statement still knows its columns.
                None => {
                    use sqlx::{Executor, Statement};
                    let st = (&mut *conn)
                        .prepare(sqlx::SqlSafeStr::into_sql_str(sqlx::AssertSqlSafe(sql)))
                        .await?;
                    st.columns().iter().map(|c| c.name().to_string()).collect()
                }
            };
            let mut out = Vec::with_capacity(rows.len());
            for r in &rows {
                let mut vals = Vec::with_capacity(r.len());
                for i in 0..r.len() {
                    let raw = r.try_get_raw(i)?;
                    let v = if raw.is_null() {
                        Value::Null
                    } else {
                        match raw.type_info().name() {
                            "INTEGER" => Value::Integer(r.try_get(i)?),
                            "REAL" => Value::Real(r.try_get(i)?),
                            "BLOB" => Value::Blob(r.try_get(i)?),
                            _ => Value::Text(r.try_get(i)?),
                        }
                    };
                    vals.push(v);
                }
                out.push(vals);
            }
            Ok::<_, sqlx::Error>(QueryResult { columns, rows: out })
        })
        .map_err(|e| match e {
            sqlx::Error::Database(d) if d.message().contains("readonly") => {
                StoreError::refused(format!(
                    "telestudy sql is read-only: {}; nothing was changed",
                    d.message()
                ))
            }
            e => StoreError::Sql(e),
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::tests::{fresh, study};

    #[test]
    fn only_the_contract_views_are_exported_by_name() {
        let (_d, s) = fresh();
        s.init_study(&study()).unwrap();
        for v in super::VIEWS {
            let q = s.view_rows(v).unwrap();
            assert!(q.rows.is_empty() && !q.columns.is_empty(), "{v}");
        }
        let e = s.view_rows("participants; DROP TABLE runs").unwrap_err();
        assert!(e.to_string().contains("is not one of the views"), "{e}");
        assert!(s.view_rows("runs").is_err());
    }
}
