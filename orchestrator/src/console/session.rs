//! The session screen: a participant's session on its own thread, driven through the engine's
//! command API (the same as `--auto`'s); the home screen before it begins, then its live
//! picture and the questionnaire after each analysed trial.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use store::{Access, Store};
use tui::input::{Context, Form};
use tui::view::{Cell, HomeView, Phase, QuestionnaireView, SessionView};
use tui::{Action, ConsoleInput, Screen, ScreenView};

use super::frame::{run_frames, Flow, Front};
use super::views::{home_view, phase, questionnaire_view, session_view, Grid};
use super::{rig_log_path, ConsoleError, ConsoleSetup};
use study::engine::{Command, State};
use study::live::Live;
use study::protocol::Protocol;
use study::session::{self, Driver, Progress, Rig, SessionError, SessionSetup, SessionSummary};

/// The session's thread.
type SessionThread = JoinHandle<Result<SessionSummary, SessionError>>;

/// Runs a participant's session from the console until the experimenter quits.
pub fn run_session(setup: ConsoleSetup) -> Result<SessionSummary, ConsoleError> {
    let ConsoleSetup {
        db,
        participant,
        rig,
        planner,
        exe,
        keys,
    } = setup;
    // What the screens need from the store, read before the session starts.
    let store = Store::open(&db, Access::Existing)?;
    let protocol = session::frozen_protocol(&store)?;
    let p = store.participant(&participant)?.ok_or_else(|| {
        SessionError::Refused(format!(
            "no participant {participant}: enrol them with `telestudy participant add --role operator --code {participant}`"
        ))
    })?;
    let grid = Grid::load(&store, protocol.clone(), p.id)?;
    let home = home_view(&store, &protocol, &participant)?;
    drop(store);
    let total = grid.trials.len() as u32;
    let live = Arc::new(Mutex::new(Live::default()));
    let (cmd_tx, cmd_rx) = mpsc::channel();
    let (ptx, prx) = mpsc::channel();
    let rig_log = matches!(rig, Rig::Sim { .. }).then(|| rig_log_path(&db));
    let mut session = Some({
        let (db, participant, live) = (db.clone(), participant.clone(), Arc::clone(&live));
        let rig_log = rig_log.clone();
        std::thread::spawn(move || {
            session::run(SessionSetup {
                db: &db,
                participant: &participant,
                rig,
                driver: Driver::Commands(cmd_rx),
                progress: Some(ptx),
                planner,
                writer: None,
                lock: true,
                exe,
                live: Some(live),
                rig_log,
            })
        })
    });
    // SIGTERM or SIGHUP (the terminal went away) on any rig: quit as the experimenter would.
    let signalled = match rig::supervisor::stop_on_signals() {
        Ok(f) => f,
        Err(e) => return shut_down(&cmd_tx, &mut session, SessionError::from(e).into()),
    };
    let mut log: VecDeque<String> = VecDeque::new();
    if let Some(path) = &rig_log {
        log.push_back(format!("rig log: {}", path.display()));
    }
    let screen = SessionScreen {
        participant,
        protocol,
        grid,
        home,
        total,
        live,
        cmd_tx,
        progress: prx,
        session,
        signalled,
        log,
        begun: false,
        ended: None,
        shown: Live::default(),
        last_phase: Phase::Ready,
        started: None,
        outcome: None,
        quitting: false,
        complete: false,
        phase: Phase::Ready,
        screen: Screen::Home,
        sv: SessionView::default(),
        qv: QuestionnaireView::default(),
    };
    run_frames(screen, keys)
}

/// Every way out but the session's own end goes through here: the session is asked to quit (a
/// running trial is aborted and runs again) and waited for.
fn shut_down(
    cmd_tx: &Sender<Command>,
    session: &mut Option<SessionThread>,
    e: ConsoleError,
) -> Result<SessionSummary, ConsoleError> {
    let _ = cmd_tx.send(Command::Quit);
    if let Some(h) = session.take() {
        let _ = h.join();
    }
    Err(e)
}

/// The session screen's state: the session's thread and channels, what it has said, and this
/// turn's views.
struct SessionScreen {
    participant: String,
    protocol: Protocol,
    grid: Grid,
    home: HomeView,
    total: u32,
    /// The session's picture, written by its node.
    live: Arc<Mutex<Live>>,
    cmd_tx: Sender<Command>,
    progress: Receiver<Progress>,
    session: Option<SessionThread>,
    signalled: Arc<AtomicBool>,
    log: VecDeque<String>,
    /// Past the home screen.
    begun: bool,
    /// How the last trial ended, for its questionnaire.
    ended: Option<String>,
    /// The session's picture as last copied.
    shown: Live,
    last_phase: Phase,
    /// The running trial's ord, until it is committed.
    started: Option<u32>,
    /// A completed session's end, kept on screen until the experimenter leaves.
    outcome: Option<Result<SessionSummary, SessionError>>,
    quitting: bool,
    complete: bool,
    // This turn's, from `tick`.
    phase: Phase,
    screen: Screen,
    sv: SessionView,
    qv: QuestionnaireView,
}

impl Front for SessionScreen {
    /// The session view, and whether the session has begun (the home screen's own view only
    /// changes with the session's e-stop, which the session view shows too).
    type Frame = (SessionView, bool);
    type Left = Result<SessionSummary, SessionError>;
    type Output = SessionSummary;

    const INPUT_AT_ONCE: bool = false;

    fn tick(
        &mut self,
        console: &mut ConsoleInput,
        _now: Instant,
    ) -> Result<Flow<Self::Left>, ConsoleError> {
        for ev in self.progress.try_iter() {
            self.complete |= ev == Progress::Done;
            apply_progress(
                &ev,
                &mut self.grid,
                &mut self.log,
                &mut self.ended,
                &mut self.started,
                console,
            );
        }
        if self.signalled.load(Ordering::SeqCst) && !self.quitting {
            self.quitting = true;
            let _ = self.cmd_tx.send(Command::Quit);
        }
        if let Some(h) = self.session.take_if(|h| h.is_finished()) {
            let r = h.join().map_err(|_| ConsoleError::Panicked)?;
            // The session ended with an error, because we quit, or was stopped from outside
            // (a signal, the terminal hung up): leave. Only a completed one stays on screen.
            if self.quitting || r.as_ref().map_or(true, |s| s.remaining > 0) {
                return Ok(Flow::Leave(r));
            }
            self.complete = true;
            self.outcome = Some(r);
            self.log
                .push_back("session over: every trial is committed; q leaves".into());
        }
        {
            let l = self.live.lock().unwrap_or_else(|e| e.into_inner());
            if l.version != self.shown.version {
                self.shown = l.clone();
            }
        }
        // The session's last picture may not have been taken: its end is known anyway.
        if self.complete {
            self.shown.state = Some(State::Done);
        }
        let ph = phase(self.shown.state.as_ref());
        if ph != self.last_phase {
            if ph == Phase::Questionnaire {
                console.form = Form::new(
                    self.protocol.questionnaire.items.len(),
                    self.protocol.questionnaire.points,
                );
            }
            // A trial that stopped running without reaching its questionnaire or a commit
            // was aborted.
            if self.last_phase == Phase::Running && ph == Phase::Ready {
                if let Some(ord) = self.started.take() {
                    if self.grid.cells.get(&ord) != Some(&Cell::Done) {
                        self.grid.cells.insert(ord, Cell::Aborted);
                    }
                }
            }
            self.last_phase = ph;
        }
        while self.log.len() > 50 {
            self.log.pop_front();
        }
        self.sv = session_view(
            &self.participant,
            &self.grid,
            &self.shown,
            &self.log,
            self.total,
        );
        self.screen = if !self.begun {
            Screen::Home
        } else if ph == Phase::Questionnaire {
            Screen::Questionnaire
        } else {
            Screen::Session
        };
        self.qv = questionnaire_view(
            &self.protocol,
            self.shown.current.as_ref(),
            self.ended.as_deref(),
        );
        self.home.estop = self.sv.estop;
        self.phase = ph;
        Ok(Flow::Go)
    }

    fn frame(&self, _now: Instant) -> Option<Self::Frame> {
        Some((self.sv.clone(), self.begun))
    }

    fn render<'a>(&'a self, frame: &'a Self::Frame) -> ScreenView<'a> {
        let sv = &frame.0;
        match self.screen {
            Screen::Home => ScreenView::Home(&self.home),
            Screen::Questionnaire => ScreenView::Questionnaire(sv, &self.qv),
            _ => ScreenView::Session(sv),
        }
    }

    fn keys(&self) -> (Screen, Context<'_>) {
        let cx = Context {
            phase: self.phase,
            paused: self.shown.paused,
            missing: &self.sv.missing,
        };
        (self.screen, cx)
    }

    fn act(
        &mut self,
        action: Action,
        _console: &mut ConsoleInput,
    ) -> Result<Flow<Self::Left>, ConsoleError> {
        match action {
            Action::Begin => self.begun = true,
            // The session is over already: nothing to stop, leave with its summary.
            Action::Quit if self.outcome.is_some() => {
                if let Some(o) = self.outcome.take() {
                    return Ok(Flow::Leave(o));
                }
            }
            a => {
                if a == Action::Quit {
                    self.quitting = true;
                }
                if let Some(c) = command_of(a) {
                    // The session ended: nothing to send to.
                    let _ = self.cmd_tx.send(c);
                }
            }
        }
        Ok(Flow::Go)
    }

    /// The session's end as it is; the terminal's failure (or a hang-up) stops the session
    /// cleanly, as quitting does.
    fn finish(
        mut self,
        left: Result<Self::Left, ConsoleError>,
    ) -> Result<SessionSummary, ConsoleError> {
        match left {
            Ok(r) => r.map_err(ConsoleError::from),
            Err(e) => shut_down(&self.cmd_tx, &mut self.session, e),
        }
    }
}

fn apply_progress(
    p: &Progress,
    grid: &mut Grid,
    log: &mut VecDeque<String>,
    ended: &mut Option<String>,
    started: &mut Option<u32>,
    console: &mut ConsoleInput,
) {
    match p {
        Progress::Started { ord, .. } => {
            *started = Some(*ord);
            log.push_back(format!("trial {}: started", ord + 1));
        }
        Progress::Ended {
            ord,
            outcome,
            experience,
        } => {
            let s = format!(
                "{} after {:.1} s, {} attempts",
                outcome.name(),
                experience.duration_s,
                experience.attempts
            );
            log.push_back(format!("trial {}: {s}", ord + 1));
            *ended = Some(s);
        }
        Progress::Committed { ord } => {
            grid.cells.insert(*ord, Cell::Done);
            *started = None;
            log.push_back(format!("trial {}: committed", ord + 1));
        }
        Progress::Refused(why) => {
            console.hint = Some(why.clone());
            log.push_back(format!("refused: {why}"));
        }
        Progress::Rig { missing } if missing.is_empty() => {
            log.push_back("rig: every required node is present".into())
        }
        Progress::Rig { missing } => {
            log.push_back(format!("rig: waiting for {}", missing.join(", ")))
        }
        Progress::Done => log.push_back("session complete".into()),
    }
}

fn command_of(a: Action) -> Option<Command> {
    Some(match a {
        Action::Begin | Action::Rank(_) | Action::Replay(_) => return None,
        Action::Start { confirm_missing } => Command::StartTrial { confirm_missing },
        Action::Success => Command::MarkSuccess,
        Action::Fell => Command::MarkFell,
        Action::Retry => Command::RetryAttempt,
        Action::Abort => Command::AbortTrial {
            reason: "aborted by the experimenter".into(),
        },
        Action::Pause => Command::Pause,
        Action::Resume => Command::Resume,
        Action::Note(n) => Command::Note(n),
        Action::EStop => Command::EStop,
        Action::ResetEStop => Command::ResetEStop,
        Action::Submit(a) => Command::Submit(a),
        Action::Quit => Command::Quit,
    })
}
