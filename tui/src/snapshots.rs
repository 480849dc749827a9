//! Every screen drawn on ratatui's `TestBackend`, at 80×24 and 160×48, against insta
//! snapshots; and tiny terminals, which must not panic.

use ratatui::backend::TestBackend;
use ratatui::Terminal;

use crate::input::{Confirm, ConsoleInput, Form, Overlay, RankForm};
use crate::screens::{ScreenView, Ui};
use crate::view::*;

fn grid() -> Vec<BlockRow> {
    let tasks = |done: usize, current: bool| -> Vec<TaskCells> {
        ["use", "transfer", "handover"]
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let mut trials = vec![Cell::ToDo; 6];
                if i == 0 {
                    for c in trials.iter_mut().take(done) {
                        *c = Cell::Done;
                    }
                    if current {
                        trials[done] = Cell::Current;
                    }
                    if done > 1 {
                        trials[1] = Cell::Aborted;
                    }
                }
                TaskCells {
                    task: t.to_string(),
                    training: vec![if i == 0 { Cell::Done } else { Cell::ToDo }],
                    trials,
                }
            })
            .collect()
    };
    vec![
        BlockRow {
            label: "1 mimic".into(),
            tasks: tasks(3, true),
        },
        BlockRow {
            label: "2 knitro".into(),
            tasks: tasks(0, false),
        },
        BlockRow {
            label: "3 mimic".into(),
            tasks: tasks(0, false),
        },
        BlockRow {
            label: "4 intent".into(),
            tasks: tasks(0, false),
        },
    ]
}

fn running() -> SessionView {
    let combos = ["none", "U", "T", "UT", "H", "UH", "TH", "UTH"];
    SessionView {
        participant: "P01".into(),
        phase: Phase::Running,
        paused: false,
        estop: false,
        committed: 4,
        total: 84,
        grid: grid(),
        current: Some(Current {
            block: 0,
            controller: "mimic".into(),
            task: "use".into(),
            trial: 4,
            trials: 6,
            training: false,
            elapsed_s: 12.34,
            timeout_s: 60.0,
            attempts: 1,
            max_attempts: 4,
        }),
        hand: Some(HandView {
            tracking: true,
            confidence: 0.93,
            position: [0.12, 0.41, 0.18],
            fingers: [0.2, 0.5, 0.55, 0.6, 0.4],
            rate_hz: 30.0,
        }),
        plan: Some(PlanView {
            controller: "mimic".into(),
            p_task: vec![
                ("use".into(), 0.81),
                ("transfer".into(), 0.3),
                ("handover".into(), 0.05),
            ],
            combinations: combos.iter().map(|s| s.to_string()).collect(),
            p_human: vec![0.01, 0.55, 0.1, 0.2, 0.02, 0.05, 0.03, 0.04],
            p_robot: vec![0.02, 0.45, 0.15, 0.2, 0.03, 0.07, 0.04, 0.04],
            weights: vec![0.9, 0.8, 0.7, 0.95, 0.6, 0.85, 0.5, 0.4],
            gamma: 0.42,
            solve_ms: 3.2,
            status: "ok".into(),
        }),
        arm: Some(ArmView {
            state: "moving".into(),
            estop_latched: false,
            position: [0.1, 0.4, 0.2],
            fault: String::new(),
        }),
        world: Some(WorldView {
            object: "standing".into(),
            attempts: 1,
        }),
        channels: vec![
            ChannelRow {
                channel: "HAND_POSE".into(),
                hz: 30.0,
                kib_s: 3.1,
                gaps: 0,
                decode_errors: 0,
            },
            ChannelRow {
                channel: "GRASP_PLAN".into(),
                hz: 30.0,
                kib_s: 13.3,
                gaps: 2,
                decode_errors: 0,
            },
            ChannelRow {
                channel: "MICO_STATUS".into(),
                hz: 10.0,
                kib_s: 1.2,
                gaps: 0,
                decode_errors: 0,
            },
        ],
        nodes: ["tracker", "planner", "mico", "world"]
            .iter()
            .map(|n| NodeRow {
                name: n.to_string(),
                required: *n != "world",
                present: true,
                detail: "running".into(),
                // The camera PC 80 ms ahead: beyond the bound, shown as bad.
                clock_ahead_ms: Some(if *n == "tracker" { 80.4 } else { -0.3 }),
            })
            .collect(),
        max_clock_skew_ms: 20.0,
        missing: vec![],
        log: vec!["trial 4: started".into()],
        lost: 3,
    }
}

fn ready_missing() -> SessionView {
    let mut s = running();
    s.phase = Phase::Ready;
    s.estop = true;
    s.paused = true;
    s.hand = None;
    s.plan = None;
    s.arm = None;
    s.world = None;
    s.missing = vec!["tracker".into(), "mico".into()];
    for n in &mut s.nodes {
        n.present = !s.missing.contains(&n.name);
    }
    s
}

fn questionnaire() -> QuestionnaireView {
    let items = [
        ("The robot did what I wanted it to do.", false),
        ("The robot followed my hand closely.", false),
        ("I felt in control of the robot.", false),
        ("The robot's grasp suited the task.", false),
        ("I would like to use this robot again.", false),
        ("The robot moved in ways that surprised me.", true),
        ("Controlling the robot was frustrating.", true),
        (
            "I had to work hard to get the grasp I wanted, much harder than I expected.",
            true,
        ),
    ];
    QuestionnaireView {
        trial: "block 1 mimic · use · trial 4/6".into(),
        outcome: "success after 14.2 s, 2 attempts".into(),
        items: items
            .iter()
            .map(|(t, n)| ItemView {
                text: t.to_string(),
                negative: *n,
            })
            .collect(),
        labels: vec!["Strongly disagree".into(), "Strongly agree".into()],
        points: 7,
    }
}

fn ranking_view() -> RankingView {
    let g = |x: f64, z: f64, pitch: f64, closure: f64| {
        Some(SideView {
            x,
            z,
            pitch,
            closure,
        })
    };
    RankingView {
        evaluator: "B01".into(),
        progress: "set 3 of 54".into(),
        task: "handover".into(),
        hand: g(-0.06, 0.08, 0.0, 0.8),
        grasps: vec![
            ('A', g(-0.05, 0.07, 0.1, 0.6)),
            ('B', g(0.0, 0.16, -1.4, 0.5)),
            ('C', None),
        ],
        cup: (0.04, 0.1),
        criteria: vec![
            "task completion".into(),
            "following".into(),
            "preference".into(),
        ],
    }
}

fn home_view() -> HomeView {
    HomeView {
        study: "Intent-based task-aware shared control".into(),
        protocol: vec![
            "blocks mimic, knitro, mimic, intent; tasks use, transfer, handover".into(),
            "6 trials per task and block, 1 training; 8 questionnaire items, 7 points".into(),
            "a trial ends on success, a fall, 4 failed attempts or 60 s".into(),
        ],
        participants: vec![
            ParticipantLine {
                code: "P01".into(),
                role: "operator".into(),
                planned: 84,
                committed: 4,
                aborted: 1,
            },
            ParticipantLine {
                code: "B01".into(),
                role: "bystander".into(),
                planned: 0,
                committed: 0,
                aborted: 0,
            },
        ],
        next: vec!["P01: 80 trials to go, from block 1 mimic, use trial 4".into()],
        estop: false,
    }
}

fn replay_view() -> ReplayView {
    let live = running();
    ReplayView {
        title: "trial 17 · P01 · block 2 knitro · handover 3 · success in 21.4 s".into(),
        state: "paused".into(),
        playing: false,
        speed: "×2".into(),
        position_s: 7.25,
        duration_s: 21.4,
        frame: (218, 642),
        published: 871,
        target: "every channel → udpm://239.255.76.67:7667?ttl=0".into(),
        estop: false,
        recent: vec![
            "    7.188 s  HAND_POSE        105 B".into(),
            "    7.188 s  GRASP_PLAN       450 B".into(),
            "    7.188 s  MICO_COMMAND     128 B".into(),
            "    7.201 s  MICO_STATUS      119 B".into(),
        ],
        hand: live.hand,
        plan: live.plan,
        arm: live.arm,
        world: live.world,
    }
}

fn draw(view: ScreenView<'_>, console: &ConsoleInput, w: u16, h: u16) -> String {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| f.render_widget(&Ui { view, console }, f.area()))
        .unwrap();
    t.backend().to_string()
}

fn sizes(name: &str, view: ScreenView<'_>, console: &ConsoleInput) {
    for (w, h) in [(80, 24), (160, 48)] {
        insta::assert_snapshot!(format!("{name}_{w}x{h}"), draw(view, console, w, h));
    }
}

#[test]
fn home() {
    sizes(
        "home",
        ScreenView::Home(&home_view()),
        &ConsoleInput::default(),
    );
}

#[test]
fn session_running() {
    sizes(
        "session_running",
        ScreenView::Session(&running()),
        &ConsoleInput::default(),
    );
}

#[test]
fn session_ready_with_missing_nodes_estop_and_a_confirmation() {
    let c = ConsoleInput {
        overlay: Overlay::Confirm(Confirm::StartWithout(vec!["tracker".into(), "mico".into()])),
        ..ConsoleInput::default()
    };
    sizes("session_missing", ScreenView::Session(&ready_missing()), &c);
}

#[test]
fn session_help() {
    let c = ConsoleInput {
        overlay: Overlay::Help,
        ..ConsoleInput::default()
    };
    sizes("session_help", ScreenView::Session(&running()), &c);
}

#[test]
fn questionnaire_half_answered() {
    let mut s = running();
    s.phase = Phase::Questionnaire;
    let q = questionnaire();
    let mut c = ConsoleInput {
        form: Form::new(8, 7),
        ..ConsoleInput::default()
    };
    for (i, v) in [6, 5, 7, 4].iter().enumerate() {
        c.form.answers[i] = Some(*v);
    }
    c.form.cursor = 4;
    c.hint = Some("item 5 is not answered yet".into());
    sizes("questionnaire", ScreenView::Questionnaire(&s, &q), &c);
}

#[test]
fn ranking() {
    let mut c = ConsoleInput {
        rank: RankForm::new(3, 3),
        ..ConsoleInput::default()
    };
    c.rank.orders[0] = vec![1, 0, 2];
    c.rank.criterion = 1;
    sizes("ranking", ScreenView::Ranking(&ranking_view()), &c);
}

#[test]
fn replay_paused_and_its_help() {
    sizes(
        "replay",
        ScreenView::Replay(&replay_view()),
        &ConsoleInput::default(),
    );
    let mut r = replay_view();
    (r.playing, r.estop) = (true, true);
    let c = ConsoleInput {
        overlay: Overlay::Help,
        ..ConsoleInput::default()
    };
    insta::assert_snapshot!(draw(ScreenView::Replay(&r), &c, 100, 32));
}

#[test]
fn a_note_being_typed() {
    let c = ConsoleInput {
        overlay: Overlay::Note("participant sneezed".into()),
        ..ConsoleInput::default()
    };
    insta::assert_snapshot!(draw(ScreenView::Session(&running()), &c, 80, 24));
}

#[test]
fn tiny_terminals_do_not_panic_and_say_so() {
    let s = running();
    let q = questionnaire();
    let r = ranking_view();
    let h = home_view();
    let rv = replay_view();
    let c = ConsoleInput {
        overlay: Overlay::Help,
        form: Form::new(8, 7),
        rank: RankForm::new(3, 3),
        ..ConsoleInput::default()
    };
    for (w, h_) in [
        (1, 1),
        (10, 3),
        (39, 11),
        (40, 12),
        (41, 13),
        (60, 16),
        (80, 12),
    ] {
        for v in [
            ScreenView::Home(&h),
            ScreenView::Session(&s),
            ScreenView::Questionnaire(&s, &q),
            ScreenView::Ranking(&r),
            ScreenView::Replay(&rv),
        ] {
            let out = draw(v, &c, w, h_);
            if w < crate::screens::MIN_WIDTH || h_ < crate::screens::MIN_HEIGHT {
                assert!(out.contains("telestudy") || w < 12, "{w}x{h_}: {out}");
            }
        }
    }
}
