//! Replay: a replayed trial is its log byte for byte (all of it, paused and stepped, one
//! channel), the exported log plays in LCM's own tools, a live arm driver is protected, and the
//! replay view steps, seeks and sends its e-stop on the bus.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use lcm::Message;
use lcmtypes::channels;
use planner::Controller;
use telestudy_tests::fixtures::{
    auto_session, ok, refused, s, small_protocol, sql, study, telestudy, Tmux,
};
use telestudy_tests::harness::{telestudy_bin, Children};
use telestudy_tests::multicast_test;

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
        let url = study::session::listening_url(
            Some(&lcm::Url::parse(&url).unwrap()),
            study::session::RECV_BUF_SIZE,
        )
        .unwrap();
        let bus = lcm::Lcm::new(Some(url.as_str())).unwrap();
        let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let end = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (g, e) = (std::sync::Arc::clone(&got), std::sync::Arc::clone(&end));
        let sub = bus
            .subscribe_raw(".*", move |m| {
                if m.channel == END {
                    e.store(true, std::sync::atomic::Ordering::SeqCst);
                } else if m.channel != "LCM_SELF_TEST" {
                    g.lock().unwrap().push((m.channel.clone(), m.data.clone()))
                }
            })
            .unwrap();
        // No queue bound: liblcm's default (30) drops silently what a starved listener has
        // not dispatched yet.
        sub.set_queue_capacity(0).unwrap();
        ready.send(()).unwrap();
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            bus.handle_timeout(std::time::Duration::from_millis(20))
                .unwrap();
        }
        // The caller sends END once its publisher is done: everything before it is heard.
        bus.publish_raw(END, b"end").unwrap();
        while !end.load(std::sync::atomic::Ordering::SeqCst) {
            bus.handle_timeout(std::time::Duration::from_millis(100))
                .unwrap();
        }
        drop(sub);
        let v = got.lock().unwrap().clone();
        v
    })
}

/// The listener's own last word: it has heard everything published before it.
const END: &str = "TEST_LISTENER_END";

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

/// The `stale_refused=N` a MICO driver's heartbeat reports (0 when it says none).
fn stale_refused(detail: &str) -> u64 {
    detail
        .split_whitespace()
        .find_map(|w| w.strip_prefix("stale_refused="))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

#[test]
fn a_replay_started_before_a_driver_is_refused_by_it_and_counted() {
    multicast_test!(|net| {
        use lcmtypes::telestudy::{ArmStatusT, HeartbeatT};
        use telestudy_tests::bus::{decoded, Tap};
        let dir = tempfile::tempdir().unwrap();
        let (db, trial, _) = one_trial_study(dir.path());
        let tap = Tap::new(net);
        // The live driver's status is stamped from now on; the replayed one's in the log.
        let started = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_micros() as i64;
        let mut kids = Children::new();
        // The replay first, over and over: no driver answers yet, so nothing stops it.
        kids.spawn(
            "replay",
            telestudy(&["replay", "--db", s(&db), "--trial", &trial, "--loop"])
                .args(["--lcm-url", &net.url])
                .stdout(Stdio::null()),
        );
        tap.until("replayed commands", |seen| {
            seen.iter().any(|m| m.channel == channels::MICO_COMMAND)
        });
        // Then the driver, which hears the replayed commands (and the replayed planner's
        // heartbeats, hours old: no correction) and refuses every one as stale.
        kids.spawn(
            "mico",
            telestudy(&["node", "mico", "--sim", "--lcm-url", &net.url]).stdout(Stdio::null()),
        );
        tap.until("the driver counting stale commands", |seen| {
            decoded::<HeartbeatT>(seen, channels::HEARTBEAT)
                .iter()
                .any(|h| h.node == "mico" && stale_refused(&h.detail) >= 20)
        });
        let statuses = tap.decoded::<ArmStatusT>(channels::MICO_STATUS);
        let mine: Vec<_> = statuses.iter().filter(|s| s.utime >= started).collect();
        assert!(!mine.is_empty(), "the live driver's status");
        assert!(
            mine.iter()
                .all(|s| s.last_command_seq == -1 && s.state != ArmStatusT::STATE_MOVING),
            "the live arm took a replayed command"
        );
    });
}
