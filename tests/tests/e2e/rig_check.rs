//! `telestudy rig check` on real multicast: every check passes on a healthy simulated rig (the
//! operator's hand in view, as the experimenter holds one for the check); a stopped tracker, a
//! stopped driver, a node whose clock is off and no rig at all fail their own lines and the
//! exit code; `session run` on a live rig checks first and stops when told to.

use std::io::Write as _;
use std::process::{Command, Output, Stdio};

use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, HeartbeatT};
use rig::clock::{Clock, WallClock};
use telestudy_tests::bus::{decoded, pid_of, rig_up, Tap};
use telestudy_tests::fixtures::{count, s, small_protocol, study, telestudy};
use telestudy_tests::harness::{telestudy_bin, Children, TestNet};
use telestudy_tests::multicast_test;

fn rig_check(net: &TestNet, extra: &[&str]) -> Output {
    Command::new(telestudy_bin())
        .args(["rig", "check", "--lcm-url", &net.url])
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

/// The names of the lines that failed, and whether the exit code said so.
fn failures(out: &Output) -> Vec<String> {
    let text = String::from_utf8_lossy(&out.stdout);
    let failed: Vec<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix("FAIL  "))
        .map(|l| l.split("  ").next().unwrap_or("").trim().to_string())
        .collect();
    assert_eq!(
        out.status.success(),
        failed.is_empty(),
        "the exit code follows the lines: {text}"
    );
    assert!(text.lines().count() >= 14, "one line per check: {text}");
    failed
}

fn signal(sig: &str, pid: u32) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// Waits until the rig's four nodes beat and the arm reports.
fn wait_for_rig(tap: &Tap) {
    tap.until("every node's heartbeat and the arm's status", |seen| {
        let beats: Vec<HeartbeatT> = decoded(seen, channels::HEARTBEAT);
        ["mico", "world", "planner", "tracker"]
            .iter()
            .all(|n| beats.iter().any(|b| b.node == *n))
            && !decoded::<ArmStatusT>(seen, channels::MICO_STATUS).is_empty()
    });
}

#[test]
fn a_healthy_rig_passes_and_a_stopped_tracker_or_driver_fails() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (_, lines) = rig_up(&mut kids, net, &[], &["--hand-in-view"]);
        wait_for_rig(&tap);

        let healthy = rig_check(net, &[]);
        assert_eq!(failures(&healthy), Vec::<String>::new());
        let text = String::from_utf8_lossy(&healthy.stdout);
        assert!(text.contains("e-stop round trip"), "{text}");
        assert!(
            text.ends_with("rig check: all 18 checks passed\n"),
            "{text}"
        );

        let tracker = pid_of(&lines, "tracker").unwrap();
        signal("-STOP", tracker);
        let f = failures(&rig_check(net, &[]));
        for line in ["tracker rate", "a hand tracked", "heartbeat tracker"] {
            assert!(f.iter().any(|n| n == line), "{line} not failed: {f:?}");
        }
        assert!(
            !f.iter()
                .any(|n| n.starts_with("arm") || n == "e-stop round trip"),
            "{f:?}"
        );
        signal("-CONT", tracker);

        let mico = pid_of(&lines, "mico").unwrap();
        signal("-STOP", mico);
        let f = failures(&rig_check(net, &[]));
        for line in [
            "arm answers",
            "arm inside the workspace",
            "e-stop round trip",
            "heartbeat mico",
        ] {
            assert!(f.iter().any(|n| n == line), "{line} not failed: {f:?}");
        }
        assert!(!f.iter().any(|n| n.starts_with("tracker")), "{f:?}");
        signal("-CONT", mico);
    });
}

#[test]
fn a_node_whose_clock_is_off_fails_its_clock_line() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let node = |kids: &mut Children, name: &str, args: &[&str]| {
            kids.spawn(
                name,
                Command::new(telestudy_bin())
                    .args(["node"])
                    .args(args)
                    .args(["--lcm-url", &net.url])
                    .stdin(Stdio::null())
                    .stdout(Stdio::null()),
            );
        };
        node(&mut kids, "mico", &["mico", "--sim"]);
        node(&mut kids, "world", &["world"]);
        node(&mut kids, "planner", &["planner"]);
        // A host whose clock runs 0.01 % fast since an epoch 1000 s ago: 100 ms ahead.
        let epoch = (WallClock.now_utime() - 1_000_000_000).to_string();
        node(
            &mut kids,
            "tracker",
            &[
                "tracker",
                "--source",
                "sim",
                "--hand-in-view",
                "--time-scale",
                "1.0001",
                "--time-epoch",
                &epoch,
            ],
        );
        wait_for_rig(&tap);
        let f = failures(&rig_check(net, &[]));
        assert!(f.iter().any(|n| n == "clock tracker"), "{f:?}");
        assert!(
            !f.iter().any(|n| n == "clock mico" || n == "clock planner"),
            "{f:?}"
        );
    });
}

#[test]
fn no_rig_at_all_fails_every_check_of_the_rig() {
    multicast_test!(|net| {
        let out = rig_check(net, &["--listen-s", "0.5", "--hosts", "2"]);
        let f = failures(&out);
        let text = String::from_utf8_lossy(&out.stdout);
        let lines = text
            .lines()
            .filter(|l| l.starts_with("PASS") || l.starts_with("FAIL"));
        // Everything but the multicast route (the namespace has one) fails, the TTL too:
        // ttl=0 cannot span two hosts.
        assert_eq!(f.len(), lines.count() - 1, "{text}");
        assert!(f.iter().any(|n| n == "multicast ttl"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("checks failed"), "{err}");
    });
}

#[test]
fn a_live_session_checks_the_rig_first_and_stops_when_told() {
    multicast_test!(|net| {
        let dir = tempfile::tempdir().unwrap();
        let protocol = small_protocol(dir.path(), |_| {});
        let db = study(dir.path(), &protocol);
        let mut child = telestudy(&[
            "session",
            "run",
            "--db",
            s(&db),
            "--participant",
            "P01",
            "--line",
            "--lcm-url",
            &net.url,
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
        child.stdin.take().unwrap().write_all(b"n\n").unwrap();
        let out = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(stdout.contains("FAIL  heartbeat mico"), "{stdout}");
        assert!(stdout.contains("Run the session anyway? [y/N]"), "{stdout}");
        assert!(
            stderr.contains("stopped before the session: rig check failed"),
            "{stderr}"
        );
        assert_eq!(count(&db, "SELECT count(*) FROM sessions"), 0);
        assert_eq!(count(&db, "SELECT count(*) FROM runs"), 0);
    });
}
