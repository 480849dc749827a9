//! The simulated rig as processes on real multicast (`telestudy rig up --sim`): rates, one plan
//! and command per hand sample, every message decodable by lcm-gen's Python types; the
//! watchdog after kill -9 of the planner, the e-stop latch, the supervisor's report of the dead
//! node, and hostile datagrams on every channel.

use std::process::{Command, Stdio};

use lcm::{EventLogWriter, RawMessage};
use lcmtypes::channels;
use lcmtypes::telestudy::{
    ArmCommandT, ArmStatusT, EstopT, GraspPlanT, HandPoseT, HeartbeatT, TrialControlT,
};
use telestudy_tests::bus::{decoded, kill_planner_once_moving, pid_of, rig_up, Tap};
use telestudy_tests::fixtures::succeeded;
use telestudy_tests::harness::{telestudy_bin, Children};
use telestudy_tests::multicast_test;
use telestudy_tests::reference::{self, PyTypes};

/// Decodes every message of the log with lcm-gen's Python classes for its channel's type.
const PY_DECODE: &str = r#"
import collections, json, sys, lcm, importlib
types = json.loads(sys.argv[2])
ok, bad = collections.Counter(), collections.Counter()
for e in lcm.EventLog(sys.argv[1], "r"):
    if e.channel not in types:  # liblcm's own LCM_SELF_TEST
        continue
    pkg, name = types[e.channel].split(".")
    cls = getattr(importlib.import_module(pkg + "." + name), name)
    try:
        cls.decode(e.data)
        ok[e.channel] += 1
    except Exception:
        bad[e.channel] += 1
print(json.dumps({"ok": ok, "bad": bad}, sort_keys=True))
"#;

fn python_decodes(seen: &[RawMessage]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rig.lcmlog");
    let mut w = EventLogWriter::create(&path).unwrap();
    for m in seen {
        w.write_event(m.recv_utime, &m.channel, &m.data).unwrap();
    }
    drop(w);
    let types: serde_json::Map<String, serde_json::Value> = channels::CATALOGUE
        .iter()
        .map(|(c, t)| (c.to_string(), serde_json::Value::from(*t)))
        .collect();
    let py = PyTypes::generate(&reference::catalogue_files());
    let out = reference::run(
        Command::new(reference::venv_python())
            .args(["-c", PY_DECODE])
            .arg(&path)
            .arg(serde_json::Value::Object(types).to_string())
            .env("PYTHONPATH", py.path()),
        "",
    );
    serde_json::from_str(out.trim()).unwrap()
}

/// Mean interval of the senders' utimes, µs.
fn mean_interval(utimes: &[i64]) -> f64 {
    (utimes[utimes.len() - 1] - utimes[0]) as f64 / (utimes.len() - 1) as f64
}

#[test]
fn rig_up_sim_runs_at_rate_with_one_plan_per_sample_all_decodable_in_python() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (_, lines) = rig_up(&mut kids, net, &[], &["--loop-trials"]);
        // Three seconds of samples and a finished trial.
        tap.until("90 hand samples and a trial's end", |seen| {
            decoded::<HandPoseT>(seen, channels::HAND_POSE).len() >= 90
                && decoded::<TrialControlT>(seen, channels::TRIAL_CONTROL)
                    .iter()
                    .any(|t| t.phase == TrialControlT::PHASE_END)
        });
        let hands: Vec<HandPoseT> = tap.decoded(channels::HAND_POSE);
        let (last, last_tracked) = hands.last().map(|h| (h.seq, h.tracking)).unwrap();
        tap.until("the plan (and command) for the last sample", |seen| {
            let cmds = decoded::<ArmCommandT>(seen, channels::MICO_COMMAND);
            decoded::<GraspPlanT>(seen, channels::GRASP_PLAN)
                .iter()
                .any(|p| {
                    p.hand_seq == last
                        && (!last_tracked || cmds.iter().any(|c| c.plan_seq == p.seq))
                })
        });
        let hands: Vec<HandPoseT> = tap.decoded(channels::HAND_POSE);
        let plans: Vec<GraspPlanT> = tap.decoded(channels::GRASP_PLAN);
        let cmds: Vec<ArmCommandT> = tap.decoded(channels::MICO_COMMAND);
        let status: Vec<ArmStatusT> = tap.decoded(channels::MICO_STATUS);
        // 30 Hz and 10 Hz by the senders' clocks (their schedules, whatever the delivery).
        let hz = 1e6 / mean_interval(&hands.iter().map(|h| h.utime).collect::<Vec<_>>());
        assert!((hz - 30.0).abs() < 1.5, "HAND_POSE at {hz:.2} Hz");
        let periodic: Vec<i64> = status.iter().map(|s| s.utime).collect();
        let shz = 1e6 / mean_interval(&periodic);
        assert!((8.0..12.5).contains(&shz), "MICO_STATUS at {shz:.2} Hz");
        // Exactly one plan per sample up to the last, and one command per plan but holds (the
        // simulated operator's hand is out of view between trials; in a trial the input is
        // tracked and fresh).
        let seqs: Vec<i64> = hands
            .iter()
            .filter(|h| h.seq <= last)
            .map(|h| h.seq)
            .collect();
        let answered: Vec<i64> = plans
            .iter()
            .filter(|p| p.hand_seq <= last)
            .map(|p| p.hand_seq)
            .collect();
        assert_eq!(answered, seqs, "one plan per hand sample, in order");
        let tracked: std::collections::HashSet<i64> =
            hands.iter().filter(|h| h.tracking).map(|h| h.seq).collect();
        for p in plans.iter().filter(|p| p.hand_seq <= last) {
            let commands = cmds.iter().filter(|c| c.plan_seq == p.seq).count();
            if tracked.contains(&p.hand_seq) {
                assert_eq!(p.status, GraspPlanT::STATUS_OK, "{}", p.status_text);
                assert_eq!(commands, 1);
            } else {
                assert_eq!(p.status_text, "hold: tracking lost");
                assert_eq!(commands, 0, "a hold moves nothing");
            }
        }
        assert!(!tracked.is_empty(), "trials ran with the hand in view");
        // The bus view sees the same: every channel, no decode errors, no gaps, every node.
        let status = Command::new(telestudy_bin())
            .args([
                "rig",
                "status",
                "--lcm-url",
                &net.url,
                "--every-s",
                "1",
                "--duration-s",
                "2",
            ])
            .output()
            .unwrap();
        assert!(status.status.success());
        let view = String::from_utf8_lossy(&status.stdout);
        for ch in [
            channels::HAND_POSE,
            channels::GRASP_PLAN,
            channels::MICO_COMMAND,
            channels::MICO_STATUS,
            channels::WORLD_STATE,
            channels::HEARTBEAT,
        ] {
            let line = view
                .lines()
                .rev()
                .find(|l| l.starts_with(ch))
                .unwrap_or_else(|| panic!("{ch} missing: {view}"));
            let cols: Vec<&str> = line.split_whitespace().collect();
            assert_eq!(
                &cols[cols.len() - 2..],
                ["0", "0"],
                "gaps and decode errors on {ch}: {line}"
            );
        }
        for node in ["mico", "world", "planner", "tracker", "trials"] {
            assert!(
                view.contains(&format!("node {node} ")),
                "{node} missing: {view}"
            );
        }
        let seen = tap.seen.lock().unwrap().clone();
        let report = python_decodes(&seen);
        assert_eq!(report["bad"], serde_json::json!({}), "{report}");
        for (ch, _) in channels::CATALOGUE
            .iter()
            .filter(|(c, _)| *c != channels::ESTOP)
        {
            assert!(
                report["ok"][ch].as_u64().unwrap_or(0) > 0,
                "nothing on {ch}: {report}"
            );
        }
        assert!(lines
            .lock()
            .unwrap()
            .iter()
            .any(|l| l.contains("started planner")));
    });
}

#[test]
fn a_dead_planner_stops_the_arm_and_the_estop_latches() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (rig_pid, lines) = rig_up(&mut kids, net, &[], &["--loop-trials", "--restarts", "0"]);
        kill_planner_once_moving(&tap, &lines);
        let status: Vec<ArmStatusT> = tap.decoded(channels::MICO_STATUS);
        let cmds: Vec<ArmCommandT> = tap.decoded(channels::MICO_COMMAND);
        let halt = status
            .iter()
            .find(|s| s.fault.starts_with("watchdog"))
            .unwrap();
        assert_eq!(halt.state, ArmStatusT::STATE_FAULT);
        // The last command the driver accepted, by the planner's clock (one machine here).
        let last = cmds
            .iter()
            .find(|c| c.seq == halt.last_command_seq)
            .unwrap();
        let silence = halt.utime - last.utime;
        assert!(
            silence <= 300_000,
            "halted {silence} µs after the last command"
        );
        assert!(
            silence >= 250_000,
            "not before the watchdog's 250 ms: {silence} µs"
        );
        tap.until("the supervisor's report of the dead planner", |_| {
            lines
                .lock()
                .unwrap()
                .iter()
                .any(|l| l.contains("node planner") && l.contains("died: signal 9"))
        });

        // E-stop: latched until reset, every command ignored meanwhile.
        let estop = |engage| EstopT {
            // Now: the driver refuses a reset older than its watchdog's period.
            utime: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_micros() as i64),
            seq: 1,
            engage,
            source: "test".into(),
            reason: "e2e".into(),
        };
        tap.lcm.publish(channels::ESTOP, &estop(true)).unwrap();
        tap.until("the latch", |seen| {
            decoded::<ArmStatusT>(seen, channels::MICO_STATUS)
                .iter()
                .any(|s| s.estop_latched)
        });
        let latched_at = tap.seen.lock().unwrap().len();
        let cmd = ArmCommandT {
            seq: 9_000,
            position: vec![0.0, 0.4, 0.2],
            orientation: vec![1.0, 0.0, 0.0, 0.0],
            finger_turns: vec![0.0; 3],
            max_linear_speed: 0.1,
            max_angular_speed: 0.1,
            ..Default::default()
        };
        tap.lcm.publish(channels::MICO_COMMAND, &cmd).unwrap();
        tap.until("three status reports after the command", |seen| {
            decoded::<ArmStatusT>(&seen[latched_at..], channels::MICO_STATUS).len() >= 3
        });
        let after: Vec<ArmStatusT> = decoded(
            &tap.seen.lock().unwrap()[latched_at..],
            channels::MICO_STATUS,
        );
        assert!(after
            .iter()
            .all(|s| s.estop_latched && s.state == ArmStatusT::STATE_STOPPED));
        assert!(
            after.iter().all(|s| s.last_command_seq != 9_000),
            "ignored while latched"
        );
        tap.lcm.publish(channels::ESTOP, &estop(false)).unwrap();
        let reset_at = tap.seen.lock().unwrap().len();
        tap.until("the reset", |seen| {
            decoded::<ArmStatusT>(&seen[reset_at..], channels::MICO_STATUS)
                .iter()
                .any(|s| !s.estop_latched)
        });

        // A clean stop of the rest: SIGTERM to the supervisor, every node reported.
        Command::new("kill")
            .args(["-TERM", &rig_pid.to_string()])
            .status()
            .unwrap();
        let out = kids.wait("rig");
        assert_eq!(
            out.status.code(),
            Some(1),
            "the dead planner makes the run a failure"
        );
        let text = lines.lock().unwrap().join("\n");
        for node in ["mico", "world", "tracker", "trials"] {
            let prefix = format!("rig: {node} (pid ");
            assert!(
                text.lines()
                    .any(|l| l.starts_with(&prefix) && l.ends_with("stopped: exit 0")),
                "{node} not stopped cleanly: {text}"
            );
        }
    });
}

#[test]
fn hostile_datagrams_on_every_channel_are_counted_and_survived() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (_, _lines) = rig_up(&mut kids, net, &[], &[]);
        tap.until("heartbeats of all four nodes", |seen| {
            let nodes: std::collections::BTreeSet<String> =
                decoded::<HeartbeatT>(seen, channels::HEARTBEAT)
                    .into_iter()
                    .map(|h| h.node)
                    .collect();
            ["mico", "world", "planner", "tracker"]
                .iter()
                .all(|n| nodes.contains(*n))
        });
        // Per channel: empty, junk, a wrong fingerprint, and a valid message cut short.
        for (ch, ty) in channels::CATALOGUE {
            let valid = lcmtypes::random_encoded(ty, 7, 2).unwrap().unwrap();
            let mut wrong = valid.clone();
            wrong[0] ^= 0xff;
            for junk in [
                vec![],
                b"\xde\xad\xbe\xef".to_vec(),
                wrong,
                valid[..valid.len() / 2].to_vec(),
            ] {
                tap.lcm.publish_raw(ch, &junk).unwrap();
            }
        }
        let start = tap.seen.lock().unwrap().len();
        // Every listener counted its channels' junk (4 per channel) and still beats (the
        // driver hears heartbeats too: the senders' clocks).
        let want = [("mico", 12), ("world", 12), ("planner", 8), ("tracker", 12)];
        tap.until("heartbeats counting the junk", |seen| {
            let beats = decoded::<HeartbeatT>(&seen[start..], channels::HEARTBEAT);
            want.iter()
                .all(|(n, k)| beats.iter().any(|h| h.node == *n && h.decode_errors >= *k))
        });
        let beats: Vec<HeartbeatT> =
            decoded(&tap.seen.lock().unwrap()[start..], channels::HEARTBEAT);
        for (n, k) in want {
            let h = beats.iter().rev().find(|h| h.node == n).unwrap();
            assert_eq!(h.decode_errors, k, "{n}: {h:?}");
        }
        // And the rig still plans: samples keep getting answered.
        let before = tap.decoded::<GraspPlanT>(channels::GRASP_PLAN).len();
        tap.until("more plans", |seen| {
            decoded::<GraspPlanT>(seen, channels::GRASP_PLAN).len() > before + 10
        });
    });
}

#[test]
fn lockstep_logs_are_byte_identical_for_the_same_seed() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, seed: &str| {
        let path = dir.path().join(name);
        succeeded(
            Command::new(telestudy_bin())
                .args([
                    "rig",
                    "lockstep",
                    "--participant-seed",
                    seed,
                    "--trials",
                    "2",
                    "--seconds",
                    "8",
                    "--log",
                ])
                .arg(&path),
        );
        std::fs::read(&path).unwrap()
    };
    let a = run("a.lcmlog", "5");
    let b = run("b.lcmlog", "5");
    let c = run("c.lcmlog", "6");
    assert!(a.len() > 50_000, "{} bytes", a.len());
    assert!(a == b, "the same seed gives the same bytes");
    assert!(a != c, "another participant, another stream");
    // An existing log is never overwritten.
    let out = Command::new(telestudy_bin())
        .args(["rig", "lockstep", "--seconds", "1", "--log"])
        .arg(dir.path().join("a.lcmlog"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::read(dir.path().join("a.lcmlog")).unwrap(), a);
}

#[test]
fn the_landmarks_tracker_publishes_camera_frames_and_reports_bad_lines() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let child = kids.spawn(
            "tracker",
            Command::new(telestudy_bin())
                .args([
                    "node",
                    "tracker",
                    "--source",
                    "landmarks",
                    "--lcm-url",
                    &net.url,
                ])
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .stderr(Stdio::piped()),
        );
        // A flat right hand, palm down (z up is the palm's back: the normal points down).
        let mut l = vec![[0.0f64; 3]; 21];
        for (f, x) in [0.03f64, 0.01, -0.01, -0.03].iter().enumerate() {
            // Straight fingers go on along their metacarpals (wrist → MCP).
            let n = (x * x + 0.08 * 0.08).sqrt();
            for j in 0..4 {
                let s = 1.0 + 0.03 * j as f64 / n;
                l[5 + 4 * f + j] = [x * s, 0.08 * s, 0.1];
            }
        }
        for (j, p) in l.iter_mut().enumerate().take(5).skip(1) {
            *p = [0.03 + 0.015 * j as f64, 0.02 * j as f64, 0.1];
        }
        l[0] = [0.0, 0.0, 0.1];
        let good =
            serde_json::json!({"utime": 1000, "handedness": "Right", "score": 0.8, "landmarks": l});
        let mut stdin = child.stdin.take().unwrap();
        use std::io::Write;
        writeln!(stdin, "{good}").unwrap();
        writeln!(stdin, "{{\"landmarks\": [[1, 2]]}}").unwrap();
        writeln!(stdin, "{{\"utime\": 2000, \"landmarks\": null}}").unwrap();
        drop(stdin);
        let out = kids.wait("tracker");
        assert!(out.status.success(), "ends with its input");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("line 2:"), "{err}");
        tap.until("two samples", |seen| {
            decoded::<HandPoseT>(seen, channels::HAND_POSE).len() == 2
        });
        let h: Vec<HandPoseT> = tap.decoded(channels::HAND_POSE);
        assert!(h[0].tracking && h[0].utime == 1000 && (h[0].confidence - 0.8).abs() < 1e-6);
        assert!(h[0].fingers.iter().all(|f| *f < 0.05), "{:?}", h[0].fingers);
        assert!(!h[1].tracking && h[1].utime == 2000);
        assert_eq!((h[0].seq, h[1].seq), (1, 2));
    });
}

#[test]
fn every_node_leaves_when_its_supervisor_is_killed() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (rig_pid, lines) = rig_up(&mut kids, net, &[], &[]);
        tap.until("all four nodes started", |_| {
            pid_of(&lines, "tracker").is_some()
        });
        tap.until("a heartbeat from the tracker", |seen| {
            decoded::<HeartbeatT>(seen, channels::HEARTBEAT)
                .iter()
                .any(|h| h.node == "tracker")
        });
        Command::new("kill")
            .args(["-9", &rig_pid.to_string()])
            .status()
            .unwrap();
        // Each node notices that its parent is gone and says so on its way out.
        tap.until("a STOPPING heartbeat from every node", |seen| {
            let beats = decoded::<HeartbeatT>(seen, channels::HEARTBEAT);
            ["mico", "world", "planner", "tracker"].iter().all(|n| {
                beats
                    .iter()
                    .any(|h| h.node == *n && h.state == HeartbeatT::STATE_STOPPING)
            })
        });
    });
}

#[test]
fn a_dead_node_is_restarted_up_to_the_limit_then_left_dead_and_said_so() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (_, lines) = rig_up(&mut kids, net, &[], &["--restarts", "1"]);
        let said = |what: &str| lines.lock().unwrap().iter().any(|l| l.contains(what));
        tap.until("the planner's heartbeat", |seen| {
            decoded::<HeartbeatT>(seen, channels::HEARTBEAT)
                .iter()
                .any(|h| h.node == "planner")
        });
        let kill = |pid: u32| {
            assert!(Command::new("kill")
                .args(["-9", &pid.to_string()])
                .status()
                .unwrap()
                .success());
        };
        kill(pid_of(&lines, "planner").unwrap());
        tap.until("the restart", |_| said("rig: restarted planner (pid "));
        let again: u32 = lines
            .lock()
            .unwrap()
            .iter()
            .find_map(|l| {
                l.strip_prefix("rig: restarted planner (pid ")?
                    .split(')')
                    .next()?
                    .parse()
                    .ok()
            })
            .unwrap();
        // The new planner is up: its first heartbeat again.
        let mark = tap.seen.lock().unwrap().len();
        tap.until("the new planner's first heartbeat", |seen| {
            decoded::<HeartbeatT>(&seen[mark..], channels::HEARTBEAT)
                .iter()
                .any(|h| h.node == "planner" && h.seq == 1)
        });
        kill(again);
        tap.until("the limit said", |_| {
            said("rig: node planner not started again (1 restarts allowed, 1 used)")
        });
        assert_eq!(
            lines
                .lock()
                .unwrap()
                .iter()
                .filter(|l| l.starts_with("rig: restarted"))
                .count(),
            1
        );
    });
}
