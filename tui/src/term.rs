//! The terminal: raw mode and the alternate screen for as long as a [`Term`] lives, restored
//! when it is dropped, on a panic (ratatui's hook), and by whoever handles a signal calling
//! [`restore`].

use std::io;

use ratatui::DefaultTerminal;

/// The terminal in the console's hands.
pub struct Term {
    // Never dropped: ratatui's `Terminal` prints to stderr from its drop when the cursor cannot
    // be shown, and printing to a terminal that hung up panics. What it holds (a stdout
    // handle, two buffers) goes with the process.
    terminal: std::mem::ManuallyDrop<DefaultTerminal>,
}

impl Term {
    pub fn open() -> io::Result<Term> {
        Ok(Term {
            terminal: std::mem::ManuallyDrop::new(ratatui::try_init()?),
        })
    }
}

impl Drop for Term {
    fn drop(&mut self) {
        let _ = self.terminal.show_cursor();
        restore();
    }
}

/// Leave raw mode and the alternate screen (harmless when not in them).
pub fn restore() {
    let _ = ratatui::try_restore();
}

pub use ratatui::crossterm::event::KeyEvent;

/// What the terminal said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    Key(KeyEvent),
    /// Resized, or something else that needs a redraw.
    Redraw,
}

/// The terminal's input, read on a thread of its own: a reader blocked on (or spinning over) a
/// terminal that hung up never holds up the console, which only waits on the channel. The
/// thread ends when the receiver is dropped and the next input comes, or with the process.
pub fn input() -> std::sync::mpsc::Receiver<io::Result<Input>> {
    use ratatui::crossterm::event::{self, Event};
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || loop {
        let item = event::read().map(|e| match e {
            Event::Key(k) => Input::Key(k),
            _ => Input::Redraw,
        });
        let failed = item.is_err();
        if tx.send(item).is_err() || failed {
            return;
        }
    });
    rx
}

impl Term {
    /// Draws `ui` over the whole terminal.
    pub fn draw(&mut self, ui: &crate::Ui<'_>) -> io::Result<()> {
        self.terminal
            .draw(|f| f.render_widget(ui, f.area()))
            .map(|_| ())
    }
}
