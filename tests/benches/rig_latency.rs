//! The rig's latency and capacity over udpm, with the real planner and MICO driver processes
//! (`telestudy node planner`, `node mico --sim`; run it through scripts/multicast.sh, as
//! `make bench` does). This process is the tracker: it publishes HAND_POSE (a hand near the
//! cup, with tremor) at a fixed rate, KNITRO controller, and times each sample to the
//! MICO_COMMAND it caused (what the driver receives).
//! 1. tracker → driver latency, p50/p99, at 30 Hz and at 1 kHz;
//! 2. the highest tracker rate at which every sample gets its command for BENCH_SECONDS
//!    (default 60) s.
//!
//! Numbers are printed, never asserted. Needs `cargo build --release --bin telestudy`.

use std::collections::HashMap;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcm::{Lcm, Received};
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmCommandT, GraspPlanT, HandPoseT, HeartbeatT, TrialControlT};
use telestudy_tests::bench::pct;

const URL: &str = "udpm://239.255.76.67:7702?ttl=0";

fn telestudy() -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    let bin = exe
        .parent()
        .and_then(|d| d.parent())
        .unwrap()
        .join("telestudy");
    assert!(
        bin.exists(),
        "build it first: cargo build --release --bin telestudy"
    );
    bin
}

fn now_us(t0: Instant) -> i64 {
    t0.elapsed().as_micros() as i64
}

fn wall() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as i64
}

struct Run {
    sent: u64,
    answered: u64,
    latencies: Vec<f64>,
    planner_gaps: i64,
}

fn run(lcm: &Lcm, rate: f64, seconds: f64, first_seq: i64) -> Run {
    let t0 = Instant::now();
    let sent_at: Arc<Mutex<HashMap<i64, i64>>> = Arc::default();
    let plan_hand: Arc<Mutex<HashMap<i64, i64>>> = Arc::default();
    let latencies: Arc<Mutex<Vec<f64>>> = Arc::default();
    let gaps: Arc<Mutex<i64>> = Arc::default();
    let ph = Arc::clone(&plan_hand);
    let _p = lcm
        .subscribe(channels::GRASP_PLAN, move |r: Received<GraspPlanT>| {
            if let Ok(m) = r.message {
                ph.lock().unwrap().insert(m.seq, m.hand_seq);
            }
        })
        .unwrap();
    let (sa, ph, la) = (
        Arc::clone(&sent_at),
        Arc::clone(&plan_hand),
        Arc::clone(&latencies),
    );
    let _c = lcm
        .subscribe(channels::MICO_COMMAND, move |r: Received<ArmCommandT>| {
            let t = now_us(t0);
            if let Ok(m) = r.message {
                if let Some(h) = ph.lock().unwrap().get(&m.plan_seq) {
                    if let Some(s) = sa.lock().unwrap().get(h) {
                        la.lock().unwrap().push((t - s) as f64);
                    }
                }
            }
        })
        .unwrap();
    let g = Arc::clone(&gaps);
    let _h = lcm
        .subscribe(channels::HEARTBEAT, move |r: Received<HeartbeatT>| {
            if let Ok(m) = r.message {
                if m.node == "planner" {
                    *g.lock().unwrap() = m.seq_gaps;
                }
            }
        })
        .unwrap();
    let period = 1e6 / rate;
    let n = (rate * seconds) as i64;
    let gaps_before = *gaps.lock().unwrap();
    for i in 0..n {
        let due = (i as f64 * period) as i64;
        loop {
            let ahead = due - now_us(t0);
            if ahead <= 0 {
                break;
            }
            lcm.handle_timeout(Duration::from_micros(ahead as u64))
                .unwrap();
        }
        let seq = first_seq + i;
        let t = i as f64 / 30.0;
        let m = HandPoseT {
            utime: wall(),
            seq,
            tracking: true,
            confidence: 0.9,
            position: vec![
                -0.06 + 0.003 * (t * 9.0).sin(),
                0.45,
                0.07 + 0.003 * (t * 7.0).cos(),
            ],
            orientation: vec![0.8253, 0.0, 0.5646, 0.0],
            fingers: vec![0.7; 5],
            lost: HandPoseT::LOST_NONE,
        };
        sent_at.lock().unwrap().insert(seq, now_us(t0));
        lcm.publish(channels::HAND_POSE, &m).unwrap();
    }
    // Drain: answers still in flight, and a heartbeat with the planner's gap count.
    let end = Instant::now();
    while end.elapsed() < Duration::from_secs(2) {
        lcm.handle_timeout(Duration::from_millis(50)).unwrap();
    }
    let lat = latencies.lock().unwrap().clone();
    let planner_gaps = *gaps.lock().unwrap() - gaps_before;
    Run {
        sent: n as u64,
        answered: lat.len() as u64,
        latencies: lat,
        planner_gaps,
    }
}

fn spawn(args: &[&str]) -> Child {
    Command::new(telestudy())
        .args(args)
        .args(["--lcm-url", URL, "--exit-with-parent"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap()
}

fn main() {
    let seconds: f64 = std::env::var("BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let lcm = Lcm::new(Some(URL)).unwrap();
    let up: Arc<Mutex<Vec<String>>> = Arc::default();
    let u = Arc::clone(&up);
    let sub = lcm
        .subscribe(channels::HEARTBEAT, move |r: Received<HeartbeatT>| {
            if let Ok(m) = r.message {
                u.lock().unwrap().push(m.node);
            }
        })
        .unwrap();
    let mut kids = vec![
        spawn(&["node", "mico", "--sim"]),
        spawn(&["node", "planner"]),
    ];
    while !(up.lock().unwrap().iter().any(|n| n == "planner")
        && up.lock().unwrap().iter().any(|n| n == "mico"))
    {
        lcm.handle_timeout(Duration::from_millis(100)).unwrap();
    }
    drop(sub);
    let trial = TrialControlT {
        controller: TrialControlT::CONTROLLER_KNITRO,
        phase: TrialControlT::PHASE_START,
        arbitration_gain: 1.0,
        ..Default::default()
    };
    lcm.publish(channels::TRIAL_CONTROL, &trial).unwrap();
    let mut seq = 1;
    println!("tracker -> planner -> driver over udpm (KNITRO, real processes):");
    for (rate, secs) in [(30.0, 20.0), (1000.0, 10.0)] {
        let mut r = run(&lcm, rate, secs, seq);
        seq += r.sent as i64;
        println!(
            "  {rate:6.0} Hz for {secs:.0} s: p50 {:7.0} us  p99 {:7.0} us  answered {}/{}  planner seq gaps {}",
            pct(&mut r.latencies, 50.0),
            pct(&mut r.latencies, 99.0),
            r.answered,
            r.sent,
            r.planner_gaps
        );
    }
    println!("highest tracker rate with every sample answered for {seconds:.0} s:");
    let mut best = None;
    for rate in [30.0, 100.0, 300.0, 1000.0, 2000.0, 3000.0] {
        let mut r = run(&lcm, rate, seconds, seq);
        seq += r.sent as i64;
        let ok = r.answered == r.sent && r.planner_gaps == 0;
        println!(
            "  {rate:6.0} Hz: answered {}/{}, planner seq gaps {}, p99 {:.0} us{}",
            r.answered,
            r.sent,
            r.planner_gaps,
            pct(&mut r.latencies, 99.0),
            if ok { "" } else { "  <- loss" }
        );
        if !ok {
            break;
        }
        best = Some(rate);
    }
    println!(
        "  zero loss up to: {}",
        best.map_or("none".into(), |r| format!("{r:.0} Hz"))
    );
    for k in &mut kids {
        let _ = k.kill();
        let _ = k.wait();
    }
}
