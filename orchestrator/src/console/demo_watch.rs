//! `telestudy demo --tui`: the session screen of the operator the demo's first job simulates,
//! read from the demo's shared picture while the demo runs on its own thread.

use std::collections::VecDeque;
use std::path::Path;
use std::thread::ScopedJoinHandle;
use std::time::{Duration, Instant};

use store::{Access, Store};
use tui::input::Context;
use tui::view::{Cell, SessionView};
use tui::{Action, ConsoleInput, Keymap, Screen, ScreenView};

use super::frame::{run_frames, Flow, Front};
use super::views::{phase, session_view, Grid};
use super::ConsoleError;
use study::demo::Watch;
use study::live::Live;
use study::session;

/// `telestudy demo --tui`: the session screen of the operator the demo's first job simulates,
/// live (in the demo's virtual time), while `demo` runs on its own thread. Keys: help, and quit
/// (which stops watching; the demo goes on to its end).
pub fn watch_demo<T: Send>(
    db: &Path,
    watch: Watch,
    keys: Keymap,
    demo: impl FnOnce() -> T + Send,
) -> Result<T, ConsoleError> {
    std::thread::scope(|scope| {
        let worker = scope.spawn(demo);
        let screen = DemoScreen {
            db,
            watch,
            worker,
            grid: None,
            log: VecDeque::from(["the demo: simulated operators in virtual time".to_string()]),
            live: Live::default(),
        };
        run_frames(screen, keys)
    })
}

/// The watching screen's state: the demo's thread, and whom it shows.
struct DemoScreen<'scope, 'db, T> {
    db: &'db Path,
    watch: Watch,
    worker: ScopedJoinHandle<'scope, T>,
    /// The watched operator's code and schedule, and when it was read.
    grid: Option<(String, Grid, Instant)>,
    log: VecDeque<String>,
    /// The watched session's picture, as read this turn.
    live: Live,
}

impl<T> Front for DemoScreen<'_, '_, T> {
    type Frame = SessionView;
    type Left = ();
    type Output = T;

    fn tick(
        &mut self,
        _console: &mut ConsoleInput,
        _now: Instant,
    ) -> Result<Flow<()>, ConsoleError> {
        if self.worker.is_finished() {
            return Ok(Flow::Leave(()));
        }
        let who = self
            .watch
            .who
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        self.live = self
            .watch
            .live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        // The watched operator's schedule, re-read each second (the store is shared, WAL).
        if let Some(code) = &who {
            let stale = self
                .grid
                .as_ref()
                .is_none_or(|(c, _, at)| c != code || at.elapsed() > Duration::from_secs(1));
            if stale {
                if let Ok(store) = Store::open(self.db, Access::Existing) {
                    let found = session::frozen_protocol(&store)
                        .ok()
                        .zip(store.participant(code).ok().flatten());
                    if let Some((protocol, p)) = found {
                        if let Ok(g) = Grid::load(&store, protocol, p.id) {
                            self.grid = Some((code.clone(), g, Instant::now()));
                        }
                    }
                }
            }
        }
        if let Some((_, g, _)) = self.grid.as_mut() {
            // Re-read while a trial ran, its run is not committed yet: it is not aborted.
            if let Some(c) = &self.live.current {
                for (ord, cell) in g.cells.iter_mut() {
                    if *cell == Cell::Aborted && *ord >= c.ord {
                        *cell = Cell::ToDo;
                    }
                }
            }
        }
        Ok(Flow::Go)
    }

    /// Nothing until the watched operator's schedule is read.
    fn frame(&self, _now: Instant) -> Option<SessionView> {
        let (code, g, _) = self.grid.as_ref()?;
        let total = g.trials.len() as u32;
        Some(session_view(code, g, &self.live, &self.log, total))
    }

    fn render<'a>(&'a self, frame: &'a SessionView) -> ScreenView<'a> {
        ScreenView::Session(frame)
    }

    fn keys(&self) -> (Screen, Context<'_>) {
        let cx = Context {
            phase: phase(self.live.state.as_ref()),
            paused: false,
            missing: &[],
        };
        (Screen::Session, cx)
    }

    fn act(
        &mut self,
        action: Action,
        console: &mut ConsoleInput,
    ) -> Result<Flow<()>, ConsoleError> {
        match action {
            Action::Quit => return Ok(Flow::Leave(())),
            _ => console.hint = Some("the demo runs by itself: only ? and q act here".into()),
        }
        Ok(Flow::Go)
    }

    /// Waits for the demo to end (quitting only stops watching).
    fn finish(self, left: Result<(), ConsoleError>) -> Result<T, ConsoleError> {
        left?;
        self.worker.join().map_err(|_| ConsoleError::Panicked)
    }
}
