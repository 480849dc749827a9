//! A session's log imported into a study: refused where it came from (and for an unknown
//! session), appended to another study's session without a log of its own.

use planner::Controller;
use telestudy_tests::study::{auto_session, count, ok, refused, s, small_protocol, sql, study};

#[test]
fn an_imported_log_joins_its_session_and_is_never_imported_twice() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |p| {
        p.design.blocks = vec![Controller::Mimic];
        p.design.tasks.truncate(1);
    });
    let db = study(dir.path(), &protocol);
    ok(&auto_session(&db));
    let export = dir.path().join("session1.lcmlog");
    ok(&[
        "log",
        "export",
        "--db",
        s(&db),
        "--out",
        s(&export),
        "--session",
        "1",
    ]);
    let events = lcm::EventLogReader::open(&export).unwrap().count() as i64;
    assert!(events > 100);
    // Into the session it came from: refused, nothing changed.
    let before = count(&db, "SELECT count(*) FROM messages");
    let err = refused(&[
        "log",
        "import",
        "--db",
        s(&db),
        s(&export),
        "--session",
        "1",
    ]);
    assert!(err.contains("imported already"), "{err}");
    assert!(refused(&[
        "log",
        "import",
        "--db",
        s(&db),
        s(&export),
        "--session",
        "99"
    ])
    .contains("no session 99"));
    assert_eq!(count(&db, "SELECT count(*) FROM messages"), before);
    // Into another study's session that has no log of its own (the second start of a
    // finished participant): every event, appended.
    std::fs::create_dir_all(dir.path().join("other")).unwrap();
    let fresh = study(&dir.path().join("other"), &protocol);
    ok(&auto_session(&fresh));
    ok(&auto_session(&fresh));
    let before = count(&fresh, "SELECT count(*) FROM messages WHERE session_id = 2");
    let said = ok(&[
        "log",
        "import",
        "--db",
        s(&fresh),
        s(&export),
        "--session",
        "2",
    ]);
    assert!(
        said.contains(&format!("imported {events} messages")),
        "{said}"
    );
    assert_eq!(
        count(&fresh, "SELECT count(*) FROM messages WHERE session_id = 2"),
        before + events
    );
    // Session 2 ran no trial: everything lands between trials, and nothing else changed.
    assert_eq!(
        count(
            &fresh,
            "SELECT count(*) FROM messages WHERE session_id = 2 AND run_id IS NOT NULL"
        ),
        0
    );
    assert_eq!(sql(&fresh, "PRAGMA integrity_check"), vec!["ok"]);
}
