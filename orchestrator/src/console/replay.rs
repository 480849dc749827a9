//! The replay screen: a trial's committed run replayed onto a bus at its recorded pace (or
//! faster, or slower), moved by the screen's keys, its position and streams shown as they were
//! there. Its e-stop holds the replay and publishes ESTOP on the replay's bus.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::EstopT;
use rig::clock::Clock as _;
use store::Store;
use tui::input::Context;
use tui::keymap::Bind;
use tui::view::{Phase, ReplayView};
use tui::{Action, ConsoleInput, Keymap, Screen, ScreenView};

use super::frame::{run_frames, Flow, Front, FRAME};
use super::views::replay_view;
use super::ConsoleError;
use crate::replay::{Control, PlayState, Player, Replay, ReplayConfig, ReplayReport};
use study::session::SessionError;

/// `telestudy replay --tui`: the replay view, until the experimenter quits (or a signal). Its
/// e-stop pauses the replay and publishes ESTOP on the replay's bus, where a live arm driver
/// would latch (replayed commands must never move a real arm unstopped).
pub fn run_replay(
    store: &Store,
    c: &ReplayConfig,
    keys: Keymap,
) -> Result<ReplayReport, ConsoleError> {
    let stop = rig::supervisor::stop_on_signals().map_err(SessionError::from)?;
    let mut r = Replay::open(store, c)?;
    if !c.paused {
        r.player.play(Instant::now());
    }
    let target = format!(
        "{} → {}",
        c.channels
            .as_ref()
            .map_or("every channel".to_string(), |re| format!("channels /{re}/")),
        c.url
            .as_ref()
            .map(|u| u.as_str().to_string())
            .or_else(|| std::env::var("LCM_DEFAULT_URL").ok())
            .unwrap_or_else(|| "liblcm's default URL".into())
    );
    let screen = ReplayScreen {
        replay: r,
        stop,
        target,
        estop: false,
        estop_seq: 0,
    };
    run_frames(screen, keys)
}

/// The replay screen's state.
struct ReplayScreen {
    replay: Replay,
    /// Set by a signal: the replay stops.
    stop: Arc<AtomicBool>,
    /// The channels replayed and where they go.
    target: String,
    /// This console's e-stop is engaged (no reset since): the replay publishes nothing more.
    estop: bool,
    /// The sequence number of the last e-stop or reset this console published.
    estop_seq: i64,
}

impl Front for ReplayScreen {
    type Frame = ReplayView;
    type Left = ();
    type Output = ReplayReport;

    // Playing moves the picture with every message: at most one frame per FRAME then, but at
    // once after a key (INPUT_AT_ONCE, the default).

    fn tick(
        &mut self,
        _console: &mut ConsoleInput,
        now: Instant,
    ) -> Result<Flow<()>, ConsoleError> {
        if self.stop.load(Ordering::SeqCst) {
            return Ok(Flow::Leave(()));
        }
        self.replay.tick(now, &self.stop)?;
        Ok(Flow::Go)
    }

    fn frame(&self, now: Instant) -> Option<ReplayView> {
        Some(replay_view(&self.replay, now, self.estop, &self.target))
    }

    fn render<'a>(&'a self, frame: &'a ReplayView) -> ScreenView<'a> {
        ScreenView::Replay(frame)
    }

    fn keys(&self) -> (Screen, Context<'_>) {
        let cx = Context {
            phase: Phase::Ready,
            paused: self.replay.player.state() != PlayState::Playing,
            missing: &[],
        };
        (Screen::Replay, cx)
    }

    /// Wakes for the next message due (or a frame).
    fn wait(&self, now: Instant) -> Duration {
        self.replay.player.wake(now).unwrap_or(FRAME)
    }

    fn act(
        &mut self,
        action: Action,
        console: &mut ConsoleInput,
    ) -> Result<Flow<()>, ConsoleError> {
        match action {
            // After its e-stop the replay publishes nothing more (no play, no step) until
            // the e-stop is reset: the recording must not undo it.
            Action::Replay(tui::ReplayKey::Toggle | tui::ReplayKey::Step(_)) if self.estop => {
                console.hint = Some(format!(
                    "e-stop engaged: reset it ({}) before the replay goes on",
                    console.keys.label(Bind::ResetEStop)
                ));
            }
            Action::Replay(k) => {
                let c = replay_control(k, &self.replay.player);
                self.replay.control(c, Instant::now(), &self.stop)?;
            }
            Action::Quit => return Ok(Flow::Leave(())),
            a @ (Action::EStop | Action::ResetEStop) => {
                let engage = a == Action::EStop;
                if engage {
                    self.replay.player.pause(Instant::now());
                }
                self.estop_seq += 1;
                let m = EstopT {
                    utime: rig::clock::WallClock.now_utime(),
                    seq: self.estop_seq,
                    engage,
                    source: "replay console".into(),
                    reason: if engage {
                        "e-stop from the replay console".into()
                    } else {
                        "reset from the replay console".into()
                    },
                };
                if let Ok(bytes) = m.encode() {
                    self.replay.publish_on_bus(channels::ESTOP, &bytes)?;
                }
                self.estop = engage;
                console.hint = Some(if engage {
                    "ESTOP published on the replay's bus; the replay is paused".into()
                } else {
                    "e-stop reset published".into()
                });
            }
            _ => {}
        }
        Ok(Flow::Go)
    }

    fn finish(self, left: Result<(), ConsoleError>) -> Result<ReplayReport, ConsoleError> {
        left?;
        Ok(self.replay.report())
    }
}

/// What a replay key asks of the replay.
fn replay_control(k: tui::ReplayKey, p: &Player) -> Control {
    match k {
        tui::ReplayKey::Toggle => Control::Toggle,
        tui::ReplayKey::Step(n) => Control::Step(n),
        tui::ReplayKey::Seek(s) => Control::Seek(f64::from(s)),
        tui::ReplayKey::Start => Control::SeekTo(0.0),
        tui::ReplayKey::End => Control::SeekTo(p.duration() as f64 * 1e-6),
        tui::ReplayKey::Faster => Control::Faster,
        tui::ReplayKey::Slower => Control::Slower,
    }
}
