//! The bindings: the bindable commands ([`Bind`]) and the keys as bindings name them
//! ([`Key`]); [`Keymap`], the defaults with a `--keys` file's overrides by command name, where
//! every key stays bound to one command ([`KeyError`] says why a file is refused).

use std::collections::BTreeMap;

use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// The bindable commands, by the names a key file uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Bind {
    Start,
    Success,
    Fell,
    Retry,
    Abort,
    Pause,
    Note,
    EStop,
    ResetEStop,
    Quit,
    Help,
}

impl Bind {
    pub const ALL: [Bind; 11] = [
        Bind::Start,
        Bind::Success,
        Bind::Fell,
        Bind::Retry,
        Bind::Abort,
        Bind::Pause,
        Bind::Note,
        Bind::EStop,
        Bind::ResetEStop,
        Bind::Quit,
        Bind::Help,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Bind::Start => "start",
            Bind::Success => "success",
            Bind::Fell => "fell",
            Bind::Retry => "retry",
            Bind::Abort => "abort",
            Bind::Pause => "pause",
            Bind::Note => "note",
            Bind::EStop => "estop",
            Bind::ResetEStop => "reset_estop",
            Bind::Quit => "quit",
            Bind::Help => "help",
        }
    }

    pub fn describe(self) -> &'static str {
        match self {
            Bind::Start => "start the next trial",
            Bind::Success => "mark the trial a success",
            Bind::Fell => "mark: the cup fell",
            Bind::Retry => "a failed attempt: try again",
            Bind::Abort => "abort the trial (it runs again later)",
            Bind::Pause => "pause / resume",
            Bind::Note => "write a note (stored, timestamped)",
            Bind::EStop => "EMERGENCY STOP the arm (any screen)",
            Bind::ResetEStop => "reset the e-stop (asks first)",
            Bind::Quit => "quit (asks first)",
            Bind::Help => "this help",
        }
    }
}

/// A key as bindings name it: a code and whether Ctrl is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Key {
    pub code: KeyCode,
    pub ctrl: bool,
}

impl Key {
    pub(crate) fn of(e: &KeyEvent) -> Key {
        Key {
            code: e.code,
            ctrl: e.modifiers.contains(KeyModifiers::CONTROL),
        }
    }

    /// `"s"`, `"R"`, `"space"`, `"ctrl-e"`, `"F5"`, `"enter"`: names in any case (as the help
    /// shows them), a single character as it is typed.
    pub fn parse(s: &str) -> Option<Key> {
        let lower = s.to_ascii_lowercase();
        let (ctrl, rest) = match lower.strip_prefix("ctrl-") {
            Some(_) => (true, &s[5..]),
            None => (false, s),
        };
        let name = rest.to_ascii_lowercase();
        let code = match name.as_str() {
            "space" => KeyCode::Char(' '),
            "enter" => KeyCode::Enter,
            "tab" => KeyCode::Tab,
            "backspace" => KeyCode::Backspace,
            "delete" => KeyCode::Delete,
            f if f.len() > 1 && f.starts_with('f') => match f[1..].parse() {
                Ok(n @ 1..=24) => KeyCode::F(n),
                _ => return None,
            },
            _ if rest.chars().count() == 1 => {
                let c = rest.chars().next()?;
                // Terminals report Ctrl with a letter in lower case.
                KeyCode::Char(if ctrl { c.to_ascii_lowercase() } else { c })
            }
            _ => return None,
        };
        Some(Key { code, ctrl })
    }

    /// Text in a note: a character typed without Ctrl.
    pub(crate) fn is_text(self) -> bool {
        matches!(self.code, KeyCode::Char(_)) && !self.ctrl
    }

    /// Keys the screens use themselves (confirm, submit, answer, move, rank), which a
    /// command acting on every screen must not take.
    fn reserved(self) -> bool {
        if self.ctrl {
            return false;
        }
        match self.code {
            KeyCode::Enter | KeyCode::Esc | KeyCode::Tab | KeyCode::BackTab => true,
            KeyCode::Backspace | KeyCode::Up | KeyCode::Down | KeyCode::Left | KeyCode::Right => {
                true
            }
            KeyCode::Char(c) => c.is_ascii_digit() || "yYhjklaAbBcCgG[]{}+=-".contains(c),
            _ => false,
        }
    }

    pub fn label(self) -> String {
        let base = match self.code {
            KeyCode::Char(' ') => "Space".to_string(),
            KeyCode::Char(c) => c.to_string(),
            KeyCode::Enter => "Enter".into(),
            KeyCode::Tab => "Tab".into(),
            KeyCode::Backspace => "Backspace".into(),
            KeyCode::Delete => "Delete".into(),
            KeyCode::F(n) => format!("F{n}"),
            other => format!("{other:?}"),
        };
        if self.ctrl {
            format!("Ctrl-{}", base.to_uppercase())
        } else {
            base
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("keys.{0}: no such command (known: {known})", known = Bind::ALL.map(Bind::name).join(", "))]
    UnknownCommand(String),
    #[error("keys.{command}: {key:?} is not a key (a character, space, enter, tab, f1..f12, ctrl-<key>)")]
    BadKey { command: String, key: String },
    #[error("keys: {key} is bound to both {first} and {second}")]
    Taken {
        key: String,
        first: String,
        second: String,
    },
    #[error("keys.{command}: needs at least one key")]
    Unbound { command: String },
    #[error(
        "keys.estop: needs a key that works while a note is typed (Ctrl-<key> or a function key)"
    )]
    EStopInNotes,
    #[error("keys.{command}: {key} is the screens' own (Enter, Esc, Tab, arrows, Backspace, digits, y, h j k l, a b c, g G [ ] {{ }} + = -)")]
    Reserved { command: String, key: String },
}

/// The bindings. E-stop has two keys by default: Space, and Ctrl-E, which also works while a
/// note is being typed.
#[derive(Debug, Clone, PartialEq)]
pub struct Keymap {
    keys: BTreeMap<Bind, Vec<Key>>,
}

impl Default for Keymap {
    fn default() -> Self {
        let k = |s: &str| Key::parse(s).expect("a default key");
        let keys = BTreeMap::from([
            (Bind::Start, vec![k("s")]),
            (Bind::Success, vec![k("y")]),
            (Bind::Fell, vec![k("f")]),
            (Bind::Retry, vec![k("r")]),
            (Bind::Abort, vec![k("a")]),
            (Bind::Pause, vec![k("p")]),
            (Bind::Note, vec![k("n")]),
            (Bind::EStop, vec![k("space"), k("ctrl-e")]),
            (Bind::ResetEStop, vec![k("R")]),
            (Bind::Quit, vec![k("q")]),
            (Bind::Help, vec![k("?")]),
        ]);
        Keymap { keys }
    }
}

impl Keymap {
    /// The defaults with `overrides` (command name → key names) applied; every key stays
    /// bound to one command.
    pub fn with_overrides(overrides: &BTreeMap<String, Vec<String>>) -> Result<Keymap, KeyError> {
        let mut map = Keymap::default();
        for (name, keys) in overrides {
            let bind = Bind::ALL
                .into_iter()
                .find(|b| b.name() == name)
                .ok_or_else(|| KeyError::UnknownCommand(name.clone()))?;
            let parsed = keys
                .iter()
                .map(|k| {
                    Key::parse(k).ok_or_else(|| KeyError::BadKey {
                        command: name.clone(),
                        key: k.clone(),
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            map.keys.insert(bind, parsed);
        }
        for b in [Bind::EStop, Bind::Quit, Bind::Help, Bind::ResetEStop] {
            let keys = map.keys(b);
            if keys.is_empty() {
                return Err(KeyError::Unbound {
                    command: b.name().into(),
                });
            }
            // These act on every screen, before the screen's own keys.
            if let Some(k) = keys.iter().find(|k| k.reserved()) {
                return Err(KeyError::Reserved {
                    command: b.name().into(),
                    key: k.label(),
                });
            }
        }
        if map.keys(Bind::EStop).iter().all(|k| k.is_text()) {
            return Err(KeyError::EStopInNotes);
        }
        let mut seen: Vec<(Key, Bind)> = Vec::new();
        for (b, ks) in &map.keys {
            for k in ks {
                if let Some((_, first)) = seen.iter().find(|(s, _)| s == k) {
                    return Err(KeyError::Taken {
                        key: k.label(),
                        first: first.name().into(),
                        second: b.name().into(),
                    });
                }
                seen.push((*k, *b));
            }
        }
        Ok(map)
    }

    pub fn keys(&self, b: Bind) -> &[Key] {
        self.keys.get(&b).map_or(&[], Vec::as_slice)
    }

    /// "Space/Ctrl-E".
    pub fn label(&self, b: Bind) -> String {
        self.keys(b)
            .iter()
            .map(|k| k.label())
            .collect::<Vec<_>>()
            .join("/")
    }

    pub(crate) fn bound(&self, key: Key) -> Option<Bind> {
        self.keys
            .iter()
            .find(|(_, ks)| ks.contains(&key))
            .map(|(b, _)| *b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bindings_are_overridden_by_name_and_never_shared() {
        let o = BTreeMap::from([("start".to_string(), vec!["f5".to_string()])]);
        let k = Keymap::with_overrides(&o).unwrap();
        assert_eq!(k.label(Bind::Start), "F5");
        let bad = BTreeMap::from([("launch".to_string(), vec!["l".to_string()])]);
        assert!(matches!(
            Keymap::with_overrides(&bad),
            Err(KeyError::UnknownCommand(_))
        ));
        let taken = BTreeMap::from([("start".to_string(), vec!["q".to_string()])]);
        let e = Keymap::with_overrides(&taken).unwrap_err().to_string();
        assert!(e.contains("q is bound to both"), "{e}");
        let nokey = BTreeMap::from([("start".to_string(), vec!["shift".to_string()])]);
        assert!(matches!(
            Keymap::with_overrides(&nokey),
            Err(KeyError::BadKey { .. })
        ));
        let o = |k: &str, v: &[&str]| {
            BTreeMap::from([(k.to_string(), v.iter().map(|s| s.to_string()).collect())])
        };
        assert!(matches!(
            Keymap::with_overrides(&o("estop", &[])),
            Err(KeyError::Unbound { .. })
        ));
        assert!(matches!(
            Keymap::with_overrides(&o("estop", &["space"])),
            Err(KeyError::EStopInNotes)
        ));
        assert!(matches!(
            Keymap::with_overrides(&o("quit", &["a"])),
            Err(KeyError::Reserved { .. })
        ));
        assert!(matches!(
            Keymap::with_overrides(&o("estop", &["enter", "ctrl-x"])),
            Err(KeyError::Reserved { .. })
        ));
        // Names in the case the help shows them.
        let k = Keymap::with_overrides(&o("estop", &["F12", "Ctrl-X"])).unwrap();
        assert_eq!(k.label(Bind::EStop), "F12/Ctrl-X");
    }
}
