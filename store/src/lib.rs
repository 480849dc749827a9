//! `store`: telestudy's SQLite database (`study.db`), and the only SQL in the suite.
//!
//! [`Store`] is a blocking facade over sqlx: each `Store` owns a current-thread tokio runtime
//! and a small pool, so callers (the session engine, the message writer thread, the CLI) stay
//! synchronous. Opening a file checks that it is ours (`PRAGMA application_id`), refuses one
//! made by a newer telestudy (a schema version this binary does not know), and migrates an
//! older one with the embedded migrations (`migrations/`). Connections run in WAL mode with
//! `synchronous = NORMAL` (a commit is durable once the WAL is synced at checkpoints; a power
//! cut may lose the last commits but never corrupts), `foreign_keys` on and a 10 s
//! `busy_timeout`, so the message writer and the engine can write the same file; every write
//! transaction is `BEGIN IMMEDIATE` (it takes the write lock first and waits for it, where a
//! deferred one that read first would fail at once with "database is locked").
//!
//! The views (`trial_results`, `likert_answers`, `rankings_long`, `hand_samples`, `plans`) are
//! a contract for analysis tools; ARCHITECTURE.md documents them.
#![forbid(unsafe_code)]

mod analysis;
mod bystanders;
mod log;
mod query;
mod runs;
mod schedule;
mod study;

use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

pub use analysis::{AnalysedTrial, LikertRow, RankRow, TrialSummary};
pub use bystanders::{
    EvaluatorProgress, NewSet, Presentation, RankingRow, SetCandidate, SetMember,
};
pub use log::{
    Decoded, Encode, HandRow, LogStats, LoggedMessage, MessageScope, NodeLoss, PlanRow,
    PublisherLoss, RunSpan, StoredMessage,
};
pub use query::{view_query, Cell, QueryResult, RowSink, Value, VIEWS};
pub use runs::{
    Attempt, AttemptResult, ChannelStat, Decider, EventKind, Grasp, NodeHealth, Outcome, RunCommit,
    RunRow, RunState, SessionMode,
};
pub use schedule::{NewParticipant, ParticipantRow, PlannedBlock, PlannedTrial, Role, TrialRow};
pub use study::{LikertItem, NewStudy, Polarity, StudyKind, StudyRow};

/// `PRAGMA application_id` of a telestudy database: "TSDY".
pub const APPLICATION_ID: i64 = 0x5453_4459;

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

/// The newest schema version this binary knows.
pub fn schema_version() -> i64 {
    MIGRATOR.iter().map(|m| m.version).max().unwrap_or(0)
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{}: cannot start the database runtime", path.display())]
    Runtime {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot open the database", path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: sqlx::Error,
    },
    #[error("{}: no database there (run `telestudy init` first)", path.display())]
    Missing { path: PathBuf },
    #[error("{}: not a telestudy database (application_id {found:#x}, and it has tables of its own); nothing was changed", path.display())]
    NotOurs { path: PathBuf, found: i64 },
    #[error("{}: not a telestudy database (not an SQLite database at all); nothing was changed", path.display())]
    NotSqlite { path: PathBuf },
    #[error("{}: made by a newer telestudy (schema {found}; this binary knows up to {known}); nothing was changed", path.display())]
    TooNew {
        path: PathBuf,
        found: i64,
        known: i64,
    },
    #[error("{}: migrating the schema", path.display())]
    Migrate {
        path: PathBuf,
        #[source]
        source: sqlx::migrate::MigrateError,
    },
    #[error("database")]
    Sql(#[from] sqlx::Error),
    #[error("{0}")]
    Refused(String),
    #[error("the database holds a value this binary cannot read: {0}")]
    Corrupt(String),
}

impl StoreError {
    fn refused(what: impl Into<String>) -> StoreError {
        StoreError::Refused(what.into())
    }
}

pub type Result<T, E = StoreError> = std::result::Result<T, E>;

/// How to open the database.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Create the file if there is none; migrate an older schema.
    Create,
    /// The file must exist; migrate an older schema.
    Existing,
    /// The file must exist and be ours; nothing can be written (`telestudy sql`, `export`).
    ReadOnly,
}

/// An open study database.
pub struct Store {
    rt: tokio::runtime::Runtime,
    pool: SqlitePool,
    path: PathBuf,
    read_only: bool,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("path", &self.path).finish()
    }
}

impl Store {
    pub fn open(path: &Path, access: Access) -> Result<Store> {
        // sqlx times its pool acquisitions out with tokio's timers.
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .map_err(|source| StoreError::Runtime {
                path: path.to_owned(),
                source,
            })?;
        if access != Access::Create && !path.exists() {
            return Err(StoreError::Missing {
                path: path.to_owned(),
            });
        }
        let open_err = |source| StoreError::Open {
            path: path.to_owned(),
            source,
        };
        // Look before touching: a file that is not ours must not even be switched to WAL.
        if path.exists() {
            rt.block_on(probe(path))
                .map_err(|e| {
                    // SQLITE_NOTADB: the file is something else altogether.
                    let not_sqlite = e
                        .as_database_error()
                        .and_then(|d| d.code())
                        .is_some_and(|c| c == "26");
                    if not_sqlite {
                        StoreError::NotSqlite {
                            path: path.to_owned(),
                        }
                    } else {
                        open_err(e)
                    }
                })?
                .check(path)?;
        }
        let opts = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(access == Access::Create)
            .read_only(access == Access::ReadOnly)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let opts = if access == Access::ReadOnly {
            // Belt and braces: even an ATTACHed file cannot be written.
            opts.pragma("query_only", "ON")
        } else {
            // 16 KiB pages: a new file's B-trees of ~100-byte rows are 3 % smaller than at the
            // default 4 KiB (a page size is fixed when the first table is made: an existing
            // file keeps its own).
            opts.page_size(16384)
                .journal_mode(SqliteJournalMode::Wal)
                .synchronous(SqliteSynchronous::Normal)
        };
        let pool = rt
            .block_on(
                SqlitePoolOptions::new()
                    // Read-only: two readers (an export streams two views at once).
                    .max_connections(query::READERS as u32)
                    .connect_with(opts),
            )
            .map_err(open_err)?;
        let store = Store {
            rt,
            pool,
            path: path.to_owned(),
            read_only: access == Access::ReadOnly,
        };
        store.migrate(access)?;
        Ok(store)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn block_on<F: std::future::Future>(&self, f: F) -> F::Output {
        self.rt.block_on(f)
    }

    /// Migrates an older schema (or a new file) to this binary's.
    fn migrate(&self, access: Access) -> Result<()> {
        let applied = self.block_on(async {
            let mut c = self.pool.acquire().await?;
            applied_schema(&mut c).await
        })?;
        if applied == Some(schema_version()) {
            return Ok(());
        }
        if access == Access::ReadOnly {
            return Err(StoreError::refused(format!(
                "{}: the schema is older than this binary's; open it once read-write (any \
                 telestudy command that records) to migrate it",
                self.path.display()
            )));
        }
        self.block_on(MIGRATOR.run(&self.pool))
            .map_err(|source| StoreError::Migrate {
                path: self.path.clone(),
                source,
            })
    }

    /// `PRAGMA integrity_check`: "ok", or what is wrong.
    pub fn integrity_check(&self) -> Result<String> {
        let rows: Vec<String> =
            self.block_on(sqlx::query_scalar("PRAGMA integrity_check").fetch_all(&self.pool))?;
        Ok(rows.join("; "))
    }

    /// Writes the WAL back into the database file (e.g. before copying it).
    pub fn checkpoint(&self) -> Result<()> {
        self.block_on(sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.pool))?;
        Ok(())
    }
}

/// What a file is, read without changing it.
struct Probe {
    application_id: i64,
    tables: i64,
    schema: Option<i64>,
}

/// The newest migration applied to the database (none for a new file).
async fn applied_schema(c: &mut sqlx::SqliteConnection) -> Result<Option<i64>, sqlx::Error> {
    let has: bool = sqlx::query_scalar(
        "SELECT EXISTS (SELECT 1 FROM sqlite_schema WHERE name = '_sqlx_migrations')",
    )
    .fetch_one(&mut *c)
    .await?;
    if !has {
        return Ok(None);
    }
    sqlx::query_scalar("SELECT max(version) FROM _sqlx_migrations")
        .fetch_one(&mut *c)
        .await
}

async fn probe(path: &Path) -> Result<Probe, sqlx::Error> {
    use sqlx::{ConnectOptions, Connection};
    let mut c = SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .connect()
        .await?;
    let application_id: i64 = sqlx::query_scalar("PRAGMA application_id")
        .fetch_one(&mut c)
        .await?;
    let tables: i64 = sqlx::query_scalar(
        "SELECT count(*) FROM sqlite_schema WHERE type = 'table' AND name NOT LIKE 'sqlite_%'",
    )
    .fetch_one(&mut c)
    .await?;
    let schema = if application_id == APPLICATION_ID {
        applied_schema(&mut c).await?
    } else {
        None
    };
    c.close().await?;
    Ok(Probe {
        application_id,
        tables,
        schema,
    })
}

impl Probe {
    /// Ours (or an empty file), and not from a newer telestudy.
    fn check(&self, path: &Path) -> Result<()> {
        let ours = self.application_id == APPLICATION_ID;
        if !ours && (self.application_id != 0 || self.tables > 0) {
            return Err(StoreError::NotOurs {
                path: path.to_owned(),
                found: self.application_id,
            });
        }
        let known = schema_version();
        match self.schema {
            Some(found) if found > known => Err(StoreError::TooNew {
                path: path.to_owned(),
                found,
                known,
            }),
            _ => Ok(()),
        }
    }
}

/// An RFC 3339 UTC timestamp (milliseconds) from µs since the epoch.
pub fn rfc3339(utime: i64) -> String {
    chrono::DateTime::<chrono::Utc>::from_timestamp_micros(utime)
        .unwrap_or_default()
        .to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A study with a two-item questionnaire.
    pub fn study() -> NewStudy {
        NewStudy {
            name: "test".into(),
            kind: StudyKind::Study,
            seed: 1,
            protocol_toml: "".into(),
            protocol_json: "{}".into(),
            items: ["q1", "q2"]
                .iter()
                .enumerate()
                .map(|(i, k)| LikertItem {
                    item: k.to_string(),
                    text: format!("item {k}"),
                    polarity: if i == 0 {
                        Polarity::Positive
                    } else {
                        Polarity::Negative
                    },
                    points: 7,
                })
                .collect(),
            created_utime: 0,
        }
    }

    pub fn fresh() -> (tempfile::TempDir, Store) {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(&dir.path().join("study.db"), Access::Create).unwrap();
        (dir, s)
    }

    #[test]
    fn a_new_file_is_ours_and_at_the_current_schema() {
        let (dir, s) = fresh();
        assert_eq!(s.integrity_check().unwrap(), "ok");
        drop(s);
        let again = Store::open(&dir.path().join("study.db"), Access::Existing).unwrap();
        let v: i64 = again
            .block_on(sqlx::query_scalar("PRAGMA user_version").fetch_one(&again.pool))
            .unwrap();
        assert_eq!(v, schema_version());
        Store::open(&dir.path().join("study.db"), Access::ReadOnly).unwrap();
    }

    #[test]
    fn foreign_files_and_newer_schemas_are_refused_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("none.db");
        assert!(matches!(
            Store::open(&missing, Access::Existing),
            Err(StoreError::Missing { .. })
        ));
        assert!(!missing.exists());
        // Another application's SQLite database.
        let other = dir.path().join("other.db");
        {
            use sqlx::ConnectOptions;
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_time()
                .build()
                .unwrap();
            rt.block_on(async {
                let mut c = SqliteConnectOptions::new()
                    .filename(&other)
                    .create_if_missing(true)
                    .connect()
                    .await
                    .unwrap();
                sqlx::query("CREATE TABLE t (x)")
                    .execute(&mut c)
                    .await
                    .unwrap();
            });
        }
        let before = std::fs::read(&other).unwrap();
        assert!(matches!(
            Store::open(&other, Access::Create),
            Err(StoreError::NotOurs { .. })
        ));
        assert!(std::fs::read(&other).unwrap() == before, "nothing changed");
        // Not SQLite at all.
        let text = dir.path().join("notes.db");
        std::fs::write(&text, "these are my notes, not a database\n".repeat(50)).unwrap();
        assert!(Store::open(&text, Access::Create).is_err());
        assert!(
            std::fs::read_to_string(&text).unwrap()
                == "these are my notes, not a database\n".repeat(50)
        );
        // A schema from the future.
        let (dir2, s) = fresh();
        s.block_on(
            sqlx::query(
                "INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) \
                 VALUES (999, 'future', 1, x'00', 0)",
            )
            .execute(&s.pool),
        )
        .unwrap();
        drop(s);
        match Store::open(&dir2.path().join("study.db"), Access::Existing) {
            Err(StoreError::TooNew { found: 999, .. }) => {}
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn read_only_access_cannot_write() {
        let (dir, s) = fresh();
        drop(s);
        let ro = Store::open(&dir.path().join("study.db"), Access::ReadOnly).unwrap();
        assert!(ro
            .query_read_only("INSERT INTO likert_items (item, idx, text, polarity, points) VALUES ('x', 1, 't', 'positive', 7)")
            .is_err());
        assert!(ro.query_read_only("DROP TABLE runs").is_err());
        assert!(ro.query_read_only("SELECT count(*) FROM runs").is_ok());
    }
}
