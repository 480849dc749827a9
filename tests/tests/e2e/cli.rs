//! The command line's manners: bad input gets a clear error, a non-zero exit and changes
//! nothing; a reader that stops reading (`telestudy … | head`) ends the output quietly.

use std::path::Path;
use std::process::Stdio;

use telestudy_tests::fixtures::{
    auto_session, ok, refused, s, small_protocol, sql, study, telestudy,
};

/// Every table's rows, in a fixed order: what "nothing changed" compares.
fn dump(db: &Path) -> String {
    let tables = sql(
        db,
        "SELECT name FROM sqlite_schema WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name",
    );
    tables
        .iter()
        .map(|t| {
            format!(
                "{t}\n{}\n",
                sql(db, &format!("SELECT * FROM \"{t}\" ORDER BY 1")).join("\n")
            )
        })
        .collect()
}

#[test]
fn a_reader_that_stops_reading_ends_the_output_quietly() {
    // `telestudy schedule … | head`: the pipe is closed before the first line is written.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = telestudy(&["schedule", "--participants", "3"])
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", out.status);
    assert_eq!(String::from_utf8_lossy(&out.stderr), "");
}

#[test]
fn bad_input_gets_a_clear_error_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |_| {});
    let db = study(dir.path(), &protocol);
    let before = dump(&db);
    // An unknown participant.
    let err = refused(&[
        "session",
        "run",
        "--db",
        s(&db),
        "--participant",
        "P99",
        "--sim",
        "--lockstep",
        "--auto",
    ]);
    assert!(err.contains("no participant P99"), "{err}");
    // A scaled session against a rig elsewhere, without the rig's epoch.
    let err = refused(&[
        "session",
        "run",
        "--db",
        s(&db),
        "--participant",
        "P01",
        "--sim",
        "--remote",
        "--auto",
        "--time-scale",
        "4",
    ]);
    assert!(err.contains("--time-epoch"), "{err}");
    // A code that is taken.
    let err = refused(&[
        "participant",
        "add",
        "--db",
        s(&db),
        "--role",
        "operator",
        "--code",
        "P01",
    ]);
    assert!(err.contains("P01"), "{err}");
    // SQL that would write.
    for q in [
        "DELETE FROM participants",
        "DROP TABLE messages",
        "UPDATE runs SET outcome = 'success'",
    ] {
        let err = refused(&["sql", "--db", s(&db), q]);
        assert!(err.contains("read-only"), "{q}: {err}");
    }
    // A malformed protocol names the key and the reason, and nothing is created.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&protocol)
            .unwrap()
            .replace("max_attempts = 4", "max_attempts = -2"),
    )
    .unwrap();
    let other = dir.path().join("other.db");
    let err = refused(&["init", "--db", s(&other), "--protocol", s(&bad)]);
    assert!(err.contains("max_attempts"), "{err}");
    assert!(!other.exists());
    let err = refused(&["init", "--db", s(&db), "--protocol", s(&bad)]);
    assert!(err.contains("max_attempts"), "{err}");
    assert_eq!(dump(&db), before);
    // A key file that binds an unknown command, or one key twice.
    for (text, says) in [
        ("[keys]\nlaunch = \"l\"\n", "no such command"),
        ("[keys]\nstart = \"q\"\n", "bound to both"),
    ] {
        let keys = dir.path().join("keys.toml");
        std::fs::write(&keys, text).unwrap();
        // The console's session (no --auto), with the key file.
        let mut args = auto_session(&db)[..8].to_vec();
        args.extend(["--keys", s(&keys)]);
        let err = refused(&args);
        assert!(err.contains(says), "{text}: {err}");
    }
    assert_eq!(dump(&db), before);
    // The replay view without a terminal; replay commands that are not ones (refused by clap).
    let err = refused(&["replay", "--db", s(&db), "--trial", "1", "--tui"]);
    assert!(err.contains("needs a terminal"), "{err}");
    let err = refused(&["replay", "--db", s(&db), "--trial", "1", "--keys", "k.toml"]);
    assert!(err.contains("--tui"), "{err}");
    let err = refused(&["report", "--db", s(&db), "--format", "xml"]);
    assert!(err.contains("markdown") && err.contains("csv"), "{err}");
    assert_eq!(dump(&db), before);
    // A database that is not ours: a file of text, and another program's SQLite database.
    let text = dir.path().join("notes.db");
    std::fs::write(&text, "participant notes, not a database\n").unwrap();
    let foreign = dir.path().join("foreign.db");
    {
        let other = dir.path().join("other-study.db");
        ok(&["init", "--db", s(&other)]);
        // The same file format with another application id is another program's database.
        let mut bytes = std::fs::read(&other).unwrap();
        bytes[68..72].copy_from_slice(&0x1234_5678u32.to_be_bytes());
        std::fs::write(&foreign, bytes).unwrap();
    }
    for f in [&text, &foreign] {
        let bytes = std::fs::read(f).unwrap();
        for args in [
            vec!["participant", "list", "--db", s(f)],
            vec!["participant", "add", "--db", s(f), "--role", "operator"],
            vec!["init", "--db", s(f)],
            vec![
                "demo",
                "--db",
                s(f),
                "--operators",
                "1",
                "--bystanders",
                "0",
            ],
        ] {
            let err = refused(&args);
            assert!(err.contains("not a telestudy database"), "{args:?}: {err}");
        }
        assert_eq!(
            std::fs::read(f).unwrap(),
            bytes,
            "{} untouched",
            f.display()
        );
    }
    assert_eq!(dump(&db), before);
}
