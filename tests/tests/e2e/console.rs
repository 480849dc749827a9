//! The experimenter's console in a real terminal (tmux): a trial, a note, an e-stop and its
//! reset, a questionnaire with an unanswered item refused, then the terminal hung up mid-trial
//! and nothing committed lost.

use std::path::Path;

use planner::Controller;
use telestudy_tests::fixtures::{auto_session, count, ok, small_protocol, sql, study, Tmux};
use telestudy_tests::harness::telestudy_bin;
use telestudy_tests::multicast_test;

/// Whether the orchestrator holding `db`'s lock has ended (the lock is free; its pid is of
/// no use inside a pid namespace whose /proc is the host's).
fn lock_free(db: &Path) -> bool {
    let mut lock = db.as_os_str().to_owned();
    lock.push(".lock");
    let f = std::fs::File::open(std::path::PathBuf::from(lock)).unwrap();
    f.try_lock_shared().is_ok()
}

#[test]
fn the_console_runs_a_trial_and_its_questionnaire_and_a_hang_up_loses_nothing() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let protocol = small_protocol(dir.path(), |p| {
            p.design.blocks = vec![Controller::Knitro];
            p.design.tasks.truncate(1);
            p.design.trials_per_task = 2;
        });
        let db = study(dir.path(), &protocol);
        let t = Tmux::start(
            dir.path(),
            120,
            40,
            &format!(
                "exec '{}' session run --db '{}' --participant P01 --sim --time-scale 4 --lcm-url '{}'",
                telestudy_bin().display(),
                db.display(),
                net.url
            ),
        );
        t.wait_for("the home screen", |s| s.contains("Enter begins"));
        t.keys(&["Enter"]);
        // The session's first picture lists the bus (until then every node shows MISSING).
        t.wait_for("every node", |s| {
            s.contains("HEARTBEAT") && s.contains("planner ok") && !s.contains("MISSING")
        });
        t.keys(&["s"]);
        t.wait_for("the trial", |s| s.contains("trial running"));
        // A note, typed in its box.
        t.keys(&["n"]);
        t.wait_for("the note box", |s| s.contains("store the note"));
        t.keys(&["-l", "cup moved"]);
        t.keys(&["Enter"]);
        // The e-stop: the arm reports its latch in its next status.
        t.keys(&["Space"]);
        t.wait_for("the latched arm", |s| {
            s.contains("E-STOP ENGAGED") && s.contains("LATCHED")
        });
        t.keys(&["R"]);
        t.wait_for("the reset question", |s| s.contains("Reset the e-stop?"));
        t.keys(&["y"]);
        t.wait_for("the released arm", |s| {
            !s.contains("LATCHED") && !s.contains("E-STOP ENGAGED")
        });
        // The experimenter calls it (unless the world already has).
        t.keys(&["y"]);
        t.wait_for("the questionnaire", |s| s.contains("questionnaire ("));
        for _ in 0..7 {
            t.keys(&["5"]);
        }
        t.keys(&["Enter"]);
        t.wait_for("the refusal", |s| s.contains("item 8 is not answered yet"));
        t.keys(&["3", "Enter"]);
        t.wait_for("the commit", |s| s.contains("1/2 committed"));
        // The second trial, then the terminal goes away.
        t.keys(&["s"]);
        t.wait_for("the second trial", |s| s.contains("trial running"));
        assert!(!lock_free(&db));
        t.kill();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while !lock_free(&db) {
            assert!(
                std::time::Instant::now() < deadline,
                "the console outlived its terminal"
            );
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        assert_eq!(
            sql(
                &db,
                "SELECT group_concat(value, '') FROM (SELECT value FROM likert_answers ORDER BY item)"
            ),
            vec!["55555553"]
        );
        assert_eq!(
            count(
                &db,
                "SELECT count(*) FROM events WHERE kind = 'note' AND detail = 'cup moved'"
            ),
            1
        );
        assert!(count(&db, "SELECT count(*) FROM messages WHERE channel = 'ESTOP'") >= 2);
        assert_eq!(
            count(
                &db,
                "SELECT count(*) FROM events WHERE kind IN ('estop', 'estop_reset')"
            ),
            2
        );
        // The hang-up stopped the session cleanly (a killed one would end as a takeover).
        assert_eq!(
            sql(&db, "SELECT end_reason FROM sessions ORDER BY id LIMIT 1"),
            vec!["quit"],
            "{:?}\n{}",
            sql(
                &db,
                "SELECT id || ' ' || mode || ' ' || coalesce(end_reason, '-') FROM sessions"
            ),
            std::fs::read_to_string(dir.path().join("study.db-rig.log")).unwrap_or_default()
        );
        // The next start resumes at the trial the hang-up interrupted.
        let done = ok(&auto_session(&db));
        assert!(done.contains("session complete"), "{done}");
        assert_eq!(
            count(
                &db,
                "SELECT count(*) FROM trial_results WHERE success IS NOT NULL"
            ),
            2
        );
        assert_eq!(count(&db, "SELECT count(*) FROM likert_answers"), 16);
        assert!(count(&db, "SELECT count(*) FROM runs WHERE state = 'aborted'") >= 1);
        assert_eq!(sql(&db, "PRAGMA integrity_check"), vec!["ok"]);
    });
}
