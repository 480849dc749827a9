//! Interoperability with the reference tools themselves: Python's `lcm` module over UDP and
//! its `EventLog`, `lcm-logplayer`, and Java classes from `lcm-gen -j` (what lcm-spy matches).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{EventLogReader, EventLogWriter, Lcm, Message, Received};
use lcmtypes::channels::{HAND_POSE, HEARTBEAT};
use lcmtypes::telestudy::{HandPoseT, HeartbeatT};
use telestudy_tests::harness::Children;
use telestudy_tests::multicast_test;
use telestudy_tests::reference::{self, PyTypes};

fn pose(seq: i64) -> HandPoseT {
    HandPoseT {
        utime: 1_700_000_000_000_000 + seq * 1000,
        seq,
        tracking: seq % 2 == 0,
        confidence: 0.25,
        position: vec![0.5, 0.25 * seq as f64, 0.125],
        orientation: vec![0.0, 1.0, 0.0, 0.0],
        fingers: vec![1.0, 0.5, 0.25, 0.0, 0.75],
        lost: if seq % 2 == 0 {
            HandPoseT::LOST_NONE
        } else {
            HandPoseT::LOST_NO_HAND
        },
    }
}

const PY_SUBSCRIBER: &str = r#"
import sys, lcm
from telestudy import hand_pose_t, heartbeat_t
lc = lcm.LCM(sys.argv[1])
got = []
lc.subscribe("HAND_POSE", lambda ch, data: got.append(hand_pose_t.decode(data)))
print("ready", flush=True)
for _ in range(200):
    if len(got) == 3:
        break
    lc.handle_timeout(100)
for m in got:
    print(m.seq, m.tracking, list(m.position), list(m.fingers), flush=True)
hb = heartbeat_t()
hb.node = "python"
hb.messages_in = len(got)
lc.publish("HEARTBEAT", hb.encode())
"#;

/// Our messages decode in Python (lcm module + lcm-gen -p types) and Python's decode in Rust.
#[test]
fn udp_interop_with_python_lcm() {
    multicast_test!(|net| {
        let (files, _) = reference::all_types();
        let py = PyTypes::generate(&files);
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let hb: Arc<Mutex<Option<HeartbeatT>>> = Arc::default();
        let h = Arc::clone(&hb);
        let _sub = lcm
            .subscribe(HEARTBEAT, move |r: Received<HeartbeatT>| {
                *h.lock().unwrap() = Some(r.message.expect("python's heartbeat decodes"))
            })
            .unwrap();
        let mut kids = Children::new();
        let child = kids.spawn(
            "python",
            Command::new(reference::venv_python())
                .args(["-c", PY_SUBSCRIBER, &net.url])
                .env("PYTHONPATH", py.path())
                .stdin(Stdio::null())
                .stdout(Stdio::piped()),
        );
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        assert_eq!(lines.next().unwrap().unwrap(), "ready");
        for seq in 0..3 {
            lcm.publish(HAND_POSE, &pose(seq)).unwrap();
        }
        let got: Vec<String> = lines.by_ref().take(3).map(|l| l.unwrap()).collect();
        assert_eq!(
            got,
            [
                "0 True [0.5, 0.0, 0.125] [1.0, 0.5, 0.25, 0.0, 0.75]",
                "1 False [0.5, 0.25, 0.125] [1.0, 0.5, 0.25, 0.0, 0.75]",
                "2 True [0.5, 0.5, 0.125] [1.0, 0.5, 0.25, 0.0, 0.75]",
            ]
        );
        for _ in 0..100 {
            if hb.lock().unwrap().is_some() {
                break;
            }
            lcm.handle_timeout(Duration::from_millis(100)).unwrap();
        }
        let hb = hb
            .lock()
            .unwrap()
            .clone()
            .expect("python's heartbeat arrived");
        assert_eq!(hb.node, "python");
        assert_eq!(hb.messages_in, 3);
        assert!(kids.wait("python").status.success());
    });
}

fn write_log(path: &std::path::Path, n: i64) {
    let mut w = EventLogWriter::create(path).unwrap();
    for seq in 0..n {
        w.write_message(pose(seq).utime, HAND_POSE, &pose(seq))
            .unwrap();
    }
    w.write_message(
        1_700_000_000_000_000 + n * 1000,
        HEARTBEAT,
        &HeartbeatT {
            node: "log".into(),
            ..Default::default()
        },
    )
    .unwrap();
}

#[test]
fn our_eventlog_reads_back_seeks_and_never_truncates() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.lcmlog");
    write_log(&path, 10);
    assert!(matches!(
        EventLogWriter::create(&path),
        Err(lcm::Error::EventLog { .. })
    ));
    let events: Vec<_> = EventLogReader::open(&path).unwrap().collect();
    assert_eq!(events.len(), 11);
    for (i, e) in events.iter().take(10).enumerate() {
        assert_eq!(e.eventnum, i as i64);
        assert_eq!(e.channel, HAND_POSE);
        assert_eq!(HandPoseT::decode(&e.data).unwrap(), pose(i as i64));
    }
    let mut r = EventLogReader::open(&path).unwrap();
    r.seek_to_timestamp(pose(6).utime).unwrap();
    let e = r.read_next().unwrap();
    assert!(
        e.timestamp <= pose(6).utime && e.timestamp >= pose(4).utime,
        "{}",
        e.timestamp
    );
    let mut a = EventLogWriter::append(&path, 11).unwrap();
    a.write_event(5, "X", b"abc").unwrap();
    drop(a);
    let events: Vec<_> = EventLogReader::open(&path).unwrap().collect();
    assert_eq!(events.len(), 12);
    assert_eq!(events[11].data, b"abc");
    assert_eq!(
        events[11].eventnum, 11,
        "appended events continue the numbering"
    );
    assert!(EventLogReader::open(dir.path().join("missing")).is_err());
}

const PY_LOG: &str = r#"
import sys, lcm
from telestudy import hand_pose_t
mode = sys.argv[1]
if mode == "read":
    for e in lcm.EventLog(sys.argv[2], "r"):
        if e.channel == "HAND_POSE":
            m = hand_pose_t.decode(e.data)
            print(e.eventnum, e.timestamp, e.channel, m.seq, m.tracking)
        else:
            print(e.eventnum, e.timestamp, e.channel)
else:
    log = lcm.EventLog(sys.argv[2], "w")
    for seq in range(5):
        m = hand_pose_t()
        m.seq = seq
        m.utime = 100 + seq
        m.fingers = [0.5] * 5
        log.write_event(100 + seq, "HAND_POSE", m.encode())
    log.close()
"#;

#[test]
fn eventlogs_are_shared_with_python() {
    let (files, _) = reference::all_types();
    let py = PyTypes::generate(&files);
    let dir = tempfile::tempdir().unwrap();
    let ours = dir.path().join("ours.lcmlog");
    write_log(&ours, 4);
    let out = reference::run(
        Command::new(reference::venv_python())
            .args(["-c", PY_LOG, "read"])
            .arg(&ours)
            .env("PYTHONPATH", py.path()),
        "",
    );
    let t0 = 1_700_000_000_000_000i64;
    let want: Vec<String> = (0..4)
        .map(|i| {
            format!(
                "{i} {} HAND_POSE {i} {}",
                t0 + i * 1000,
                if i % 2 == 0 { "True" } else { "False" }
            )
        })
        .chain([format!("4 {} HEARTBEAT", t0 + 4000)])
        .collect();
    assert_eq!(out.lines().collect::<Vec<_>>(), want);

    let theirs = dir.path().join("theirs.lcmlog");
    reference::run(
        Command::new(reference::venv_python())
            .args(["-c", PY_LOG, "write"])
            .arg(&theirs)
            .env("PYTHONPATH", py.path()),
        "",
    );
    let events: Vec<_> = EventLogReader::open(&theirs).unwrap().collect();
    assert_eq!(events.len(), 5);
    for (i, e) in events.iter().enumerate() {
        assert_eq!(e.timestamp, 100 + i as i64);
        let m = HandPoseT::decode(&e.data).unwrap();
        assert_eq!(m.seq, i as i64);
        assert_eq!(m.fingers, vec![0.5; 5]);
    }
}

/// lcm-logplayer publishes a log we wrote; we receive every message intact.
#[test]
fn our_eventlog_plays_with_lcm_logplayer() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("play.lcmlog");
        write_log(&path, 20);
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let got: Arc<Mutex<Vec<HandPoseT>>> = Arc::default();
        let g = Arc::clone(&got);
        let _s = lcm
            .subscribe(HAND_POSE, move |r: Received<HandPoseT>| {
                g.lock().unwrap().push(r.message.unwrap())
            })
            .unwrap();
        let mut kids = Children::new();
        kids.spawn(
            "lcm-logplayer",
            Command::new("lcm-logplayer")
                .arg(format!("--lcm-url={}", net.url))
                .arg("--speed=100")
                .arg(&path)
                .stdout(Stdio::null())
                .stderr(Stdio::piped()),
        );
        for _ in 0..200 {
            if got.lock().unwrap().len() == 20 {
                break;
            }
            lcm.handle_timeout(Duration::from_millis(100)).unwrap();
        }
        assert_eq!(*got.lock().unwrap(), (0..20).map(pose).collect::<Vec<_>>());
        let out = kids.wait("lcm-logplayer");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    });
}

/// The Java classes lcm-spy loads carry our fingerprints, so lcm-spy decodes our traffic.
#[test]
fn java_fingerprints_match_for_lcm_spy() {
    let (files, set) = reference::all_types();
    let java = reference::java_fingerprints(&files, &set);
    // lcm-gen's Java backend cannot compile arrays sized by an int64_t member.
    assert_eq!(reference::int64_sized(&set), ["torture.shared_len_t"]);
    assert_eq!(java.len(), set.structs.len() - 1);
    for (name, fp) in java {
        let ours = lcmtypes::TYPES
            .iter()
            .chain(telestudy_tests::torture_types::TYPES)
            .find(|(n, _)| *n == name)
            .map(|(_, f)| *f);
        assert_eq!(ours, Some(fp), "{name}");
    }
}
