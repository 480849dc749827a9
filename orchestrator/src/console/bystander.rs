//! The ranking screen: a bystander's session on its own thread, each set shown as the session
//! draws it, each ranking typed here and sent back to it.

use std::path::Path;
use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;
use std::time::Instant;

use tui::input::{Context, RankForm};
use tui::view::{Phase, RankingView};
use tui::{Action, ConsoleInput, Keymap, Screen, ScreenView};

use super::frame::{run_frames, Flow, Front};
use super::views::ranking_view;
use super::ConsoleError;
use study::bystander::{self, BystanderDriver, Shown};
use study::session::SessionError;

/// A bystander's ranking session from the console; returns the sets ranked.
pub fn run_bystander(db: &Path, evaluator: &str, keys: Keymap) -> Result<u32, ConsoleError> {
    let (set_tx, set_rx): (Sender<(Shown, Vec<String>)>, Receiver<_>) = mpsc::channel();
    let (rank_tx, rank_rx) = mpsc::channel::<Vec<Vec<char>>>();
    let worker = {
        let (db, evaluator) = (db.to_path_buf(), evaluator.to_string());
        std::thread::spawn(move || {
            bystander::run(
                &db,
                &evaluator,
                BystanderDriver::Commands(rank_rx),
                true,
                |shown, criteria| {
                    let names = criteria
                        .iter()
                        .map(|c| c.name().replace('_', " "))
                        .collect();
                    let _ = set_tx.send((shown.clone(), names));
                },
            )
        })
    };
    let screen = RankingScreen {
        evaluator,
        worker,
        sets: set_rx,
        ranks: rank_tx,
        current: None,
        n: 0,
    };
    run_frames(screen, keys)
}

/// The ranking screen's state: the session's thread, its sets and the rankings sent back.
struct RankingScreen<'e> {
    evaluator: &'e str,
    worker: JoinHandle<Result<u32, SessionError>>,
    /// The sets as the session shows them, with their criteria's names.
    sets: Receiver<(Shown, Vec<String>)>,
    /// Per set, per criterion, the labels best first.
    ranks: Sender<Vec<Vec<char>>>,
    /// The set being ranked.
    current: Option<(Shown, Vec<String>)>,
    /// Sets shown so far.
    n: u32,
}

impl Front for RankingScreen<'_> {
    type Frame = RankingView;
    type Left = ();
    type Output = u32;

    fn tick(
        &mut self,
        console: &mut ConsoleInput,
        _now: Instant,
    ) -> Result<Flow<()>, ConsoleError> {
        if self.current.is_none() {
            if let Ok(s) = self.sets.try_recv() {
                console.rank = RankForm::new(s.1.len(), s.0.labelled.len());
                self.n += 1;
                self.current = Some(s);
            } else if self.worker.is_finished() {
                return Ok(Flow::Leave(()));
            }
        }
        Ok(Flow::Go)
    }

    fn frame(&self, _now: Instant) -> Option<RankingView> {
        Some(match &self.current {
            Some((s, c)) => ranking_view(self.evaluator, self.n, s, c),
            None => RankingView {
                evaluator: self.evaluator.to_string(),
                progress: "waiting for the next set".into(),
                ..RankingView::default()
            },
        })
    }

    fn render<'a>(&'a self, frame: &'a RankingView) -> ScreenView<'a> {
        ScreenView::Ranking(frame)
    }

    fn keys(&self) -> (Screen, Context<'_>) {
        let cx = Context {
            phase: Phase::Ready,
            paused: false,
            missing: &[],
        };
        (Screen::Ranking, cx)
    }

    fn act(
        &mut self,
        action: Action,
        console: &mut ConsoleInput,
    ) -> Result<Flow<()>, ConsoleError> {
        match action {
            Action::Rank(orders) => {
                if let Some((s, _)) = self.current.take() {
                    let labels: Vec<Vec<char>> = orders
                        .iter()
                        .map(|o| o.iter().map(|i| s.labelled[*i].0).collect())
                        .collect();
                    let _ = self.ranks.send(labels);
                }
            }
            Action::Quit => return Ok(Flow::Leave(())),
            Action::EStop => {
                console.hint = Some("a ranking session drives no arm: nothing to stop".into())
            }
            _ => {}
        }
        Ok(Flow::Go)
    }

    /// Waits for the session (after the last committed set); a terminal that failed leaves it
    /// to end by itself.
    fn finish(self, left: Result<(), ConsoleError>) -> Result<u32, ConsoleError> {
        left?;
        let RankingScreen { worker, ranks, .. } = self;
        // Closing the channel ends the worker after the last committed set.
        drop(ranks);
        worker
            .join()
            .map_err(|_| ConsoleError::Panicked)?
            .map_err(ConsoleError::from)
    }
}
