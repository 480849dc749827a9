//! `telestudy replay`: a logged trial's messages published again over LCM, with their original
//! relative timing (or faster, or as fast as possible), so lcm-spy, the console or any LCM tool
//! can watch it. The bytes are the stored ones: what was received is what is sent.
//!
//! A [`Player`] (in `player.rs`) is the replay's clock and position, pure (the wall clock is
//! passed in): it plays, pauses, steps a camera frame at a time (forward or back) and seeks,
//! and says which stored messages are due. [`Replay`] is a player over a run's messages and an
//! LCM handle; [`replay`] drives one, alone or from commands (the line console; the terminal UI
//! drives one itself). [`replan`] runs the same trial's hand stream through a fresh planner
//! instead (counterfactual re-planning).

mod player;
pub mod replan;

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use lcmtypes::channels;
use rig::clock::{Clock, WallClock};
use rig::monitor::UTIME_BYTES;
use store::{MessageScope, Store, StoredMessage, TrialSummary};

pub use player::{frame_starts, Control, Pace, PlayState, Player};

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
    /// Start paused (and wait for commands).
    pub paused: bool,
    /// Replay arm commands even where a live arm driver answers (`--to-live-arm`), stamped
    /// with the time they are sent (a driver refuses commands older than its watchdog period:
    /// without this, a driver that starts during the replay refuses every replayed one).
    pub to_live_arm: bool,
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
    #[error("trial {0} has no committed run (see `telestudy sql \"SELECT trial_id FROM trial_results\"`)")]
    NoRun(i64),
    #[error(
        "an arm driver answers on this bus (MICO_STATUS heard): replayed MICO_COMMAND and ESTOP \
         messages would drive it. Replay on another --lcm-url, leave them out (--channels), or \
         say --to-live-arm"
    )]
    LiveArm,
    #[error("LCM")]
    Lcm(#[from] lcm::Error),
}

/// How long a replay listens for a live arm driver before it starts: the driver's status comes
/// at 10 Hz, so a driver that is up is heard several times over.
const LIVE_ARM_WINDOW: Duration = Duration::from_millis(500);

/// Whether an arm driver's status is heard on `lcm` within [`LIVE_ARM_WINDOW`].
fn live_arm(lcm: &lcm::Lcm) -> Result<bool, ReplayError> {
    let heard = std::sync::Arc::new(AtomicBool::new(false));
    let h = std::sync::Arc::clone(&heard);
    let pattern = regex::escape(channels::MICO_STATUS);
    let _sub = lcm.subscribe_raw(&pattern, move |_| h.store(true, Ordering::SeqCst))?;
    let until = Instant::now() + LIVE_ARM_WINDOW;
    while let Some(left) = until.checked_duration_since(Instant::now()) {
        if heard.load(Ordering::SeqCst) {
            break;
        }
        lcm.handle_timeout(left)?;
    }
    Ok(heard.load(Ordering::SeqCst))
}

const PAGE: u32 = 10_000;

/// A run's messages, a player over them and the bus they go to.
pub struct Replay {
    pub run: i64,
    pub trial: Option<TrialSummary>,
    /// The messages replayed (those the channel filter keeps), in the stored order.
    messages: Vec<StoredMessage>,
    /// The run's first message (the filter's or not): time 0.
    base: i64,
    pub player: Player,
    lcm: lcm::Lcm,
    pub published: u64,
    /// Stamp MICO_COMMAND and ESTOP with the time they are sent (`--to-live-arm`).
    restamp_commands: bool,
}

impl Replay {
    /// The trial's committed run, read whole (a trial is thousands of messages, not millions),
    /// positioned at the start offset, paused.
    pub fn open(store: &Store, c: &ReplayConfig) -> Result<Replay, ReplayError> {
        let run = store
            .committed_run(c.trial)?
            .ok_or(ReplayError::NoRun(c.trial))?;
        let trial = store.trial_summary(c.trial)?;
        let lcm = lcm::Lcm::new(c.url.as_ref().map(lcm::Url::as_str))?;
        let (mut messages, mut after, mut base) = (Vec::new(), 0, None);
        loop {
            let page =
                store.messages_after(MessageScope::Run(run), after, PAGE, study::rows::encode)?;
            let Some(last) = page.last() else { break };
            after = last.id;
            base = base.or(page.first().map(|m| m.recv_utime));
            messages.extend(
                page.into_iter()
                    .filter(|m| c.channels.as_ref().is_none_or(|r| r.is_match(&m.channel))),
            );
        }
        // Replayed commands move whatever arm listens: never a live one unless told to. An
        // in-process bus (memq://) has nobody else on it.
        let in_process = c
            .url
            .as_ref()
            .is_some_and(|u| u.as_str().starts_with("memq://"));
        let commands = messages
            .iter()
            .any(|m| m.channel == channels::MICO_COMMAND || m.channel == channels::ESTOP);
        if commands && !in_process && !c.to_live_arm && live_arm(&lcm)? {
            return Err(ReplayError::LiveArm);
        }
        let base = base.unwrap_or(0);
        let times = messages.iter().map(|m| m.recv_utime - base).collect();
        let frames = frame_starts(messages.iter().map(|m| m.channel.as_str()));
        let mut player = Player::new(times, frames, c.pace, c.repeat);
        player.begin_at(i64::try_from(c.start_offset.as_micros()).unwrap_or(i64::MAX));
        Ok(Replay {
            run,
            trial,
            messages,
            base,
            player,
            lcm,
            published: 0,
            restamp_commands: c.to_live_arm,
        })
    }

    pub fn messages(&self) -> &[StoredMessage] {
        &self.messages
    }

    /// A message's time in the trial, s.
    pub fn at_s(&self, m: &StoredMessage) -> f64 {
        (m.recv_utime - self.base) as f64 * 1e-6
    }

    fn publish(&mut self, r: Range<usize>, stop: &AtomicBool) -> Result<(), ReplayError> {
        for m in &self.messages[r] {
            if stop.load(Ordering::SeqCst) {
                return Ok(());
            }
            let commands = m.channel == channels::MICO_COMMAND || m.channel == channels::ESTOP;
            if self.restamp_commands && commands && m.payload.len() >= UTIME_BYTES.end {
                let mut p = m.payload.clone();
                p[UTIME_BYTES].copy_from_slice(&WallClock.now_utime().to_be_bytes());
                self.lcm.publish_raw(&m.channel, &p)?;
            } else {
                self.lcm.publish_raw(&m.channel, &m.payload)?;
            }
            self.published += 1;
        }
        Ok(())
    }

    /// Publishes what is due.
    pub fn tick(&mut self, now: Instant, stop: &AtomicBool) -> Result<(), ReplayError> {
        let r = self.player.due(now);
        self.publish(r, stop)
    }

    /// Carries out `c`, publishing what it steps over.
    pub fn control(
        &mut self,
        c: Control,
        now: Instant,
        stop: &AtomicBool,
    ) -> Result<(), ReplayError> {
        let r = self.player.control(c, now);
        self.publish(r, stop)
    }

    /// Publishes `channel` on the replay's bus (the console's e-stop).
    pub fn publish_on_bus(&self, channel: &str, data: &[u8]) -> Result<(), ReplayError> {
        Ok(self.lcm.publish_raw(channel, data)?)
    }

    /// "paused at 3.20 s of 21.43 s · frame 97 of 642 · ×1 · 1234 published".
    pub fn status(&self, now: Instant) -> String {
        let (f, n) = self.player.frame();
        format!(
            "{} at {:.2} s of {:.2} s · frame {f} of {n} · {} · {} published",
            self.player.state().name(),
            self.player.clock(now).clamp(0, self.player.duration()) as f64 * 1e-6,
            self.player.duration() as f64 * 1e-6,
            self.player.pace().label(),
            self.published
        )
    }

    pub fn report(&self) -> ReplayReport {
        ReplayReport {
            run: self.run,
            published: self.published,
            passes: self.player.passes(),
        }
    }
}

/// Checks for a stop and for commands at least this often.
const POLL: Duration = Duration::from_millis(100);

/// Replays until the run's end (each pass, with `repeat`), or until `stop` is set. With
/// `controls` (the line console), it also takes commands, and `on_control` hears the replay
/// after each; when their sender is gone it plays on to the end (or stops, if paused).
pub fn replay(
    store: &Store,
    c: &ReplayConfig,
    stop: &AtomicBool,
    controls: Option<Receiver<Result<Control, String>>>,
    mut on_control: impl FnMut(&Replay, Option<&str>),
) -> Result<ReplayReport, ReplayError> {
    let mut r = Replay::open(store, c)?;
    if !c.paused {
        r.player.play(Instant::now());
    }
    if controls.is_some() {
        on_control(&r, None);
    }
    let mut controls = controls;
    while !stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        r.tick(now, stop)?;
        let state = r.player.state();
        if controls.is_none() && state != PlayState::Playing {
            break;
        }
        let wait = r.player.wake(now).unwrap_or(POLL).min(POLL);
        match &controls {
            Some(rx) => match rx.recv_timeout(wait) {
                Ok(Ok(Control::Quit)) => break,
                Ok(Ok(cmd)) => {
                    r.control(cmd, Instant::now(), stop)?;
                    on_control(&r, None);
                }
                Ok(Err(e)) => on_control(&r, Some(&e)),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => controls = None,
            },
            None => std::thread::sleep(wait),
        }
    }
    Ok(r.report())
}
