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

impl Store {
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
