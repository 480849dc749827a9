//! The message log writer: off the control path. Sessions hand every received message to a
//! [`LogSink`] (a bounded queue); one writer thread drains it in batches, decodes HAND_POSE and
//! GRASP_PLAN of runs into rows ([`crate::rows`]: a row that gives back its payload byte for
//! byte stands in for it), and appends each batch to `study.db` in one transaction of
//! multi-row INSERTs. Live, a full queue drops the message and counts it (the control loop
//! never waits on the disk); in lockstep the sender waits instead (virtual time can). Drops are
//! reported per session in `log_stats` and at the end of the session, never silent; so is what
//! never arrived: every message received is counted by the sink's [`LossLedger`] before it is
//! queued (sequence gaps per publisher and channel, heartbeats' `messages_out`), and the
//! session adds the socket's own overflow count.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use store::{Access, LogStats, LoggedMessage, Store, StoreError};

use crate::loss::LossLedger;

/// What a full queue does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backpressure {
    /// Drop the message and count it (live: the control path never waits).
    Drop,
    /// Wait for room (lockstep: virtual time waits too, nothing is lost).
    Block,
}

enum Item {
    Message(LoggedMessage),
    /// Write everything queued so far and, with `stats`, the session's counts (`logged` and
    /// `batches` are the writer's to fill in), then answer with them.
    Flush {
        session_id: i64,
        stats: Option<LogStats>,
        done: mpsc::Sender<Result<LogStats, String>>,
    },
}

/// One session's handle on the writer.
pub struct LogSink {
    tx: SyncSender<Item>,
    mode: Backpressure,
    session_id: i64,
    dropped: Arc<AtomicU64>,
    ledger: Mutex<LossLedger>,
}

impl LogSink {
    /// Counts and queues a message received at `recv_utime` during `run_id` (None between
    /// trials).
    pub fn log(&self, channel: &str, data: &[u8], recv_utime: i64, run_id: Option<i64>) {
        self.ledger
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .observe(channel, data, recv_utime);
        let m = LoggedMessage {
            session_id: self.session_id,
            run_id,
            recv_utime,
            utime: None,
            channel: channel.to_string(),
            payload: data.to_vec(),
            decoded: None,
            payload_in_row: false,
        };
        match self.mode {
            Backpressure::Block => {
                if self.tx.send(Item::Message(m)).is_err() {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Backpressure::Drop => match self.tx.try_send(Item::Message(m)) {
                Ok(()) => {}
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
            },
        }
    }

    /// Messages this session could not queue.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// What the ledger says of everything received so far.
    pub fn ledger<T>(&self, f: impl FnOnce(&LossLedger) -> T) -> T {
        f(&self.ledger.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Messages counted lost before they reached the log, so far.
    pub fn lost(&self) -> u64 {
        self.ledger(LossLedger::lost)
    }

    /// Waits until everything queued is written, with the session's counts (and the socket's
    /// overflow count, where the transport has a socket); returns what was stored.
    pub fn flush(&self, socket_overflow: Option<u64>) -> Result<LogStats, String> {
        let stats = self.ledger(|l| LogStats {
            dropped: self.dropped(),
            lost: l.lost(),
            socket_overflow,
            publishers: l.publishers(),
            nodes: l.nodes(),
            ..LogStats::default()
        });
        self.send_flush(Some(stats))
    }

    /// Waits until everything queued is written, leaving the session's counts as they are
    /// (an import adds to a session that has its own); returns how many of the session's
    /// messages this writer has written.
    pub fn written(&self) -> Result<u64, String> {
        self.send_flush(None).map(|s| s.logged)
    }

    fn send_flush(&self, stats: Option<LogStats>) -> Result<LogStats, String> {
        let (done, answer) = mpsc::channel();
        self.tx
            .send(Item::Flush {
                session_id: self.session_id,
                stats,
                done,
            })
            .map_err(|_| "the message writer stopped".to_string())?;
        answer
            .recv()
            .map_err(|_| "the message writer stopped".to_string())?
    }
}

/// The writer thread.
pub struct LogWriter {
    tx: Option<SyncSender<Item>>,
    handle: Option<JoinHandle<Result<WriterStats, StoreError>>>,
}

/// What the writer did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriterStats {
    pub written: u64,
    pub batches: u64,
}

/// Messages a batch holds at most.
const BATCH: usize = 4000;
/// How long a message may wait for its batch.
const LINGER: Duration = Duration::from_millis(50);

impl LogWriter {
    /// Starts the writer on `db` with a queue of `capacity` messages.
    pub fn start(db: &Path, capacity: usize) -> Result<LogWriter, StoreError> {
        let store = Store::open(db, Access::Existing)?;
        let (tx, rx) = mpsc::sync_channel(capacity.max(1));
        let path: PathBuf = db.to_owned();
        let handle = std::thread::Builder::new()
            .name("message-log".into())
            .spawn(move || write_loop(&store, &rx))
            .map_err(|e| StoreError::Runtime { path, source: e })?;
        Ok(LogWriter {
            tx: Some(tx),
            handle: Some(handle),
        })
    }

    pub fn sink(&self, session_id: i64, mode: Backpressure) -> LogSink {
        LogSink {
            tx: self.tx.clone().expect("running writer"),
            mode,
            session_id,
            dropped: Arc::default(),
            ledger: Mutex::default(),
        }
    }

    /// Writes what is queued and stops (once every sink is dropped).
    pub fn finish(mut self) -> Result<WriterStats, StoreError> {
        self.tx = None;
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(StoreError::Refused("the message writer panicked".into())),
            None => Ok(WriterStats::default()),
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn write_loop(store: &Store, rx: &Receiver<Item>) -> Result<WriterStats, StoreError> {
    let mut stats = WriterStats::default();
    let mut per_session: std::collections::HashMap<i64, u64> = Default::default();
    let mut batch: Vec<LoggedMessage> = Vec::with_capacity(BATCH);
    let mut open = true;
    while open {
        let mut flushes = Vec::new();
        let take = |item, batch: &mut Vec<_>, flushes: &mut Vec<_>| match item {
            Item::Message(m) => batch.push(m),
            Item::Flush {
                session_id,
                stats,
                done,
            } => flushes.push((session_id, stats, done)),
        };
        match rx.recv_timeout(LINGER) {
            Ok(item) => take(item, &mut batch, &mut flushes),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => open = false,
        }
        let since = Instant::now();
        while batch.len() < BATCH && flushes.is_empty() && since.elapsed() < LINGER {
            match rx.try_recv() {
                Ok(item) => take(item, &mut batch, &mut flushes),
                Err(_) => break,
            }
        }
        if !batch.is_empty() {
            for m in &mut batch {
                crate::rows::decode(m);
                *per_session.entry(m.session_id).or_default() += 1;
            }
            store.insert_messages(&batch)?;
            stats.written += batch.len() as u64;
            stats.batches += 1;
            batch.clear();
        }
        for (session_id, counts, done) in flushes {
            let logged = per_session.get(&session_id).copied().unwrap_or(0);
            let r = match counts {
                Some(mut counts) => {
                    counts.logged = logged;
                    counts.batches = stats.batches;
                    store
                        .log_stats(session_id, &counts)
                        .map(|()| counts)
                        .map_err(|e| format!("{e}"))
                }
                None => Ok(LogStats {
                    logged,
                    ..LogStats::default()
                }),
            };
            let _ = done.send(r);
        }
    }
    Ok(stats)
}
