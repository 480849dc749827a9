//! The experimenter's full-screen console: the terminal (`tui`, which draws and reads keys)
//! between the experimenter and what runs: a participant's session or a bystander's ranking
//! session (each on a thread of its own, driven through the same API as without the console;
//! a session through the engine's commands, as `--auto`), the demo, or a replay. Everything
//! recorded is recorded by the engine: the console holds nothing that a crash of it, or of its
//! terminal, could lose.
//!
//! One frame loop runs every screen (`frame.rs`): it holds the terminal, reads input within a
//! frame, redraws only when what a screen shows changed (at most 30 times a second) and treats
//! a hang-up as the end of the screen; each screen plugs its own work, frame, keys and end into
//! it. The screens: a participant's session ([`run_session`]: the home screen, the session's
//! live picture ([`Live`](study::live::Live), refreshed by the session at 10 Hz), the
//! questionnaire), the ranking screen ([`run_bystander`]), the demo's watcher ([`watch_demo`])
//! and the replay ([`run_replay`]). Their view models are built in one place (`views.rs`), from
//! what the screens hold.

use std::path::{Path, PathBuf};

use planner::Planner;
use tui::Keymap;

use study::session::{Rig, SessionError};

mod bystander;
mod demo_watch;
mod frame;
mod replay;
mod session;
mod views;

pub use self::bystander::run_bystander;
pub use self::demo_watch::watch_demo;
pub use self::replay::run_replay;
pub use self::session::run_session;

#[derive(Debug, thiserror::Error)]
pub enum ConsoleError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error("the terminal")]
    Terminal(#[source] std::io::Error),
    #[error("the session thread panicked")]
    Panicked,
    #[error(transparent)]
    Replay(#[from] crate::replay::ReplayError),
}

/// A participant's session, from the console.
pub struct ConsoleSetup {
    pub db: PathBuf,
    pub participant: String,
    pub rig: Rig,
    pub planner: Option<Planner>,
    pub exe: Option<PathBuf>,
    pub keys: Keymap,
}

/// Where a `--sim` rig's children write their stderr while the console owns the terminal:
/// beside the database (`study.db-rig.log`), appended.
pub fn rig_log_path(db: &Path) -> PathBuf {
    let mut name = db.as_os_str().to_owned();
    name.push("-rig.log");
    PathBuf::from(name)
}
