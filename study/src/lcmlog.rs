//! The message log outside the database: `telestudy log export` writes stored messages as an
//! LCM log (lcm-logger's format, so `lcm-logplayer` replays it and every LCM tool reads it),
//! byte for byte; `telestudy log bench` measures the sustained rate at which the session's
//! message writer (the same [`LogWriter`] and [`LogSink`](crate::logger::LogSink)) stores a stream into SQLite with no
//! loss, beside `lcm-logger` on the same stream in the same run.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use lcm::{EventLogReader, EventLogWriter, Lcm};
use rig::clock::{Clock, WallClock};
use store::{
    Access, MessageScope, NewParticipant, NewStudy, Role, SessionMode, Store, StoreError, StudyKind,
};

use crate::logger::{Backpressure, LogWriter};
use crate::protocol::Protocol;

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Lcm(#[from] lcm::Error),
    #[error("cannot run {}", program.display())]
    Spawn {
        program: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("the message writer stopped: {0}")]
    Writer(String),
    #[error("{0}")]
    Refused(String),
}

/// Writes the messages of `scope` to a new LCM log at `out` (never over an existing file), in
/// the order received, each with its receive time; returns how many.
pub fn export(store: &Store, scope: MessageScope, out: &Path) -> Result<u64, LogError> {
    let mut log = EventLogWriter::create(out)?;
    let (mut after, mut n) = (0, 0u64);
    loop {
        let page = store.messages_after(scope, after, 10_000, crate::rows::encode)?;
        let Some(last) = page.last() else {
            break;
        };
        after = last.id;
        for m in &page {
            log.write_event(m.recv_utime, &m.channel, &m.payload)?;
            n += 1;
        }
    }
    // Closing the log flushes it.
    drop(log);
    Ok(n)
}

/// `telestudy log import`: an LCM log's events appended to session `session`'s message log
/// (through the session's own writer, so the decoded views fill too), each in the run whose
/// time span holds its timestamp, else between trials. Nothing already there is touched; a
/// log whose first event the session already holds is refused as imported already.
pub fn import(db: &Path, session: i64, file: &Path) -> Result<u64, LogError> {
    let _lock = crate::lock::DbLock::acquire(db, "telestudy log import")
        .map_err(|e| LogError::Refused(e.to_string()))?;
    let store = Store::open(db, store::Access::Existing)?;
    let runs = store
        .session_runs(session)?
        .ok_or_else(|| LogError::Refused(format!("no session {session} in {}", db.display())))?;
    let mut events = lcm::EventLogReader::open(file)?.peekable();
    if let Some(first) = events.peek() {
        if store.holds_message(
            session,
            first.timestamp,
            &first.channel,
            &first.data,
            crate::rows::encode,
        )? {
            return Err(LogError::Refused(format!(
                "{}: session {session} already holds this log's first message: imported already?",
                file.display()
            )));
        }
    }
    let writer = crate::logger::LogWriter::start(db, 1 << 16)?;
    let sink = writer.sink(session, crate::logger::Backpressure::Block);
    for e in events {
        let run = runs
            .iter()
            .find(|(_, start, end)| {
                e.timestamp >= *start && end.is_none_or(|end| e.timestamp <= end)
            })
            .map(|(id, _, _)| *id);
        sink.log(&e.channel, &e.data, e.timestamp, run);
    }
    let n = sink.written().map_err(LogError::Refused)?;
    drop(sink);
    writer.finish()?;
    Ok(n)
}

/// What `log bench` runs.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Messages per second to try, in turn.
    pub rates: Vec<u32>,
    pub seconds: f64,
    pub url: Option<lcm::Url>,
    /// The `lcm-logger` to run beside ours.
    pub lcm_logger: PathBuf,
    /// Where the temporary database and log go (removed after each rate).
    pub dir: PathBuf,
    pub seed: u64,
}

/// One rate's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    pub rate: u32,
    pub sent: u64,
    /// The rate the publisher achieved (it may fall short of `rate` on a busy machine).
    pub achieved: f64,
    /// Delivered to our subscription by liblcm.
    pub received: u64,
    /// Of those, lost in the writer's queue (counted by the sink).
    pub queue_dropped: u64,
    /// In the database, every one with the bytes that were sent.
    pub stored: u64,
    pub stored_intact: bool,
    pub lcm_logger: u64,
    pub db_bytes: u64,
}

impl BenchRow {
    pub fn zero_loss(&self) -> bool {
        self.stored == self.sent && self.stored_intact
    }
}

/// The bench channel: not a telestudy channel, so nothing else on the bus is counted.
const CHANNEL: &str = "TELESTUDY_LOG_BENCH";

/// The payload of message `seq`: 100–300 bytes, its sequence number first, the rest a function
/// of it (so what is stored can be checked byte for byte).
fn payload(seq: u64, seed: u64) -> Vec<u8> {
    let mut h = seq.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ seed;
    h ^= h >> 29;
    let len = 100 + (h % 201) as usize;
    let mut p = seq.to_be_bytes().to_vec();
    p.extend((8..len).map(|i| (h.rotate_left(i as u32 % 64) as u8) ^ (i as u8)));
    p
}

fn seq_of(p: &[u8]) -> Option<u64> {
    Some(u64::from_be_bytes(p.get(..8)?.try_into().ok()?))
}

/// A fresh database with one session for the bench's messages.
fn bench_db(path: &Path) -> Result<(Store, i64), LogError> {
    let store = Store::open(path, Access::Create)?;
    let p = Protocol::paper();
    store.init_study(&NewStudy {
        name: "log bench".into(),
        kind: StudyKind::Demo,
        seed: 0,
        protocol_toml: p.to_toml(),
        protocol_json: p.to_json(),
        items: p.likert_items(),
        created_utime: 0,
    })?;
    let id = store.add_participant(
        &NewParticipant {
            code: "BENCH".into(),
            role: Role::Operator,
            position: 0,
            gain: None,
            sim_seed: None,
            enrolled_utime: 0,
        },
        &[],
    )?;
    let session = store.begin_session(id, SessionMode::Live, "bench", std::process::id(), 0)?;
    Ok((store, session))
}

/// A directory of our own, removed with everything in it when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(path: PathBuf) -> std::io::Result<Scratch> {
        std::fs::create_dir(&path)?;
        Ok(Scratch(path))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the bench at every rate of `c`, reporting each row as it is measured.
pub fn bench(c: &BenchConfig, mut each: impl FnMut(&BenchRow)) -> Result<Vec<BenchRow>, LogError> {
    let mut rows = Vec::new();
    for &rate in &c.rates {
        let row = bench_rate(c, rate)?;
        each(&row);
        rows.push(row);
    }
    Ok(rows)
}

fn bench_rate(c: &BenchConfig, rate: u32) -> Result<BenchRow, LogError> {
    if rate == 0 || c.seconds <= 0.0 {
        return Err(LogError::Refused(
            "rates and seconds must be positive".into(),
        ));
    }
    let io = |what: &str| {
        let what = what.to_string();
        move |source| LogError::Io { what, source }
    };
    let dir = Scratch::new(
        c.dir
            .join(format!("telestudy-log-bench-{}-{rate}", std::process::id())),
    )
    .map_err(io("scratch directory"))?;
    let db = dir.0.join("bench.db");
    let lcmlog = dir.0.join("lcm-logger.lcmlog");
    let (store, session) = bench_db(&db)?;
    let url = c.url.as_ref().map(lcm::Url::as_str);

    // lcm-logger first, on the same URL.
    let mut logger = Command::new(&c.lcm_logger);
    if let Some(u) = url {
        logger.arg(format!("--lcm-url={u}"));
    }
    let mut logger = logger
        .arg("--quiet")
        .arg(&lcmlog)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|source| LogError::Spawn {
            program: c.lcm_logger.clone(),
            source,
        })?;

    // Ours: the session's writer behind a subscription to every channel.
    let writer = LogWriter::start(&db, 1 << 16)?;
    let sink = Arc::new(writer.sink(session, Backpressure::Drop));
    let received = Arc::new(AtomicU64::new(0));
    let warm = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let receiver = {
        let (sink, received, warm, stop) = (
            Arc::clone(&sink),
            Arc::clone(&received),
            Arc::clone(&warm),
            Arc::clone(&stop),
        );
        let url = url.map(str::to_owned);
        std::thread::spawn(move || -> Result<(), lcm::Error> {
            let lcm = Lcm::new(url.as_deref())?;
            let sub = lcm.subscribe_raw(".*", move |m| {
                if m.channel == CHANNEL {
                    received.fetch_add(1, Ordering::Relaxed);
                    sink.log(&m.channel, &m.data, WallClock.now_utime(), None);
                } else {
                    warm.fetch_add(1, Ordering::Relaxed);
                }
            })?;
            // Bursts wait in liblcm's queue rather than being dropped there.
            sub.set_queue_capacity(1 << 20)?;
            while !stop.load(Ordering::Relaxed) {
                lcm.handle_timeout(Duration::from_millis(50))?;
            }
            Ok(())
        })
    };

    // Warm up until both loggers are listening (lcm-logger says nothing when it is ready: its
    // file grows once it has written what it heard).
    let publisher = Lcm::new(url)?;
    let ready_by = Instant::now() + Duration::from_secs(10);
    loop {
        publisher.publish_raw("TELESTUDY_LOG_BENCH_WARMUP", &[0u8; 16])?;
        let heard = std::fs::metadata(&lcmlog).is_ok_and(|m| m.len() > 0);
        if heard && warm.load(Ordering::Relaxed) > 0 {
            break;
        }
        if Instant::now() > ready_by {
            rig::supervisor::signal(&logger, "KILL");
            return Err(LogError::Refused(format!(
                "lcm-logger or our subscription heard nothing in 10 s on {}",
                url.unwrap_or("liblcm's default URL")
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    // The stream: message i at t0 + i / rate, published in the bursts a 1 ms sleep allows (a
    // publisher that spins would take a core from the loggers it measures).
    let n = (f64::from(rate) * c.seconds).round() as u64;
    let t0 = Instant::now();
    let mut seq = 0;
    while seq < n {
        let due = ((t0.elapsed().as_secs_f64() * f64::from(rate)) as u64 + 1).min(n);
        while seq < due {
            publisher.publish_raw(CHANNEL, &payload(seq, c.seed))?;
            seq += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let achieved = n as f64 / t0.elapsed().as_secs_f64();
    // Let both drain: until our count stops moving for half a second.
    let mut last = (received.load(Ordering::Relaxed), Instant::now());
    while last.0 < n && last.1.elapsed() < Duration::from_millis(500) {
        std::thread::sleep(Duration::from_millis(50));
        let now = received.load(Ordering::Relaxed);
        if now != last.0 {
            last = (now, Instant::now());
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    receiver
        .join()
        .map_err(|_| LogError::Writer("the receiving thread panicked".into()))??;
    sink.flush(None).map_err(LogError::Writer)?;
    let queue_dropped = sink.dropped();
    drop(sink);
    writer.finish()?;
    rig::supervisor::signal(&logger, "INT");
    logger.wait().map_err(io("lcm-logger"))?;

    // Count and check what each kept.
    let (mut stored, mut intact, mut after) = (0u64, true, 0);
    loop {
        let page = store.messages_after(
            MessageScope::Session(session),
            after,
            50_000,
            crate::rows::encode,
        )?;
        let Some(l) = page.last() else {
            break;
        };
        after = l.id;
        for m in page.iter().filter(|m| m.channel == CHANNEL) {
            stored += 1;
            intact &= seq_of(&m.payload).is_some_and(|s| m.payload == payload(s, c.seed));
        }
    }
    let lcm_logger = EventLogReader::open(&lcmlog)?
        .filter(|e| e.channel == CHANNEL)
        .count() as u64;
    let db_bytes = ["", "-wal"]
        .iter()
        .filter_map(|s| std::fs::metadata(format!("{}{s}", db.display())).ok())
        .map(|m| m.len())
        .sum();
    drop(store);
    Ok(BenchRow {
        rate,
        sent: n,
        achieved,
        received: received.load(Ordering::Relaxed),
        queue_dropped,
        stored,
        stored_intact: intact,
        lcm_logger,
        db_bytes,
    })
}

/// The bench's table.
pub fn render(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:>9} {:>9} {:>10} {:>9} {:>9} {:>9} {:>7} {:>10} {:>8}\n",
        "rate/s",
        "sent",
        "achieved/s",
        "received",
        "q.drop",
        "stored",
        "intact",
        "lcm-logger",
        "DB B/msg"
    );
    for r in rows {
        s += &format!(
            "{:>9} {:>9} {:>10.0} {:>9} {:>9} {:>9} {:>7} {:>10} {:>8.0}\n",
            r.rate,
            r.sent,
            r.achieved,
            r.received,
            r.queue_dropped,
            r.stored,
            if r.stored_intact { "yes" } else { "NO" },
            r.lcm_logger,
            r.db_bytes as f64 / r.sent.max(1) as f64,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payloads_are_100_to_300_bytes_and_carry_their_sequence() {
        let sizes: Vec<usize> = (0..10_000).map(|s| payload(s, 1).len()).collect();
        assert!(sizes.iter().all(|n| (100..=300).contains(n)));
        assert!(sizes.contains(&100) && sizes.contains(&300));
        for s in [0, 1, 77, u64::MAX] {
            assert_eq!(seq_of(&payload(s, 1)), Some(s));
        }
        assert_ne!(payload(5, 1), payload(5, 2));
    }
}
