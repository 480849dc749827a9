//! `telestudy export --csv` and `telestudy sql` at the binary: the views streamed to files and
//! to stdout, and an export that fails (a full disk, SIGTERM) leaving nothing that looks
//! complete.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use telestudy_tests::fixtures::{ok, s, small_protocol, succeeded, telestudy};
use telestudy_tests::harness::telestudy_bin;
use telestudy_tests::reference::system_python;

const VIEWS: [&str; 5] = [
    "trial_results",
    "likert_answers",
    "rankings_long",
    "hand_samples",
    "plans",
];

/// One small simulated study for the whole file (built once, read only).
fn demo() -> &'static Path {
    static DB: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, db) = DB.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let protocol = small_protocol(dir.path(), |_| {});
        let db = dir.path().join("demo.db");
        ok(&[
            "demo",
            "--db",
            s(&db),
            "--operators",
            "1",
            "--bystanders",
            "2",
            "--seed",
            "5",
            "--protocol",
            s(&protocol),
        ]);
        (dir, db)
    });
    db
}

/// What is left in `dir`, hidden entries too.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn the_export_holds_what_sql_says_and_appears_only_whole() {
    let db = demo();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("views");
    let said = ok(&["export", "--db", s(db), "--csv", s(&out)]);
    assert!(said.contains("exported 5 views"), "{said}");
    assert_eq!(
        entries(dir.path()),
        ["views"],
        "no partial directory is left"
    );
    for view in VIEWS {
        let file = std::fs::read_to_string(out.join(format!("{view}.csv"))).unwrap();
        let q = format!("SELECT * FROM {view} ORDER BY 1, 2, 3");
        assert_eq!(file, ok(&["sql", "--db", s(db), "--csv", &q]), "{view}");
        let rows = file.lines().count() - 1;
        assert!(rows > 0, "{view}");
        assert!(said.contains(&format!("{view}.csv: {rows} rows")), "{said}");
        // The table streams too, and counts what it wrote.
        let table = ok(&["sql", "--db", s(db), &q]);
        assert!(table.ends_with(&format!("({rows} rows)\n")), "{view}");
        let json: serde_json::Value =
            serde_json::from_str(&ok(&["sql", "--db", s(db), "--json", &q])).unwrap();
        assert_eq!(json.as_array().map(Vec::len), Some(rows), "{view}");
    }
    // Every double in the CSV is the one stored (the JSON's, written by another formatter).
    let csv = std::fs::read_to_string(out.join("plans.csv")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&ok(&[
        "sql",
        "--db",
        s(db),
        "--json",
        "SELECT * FROM plans ORDER BY 1, 2, 3",
    ]))
    .unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for (line, row) in csv.lines().skip(1).zip(json.as_array().unwrap()) {
        for (cell, col) in line.split(',').zip(&header) {
            match &row[*col] {
                serde_json::Value::Number(n) if n.is_f64() => {
                    assert_eq!(cell.parse::<f64>().ok(), n.as_f64(), "{col}: {line}")
                }
                serde_json::Value::Null => assert_eq!(cell, "", "{col}"),
                v => assert_eq!(cell, v.to_string().trim_matches('"'), "{col}"),
            }
        }
    }
    // Nothing is overwritten: the second export is refused and the first one is intact.
    let again = telestudy(&["export", "--db", s(db), "--csv", s(&out)])
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
    assert_eq!(entries(dir.path()), ["views"]);
    assert_eq!(entries(&out).len(), 5);
}

#[test]
fn a_reader_that_stops_reading_ends_sql_quietly() {
    let db = demo();
    for format in ["--csv", "--json", "--table"] {
        let mut args = vec!["sql", "--db", s(db)];
        if format != "--table" {
            args.push(format);
        }
        args.push("SELECT * FROM hand_samples");
        let mut child = telestudy(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdout = child.stdout.take().unwrap();
        let mut first = [0u8; 64];
        std::io::Read::read_exact(&mut stdout, &mut first).unwrap();
        drop(stdout);
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "{format}: {}", out.status);
        assert_eq!(String::from_utf8_lossy(&out.stderr), "", "{format}");
    }
}

/// How to get a private mount namespace here (as root, or as a user namespace's root).
fn unshare_mount() -> &'static [&'static str] {
    static PROBE: OnceLock<&'static [&'static str]> = OnceLock::new();
    PROBE.get_or_init(|| {
        let candidates: [&'static [&'static str]; 2] =
            [&["--mount"], &["--user", "--map-root-user", "--mount"]];
        candidates
            .into_iter()
            .find(|args| {
                Command::new("unshare")
                    .args(*args)
                    .args(["sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .status()
                    .is_ok_and(|s| s.success())
            })
            .expect("this test needs a private mount namespace (`unshare --mount`, as root or in a user namespace)")
    })
}

#[test]
fn a_full_disk_leaves_no_export_and_says_why() {
    let db = demo();
    let mnt = tempfile::tempdir().unwrap();
    // A 256 KiB file system in a namespace of its own: the views (megabytes) cannot fit.
    let script = r#"mount -t tmpfs -o size=256k tmpfs "$0" || exit 99
"$1" export --db "$2" --csv "$0/views"
echo "code=$?"
ls -A "$0""#;
    let out = Command::new("unshare")
        .args(unshare_mount())
        .args(["sh", "-c", script])
        .args([s(mnt.path()), s(&telestudy_bin()), s(db)])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let mut lines = stdout.lines();
    assert_eq!(lines.next(), Some("code=1"), "{stdout}\n{stderr}");
    assert_eq!(
        lines.next(),
        None,
        "the file system must be empty: {stdout}"
    );
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(stderr.contains("nothing was left at"), "{stderr}");
}

#[test]
fn sigterm_in_the_middle_of_an_export_leaves_no_export_and_says_why() {
    let db = demo();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("views");
    let script = telestudy_tests::harness::workspace_root().join("tests/py/sigterm_export.py");
    let run = succeeded(
        Command::new(system_python())
            .arg(&script)
            .args([s(&telestudy_bin()), s(db), s(&out)])
            .stdin(Stdio::null()),
    );
    let r: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let stderr = r["stderr"].as_str().unwrap();
    assert_eq!(r["code"], 1, "{r}");
    assert!(stderr.contains("stopped by SIGTERM"), "{stderr}");
    assert!(stderr.contains("nothing was left at"), "{stderr}");
    assert!(!r["stdout"].as_str().unwrap().contains("exported"), "{r}");
    assert_eq!(entries(dir.path()), Vec::<String>::new(), "{stderr}");
}
