//! What the rig's end-to-end tests share: a tap on the bus, `rig up` as a child.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{Lcm, Message, RawMessage};
use lcmtypes::channels;
use lcmtypes::telestudy::ArmStatusT;

use crate::harness::{telestudy_bin, Children, TestNet};

/// Everything on the bus, in arrival order.
pub struct Tap {
    pub lcm: Lcm,
    pub seen: Arc<Mutex<Vec<RawMessage>>>,
    _sub: lcm::Subscription,
}

impl Tap {
    pub fn new(net: &TestNet) -> Tap {
        let lcm = Lcm::new(Some(&net.url)).unwrap();
        let seen: Arc<Mutex<Vec<RawMessage>>> = Arc::default();
        let s = Arc::clone(&seen);
        let sub = lcm
            .subscribe_raw(".*", move |m| s.lock().unwrap().push(m))
            .unwrap();
        Tap {
            lcm,
            seen,
            _sub: sub,
        }
    }

    /// Handles messages until `done` holds (giving up after 120 s: a hang guard, not a
    /// measurement).
    pub fn until(&self, what: &str, done: impl Fn(&[RawMessage]) -> bool) {
        let give_up = std::time::Instant::now() + Duration::from_secs(120);
        while std::time::Instant::now() < give_up {
            if done(&self.seen.lock().unwrap()) {
                return;
            }
            self.lcm.handle_timeout(Duration::from_millis(100)).unwrap();
        }
        assert!(
            done(&self.seen.lock().unwrap()),
            "timed out waiting for {what}"
        );
    }

    pub fn decoded<T: Message>(&self, channel: &str) -> Vec<T> {
        self.seen
            .lock()
            .unwrap()
            .iter()
            .filter(|m| m.channel == channel)
            .filter_map(|m| T::decode(&m.data).ok())
            .collect()
    }
}

pub fn decoded<T: Message>(seen: &[RawMessage], channel: &str) -> Vec<T> {
    seen.iter()
        .filter(|m| m.channel == channel)
        .filter_map(|m| T::decode(&m.data).ok())
        .collect()
}

/// `rig up --sim` (with `env` and `extra` arguments) with its stdout collected line by line.
pub fn rig_up(
    kids: &mut Children,
    net: &TestNet,
    env: &[(&str, &std::ffi::OsStr)],
    extra: &[&str],
) -> (u32, Arc<Mutex<Vec<String>>>) {
    let child = kids.spawn(
        "rig",
        Command::new(telestudy_bin())
            .args(["rig", "up", "--sim", "--lcm-url", &net.url])
            .args(extra)
            .envs(env.iter().copied())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    );
    let pid = child.id();
    let lines: Arc<Mutex<Vec<String>>> = Arc::default();
    let l = Arc::clone(&lines);
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            l.lock().unwrap().push(line);
        }
    });
    (pid, lines)
}

/// The pid `rig up` said it started `node` with.
pub fn pid_of(lines: &Mutex<Vec<String>>, node: &str) -> Option<u32> {
    let prefix = format!("rig: started {node} (pid ");
    lines
        .lock()
        .unwrap()
        .iter()
        .find_map(|l| l.strip_prefix(&prefix)?.strip_suffix(')')?.parse().ok())
}

/// Once the arm moves on the planner's commands, kills the planner (`kill -9`) and waits for
/// the MICO driver's watchdog halt. Returns when the kill was sent (µs since the epoch).
pub fn kill_planner_once_moving(tap: &Tap, lines: &Mutex<Vec<String>>) -> i64 {
    tap.until("the arm moving on commands", |seen| {
        decoded::<ArmStatusT>(seen, channels::MICO_STATUS)
            .iter()
            .any(|s| s.state == ArmStatusT::STATE_MOVING && s.last_command_seq > 10)
    });
    let planner = pid_of(lines, "planner").expect("the supervisor says where the planner is");
    let killed = Command::new("kill")
        .args(["-9", &planner.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let at = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64);
    tap.until("the watchdog's halt", |seen| {
        decoded::<ArmStatusT>(seen, channels::MICO_STATUS)
            .iter()
            .any(|s| s.fault.starts_with("watchdog"))
    });
    at
}
