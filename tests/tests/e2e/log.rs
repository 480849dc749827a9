//! The message log: a session's log imported into a study (refused where it came from, and for
//! an unknown session; appended to another study's session without a log of its own), and
//! what UDP loses on purpose counted, never reported as 0.

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::HeartbeatT;
use planner::Controller;
use telestudy_tests::fixtures::{
    auto_session, count, ok, refused, s, small_protocol, sql, study, telestudy,
};
use telestudy_tests::harness::Children;
use telestudy_tests::multicast_test;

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

/// The bytes waiting in the other processes' UDP sockets bound to `port` in this network
/// namespace, or `None` while there are none. The test runs in a PID namespace of its own
/// without its own `/proc`, so the session's sockets are found as the ones on the port that are
/// not ours.
fn waiting_bytes(port: u16) -> Option<u64> {
    let own = lcm::socket::own_socket_inodes();
    let theirs: Vec<_> = lcm::socket::udp_sockets(port)
        .into_iter()
        .filter(|s| !own.contains(&s.inode))
        .collect();
    (!theirs.is_empty()).then(|| theirs.iter().map(|s| s.rx_queue).sum())
}

fn heartbeat(seq: i64, messages_out: i64, state: i8) -> Vec<u8> {
    HeartbeatT {
        utime: seq,
        seq,
        node: "burst".into(),
        state,
        messages_out,
        ..HeartbeatT::default()
    }
    .encode()
    .unwrap()
}

#[test]
fn what_udp_loses_on_purpose_is_counted_and_shown() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let protocol = small_protocol(dir.path(), |_| {});
        let db = study(dir.path(), &protocol);
        // A live session driven from the line console (no rig answers; nothing starts, and
        // `rig check` is skipped: there is no rig to pass it), whose socket holds a few
        // datagrams only.
        let url = format!("{}&recv_buf_size=2048", net.url);
        let mut kids = Children::new();
        let session = kids.spawn(
            "session",
            telestudy(&[
                "session",
                "run",
                "--db",
                s(&db),
                "--participant",
                "P01",
                "--skip-rig-check",
                "--lcm-url",
                &url,
            ])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
        );
        let pid = session.id();
        let mut console = session.stdin.take().unwrap();
        // It listens once its own heartbeat is on the bus.
        let bus = lcm::Lcm::new(Some(&net.url)).unwrap();
        let heard = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let _sub = {
            let heard = std::sync::Arc::clone(&heard);
            bus.subscribe::<HeartbeatT, _>(channels::HEARTBEAT, move |m| {
                if m.message.is_ok_and(|h| h.node == "orchestrator") {
                    heard.store(true, std::sync::atomic::Ordering::SeqCst);
                }
            })
            .unwrap()
        };
        let give_up = Instant::now() + Duration::from_secs(60);
        while !heard.load(std::sync::atomic::Ordering::SeqCst) {
            assert!(Instant::now() < give_up, "the session never beat");
            bus.handle_timeout(Duration::from_millis(100)).unwrap();
        }
        // A publisher of N heartbeats, which skips one sequence number (it says it published
        // it, and never did), sends them while the session is stopped: its socket overflows.
        const N: i64 = 300;
        const SKIPPED: i64 = 150;
        let signal = |sig: &str| {
            assert!(Command::new("kill")
                .args([sig, &pid.to_string()])
                .status()
                .unwrap()
                .success());
        };
        signal("-STOP");
        for seq in (1..=N).filter(|s| *s != SKIPPED) {
            bus.publish_raw(
                channels::HEARTBEAT,
                &heartbeat(seq, seq - 1, HeartbeatT::STATE_RUNNING),
            )
            .unwrap();
        }
        signal("-CONT");
        // Its farewell once the socket has room again, then the session is stopped.
        let give_up = Instant::now() + Duration::from_secs(60);
        while waiting_bytes(net.port) != Some(0) {
            assert!(
                Instant::now() < give_up,
                "the session's socket never drained"
            );
            bus.handle_timeout(Duration::from_millis(10)).unwrap();
        }
        bus.publish_raw(
            channels::HEARTBEAT,
            &heartbeat(N + 1, N, HeartbeatT::STATE_STOPPING),
        )
        .unwrap();
        console.write_all(b"quit\n").unwrap();
        drop(console);
        let out = kids.wait("session");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // What arrived of it, in the log.
        let logged = sql(
            &db,
            "SELECT hex(payload) FROM messages WHERE channel = 'HEARTBEAT'",
        )
        .iter()
        .filter(|h| {
            let bytes: Vec<u8> = (0..h.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap())
                .collect();
            HeartbeatT::decode(&bytes).is_ok_and(|h| h.node == "burst")
        })
        .count() as i64;
        // It published N + 1 (the skipped one included); what did not arrive is counted,
        // exactly, by its heartbeats, and is the session's loss.
        let truly_lost = N + 1 - logged;
        assert!(
            truly_lost > 1,
            "the socket overflowed: {logged} of {N} arrived"
        );
        assert_eq!(
            count(&db, "SELECT lost FROM log_nodes WHERE node = 'burst'"),
            truly_lost
        );
        assert_eq!(
            count(&db, "SELECT farewell FROM log_nodes WHERE node = 'burst'"),
            1
        );
        assert!(
            count(
                &db,
                "SELECT seq_gaps FROM log_publishers WHERE publisher = 'burst'"
            ) >= 1
        );
        // The session's loss is the burst's and whatever else it counted (e.g. its own
        // heartbeat, should it have met the full socket), per publisher the larger measure.
        let lost = count(&db, "SELECT lost FROM log_stats");
        assert_eq!(
            lost,
            count(
                &db,
                "SELECT coalesce(sum(max(g, coalesce(n.lost, 0))), 0) FROM \
                 (SELECT publisher, sum(seq_gaps) AS g FROM log_publishers GROUP BY 1) p \
                 LEFT JOIN log_nodes n ON n.node = p.publisher"
            )
        );
        assert!(
            lost >= truly_lost,
            "{lost} counted, {truly_lost} lost by the burst"
        );
        // The kernel's own count: everything sent and not logged was dropped by the socket.
        let overflow = count(&db, "SELECT socket_overflow FROM log_stats");
        assert!(
            overflow >= truly_lost - 1,
            "{overflow} overflowed, {truly_lost} lost"
        );
        eprintln!(
            "{logged} of {} arrived; {lost} counted lost; the socket overflowed {overflow} times",
            N + 1
        );
        assert!(
            stdout.contains(&format!(
                "0 dropped, {lost} lost; the socket overflowed {overflow} times"
            )),
            "{stdout}"
        );
    });
}
