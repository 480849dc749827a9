//! `tui`: the experimenter's terminal UI (ratatui), filled by the TUI issue.
//!
//! Owns presentation only: it renders view models that the orchestrator hands it and turns key
//! presses into commands it hands back. Invariant: it knows nothing of SQLite or LCM (it depends
//! on neither); the orchestrator depends on it, never the reverse.
#![forbid(unsafe_code)]

/// A line of status text as the TUI will show it: what, and how it stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusLine {
    pub label: String,
    pub value: String,
}

/// Renders status lines as aligned plain text (the TUI's fallback for non-terminals).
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
