//! The one clock abstraction of the rig: nodes read time only through it, so a test or a
//! lockstep simulation can drive them with virtual time.

use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// A duration in whole microseconds, the unit of every `utime` (saturating at `i64::MAX`,
/// some 292 000 years: no truncating cast).
pub fn micros(d: Duration) -> i64 {
    i64::try_from(d.as_micros()).unwrap_or(i64::MAX)
}

pub trait Clock: Send + Sync {
    /// Microseconds since the Unix epoch.
    fn now_utime(&self) -> i64;
    /// Clock microseconds per wall microsecond (waits are divided by it).
    fn scale(&self) -> f64 {
        1.0
    }
}

/// The system's wall clock.
#[derive(Debug, Default, Clone, Copy)]
pub struct WallClock;

impl Clock for WallClock {
    fn now_utime(&self) -> i64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, micros)
    }
}

/// Wall time sped up `scale` times around a common `epoch`: now = epoch + (wall − epoch)·scale.
/// Every process of a rig given the same epoch and scale agrees on the time (as far as their
/// wall clocks agree), so `--time-scale` runs a whole study faster than real time.
#[derive(Debug, Clone, Copy)]
pub struct ScaledClock {
    epoch: i64,
    scale: f64,
}

impl ScaledClock {
    /// `None` unless `scale` is finite and positive.
    pub fn new(epoch: i64, scale: f64) -> Option<ScaledClock> {
        (scale.is_finite() && scale > 0.0).then_some(ScaledClock { epoch, scale })
    }
}

impl Clock for ScaledClock {
    fn now_utime(&self) -> i64 {
        // Saturating: the epoch comes from the command line.
        let wall = WallClock.now_utime();
        self.epoch
            .saturating_add((wall.saturating_sub(self.epoch) as f64 * self.scale) as i64)
    }

    fn scale(&self) -> f64 {
        self.scale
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
    fn micros_saturate_instead_of_truncating() {
        assert_eq!(micros(Duration::from_millis(250)), 250_000);
        assert_eq!(micros(Duration::MAX), i64::MAX);
    }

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

    #[test]
    fn scaled_clock_runs_faster_around_its_epoch() {
        assert!(ScaledClock::new(0, 0.0).is_none() && ScaledClock::new(0, f64::NAN).is_none());
        let wall = WallClock.now_utime();
        // An epoch one second ago at 10x: ten seconds have passed on the scaled clock.
        let c = ScaledClock::new(wall - 1_000_000, 10.0).unwrap();
        let t = c.now_utime();
        assert!(t >= wall - 1_000_000 + 10_000_000, "{t}");
        assert_eq!(c.scale(), 10.0);
        // Absurd epochs saturate instead of overflowing (which panics in test builds).
        let _ = ScaledClock::new(i64::MIN, 1000.0).unwrap().now_utime();
        assert!(ScaledClock::new(i64::MAX, 2.0).unwrap().now_utime() < i64::MAX);
    }
}
