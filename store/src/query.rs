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

impl Value {
    pub fn cell(&self) -> Cell<'_> {
        match self {
            Value::Null => Cell::Null,
            Value::Integer(i) => Cell::Integer(*i),
            Value::Real(f) => Cell::Real(*f),
            Value::Text(s) => Cell::Text(s),
            Value::Blob(b) => Cell::Blob(b),
        }
    }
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

/// The statement that reads a contract view (one of [`VIEWS`]), ordered by its first three
/// columns (for `hand_samples` and `plans` the order of their indexes: no sort).
pub fn view_query(view: &str) -> Result<String> {
    if !VIEWS.contains(&view) {
        return Err(StoreError::refused(format!(
            "{view} is not one of the views ({})",
            VIEWS.join(", ")
        )));
    }
    Ok(format!("SELECT * FROM {view} ORDER BY 1, 2, 3"))
}

impl Store {
    /// A contract view (one of [`VIEWS`]), ordered by its first three columns.
    pub fn view_rows(&self, view: &str) -> Result<QueryResult> {
        self.query_read_only(&view_query(view)?)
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

    /// Runs one statement with writes forbidden, whatever it says, and collects its rows: for
    /// results whose size does not grow with the study (use [`Store::stream_read_only`] for
    /// the others).
    pub fn query_read_only(&self, sql: &str) -> Result<QueryResult> {
        let mut q = Collect(QueryResult::default());
        self.stream_read_only(sql, &mut q)?;
        Ok(q.0)
    }

    /// Runs one statement with writes forbidden and hands its rows to `sink` one at a time as
    /// SQLite steps them: memory stays flat whatever the result's size. The sink's first error
    /// stops the statement (a reader that went away, a full disk). Returns the rows handed over.
    pub fn stream_read_only<S: RowSink>(&self, sql: &str, sink: &mut S) -> Result<u64, S::Error> {
        self.block_on(self.read_only_job(sql, sink, false))
    }

    /// Like [`Store::stream_read_only`], but SQLite writes each row as one CSV line (RFC 4180:
    /// NULL is an empty field, blobs are lower-case hex, text is quoted where it holds a comma,
    /// a quote or a line end, numbers are SQLite's own text for them, which reads back as the
    /// same double) and hands it to [`RowSink::csv_line`]. Why: sqlx hands every value over
    /// from SQLite's thread as its own allocation, which made wide results 1.7 times slower
    /// than `sqlite3 -csv`; one value per row is not. A statement that cannot be wrapped in a
    /// `WITH` (a PRAGMA, several statements) streams through [`RowSink::row`] instead.
    pub fn stream_csv<S: RowSink>(&self, sql: &str, sink: &mut S) -> Result<u64, S::Error> {
        self.block_on(self.read_only_job(sql, sink, true))
    }

    /// [`Store::stream_csv`] for several statements at once, two at a time (each on its own
    /// connection, so SQLite works on two cores), each into its own sink; the first error
    /// stops them all. Returns the rows of each.
    pub fn stream_csv_all<S: RowSink>(
        &self,
        jobs: &mut [(String, S)],
    ) -> Result<Vec<u64>, S::Error> {
        let mut rows = Vec::with_capacity(jobs.len());
        for pair in jobs.chunks_mut(READERS) {
            rows.extend(self.block_on(async {
                // Both connections first: a statement waiting for its connection while the
                // other streams would time out (the pool's 30 s) on a large study.
                let mut conns = Vec::with_capacity(pair.len());
                for _ in 0..pair.len() {
                    conns.push(self.pool.acquire().await.map_err(refused_write)?);
                }
                futures_util::future::try_join_all(
                    pair.iter_mut()
                        .zip(conns)
                        .map(|((sql, sink), conn)| self.job_on(conn, sql, sink, true)),
                )
                .await
            })?);
        }
        Ok(rows)
    }

    async fn read_only_job<S: RowSink>(
        &self,
        sql: &str,
        sink: &mut S,
        csv: bool,
    ) -> Result<u64, S::Error> {
        let conn = self.pool.acquire().await.map_err(refused_write)?;
        self.job_on(conn, sql, sink, csv).await
    }

    async fn job_on<S: RowSink>(
        &self,
        mut conn: sqlx::pool::PoolConnection<sqlx::Sqlite>,
        sql: &str,
        sink: &mut S,
        csv: bool,
    ) -> Result<u64, S::Error> {
        sqlx::query("PRAGMA query_only = ON")
            .execute(&mut *conn)
            .await
            .map_err(refused_write)?;
        let wrapped = match csv {
            true => csv_statement(&mut conn, sql).await,
            false => None,
        };
        let n = match wrapped {
            Some((names, wrapped)) => each_line(&mut conn, &names, &wrapped, sink).await,
            None => each_row(&mut conn, sql, sink).await,
        };
        // Back to how the pool's connection was (read-only stores keep it on anyway).
        let reset = sqlx::query("PRAGMA query_only = OFF")
            .execute(&mut *conn)
            .await;
        let n = n?;
        if !self.read_only {
            reset.map_err(refused_write)?;
        }
        Ok(n)
    }
}

/// Connections a read-only store streams on at once (its pool's size).
pub(crate) const READERS: usize = 2;

/// Rows a stream takes before it lets the other stream of [`Store::stream_csv_all`] run: on
/// the store's one thread, a stream whose rows are always ready would otherwise never yield.
const FAIR_SHARE: u64 = 256;

/// The statement's columns and the statement that writes its rows as CSV lines, if it can
/// be wrapped (one SELECT, VALUES or WITH statement).
async fn csv_statement(
    conn: &mut sqlx::SqliteConnection,
    sql: &str,
) -> Option<(Vec<String>, String)> {
    use sqlx::{Executor, Statement};
    let body = sql.trim_end().trim_end_matches(';').trim_end();
    let st = (&mut *conn)
        .prepare(sqlx::SqlSafeStr::into_sql_str(sqlx::AssertSqlSafe(
            body.to_string(),
        )))
        .await
        .ok()?;
    let names: Vec<String> = st.columns().iter().map(|c| c.name().to_string()).collect();
    if names.is_empty() {
        return None;
    }
    // Positional names: the statement's own may repeat (`SELECT a.id, b.id`).
    let cols: Vec<String> = (0..names.len()).map(|i| format!("c{i}")).collect();
    // Numbers, most of the values, take the short way: `c = c + 0` holds exactly for an
    // INTEGER or REAL (or text that is already a number's canonical text), and costs no
    // function call; the rest is sorted out by type.
    let fields: Vec<String> = cols
        .iter()
        .map(|c| {
            format!(
                "iif({c} = {c} + 0, CAST({c} AS TEXT), CASE typeof({c}) WHEN 'null' THEN '' \
                 WHEN 'blob' THEN lower(hex({c})) \
                 WHEN 'text' THEN CASE WHEN instr({c}, ',') OR instr({c}, '\"') \
                   OR instr({c}, char(10)) OR instr({c}, char(13)) \
                   THEN '\"' || replace({c}, '\"', '\"\"') || '\"' ELSE {c} END \
                 ELSE CAST({c} AS TEXT) END)"
            )
        })
        .collect();
    // concat_ws: one pass over the line (a chain of `||` copies it once per field).
    let wrapped = format!(
        "WITH q({}) AS ({body}\n) SELECT concat_ws(',', {}) FROM q",
        cols.join(", "),
        fields.join(", ")
    );
    (&mut *conn)
        .prepare(sqlx::SqlSafeStr::into_sql_str(sqlx::AssertSqlSafe(
            wrapped.clone(),
        )))
        .await
        .ok()?;
    Some((names, wrapped))
}

async fn each_line<S: RowSink>(
    conn: &mut sqlx::SqliteConnection,
    names: &[String],
    wrapped: &str,
    sink: &mut S,
) -> Result<u64, S::Error> {
    use futures_util::TryStreamExt;
    sink.columns(names)?;
    let mut rows = sqlx::query(sqlx::AssertSqlSafe(wrapped.to_string())).fetch(&mut *conn);
    let mut n = 0;
    while let Some(r) = rows.try_next().await.map_err(refused_write)? {
        let line: &str = r.try_get(0).map_err(refused_write)?;
        sink.csv_line(line)?;
        n += 1;
        if n % FAIR_SHARE == 0 {
            tokio::task::yield_now().await;
        }
    }
    Ok(n)
}

/// One value of a streamed row, borrowed from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell<'a> {
    Null,
    Integer(i64),
    Real(f64),
    Text(&'a str),
    Blob(&'a [u8]),
}

impl Cell<'_> {
    pub fn to_value(self) -> Value {
        match self {
            Cell::Null => Value::Null,
            Cell::Integer(i) => Value::Integer(i),
            Cell::Real(f) => Value::Real(f),
            Cell::Text(s) => Value::Text(s.to_string()),
            Cell::Blob(b) => Value::Blob(b.to_vec()),
        }
    }
}

/// Where [`Store::stream_read_only`] puts a result: its column names once, before any row,
/// then each row as it comes.
pub trait RowSink {
    type Error: From<StoreError>;
    fn columns(&mut self, names: &[String]) -> Result<(), Self::Error>;
    fn row(&mut self, cells: &[Cell<'_>]) -> Result<(), Self::Error>;
    /// A row already written as one CSV line (without its line end) by
    /// [`Store::stream_csv`]; by default a row of one text value.
    fn csv_line(&mut self, line: &str) -> Result<(), Self::Error> {
        self.row(&[Cell::Text(line)])
    }
}

struct Collect(QueryResult);

impl RowSink for Collect {
    type Error = StoreError;
    fn columns(&mut self, names: &[String]) -> Result<()> {
        self.0.columns = names.to_vec();
        Ok(())
    }
    fn row(&mut self, cells: &[Cell<'_>]) -> Result<()> {
        self.0
            .rows
            .push(cells.iter().map(|c| c.to_value()).collect());
        Ok(())
    }
}

fn refused_write(e: sqlx::Error) -> StoreError {
    match e {
        sqlx::Error::Database(d) if d.message().contains("readonly") => {
            StoreError::refused(format!(
                "telestudy sql is read-only: {}; nothing was changed",
                d.message()
            ))
        }
        e => StoreError::Sql(e),
    }
}

async fn each_row<S: RowSink>(
    conn: &mut sqlx::SqliteConnection,
    sql: &str,
    sink: &mut S,
) -> Result<u64, S::Error> {
    use futures_util::TryStreamExt;
    use sqlx::{Executor, Statement};
    // Prepared first: the statement knows its columns even when it has no rows.
    let st = (&mut *conn)
        .prepare(sqlx::SqlSafeStr::into_sql_str(sqlx::AssertSqlSafe(
            sql.to_string(),
        )))
        .await
        .map_err(refused_write)?;
    let names: Vec<String> = st.columns().iter().map(|c| c.name().to_string()).collect();
    sink.columns(&names)?;
    let mut rows = st.query().fetch(&mut *conn);
    let mut n = 0;
    while let Some(r) = rows.try_next().await.map_err(refused_write)? {
        let cells = (0..r.len())
            .map(|i| cell(&r, i))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(refused_write)?;
        sink.row(&cells)?;
        n += 1;
        if n % FAIR_SHARE == 0 {
            tokio::task::yield_now().await;
        }
    }
    Ok(n)
}

fn cell(r: &sqlx::sqlite::SqliteRow, i: usize) -> std::result::Result<Cell<'_>, sqlx::Error> {
    let raw = r.try_get_raw(i)?;
    if raw.is_null() {
        return Ok(Cell::Null);
    }
    Ok(match raw.type_info().name() {
        "INTEGER" => Cell::Integer(r.try_get(i)?),
        "REAL" => Cell::Real(r.try_get(i)?),
        "BLOB" => Cell::Blob(r.try_get(i)?),
        _ => Cell::Text(r.try_get(i)?),
    })
}

#[cfg(test)]
mod tests {
    use super::{Cell, RowSink, Value};
    use crate::tests::{fresh, study};
    use crate::StoreError;

    /// Lines as `stream_csv` writes them, and rows as `stream_read_only` gives them.
    #[derive(Default)]
    struct Lines {
        columns: Vec<String>,
        lines: Vec<String>,
        rows: Vec<Vec<Value>>,
        stop_after: Option<usize>,
    }

    impl RowSink for Lines {
        type Error = StoreError;
        fn columns(&mut self, names: &[String]) -> Result<(), StoreError> {
            self.columns = names.to_vec();
            Ok(())
        }
        fn row(&mut self, cells: &[Cell<'_>]) -> Result<(), StoreError> {
            self.rows.push(cells.iter().map(|c| c.to_value()).collect());
            Ok(())
        }
        fn csv_line(&mut self, line: &str) -> Result<(), StoreError> {
            if self.stop_after == Some(self.lines.len()) {
                return Err(StoreError::Refused("enough".into()));
            }
            self.lines.push(line.to_string());
            Ok(())
        }
    }

    const TRICKY: &str = "SELECT column1 AS a, column2 AS a, column3 AS c FROM (VALUES \
        (0.1 + 0.2, 'plain', NULL), (1.0 / 3, 'a,b', x'00ff'), (5e-324, 'say \"hi\"', 7), \
        (1.7976931348623157e308, 'two' || char(10) || 'lines', -9223372036854775808), \
        (-0.0, '5', 1e-7), (0.94999998807907105, '', 'cr' || char(13))) ORDER BY 1 DESC";

    #[test]
    fn csv_lines_are_exact_quoted_where_needed_and_in_the_statement_order() {
        let (_d, s) = fresh();
        let mut csv = Lines::default();
        assert_eq!(s.stream_csv(&format!("{TRICKY};\n"), &mut csv).unwrap(), 6);
        // The statement's own names, repeated ones too.
        assert_eq!(csv.columns, ["a", "a", "c"]);
        let rows = s.query_read_only(TRICKY).unwrap().rows;
        assert_eq!(rows.len(), csv.lines.len());
        for (line, row) in csv.lines.iter().zip(&rows) {
            // Split as RFC 4180 does: the first field is always a number here.
            let (first, rest) = line.split_once(',').unwrap();
            let Value::Real(want) = row[0] else {
                panic!("{row:?}")
            };
            let got: f64 = first.parse().unwrap();
            // Bit for bit, but for the sign of zero (which a REAL column does not keep either:
            // SQLite stores an integral REAL as an integer).
            assert!(
                got == want && (want == 0.0 || got.to_bits() == want.to_bits()),
                "{line}"
            );
            let expect_text = match &row[1] {
                Value::Text(t) if t.contains([',', '"', '\n', '\r']) => {
                    format!("\"{}\"", t.replace('"', "\"\""))
                }
                Value::Text(t) => t.clone(),
                v => panic!("{v:?}"),
            };
            assert!(rest.starts_with(&format!("{expect_text},")), "{line}");
            let last = &rest[expect_text.len() + 1..];
            match &row[2] {
                Value::Null => assert_eq!(last, ""),
                Value::Blob(b) => assert_eq!(last, "00ff", "{b:?}"),
                Value::Integer(i) => assert_eq!(last, i.to_string()),
                Value::Real(f) => assert_eq!(last.parse::<f64>().unwrap(), *f),
                Value::Text(t) => assert_eq!(last, format!("\"{t}\"")),
            }
        }
        // The first line is the largest number: ORDER BY holds through the wrapping.
        assert!(
            csv.lines[0].starts_with("1.7976931348623157e+308,"),
            "{:?}",
            csv.lines
        );
    }

    #[test]
    fn a_statement_that_cannot_be_wrapped_still_streams_row_by_row() {
        let (_d, s) = fresh();
        let mut out = Lines::default();
        assert_eq!(s.stream_csv("PRAGMA page_size", &mut out).unwrap(), 1);
        assert!(out.lines.is_empty());
        assert_eq!(out.columns, ["page_size"]);
        assert!(matches!(out.rows[0][0], Value::Integer(n) if n > 0));
        // Nor does wrapping let anything be written.
        let e = s
            .stream_csv(
                "DELETE FROM likert_items RETURNING id",
                &mut Lines::default(),
            )
            .unwrap_err();
        assert!(e.to_string().contains("read-only"), "{e}");
    }

    #[test]
    fn a_sink_that_fails_stops_the_statement_and_the_store_goes_on() {
        let (_d, s) = fresh();
        let many =
            "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < 100000) \
                    SELECT i FROM n";
        let mut out = Lines {
            stop_after: Some(10),
            ..Lines::default()
        };
        let e = s.stream_csv(many, &mut out).unwrap_err();
        assert!(e.to_string().contains("enough"), "{e}");
        assert_eq!(out.lines.len(), 10);
        let mut jobs = vec![
            (many.to_string(), Lines::default()),
            ("SELECT 2".into(), Lines::default()),
        ];
        assert_eq!(s.stream_csv_all(&mut jobs).unwrap(), [100_000, 1]);
        assert_eq!(jobs[0].1.lines.last().map(String::as_str), Some("100000"));
        assert_eq!(jobs[1].1.lines, ["2"]);
    }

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
