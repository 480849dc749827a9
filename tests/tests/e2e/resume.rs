//! Resuming a study: an orchestrator killed with SIGKILL at random moments (nothing committed is
//! lost or doubled), and the single-orchestrator lock (a second one is refused, a dead one's
//! database taken over).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, ChildStdout, Stdio};

use rig::random::SplitMix64;
use telestudy_tests::fixtures::{
    auto_session, console_session, count, ok, refused, run, s, small_protocol, sql, study,
    telestudy,
};
use telestudy_tests::harness::Children;

/// Reads progress lines of a session until `n` have been read (or the session ended).
fn read_lines(out: &mut BufReader<ChildStdout>, n: usize, lines: &mut Vec<String>) -> bool {
    for _ in 0..n {
        let mut l = String::new();
        if out.read_line(&mut l).unwrap() == 0 {
            return false;
        }
        lines.push(l.trim_end().to_owned());
    }
    true
}

/// P01's headless lockstep session, its progress lines piped.
fn lockstep_session(db: &Path) -> Child {
    telestudy(&auto_session(db))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn an_orchestrator_killed_at_random_moments_loses_and_doubles_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |p| p.design.trials_per_task = 2);
    let db = study(dir.path(), &protocol);
    let planned = count(&db, "SELECT count(*) FROM trials");
    assert_eq!(planned, 18);
    let mut rng = SplitMix64::new(7);
    let committed_q =
        "SELECT trial_id, outcome, attempts, completion_s FROM trial_results ORDER BY trial_id";
    let answers_q = "SELECT trial_id, item, value FROM likert_answers ORDER BY trial_id, item";
    let (mut committed, mut answers) = (Vec::new(), Vec::new());
    let mut kills = 0;
    let mut killed_questionnaire = false;
    loop {
        let mut child = lockstep_session(&db);
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut lines = Vec::new();
        // The first kill lands in a questionnaire; later ones anywhere (even before the
        // first line: while the database opens); the last run finishes.
        let finished = if kills < 10 {
            let ended = if killed_questionnaire {
                read_lines(&mut out, (rng.next_u64() % 7) as usize, &mut lines)
            } else {
                let mut more = true;
                while more && !lines.last().is_some_and(|l| l.contains(" after ")) {
                    more = read_lines(&mut out, 1, &mut lines);
                }
                killed_questionnaire = more;
                more
            };
            if ended {
                child.kill().unwrap();
                kills += 1;
            }
            child.wait().unwrap();
            !ended
        } else {
            read_lines(&mut out, usize::MAX, &mut lines);
            assert!(child.wait().unwrap().success(), "{lines:?}");
            true
        };
        // What was committed stays committed, unchanged.
        let (c, a) = (sql(&db, committed_q), sql(&db, answers_q));
        assert!(c.starts_with(&committed), "committed trials changed");
        assert!(a.starts_with(&answers), "committed answers changed");
        (committed, answers) = (c, a);
        if finished {
            break;
        }
    }
    assert!(kills >= 5, "{kills} kills");
    assert_eq!(sql(&db, "PRAGMA integrity_check"), ["ok"]);
    assert_eq!(committed.len() as i64, planned, "every trial committed");
    assert_eq!(
        count(
            &db,
            "SELECT count(DISTINCT trial_id) FROM runs WHERE state = 'committed'"
        ),
        planned,
        "once each"
    );
    assert_eq!(answers.len() as i64, planned * 8);
    let aborted = count(&db, "SELECT count(*) FROM runs WHERE state = 'aborted'");
    assert!(
        aborted >= 1,
        "the interrupted trials are recorded as aborted"
    );
    assert!(
        count(
            &db,
            "SELECT count(*) FROM runs r WHERE r.state = 'aborted' \
             AND EXISTS (SELECT 1 FROM messages m WHERE m.run_id = r.id)"
        ) >= 1,
        "with their messages"
    );
    let _ = run(&["session", "status", "--db", s(&db)]);
}

#[test]
fn a_second_orchestrator_is_refused_and_a_dead_one_is_taken_over() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |_| {});
    let db = study(dir.path(), &protocol);
    let mut kids = Children::new();
    // A console session waits for the experimenter on stdin.
    let first = kids.spawn("first", &mut console_session(&db));
    let mut out = BufReader::new(first.stdout.take().unwrap());
    // Its first word about the rig: it holds the database.
    let mut line = String::new();
    while !line.starts_with("rig: ") {
        line.clear();
        assert!(
            out.read_line(&mut line).unwrap() > 0,
            "the first session ended"
        );
    }
    let err = refused(&auto_session(&db));
    assert!(err.contains("another orchestrator is using"), "{err}");
    first.kill().unwrap();
    first.wait().unwrap();
    let done = ok(&auto_session(&db));
    assert!(done.contains("session complete"), "{done}");
}
