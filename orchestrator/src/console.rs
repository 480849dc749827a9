//! The experimenter's full-screen console: the event loop between the terminal (`tui`, which
//! draws and reads keys) and a session (the engine, driven through the same command API as
//! `--auto`). The session runs on its own thread; the console reads its picture ([`Live`],
//! refreshed at 10 Hz) and its progress events, redraws only when what it shows changed (at
//! most 30 times a second), and turns the experimenter's actions into engine commands.
//! Everything recorded is recorded by the engine: the console holds nothing that a crash of
//! it, or of its terminal, could lose.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, EstopT, GraspPlanT, HandPoseT, WorldStateT};
use planner::{Controller, Planner, Task};
use rig::monitor::Snapshot;
use rig::wire::{ArmMode, Code, ObjectState};
use store::{Access, Store};
use tui::input::{Action, ConsoleInput, Context, Form, RankForm, ReplayKey, Screen};
use tui::keymap::Keymap;
use tui::term::{Input, Term};
use tui::view::{
    ArmView, BlockRow, Cell, ChannelRow, Current, HandView, HomeView, ItemView, NodeRow,
    ParticipantLine, Phase, PlanView, QuestionnaireView, RankingView, ReplayView, SessionView,
    SideView, TaskCells, WorldView,
};
use tui::{ScreenView, Ui};

use crate::bystander::{self, BystanderDriver, Shown};
use crate::engine::{Command, PlanItem, State};
use crate::protocol::{Polarity, Protocol};
use crate::replay::{Control, Replay, ReplayConfig, ReplayReport};
use crate::session::{self, Driver, Progress, Rig, SessionError, SessionSetup, SessionSummary};
use rig::clock::Clock as _;

/// The session as the console sees it (written by the session node, read by the console).
#[derive(Debug, Clone, Default)]
pub struct Live {
    /// Bumped on every refresh.
    pub version: u64,
    /// The session's clock, µs.
    pub now: i64,
    pub state: Option<State>,
    pub paused: bool,
    pub estop: bool,
    pub committed: u32,
    pub current: Option<PlanItem>,
    /// The running trial's start and attempts.
    pub trial: Option<(i64, u32)>,
    pub missing: Vec<String>,
    pub bus: Option<Snapshot>,
    pub hand: Option<HandPoseT>,
    pub plan: Option<GraspPlanT>,
    pub arm: Option<ArmStatusT>,
    pub world: Option<WorldStateT>,
}

impl Live {
    /// Keeps the latest of the streams the console shows.
    pub fn observe(&mut self, channel: &str, data: &[u8]) {
        match channel {
            channels::HAND_POSE => self.hand = HandPoseT::decode(data).ok().or(self.hand.take()),
            channels::GRASP_PLAN => self.plan = GraspPlanT::decode(data).ok().or(self.plan.take()),
            channels::MICO_STATUS => self.arm = ArmStatusT::decode(data).ok().or(self.arm.take()),
            channels::WORLD_STATE => {
                self.world = WorldStateT::decode(data).ok().or(self.world.take())
            }
            _ => {}
        }
    }
}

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

/// The planned trials and how they stand, for the progress grid.
struct Grid {
    protocol: Protocol,
    /// (ord, block, task, trial, training) in schedule order.
    trials: Vec<PlanItem>,
    cells: BTreeMap<u32, Cell>,
}

impl Grid {
    fn load(store: &Store, protocol: Protocol, participant_id: i64) -> Result<Grid, ConsoleError> {
        let rows = store.schedule(participant_id)?;
        let cells = rows
            .iter()
            .map(|t| {
                let c = match (t.committed, t.runs) {
                    (true, _) => Cell::Done,
                    (false, 0) => Cell::ToDo,
                    (false, _) => Cell::Aborted,
                };
                (t.ord, c)
            })
            .collect();
        Ok(Grid {
            protocol,
            trials: rows.iter().map(PlanItem::from).collect(),
            cells,
        })
    }

    fn rows(&self, current: Option<u32>) -> Vec<BlockRow> {
        let d = &self.protocol.design;
        (0..d.blocks.len() as u32)
            .map(|b| BlockRow {
                label: format!("{} {}", b + 1, d.blocks[b as usize].name()),
                tasks: d
                    .tasks
                    .iter()
                    .map(|task| {
                        let of = |training: bool| -> Vec<Cell> {
                            self.trials
                                .iter()
                                .filter(|t| {
                                    t.block == b && t.task == *task && t.training == training
                                })
                                .map(|t| {
                                    if Some(t.ord) == current {
                                        Cell::Current
                                    } else {
                                        self.cells.get(&t.ord).copied().unwrap_or(Cell::ToDo)
                                    }
                                })
                                .collect()
                        };
                        TaskCells {
                            task: task.name().to_string(),
                            training: of(true),
                            trials: of(false),
                        }
                    })
                    .collect(),
            })
            .collect()
    }
}

/// The names of the task combinations (bitmask index): "none", "U", "UT", …
fn combination_names(n: usize) -> Vec<String> {
    (0..n)
        .map(|k| {
            let s: String = Task::ALL
                .iter()
                .filter(|t| k & (1 << t.index()) != 0)
                .map(|t| t.name()[..1].to_uppercase())
                .collect();
            if s.is_empty() {
                "none".into()
            } else {
                s
            }
        })
        .collect()
}

/// The required nodes not heard from: all of them until the session's first picture.
fn missing(live: &Live, required: &[String]) -> Vec<String> {
    if live.state.is_none() {
        required.to_vec()
    } else {
        live.missing.clone()
    }
}

/// The first three values (decoded messages have exactly three).
fn triple(v: &[f64]) -> [f64; 3] {
    std::array::from_fn(|i| v.get(i).copied().unwrap_or(f64::NAN))
}

fn phase(s: Option<&State>) -> Phase {
    match s {
        None | Some(State::Ready) => Phase::Ready,
        Some(State::Running) => Phase::Running,
        Some(State::Questionnaire) => Phase::Questionnaire,
        Some(State::Done) => Phase::Done,
    }
}

fn hand_view(h: &HandPoseT, rate_hz: f64) -> HandView {
    HandView {
        tracking: h.tracking,
        confidence: f64::from(h.confidence),
        position: triple(&h.position),
        fingers: std::array::from_fn(|i| h.fingers.get(i).map_or(0.0, |f| f64::from(*f))),
        rate_hz,
    }
}

fn plan_view(g: &GraspPlanT) -> PlanView {
    PlanView {
        controller: Controller::from_code(g.controller).map_or_else(
            |_| format!("code {}", g.controller),
            |c| c.name().to_string(),
        ),
        p_task: Task::ALL
            .iter()
            .zip(&g.p_task)
            .map(|(t, v)| (t.name().to_string(), *v))
            .collect(),
        combinations: combination_names(g.p_human.len()),
        p_human: g.p_human.clone(),
        p_robot: g.p_robot.clone(),
        weights: g.weights.clone(),
        gamma: g.gamma,
        solve_ms: f64::from(g.solve_us) * 1e-3,
        status: g.status_text.clone(),
    }
}

fn arm_view(a: &ArmStatusT) -> ArmView {
    ArmView {
        state: ArmMode::from_code(a.state)
            .map_or_else(|_| format!("code {}", a.state), |m| m.name().to_string()),
        estop_latched: a.estop_latched,
        position: triple(&a.position),
        fault: a.fault.clone(),
    }
}

fn world_view(w: &WorldStateT) -> WorldView {
    WorldView {
        object: ObjectState::from_code(w.object_state).map_or_else(
            |_| format!("code {}", w.object_state),
            |o| format!("{o:?}").to_lowercase(),
        ),
        attempts: w.attempts,
    }
}

/// The session screen's view model from the session's picture.
fn session_view(
    participant: &str,
    grid: &Grid,
    live: &Live,
    log: &VecDeque<String>,
    total: u32,
) -> SessionView {
    let p = &grid.protocol;
    let ph = phase(live.state.as_ref());
    let current = live.current.as_ref().filter(|_| ph != Phase::Done);
    let missing = missing(live, &p.rig.required_nodes);
    let rate = |ch: &str| {
        live.bus
            .as_ref()
            .and_then(|b| b.channels.iter().find(|c| c.channel == ch))
            .map_or(0.0, |c| c.rate_hz)
    };
    let required = &p.rig.required_nodes;
    let mut nodes: Vec<NodeRow> = required
        .iter()
        .map(|n| NodeRow {
            name: n.clone(),
            required: true,
            present: !missing.contains(n),
            detail: String::new(),
        })
        .collect();
    if let Some(b) = &live.bus {
        for n in &b.nodes {
            let detail = n.state.map_or("?", |s| s.name()).to_string();
            match nodes.iter_mut().find(|r| r.name == n.node) {
                Some(r) => r.detail = detail,
                None if n.node != rig::role::Role::Orchestrator.name() => nodes.push(NodeRow {
                    name: n.node.clone(),
                    required: false,
                    present: n.beat_age_s < p.rig.heartbeat_timeout_s,
                    detail,
                }),
                None => {}
            }
        }
    }
    SessionView {
        participant: participant.to_string(),
        phase: ph,
        paused: live.paused,
        estop: live.estop,
        committed: grid.cells.values().filter(|c| **c == Cell::Done).count() as u32,
        total,
        grid: grid.rows(current.map(|c| c.ord)),
        current: current.map(|c| Current {
            block: c.block,
            controller: c.controller.name().to_string(),
            task: c.task.name().to_string(),
            trial: c.trial,
            trials: if c.training {
                p.design.training_per_task
            } else {
                p.design.trials_per_task
            },
            training: c.training,
            elapsed_s: live
                .trial
                .map_or(0.0, |(start, _)| (live.now - start).max(0) as f64 * 1e-6),
            timeout_s: p.trial.timeout_s,
            attempts: live.trial.map_or(0, |(_, a)| a),
            max_attempts: p.trial.max_attempts,
        }),
        hand: live
            .hand
            .as_ref()
            .map(|h| hand_view(h, rate(channels::HAND_POSE))),
        plan: live.plan.as_ref().map(plan_view),
        arm: live.arm.as_ref().map(arm_view),
        world: live.world.as_ref().map(world_view),
        channels: live.bus.as_ref().map_or_else(Vec::new, |b| {
            b.channels
                .iter()
                .map(|c| ChannelRow {
                    channel: c.channel.clone(),
                    hz: c.rate_hz,
                    kib_s: c.bytes_per_s / 1024.0,
                    gaps: c.seq_gaps.max(0) as u64,
                    decode_errors: c.decode_errors,
                })
                .collect()
        }),
        nodes,
        missing,
        log: log.iter().cloned().collect(),
    }
}

fn questionnaire_view(
    protocol: &Protocol,
    item: Option<&PlanItem>,
    ended: Option<&str>,
) -> QuestionnaireView {
    QuestionnaireView {
        trial: item.map_or_else(String::new, |i| {
            format!(
                "block {} {} · {} · trial {}",
                i.block + 1,
                i.controller.name(),
                i.task.name(),
                i.trial
            )
        }),
        outcome: ended.unwrap_or("").to_string(),
        items: protocol
            .questionnaire
            .items
            .iter()
            .map(|i| ItemView {
                text: i.text.clone(),
                negative: i.polarity == Polarity::Negative,
            })
            .collect(),
        labels: protocol.questionnaire.labels.clone(),
        points: protocol.questionnaire.points,
    }
}

fn home_view(
    store: &Store,
    protocol: &Protocol,
    participant: &str,
) -> Result<HomeView, ConsoleError> {
    let d = &protocol.design;
    let mut participants = Vec::new();
    let mut next = Vec::new();
    for p in store.participants()? {
        let schedule = store.schedule(p.id)?;
        let aborted = schedule
            .iter()
            .filter(|t| !t.committed && t.runs > 0)
            .count() as u32;
        if p.code == participant {
            let left: Vec<&store::TrialRow> = schedule.iter().filter(|t| !t.committed).collect();
            next.push(match left.first() {
                Some(t) => format!(
                    "{}: {} trials to go, from block {} {}, {} {} {}. Enter begins.",
                    p.code,
                    left.len(),
                    t.block + 1,
                    t.controller.name(),
                    t.task.name(),
                    if t.training { "training" } else { "trial" },
                    t.trial
                ),
                None => format!(
                    "{}: every trial is committed. Enter shows the session.",
                    p.code
                ),
            });
        }
        participants.push(ParticipantLine {
            code: p.code,
            role: p.role.name().to_string(),
            planned: p.planned,
            committed: p.committed,
            aborted,
        });
    }
    Ok(HomeView {
        study: protocol.study.name.clone(),
        protocol: vec![
            format!(
                "blocks {}; tasks {}",
                d.blocks
                    .iter()
                    .map(|c| c.name())
                    .collect::<Vec<_>>()
                    .join(", "),
                d.tasks
                    .iter()
                    .map(|t| t.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            format!(
                "{} trials per task and block after {} training; {} questionnaire items, {} points",
                d.trials_per_task,
                d.training_per_task,
                protocol.questionnaire.items.len(),
                protocol.questionnaire.points
            ),
            format!(
                "a trial ends on success{}, after {} failed attempts or {:.0} s",
                if protocol.trial.end_on_fall {
                    ", a fall"
                } else {
                    ""
                },
                protocol.trial.max_attempts,
                protocol.trial.timeout_s
            ),
        ],
        participants,
        next,
        estop: false,
    })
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

/// At most this often a frame (30 Hz).
const FRAME: Duration = Duration::from_millis(33);

/// The next input within a frame, if any; an error once the terminal is gone.
fn next(input: &Receiver<std::io::Result<Input>>) -> std::io::Result<Option<Input>> {
    next_within(input, FRAME)
}

fn next_within(
    input: &Receiver<std::io::Result<Input>>,
    wait: Duration,
) -> std::io::Result<Option<Input>> {
    match input.recv_timeout(wait) {
        Ok(r) => r.map(Some),
        Err(mpsc::RecvTimeoutError::Timeout) => Ok(None),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err(std::io::Error::new(
            std::io::ErrorKind::BrokenPipe,
            "the terminal's input ended",
        )),
    }
}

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
    let mut grid = Grid::load(&store, protocol.clone(), p.id)?;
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
    // Every way out but the session's own end goes through here: the session is asked to
    // quit (a running trial is aborted and runs again) and waited for.
    let shut_down = |session: &mut Option<std::thread::JoinHandle<_>>, e: ConsoleError| {
        let _ = cmd_tx.send(Command::Quit);
        if let Some(h) = session.take() {
            let _ = h.join();
        }
        Err(e)
    };
    // SIGTERM or SIGHUP (the terminal went away) on any rig: quit as the experimenter would.
    let signalled = match rig::supervisor::stop_on_signals() {
        Ok(f) => f,
        Err(e) => return shut_down(&mut session, SessionError::from(e).into()),
    };
    let mut term = match Term::open() {
        Ok(t) => t,
        Err(e) => return shut_down(&mut session, ConsoleError::Terminal(e)),
    };
    let input = tui::term::input();
    let mut console = ConsoleInput::new(keys);
    let mut log: VecDeque<String> = VecDeque::new();
    if let Some(path) = &rig_log {
        log.push_back(format!("rig log: {}", path.display()));
    }
    let mut begun = false;
    let mut ended: Option<String> = None;
    let mut shown = Live::default();
    let mut last_phase = Phase::Ready;
    let mut started: Option<u32> = None;
    let mut drawn: Option<(SessionView, ConsoleInput, bool)> = None;
    let mut last_draw: Option<Instant> = None;
    let mut outcome: Option<Result<SessionSummary, SessionError>> = None;
    let mut quitting = false;
    let mut complete = false;
    let result = loop {
        for ev in prx.try_iter() {
            complete |= ev == Progress::Done;
            apply_progress(
                &ev,
                &mut grid,
                &mut log,
                &mut ended,
                &mut started,
                &mut console,
            );
        }
        if signalled.load(std::sync::atomic::Ordering::SeqCst) && !quitting {
            quitting = true;
            let _ = cmd_tx.send(Command::Quit);
        }
        if let Some(h) = session.take_if(|h| h.is_finished()) {
            let r = h.join().map_err(|_| ConsoleError::Panicked)?;
            // The session ended with an error, because we quit, or was stopped from outside
            // (a signal, the terminal hung up): leave. Only a completed one stays on screen.
            if quitting || r.as_ref().map_or(true, |s| s.remaining > 0) {
                break r.map_err(ConsoleError::from);
            }
            complete = true;
            outcome = Some(r);
            log.push_back("session over: every trial is committed; q leaves".into());
        }
        {
            let l = live.lock().unwrap_or_else(|e| e.into_inner());
            if l.version != shown.version {
                shown = l.clone();
            }
        }
        // The session's last picture may not have been taken: its end is known anyway.
        if complete {
            shown.state = Some(State::Done);
        }
        let ph = phase(shown.state.as_ref());
        if ph != last_phase {
            if ph == Phase::Questionnaire {
                console.form = Form::new(
                    protocol.questionnaire.items.len(),
                    protocol.questionnaire.points,
                );
            }
            // A trial that stopped running without reaching its questionnaire or a commit
            // was aborted.
            if last_phase == Phase::Running && ph == Phase::Ready {
                if let Some(ord) = started.take() {
                    if grid.cells.get(&ord) != Some(&Cell::Done) {
                        grid.cells.insert(ord, Cell::Aborted);
                    }
                }
            }
            last_phase = ph;
        }
        while log.len() > 50 {
            log.pop_front();
        }
        let sv = session_view(&participant, &grid, &shown, &log, total);
        let screen = if !begun {
            Screen::Home
        } else if ph == Phase::Questionnaire {
            Screen::Questionnaire
        } else {
            Screen::Session
        };
        let qv = questionnaire_view(&protocol, shown.current.as_ref(), ended.as_deref());
        let state = (sv.clone(), console.clone(), begun);
        // At most one frame per FRAME: a change within it is drawn on the next turn.
        let due = last_draw.is_none_or(|t| t.elapsed() >= FRAME);
        if drawn.as_ref() != Some(&state) && due {
            let mut home = home.clone();
            home.estop = sv.estop;
            let view = match screen {
                Screen::Home => ScreenView::Home(&home),
                Screen::Questionnaire => ScreenView::Questionnaire(&sv, &qv),
                _ => ScreenView::Session(&sv),
            };
            if let Err(e) = term.draw(&Ui {
                view,
                console: &console,
            }) {
                drop(term);
                return shut_down(&mut session, ConsoleError::Terminal(e));
            }
            drawn = Some(state);
            last_draw = Some(Instant::now());
        }
        match next(&input) {
            Ok(Some(Input::Key(k))) => {
                let cx = Context {
                    phase: ph,
                    paused: shown.paused,
                    missing: &sv.missing,
                };
                match console.on_key(screen, k, cx) {
                    Some(Action::Begin) => begun = true,
                    // The session is over already: nothing to stop, leave with its summary.
                    Some(Action::Quit) if outcome.is_some() => {
                        if let Some(o) = outcome.take() {
                            break o.map_err(ConsoleError::from);
                        }
                    }
                    Some(a) => {
                        if a == Action::Quit {
                            quitting = true;
                        }
                        if let Some(c) = command_of(a) {
                            // The session ended: nothing to send to.
                            let _ = cmd_tx.send(c);
                        }
                    }
                    None => {}
                }
            }
            Ok(Some(Input::Redraw)) => drawn = None,
            Ok(None) => {}
            // The terminal is gone (hang-up): stop the session cleanly, as quitting does.
            Err(e) => {
                drop(term);
                return shut_down(&mut session, ConsoleError::Terminal(e));
            }
        }
    };
    drop(term);
    result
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

/// The ranking screen's view of one set.
fn ranking_view(evaluator: &str, n: u32, shown: &Shown, criteria: &[String]) -> RankingView {
    // A side view in the x-z plane: the features' palm position is relative to the cup's base
    // centre; the tilt is the rotation about y (the axis the viewer looks along); closure is
    // the mean finger feature.
    let side = |f: &[f64]| -> Option<SideView> {
        if f.len() < 7 {
            return None;
        }
        let fingers = &f[6..];
        Some(SideView {
            x: f[0],
            z: f[2],
            pitch: f[4],
            closure: fingers.iter().sum::<f64>() / fingers.len() as f64,
        })
    };
    RankingView {
        evaluator: evaluator.to_string(),
        progress: format!("set {n} of this session"),
        task: shown.task.name().to_string(),
        hand: shown
            .labelled
            .iter()
            .find_map(|(_, m)| m.grasp.as_ref().and_then(|g| side(&g.human_features))),
        grasps: shown
            .labelled
            .iter()
            .map(|(l, m)| (*l, m.grasp.as_ref().and_then(|g| side(&g.robot_features))))
            .collect(),
        cup: (0.04, 0.10),
        criteria: criteria.to_vec(),
    }
}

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
    let mut term = Term::open().map_err(ConsoleError::Terminal)?;
    let input = tui::term::input();
    let mut console = ConsoleInput::new(keys);
    let mut current: Option<(Shown, Vec<String>)> = None;
    let mut n = 0;
    let mut dirty = true;
    loop {
        if current.is_none() {
            if let Ok(s) = set_rx.try_recv() {
                console.rank = RankForm::new(s.1.len(), s.0.labelled.len());
                n += 1;
                current = Some(s);
                dirty = true;
            } else if worker.is_finished() {
                break;
            }
        }
        let view = match &current {
            Some((s, c)) => ranking_view(evaluator, n, s, c),
            None => RankingView {
                evaluator: evaluator.to_string(),
                progress: "waiting for the next set".into(),
                ..RankingView::default()
            },
        };
        if dirty {
            term.draw(&Ui {
                view: ScreenView::Ranking(&view),
                console: &console,
            })
            .map_err(ConsoleError::Terminal)?;
            dirty = false;
        }
        match next(&input).map_err(ConsoleError::Terminal)? {
            Some(Input::Key(k)) => {
                dirty = true;
                let cx = Context {
                    phase: Phase::Ready,
                    paused: false,
                    missing: &[],
                };
                match console.on_key(Screen::Ranking, k, cx) {
                    Some(Action::Rank(orders)) => {
                        if let Some((s, _)) = current.take() {
                            let labels: Vec<Vec<char>> = orders
                                .iter()
                                .map(|o| o.iter().map(|i| s.labelled[*i].0).collect())
                                .collect();
                            let _ = rank_tx.send(labels);
                        }
                    }
                    Some(Action::Quit) => break,
                    Some(Action::EStop) => {
                        console.hint =
                            Some("a ranking session drives no arm: nothing to stop".into())
                    }
                    _ => {}
                }
            }
            Some(Input::Redraw) => dirty = true,
            None => {}
        }
    }
    drop(term);
    // Closing the channel ends the worker after the last committed set.
    drop(rank_tx);
    worker
        .join()
        .map_err(|_| ConsoleError::Panicked)?
        .map_err(ConsoleError::from)
}

/// `telestudy demo --tui`: the session screen of the operator the demo's first job simulates,
/// live (in the demo's virtual time), while `demo` runs on its own thread. Keys: help, and quit
/// (which stops watching; the demo goes on to its end).
pub fn watch_demo<T: Send>(
    db: &Path,
    watch: crate::demo::Watch,
    keys: Keymap,
    demo: impl FnOnce() -> T + Send,
) -> Result<T, ConsoleError> {
    std::thread::scope(|scope| {
        let worker = scope.spawn(demo);
        let mut term = Term::open().map_err(ConsoleError::Terminal)?;
        let input = tui::term::input();
        let mut console = ConsoleInput::new(keys);
        let mut grid: Option<(String, Grid, Instant)> = None;
        let mut drawn: Option<(SessionView, ConsoleInput)> = None;
        let log = VecDeque::from(["the demo: simulated operators in virtual time".to_string()]);
        while !worker.is_finished() {
            let who = watch.who.lock().unwrap_or_else(|e| e.into_inner()).clone();
            let live = watch.live.lock().unwrap_or_else(|e| e.into_inner()).clone();
            // The watched operator's schedule, re-read each second (the store is shared, WAL).
            if let Some(code) = &who {
                let stale = grid
                    .as_ref()
                    .is_none_or(|(c, _, at)| c != code || at.elapsed() > Duration::from_secs(1));
                if stale {
                    if let Ok(store) = Store::open(db, Access::Existing) {
                        let found = session::frozen_protocol(&store)
                            .ok()
                            .zip(store.participant(code).ok().flatten());
                        if let Some((protocol, p)) = found {
                            if let Ok(g) = Grid::load(&store, protocol, p.id) {
                                grid = Some((code.clone(), g, Instant::now()));
                            }
                        }
                    }
                }
            }
            if let Some((code, g, _)) = grid.as_mut() {
                // Re-read while a trial ran, its run is not committed yet: it is not aborted.
                if let Some(c) = &live.current {
                    for (ord, cell) in g.cells.iter_mut() {
                        if *cell == Cell::Aborted && *ord >= c.ord {
                            *cell = Cell::ToDo;
                        }
                    }
                }
                let total = g.trials.len() as u32;
                let sv = session_view(code, g, &live, &log, total);
                let state = (sv.clone(), console.clone());
                if drawn.as_ref() != Some(&state) {
                    term.draw(&Ui {
                        view: ScreenView::Session(&sv),
                        console: &console,
                    })
                    .map_err(ConsoleError::Terminal)?;
                    drawn = Some(state);
                }
            }
            match next(&input).map_err(ConsoleError::Terminal)? {
                Some(Input::Key(k)) => {
                    let cx = Context {
                        phase: phase(live.state.as_ref()),
                        paused: false,
                        missing: &[],
                    };
                    match console.on_key(Screen::Session, k, cx) {
                        Some(Action::Quit) => break,
                        Some(_) => {
                            console.hint =
                                Some("the demo runs by itself: only ? and q act here".into())
                        }
                        None => {}
                    }
                }
                Some(Input::Redraw) => drawn = None,
                None => {}
            }
        }
        drop(term);
        worker.join().map_err(|_| ConsoleError::Panicked)
    })
}

/// The replay view of `r` at `now`: its position, and the streams as they were there.
fn replay_view(r: &Replay, now: Instant, estop: bool, target: &str) -> ReplayView {
    let p = &r.player;
    let title = r.trial.as_ref().map_or_else(
        || format!("run {}", r.run),
        |t| {
            format!(
                "trial {} · {} · block {} {} · {} {}{} · {}{}, {} attempt{}",
                t.trial_id,
                t.participant,
                t.block,
                t.controller.name(),
                t.task.name(),
                if t.training { "training " } else { "" },
                t.trial,
                t.outcome,
                t.completion_s
                    .map_or(String::new(), |s| format!(" in {s:.1} s")),
                t.attempts,
                if t.attempts == 1 { "" } else { "s" }
            )
        },
    );
    let shown = &r.messages()[..p.pos()];
    // The latest of each stream before the position, read back from it.
    let mut live = Live::default();
    let mut wanted = [
        channels::HAND_POSE,
        channels::GRASP_PLAN,
        channels::MICO_STATUS,
        channels::WORLD_STATE,
    ]
    .to_vec();
    for m in shown.iter().rev() {
        if let Some(i) = wanted.iter().position(|c| *c == m.channel) {
            live.observe(&m.channel, &m.payload);
            wanted.swap_remove(i);
            if wanted.is_empty() {
                break;
            }
        }
    }
    let at = p.clock(now).clamp(0, p.duration());
    let second_ago = shown.last().map_or(0, |l| l.recv_utime) - 1_000_000;
    let hands_last_second = shown
        .iter()
        .rev()
        .take_while(|m| m.recv_utime > second_ago)
        .filter(|m| m.channel == channels::HAND_POSE)
        .count();
    ReplayView {
        title,
        state: p.state().name().into(),
        playing: p.state() == crate::replay::PlayState::Playing,
        speed: p.pace().label(),
        position_s: at as f64 * 1e-6,
        duration_s: p.duration() as f64 * 1e-6,
        frame: p.frame(),
        published: r.published,
        target: target.to_string(),
        estop,
        recent: shown
            .iter()
            .skip(shown.len().saturating_sub(30))
            .map(|m| {
                format!(
                    "{:>9.3} s  {:<14} {:>5} B",
                    r.at_s(m),
                    m.channel,
                    m.payload.len()
                )
            })
            .collect(),
        hand: live
            .hand
            .as_ref()
            .map(|h| hand_view(h, hands_last_second as f64)),
        plan: live.plan.as_ref().map(plan_view),
        arm: live.arm.as_ref().map(arm_view),
        world: live.world.as_ref().map(world_view),
    }
}

fn replay_control(k: ReplayKey, p: &crate::replay::Player) -> Control {
    match k {
        ReplayKey::Toggle => Control::Toggle,
        ReplayKey::Step(n) => Control::Step(n),
        ReplayKey::Seek(s) => Control::Seek(f64::from(s)),
        ReplayKey::Start => Control::SeekTo(0.0),
        ReplayKey::End => Control::SeekTo(p.duration() as f64 * 1e-6),
        ReplayKey::Faster => Control::Faster,
        ReplayKey::Slower => Control::Slower,
    }
}

/// `telestudy replay --tui`: the replay view, until the experimenter quits (or a signal). Its
/// e-stop pauses the replay and publishes ESTOP on the replay's bus, where a live arm driver
/// would latch (replayed commands must never move a real arm unstopped).
pub fn run_replay(
    store: &Store,
    c: &ReplayConfig,
    keys: Keymap,
) -> Result<ReplayReport, ConsoleError> {
    let stop = rig::supervisor::stop_on_signals().map_err(SessionError::from)?;
    let mut r = Replay::open(store, c)?;
    if !c.paused {
        r.player.play(Instant::now());
    }
    let target = format!(
        "{} → {}",
        c.channels
            .as_ref()
            .map_or("every channel".to_string(), |re| format!("channels /{re}/")),
        c.url
            .as_ref()
            .map(|u| u.as_str().to_string())
            .or_else(|| std::env::var("LCM_DEFAULT_URL").ok())
            .unwrap_or_else(|| "liblcm's default URL".into())
    );
    let mut term = Term::open().map_err(ConsoleError::Terminal)?;
    let input = tui::term::input();
    let mut console = ConsoleInput::new(keys);
    let (mut estop, mut estop_seq) = (false, 0);
    let mut drawn: Option<(ReplayView, ConsoleInput)> = None;
    // Playing moves the picture with every message: at most one frame per FRAME then, but at
    // once after a key (`drawn` is cleared).
    let mut last_draw: Option<Instant> = None;
    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
        let now = Instant::now();
        r.tick(now, &stop)?;
        let time_to_draw = drawn.is_none() || last_draw.is_none_or(|t| now - t >= FRAME);
        if time_to_draw {
            let view = replay_view(&r, now, estop, &target);
            let state = (view, console.clone());
            if drawn.as_ref() != Some(&state) {
                term.draw(&Ui {
                    view: ScreenView::Replay(&state.0),
                    console: &console,
                })
                .map_err(ConsoleError::Terminal)?;
                drawn = Some(state);
                last_draw = Some(now);
            }
        }
        // Wake for the next message due, a redraw, or a key.
        let wait = r.player.wake(now).unwrap_or(FRAME).min(FRAME);
        let key = match next_within(&input, wait).map_err(ConsoleError::Terminal)? {
            Some(Input::Key(k)) => k,
            Some(Input::Redraw) => {
                drawn = None;
                continue;
            }
            None => continue,
        };
        let cx = Context {
            phase: Phase::Ready,
            paused: r.player.state() != crate::replay::PlayState::Playing,
            missing: &[],
        };
        drawn = None;
        match console.on_key(Screen::Replay, key, cx) {
            // After its e-stop the replay publishes nothing more (no play, no step) until
            // the e-stop is reset: the recording must not undo it.
            Some(Action::Replay(ReplayKey::Toggle | ReplayKey::Step(_))) if estop => {
                console.hint = Some(format!(
                    "e-stop engaged: reset it ({}) before the replay goes on",
                    console.keys.label(tui::keymap::Bind::ResetEStop)
                ));
            }
            Some(Action::Replay(k)) => {
                let c = replay_control(k, &r.player);
                r.control(c, Instant::now(), &stop)?;
            }
            Some(Action::Quit) => break,
            Some(a @ (Action::EStop | Action::ResetEStop)) => {
                let engage = a == Action::EStop;
                if engage {
                    r.player.pause(Instant::now());
                }
                estop_seq += 1;
                let m = EstopT {
                    utime: rig::clock::WallClock.now_utime(),
                    seq: estop_seq,
                    engage,
                    source: "replay console".into(),
                    reason: if engage {
                        "e-stop from the replay console".into()
                    } else {
                        "reset from the replay console".into()
                    },
                };
                if let Ok(bytes) = m.encode() {
                    r.publish_on_bus(channels::ESTOP, &bytes)?;
                }
                estop = engage;
                console.hint = Some(if engage {
                    "ESTOP published on the replay's bus; the replay is paused".into()
                } else {
                    "e-stop reset published".into()
                });
            }
            _ => {}
        }
    }
    drop(term);
    Ok(r.report())
}
