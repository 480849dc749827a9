//! The study's data: `telestudy sql` (one read-only statement), `export` (the analysis views as
//! CSV files) and `log …` (the message log imported from, or exported as, an LCM log; the
//! writer's bench).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Subcommand;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use orchestrator::export;
use orchestrator::tables::{Format, RowWriter, WriteError};
use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use store::{Access, MessageScope, Store};
use study::{lcmlog, session};

use super::StdoutClosed;
use crate::cli::{positive_seconds, DbArg};

#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Append an LCM log's events to a session's message log (each in the run whose time span
    /// holds it); nothing already stored is touched, and a log imported already is refused.
    Import {
        #[command(flatten)]
        db: DbArg,
        /// The LCM log (lcm-logger's format).
        file: PathBuf,
        /// The session (see `telestudy sql "SELECT * FROM sessions"`).
        #[arg(long)]
        session: i64,
    },
    /// Write stored messages to a new LCM log (lcm-logger's format: lcm-logplayer replays it),
    /// byte for byte, in the order received, stamped with their receive time.
    Export {
        #[command(flatten)]
        db: DbArg,
        /// The log to create (an existing file is never overwritten).
        #[arg(long)]
        out: PathBuf,
        /// Only this trial's messages (`trial_results.trial_id`: its committed run).
        #[arg(long, conflicts_with_all = ["session", "run"])]
        trial: Option<i64>,
        /// Only this session's messages (see `telestudy sql "SELECT * FROM sessions"`).
        #[arg(long, conflicts_with = "run")]
        session: Option<i64>,
        /// Only this run's messages (one execution of a trial, aborted ones too; `runs.id`).
        #[arg(long)]
        run: Option<i64>,
    },
    /// The sustained zero-loss rate of the session's message writer into SQLite, beside
    /// lcm-logger on the same stream in the same run (100–300 B messages).
    Bench {
        /// Messages per second to try, in turn.
        #[arg(long, value_delimiter = ',', default_value = "25000,50000,100000,200000",
              value_parser = clap::value_parser!(u32).range(1..))]
        rates: Vec<u32>,
        /// Seconds of stream per rate.
        #[arg(long, default_value_t = 10.0, value_parser = positive_seconds)]
        seconds: f64,
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Socket receive buffer (bytes) for both loggers' subscriptions, as the URL option
        /// `recv_buf_size` (unless the URL sets it); the kernel caps it at net.core.rmem_max.
        #[arg(long, default_value_t = study::session::RECV_BUF_SIZE)]
        recv_buf_size: u32,
        /// The lcm-logger to compare with.
        #[arg(long, default_value = "lcm-logger")]
        lcm_logger: PathBuf,
        /// Where the scratch database and log go (removed afterwards; default: $TMPDIR or /tmp).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
}

pub fn sql(db: &DbArg, statement: &str, csv: bool, json: bool) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let format = match (csv, json) {
        (true, _) => Format::Csv,
        (_, true) => Format::Json,
        _ => Format::Table,
    };
    let stdout = std::io::stdout().lock();
    let mut w = RowWriter::new(std::io::BufWriter::with_capacity(1 << 16, stdout), format);
    let written = match format {
        Format::Csv => store.stream_csv(statement, &mut w),
        _ => store.stream_read_only(statement, &mut w),
    }
    .and_then(|_| w.finish().map(drop));
    match written {
        // A reader that stopped reading (`| head`): the output ends quietly.
        Err(WriteError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            Err(StdoutClosed.into())
        }
        Err(WriteError::Io(e)) => Err(e).context("writing to standard output"),
        r => Ok(r?),
    }
}

pub fn export(db: &DbArg, dir: &Path) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let signal = Arc::new(AtomicUsize::new(0));
    for sig in [SIGINT, SIGTERM, SIGHUP] {
        signal_hook::flag::register_usize(sig, Arc::clone(&signal), sig as usize)
            .context("cannot handle signals")?;
    }
    let stop = || match signal.load(Ordering::Relaxed) {
        0 => None,
        s if s == SIGINT as usize => Some("SIGINT"),
        s if s == SIGHUP as usize => Some("SIGHUP"),
        _ => Some("SIGTERM"),
    };
    eprintln!(
        "export: writing into {} (renamed to {} once complete)",
        export::partial_dir(dir).display(),
        dir.display()
    );
    // Progress: a reader that went away does not stop the export.
    let counts = export::export_csv(&store, dir, &stop, |view, rows| {
        say!("{view}.csv: {rows} rows");
    })?;
    let rows: u64 = counts.iter().map(|(_, n)| n).sum();
    outln!(
        "exported {} views ({rows} rows) to {}",
        counts.len(),
        dir.display()
    );
    Ok(())
}

pub fn log(c: LogCommand) -> anyhow::Result<()> {
    match c {
        LogCommand::Import { db, file, session } => {
            let n = lcmlog::import(&db.path, session, &file)?;
            outln!("imported {n} messages into session {session}");
        }
        LogCommand::Export {
            db,
            out,
            trial,
            session,
            run,
        } => {
            let store = Store::open(&db.path, Access::ReadOnly)?;
            let run = match trial {
                Some(t) => Some(
                    store
                        .committed_run(t)?
                        .ok_or(orchestrator::replay::ReplayError::NoRun(t))?,
                ),
                None => run,
            };
            let scope = match (session, run) {
                (Some(s), _) => MessageScope::Session(s),
                (None, Some(r)) => MessageScope::Run(r),
                (None, None) => MessageScope::All,
            };
            let n = lcmlog::export(&store, scope, &out)?;
            outln!("wrote {n} messages to {}", out.display());
        }
        LogCommand::Bench {
            rates,
            seconds,
            lcm_url,
            lcm_logger,
            dir,
            recv_buf_size,
        } => {
            let url = session::listening_url(lcm_url.as_ref(), recv_buf_size)?;
            let cfg = lcmlog::BenchConfig {
                rates,
                seconds,
                url: Some(url),
                lcm_logger,
                dir: dir.unwrap_or_else(std::env::temp_dir),
                seed: 1,
            };
            eprintln!(
                "log bench: {seconds} s per rate, 100-300 B messages on {}, our writer beside lcm-logger",
                cfg.url.as_ref().map_or("", |u| u.as_str())
            );
            let rows = lcmlog::bench(&cfg, |r| {
                eprintln!(
                    "  {} msg/s: {} sent, {} stored, {} by lcm-logger",
                    r.rate, r.sent, r.stored, r.lcm_logger
                );
            })?;
            out!("{}", lcmlog::render(&rows));
            match rows.iter().filter(|r| r.zero_loss()).map(|r| r.rate).max() {
                Some(best) => {
                    outln!("sustained zero-loss rate into SQLite: at least {best} msg/s")
                }
                None => outln!("no rate was stored without loss"),
            }
            let behind = rows.iter().filter(|r| r.stored < r.lcm_logger).count();
            outln!(
                "rates where lcm-logger captured more than the writer stored: {behind} of {}",
                rows.len()
            );
        }
    }
    Ok(())
}
