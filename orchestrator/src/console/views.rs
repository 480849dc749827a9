//! The console's view builders: the view models `tui` draws, built from the session's picture
//! ([`Live`]), the store, a ranking set or a replay. Pure functions of what they are given (the
//! progress grid and the home screen read the store once): no terminal, no threads, no keys.

use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, GraspPlanT, HandPoseT, WorldStateT};
use planner::{Controller, Task};
use rig::wire::{ArmMode, Code, ObjectState};
use store::{Store, StoredMessage, TrialSummary};
use tui::view::{
    ArmView, BlockRow, Cell, ChannelRow, Current, HandView, HomeView, ItemView, NodeRow,
    ParticipantLine, Phase, PlanView, QuestionnaireView, RankingView, ReplayView, SessionView,
    SideView, TaskCells, WorldView,
};

use super::ConsoleError;
use crate::replay::{PlayState, Player, Replay};
use study::bystander::Shown;
use study::engine::{PlanItem, State};
use study::live::Live;
use study::protocol::{Polarity, Protocol};

/// The planned trials and how they stand, for the progress grid.
pub(super) struct Grid {
    protocol: Protocol,
    /// (ord, block, task, trial, training) in schedule order.
    pub(super) trials: Vec<PlanItem>,
    pub(super) cells: BTreeMap<u32, Cell>,
}

impl Grid {
    pub(super) fn load(
        store: &Store,
        protocol: Protocol,
        participant_id: i64,
    ) -> Result<Grid, ConsoleError> {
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

pub(super) fn phase(s: Option<&State>) -> Phase {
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
pub(super) fn session_view(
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
            clock_ahead_ms: None,
        })
        .collect();
    if let Some(b) = &live.bus {
        for n in &b.nodes {
            let state = n.state.map_or("?", |s| s.name());
            let detail = match camera_numbers(&n.heartbeat.detail) {
                Some(numbers) => format!("{state} {numbers}"),
                None => state.to_string(),
            };
            match nodes.iter_mut().find(|r| r.name == n.node) {
                Some(r) => {
                    r.detail = detail;
                    r.clock_ahead_ms = n.clock_ahead_ms;
                }
                None if n.node != rig::role::Role::Orchestrator.name() => nodes.push(NodeRow {
                    name: n.node.clone(),
                    required: false,
                    present: n.beat_age_s < p.rig.heartbeat_timeout_s,
                    detail,
                    clock_ahead_ms: n.clock_ahead_ms,
                }),
                None => {}
            }
        }
    }
    SessionView {
        lost: live.lost,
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
        max_clock_skew_ms: rig::check::MAX_CLOCK_SKEW_MS,
        missing,
        log: log.iter().cloned().collect(),
    }
}

pub(super) fn questionnaire_view(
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

pub(super) fn home_view(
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

/// The ranking screen's view of one set.
pub(super) fn ranking_view(
    evaluator: &str,
    n: u32,
    shown: &Shown,
    criteria: &[String],
) -> RankingView {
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

/// The replay view of `r` at `now`: its position, and the streams as they were there.
pub(super) fn replay_view(r: &Replay, now: Instant, estop: bool, target: &str) -> ReplayView {
    let played = Played {
        title: replay_title(r.run, r.trial.as_ref()),
        player: &r.player,
        messages: r.messages(),
        published: r.published,
    };
    played_view(&played, |m| r.at_s(m), now, estop, target)
}

/// What the replay view reads of a replay: a [`Replay`]'s parts (a test makes its own).
struct Played<'a> {
    title: String,
    player: &'a Player,
    /// The messages replayed, in the stored order.
    messages: &'a [StoredMessage],
    published: u64,
}

/// "trial 17 · SIM-P01 · block 2 knitro · handover 3 · success in 21.4 s, 1 attempt", or the
/// run without a trial.
fn replay_title(run: i64, trial: Option<&TrialSummary>) -> String {
    trial.map_or_else(
        || format!("run {run}"),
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
    )
}

/// The replay view of `r` at `now`; `at_s` is a message's time in the trial, s.
fn played_view(
    r: &Played<'_>,
    at_s: impl Fn(&StoredMessage) -> f64,
    now: Instant,
    estop: bool,
    target: &str,
) -> ReplayView {
    let p = r.player;
    let shown = &r.messages[..p.pos()];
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
        title: r.title.clone(),
        state: p.state().name().into(),
        playing: p.state() == PlayState::Playing,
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
                    at_s(m),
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

/// The camera tracker's numbers from its heartbeat's detail (`source=camera … fps=…
/// latency_ms_p50=… lost=…%`), short enough for the nodes panel: "29.8 fps · 12.3 ms · lost 3.2%".
fn camera_numbers(detail: &str) -> Option<String> {
    if !detail.starts_with("source=camera") {
        return None;
    }
    let get = |key: &str| {
        detail
            .split_whitespace()
            .find_map(|t| t.strip_prefix(key)?.strip_prefix('='))
    };
    Some(format!(
        "{} fps · {} ms · lost {}",
        get("fps")?,
        get("latency_ms_p50")?,
        get("lost")?
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcm::Message;
    use lcmtypes::telestudy::HeartbeatT;
    use rig::monitor::Snapshot;
    use rig::wire::NodeState;
    use store::{Access, Grasp, NewParticipant, NewStudy, Role, SetMember, StudyKind};

    use crate::replay::Pace;

    fn item(ord: u32, task: Task, trial: u32, training: bool) -> PlanItem {
        PlanItem {
            trial_id: i64::from(ord) + 100,
            ord,
            block: 0,
            controller: Controller::Mimic,
            task,
            trial,
            training,
        }
    }

    /// The paper's protocol with three trials planned: the first block's `use` training
    /// (committed) and its first two `use` trials (one aborted, one to do).
    fn grid() -> Grid {
        Grid {
            protocol: Protocol::paper(),
            trials: vec![
                item(0, Task::Use, 1, true),
                item(1, Task::Use, 1, false),
                item(2, Task::Use, 2, false),
            ],
            cells: BTreeMap::from([(0, Cell::Done), (1, Cell::Aborted), (2, Cell::ToDo)]),
        }
    }

    fn node(name: &str, state: Option<NodeState>, beat_age_s: f64) -> rig::monitor::NodeRow {
        rig::monitor::NodeRow {
            node: name.into(),
            state,
            beat_age_s,
            clock_ahead_ms: None,
            heartbeat: HeartbeatT::default(),
        }
    }

    #[test]
    fn before_the_sessions_first_picture_every_required_node_is_missing() {
        let v = session_view("P01", &grid(), &Live::default(), &VecDeque::new(), 3);
        assert_eq!(v.participant, "P01");
        assert_eq!(v.phase, Phase::Ready);
        assert_eq!(v.missing, ["tracker", "planner", "mico"]);
        assert!(v.nodes.iter().all(|n| n.required && !n.present));
        assert_eq!((v.committed, v.total), (1, 3));
        assert!(v.current.is_none() && v.hand.is_none() && v.channels.is_empty());
        // One row per block; the trials of a task, training apart.
        assert_eq!(v.grid.len(), 4);
        assert_eq!(v.grid[0].label, "1 mimic");
        assert_eq!(v.grid[3].label, "4 intent");
        let cells = &v.grid[0].tasks[0];
        assert_eq!(cells.task, "use");
        assert_eq!(cells.training, [Cell::Done]);
        assert_eq!(cells.trials, [Cell::Aborted, Cell::ToDo]);
        assert!(v.grid[0].tasks[1].trials.is_empty());
    }

    #[test]
    fn a_running_trial_its_nodes_its_channels_and_its_hand() {
        let g = grid();
        let live = Live {
            version: 3,
            now: 12_500_000,
            state: Some(State::Running),
            estop: true,
            committed: 1,
            current: Some(g.trials[2].clone()),
            trial: Some((10_000_000, 2)),
            missing: vec!["mico".into()],
            bus: Some(Snapshot {
                at_utime: 12_500_000,
                window_s: 1.0,
                channels: vec![rig::monitor::ChannelRow {
                    channel: channels::HAND_POSE.into(),
                    rate_hz: 30.0,
                    bytes_per_s: 2048.0,
                    last_seen_s: 0.0,
                    messages: 30,
                    bytes: 2048,
                    seq_gaps: 2,
                    decode_errors: 0,
                }],
                nodes: vec![
                    node("tracker", Some(NodeState::Running), 0.1),
                    node("orchestrator", Some(NodeState::Running), 0.0),
                    node("camera", None, 5.0),
                ],
            }),
            hand: Some(HandPoseT {
                tracking: true,
                confidence: 0.5,
                position: vec![0.125, 0.25, 0.5],
                fingers: vec![0.25; 5],
                lost: HandPoseT::LOST_NONE,
                ..HandPoseT::default()
            }),
            ..Live::default()
        };
        let log = VecDeque::from(["trial 3: started".to_string()]);
        let v = session_view("P01", &g, &live, &log, 3);
        assert_eq!(v.phase, Phase::Running);
        assert!(v.estop && !v.paused);
        assert_eq!(v.log, ["trial 3: started"]);
        let c = v.current.as_ref().unwrap();
        assert_eq!(
            (c.block, c.controller.as_str(), c.task.as_str()),
            (0, "mimic", "use")
        );
        assert_eq!((c.trial, c.trials, c.training), (2, 6, false));
        assert_eq!((c.attempts, c.max_attempts), (2, 4));
        assert_eq!((c.elapsed_s, c.timeout_s), (2.5, 60.0));
        assert_eq!(v.grid[0].tasks[0].trials, [Cell::Aborted, Cell::Current]);
        // The session's own missing nodes; the required ones first, then others heard (not
        // the orchestrator itself), present while their heartbeat is recent.
        assert_eq!(v.missing, ["mico"]);
        let nodes: Vec<_> = v
            .nodes
            .iter()
            .map(|n| (n.name.as_str(), n.required, n.present, n.detail.as_str()))
            .collect();
        assert_eq!(
            nodes,
            [
                ("tracker", true, true, "running"),
                ("planner", true, true, ""),
                ("mico", true, false, ""),
                ("camera", false, false, "?"),
            ]
        );
        assert_eq!(v.channels.len(), 1);
        assert_eq!((v.channels[0].hz, v.channels[0].kib_s), (30.0, 2.0));
        assert_eq!(v.channels[0].gaps, 2);
        let h = v.hand.as_ref().unwrap();
        assert!(h.tracking);
        assert_eq!((h.confidence, h.rate_hz), (0.5, 30.0));
        assert_eq!(h.position, [0.125, 0.25, 0.5]);
        assert_eq!(h.fingers, [0.25; 5]);
        assert!(v.plan.is_none() && v.arm.is_none() && v.world.is_none());
        // Done: no trial is current any more.
        let done = Live {
            state: Some(State::Done),
            ..live
        };
        let v = session_view("P01", &g, &done, &log, 3);
        assert_eq!(v.phase, Phase::Done);
        assert!(v.current.is_none());
        assert_eq!(v.grid[0].tasks[0].trials, [Cell::Aborted, Cell::ToDo]);
    }

    #[test]
    fn task_combinations_are_named_by_their_tasks_initials() {
        assert_eq!(
            combination_names(8),
            ["none", "U", "T", "UT", "H", "UH", "TH", "UTH"]
        );
    }

    #[test]
    fn the_questionnaire_names_its_trial_and_its_items() {
        let p = Protocol::paper();
        let g = grid();
        let q = questionnaire_view(&p, Some(&g.trials[1]), Some("success after 3.2 s"));
        assert_eq!(q.trial, "block 1 mimic · use · trial 1");
        assert_eq!(q.outcome, "success after 3.2 s");
        assert_eq!(q.items.len(), 8);
        assert!(!q.items[0].negative && q.items[5].negative);
        assert_eq!((q.points, q.labels.len()), (7, 7));
        let none = questionnaire_view(&p, None, None);
        assert_eq!((none.trial.as_str(), none.outcome.as_str()), ("", ""));
    }

    /// A study with the paper's protocol and two operators, P01 and P02.
    fn study(db: &std::path::Path) -> Store {
        let store = Store::open(db, Access::Create).unwrap();
        let p = Protocol::paper();
        store
            .init_study(&NewStudy {
                name: "console views".into(),
                kind: StudyKind::Demo,
                seed: 0,
                protocol_toml: p.to_toml(),
                protocol_json: p.to_json(),
                items: p.likert_items(),
                created_utime: 0,
            })
            .unwrap();
        for (position, code) in (0u32..).zip(["P01", "P02"]) {
            let who = NewParticipant {
                code: code.into(),
                role: Role::Operator,
                position,
                gain: None,
                sim_seed: None,
                enrolled_utime: 0,
            };
            store
                .add_participant(&who, &study::schedule::schedule(&p, position))
                .unwrap();
        }
        store
    }

    #[test]
    fn the_home_screen_lists_the_protocol_the_participants_and_what_comes_next() {
        let dir = tempfile::tempdir().unwrap();
        let store = study(&dir.path().join("study.db"));
        let p = Protocol::paper();
        let h = home_view(&store, &p, "P01").unwrap();
        assert_eq!(h.study, p.study.name);
        assert_eq!(
            h.protocol,
            [
                "blocks mimic, knitro, mimic, intent; tasks use, transfer, handover",
                "6 trials per task and block after 1 training; 8 questionnaire items, 7 points",
                "a trial ends on success, a fall, after 4 failed attempts or 60 s",
            ]
        );
        let codes: Vec<_> = h.participants.iter().map(|l| l.code.as_str()).collect();
        assert_eq!(codes, ["P01", "P02"]);
        let first = &h.participants[0];
        assert_eq!(first.role, "operator");
        assert_eq!((first.planned, first.committed, first.aborted), (72, 0, 0));
        assert_eq!(h.next.len(), 1, "{:?}", h.next);
        assert!(
            h.next[0].starts_with("P01: 84 trials to go, from block 1 mimic, ")
                && h.next[0].ends_with(" training 1. Enter begins."),
            "{}",
            h.next[0]
        );
        assert!(!h.estop);
        // The grid of the same schedule: every trial to do.
        let id = store.participant("P01").unwrap().unwrap().id;
        let g = Grid::load(&store, p, id).unwrap();
        assert_eq!(g.trials.len(), 84);
        assert!(g.trials[0].training && g.trials[0].block == 0);
        assert!(g.cells.values().all(|c| *c == Cell::ToDo));
        assert_eq!(g.cells.len(), 84);
    }

    fn grasp(human: Vec<f64>, robot: Vec<f64>) -> Grasp {
        Grasp {
            plan_utime: 0,
            human_features: human,
            robot_features: robot,
            p_task: vec![],
            p_robot: vec![],
            objective: 0.0,
            arm_position: None,
            arm_orientation: None,
            finger_turns: None,
        }
    }

    #[test]
    fn a_ranking_set_shows_the_hand_and_each_labelled_grasp_from_the_side() {
        let member = |controller, grasp| SetMember {
            set_id: 5,
            task: Task::Transfer,
            member_id: 1,
            controller,
            run_id: 9,
            grasp,
        };
        let features = |x: f64| vec![x, 0.0, 0.25, 0.0, -0.5, 0.0, 0.25, 0.75];
        let shown = Shown {
            set_id: 5,
            task: Task::Transfer,
            labelled: vec![
                ('A', member(Controller::Mimic, None)),
                (
                    'B',
                    member(
                        Controller::Intent,
                        Some(grasp(features(0.125), features(0.5))),
                    ),
                ),
                // Too few features for a side view.
                (
                    'C',
                    member(Controller::Knitro, Some(grasp(vec![], vec![0.0; 3]))),
                ),
            ],
        };
        let criteria = ["task completion".to_string(), "following".to_string()];
        let v = ranking_view("B01", 3, &shown, &criteria);
        assert_eq!(v.evaluator, "B01");
        assert_eq!(v.progress, "set 3 of this session");
        assert_eq!(v.task, "transfer");
        let side = |x| SideView {
            x,
            z: 0.25,
            pitch: -0.5,
            closure: 0.5,
        };
        assert_eq!(v.hand, Some(side(0.125)), "the first member with a grasp");
        assert_eq!(v.grasps, [('A', None), ('B', Some(side(0.5))), ('C', None)]);
        assert_eq!(v.cup, (0.04, 0.10));
        assert_eq!(v.criteria, criteria);
    }

    #[test]
    fn a_replay_title_says_the_trial_or_the_run() {
        let mut t = TrialSummary {
            trial_id: 17,
            participant: "SIM-P01".into(),
            block: 2,
            controller: Controller::Knitro,
            task: Task::Handover,
            trial: 3,
            training: false,
            outcome: "success".into(),
            attempts: 1,
            completion_s: Some(21.4),
        };
        assert_eq!(
            replay_title(7, Some(&t)),
            "trial 17 · SIM-P01 · block 2 knitro · handover 3 · success in 21.4 s, 1 attempt"
        );
        t.training = true;
        t.attempts = 4;
        t.completion_s = None;
        t.outcome = "timeout".into();
        assert_eq!(
            replay_title(7, Some(&t)),
            "trial 17 · SIM-P01 · block 2 knitro · handover training 3 · timeout, 4 attempts"
        );
        assert_eq!(replay_title(7, None), "run 7");
    }

    #[test]
    fn the_replay_view_shows_the_position_and_the_streams_as_they_were_there() {
        let base = 1_000_000_000;
        let hand = |x: f64| {
            HandPoseT {
                tracking: true,
                position: vec![x, 0.0, 0.0],
                ..HandPoseT::default()
            }
            .encode()
            .unwrap()
        };
        let message = |i: i64, channel: &str, payload: Vec<u8>| StoredMessage {
            id: i + 1,
            session_id: 1,
            run_id: Some(1),
            recv_utime: base + i * 100_000,
            channel: channel.into(),
            payload,
        };
        let messages = vec![
            message(0, channels::HAND_POSE, hand(0.125)),
            message(1, "OTHER", vec![1, 2, 3]),
            message(2, channels::HAND_POSE, hand(0.25)),
            message(3, channels::HAND_POSE, hand(0.5)),
        ];
        let times = messages.iter().map(|m| m.recv_utime - base).collect();
        let mut player = Player::new(times, vec![0, 2, 3], Pace::Speed(1.0), false);
        let t0 = Instant::now();
        player.play(t0);
        let now = t0 + std::time::Duration::from_millis(250);
        assert_eq!(player.due(now), 0..3);
        let played = Played {
            title: "run 1".into(),
            player: &player,
            messages: &messages,
            published: 3,
        };
        let at_s = |m: &StoredMessage| (m.recv_utime - base) as f64 * 1e-6;
        let v = played_view(&played, at_s, now, true, "every channel → memq://");
        assert_eq!(v.title, "run 1");
        assert_eq!(
            (v.state.as_str(), v.playing, v.speed.as_str()),
            ("playing", true, "×1")
        );
        assert!((v.position_s - 0.25).abs() < 1e-9, "{}", v.position_s);
        assert!((v.duration_s - 0.3).abs() < 1e-9, "{}", v.duration_s);
        assert_eq!(v.frame, (2, 3));
        assert_eq!(v.published, 3);
        assert_eq!(v.target, "every channel → memq://");
        assert!(v.estop);
        // The messages before the position, and the latest hand among them.
        assert_eq!(v.recent.len(), 3);
        assert!(
            v.recent[1].starts_with("    0.100 s  OTHER "),
            "{}",
            v.recent[1]
        );
        assert!(v.recent[1].ends_with(" 3 B"), "{}", v.recent[1]);
        let h = v.hand.as_ref().unwrap();
        assert_eq!(h.position, [0.25, 0.0, 0.0]);
        assert_eq!(h.rate_hz, 2.0, "hand poses in the last second shown");
        assert!(v.plan.is_none() && v.arm.is_none() && v.world.is_none());
    }

    #[test]
    fn the_camera_tracker_shows_its_rate_latency_and_losses() {
        let d = "source=camera frames=150 fps=29.8 latency_ms_p50=12.3 latency_ms_max=20.1 lost=3.2% (no_hand=5) rejected=0";
        assert_eq!(
            camera_numbers(d).as_deref(),
            Some("29.8 fps · 12.3 ms · lost 3.2%")
        );
        // Before its first report, and for every other node: nothing added.
        assert_eq!(camera_numbers("source=camera  rejected=0"), None);
        assert_eq!(camera_numbers("source=landmarks lines=3 rejected=0"), None);
    }
}
