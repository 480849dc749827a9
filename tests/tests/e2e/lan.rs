//! The rig on a lab LAN ([`telestudy_tests::lan`]): the simulated tracker on the camera PC,
//! planner, MICO driver and world on the robot PC, the session on the experimenter's laptop,
//! each its own network namespace with `ttl=1`, joined by the impairing switch. A whole session
//! (a training trial, three trials, their questionnaires) runs across it, and what its log
//! counts as lost is what the switch dropped on the way to the laptop.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::Stdio;

use lcm::Message;
use lcmtypes::telestudy::HeartbeatT;
use planner::{Controller, Task};
use telestudy_tests::fixtures::{count, s, small_protocol, sql, study};
use telestudy_tests::harness::{telestudy_bin, Children};
use telestudy_tests::lan::{Impairment, Lan};
use telestudy_tests::multicast_test;

const CAMERA: usize = 0;
const ROBOT: usize = 1;
const LAPTOP: usize = 2;

/// The session's clocks run this much faster than the wall clock (the whole rig agrees).
const SCALE: &str = "4";

/// Runs a session of one training trial and three `use` trials under KNITRO across a LAN
/// impaired by `imp` (the tracker with `tracker_extra` arguments); `before` runs once the
/// nodes are started, before the session (with the rig's `--time-epoch`), `during` when the
/// session says trial 2 (the first after training) started. Checks what every session must
/// hold and returns the LAN (its relay still counting), the study's folder, its database and
/// what the session printed.
fn session_across(
    port: u16,
    imp: &Impairment,
    tracker_extra: &[&str],
    before: impl FnOnce(&Lan, &str),
    during: impl FnOnce(&mut Lan),
) -> (Lan, tempfile::TempDir, std::path::PathBuf, String) {
    let mut lan = Lan::new(&["camera", "robot", "laptop"], port, imp);
    let dir = tempfile::tempdir().unwrap();
    let protocol = small_protocol(dir.path(), |p| {
        p.design.blocks = vec![Controller::Knitro];
        p.design.tasks = vec![Task::Use];
        p.design.trials_per_task = 3;
        p.design.training_per_task = 1;
    });
    let db = study(dir.path(), &protocol);
    let epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros()
        .to_string();
    let shared: Vec<String> = [
        "--lcm-url",
        &lan.url,
        "--time-scale",
        SCALE,
        "--time-epoch",
        &epoch,
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let mut kids = Children::new();
    for node in rig::topology::Topology::sim(3, 30.0).children(&shared) {
        let (host, extra) = if node.name == "tracker" {
            (CAMERA, tracker_extra)
        } else {
            (ROBOT, &[][..])
        };
        kids.spawn(
            &node.name,
            lan.command(host, telestudy_bin())
                .args(&node.args)
                .args(extra)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::inherit()),
        );
    }
    before(&lan, &epoch);
    let mut session = lan
        .command(LAPTOP, telestudy_bin())
        .args(["session", "run", "--db", s(&db), "--participant", "P01"])
        .args(["--sim", "--remote", "--auto", "--lcm-url", &lan.url])
        .args(["--time-scale", SCALE, "--time-epoch", &epoch])
        .env_remove("TELESTUDY_DB")
        .env_remove("LCM_DEFAULT_URL")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    // Its lines as they come: `during` runs when trial 2 starts.
    let mut stdout = String::new();
    let mut during = Some(during);
    for line in BufReader::new(session.stdout.take().unwrap())
        .lines()
        .map_while(Result::ok)
    {
        if line.starts_with("trial 2:") && line.ends_with("started") {
            if let Some(f) = during.take() {
                f(&mut lan);
            }
        }
        stdout.push_str(&line);
        stdout.push('\n');
    }
    let status = session.wait().unwrap();
    assert!(status.success(), "{stdout}");
    assert!(stdout.contains("session complete"), "{stdout}");
    // The rig's nodes stay up on their hosts until the test ends (as on a lab's PCs).
    drop(kids);
    assert_eq!(sql(&db, "PRAGMA integrity_check"), ["ok"]);
    // Every trial committed once, each but the training trial with its questionnaire.
    assert_eq!(count(&db, "SELECT count(*) FROM trials"), 4);
    assert_eq!(count(&db, "SELECT count(*) FROM trial_results"), 4);
    let items = count(&db, "SELECT count(*) FROM likert_items");
    assert_eq!(
        count(
            &db,
            "SELECT count(*) FROM likert_answers WHERE value BETWEEN 1 AND 7"
        ),
        3 * items
    );
    (lan, dir, db, stdout)
}

/// Per publisher and channel, the `seq` range of what the session logged (from its exported
/// log): the first message logged, in arrival order, to the newest.
fn logged(dir: &std::path::Path, db: &std::path::Path) -> BTreeMap<(String, String), (i64, i64)> {
    let export = dir.join("export.lcmlog");
    telestudy_tests::fixtures::ok(&[
        "log",
        "export",
        "--db",
        s(db),
        "--session",
        "1",
        "--out",
        s(&export),
    ]);
    let mut range: BTreeMap<(String, String), (i64, i64)> = BTreeMap::new();
    for e in lcm::EventLogReader::open(&export).unwrap() {
        let (Some(p), Some(seq)) = (
            study::loss::publisher(&e.channel, &e.data),
            rig::monitor::seq_of(&e.data),
        ) else {
            continue;
        };
        if e.channel == lcmtypes::channels::HEARTBEAT {
            // A node restarted in the session would restart its seq; none does here.
            HeartbeatT::decode(&e.data).unwrap();
        }
        // From the first message logged (in arrival order: what overtook it at the start of
        // a stream was sent before it and is not counted missing) to the newest.
        let r = range.entry((p, e.channel.clone())).or_insert((seq, seq));
        r.1 = r.1.max(seq);
    }
    range
}

#[test]
fn a_session_across_three_hosts_with_loss_and_jitter_logs_all_but_what_the_switch_dropped() {
    multicast_test!(|net| {
        let imp = Impairment {
            loss: 0.01,
            duplicate: 0.005,
            reorder: 0.005,
            delay_ms: 1.0,
            jitter_ms: 4.0,
            reorder_ms: 20.0,
            seed: 21,
        };
        lossy_session(net.port, &imp);
    });
}

#[test]
fn a_session_across_three_hosts_with_five_percent_loss_is_complete_and_counted() {
    multicast_test!(|net| {
        let imp = Impairment {
            loss: 0.05,
            delay_ms: 2.0,
            jitter_ms: 2.0,
            seed: 5,
            ..Impairment::default()
        };
        lossy_session(net.port, &imp);
    });
}

/// Per publisher and channel, the session's gaps are exactly what the switch did not send to
/// the laptop (dropped or cut) between the first message it logged of each publisher's channel
/// and the newest. The gaps, and per channel what arrived late and twice.
#[allow(clippy::type_complexity)]
fn gaps_are_what_the_switch_dropped(
    to_laptop: &BTreeMap<String, telestudy_tests::lan::relay::Tally>,
    dir: &std::path::Path,
    db: &std::path::Path,
) -> (
    BTreeMap<(String, String), i64>,
    BTreeMap<String, u64>,
    BTreeMap<String, u64>,
) {
    let range = logged(dir, db);
    // The gaps the session must have counted: what the switch did not send to the laptop
    // between the first message it logged of each publisher's channel and the newest.
    let mut expected: BTreeMap<(String, String), i64> = BTreeMap::new();
    for (channel, t) in to_laptop {
        for (publisher, seqs) in &t.lost_seqs {
            let key = (publisher.clone(), channel.clone());
            if let Some(&(lo, hi)) = range.get(&key) {
                let within = seqs.iter().filter(|&&q| lo < q && q < hi).count() as i64;
                *expected.entry(key).or_default() += within;
            }
        }
    }
    let mut counted: BTreeMap<(String, String), i64> = BTreeMap::new();
    // Per channel, what the session saw arrive late and twice.
    let mut late: BTreeMap<String, u64> = BTreeMap::new();
    let mut twice: BTreeMap<String, u64> = BTreeMap::new();
    for row in sql(
        db,
        "SELECT publisher, channel, seq_gaps, late, duplicates FROM log_publishers \
         WHERE session_id = 1",
    ) {
        let cells: Vec<&str> = row.split(',').collect();
        let n = |i: usize| cells[i].parse::<u64>().unwrap();
        // The laptop's own messages reach it through its loopback, not the switch.
        if cells[0] == "orchestrator" {
            continue;
        }
        if n(2) > 0 {
            counted.insert((cells[0].to_string(), cells[1].to_string()), n(2) as i64);
        }
        *late.entry(cells[1].to_string()).or_default() += n(3);
        *twice.entry(cells[1].to_string()).or_default() += n(4);
    }
    expected.retain(|_, v| *v > 0);
    assert_eq!(counted, expected, "gaps per publisher and channel");
    (counted, late, twice)
}

/// A session across a LAN impaired by `imp`: its gaps per publisher and channel are exactly
/// what the switch did not send to the laptop within what the session logged.
fn lossy_session(port: u16, imp: &Impairment) {
    let (mut lan, dir, db, said) = session_across(port, imp, &[], |_, _| {}, |_| {});
    assert!(!said.contains("clock:"), "{said}");
    let counts = lan.finish();
    let to_laptop = &counts[LAPTOP];
    let (counted, late, twice) = gaps_are_what_the_switch_dropped(to_laptop, dir.path(), &db);
    // What arrived twice, the switch duplicated (some of it before the session listened).
    // What arrived late has no such bound: the jitter reorders bursts too.
    for (channel, t) in to_laptop {
        let d = twice.get(channel);
        assert!(
            d.is_none_or(|&d| d <= t.duplicated),
            "{channel}: twice {d:?}, {t:?}"
        );
    }
    let dropped: u64 = to_laptop.values().map(|t| t.dropped).sum();
    let duplicated: u64 = to_laptop.values().map(|t| t.duplicated).sum();
    let reordered: u64 = to_laptop.values().map(|t| t.reordered).sum();
    let received: u64 = to_laptop.values().map(|t| t.received).sum();
    let late_total: u64 = late.values().sum();
    // Thousands of messages: the impairment really acted (seeded fates), and reordered
    // messages of the 120 Hz streams (plans at 30 Hz × 4) were overtaken.
    assert!(
        dropped as f64 > 0.5 * imp.loss * received as f64,
        "{to_laptop:?}"
    );
    assert!(imp.duplicate == 0.0 || duplicated > 3, "{to_laptop:?}");
    assert!(imp.reorder == 0.0 || late_total > 0, "{to_laptop:?}");
    let logged: BTreeMap<String, String> = sql(
        &db,
        "SELECT channel, sum(received) FROM log_publishers WHERE publisher != 'orchestrator' \
         GROUP BY 1",
    )
    .into_iter()
    .filter_map(|r| {
        r.split_once(',')
            .map(|(c, n)| (c.to_string(), n.to_string()))
    })
    .collect();
    let per_channel: Vec<String> = to_laptop
        .iter()
        .map(|(c, t)| {
            format!(
                "{c} {}/{}",
                t.received,
                logged.get(c).map_or("0", String::as_str)
            )
        })
        .collect();
    eprintln!(
        "to the laptop: {received} messages, {dropped} dropped, {duplicated} duplicated, \
         {reordered} held back; the session: gaps {counted:?}, {late_total} late, {} twice; \
         sent to it/logged per channel {per_channel:?}",
        twice.values().sum::<u64>()
    );
    // The session's `lost` covers every gap (a heartbeat's count may add what no gap
    // shows, a duplicate hide one of them).
    let gaps: i64 = counted.values().sum();
    let lost = count(&db, "SELECT lost FROM log_stats WHERE session_id = 1");
    assert!(
        (gaps..=gaps + duplicated as i64 + dropped as i64).contains(&lost),
        "lost {lost}, gaps {gaps}"
    );
}

#[test]
fn a_camera_pc_80_ms_ahead_fails_rig_check_and_is_stored_with_the_session() {
    multicast_test!(|net| {
        let mut check = String::new();
        let (_lan, _dir, db, said) = session_across(
            net.port,
            &Impairment::default(),
            &["--clock-offset-ms", "80"],
            |lan, epoch| {
                // From the laptop, as before a session (the simulated hand is not in view: only
                // the nodes' lines matter here).
                let out = lan
                    .command(LAPTOP, telestudy_bin())
                    .args(["rig", "check", "--lcm-url", &lan.url, "--hosts", "3"])
                    .args(["--time-scale", SCALE, "--time-epoch", epoch])
                    .env_remove("LCM_DEFAULT_URL")
                    .stdin(Stdio::null())
                    .output()
                    .unwrap();
                assert!(!out.status.success(), "a skewed clock fails rig check");
                check = format!(
                    "{}\n{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
            },
            |_| {},
        );
        // The session says so at its end.
        assert!(
            said.contains("clock: tracker was 7") && said.contains("ms ahead of this host"),
            "{said}"
        );
        let line = |name: &str| {
            check
                .lines()
                .find(|l| l.contains(&format!("clock {name} ")))
                .unwrap_or_else(|| panic!("no clock line for {name}:\n{check}"))
                .to_string()
        };
        let tracker = line("tracker");
        assert!(tracker.contains("FAIL"), "{check}");
        // 80 ms ahead less the least delay of its last heartbeats (scaled 4× like the rig's
        // clocks): never more than the 80 ms, and beyond the 20 ms bound (what FAIL says).
        // How much less depends on this machine's load while rig check listened (a busy
        // 2-core run delayed every heartbeat by milliseconds): not asserted.
        let ms: f64 = tracker
            .split_whitespace()
            .find_map(|w| w.strip_prefix('+').and_then(|v| v.parse().ok()))
            .unwrap_or_else(|| panic!("{tracker}"));
        assert!(ms > 20.0 && ms <= 80.5, "{tracker}");
        for node in ["planner", "mico", "world"] {
            assert!(line(node).contains("PASS"), "{check}");
        }
        // The session stored every node's clock: the tracker's 80 ms, the others' near 0. A
        // delay only lowers an estimate: none is above the truth, and the most of the
        // session's (its quietest moment) is near it; the least and the last may be lower by
        // whatever delay this machine's load added then (measured at −29 ms, the world's
        // least, in a run beside a release build), which is not asserted.
        let rows = sql(
            &db,
            "SELECT node, clock_ahead_us, clock_ahead_least_us, clock_ahead_most_us \
             FROM log_nodes WHERE session_id = 1 ORDER BY node",
        );
        let mut seen = 0;
        for row in &rows {
            let cells: Vec<&str> = row.split(',').collect();
            let us = |i: usize| cells[i].parse::<i64>().unwrap();
            let (lo, hi) = if cells[0] == "tracker" {
                (70_000, 80_500)
            } else {
                (-10_000, 500)
            };
            let (last, least, most) = (us(1), us(2), us(3));
            assert!(least <= last && last <= most && most <= hi, "{rows:?}");
            assert!(most >= lo, "{rows:?}");
            seen += 1;
        }
        assert!(seen >= 4, "{rows:?}");
        eprintln!(
            "rig check: {tracker}\nlog_nodes (node, µs ahead at the end, least, most): {rows:?}"
        );
    });
}

#[test]
fn the_laptop_s_link_down_for_5_s_mid_trial_aborts_it_and_runs_it_again_with_every_gap_counted() {
    multicast_test!(|net| {
        let (mut lan, dir, db, said) = session_across(
            net.port,
            &Impairment::default(),
            &[],
            |_, _| {},
            |lan| {
                // The laptop's link goes down; the switch counts what it could not pass.
                lan.cut(LAPTOP);
                lan.link(LAPTOP, false);
                // Five seconds of the rig's clock (at 4×): the fault's length, not a wait.
                std::thread::sleep(std::time::Duration::from_secs_f64(5.0 / 4.0));
                lan.link(LAPTOP, true);
                lan.mend(LAPTOP);
            },
        );
        let counts = lan.finish();
        let to_laptop = &counts[LAPTOP];
        let cut: u64 = to_laptop.values().map(|t| t.cut).sum();
        let (counted, _, _) = gaps_are_what_the_switch_dropped(to_laptop, dir.path(), &db);
        let gaps: i64 = counted.values().sum();
        assert_eq!(
            gaps as u64, cut,
            "every message cut off is a gap in the log"
        );
        // The trial under way could not be judged: aborted with its reason, its messages
        // kept, and run again (session_across checked every trial committed once).
        let aborted = sql(
            &db,
            "SELECT abort_reason, (SELECT count(*) FROM messages m WHERE m.run_id = r.id) \
             FROM runs r WHERE state = 'aborted'",
        );
        assert_eq!(aborted.len(), 1, "{aborted:?}\n{said}");
        assert!(aborted[0].contains("mid-trial"), "{aborted:?}");
        let kept: i64 = aborted[0].rsplit(',').next().unwrap().parse().unwrap();
        assert!(kept > 0, "{aborted:?}");
        // Its channels' counts are kept with it, as a committed run's.
        assert!(
            count(
                &db,
                "SELECT count(*) FROM channel_stats c JOIN runs r ON r.id = c.run_id \
                 WHERE r.state = 'aborted'"
            ) > 0
        );
        // Its own messages while its link was down were never sent (publishing failed and was
        // counted by the node): its heartbeats' numbers skip them, about one a second.
        let own = count(
            &db,
            "SELECT coalesce(sum(seq_gaps), 0) FROM log_publishers WHERE publisher = 'orchestrator'",
        );
        assert!((1..=8).contains(&own), "{own} of its own missing over 5 s");
        let from_laptop: u64 = counts[ROBOT].values().map(|t| t.cut).sum();
        eprintln!(
            "laptop's link down 5 s: {cut} messages to it cut, all {gaps} counted as gaps; \
             {from_laptop} from it cut; {own} of its own never sent; aborted {aborted:?}"
        );
    });
}
