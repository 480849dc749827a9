//! `telestudy replay`: a logged trial's messages published again over LCM, with their original
//! relative timing (or faster, or as fast as possible), so lcm-spy, the console or any LCM tool
//! can watch it. The bytes are the stored ones: what was received is what is sent.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use store::{MessageScope, Store};

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// This many times the recorded speed (1 = as recorded).
    Speed(f64),
    /// No waiting.
    Max,
}

#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// `trial_results.trial_id`: its committed run is replayed.
    pub trial: i64,
    pub pace: Pace,
    /// Skip this far into the trial.
    pub start_offset: Duration,
    /// Only channels that match (whole name).
    pub channels: Option<regex::Regex>,
    pub url: Option<lcm::Url>,
    /// Again from the start until stopped.
    pub repeat: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReplayReport {
    pub run: i64,
    pub published: u64,
    pub passes: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error("trial {0} has no committed run to replay (see `telestudy sql \"SELECT trial_id FROM trial_results\"`)")]
    NoRun(i64),
    #[error("LCM")]
    Lcm(#[from] lcm::Error),
}

const PAGE: u32 = 10_000;

/// Replays until the run's end (each pass, with `repeat`), or until `stop` is set.
pub fn replay(
    store: &Store,
    c: &ReplayConfig,
    stop: &AtomicBool,
) -> Result<ReplayReport, ReplayError> {
    let run = store
        .committed_run(c.trial)?
        .ok_or(ReplayError::NoRun(c.trial))?;
    let lcm = lcm::Lcm::new(c.url.as_ref().map(lcm::Url::as_str))?;
    let mut report = ReplayReport {
        run,
        ..ReplayReport::default()
    };
    let offset = i64::try_from(c.start_offset.as_micros()).unwrap_or(i64::MAX);
    loop {
        report.passes += 1;
        // The pass's first stored message, and the wall clock at the first one published.
        let (mut after, mut first, mut started) = (0, None, None::<Instant>);
        loop {
            let page = store.messages_after(MessageScope::Run(run), after, PAGE)?;
            let Some(last) = page.last() else { break };
            after = last.id;
            for m in &page {
                if stop.load(Ordering::SeqCst) {
                    return Ok(report);
                }
                let base = *first.get_or_insert(m.recv_utime);
                let at = m.recv_utime - base;
                if at < offset {
                    continue;
                }
                if c.channels.as_ref().is_some_and(|r| !r.is_match(&m.channel)) {
                    continue;
                }
                if let Pace::Speed(x) = c.pace {
                    let t0 = *started.get_or_insert_with(Instant::now);
                    let due = t0 + Duration::from_secs_f64((at - offset) as f64 * 1e-6 / x);
                    // Wait in short steps, so that a stop is heard.
                    while let Some(left) = due.checked_duration_since(Instant::now()) {
                        if stop.load(Ordering::SeqCst) {
                            return Ok(report);
                        }
                        std::thread::sleep(left.min(Duration::from_millis(100)));
                    }
                }
                lcm.publish_raw(&m.channel, &m.payload)?;
                report.published += 1;
            }
        }
        if !c.repeat || report.published == 0 {
            return Ok(report);
        }
    }
}
