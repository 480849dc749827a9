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
    /// This clock's reading at the wall-clock instant `wall` (µs since the epoch), for a clock
    /// that runs from the wall clock; `None` for virtual time. liblcm stamps each datagram
    /// with the wall time it arrived (`recv_utime`), which a busy process handles later.
    fn at_wall(&self, wall: i64) -> Option<i64> {
        let _ = wall;
        None
    }
}

/// When a message liblcm stamped `recv_wall` (wall µs) arrived, on `clock`, handled `now`:
/// the arrival if the clock runs from the wall clock, never after `now`; else `now`. Clock
/// estimates from heartbeats stamped when handled counted a busy receiver's lag as delay (at
/// `--time-scale 4` a wall millisecond of lag is 4 ms, against `rig check`'s 20 ms bound).
pub fn arrival(clock: &dyn Clock, recv_wall: i64, now: i64) -> i64 {
    match clock.at_wall(recv_wall) {
        Some(t) if recv_wall > 0 => t.min(now),
        _ => now,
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

    fn at_wall(&self, wall: i64) -> Option<i64> {
        Some(wall)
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

    fn scaled(&self, wall: i64) -> i64 {
        // Saturating: the epoch comes from the command line.
        self.epoch
            .saturating_add((wall.saturating_sub(self.epoch) as f64 * self.scale) as i64)
    }
}

impl Clock for ScaledClock {
    fn now_utime(&self) -> i64 {
        self.scaled(WallClock.now_utime())
    }

    fn scale(&self) -> f64 {
        self.scale
    }

    fn at_wall(&self, wall: i64) -> Option<i64> {
        Some(self.scaled(wall))
    }
}

/// Another clock, `ahead_us` ahead (negative: behind): a PC whose clock is off, for tests and
/// rehearsals of the clock checks.
pub struct OffsetClock {
    pub inner: Box<dyn Clock>,
    pub ahead_us: i64,
}

impl Clock for OffsetClock {
    fn now_utime(&self) -> i64 {
        self.inner.now_utime().saturating_add(self.ahead_us)
    }

    fn scale(&self) -> f64 {
        self.inner.scale()
    }

    fn at_wall(&self, wall: i64) -> Option<i64> {
        self.inner
            .at_wall(wall)
            .map(|t| t.saturating_add(self.ahead_us))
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

/// Another node's clock against this one's, from the `utime` of the messages it sent and the
/// times they arrived here. No message arrives before it was sent, so each arrival bounds the
/// other clock's lead from below by sent − received; the sample with the least delay bounds it
/// tightest, and the estimate is the largest bound among the last [`ClockOffset::WINDOW`]
/// samples (NTP's clock filter keeps the least-delay one of its last eight samples too). The
/// estimate is low by that sample's one-way delay (a fraction of a millisecond on a switched
/// LAN): one-way, because heartbeats are not answered. The window lets a stepped clock show
/// within eight samples instead of never.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClockOffset {
    /// sent − received of the last samples (µs), a ring.
    window: [i64; ClockOffset::WINDOW],
    samples: u64,
}

impl ClockOffset {
    /// Samples the estimate is taken over.
    pub const WINDOW: usize = 8;

    /// A message sent at `sent` (the other clock) arrived at `received` (this one).
    pub fn observe(&mut self, sent: i64, received: i64) {
        self.window[(self.samples % Self::WINDOW as u64) as usize] = sent.saturating_sub(received);
        self.samples += 1;
    }

    /// Microseconds the other clock is ahead of this one (negative: behind), less the least
    /// delay seen; `None` before the first sample.
    pub fn ahead_us(&self) -> Option<i64> {
        let n = self.samples.min(Self::WINDOW as u64) as usize;
        self.window[..n].iter().copied().max()
    }

    /// Samples seen.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clock_ahead_is_its_lead_less_the_least_delay_and_a_step_shows_within_the_window() {
        let mut c = ClockOffset::default();
        assert_eq!(c.ahead_us(), None);
        // 80 ms ahead; delays 3, 0.4, 9 ms.
        for (t, delay) in [(0, 3_000), (1_000_000, 400), (2_000_000, 9_000)] {
            c.observe(t + 80_000, t + delay);
        }
        assert_eq!(c.ahead_us(), Some(79_600));
        assert_eq!(c.samples(), 3);
        // The clock is stepped back to agree: eight samples later the lead is gone.
        for i in 0..ClockOffset::WINDOW as i64 {
            let t = 3_000_000 + i * 1_000_000;
            c.observe(t, t + 500);
        }
        assert_eq!(c.ahead_us(), Some(-500));
        // Hostile times saturate.
        c.observe(i64::MIN, i64::MAX);
        assert_eq!(c.ahead_us(), Some(-500));
    }

    /// A heartbeat that arrived 8 ms of wall time before a busy receiver handled it, on a
    /// clock 4× the wall's and 80 ms ahead: its arrival is 32 ms of that clock before.
    #[test]
    fn an_arrival_is_the_wall_stamp_on_this_clock_never_after_handling() {
        let c = OffsetClock {
            inner: Box::new(ScaledClock::new(1_000_000, 4.0).unwrap()),
            ahead_us: 80_000,
        };
        let (recv, handled_wall) = (2_000_000, 2_008_000);
        let now = c.at_wall(handled_wall).unwrap();
        assert_eq!(now, 1_000_000 + 4 * 1_008_000 + 80_000);
        assert_eq!(arrival(&c, recv, now), now - 32_000);
        // A stamp after the handling (another host's clock, a step) is not believed beyond it.
        assert_eq!(arrival(&c, handled_wall + 5_000, now), now);
        // No stamp, or virtual time: when handled.
        assert_eq!(arrival(&c, 0, now), now);
        let manual = ManualClock::new(7);
        assert_eq!(arrival(&manual, recv, 7), 7);
        assert_eq!(arrival(&WallClock, recv, handled_wall), recv);
    }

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
    fn an_offset_clock_is_its_clock_shifted() {
        let c = OffsetClock {
            inner: Box::new(ManualClock::new(1_000)),
            ahead_us: 80_000,
        };
        assert_eq!((c.now_utime(), c.scale()), (81_000, 1.0));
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
