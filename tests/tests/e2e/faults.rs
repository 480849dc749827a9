//! Faults in the middle of a trial, each with what the rig and the session must do (decided in
//! ARCHITECTURE.md, "Faults"): the rig is `rig up --sim` (the supervisor, which restarts a dead
//! node) and the session runs against it (`session run --sim --remote --auto`), both at 4× on
//! one host's loopback, where a tap sees the arm; the laptop cut off is in `lan.rs`. Every
//! fault leaves the database intact (`PRAGMA integrity_check`), every trial committed exactly
//! once with its questionnaire, and the arm halted within the MICO's watchdog period where
//! its input stopped.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmCommandT, ArmStatusT, HeartbeatT};
use planner::{Controller, Task};
use telestudy_tests::bus::{decoded, pid_of, rig_up, Tap};
use telestudy_tests::fixtures::{count, s, small_protocol, sql, study, telestudy};
use telestudy_tests::harness::{Children, TestNet};
use telestudy_tests::multicast_test;

/// The rig's and the session's clocks run this much faster than the wall clock.
const SCALE: f64 = 4.0;
/// The MICO driver's watchdog (rig::mico::MicoConfig), µs of the rig's clock.
const WATCHDOG_US: i64 = 250_000;
/// The trials of the study: three `use` trials under KNITRO.
const TRIALS: i64 = 3;

/// A rig, a session running against it, and what both said.
struct Fault {
    tap: Tap,
    kids: Children,
    rig: Arc<Mutex<Vec<String>>>,
    session: Arc<Mutex<Vec<String>>>,
    db: PathBuf,
    _dir: tempfile::TempDir,
}

impl Fault {
    fn start(net: &TestNet) -> Fault {
        let dir = tempfile::tempdir().unwrap();
        let protocol = small_protocol(dir.path(), |p| {
            p.design.blocks = vec![Controller::Knitro];
            p.design.tasks = vec![Task::Use];
            p.design.trials_per_task = TRIALS as u32;
        });
        let db = study(dir.path(), &protocol);
        let tap = Tap::new(net);
        let epoch = now_us().to_string();
        let scale = SCALE.to_string();
        let time = ["--time-scale", &scale, "--time-epoch", &epoch];
        let mut kids = Children::new();
        let mut rig_args = vec!["--participant-seed", "3"];
        rig_args.extend(time);
        let (_, rig) = rig_up(&mut kids, net, &[], &rig_args);
        let child = kids.spawn(
            "session",
            telestudy(&["session", "run", "--db", s(&db), "--participant", "P01"])
                .args(["--sim", "--remote", "--auto", "--lcm-url", &net.url])
                .args(time)
                .stdout(Stdio::piped()),
        );
        let session: Arc<Mutex<Vec<String>>> = Arc::default();
        let lines = Arc::clone(&session);
        let out = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                lines.lock().unwrap().push(line);
            }
        });
        Fault {
            tap,
            kids,
            rig,
            session,
            db,
            _dir: dir,
        }
    }

    /// Waits for the MICO's watchdog halt after `mark`; how long after the last command
    /// taken it came ([`watchdog_halt`]).
    fn until_watchdog(&self, mark: usize) -> i64 {
        self.tap.until("the watchdog's halt", |seen| {
            decoded::<ArmStatusT>(&seen[mark..], channels::MICO_STATUS)
                .iter()
                .any(|s| s.fault.starts_with("watchdog"))
        });
        watchdog_halt(&self.tap.seen.lock().unwrap(), mark)
    }

    fn said(&self, what: &str) -> bool {
        self.session
            .lock()
            .unwrap()
            .iter()
            .any(|l| l.contains(what))
    }

    /// Waits until the first trial runs and the arm moves on its commands; the seen messages'
    /// count then.
    fn until_moving(&self) -> usize {
        self.tap.until("trial 1 started", |_| self.said("trial 1:"));
        let mark = self.tap.seen.lock().unwrap().len();
        self.tap.until("the arm moving on commands", |seen| {
            decoded::<ArmStatusT>(&seen[mark..], channels::MICO_STATUS)
                .iter()
                .any(|s| s.state == ArmStatusT::STATE_MOVING && s.last_command_seq > 10)
        });
        self.tap.seen.lock().unwrap().len()
    }

    /// Waits for the session's end and checks what every fault must leave: the database
    /// intact, each trial committed once with all its answers. The aborted runs' reasons.
    fn finish(&mut self) -> Vec<String> {
        self.tap
            .until("the session's end", |_| self.said("session complete"));
        let out = self.kids.wait("session");
        assert!(
            out.status.success(),
            "{}",
            self.session.lock().unwrap().join("\n")
        );
        let db = &self.db;
        assert_eq!(sql(db, "PRAGMA integrity_check"), ["ok"]);
        assert_eq!(count(db, "SELECT count(*) FROM trial_results"), TRIALS);
        assert_eq!(
            count(db, "SELECT count(DISTINCT trial_id) FROM trial_results"),
            TRIALS
        );
        assert_eq!(
            count(db, "SELECT count(*) FROM runs WHERE state = 'committed'"),
            TRIALS
        );
        let items = count(db, "SELECT count(*) FROM likert_items");
        assert_eq!(
            count(db, "SELECT count(*) FROM likert_answers"),
            TRIALS * items
        );
        sql(
            db,
            "SELECT abort_reason FROM runs WHERE state = 'aborted' ORDER BY id",
        )
    }
}

/// The figures of a fault for the notes and ARCHITECTURE.md's table: runs tried, committed,
/// aborted (why), per channel what was logged and what was counted lost.
fn figures(db: &std::path::Path, fault: &str, arm: &str) {
    let runs = count(db, "SELECT count(*) FROM runs");
    let aborted = sql(db, "SELECT abort_reason FROM runs WHERE state = 'aborted'");
    let channels = sql(
        db,
        "SELECT channel, sum(received), sum(seq_gaps) FROM log_publishers GROUP BY 1 ORDER BY 1",
    );
    eprintln!(
        "FIGURES {fault}: runs {runs}, committed {TRIALS}, aborted {aborted:?}; logged/lost per \
         channel {channels:?}; committed rows lost 0; arm {arm}"
    );
}

fn now_us() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as i64
}

fn kill(signal: &str, pid: u32) {
    let st = Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {signal} {pid}");
}

/// The watchdog's halt after `mark`: how long after the last command the driver took it
/// halted (µs of the rig's clock), which must be within the watchdog's period (and a
/// control step).
fn watchdog_halt(seen: &[lcm::RawMessage], mark: usize) -> i64 {
    let status = decoded::<ArmStatusT>(&seen[mark..], channels::MICO_STATUS);
    let halt = status
        .iter()
        .find(|s| s.fault.starts_with("watchdog"))
        .expect("a watchdog halt");
    let cmds = decoded::<ArmCommandT>(seen, channels::MICO_COMMAND);
    let last = cmds
        .iter()
        .rev()
        .find(|c| c.seq == halt.last_command_seq)
        .expect("the last command taken");
    let silence = halt.utime - last.utime;
    assert!(
        (WATCHDOG_US..=WATCHDOG_US + 50_000).contains(&silence),
        "halted {silence} µs after the last command"
    );
    silence
}

/// Wall-clock time for `rig_s` seconds of the rig's clock: a fault's length, not a wait for
/// anything.
fn hold(rig_s: f64) {
    std::thread::sleep(std::time::Duration::from_secs_f64(rig_s / SCALE));
}

#[test]
fn a_killed_planner_halts_the_arm_is_restarted_and_its_trial_runs_again() {
    multicast_test!(|net| {
        let mut f = Fault::start(net);
        let mark = f.until_moving();
        kill("-9", pid_of(&f.rig, "planner").unwrap());
        let silence = f.until_watchdog(mark);
        f.tap.until("the supervisor's restart", |_| {
            f.rig
                .lock()
                .unwrap()
                .iter()
                .any(|l| l.starts_with("rig: restarted planner (pid "))
        });
        let aborted = f.finish();
        figures(
            &f.db,
            "planner killed",
            &format!("halted {silence} µs after its last command"),
        );
        assert_eq!(aborted.len(), 1, "{aborted:?}");
        assert!(aborted[0].contains("planner"), "{aborted:?}");
    });
}

#[test]
fn a_killed_driver_is_restarted_and_its_trial_runs_again() {
    multicast_test!(|net| {
        let mut f = Fault::start(net);
        let mark = f.until_moving();
        let old = pid_of(&f.rig, "mico").unwrap();
        let killed = now_us();
        kill("-9", old);
        // The restarted driver's arm is at rest from its first status.
        f.tap.until("the new driver's status", |seen| {
            decoded::<HeartbeatT>(&seen[mark..], channels::HEARTBEAT)
                .iter()
                .any(|h| h.node == "mico" && h.seq == 1)
        });
        let restarted_in = now_us() - killed;
        let aborted = f.finish();
        let seen = f.tap.seen.lock().unwrap();
        // Every status of the new driver before its first command: not moving.
        let first_beat = seen[mark..]
            .iter()
            .position(|m| {
                m.channel == channels::HEARTBEAT
                    && HeartbeatT::decode(&m.data).is_ok_and(|h| h.node == "mico" && h.seq == 1)
            })
            .unwrap();
        let after = decoded::<ArmStatusT>(&seen[mark + first_beat..], channels::MICO_STATUS);
        assert!(after
            .iter()
            .take_while(|s| s.last_command_seq < 0)
            .all(|s| s.state != ArmStatusT::STATE_MOVING));
        figures(
            &f.db,
            "driver killed",
            &format!("gone with its driver; a new one up {restarted_in} µs (wall) later, at rest"),
        );
        assert_eq!(aborted.len(), 1, "{aborted:?}");
        assert!(aborted[0].contains("mico"), "{aborted:?}");
    });
}

#[test]
fn a_tracker_dark_for_two_seconds_halts_the_arm_and_its_trial_goes_on() {
    multicast_test!(|net| {
        let mut f = Fault::start(net);
        let mark = f.until_moving();
        let tracker = pid_of(&f.rig, "tracker").unwrap();
        kill("-STOP", tracker);
        hold(2.0);
        kill("-CONT", tracker);
        let silence = f.until_watchdog(mark);
        let aborted = f.finish();
        let db = f.db.clone();
        figures(
            &f.db,
            "tracker dark 2 s",
            &format!("halted {silence} µs after its last command"),
        );
        // Shorter than the heartbeat timeout: the trial is judged as it went (the hand was out
        // of view), nothing aborted, nothing of the tracker's lost.
        assert!(aborted.is_empty(), "{aborted:?}");
        assert_eq!(
            count(
                &db,
                "SELECT seq_gaps FROM log_publishers WHERE publisher = 'tracker' AND channel = 'HAND_POSE'"
            ),
            0
        );
    });
}

#[test]
fn a_node_flooding_a_channel_at_10_khz_for_5_s_loses_nothing_committed() {
    multicast_test!(|net| {
        let mut f = Fault::start(net);
        f.until_moving();
        // A node gone wrong: heartbeats at 10 kHz for 5 s of the wall clock.
        let start = std::time::Instant::now();
        let mut sent = 0i64;
        while start.elapsed() < std::time::Duration::from_secs(5) {
            let due = (start.elapsed().as_secs_f64() * 10_000.0) as i64;
            while sent < due {
                sent += 1;
                let h = HeartbeatT {
                    utime: now_us(),
                    seq: sent,
                    node: "flood".into(),
                    ..HeartbeatT::default()
                };
                f.tap.lcm.publish(channels::HEARTBEAT, &h).unwrap();
            }
            // Pacing the flood (its rate is the fault), and the tap keeps up with the bus.
            f.tap
                .lcm
                .handle_timeout(std::time::Duration::from_micros(100))
                .unwrap();
        }
        let aborted = f.finish();
        let db = f.db.clone();
        // The rig's own messages got through: nothing to abort.
        assert!(aborted.is_empty(), "{aborted:?}");
        // The flood is in the log, or counted lost (a gap), never more than was sent; a loss
        // at its very end no later message reveals (what a heartbeat count would).
        let rows = sql(
            &db,
            "SELECT received, seq_gaps FROM log_publishers WHERE publisher = 'flood'",
        );
        let cells: Vec<i64> = rows[0].split(',').map(|c| c.parse().unwrap()).collect();
        let dropped = count(&db, "SELECT dropped FROM log_stats");
        figures(
            &db,
            &format!(
                "flood: {sent} sent, {} logged, {} lost, {dropped} dropped by the writer",
                cells[0], cells[1]
            ),
            "not halted (its input stayed fresh)",
        );
        assert!(
            cells[0] > 0 && cells[0] + cells[1] <= sent,
            "{sent} sent: {rows:?}"
        );
    });
}
