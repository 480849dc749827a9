//! One orchestrator per database: an exclusive advisory lock (flock) on `<db>.lock`, held for
//! as long as a session (or the demo) runs. The operating system releases it when its owner
//! dies, even by SIGKILL, so a crashed orchestrator is detected by the next one, which takes
//! over; a live one makes the next refuse, saying who holds it.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock, released when dropped (or when the process ends).
#[derive(Debug)]
pub struct DbLock {
    _file: File,
    path: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{}: another orchestrator is using this database ({owner}); wait for it to end, or stop it", db.display())]
    Held { db: PathBuf, owner: String },
    #[error("{}: cannot lock", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn lock_path(db: &Path) -> PathBuf {
    let mut name = db.as_os_str().to_owned();
    name.push(".lock");
    PathBuf::from(name)
}

impl DbLock {
    /// Takes the lock of `db`; `what` says who we are (written into the lock file).
    pub fn acquire(db: &Path, what: &str) -> Result<DbLock, LockError> {
        let path = lock_path(db);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut owner = String::new();
                let _ = file.read_to_string(&mut owner);
                return Err(LockError::Held {
                    db: db.to_owned(),
                    owner: if owner.trim().is_empty() {
                        "unknown owner".into()
                    } else {
                        owner.trim().to_string()
                    },
                });
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_string())
            .unwrap_or_else(|_| "this host".into());
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        write!(
            file,
            "{what}, pid {} on {host}, since {}",
            std::process::id(),
            chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)
        )
        .map_err(io)?;
        file.flush().map_err(io)?;
        Ok(DbLock { _file: file, path })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_and_told_who_holds_it() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("study.db");
        let first = DbLock::acquire(&db, "session P01").unwrap();
        let e = DbLock::acquire(&db, "session P02").unwrap_err().to_string();
        assert!(
            e.contains("another orchestrator") && e.contains("session P01"),
            "{e}"
        );
        drop(first);
        DbLock::acquire(&db, "session P02").unwrap();
    }
}
