//! `tui`: the experimenter's terminal console (ratatui): presentation only.
//!
//! It renders view models the orchestrator fills ([`view`]), and turns key presses into
//! [`input::Action`]s it hands back ([`input::ConsoleInput`], through the bindings of a
//! [`keymap::Keymap`]); the orchestrator owns the event loop and carries the actions out
//! through the session engine's command API. Invariant: it knows nothing of SQLite or LCM (it
//! depends on neither); the orchestrator depends on it, never the reverse.
#![forbid(unsafe_code)]

pub mod input;
pub mod keymap;
pub mod screens;
pub mod term;
pub mod view;

#[cfg(test)]
mod snapshots;

pub use input::{Action, ConsoleInput, ReplayKey, Screen};
pub use keymap::Keymap;
pub use screens::{ScreenView, Ui};

/// A line of status text: what, and how it stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusLine {
    pub label: String,
    pub value: String,
}

/// Renders status lines as aligned plain text (for output that is not a terminal).
pub fn render_plain(lines: &[StatusLine]) -> String {
    let width = lines
        .iter()
        .map(|l| l.label.chars().count())
        .max()
        .unwrap_or(0);
    lines
        .iter()
        .map(|l| format!("{:<width$}  {}\n", l.label, l.value))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aligns_labels() {
        let s = render_plain(&[
            StatusLine {
                label: "a".into(),
                value: "1".into(),
            },
            StatusLine {
                label: "long".into(),
                value: "2".into(),
            },
        ]);
        assert_eq!(s, "a     1\nlong  2\n");
    }
}
