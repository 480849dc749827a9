//! A study's sessions, end to end through the `telestudy` binary and real SQLite files: a live
//! simulated session over multicast (every message the nodes say they published is in the log,
//! as lcm-logger recorded it), an out-of-range answer at the console refused, and a demo that
//! gives the same study for the same seed.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::HeartbeatT;
use planner::Controller;
use telestudy_tests::fixtures::{
    console_session, count, ok, s, small_protocol, sql, study, telestudy,
};
use telestudy_tests::harness::Children;
use telestudy_tests::multicast_test;

/// The node that publishes a message, as the session attributes it.
fn publisher(channel: &str, data: &[u8]) -> Option<String> {
    study::loss::publisher(channel, data)
}

/// Not a telestudy channel: the test's own probe of lcm-logger.
const MARKER: &str = "TEST_MARKER";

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
        let logger_url = study::session::listening_url(
            Some(&lcm::Url::parse(&net.url).unwrap()),
            study::session::RECV_BUF_SIZE,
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
        // Nothing was refused by the writer; what UDP lost is counted, and the summary says it.
        assert_eq!(
            count(&db, "SELECT count(*) FROM log_stats WHERE dropped = 0"),
            1
        );
        let lost = count(&db, "SELECT lost FROM log_stats");
        assert!(
            stdout.contains(&format!(" dropped, {lost} lost")),
            "the summary says what was lost: {stdout}"
        );
        // The session's `lost` is, per publisher, the larger of its sequence gaps and its
        // heartbeats' deficit.
        assert_eq!(
            count(
                &db,
                "SELECT coalesce(sum(max(g, coalesce(n.lost, 0))), 0) FROM \
                 (SELECT publisher, sum(seq_gaps) AS g FROM log_publishers GROUP BY 1) p \
                 LEFT JOIN log_nodes n ON n.node = p.publisher"
            ),
            lost
        );
        // Per node, from the log itself (in the order received: ids are given in that
        // order): what was logged between its first and its last heartbeat, plus what the
        // session counted lost, is what the node said it published in between.
        struct Beats {
            /// What was logged of the node before it, its `messages_out` and its `seq`.
            first: Option<(i64, i64, i64)>,
            last: Option<(i64, HeartbeatT)>,
        }
        // The log as exported from the database: every message in the order received (a run's
        // hand samples and plans re-encoded from their rows, byte for byte: compared with
        // lcm-logger's below).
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
        // The trials' hand samples and plans are held by their rows alone, so the comparison
        // below is of bytes re-encoded from rows (all of them but any holding a -0.0 or a NaN,
        // which keep their payloads).
        let held = count(
            &db,
            "SELECT count(*) FROM messages WHERE length(payload) = 0",
        );
        let rows = count(
            &db,
            "SELECT (SELECT count(*) FROM hand_pose_rows) + (SELECT count(*) FROM plan_rows)",
        );
        assert!(held > 0 && held <= rows, "{held} held of {rows}");
        let mut seen: BTreeMap<String, i64> = BTreeMap::new();
        let mut beats: BTreeMap<String, Beats> = BTreeMap::new();
        for e in lcm::EventLogReader::open(&export).unwrap() {
            let (channel, data) = (e.channel.as_str(), e.data);
            let Some(node) = publisher(channel, &data) else {
                continue;
            };
            let before = *seen.get(&node).unwrap_or(&0);
            if channel == channels::HEARTBEAT {
                let h = HeartbeatT::decode(&data).unwrap();
                let b = beats.entry(node.clone()).or_insert(Beats {
                    first: None,
                    last: None,
                });
                b.first.get_or_insert((before, h.messages_out, h.seq));
                b.last = Some((before, h));
            }
            *seen.entry(node).or_default() += 1;
        }
        let mut lossless = Vec::new();
        for node in ["tracker", "planner", "mico", "world", "orchestrator"] {
            let b = beats
                .get(node)
                .unwrap_or_else(|| panic!("no heartbeat of {node} in the log"));
            let ((logged_first, out_first, seq_first), (logged_last, h)) =
                (b.first.unwrap(), b.last.clone().unwrap());
            assert_eq!(
                h.state,
                HeartbeatT::STATE_STOPPING,
                "{node}: its farewell is logged"
            );
            assert!(h.messages_out > 0, "{node}");
            let node_lost = count(
                &db,
                &format!("SELECT lost FROM log_nodes WHERE node = '{node}'"),
            );
            // Its first heartbeat heard: its first (the log heard its whole life), or a later
            // one (the window since).
            let (from_logged, from_out) = if seq_first == 1 {
                (0, 0)
            } else {
                (logged_first, out_first)
            };
            assert_eq!(
                (logged_last - from_logged) + node_lost,
                h.messages_out - from_out,
                "{node}: logged + counted lost = messages_out"
            );
            let gaps = count(
                &db,
                &format!("SELECT sum(seq_gaps) FROM log_publishers WHERE publisher = '{node}'"),
            );
            if node_lost == 0 && gaps == 0 && seq_first == 1 && logged_last == h.messages_out {
                lossless.push(node);
            } else {
                eprintln!("{node}: {node_lost} lost (heartbeats), {gaps} (sequence gaps)");
            }
        }
        // The log exported from the database is, byte for byte, what lcm-logger recorded from
        // the same bus, each publisher's messages in the same order (two sockets may interleave
        // different senders differently), for every node that neither lost a message of:
        // UDP may drop a datagram at either socket, and that is counted, not compared.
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
                        .entry(format!("{sender} {}", e.channel))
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
        // lcm-logger's side of the same check: everything the node published up to its
        // farewell, and the farewell.
        let reference_lossless = |node: &str| {
            let mine: Vec<&Vec<u8>> = theirs
                .iter()
                .filter(|(k, _)| k.split(' ').next() == Some(node))
                .flat_map(|(_, v)| v)
                .collect();
            let farewell = theirs
                .get(&format!("{node} {}", channels::HEARTBEAT))
                .and_then(|v| v.last())
                .and_then(|d| HeartbeatT::decode(d).ok())
                .filter(|h| h.state == HeartbeatT::STATE_STOPPING);
            farewell.is_some_and(|h| mine.len() as i64 == h.messages_out + 1)
        };
        // Both heard every stream (UDP may drop a datagram, never a whole stream of hundreds).
        assert_eq!(
            ours.keys().collect::<Vec<_>>(),
            theirs.keys().collect::<Vec<_>>()
        );
        let mut compared = 0;
        for node in &lossless {
            if !reference_lossless(node) {
                eprintln!("{node}: lcm-logger missed some of its messages; not compared");
                continue;
            }
            for (k, v) in ours
                .iter()
                .filter(|(k, _)| k.split(' ').next() == Some(node))
            {
                assert_eq!(v.len(), theirs[k].len(), "{k}: as many as lcm-logger");
                assert!(v == &theirs[k], "{k}: the same bytes in the same order");
                compared += 1;
            }
        }
        eprintln!(
            "{lost} lost; {} of 5 nodes lossless on both sides, {compared} streams compared",
            lossless.iter().filter(|n| reference_lossless(n)).count()
        );
    });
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
