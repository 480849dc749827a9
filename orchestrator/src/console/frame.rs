//! The console's one frame loop. [`run_frames`] holds the terminal while a screen runs (and
//! restores it before the screen finishes), reads the terminal's input for at most a frame,
//! draws a frame only when what it shows changed and at most once per [`FRAME`] (30 Hz), and
//! calls the screen's [`Front`] methods for everything else: its turn's work, its frame, its
//! keys and its end. The e-stop key is the keymap's on every screen; what it does is the
//! screen's `act`. A hang-up (the input ends) or a terminal that no longer draws ends the loop
//! with [`ConsoleError::Terminal`], which the screen's `finish` turns into its way out (the
//! session's: ask the session to quit, which aborts at most the running trial, and wait).

use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use tui::input::Context;
use tui::term::{Input, Term};
use tui::{Action, ConsoleInput, Keymap, Screen, ScreenView, Ui};

use super::ConsoleError;

/// At most this often a frame (30 Hz).
pub(super) const FRAME: Duration = Duration::from_millis(33);

/// Whether the loop goes on after a turn's work or an action.
#[derive(Debug)]
pub(super) enum Flow<T> {
    /// On to the next turn.
    Go,
    /// Out of the loop, with this for the screen's `finish`.
    Leave(T),
}

/// A screen the frame loop runs.
pub(super) trait Front {
    /// What a frame shows besides the console's own state (which the loop adds): a frame
    /// equal to the one on the screen is not drawn again.
    type Frame: PartialEq;
    /// What the loop leaves with (from `tick` or `act`).
    type Left;
    /// What the screen's entry point returns.
    type Output;

    /// Whether input (a key, a resize) is drawn at once, before a frame has passed since the
    /// last one. The session's screen says no: a note typed fast, or pasted, is drawn at
    /// most once a frame, not once a character.
    const INPUT_AT_ONCE: bool = true;

    /// The turn's work before its frame: progress, the worker's state, the replay's clock.
    fn tick(
        &mut self,
        console: &mut ConsoleInput,
        now: Instant,
    ) -> Result<Flow<Self::Left>, ConsoleError>;

    /// The frame at `now`; none while there is nothing to show yet.
    fn frame(&self, now: Instant) -> Option<Self::Frame>;

    /// What `frame` is on the terminal.
    fn render<'a>(&'a self, frame: &'a Self::Frame) -> ScreenView<'a>;

    /// Which screen's keys apply now, and what they need to know.
    fn keys(&self) -> (Screen, Context<'_>);

    /// Carries out what the experimenter asked for.
    fn act(
        &mut self,
        action: Action,
        console: &mut ConsoleInput,
    ) -> Result<Flow<Self::Left>, ConsoleError>;

    /// How long to wait for input before the next turn (the loop waits at most a frame).
    fn wait(&self, _now: Instant) -> Duration {
        FRAME
    }

    /// After the terminal is restored: the screen's end, from how the loop ended (an error
    /// too: a terminal that did not open, one that hung up or no longer draws).
    fn finish(self, left: Result<Self::Left, ConsoleError>) -> Result<Self::Output, ConsoleError>;
}

/// Runs `front` on the terminal until it leaves or the terminal fails, then restores the
/// terminal and lets the screen finish.
pub(super) fn run_frames<F: Front>(mut front: F, keys: Keymap) -> Result<F::Output, ConsoleError> {
    let mut term = match Term::open() {
        Ok(t) => t,
        Err(e) => return front.finish(Err(ConsoleError::Terminal(e))),
    };
    let input = tui::term::input();
    let left = turns(&mut term, &input, &mut front, ConsoleInput::new(keys));
    // The terminal first: a screen may wait for its worker while finishing. The input is still
    // read (and dropped) until then.
    drop(term);
    front.finish(left)
}

/// The loop: the screen's work, its frame when due, then input for at most a frame.
fn turns<F: Front>(
    term: &mut Term,
    input: &Receiver<std::io::Result<Input>>,
    front: &mut F,
    mut console: ConsoleInput,
) -> Result<F::Left, ConsoleError> {
    let mut redraw: Redraw<(F::Frame, ConsoleInput)> = Redraw::new(F::INPUT_AT_ONCE);
    loop {
        let now = Instant::now();
        if let Flow::Leave(left) = front.tick(&mut console, now)? {
            return Ok(left);
        }
        if redraw.due(now) {
            if let Some(frame) = front.frame(now) {
                let frame = (frame, console.clone());
                if redraw.changed(&frame) {
                    term.draw(&Ui {
                        view: front.render(&frame.0),
                        console: &console,
                    })
                    .map_err(ConsoleError::Terminal)?;
                    redraw.drawn(frame, now);
                }
            }
        }
        // Wake for the screen's next deadline (a replayed message due), a redraw, or a key.
        let wait = front.wait(now).min(FRAME);
        match next_within(input, wait).map_err(ConsoleError::Terminal)? {
            Some(Input::Key(k)) => {
                if F::INPUT_AT_ONCE {
                    redraw.forget();
                }
                let (screen, cx) = front.keys();
                if let Some(action) = console.on_key(screen, k, cx) {
                    if let Flow::Leave(left) = front.act(action, &mut console)? {
                        return Ok(left);
                    }
                }
            }
            Some(Input::Redraw) => redraw.forget(),
            None => {}
        }
    }
}

/// The next input within `wait`, if any; an error once the terminal is gone (its input ended).
fn next_within(
    input: &Receiver<std::io::Result<Input>>,
    wait: Duration,
) -> std::io::Result<Option<Input>> {
    match input.recv_timeout(wait) {
        Ok(r) => r.map(Some),
        Err(mpsc::RecvTimeoutError::Timeout) => Ok(None),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err(std::io::Error::new(
            std::io::ErrorKind::BrokenPipe,
            "the terminal's input ended",
        )),
    }
}

/// The redraw rule: a frame is drawn when it differs from the one on the screen, at most once
/// per [`FRAME`]; after input that threw the screen's frame away (a resize, or a key on a
/// screen that draws input at once), at once.
pub(super) struct Redraw<V> {
    /// What is on the screen; none before the first frame and after input.
    shown: Option<V>,
    /// When it was drawn.
    at: Option<Instant>,
    input_at_once: bool,
}

impl<V: PartialEq> Redraw<V> {
    pub(super) fn new(input_at_once: bool) -> Redraw<V> {
        Redraw {
            shown: None,
            at: None,
            input_at_once,
        }
    }

    /// Whether a frame may be drawn at `now`.
    pub(super) fn due(&self, now: Instant) -> bool {
        (self.input_at_once && self.shown.is_none())
            || self
                .at
                .is_none_or(|t| now.saturating_duration_since(t) >= FRAME)
    }

    /// Whether `frame` is not the one on the screen.
    pub(super) fn changed(&self, frame: &V) -> bool {
        self.shown.as_ref() != Some(frame)
    }

    /// `frame` was drawn at `now`.
    pub(super) fn drawn(&mut self, frame: V, now: Instant) {
        self.shown = Some(frame);
        self.at = Some(now);
    }

    /// The screen must be drawn again (resized, or input on a screen that shows it at once).
    pub(super) fn forget(&mut self) {
        self.shown = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn a_changed_frame_is_drawn_at_most_once_a_frame() {
        let t0 = Instant::now();
        let mut r = Redraw::new(true);
        assert!(r.due(t0) && r.changed(&1), "the first frame at once");
        r.drawn(1, t0);
        assert!(!r.changed(&1), "an unchanged frame is not drawn again");
        assert!(r.changed(&2));
        assert!(!r.due(ms(t0, 10)), "a change within the frame waits");
        assert!(!r.due(ms(t0, 32)));
        assert!(r.due(ms(t0, 33)));
        r.drawn(2, ms(t0, 40));
        assert!(!r.due(ms(t0, 72)) && r.due(ms(t0, 73)));
        // A clock that seems to step back never draws early.
        assert!(!r.due(t0));
    }

    #[test]
    fn input_is_drawn_at_once_only_where_the_screen_says_so() {
        let t0 = Instant::now();
        let mut at_once = Redraw::new(true);
        at_once.drawn("frame", t0);
        at_once.forget();
        assert!(at_once.due(ms(t0, 1)) && at_once.changed(&"frame"));
        let mut capped = Redraw::new(false);
        capped.drawn("frame", t0);
        capped.forget();
        assert!(
            capped.changed(&"frame"),
            "a resize redraws even the same frame"
        );
        assert!(!capped.due(ms(t0, 1)), "but within the frame cap");
        assert!(capped.due(ms(t0, 33)));
    }

    #[test]
    fn input_is_waited_for_within_the_wait_and_a_hang_up_is_an_error() {
        let (tx, rx) = mpsc::channel();
        assert_eq!(next_within(&rx, Duration::ZERO).unwrap(), None);
        tx.send(Ok(Input::Redraw)).unwrap();
        assert_eq!(
            next_within(&rx, Duration::ZERO).unwrap(),
            Some(Input::Redraw)
        );
        tx.send(Err(std::io::Error::other("read failed"))).unwrap();
        assert!(next_within(&rx, Duration::ZERO).is_err());
        drop(tx);
        let e = next_within(&rx, Duration::ZERO).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::BrokenPipe);
    }
}
