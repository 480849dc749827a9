//! The one clock abstraction of the rig: nodes read time only through it, so a test or a
//! lockstep simulation can drive them with virtual time.

use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

pub trait Clock: Send + Sync {
    /// Microseconds since the Unix epoch.
    fn now_utime(&self) -> i64;
}

/// The system's wall clock.
#[derive(Debug, Default, Clone, Copy)]
pub struct WallClock;

impl Clock for WallClock {
    fn now_utime(&self) -> i64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as i64)
    }
}

/// A clock that moves only when told to.
#[derive(Debug, Default)]
pub struct ManualClock(AtomicI64);

impl ManualClock {
    pub fn new(utime: i64) -> Self {
        ManualClock(AtomicI64::new(utime))
    }

    pub fn set(&self, utime: i64) {
        self.0.store(utime, Ordering::SeqCst);
    }

    pub fn advance(&self, us: i64) {
        self.0.fetch_add(us, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_utime(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_moves_only_when_told() {
        let c = ManualClock::new(5);
        assert_eq!(c.now_utime(), 5);
        c.advance(10);
        assert_eq!(c.now_utime(), 15);
        c.set(-3);
        assert_eq!(c.now_utime(), -3);
        assert!(WallClock.now_utime() > 1_600_000_000_000_000);
    }
}
