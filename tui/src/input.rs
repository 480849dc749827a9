//! The console's input state, apart from the session's ([`ConsoleInput`]: overlays, the
//! questionnaire and ranking forms), which turns key presses, through the bindings of a
//! [`Keymap`], into [`Action`]s for the orchestrator. Nothing here runs a command: it only says
//! which one was asked for.

use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyEventKind};

use crate::keymap::{Bind, Key, Keymap};
use crate::view::Phase;

/// What the experimenter asked for; the orchestrator carries it out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    /// Leave the home screen for the session.
    Begin,
    Start {
        confirm_missing: bool,
    },
    Success,
    Fell,
    Retry,
    Abort,
    Pause,
    Resume,
    Note(String),
    EStop,
    ResetEStop,
    Submit(Vec<u8>),
    /// Per criterion, the labels' indices best first.
    Rank(Vec<Vec<usize>>),
    /// The replay screen: move the replay.
    Replay(ReplayKey),
    Quit,
}

/// What the replay screen's keys ask of the replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplayKey {
    /// Play / pause (the pause key).
    Toggle,
    /// Camera frames forward (> 0) or back (< 0); it pauses, and publishes the frame.
    Step(i32),
    /// Seconds forward or back.
    Seek(i32),
    Start,
    End,
    Faster,
    Slower,
}

/// The replay screen's own keys, as its help lists them (the pause key is the binding's).
pub const REPLAY_KEYS: [(&str, &str); 5] = [
    (
        "→ ← / l h",
        "next / previous camera frame (pauses; publishes it)",
    ),
    ("] [", "seek 5 s forward / back"),
    ("} {", "seek 30 s forward / back"),
    ("Home/g End/G", "to the start / to the end"),
    ("+ -", "faster / slower (×2, ×½)"),
];

fn replay_key(code: KeyCode) -> Option<ReplayKey> {
    Some(match code {
        KeyCode::Right | KeyCode::Char('l') => ReplayKey::Step(1),
        KeyCode::Left | KeyCode::Char('h') => ReplayKey::Step(-1),
        KeyCode::Char(']') => ReplayKey::Seek(5),
        KeyCode::Char('[') => ReplayKey::Seek(-5),
        KeyCode::Char('}') => ReplayKey::Seek(30),
        KeyCode::Char('{') => ReplayKey::Seek(-30),
        KeyCode::Home | KeyCode::Char('g') => ReplayKey::Start,
        KeyCode::End | KeyCode::Char('G') => ReplayKey::End,
        KeyCode::Char('+' | '=') => ReplayKey::Faster,
        KeyCode::Char('-') => ReplayKey::Slower,
        _ => return None,
    })
}

/// Which screen the keys are for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Screen {
    Home,
    Session,
    Questionnaire,
    Ranking,
    Replay,
}

/// A question the console asks before acting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Confirm {
    /// Start although these required nodes are missing.
    StartWithout(Vec<String>),
    Abort,
    ResetEStop,
    /// Quit; mid-trial (running, or its questionnaire open) the trial runs again next time.
    Quit {
        mid_trial: bool,
    },
}

impl Confirm {
    pub fn question(&self) -> String {
        match self {
            Confirm::StartWithout(m) => {
                format!("{} missing: start the trial anyway?", m.join(", "))
            }
            Confirm::Abort => "Abort this trial? It is kept as aborted and runs again.".into(),
            Confirm::ResetEStop => "Reset the e-stop? The arm may move again.".into(),
            Confirm::Quit { mid_trial: true } => {
                "Quit? This trial is not committed: it is kept as aborted and runs again next time."
                    .into()
            }
            Confirm::Quit { mid_trial: false } => "Quit the console?".into(),
        }
    }

    fn action(&self) -> Action {
        match self {
            Confirm::StartWithout(_) => Action::Start {
                confirm_missing: true,
            },
            Confirm::Abort => Action::Abort,
            Confirm::ResetEStop => Action::ResetEStop,
            Confirm::Quit { .. } => Action::Quit,
        }
    }
}

/// What covers the screen.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Overlay {
    #[default]
    None,
    Help,
    Confirm(Confirm),
    /// A note being typed.
    Note(String),
}

/// The questionnaire being filled in.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Form {
    pub answers: Vec<Option<u8>>,
    pub cursor: usize,
    pub points: u8,
}

impl Form {
    pub fn new(items: usize, points: u8) -> Form {
        Form {
            answers: vec![None; items],
            cursor: 0,
            points,
        }
    }

    pub fn complete(&self) -> Option<Vec<u8>> {
        self.answers.iter().copied().collect()
    }
}

/// The ranks being given to one set: per criterion, labels best first.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RankForm {
    pub orders: Vec<Vec<usize>>,
    pub criterion: usize,
    pub members: usize,
}

impl RankForm {
    pub fn new(criteria: usize, members: usize) -> RankForm {
        RankForm {
            orders: vec![Vec::new(); criteria],
            criterion: 0,
            members,
        }
    }

    fn complete(&self) -> bool {
        self.orders.iter().all(|o| o.len() == self.members)
    }
}

/// What the keys need to know of the session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Context<'a> {
    pub phase: Phase,
    pub paused: bool,
    pub missing: &'a [String],
}

/// The console's own state, apart from the session's.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConsoleInput {
    pub keys: Keymap,
    pub overlay: Overlay,
    pub form: Form,
    pub rank: RankForm,
    /// A one-line hint, cleared by the next key.
    pub hint: Option<String>,
}

impl ConsoleInput {
    pub fn new(keys: Keymap) -> ConsoleInput {
        ConsoleInput {
            keys,
            ..ConsoleInput::default()
        }
    }

    /// One key press on `screen`; the action it asks for, if any.
    pub fn on_key(&mut self, screen: Screen, e: KeyEvent, cx: Context<'_>) -> Option<Action> {
        if e.kind == KeyEventKind::Release {
            return None;
        }
        let key = Key::of(&e);
        let bound = self.keys.bound(key);
        // The e-stop first, always: over every overlay, on every screen. While a note is
        // typed only its Ctrl binding counts, so that text can hold every character.
        if bound == Some(Bind::EStop)
            && !(key.is_text() && matches!(self.overlay, Overlay::Note(_)))
        {
            self.hint = None;
            return Some(Action::EStop);
        }
        self.hint = None;
        match std::mem::take(&mut self.overlay) {
            Overlay::Help => {
                // Any key closes the help.
                return None;
            }
            Overlay::Confirm(c) => {
                return match e.code {
                    KeyCode::Char('y') | KeyCode::Char('Y') => Some(c.action()),
                    _ => {
                        self.hint = Some("cancelled".into());
                        None
                    }
                };
            }
            Overlay::Note(mut text) => {
                match e.code {
                    KeyCode::Enter if !text.trim().is_empty() => {
                        return Some(Action::Note(text.trim().to_string()));
                    }
                    KeyCode::Enter | KeyCode::Esc => {}
                    KeyCode::Backspace => {
                        text.pop();
                        self.overlay = Overlay::Note(text);
                    }
                    KeyCode::Char(c) if !key.ctrl => {
                        text.push(c);
                        self.overlay = Overlay::Note(text);
                    }
                    _ => self.overlay = Overlay::Note(text),
                }
                return None;
            }
            Overlay::None => {}
        }
        match bound {
            Some(Bind::Help) => {
                self.overlay = Overlay::Help;
                return None;
            }
            Some(Bind::Quit) => {
                self.overlay = Overlay::Confirm(Confirm::Quit {
                    mid_trial: matches!(cx.phase, Phase::Running | Phase::Questionnaire),
                });
                return None;
            }
            Some(Bind::ResetEStop) => {
                self.overlay = Overlay::Confirm(Confirm::ResetEStop);
                return None;
            }
            _ => {}
        }
        match screen {
            Screen::Home => (e.code == KeyCode::Enter).then_some(Action::Begin),
            Screen::Session => self.session_key(bound, cx),
            Screen::Questionnaire => self.questionnaire_key(e.code, bound),
            Screen::Ranking => self.ranking_key(e.code),
            Screen::Replay if bound == Some(Bind::Pause) => Some(Action::Replay(ReplayKey::Toggle)),
            Screen::Replay => replay_key(e.code).map(Action::Replay),
        }
    }

    fn session_key(&mut self, bound: Option<Bind>, cx: Context<'_>) -> Option<Action> {
        let running = cx.phase == Phase::Running;
        let need = |ok: bool, what: &str, hint: &mut Option<String>| {
            if !ok {
                *hint = Some(format!("{what}: only while a trial runs"));
            }
            ok
        };
        match bound? {
            Bind::Start if cx.phase != Phase::Ready => {
                self.hint = Some(format!("cannot start a trial now ({})", cx.phase.name()));
                None
            }
            Bind::Start if !cx.missing.is_empty() => {
                self.overlay = Overlay::Confirm(Confirm::StartWithout(cx.missing.to_vec()));
                None
            }
            Bind::Start => Some(Action::Start {
                confirm_missing: false,
            }),
            Bind::Success => need(running, "success", &mut self.hint).then_some(Action::Success),
            Bind::Fell => need(running, "cup fell", &mut self.hint).then_some(Action::Fell),
            Bind::Retry => need(running, "retry", &mut self.hint).then_some(Action::Retry),
            Bind::Abort => {
                if need(running, "abort", &mut self.hint) {
                    self.overlay = Overlay::Confirm(Confirm::Abort);
                }
                None
            }
            Bind::Pause if cx.paused => Some(Action::Resume),
            Bind::Pause => Some(Action::Pause),
            Bind::Note => {
                self.overlay = Overlay::Note(String::new());
                None
            }
            Bind::EStop | Bind::ResetEStop | Bind::Quit | Bind::Help => None,
        }
    }

    fn questionnaire_key(&mut self, code: KeyCode, bound: Option<Bind>) -> Option<Action> {
        let f = &mut self.form;
        let n = f.answers.len();
        if n == 0 {
            return None;
        }
        match code {
            KeyCode::Up | KeyCode::Char('k') => f.cursor = f.cursor.saturating_sub(1),
            KeyCode::Down | KeyCode::Char('j') | KeyCode::Tab => f.cursor = (f.cursor + 1) % n,
            KeyCode::Left | KeyCode::Char('h') => {
                let v = f.answers[f.cursor].map_or(f.points.div_ceil(2), |v| v.max(2) - 1);
                f.answers[f.cursor] = Some(v);
            }
            KeyCode::Right | KeyCode::Char('l') => {
                let v = f.answers[f.cursor].map_or(f.points.div_ceil(2), |v| (v + 1).min(f.points));
                f.answers[f.cursor] = Some(v);
            }
            KeyCode::Char(c) if c.is_ascii_digit() => {
                let v = c as u8 - b'0';
                if (1..=f.points).contains(&v) {
                    f.answers[f.cursor] = Some(v);
                    f.cursor = (f.cursor + 1).min(n - 1);
                } else {
                    self.hint = Some(format!("answers are 1 to {}", f.points));
                }
            }
            KeyCode::Enter => match f.complete() {
                Some(a) => return Some(Action::Submit(a)),
                None => {
                    let first = f.answers.iter().position(Option::is_none).unwrap_or(0);
                    f.cursor = first;
                    self.hint = Some(format!("item {} is not answered yet", first + 1));
                }
            },
            _ if bound == Some(Bind::Note) => self.overlay = Overlay::Note(String::new()),
            _ => {}
        }
        None
    }

    fn ranking_key(&mut self, code: KeyCode) -> Option<Action> {
        let r = &mut self.rank;
        if r.orders.is_empty() {
            return None;
        }
        match code {
            KeyCode::Up | KeyCode::BackTab => r.criterion = r.criterion.saturating_sub(1),
            KeyCode::Down | KeyCode::Tab => r.criterion = (r.criterion + 1) % r.orders.len(),
            KeyCode::Backspace => {
                r.orders[r.criterion].pop();
            }
            KeyCode::Char(c) if c.is_ascii_alphabetic() => {
                let i = (c.to_ascii_uppercase() as u8).wrapping_sub(b'A') as usize;
                let order = &mut r.orders[r.criterion];
                if i >= r.members {
                    self.hint = Some(format!(
                        "labels are A to {}",
                        (b'A' + r.members as u8 - 1) as char
                    ));
                } else if order.contains(&i) {
                    self.hint = Some(format!("{c} is ranked already: no ties; Backspace undoes"));
                } else {
                    order.push(i);
                    // The last rank follows from the others.
                    if order.len() + 1 == r.members {
                        let last = (0..r.members).find(|j| !order.contains(j));
                        order.extend(last);
                    }
                    if order.len() == r.members && r.criterion + 1 < r.orders.len() {
                        r.criterion += 1;
                    }
                }
            }
            KeyCode::Enter if r.complete() => return Some(Action::Rank(r.orders.clone())),
            KeyCode::Enter => {
                let first = r.orders.iter().position(|o| o.len() < r.members);
                r.criterion = first.unwrap_or(0);
                self.hint = Some("every criterion needs a full ranking".into());
            }
            _ => {}
        }
        None
    }

    /// The key hints of `screen`, most important first (the status bar and the help).
    pub fn hints(&self, screen: Screen) -> Vec<(String, &'static str)> {
        let k = |b: Bind| self.keys.label(b);
        // The e-stop, the help and quit first: a narrow terminal cuts the bar's end.
        let mut v: Vec<(String, &'static str)> = vec![
            (k(Bind::EStop), "E-STOP"),
            (k(Bind::Help), "help"),
            (k(Bind::Quit), "quit"),
        ];
        match screen {
            Screen::Home => v.push(("Enter".into(), "begin the session")),
            Screen::Session => {
                for (b, what) in [
                    (Bind::Start, "start"),
                    (Bind::Success, "success"),
                    (Bind::Fell, "fell"),
                    (Bind::Retry, "retry"),
                    (Bind::Abort, "abort"),
                    (Bind::Pause, "pause"),
                    (Bind::Note, "note"),
                ] {
                    v.push((k(b), what));
                }
            }
            Screen::Questionnaire => {
                v.push((format!("1-{}/←→", self.form.points.clamp(1, 9)), "answer"));
                v.push(("↑↓".into(), "item"));
                v.push(("Enter".into(), "submit"));
            }
            Screen::Replay => {
                v.push((k(Bind::Pause), "play/pause"));
                v.push(("→←".into(), "frame"));
                v.push(("][".into(), "±5 s"));
                v.push(("+-".into(), "speed"));
            }
            Screen::Ranking => {
                v.push(("A B C".into(), "rank best first"));
                v.push(("Tab".into(), "criterion"));
                v.push(("Bksp".into(), "undo"));
                v.push(("Enter".into(), "submit"));
            }
        }
        v.push((k(Bind::ResetEStop), "reset e-stop"));
        v
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use ratatui::crossterm::event::KeyModifiers;

    use super::*;
    use crate::keymap::KeyError;

    fn key(c: char) -> KeyEvent {
        KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)
    }

    fn code(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    const READY: Context<'static> = Context {
        phase: Phase::Ready,
        paused: false,
        missing: &[],
    };
    const RUNNING: Context<'static> = Context {
        phase: Phase::Running,
        paused: false,
        missing: &[],
    };

    #[test]
    fn the_estop_works_on_every_screen_and_over_every_overlay() {
        for screen in [
            Screen::Home,
            Screen::Session,
            Screen::Questionnaire,
            Screen::Ranking,
            Screen::Replay,
        ] {
            for overlay in [
                Overlay::None,
                Overlay::Help,
                Overlay::Confirm(Confirm::Abort),
                Overlay::Note("half a note".into()),
            ] {
                let mut c = ConsoleInput {
                    form: Form::new(8, 7),
                    rank: RankForm::new(3, 3),
                    overlay: overlay.clone(),
                    ..ConsoleInput::default()
                };
                let ctrl_e = KeyEvent::new(KeyCode::Char('e'), KeyModifiers::CONTROL);
                assert_eq!(
                    c.on_key(screen, ctrl_e, RUNNING),
                    Some(Action::EStop),
                    "{screen:?} {overlay:?}"
                );
                let mut c2 = ConsoleInput {
                    overlay: overlay.clone(),
                    ..ConsoleInput::default()
                };
                let space = c2.on_key(screen, key(' '), RUNNING);
                if matches!(overlay, Overlay::Note(_)) {
                    // Space is text in a note; Ctrl-E is the e-stop there.
                    assert_eq!(space, None);
                    assert_eq!(c2.overlay, Overlay::Note("half a note ".into()));
                } else {
                    assert_eq!(space, Some(Action::EStop), "{screen:?} {overlay:?}");
                }
            }
        }
    }

    #[test]
    fn the_replay_screen_plays_steps_seeks_and_quits_after_asking() {
        let mut c = ConsoleInput::default();
        let mut press = |k: KeyEvent| c.on_key(Screen::Replay, k, READY);
        let r = |x| Some(Action::Replay(x));
        assert_eq!(press(key('p')), r(ReplayKey::Toggle));
        assert_eq!(press(code(KeyCode::Right)), r(ReplayKey::Step(1)));
        assert_eq!(press(key('h')), r(ReplayKey::Step(-1)));
        assert_eq!(press(key(']')), r(ReplayKey::Seek(5)));
        assert_eq!(press(key('{')), r(ReplayKey::Seek(-30)));
        assert_eq!(press(code(KeyCode::Home)), r(ReplayKey::Start));
        assert_eq!(press(key('G')), r(ReplayKey::End));
        assert_eq!(press(key('+')), r(ReplayKey::Faster));
        assert_eq!(press(key('-')), r(ReplayKey::Slower));
        // The session's keys do nothing here.
        assert_eq!(press(key('s')), None);
        assert_eq!(press(key('y')), None);
        assert_eq!(press(key('q')), None, "asks first");
        assert_eq!(press(key('y')), Some(Action::Quit));
        // A rebound pause key plays and pauses the replay too; the seek keys stay the screen's.
        let over = BTreeMap::from([("pause".to_string(), vec!["F5".to_string()])]);
        let mut c = ConsoleInput::new(Keymap::with_overrides(&over).unwrap());
        assert_eq!(
            c.on_key(Screen::Replay, code(KeyCode::F(5)), READY),
            Some(Action::Replay(ReplayKey::Toggle))
        );
        let over = BTreeMap::from([("quit".to_string(), vec!["]".to_string()])]);
        assert!(matches!(
            Keymap::with_overrides(&over),
            Err(KeyError::Reserved { .. })
        ));
    }

    #[test]
    fn start_asks_before_starting_without_required_nodes() {
        let mut c = ConsoleInput::default();
        assert_eq!(
            c.on_key(Screen::Session, key('s'), READY),
            Some(Action::Start {
                confirm_missing: false
            })
        );
        let missing = vec!["tracker".to_string()];
        let cx = Context {
            missing: &missing,
            ..READY
        };
        assert_eq!(c.on_key(Screen::Session, key('s'), cx), None);
        assert_eq!(
            c.overlay,
            Overlay::Confirm(Confirm::StartWithout(missing.clone()))
        );
        // Anything but y cancels.
        assert_eq!(c.on_key(Screen::Session, key('n'), cx), None);
        assert_eq!(c.overlay, Overlay::None);
        c.on_key(Screen::Session, key('s'), cx);
        assert_eq!(
            c.on_key(Screen::Session, key('y'), cx),
            Some(Action::Start {
                confirm_missing: true
            })
        );
    }

    #[test]
    fn trial_marks_need_a_running_trial_and_abort_and_quit_ask_first() {
        let mut c = ConsoleInput::default();
        assert_eq!(c.on_key(Screen::Session, key('y'), READY), None);
        assert!(c
            .hint
            .as_deref()
            .unwrap()
            .contains("only while a trial runs"));
        assert_eq!(
            c.on_key(Screen::Session, key('y'), RUNNING),
            Some(Action::Success)
        );
        assert_eq!(
            c.on_key(Screen::Session, key('f'), RUNNING),
            Some(Action::Fell)
        );
        assert_eq!(
            c.on_key(Screen::Session, key('r'), RUNNING),
            Some(Action::Retry)
        );
        assert_eq!(c.on_key(Screen::Session, key('a'), RUNNING), None);
        assert_eq!(
            c.on_key(Screen::Session, key('y'), RUNNING),
            Some(Action::Abort)
        );
        assert_eq!(c.on_key(Screen::Session, key('q'), RUNNING), None);
        assert_eq!(
            c.overlay,
            Overlay::Confirm(Confirm::Quit { mid_trial: true })
        );
        assert_eq!(
            c.on_key(Screen::Session, key('y'), RUNNING),
            Some(Action::Quit)
        );
        assert_eq!(c.on_key(Screen::Session, key('R'), READY), None);
        assert_eq!(
            c.on_key(Screen::Session, key('y'), READY),
            Some(Action::ResetEStop)
        );
        let paused = Context {
            paused: true,
            ..READY
        };
        assert_eq!(
            c.on_key(Screen::Session, key('p'), READY),
            Some(Action::Pause)
        );
        assert_eq!(
            c.on_key(Screen::Session, key('p'), paused),
            Some(Action::Resume)
        );
    }

    #[test]
    fn a_note_is_typed_and_sent_on_enter() {
        let mut c = ConsoleInput::default();
        c.on_key(Screen::Session, key('n'), RUNNING);
        for ch in "cup moved! (q)".chars() {
            assert_eq!(c.on_key(Screen::Session, key(ch), RUNNING), None);
        }
        assert_eq!(
            c.on_key(Screen::Session, code(KeyCode::Enter), RUNNING),
            Some(Action::Note("cup moved! (q)".into()))
        );
        assert_eq!(c.overlay, Overlay::None);
    }

    #[test]
    fn the_questionnaire_submits_only_when_every_item_is_answered() {
        let mut c = ConsoleInput {
            form: Form::new(3, 7),
            ..ConsoleInput::default()
        };
        let q = Screen::Questionnaire;
        assert_eq!(c.on_key(q, key('5'), READY), None);
        assert_eq!(c.form.cursor, 1);
        assert_eq!(c.on_key(q, key('9'), READY), None);
        assert!(c.hint.as_deref().unwrap().contains("1 to 7"));
        assert_eq!(c.on_key(q, code(KeyCode::Enter), READY), None);
        assert_eq!(c.hint.as_deref(), Some("item 2 is not answered yet"));
        // → starts at the middle, then moves.
        c.on_key(q, code(KeyCode::Right), READY);
        c.on_key(q, code(KeyCode::Right), READY);
        assert_eq!(c.form.answers[1], Some(5));
        c.on_key(q, code(KeyCode::Down), READY);
        c.on_key(q, key('1'), READY);
        c.on_key(q, code(KeyCode::Left), READY);
        assert_eq!(c.form.answers[2], Some(1));
        assert_eq!(
            c.on_key(q, code(KeyCode::Enter), READY),
            Some(Action::Submit(vec![5, 5, 1]))
        );
    }

    #[test]
    fn rankings_refuse_ties_and_fill_the_last_rank() {
        let mut c = ConsoleInput {
            rank: RankForm::new(2, 3),
            ..ConsoleInput::default()
        };
        let r = Screen::Ranking;
        c.on_key(r, key('b'), READY);
        assert_eq!(c.on_key(r, key('b'), READY), None);
        assert!(c.hint.as_deref().unwrap().contains("no ties"));
        assert_eq!(c.on_key(r, key('d'), READY), None);
        assert!(c.hint.as_deref().unwrap().contains("A to C"));
        c.on_key(r, key('c'), READY);
        assert_eq!(c.rank.orders[0], vec![1, 2, 0]);
        assert_eq!(c.rank.criterion, 1);
        assert_eq!(c.on_key(r, code(KeyCode::Enter), READY), None);
        c.on_key(r, key('a'), READY);
        c.on_key(r, code(KeyCode::Backspace), READY);
        c.on_key(r, key('c'), READY);
        c.on_key(r, key('a'), READY);
        assert_eq!(
            c.on_key(r, code(KeyCode::Enter), READY),
            Some(Action::Rank(vec![vec![1, 2, 0], vec![2, 0, 1]]))
        );
    }

    /// A key file's bindings are what the keys do (its checks are the keymap's).
    #[test]
    fn overridden_bindings_act_in_place_of_the_defaults() {
        let o = |k: &str, v: &[&str]| {
            BTreeMap::from([(k.to_string(), v.iter().map(|s| s.to_string()).collect())])
        };
        let mut c = ConsoleInput::new(Keymap::with_overrides(&o("start", &["f5"])).unwrap());
        assert_eq!(
            c.on_key(Screen::Session, code(KeyCode::F(5)), READY),
            Some(Action::Start {
                confirm_missing: false
            })
        );
        assert_eq!(c.on_key(Screen::Session, key('s'), READY), None);
        // Ctrl with a capital letter fires.
        let k = Keymap::with_overrides(&o("estop", &["F12", "Ctrl-X"])).unwrap();
        let mut c = ConsoleInput {
            keys: k,
            overlay: Overlay::Note("typing".into()),
            ..ConsoleInput::default()
        };
        let ctrl_x = KeyEvent::new(KeyCode::Char('x'), KeyModifiers::CONTROL);
        assert_eq!(
            c.on_key(Screen::Session, ctrl_x, READY),
            Some(Action::EStop)
        );
        c.overlay = Overlay::Note("typing".into());
        // A function key is the e-stop in a note too.
        assert_eq!(
            c.on_key(Screen::Session, code(KeyCode::F(12)), READY),
            Some(Action::EStop)
        );
    }

    #[test]
    fn help_opens_and_any_key_closes_it() {
        let mut c = ConsoleInput::default();
        assert_eq!(c.on_key(Screen::Session, key('?'), READY), None);
        assert_eq!(c.overlay, Overlay::Help);
        assert_eq!(c.on_key(Screen::Session, key('s'), READY), None);
        assert_eq!(c.overlay, Overlay::None);
    }
}
