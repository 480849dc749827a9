//! The MICO driver on Kinova's SDK, against the stand-in SDK (`kinova-standin`, the same C
//! symbols and layouts around the simulated arm, every call recorded), as processes on real
//! multicast: `rig up --kinova-sdk` runs a whole trial; an e-stop erases the arm's trajectory
//! queue within one control period; a planner killed with -9 halts the arm through the SDK
//! (watchdog); the rig's SIGTERM closes the SDK; no arm and a library without the SDK's symbols
//! stop the node with the code or the symbol named.

use std::ffi::OsStr;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};

use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, EstopT, HeartbeatT};
use rig::clock::{Clock, WallClock};
use telestudy_tests::bus::{decoded, kill_planner_once_moving, rig_up, Tap};
use telestudy_tests::harness::{telestudy_bin, Children, TestNet};
use telestudy_tests::kinova::{calls, sdk_without_symbols, standin_sdk, Call};
use telestudy_tests::multicast_test;

fn estop(engage: bool) -> EstopT {
    EstopT {
        // Now: the driver refuses a reset older than its watchdog's period (a replayed one).
        utime: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as i64),
        seq: 1,
        engage,
        source: "test".into(),
        reason: "e2e".into(),
    }
}

fn is_send(c: &Call) -> bool {
    c.name == "SendAdvanceTrajectory" || c.name == "SendBasicTrajectory"
}

/// The calls after the rig's SIGTERM end with the arm stopped and the API closed.
fn closes_cleanly(all: &[Call]) {
    let names: Vec<&str> = all.iter().rev().take(3).map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        ["CloseAPI", "StopControlAPI", "EraseAllTrajectories"],
        "the last calls: {:?}",
        &all[all.len().saturating_sub(5)..]
    );
    assert!(all.iter().rev().take(3).all(|c| c.code == 1));
}

/// `rig up --kinova-sdk <the stand-in>` with `extra` arguments: its folder (kept while it
/// lives), the stand-in's call log, the supervisor's pid and its lines.
fn standin_rig(
    kids: &mut Children,
    net: &TestNet,
    extra: &[&str],
) -> (tempfile::TempDir, PathBuf, u32, Arc<Mutex<Vec<String>>>) {
    let dir = tempfile::tempdir().unwrap();
    let sdk = standin_sdk(dir.path());
    let log = dir.path().join("calls.log");
    let sdk_arg = sdk.display().to_string();
    let mut args = vec!["--kinova-sdk", &sdk_arg];
    args.extend(extra);
    let (pid, lines) = rig_up(kids, net, &[("KINOVA_STANDIN_LOG", log.as_os_str())], &args);
    (dir, log, pid, lines)
}

#[test]
fn the_stand_in_sdk_runs_a_whole_trial_and_the_estop_erases_the_queue() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        let (_dir, log, rig_pid, lines) = standin_rig(&mut kids, net, &[]);
        tap.until("the tracker's heartbeat (every node up)", |seen| {
            decoded::<HeartbeatT>(seen, channels::HEARTBEAT)
                .iter()
                .any(|h| h.node == "tracker")
        });
        let trial = Command::new(telestudy_bin())
            .args(["rig", "trial", "--lcm-url", &net.url])
            .args([
                "--task",
                "use",
                "--controller",
                "knitro",
                "--timeout-s",
                "90",
            ])
            .stderr(Stdio::inherit())
            .output()
            .unwrap();
        assert!(trial.status.success());
        let outcome: serde_json::Value = serde_json::from_slice(&trial.stdout).unwrap();
        assert_eq!(outcome["success"], true, "{outcome}");
        assert_eq!(outcome["end"], "grasped", "{outcome}");

        // The opening sequence, and the trial through the SDK: positions sent with their
        // speed caps, fingers closed on the cup.
        let all = calls(&log);
        let opening: Vec<&str> = all.iter().take(6).map(|c| c.name.as_str()).collect();
        assert_eq!(
            opening,
            [
                "InitAPI",
                "GetDevices",
                "SetActiveDevice",
                "StartControlAPI",
                "SetCartesianControl",
                "MoveHome"
            ]
        );
        assert!(all.iter().all(|c| c.code == 1), "every call succeeded");
        let sends: Vec<&Call> = all.iter().filter(|c| is_send(c)).collect();
        assert!(sends.len() > 10, "{} points sent", sends.len());
        assert!(sends
            .iter()
            .all(|c| c.detail.contains("type=1 ") && c.detail.ends_with("limits=1")));
        let closed = sends.iter().any(|c| {
            let f = c.detail.split("fingers=").nth(1).unwrap_or("");
            f.split(' ')
                .next()
                .unwrap_or("")
                .split(',')
                .any(|v| v.parse::<f64>().unwrap_or(0.0) > 3000.0)
        });
        assert!(closed, "the fingers were told to close");

        // E-stop: the queue is erased before the arm's next control step but one, and nothing
        // is sent while latched.
        let before = WallClock.now_utime();
        tap.lcm.publish(channels::ESTOP, &estop(true)).unwrap();
        tap.until("the latch", |seen| {
            decoded::<ArmStatusT>(seen, channels::MICO_STATUS)
                .iter()
                .any(|s| s.estop_latched)
        });
        let mark = tap.seen.lock().unwrap().len();
        tap.until("three status reports while latched", |seen| {
            decoded::<ArmStatusT>(&seen[mark..], channels::MICO_STATUS).len() >= 3
        });
        let all = calls(&log);
        let after: Vec<&Call> = all.iter().filter(|c| c.utime >= before).collect();
        // The replace feed erases before each new target too (erase, then the send at once):
        // one may fall between the publish and the latch. The halt's erase is the one no send
        // follows.
        let erase = (0..after.len())
            .find(|&i| {
                after[i].name == "EraseAllTrajectories"
                    && !after.get(i + 1).is_some_and(|c| is_send(c))
            })
            .expect("the e-stop erased the queue");
        let steps = after[..erase]
            .iter()
            .filter(|c| c.name == "GetCartesianPosition")
            .count();
        assert!(steps <= 1, "{steps} control steps before the erase");
        assert!(
            !after[erase..].iter().any(|c| is_send(c)),
            "a point was sent while latched"
        );
        println!(
            "e-stop published → EraseAllTrajectories: {} µs",
            after[erase].utime - before
        );

        Command::new("kill")
            .args(["-TERM", &rig_pid.to_string()])
            .status()
            .unwrap();
        let out = kids.wait("rig");
        assert_eq!(out.status.code(), Some(0), "{:?}", lines.lock().unwrap());
        closes_cleanly(&calls(&log));
    });
}

#[test]
fn a_killed_planner_halts_the_arm_through_the_sdk() {
    multicast_test!(|net| {
        let tap = Tap::new(net);
        let mut kids = Children::new();
        // Not restarted: what the watchdog left is what is checked.
        let (_dir, log, rig_pid, lines) =
            standin_rig(&mut kids, net, &["--loop-trials", "--restarts", "0"]);
        let killed_at = kill_planner_once_moving(&tap, &lines);
        let mark = tap.seen.lock().unwrap().len();
        tap.until("three status reports after the halt", |seen| {
            decoded::<ArmStatusT>(&seen[mark..], channels::MICO_STATUS).len() >= 3
        });
        let all = calls(&log);
        let last_send = all
            .iter()
            .rposition(is_send)
            .expect("points were sent before the kill");
        let erase = all[last_send..]
            .iter()
            .position(|c| c.name == "EraseAllTrajectories")
            .map(|i| last_send + i)
            .expect("the watchdog erased the queue");
        assert!(
            all[erase].utime >= killed_at,
            "the erase came after the kill"
        );
        assert!(!all[erase..].iter().any(is_send));

        Command::new("kill")
            .args(["-TERM", &rig_pid.to_string()])
            .status()
            .unwrap();
        let out = kids.wait("rig");
        assert_eq!(out.status.code(), Some(1), "the dead planner fails the run");
        let text = lines.lock().unwrap().join("\n");
        assert!(
            text.lines()
                .any(|l| l.starts_with("rig: mico (pid ") && l.ends_with("stopped: exit 0")),
            "{text}"
        );
        closes_cleanly(&calls(&log));
    });
}

/// `node mico --kinova-sdk DIR` with `env`: its exit code and standard error.
fn node_mico(sdk: &std::path::Path, env: &[(&str, &OsStr)]) -> (Option<i32>, String) {
    let out = Command::new(telestudy_bin())
        .args(["node", "mico", "--kinova-sdk"])
        .arg(sdk)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn no_arm_a_foreign_library_and_a_missing_comm_layer_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let sdk = standin_sdk(dir.path());
    let log = dir.path().join("calls.log");
    let (code, err) = node_mico(
        &sdk,
        &[
            ("KINOVA_STANDIN_ARM", OsStr::new("none")),
            ("KINOVA_STANDIN_LOG", log.as_os_str()),
        ],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("InitAPI failed with 1015 (ERROR_NO_DEVICE_FOUND)"),
        "{err}"
    );
    assert!(err.contains("udev rule"), "what to check: {err}");
    // As kinova-ros does: the API closed whatever InitAPI said.
    let names: Vec<String> = calls(&log).into_iter().map(|c| c.name).collect();
    assert_eq!(names, ["InitAPI", "CloseAPI"]);

    let foreign = sdk_without_symbols(dir.path());
    let (code, err) = node_mico(&foreign, &[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("has no symbol InitAPI"), "{err}");

    std::fs::remove_file(sdk.join(kinova::COMM_LAYER)).unwrap();
    let (code, err) = node_mico(&sdk, &[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("no USBCommLayerUbuntu.so in the Kinova SDK folder"),
        "{err}"
    );
}
