//! The engine as a state machine: every command in every phase, with an in-memory recorder.

use super::*;
use lcmtypes::telestudy::TrialControlT;
use planner::{Controller, Gain, Task};
use store::{RunCommit, TrialRow};

/// What the engine recorded, in memory; `fail` makes every write fail (a full disk).
#[derive(Debug, Default)]
struct Memory {
    runs: Vec<(i64, i64)>,
    aborted: Vec<(i64, String)>,
    commits: Vec<RunCommit>,
    events: Vec<(Option<i64>, EventKind, String)>,
    fail: bool,
}

impl Recorder for Memory {
    fn begin_run(
        &mut self,
        trial_id: i64,
        _: (Controller, Task, Gain),
        _: i64,
    ) -> Result<i64, String> {
        if self.fail {
            return Err("disk full".into());
        }
        let run = self.runs.len() as i64 + 1;
        self.runs.push((trial_id, run));
        Ok(run)
    }
    fn abort_run(
        &mut self,
        run_id: i64,
        reason: &str,
        _: i64,
        _: &[store::ChannelStat],
    ) -> Result<(), String> {
        if self.fail {
            return Err("disk full".into());
        }
        self.aborted.push((run_id, reason.into()));
        Ok(())
    }
    fn commit_run(&mut self, commit: &RunCommit) -> Result<(), String> {
        if self.fail {
            return Err("disk full".into());
        }
        self.commits.push(commit.clone());
        Ok(())
    }
    fn event(
        &mut self,
        run: Option<i64>,
        kind: EventKind,
        detail: &str,
        _: i64,
    ) -> Result<(), String> {
        if self.fail {
            return Err("disk full".into());
        }
        self.events.push((run, kind, detail.into()));
        Ok(())
    }
}

fn item(ord: u32, training: bool) -> PlanItem {
    PlanItem {
        trial_id: 100 + i64::from(ord),
        ord,
        block: 0,
        controller: Controller::Knitro,
        task: Task::Use,
        trial: ord,
        training,
    }
}

fn rules(world_decides: bool) -> Rules {
    Rules {
        session: "1".into(),
        participant: "P01".into(),
        gain: Gain::new(1.0).unwrap(),
        end_on_fall: true,
        max_attempts: 3,
        timeout: 60_000_000,
        items: 2,
        points: 7,
        world_decides,
        repeat_control: None,
        scales: vec![1.0; 3],
    }
}

/// A live session (the experimenter decides) over two analysed trials.
fn engine() -> Engine<Memory> {
    Engine::new(
        rules(false),
        vec![item(0, false), item(1, false)],
        Memory::default(),
    )
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum At {
    Ready,
    Running,
    Questionnaire,
    Committed,
    Done,
}

const PHASES: [At; 5] = [
    At::Ready,
    At::Running,
    At::Questionnaire,
    At::Committed,
    At::Done,
];

fn go(e: &mut Engine<Memory>, cmd: Command) -> Result<(), Refused> {
    e.command(cmd, &[], 1, &mut Outbox::default())
}

/// An engine in phase `at`, reached through commands only.
fn at(at: At) -> Engine<Memory> {
    let mut e = engine();
    let start = Command::StartTrial {
        confirm_missing: false,
    };
    match at {
        At::Ready => {}
        At::Running => go(&mut e, start).unwrap(),
        At::Questionnaire => {
            go(&mut e, start).unwrap();
            go(&mut e, Command::MarkSuccess).unwrap();
        }
        At::Committed => {
            go(&mut e, start).unwrap();
            go(&mut e, Command::MarkSuccess).unwrap();
            go(&mut e, Command::Submit(vec![4, 5])).unwrap();
        }
        At::Done => go(&mut e, Command::Quit).unwrap(),
    }
    e
}

fn phase_of(e: &Engine<Memory>) -> At {
    match (&e.phase, e.state()) {
        (Phase::Committed { .. }, State::Ready) => At::Committed,
        (_, State::Ready) => At::Ready,
        (_, State::Running) => At::Running,
        (_, State::Questionnaire) => At::Questionnaire,
        (_, State::Done) => At::Done,
    }
}

/// The TRIAL_CONTROL phases and ESTOPs a command published.
fn published(out: &Outbox) -> Vec<String> {
    out.messages()
        .iter()
        .map(|(ch, bytes)| match ch.as_str() {
            c if c == channels::TRIAL_CONTROL => {
                let m = TrialControlT::decode(bytes).unwrap();
                format!("{:?}", wire::Phase::from_code(m.phase).unwrap())
            }
            c if c == channels::ESTOP => {
                format!("estop {}", EstopT::decode(bytes).unwrap().engage)
            }
            other => other.to_string(),
        })
        .collect()
}

const COMMANDS: usize = 13;

fn command(i: usize) -> Command {
    [
        Command::StartTrial {
            confirm_missing: false,
        },
        Command::StartTrial {
            confirm_missing: true,
        },
        Command::MarkSuccess,
        Command::MarkFell,
        Command::RetryAttempt,
        Command::AbortTrial {
            reason: "why".into(),
        },
        Command::Submit(vec![4, 5]),
        Command::Pause,
        Command::Resume,
        Command::Note("a note".into()),
        Command::EStop,
        Command::ResetEStop,
        Command::Quit,
    ][i]
        .clone()
}

/// What each command does in each phase: the phase after it, what it published, or the
/// refusal (nothing changed: same phase, nothing published, nothing recorded).
fn expected(at: At, cmd: &Command) -> Result<(At, Vec<&'static str>), &'static str> {
    let idle = matches!(at, At::Ready | At::Committed);
    match cmd {
        Command::StartTrial { .. } if idle => Ok((At::Running, vec!["Start"])),
        Command::StartTrial { .. } => Err("a trial starts only when the session is ready"),
        Command::MarkSuccess | Command::MarkFell if at == At::Running => {
            Ok((At::Questionnaire, vec!["End"]))
        }
        Command::RetryAttempt if at == At::Running => Ok((At::Running, vec!["AttemptReset"])),
        Command::AbortTrial { .. } if at == At::Running => Ok((At::Ready, vec!["Abort"])),
        Command::MarkSuccess
        | Command::MarkFell
        | Command::RetryAttempt
        | Command::AbortTrial { .. } => Err("no trial is running"),
        Command::Submit(_) if at == At::Questionnaire => Ok((At::Committed, vec![])),
        Command::Submit(_) => Err("no questionnaire is open"),
        Command::Pause | Command::Resume if at == At::Running => {
            Err("a running trial cannot be paused: finish or abort it")
        }
        Command::Pause | Command::Resume | Command::Note(_) => Ok((at, vec![])),
        Command::EStop => Ok((at, vec!["estop true"])),
        Command::ResetEStop => Ok((at, vec!["estop false"])),
        Command::Quit if at == At::Running => Ok((At::Done, vec!["Abort"])),
        Command::Quit => Ok((At::Done, vec![])),
    }
}

#[test]
fn every_command_in_every_phase_is_carried_out_or_refused_with_nothing_changed() {
    let mut pairs = 0;
    for at_ in PHASES {
        for i in 0..COMMANDS {
            let cmd = command(i);
            let mut e = at(at_);
            assert_eq!(phase_of(&e), at_);
            let before = (
                e.recorder.runs.len(),
                e.recorder.aborted.len(),
                e.recorder.commits.len(),
                e.recorder.events.len(),
                e.committed(),
            );
            let mut out = Outbox::default();
            let got = e.command(cmd.clone(), &[], 2, &mut out);
            match expected(at_, &cmd) {
                Ok((after, sent)) => {
                    assert_eq!(got, Ok(()), "{at_:?} {cmd:?}");
                    assert_eq!(phase_of(&e), after, "{at_:?} {cmd:?}");
                    assert_eq!(published(&out), sent, "{at_:?} {cmd:?}");
                }
                Err(why) => {
                    assert_eq!(got, Err(Refused::NotNow(why)), "{at_:?} {cmd:?}");
                    assert_eq!(phase_of(&e), at_, "{at_:?} {cmd:?}");
                    assert!(out.messages().is_empty(), "{at_:?} {cmd:?}");
                    let after = (
                        e.recorder.runs.len(),
                        e.recorder.aborted.len(),
                        e.recorder.commits.len(),
                        e.recorder.events.len(),
                        e.committed(),
                    );
                    assert_eq!(after, before, "{at_:?} {cmd:?}: nothing recorded");
                }
            }
            pairs += 1;
        }
    }
    assert_eq!(pairs, 5 * 13);
}

#[test]
fn the_effects_are_recorded() {
    // A start begins a run of the next trial.
    let mut e = at(At::Committed);
    go(
        &mut e,
        Command::StartTrial {
            confirm_missing: false,
        },
    )
    .unwrap();
    assert_eq!(e.recorder.runs.last(), Some(&(101, 2)));
    assert_eq!(e.current().map(|i| i.ord), Some(1));
    // A mark ends the trial with that outcome; an abort marks the run aborted.
    let mut e = at(At::Running);
    go(&mut e, Command::MarkFell).unwrap();
    assert_eq!(e.pending().map(|(o, _)| o), Some(Outcome::Fell));
    let mut e = at(At::Running);
    go(
        &mut e,
        Command::AbortTrial {
            reason: "why".into(),
        },
    )
    .unwrap();
    assert_eq!(e.recorder.aborted, vec![(1, "why".to_string())]);
    assert_eq!(e.current().map(|i| i.ord), Some(0), "the trial runs again");
    // Retries count attempts (live) until the limit ends the trial.
    let mut e = at(At::Running);
    for _ in 0..3 {
        go(&mut e, Command::RetryAttempt).unwrap();
    }
    assert_eq!(e.pending().map(|(o, _)| o), Some(Outcome::AttemptLimit));
    // Pause, notes and the e-stop are events; a note during a trial belongs to its run.
    let mut e = at(At::Running);
    go(&mut e, Command::Note("n".into())).unwrap();
    go(&mut e, Command::EStop).unwrap();
    assert!(e.estop_engaged());
    assert_eq!(e.recorder.events[0], (Some(1), EventKind::Note, "n".into()));
    assert_eq!(e.recorder.events[1].1, EventKind::Estop);
    let mut e = at(At::Ready);
    go(&mut e, Command::Pause).unwrap();
    assert!(e.paused());
    assert_eq!(e.recorder.events.len(), 1);
    go(&mut e, Command::Pause).unwrap();
    assert_eq!(e.recorder.events.len(), 1, "pausing twice is one pause");
    // Quitting aborts the running trial.
    let mut e = at(At::Running);
    go(&mut e, Command::Quit).unwrap();
    assert_eq!(e.recorder.aborted.len(), 1);
    assert_eq!(e.recorder.events.last().map(|e| e.1), Some(EventKind::Quit));
}

#[test]
fn a_start_is_refused_while_paused_stopped_or_without_its_nodes() {
    let start = || Command::StartTrial {
        confirm_missing: false,
    };
    let mut e = at(At::Ready);
    go(&mut e, Command::Pause).unwrap();
    assert_eq!(
        go(&mut e, start()),
        Err(Refused::NotNow("the session is paused"))
    );
    go(&mut e, Command::Resume).unwrap();
    go(&mut e, Command::EStop).unwrap();
    assert_eq!(
        go(&mut e, start()),
        Err(Refused::NotNow("the e-stop is engaged: reset it first"))
    );
    go(&mut e, Command::ResetEStop).unwrap();
    let missing = ["mico".to_string()];
    let mut out = Outbox::default();
    assert_eq!(
        e.command(start(), &missing, 3, &mut out),
        Err(Refused::MissingNodes("mico".into()))
    );
    assert_eq!(phase_of(&e), At::Ready);
    let confirmed = Command::StartTrial {
        confirm_missing: true,
    };
    e.command(confirmed, &missing, 3, &mut out).unwrap();
    assert_eq!(phase_of(&e), At::Running);
    let last = e.recorder.events.last().unwrap();
    assert_eq!(
        (last.1, last.2.as_str()),
        (EventKind::MissingStreams, "started without mico")
    );
}

#[test]
fn a_questionnaire_is_committed_with_its_trial_or_not_at_all() {
    let mut e = at(At::Questionnaire);
    for (answers, why) in [
        (
            vec![4],
            "1 answers for 2 items: every item must be answered",
        ),
        (vec![4, 8], "8 is outside the scale 1..7"),
        (vec![0, 4], "0 is outside the scale 1..7"),
    ] {
        assert_eq!(
            go(&mut e, Command::Submit(answers)),
            Err(Refused::Answers(why.into()))
        );
        assert_eq!(phase_of(&e), At::Questionnaire);
    }
    // The disk fails: nothing is committed, the questionnaire stays open with its answers'
    // trial, and the same submit succeeds once the disk is back.
    e.recorder.fail = true;
    assert_eq!(
        go(&mut e, Command::Submit(vec![4, 5])),
        Err(Refused::Store("disk full".into()))
    );
    assert_eq!((phase_of(&e), e.committed()), (At::Questionnaire, 0));
    e.recorder.fail = false;
    go(&mut e, Command::Submit(vec![4, 5])).unwrap();
    assert_eq!((phase_of(&e), e.committed()), (At::Committed, 1));
    let c = &e.recorder.commits[0];
    assert_eq!(
        (c.run_id, c.outcome, c.answers.clone()),
        (1, Outcome::Success, vec![4, 5])
    );
    assert_eq!(e.just_committed(), Some(0));
    // The last trial's commit ends the session.
    go(
        &mut e,
        Command::StartTrial {
            confirm_missing: false,
        },
    )
    .unwrap();
    go(&mut e, Command::MarkSuccess).unwrap();
    go(&mut e, Command::Submit(vec![1, 7])).unwrap();
    assert_eq!(phase_of(&e), At::Done);
    // Quitting with a questionnaire open commits nothing: the trial runs again next time.
    let mut e = at(At::Questionnaire);
    go(&mut e, Command::Quit).unwrap();
    assert!(e.recorder.commits.is_empty());
}

#[test]
fn a_failed_recording_changes_nothing() {
    for at_ in [At::Ready, At::Running] {
        let mut e = at(at_);
        e.recorder.fail = true;
        let cmd = match at_ {
            At::Ready => Command::StartTrial {
                confirm_missing: false,
            },
            _ => Command::AbortTrial { reason: "r".into() },
        };
        let mut out = Outbox::default();
        assert_eq!(
            e.command(cmd, &[], 5, &mut out),
            Err(Refused::Store("disk full".into()))
        );
        assert_eq!(phase_of(&e), at_);
        assert!(out.messages().is_empty());
    }
}

#[test]
fn training_commits_at_once_without_a_questionnaire() {
    let mut e = Engine::new(
        rules(false),
        vec![item(0, true), item(1, false)],
        Memory::default(),
    );
    go(
        &mut e,
        Command::StartTrial {
            confirm_missing: false,
        },
    )
    .unwrap();
    go(&mut e, Command::MarkSuccess).unwrap();
    assert_eq!((phase_of(&e), e.committed()), (At::Committed, 1));
    assert!(e.recorder.commits[0].answers.is_empty());
    // When that commit fails the trial waits, and a submit of no answers retries it.
    let mut e = Engine::new(rules(false), vec![item(0, true)], Memory::default());
    go(
        &mut e,
        Command::StartTrial {
            confirm_missing: false,
        },
    )
    .unwrap();
    e.recorder.fail = true;
    e.tick(1 + 60_000_000, &mut Outbox::default());
    assert_eq!(phase_of(&e), At::Questionnaire);
    e.recorder.fail = false;
    assert!(matches!(
        go(&mut e, Command::Submit(vec![4, 5])),
        Err(Refused::Answers(_))
    ));
    go(&mut e, Command::Submit(vec![])).unwrap();
    assert_eq!(phase_of(&e), At::Done);
}

#[test]
fn time_and_the_world_end_a_trial() {
    let mut e = at(At::Running);
    assert_eq!(e.next_deadline(), Some(1 + 60_000_000));
    e.tick(60_000_000, &mut Outbox::default());
    assert_eq!(phase_of(&e), At::Running);
    e.tick(60_000_001, &mut Outbox::default());
    assert_eq!(e.pending().map(|(o, _)| o), Some(Outcome::Timeout));
    // In simulation the world's report decides, once it has shown this trial's fresh cup.
    let mut e = Engine::new(rules(true), vec![item(0, false)], Memory::default());
    go(
        &mut e,
        Command::StartTrial {
            confirm_missing: false,
        },
    )
    .unwrap();
    let world = |object: ObjectState, attempts: i32| {
        WorldStateT {
            task: Task::Use.code(),
            object_state: object.code(),
            attempts,
            completion_s: 2.0,
            ..WorldStateT::default()
        }
        .encode()
        .unwrap()
    };
    let mut out = Outbox::default();
    e.observe(
        channels::WORLD_STATE,
        &world(ObjectState::Grasped, 1),
        2,
        &mut out,
    );
    assert_eq!(phase_of(&e), At::Running, "a stale report is not believed");
    e.observe(
        channels::WORLD_STATE,
        &world(ObjectState::Standing, 0),
        3,
        &mut out,
    );
    e.observe(
        channels::WORLD_STATE,
        &world(ObjectState::Grasped, 1),
        4,
        &mut out,
    );
    assert_eq!(e.pending().map(|(o, _)| o), Some(Outcome::Success));
    // Outside a trial the bus is not measured.
    let mut e = at(At::Ready);
    e.observe(
        channels::WORLD_STATE,
        &world(ObjectState::Grasped, 1),
        2,
        &mut out,
    );
    assert_eq!(phase_of(&e), At::Ready);
}

#[test]
fn resume_starts_at_the_first_trial_not_committed() {
    let row = |ord: u32, committed: bool| TrialRow {
        id: 100 + i64::from(ord),
        ord,
        block: 0,
        controller: Controller::Mimic,
        task: Task::Use,
        trial: ord,
        training: false,
        runs: 0,
        committed,
    };
    let plan = resume_plan(&[row(0, true), row(1, false), row(2, true), row(3, false)]);
    assert_eq!(plan.iter().map(|p| p.ord).collect::<Vec<_>>(), vec![1, 3]);
    let e = Engine::new(rules(false), plan, Memory::default());
    assert_eq!(e.current().map(|i| i.ord), Some(1));
    let e = Engine::new(
        rules(false),
        resume_plan(&[row(0, true)]),
        Memory::default(),
    );
    assert_eq!(e.state(), State::Done);
}

#[test]
fn over_a_real_bus_the_last_trial_control_is_said_again_until_the_next() {
    let mut e = Engine::new(
        Rules {
            repeat_control: Some(std::time::Duration::from_millis(500)),
            ..rules(false)
        },
        vec![item(0, false), item(1, false)],
        Memory::default(),
    );
    let mut out = Outbox::default();
    let start = Command::StartTrial {
        confirm_missing: false,
    };
    e.command(start, &[], 1_000, &mut out).unwrap();
    assert_eq!(
        e.next_deadline(),
        Some(501_000),
        "the repeat before the timeout"
    );
    e.tick(501_000, &mut out);
    e.tick(700_000, &mut out);
    e.command(Command::MarkSuccess, &[], 800_000, &mut out)
        .unwrap();
    e.tick(1_300_000, &mut out);
    let controls: Vec<&Vec<u8>> = out
        .messages()
        .iter()
        .filter(|(c, _)| c == channels::TRIAL_CONTROL)
        .map(|(_, b)| b)
        .collect();
    // The start, its repeat byte for byte; the end, its repeat.
    assert_eq!(controls.len(), 4, "{controls:?}");
    assert_eq!(controls[0], controls[1]);
    assert_eq!(controls[2], controls[3]);
    assert_ne!(controls[1], controls[2]);
    // Without (lockstep): said once.
    let mut e = engine();
    let mut out = Outbox::default();
    let start = Command::StartTrial {
        confirm_missing: false,
    };
    e.command(start, &[], 1_000, &mut out).unwrap();
    e.tick(10_000_000, &mut out);
    assert_eq!(out.messages().len(), 1);
}
