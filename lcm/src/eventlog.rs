//! LCM log files (the format of `lcm-logger` and `lcm-logplayer`) through liblcm's eventlog.

use std::ffi::CString;
use std::path::{Path, PathBuf};

use crate::ffi::RawEventLog;
use crate::{Error, Message};

/// One logged message as owned values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Event {
    pub eventnum: i64,
    /// µs since the epoch.
    pub timestamp: i64,
    pub channel: String,
    pub data: Vec<u8>,
}

fn cpath(path: &Path) -> Result<CString, Error> {
    CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| Error::Nul { what: "path" })
}

fn open(path: &Path, mode: &'static str) -> Result<RawEventLog, Error> {
    let c = cpath(path)?;
    let m = CString::new(mode).map_err(|_| Error::Nul { what: "mode" })?;
    RawEventLog::open(&c, &m).ok_or_else(|| Error::EventLog {
        path: path.to_owned(),
        what: format!(
            "cannot open (mode {mode}): {}",
            std::io::Error::last_os_error()
        ),
    })
}

/// Reads an LCM log from the beginning.
pub struct EventLogReader {
    raw: RawEventLog,
    path: PathBuf,
}

impl EventLogReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self, Error> {
        let path = path.as_ref().to_owned();
        Ok(EventLogReader {
            raw: open(&path, "r")?,
            path,
        })
    }

    /// The next event, or `None` at the end of the log (liblcm also stops at a corrupt tail).
    pub fn read_next(&mut self) -> Option<Event> {
        self.raw.read_next().map(|e| Event {
            eventnum: e.eventnum,
            timestamp: e.timestamp,
            channel: String::from_utf8_lossy(&e.channel).into_owned(),
            data: e.data,
        })
    }

    /// Positions the reader near the first event at or after `timestamp` (µs).
    pub fn seek_to_timestamp(&mut self, timestamp: i64) -> Result<(), Error> {
        if self.raw.seek_to_timestamp(timestamp) {
            Ok(())
        } else {
            Err(Error::EventLog {
                path: self.path.clone(),
                what: format!("cannot seek to timestamp {timestamp}"),
            })
        }
    }
}

impl Iterator for EventLogReader {
    type Item = Event;
    fn next(&mut self) -> Option<Event> {
        self.read_next()
    }
}

/// Writes an LCM log. Never truncates an existing file: recorded data is not to be lost.
pub struct EventLogWriter {
    raw: RawEventLog,
    path: PathBuf,
    next_eventnum: i64,
}

impl EventLogWriter {
    /// Creates a new log; fails if `path` already exists.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, Error> {
        let path = path.as_ref().to_owned();
        // Create the file exclusively first, so an existing log is never truncated by "w".
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| Error::EventLog {
                path: path.clone(),
                what: format!("cannot create: {e}"),
            })?;
        Ok(EventLogWriter {
            raw: open(&path, "w")?,
            path,
            next_eventnum: 0,
        })
    }

    /// Appends to an existing log (or creates it). Event numbers continue from `first_eventnum`.
    pub fn append(path: impl AsRef<Path>, first_eventnum: i64) -> Result<Self, Error> {
        let path = path.as_ref().to_owned();
        let mut raw = open(&path, "a")?;
        raw.set_next_eventnum(first_eventnum);
        Ok(EventLogWriter {
            raw,
            path,
            next_eventnum: first_eventnum,
        })
    }

    pub fn write_event(&mut self, timestamp: i64, channel: &str, data: &[u8]) -> Result<(), Error> {
        let c = CString::new(channel).map_err(|_| Error::Nul {
            what: "channel name",
        })?;
        if self.raw.write(self.next_eventnum, timestamp, &c, data) {
            self.next_eventnum += 1;
            Ok(())
        } else {
            Err(Error::EventLog {
                path: self.path.clone(),
                what: format!("write failed: {}", std::io::Error::last_os_error()),
            })
        }
    }

    pub fn write_message<T: Message>(
        &mut self,
        timestamp: i64,
        channel: &str,
        msg: &T,
    ) -> Result<(), Error> {
        let bytes = msg.encode()?;
        self.write_event(timestamp, channel, &bytes)
    }
}
