//! `telestudy replay`: a trial's committed run published again (alone, from commands on stdin,
//! or on the console's replay screen with `--tui`), or re-planned (`--replan`, `--controller`,
//! `--gain`, `--frames`).

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc;

use orchestrator::planning::models;
use orchestrator::replay::{self, Control, ReplayConfig};
use planner::{Controller, Gain, Hand};
use store::{Access, Store};

use super::session::ConsoleArgs;
use crate::cli::DbArg;

/// `tui`: the console's replay view (with a `--keys` file, if given).
pub fn run(db: &DbArg, tui: Option<Option<PathBuf>>, c: ReplayConfig) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    let r = match tui {
        Some(keys) => {
            use std::io::IsTerminal;
            anyhow::ensure!(
                std::io::stdin().is_terminal() && std::io::stdout().is_terminal(),
                "--tui needs a terminal (both ways); without one, --paused takes commands on stdin"
            );
            let keys = ConsoleArgs { line: false, keys }.keymap()?;
            orchestrator::console::run_replay(&store, &c, keys)?
        }
        None => {
            let stop = rig::supervisor::stop_on_signals()?;
            // Paused, it takes commands from stdin, a line each.
            let controls = c.paused.then(|| {
                let (tx, rx) = mpsc::channel();
                std::thread::spawn(move || {
                    for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                        if !line.trim().is_empty() && tx.send(Control::parse(&line)).is_err() {
                            return;
                        }
                    }
                });
                rx
            });
            let mut first = true;
            replay::replay(&store, &c, &stop, controls, |r, refused| {
                if std::mem::take(&mut first) {
                    eprintln!(
                        "replay: p (pause/play) | s [N] (step N frames) | b [N] (back) | +S | -S \
                         (seek S s) | g S (go to S s) | faster | slower | speed X|max | q"
                    );
                }
                match refused {
                    Some(why) => say!("refused: {why}"),
                    None => say!("{}", r.status(std::time::Instant::now())),
                }
            })?
        }
    };
    outln!(
        "trial {} (run {}): {} messages published in {} pass{}",
        c.trial,
        r.run,
        r.published,
        r.passes,
        if r.passes == 1 { "" } else { "es" }
    );
    Ok(())
}

pub fn replan(
    db: &DbArg,
    trial: i64,
    controller: Option<Controller>,
    gain: Option<Gain>,
    frames: bool,
) -> anyhow::Result<()> {
    let store = Store::open(&db.path, Access::ReadOnly)?;
    // The search the trials were planned with: the frozen protocol's.
    let search = study::session::frozen_protocol(&store)?.planner.search;
    let planner = models::load_planner(Hand::Mico3, None, None)?.with_search(search);
    // A gain alone re-plans with the recorded controller: the first TRIAL_CONTROL says which.
    let with = match (controller, gain) {
        (None, None) => None,
        (c, g) => {
            let recorded = replay::replan::replan(&store, planner.clone(), trial, None)?;
            let c = c
                .or(recorded.recorded_controller)
                .unwrap_or(Controller::Knitro);
            Some((c, g.unwrap_or(Gain::ONE)))
        }
    };
    let r = replay::replan::replan(&store, planner, trial, with)?;
    out!("{}", r.render(frames));
    Ok(())
}
