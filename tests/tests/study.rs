//! The study, end to end, through the `telestudy` binary and real SQLite files: a live
//! simulated session over multicast (every message the nodes say they published is in the
//! log), an orchestrator killed with SIGKILL at random moments (nothing committed is lost or
//! doubled), the single-orchestrator lock and its takeover, bad input (a clear error, a
//! non-zero exit, nothing changed), and a demo that gives the same study for the same seed.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Output, Stdio};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::HeartbeatT;
use orchestrator::protocol::Protocol;
use planner::Controller;
use rig::random::SplitMix64;
use telestudy_tests::harness::{telestudy_bin, Children};
use telestudy_tests::multicast_test;

fn telestudy(args: &[&str]) -> Command {
    let mut c = Command::new(telestudy_bin());
    c.args(args)
        .env_remove("TELESTUDY_DB")
        .env_remove("LCM_DEFAULT_URL")
        .stdin(Stdio::null());
    c
}

fn run(args: &[&str]) -> Output {
    telestudy(args).output().expect("run telestudy")
}

/// Runs `args`, which must succeed; their stdout.
fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "telestudy {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `args`, which must fail; their stderr.
fn refused(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        !out.status.success(),
        "telestudy {args:?} should have failed:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stderr).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `telestudy sql --csv`: rows of comma-separated cells (header dropped).
fn sql(db: &Path, query: &str) -> Vec<String> {
    ok(&["sql", "--db", s(db), "--csv", query])
        .lines()
        .skip(1)
        .map(str::to_owned)
        .collect()
}

fn count(db: &Path, query: &str) -> i64 {
    let rows = sql(db, query);
    assert_eq!(rows.len(), 1, "{query}: {rows:?}");
    rows[0]
        .parse()
        .unwrap_or_else(|_| panic!("{query}: {rows:?}"))
}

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

/// A small protocol (every controller once per task, no training) written to `dir`.
fn small_protocol(dir: &Path, edit: impl FnOnce(&mut Protocol)) -> PathBuf {
    let mut p = Protocol::paper();
    p.design.blocks = vec![Controller::Mimic, Controller::Knitro, Controller::Intent];
    p.design.trials_per_task = 1;
    p.design.training_per_task = 0;
    p.bystanders.sets_per_task = 1;
    p.bystanders.evaluators = 2;
    edit(&mut p);
    let f = dir.join("protocol.toml");
    std::fs::write(&f, p.to_toml()).unwrap();
    f
}

/// A study with `protocol` and the operator P01.
fn study(dir: &Path, protocol: &Path) -> PathBuf {
    let db = dir.join("study.db");
    ok(&["init", "--db", s(&db), "--protocol", s(protocol)]);
    ok(&[
        "participant",
        "add",
        "--db",
        s(&db),
        "--role",
        "operator",
        "--code",
        "P01",
    ]);
    db
}

/// The node that publishes `channel` (heartbeats carry their node's name).
fn publisher(channel: &str, data: &[u8]) -> Option<String> {
    Some(
        match channel {
            c if c == channels::HAND_POSE => "tracker",
            c if c == channels::GRASP_PLAN || c == channels::MICO_COMMAND => "planner",
            c if c == channels::MICO_STATUS => "mico",
            c if c == channels::WORLD_STATE => "world",
            c if c == channels::HEARTBEAT => return HeartbeatT::decode(data).ok().map(|h| h.node),
            _ => return None,
        }
        .to_owned(),
    )
}

/// Not a telestudy channel: the test's own probe of lcm-logger.
const MARKER: &str = "TEST_MARKER";

fn unhex(h: &str) -> Vec<u8> {
    (0..h.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn a_live_simulated_session_records_every_trial_answer_and_published_message() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let protocol = small_protocol(dir.path(), |p| {
            p.design.blocks = vec![Controller::Knitro];
        });
        let db = study(dir.path(), &protocol);
        // lcm-logger on the same bus, listening before the session starts: a marker it has
        // written proves it.
        let mut kids = Children::new();
        let reference = dir.path().join("lcm-logger.lcmlog");
        // The same socket buffer as the orchestrator's, so the reference hears as much.
        let logger_url = orchestrator::session::listening_url(
            Some(&lcm::Url::parse(&net.url).unwrap()),
            orchestrator::session::RECV_BUF_SIZE,
        )
        .unwrap();
        kids.spawn(
            "lcm-logger",
            Command::new("lcm-logger")
                .arg(format!("--lcm-url={}", logger_url.as_str()))
                .args(["--quiet", "--flush-interval=10"])
                .arg(&reference)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::inherit()),
        );
        let bus = lcm::Lcm::new(Some(&net.url)).unwrap();
        let give_up = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while !std::fs::metadata(&reference).is_ok_and(|m| m.len() > 0) {
            assert!(
                std::time::Instant::now() < give_up,
                "lcm-logger never wrote"
            );
            bus.publish_raw(MARKER, b"listening?").unwrap();
            bus.handle_timeout(std::time::Duration::from_millis(20))
                .unwrap();
        }
        let out = telestudy(&[
            "session",
            "run",
            "--db",
            s(&db),
            "--participant",
            "P01",
            "--sim",
            "--auto",
            "--time-scale",
            "4",
            "--lcm-url",
            &net.url,
        ])
        .output()
        .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("session complete"), "{stdout}");
        // Three trials, each with its eight answers on the scale.
        assert_eq!(count(&db, "SELECT count(*) FROM trial_results"), 3);
        assert_eq!(
            count(
                &db,
                "SELECT count(*) FROM likert_answers WHERE value BETWEEN 1 AND 7"
            ),
            24
        );
        assert_eq!(
            count(&db, "SELECT count(*) FROM log_stats WHERE dropped = 0"),
            1
        );
        // Every message a node reported in its last heartbeat (its farewell) is in the log,
        // before that heartbeat: its data messages and its earlier heartbeats.
        let mut seen: BTreeMap<String, i64> = BTreeMap::new();
        let mut last: BTreeMap<String, (i64, HeartbeatT)> = BTreeMap::new();
        // In the order they were received (message ids are assigned in that order).
        for row in sql(
            &db,
            "SELECT channel, hex(payload) FROM messages ORDER BY id",
        ) {
            let (channel, hex) = row.split_once(',').unwrap();
            let data = unhex(hex);
            let Some(node) = publisher(channel, &data) else {
                continue;
            };
            if channel == channels::HEARTBEAT {
                let h = HeartbeatT::decode(&data).unwrap();
                // What this heartbeat counts was published before it.
                last.insert(node.clone(), (*seen.get(&node).unwrap_or(&0), h));
            }
            *seen.entry(node).or_default() += 1;
        }
        // The log exported from the database is, byte for byte, what lcm-logger recorded from
        // the same bus, each publisher's messages in the same order (two sockets may interleave
        // different senders differently).
        let export = dir.path().join("export.lcmlog");
        ok(&[
            "log",
            "export",
            "--db",
            s(&db),
            "--session",
            "1",
            "--out",
            s(&export),
        ]);
        kids.interrupt("lcm-logger");
        let streams = |f: &Path| -> BTreeMap<String, Vec<Vec<u8>>> {
            let mut by_sender: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
            lcm::EventLogReader::open(f)
                .unwrap()
                // liblcm's start-up probe, which every process sends itself before it can
                // subscribe: the orchestrator cannot hear its own.
                .filter(|e| e.channel != MARKER && e.channel != "LCM_SELF_TEST")
                .for_each(|e| {
                    let sender = publisher(&e.channel, &e.data).unwrap_or_default();
                    by_sender
                        .entry(format!("{} {sender}", e.channel))
                        .or_default()
                        .push(e.data);
                });
            by_sender
        };
        let (ours, theirs) = (streams(&export), streams(&reference));
        let total = |m: &BTreeMap<String, Vec<Vec<u8>>>| m.values().map(Vec::len).sum::<usize>();
        assert_eq!(
            total(&ours) as i64,
            count(
                &db,
                "SELECT count(*) FROM messages WHERE channel != 'LCM_SELF_TEST'"
            )
        );
        assert_eq!(
            ours.keys().collect::<Vec<_>>(),
            theirs.keys().collect::<Vec<_>>()
        );
        for (k, v) in &ours {
            assert_eq!(v.len(), theirs[k].len(), "{k}: as many as lcm-logger");
            assert!(v == &theirs[k], "{k}: the same bytes in the same order");
        }
        for node in ["tracker", "planner", "mico", "world"] {
            let (logged_before, h) = last
                .get(node)
                .unwrap_or_else(|| panic!("no heartbeat of {node} in the log"));
            assert_eq!(
                h.state,
                HeartbeatT::STATE_STOPPING,
                "{node}: its farewell is logged"
            );
            assert!(h.messages_out > 0, "{node}");
            assert_eq!(
                *logged_before, h.messages_out,
                "{node}: published {} before its farewell, {} of them logged",
                h.messages_out, logged_before
            );
        }
    });
}

/// P01's session on the lockstep rig, headless.
fn auto_session(db: &Path) -> [&str; 9] {
    [
        "session",
        "run",
        "--db",
        s(db),
        "--participant",
        "P01",
        "--sim",
        "--lockstep",
        "--auto",
    ]
}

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

/// P01's session on the lockstep rig, driven from its console (stdin), its lines on stdout.
fn console_session(db: &Path) -> Command {
    let mut c = telestudy(&[
        "session",
        "run",
        "--db",
        s(db),
        "--participant",
        "P01",
        "--sim",
        "--lockstep",
    ]);
    c.stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    c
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

#[test]
fn an_out_of_range_answer_is_refused_and_the_right_one_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |p| {
        p.design.blocks = vec![Controller::Mimic];
        p.design.tasks.truncate(1);
    });
    let db = study(dir.path(), &protocol);
    let mut kids = Children::new();
    let child = kids.spawn("console", &mut console_session(&db));
    let mut stdin = child.stdin.take().unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut until = |what: &str| {
        let mut l = String::new();
        loop {
            l.clear();
            assert!(out.read_line(&mut l).unwrap() > 0, "ended before {what}");
            if l.contains(what) {
                return l.clone();
            }
        }
    };
    until("rig: every required node is present");
    writeln!(stdin, "start").unwrap();
    until(" after ");
    writeln!(stdin, "answer 1 2 3 4 5 6 7 8").unwrap();
    let why = until("refused");
    assert!(
        why.contains("1 … 7") || why.contains("1..7") || why.contains("range"),
        "{why}"
    );
    writeln!(stdin, "answer 1 2 3").unwrap();
    until("refused");
    writeln!(stdin, "answer 7 6 5 4 3 2 1 1").unwrap();
    until("committed");
    drop(stdin);
    let output = kids.wait("console");
    assert!(output.status.success());
    assert_eq!(
        sql(
            &db,
            "SELECT group_concat(value, ' ') FROM (SELECT value FROM likert_answers ORDER BY item)"
        ),
        ["7 6 5 4 3 2 1 1"]
    );
}

#[test]
fn the_same_seed_gives_the_same_study() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |_| {});
    let export = |name: &str, seed: &str| -> BTreeMap<String, Vec<u8>> {
        let db = dir.path().join(format!("{name}.db"));
        ok(&[
            "demo",
            "--db",
            s(&db),
            "--operators",
            "1",
            "--bystanders",
            "2",
            "--seed",
            seed,
            "--protocol",
            s(&protocol),
        ]);
        let csv = dir.path().join(name);
        ok(&["export", "--db", s(&db), "--csv", s(&csv)]);
        std::fs::read_dir(&csv)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect()
    };
    let a = export("a", "3");
    let b = export("b", "3");
    for view in [
        "trial_results",
        "likert_answers",
        "rankings_long",
        "hand_samples",
        "plans",
    ] {
        let f = format!("{view}.csv");
        let rows = a.get(&f).map(|v| v.split(|c| *c == b'\n').count());
        assert!(rows.is_some_and(|n| n > 2), "{f}: {rows:?}");
    }
    assert_eq!(a, b, "the same seed, the same views");
    assert_ne!(a, export("c", "4"), "another seed, another study");
}

/// A private tmux server with one pane: the experimenter's terminal.
struct Tmux {
    socket: String,
    dir: PathBuf,
}

impl Tmux {
    fn cmd(&self) -> Command {
        let mut c = Command::new("tmux");
        c.env("TMUX_TMPDIR", &self.dir)
            .env("TERM", "xterm-256color")
            .env_remove("TMUX")
            .args(["-L", &self.socket, "-f", "/dev/null"]);
        c
    }

    /// Starts `shell` (a `sh -c` line) in a `width`×`height` pane.
    fn start(dir: &Path, width: u16, height: u16, shell: &str) -> Tmux {
        let t = Tmux {
            socket: format!("telestudy-{}", std::process::id()),
            dir: dir.to_owned(),
        };
        let st = t
            .cmd()
            .args(["new-session", "-d", "-s", "main", "-x"])
            .arg(width.to_string())
            .arg("-y")
            .arg(height.to_string())
            .args(["sh", "-c", shell])
            .status()
            .unwrap();
        assert!(st.success(), "tmux new-session: {st}");
        t
    }

    fn keys(&self, keys: &[&str]) {
        let st = self
            .cmd()
            .args(["send-keys", "-t", "main"])
            .args(keys)
            .status()
            .unwrap();
        assert!(st.success(), "send-keys {keys:?}");
    }

    fn screen(&self) -> String {
        let out = self
            .cmd()
            .args(["capture-pane", "-p", "-t", "main"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Polls the screen until `ok` holds (a two-minute bound turns a hang into a failure).
    fn wait_for(&self, what: &str, ok: impl Fn(&str) -> bool) -> String {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
        loop {
            let s = self.screen();
            if ok(&s) {
                return s;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "waited for {what}; the screen:\n{s}"
            );
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }

    fn kill(&self) {
        let _ = self.cmd().arg("kill-server").stderr(Stdio::null()).status();
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        self.kill();
    }
}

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

#[test]
fn the_report_is_scipys_from_the_views_alone_and_every_trial_replans_as_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |p| {
        p.design.trials_per_task = 3;
        p.bystanders.sets_per_task = 3;
    });
    let db = dir.path().join("study.db");
    ok(&[
        "demo",
        "--db",
        s(&db),
        "--operators",
        "3",
        "--bystanders",
        "4",
        "--protocol",
        s(&protocol),
    ]);
    let python = telestudy_tests::harness::workspace_root().join("bench/.venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: scripts/setup.sh test creates it",
        python.display()
    );
    let check = telestudy_tests::harness::workspace_root().join("tests/py/report_check.py");
    for (flag, sided) in [(None, "two"), (Some("--one-sided"), "one")] {
        let mut args = vec!["report", "--db", s(&db), "--format", "json"];
        args.extend(flag);
        let json = dir.path().join(format!("report-{sided}.json"));
        std::fs::write(&json, ok(&args)).unwrap();
        let out = Command::new(&python)
            .arg(&check)
            .arg(&db)
            .arg(&json)
            .arg(sided)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{said}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // The check really compared numbers (and the small study leaves some cells without).
        let n: usize = said
            .split_whitespace()
            .nth(1)
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        assert!(n > 100, "{said}");
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for key in [
            "success",
            "success_tests",
            "time",
            "time_tests",
            "likert",
            "likert_tests",
            "rankings",
            "ranking_tests",
            "divergence",
        ] {
            assert!(
                report[key].as_array().is_some_and(|a| !a.is_empty()),
                "{key}"
            );
        }
    }
    // --paper: the published values beside ours, in the right rows.
    let with_paper: serde_json::Value = serde_json::from_str(&ok(&[
        "report",
        "--db",
        s(&db),
        "--format",
        "json",
        "--paper",
    ]))
    .unwrap();
    let row = |key: &str, f: &dyn Fn(&serde_json::Value) -> bool| {
        with_paper[key]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| f(r))
            .cloned()
            .unwrap()
    };
    let all_mimic = row("success", &|r| {
        r["task"] == "all" && r["controller"] == "mimic"
    });
    assert_eq!(
        [
            &all_mimic["paper_laplace"],
            &all_mimic["paper_ci_low"],
            &all_mimic["paper_ci_high"]
        ],
        [0.588, 0.516, 0.658]
            .map(|v| serde_json::json!(v))
            .each_ref()
    );
    let mk = row("success_tests", &|r| {
        r["task"] == "all" && r["a"] == "mimic" && r["b"] == "knitro"
    });
    assert_eq!(mk["paper_p"], serde_json::json!(0.002));
    let intent_handover = row("time", &|r| {
        r["subject"] == "handover" && r["controller"] == "intent"
    });
    assert_eq!(
        [
            &intent_handover["paper_mean"],
            &intent_handover["paper_ci_low"],
            &intent_handover["paper_ci_high"]
        ],
        [20.01, 17.0, 23.55]
            .map(|v| serde_json::json!(v))
            .each_ref()
    );
    // The CSV and Markdown forms carry the same records: every field of every JSON record,
    // the numbers exactly (Python's csv and float read them back).
    let json_path = dir.path().join("report-two.json");
    let csv_path = dir.path().join("report.csv");
    std::fs::write(
        &csv_path,
        ok(&["report", "--db", s(&db), "--format", "csv"]),
    )
    .unwrap();
    let said = telestudy_tests::reference::run(
        Command::new(&python)
            .args(["-c", PY_SAME_RECORDS])
            .arg(&json_path)
            .arg(&csv_path),
        "",
    );
    assert!(said.starts_with("same "), "{said}");
    let md = ok(&["report", "--db", s(&db), "--format", "markdown"]);
    // What each item asked, under the Likert table (from the frozen protocol).
    assert!(
        md.contains("- `q1`: I felt in control of the robot.\n"),
        "{md}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    for (key, rows) in json.as_object().unwrap() {
        let at = md
            .find(&format!("`{key}`"))
            .unwrap_or_else(|| panic!("{key}: {md}"));
        // The heading, the key, a blank line, the header and rule, then one line per record.
        let table: Vec<&str> = md[at..]
            .lines()
            .skip(2)
            .take_while(|l| l.starts_with('|'))
            .collect();
        assert_eq!(table.len(), 2 + rows.as_array().unwrap().len(), "{key}");
    }
    let lsd = row("ranking_tests", &|r| {
        r["subject"] == "preference"
            && r["task"] == "handover"
            && r["test"] == "fisher lsd on rank sums"
            && r["a"] == "mimic"
            && r["b"] == "knitro"
    });
    assert_eq!(lsd["paper_p"], serde_json::json!(4.18e-2));
    let kl = row("divergence", &|r| {
        r["scope"] == "overall" && r["hand_p"] == "hand5" && r["hand_q"] == "human"
    });
    assert_eq!(kl["paper_kl"], serde_json::json!(14.14));
    // The figures: every one a PNG, into a new directory only.
    let plots = dir.path().join("plots");
    ok(&["report", "--db", s(&db), "--plots", s(&plots)]);
    let mut pngs: Vec<String> = std::fs::read_dir(&plots)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    pngs.sort();
    assert_eq!(pngs.len(), 3 + 3 * 4, "{pngs:?}");
    // Numbered as in the paper: task completion 10-11, following 12-13, preference 14-15.
    for f in [
        "fig07_success.png",
        "fig10_task_completion_all.png",
        "fig11_task_completion_use.png",
        "fig12_following_all.png",
        "fig13_following_handover.png",
        "fig15_preference_transfer.png",
    ] {
        assert!(pngs.iter().any(|p| p == f), "{f}: {pngs:?}");
    }
    for f in &pngs {
        let bytes = std::fs::read(plots.join(f)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 5_000,
            "{f}"
        );
    }
    let err = refused(&["report", "--db", s(&db), "--plots", s(&plots)]);
    assert!(err.contains("must not exist"), "{err}");
    // record == re-plan: every committed trial's HAND_POSE stream, planned again with its
    // recorded controller and gain, gives every recorded plan (all but time, seq, solve time).
    let trials = sql(&db, "SELECT trial_id FROM trial_results ORDER BY trial_id");
    assert_eq!(trials.len(), 3 * 27);
    for t in &trials {
        let out = ok(&["replay", "--db", s(&db), "--trial", t, "--replan"]);
        let line = out
            .lines()
            .find(|l| l.contains("frames re-planned"))
            .unwrap_or("");
        let n: Vec<usize> = line
            .split(|c: char| !c.is_ascii_digit())
            .filter_map(|w| w.parse().ok())
            .collect();
        // run R: N frames re-planned, N with a recorded plan, N identical to it
        assert!(
            n.len() == 4 && n[1] > 0 && n[1] == n[2] && n[2] == n[3],
            "trial {t}: {out}"
        );
    }
    // Another controller gives other plans.
    let other = ok(&[
        "replay",
        "--db",
        s(&db),
        "--trial",
        &trials[0],
        "--controller",
        "intent",
    ]);
    assert!(other.contains("frames re-planned"), "{other}");
}

/// What is heard on `url` while `publisher` runs, in arrival order (liblcm's start-up probe of
/// the publishing process left out): the socket holds what was sent once the publisher has
/// exited, and is drained then.
fn hear(url: &str, publisher: &mut Command) -> Vec<(String, Vec<u8>)> {
    let (ready_tx, ready) = std::sync::mpsc::channel();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let heard = listen(url.to_string(), ready_tx, std::sync::Arc::clone(&stop));
    ready.recv().unwrap();
    let st = publisher.status().unwrap();
    assert!(st.success(), "{publisher:?}");
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    heard.join().unwrap()
}

/// A one-task KNITRO study whose operator's session ran: the database, its first trial
/// (`trial_results.trial_id`) and that trial's log as `log export --trial` writes it.
fn one_trial_study(dir: &Path) -> (PathBuf, String, PathBuf) {
    let protocol = small_protocol(dir, |p| {
        p.design.blocks = vec![Controller::Knitro];
        p.design.tasks.truncate(1);
    });
    let db = study(dir, &protocol);
    ok(&auto_session(&db));
    let trial = sql(&db, "SELECT trial_id FROM trial_results LIMIT 1")[0].clone();
    let export = dir.join("trial.lcmlog");
    ok(&[
        "log",
        "export",
        "--db",
        s(&db),
        "--out",
        s(&export),
        "--trial",
        &trial,
    ]);
    (db, trial, export)
}

/// An LCM log's events: (channel, bytes), in order.
fn events(log: &Path) -> Vec<(String, Vec<u8>)> {
    lcm::EventLogReader::open(log)
        .unwrap()
        .map(|e| (e.channel, e.data))
        .collect()
}

/// Compares the report's JSON (argv 1) with its CSV (argv 2): the same records in the same
/// order, every field equal (null = empty, numbers as floats, exactly); prints "same N".
const PY_SAME_RECORDS: &str = r#"
import csv, json, sys
report = json.load(open(sys.argv[1]))
rows = list(csv.DictReader(open(sys.argv[2], newline="")))
expected = [(key, r) for key, records in report.items() for r in records]
assert len(rows) == len(expected), (len(rows), len(expected))
for row, (key, record) in zip(rows, expected):
    assert row.pop("table") == key, (row, key)
    for field, v in record.items():
        got = row.pop(field)
        if v is None:
            assert got == "", (key, field, got)
        elif isinstance(v, str):
            assert got == v, (key, field, got, v)
        else:
            assert float(got) == float(v), (key, field, got, v)
    assert all(v == "" for v in row.values()), (key, row)
print("same", len(rows))
"#;

/// Reads an LCM log with Python's lcm and decodes each event with lcm-gen's class for its
/// channel (arguments: the log, then CHANNEL=package.type_t); prints how many.
const PY_DECODE: &str = r#"
import importlib, sys, lcm
types = {}
for arg in sys.argv[2:]:
    channel, name = arg.split("=")
    package, cls = name.rsplit(".", 1)
    types[channel] = getattr(importlib.import_module(package), cls)
n = 0
for e in lcm.EventLog(sys.argv[1], "r"):
    types[e.channel].decode(e.data)
    n += 1
print(n)
"#;

#[test]
fn a_replayed_trial_is_its_log_byte_for_byte_and_the_exported_log_plays_in_lcm_tools() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let (db, trial, export) = one_trial_study(dir.path());
        let logged = events(&export);
        assert!(logged.len() > 100, "{}", logged.len());
        // By the run's id: the same log (the trial's committed run).
        let run = sql(
            &db,
            &format!("SELECT id FROM runs WHERE trial_id = {trial} AND state = 'committed'"),
        )[0]
        .clone();
        let by_run = dir.path().join("run.lcmlog");
        ok(&[
            "log",
            "export",
            "--db",
            s(&db),
            "--out",
            s(&by_run),
            "--run",
            &run,
        ]);
        assert_eq!(
            std::fs::read(&by_run).unwrap(),
            std::fs::read(&export).unwrap()
        );
        let none = dir.path().join("none.lcmlog");
        let err = refused(&[
            "log",
            "export",
            "--db",
            s(&db),
            "--out",
            s(&none),
            "--trial",
            "999999",
        ]);
        assert!(err.contains("no committed run") && !none.exists(), "{err}");
        let heard = |extra: &[&str]| -> Vec<(String, Vec<u8>)> {
            let mut args = vec![
                "replay",
                "--db",
                s(&db),
                "--trial",
                &trial,
                "--lcm-url",
                &net.url,
            ];
            args.extend(extra);
            hear(&net.url, telestudy(&args).stdout(Stdio::null()))
        };
        // Every message in the stored order, the stored bytes (at 20 times the recorded speed:
        // `--max`, or a listener starved of CPU on a loaded machine, overruns the socket's
        // buffer, which the kernel caps at net.core.rmem_max).
        let all = heard(&["--speed", "20"]);
        let first = all.iter().zip(&logged).position(|(a, b)| a != b);
        assert!(
            all == logged,
            "the replay differs from the log: {} heard, {} logged, first difference at {first:?}",
            all.len(),
            logged.len()
        );
        // Paused, with commands on stdin: two camera frames stepped (each a HAND_POSE and
        // what follows it), 5 s skipped, then played on to the end (the end of input).
        let stamps: Vec<i64> = lcm::EventLogReader::open(&export)
            .unwrap()
            .map(|e| e.timestamp)
            .collect();
        let times: Vec<i64> = stamps.iter().map(|t| t - stamps[0]).collect();
        // A frame starts at each HAND_POSE but the first (what precedes it is the first
        // frame's): two frames end at the third.
        let poses: Vec<usize> = (0..logged.len())
            .filter(|i| logged[*i].0 == channels::HAND_POSE)
            .collect();
        let two_frames = poses[2];
        let resume_at = times[two_frames - 1] + 5_000_000;
        let skipped_to = times.partition_point(|t| *t < resume_at);
        assert!(skipped_to > two_frames && skipped_to < logged.len());
        let expected: Vec<_> = logged[..two_frames]
            .iter()
            .chain(&logged[skipped_to..])
            .cloned()
            .collect();
        let commands = dir.path().join("commands");
        std::fs::write(&commands, "s\ns\n+5\nbogus\np\n").unwrap();
        let status = dir.path().join("status");
        let stepped = hear(
            &net.url,
            telestudy(&[
                "replay",
                "--db",
                s(&db),
                "--trial",
                &trial,
                "--lcm-url",
                &net.url,
                "--paused",
                "--speed",
                "20",
            ])
            .stdin(std::fs::File::open(&commands).unwrap())
            .stdout(std::fs::File::create(&status).unwrap()),
        );
        let said = std::fs::read_to_string(&status).unwrap();
        let first = stepped.iter().zip(&expected).position(|(a, b)| a != b);
        assert!(
            stepped == expected,
            "{} heard, {} expected, first difference at {first:?} ({:?} heard, {:?} expected; \
             HAND_POSE at {:?})\n{said}",
            stepped.len(),
            expected.len(),
            first.map(|i| &stepped[i].0),
            first.map(|i| &expected[i].0),
            &poses[..3]
        );
        let lines: Vec<&str> = said.lines().collect();
        assert!(
            lines[0].starts_with("paused at 0.00 s") && lines[0].contains("frame 0 of"),
            "{said}"
        );
        assert!(lines[2].contains("frame 2 of"), "{said}");
        assert!(lines[4].starts_with("refused: \"bogus\""), "{said}");
        assert!(lines[5].starts_with("playing"), "{said}");
        assert!(
            said.contains(&format!(
                ": {} messages published in 1 pass",
                expected.len()
            )),
            "{said}"
        );
        // One channel, at 20 times the recorded speed.
        let hands: Vec<_> = logged
            .iter()
            .filter(|(c, _)| c == channels::HAND_POSE)
            .cloned()
            .collect();
        assert!(heard(&["--speed", "20", "--channels", "HAND_POSE"]) == hands);
        // No prefix match: a pattern names whole channels.
        assert!(heard(&["--max", "--channels", "HAND"]).is_empty());
        // The exported log is a standard one: Python's lcm.EventLog reads it and lcm-gen's
        // Python types decode every event ...
        let py = telestudy_tests::reference::PyTypes::generate(
            &telestudy_tests::reference::catalogue_files(),
        );
        let mut decode = Command::new(telestudy_tests::reference::venv_python());
        decode
            .args(["-c", PY_DECODE])
            .arg(&export)
            .args(channels::CATALOGUE.iter().map(|(c, t)| format!("{c}={t}")))
            .env("PYTHONPATH", py.path());
        let decoded = telestudy_tests::reference::run(&mut decode, "");
        assert_eq!(decoded.trim(), logged.len().to_string());
        // ... and lcm-logplayer plays it: every message, the stored bytes.
        let played = hear(
            &net.url,
            Command::new("lcm-logplayer")
                .arg(format!("--lcm-url={}", net.url))
                .arg("--speed=20")
                .arg(&export)
                .stdout(Stdio::null()),
        );
        assert!(
            played == logged,
            "{} played, {} logged",
            played.len(),
            logged.len()
        );
        let err = refused(&[
            "replay",
            "--db",
            s(&db),
            "--trial",
            "999999",
            "--lcm-url",
            &net.url,
        ]);
        assert!(err.contains("no committed run"), "{err}");
        // A live arm driver on the bus: a replay of its commands is refused, and sends nothing
        // of them; without MICO_COMMAND and ESTOP, or when told, it goes ahead.
        let mut nodes = Children::new();
        nodes.spawn(
            "mico",
            telestudy(&["node", "mico", "--sim", "--lcm-url", &net.url]).stdout(Stdio::null()),
        );
        {
            let bus = lcm::Lcm::new(Some(&net.url)).unwrap();
            let (tx, rx) = std::sync::mpsc::channel();
            let _sub = bus
                .subscribe_raw(channels::MICO_STATUS, move |_| {
                    let _ = tx.send(());
                })
                .unwrap();
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
            while rx.try_recv().is_err() {
                assert!(std::time::Instant::now() < deadline, "no MICO_STATUS");
                bus.handle_timeout(std::time::Duration::from_millis(50))
                    .unwrap();
            }
        }
        let replay = |extra: &[&str]| {
            let mut args = vec!["replay", "--db", s(&db), "--trial", &trial, "--max"];
            // (As fast as possible: nothing here listens for the messages.)
            args.extend(["--lcm-url", &net.url]);
            args.extend(extra);
            telestudy(&args).output().unwrap()
        };
        let out = replay(&[]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains("--to-live-arm"),
            "{err}"
        );
        assert!(replay(&["--channels", "HAND_POSE|GRASP_PLAN"])
            .status
            .success());
        assert!(replay(&["--to-live-arm"]).status.success());
    });
}

/// Everything heard on `url` from when `ready` is sent until `stop` is set and the bus has been
/// quiet for a while after it.
fn listen(
    url: String,
    ready: std::sync::mpsc::Sender<()>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<Vec<(String, Vec<u8>)>> {
    std::thread::spawn(move || {
        let url = orchestrator::session::listening_url(
            Some(&lcm::Url::parse(&url).unwrap()),
            orchestrator::session::RECV_BUF_SIZE,
        )
        .unwrap();
        let bus = lcm::Lcm::new(Some(url.as_str())).unwrap();
        let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let g = std::sync::Arc::clone(&got);
        let _sub = bus
            .subscribe_raw(".*", move |m| {
                if m.channel != "LCM_SELF_TEST" {
                    g.lock().unwrap().push((m.channel.clone(), m.data.clone()))
                }
            })
            .unwrap();
        ready.send(()).unwrap();
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            bus.handle_timeout(std::time::Duration::from_millis(20))
                .unwrap();
        }
        while bus
            .handle_timeout(std::time::Duration::from_millis(300))
            .unwrap()
        {}
        let v = got.lock().unwrap().clone();
        v
    })
}

/// "frame 218 of 642" on the replay screen: 218.
fn frame_shown(screen: &str) -> Option<usize> {
    let at = screen.find("· frame ")? + "· frame ".len();
    screen[at..].split(' ').next()?.parse().ok()
}

#[test]
fn the_replay_view_steps_and_seeks_and_its_estop_reaches_the_bus() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let (db, trial, export) = one_trial_study(dir.path());
        let logged = events(&export);
        // The first two camera frames: up to the third HAND_POSE (what precedes the first is
        // the first frame's).
        let two_frames = (0..logged.len())
            .filter(|i| logged[*i].0 == channels::HAND_POSE)
            .nth(2)
            .unwrap();
        let (ready_tx, ready) = std::sync::mpsc::channel();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let heard = listen(net.url.clone(), ready_tx, std::sync::Arc::clone(&stop));
        ready.recv().unwrap();
        let t = Tmux::start(
            dir.path(),
            120,
            40,
            &format!(
                "'{}' replay --db '{}' --trial {trial} --tui --paused --lcm-url '{}'; echo \"EXIT $?\"; sleep 600",
                telestudy_bin().display(),
                db.display(),
                net.url
            ),
        );
        t.wait_for("the paused replay", |s| {
            s.contains("paused · ×1 · frame 0 of")
        });
        t.keys(&["Right", "l"]);
        t.wait_for("two frames", |s| frame_shown(s) == Some(2));
        // Seeking publishes nothing: 5 s on at 30 frames a second is well past frame 100.
        t.keys(&["]"]);
        t.wait_for("the seek", |s| frame_shown(s).is_some_and(|f| f > 100));
        t.keys(&["Space"]);
        t.wait_for("the e-stop", |s| {
            s.contains("E-STOP ENGAGED") && s.contains("paused")
        });
        // Engaged, the replay publishes nothing more: no step, no play.
        t.keys(&["Right"]);
        t.wait_for("the refusal", |s| s.contains("e-stop engaged: reset it"));
        t.keys(&["q"]);
        t.wait_for("the question", |s| s.contains("Quit the console?"));
        t.keys(&["y"]);
        let end = t.wait_for("the end", |s| s.contains("EXIT "));
        assert!(end.contains("EXIT 0"), "{end}");
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        let heard = heard.join().unwrap();
        let expected = &logged[..two_frames];
        assert_eq!(heard.len(), expected.len() + 1, "{end}");
        assert!(
            heard[..expected.len()] == expected[..],
            "the two frames, as stored"
        );
        let (channel, bytes) = &heard[expected.len()];
        assert_eq!(channel, channels::ESTOP);
        let e = lcmtypes::telestudy::EstopT::decode(bytes).unwrap();
        assert!(e.engage && e.source == "replay console", "{e:?}");
        assert!(
            end.contains(&format!(
                ": {} messages published in 1 pass",
                expected.len()
            )),
            "{end}"
        );
    });
}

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
