//! Transport benchmarks over udpm between two processes (run it through scripts/multicast.sh,
//! as `make bench` does, so the traffic stays in a private namespace):
//! 1. publish → receive latency: ping-pong of hand_pose_t with an echo process, p50/p99 of the
//!    round trip (one way ≈ half of it);
//! 2. the highest rate with zero loss for BENCH_SECONDS (default 10) s, from a paced publisher
//!    to a counting subscriber in another process.
//!
//! Numbers are printed, never asserted.

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use lcm::{Lcm, Message, Received};
use lcmtypes::telestudy::{HandPoseT, HeartbeatT};
use telestudy_tests::bench::pct;

const ROLE: &str = "TRANSPORT_BENCH_ROLE";
const URL: &str = "udpm://239.255.76.67:7701?ttl=0";

fn pose(seq: i64) -> HandPoseT {
    HandPoseT {
        seq,
        utime: seq,
        tracking: true,
        position: vec![0.0; 3],
        orientation: vec![1.0, 0.0, 0.0, 0.0],
        fingers: vec![0.5; 5],
        lost: HandPoseT::LOST_NONE,
        ..Default::default()
    }
}

/// Echoes PING as PONG until told to stop.
fn echo() {
    let lcm = Lcm::new(Some(URL)).unwrap();
    let out = lcm.clone();
    let stop = Arc::new(AtomicI64::new(0));
    let s = Arc::clone(&stop);
    let pong = out.clone();
    let _sub = lcm
        .subscribe("PING", move |r: Received<HandPoseT>| {
            let m = r.message.unwrap();
            if m.seq < 0 {
                s.store(1, Ordering::SeqCst);
            }
            pong.publish("PONG", &m).unwrap();
        })
        .unwrap();
    out.publish("READY", &HeartbeatT::default()).unwrap();
    while stop.load(Ordering::SeqCst) == 0 {
        lcm.handle_timeout(Duration::from_millis(100)).unwrap();
    }
}

/// Counts FLOOD messages; answers a DONE heartbeat with the count it saw.
fn sink() {
    let lcm = Lcm::new(Some(URL)).unwrap();
    let out = lcm.clone();
    let count = Arc::new(AtomicU64::new(0));
    let c = Arc::clone(&count);
    let sub = lcm
        .subscribe_raw("FLOOD", move |_| {
            c.fetch_add(1, Ordering::Relaxed);
        })
        .unwrap();
    sub.set_queue_capacity(0).unwrap();
    let done = Arc::new(AtomicI64::new(-1));
    let d = Arc::clone(&done);
    let _ctl = lcm
        .subscribe("DONE", move |r: Received<HeartbeatT>| {
            d.store(r.message.unwrap().messages_out, Ordering::SeqCst)
        })
        .unwrap();
    out.publish("READY", &HeartbeatT::default()).unwrap();
    loop {
        lcm.handle_timeout(Duration::from_millis(100)).unwrap();
        let sent = done.load(Ordering::SeqCst);
        if sent == -2 {
            return;
        }
        if sent >= 0 {
            // Drain what is still queued before answering.
            while lcm.handle_timeout(Duration::from_millis(200)).unwrap() {}
            let hb = HeartbeatT {
                messages_in: count.swap(0, Ordering::SeqCst) as i64,
                ..Default::default()
            };
            done.store(-1, Ordering::SeqCst);
            out.publish("COUNT", &hb).unwrap();
        }
    }
}

fn wait_ready(lcm: &Lcm) {
    let ready = Arc::new(AtomicI64::new(0));
    let r = Arc::clone(&ready);
    let _s = lcm
        .subscribe_raw("READY", move |_| {
            r.store(1, Ordering::SeqCst);
        })
        .unwrap();
    while ready.load(Ordering::SeqCst) == 0 {
        lcm.handle_timeout(Duration::from_millis(100)).unwrap();
    }
}

fn latency(lcm: &Lcm, n: i64, period: Duration) {
    let got = Arc::new(AtomicI64::new(-1));
    let g = Arc::clone(&got);
    let _s = lcm
        .subscribe("PONG", move |r: Received<HandPoseT>| {
            g.store(r.message.unwrap().seq, Ordering::SeqCst)
        })
        .unwrap();
    let mut rtt = Vec::with_capacity(n as usize);
    let mut next = Instant::now();
    for seq in 0..n {
        while Instant::now() < next {}
        next += period;
        let t0 = Instant::now();
        lcm.publish("PING", &pose(seq)).unwrap();
        while got.load(Ordering::SeqCst) != seq {
            lcm.handle_timeout(Duration::from_millis(100)).unwrap();
        }
        rtt.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let (p50, p99) = (pct(&mut rtt, 50.0), pct(&mut rtt, 99.0));
    println!(
        "latency at {:.0} Hz, {n} round trips: rtt p50 {p50:.1} us, p99 {p99:.1} us (one way ~ p50 {:.1} us, p99 {:.1} us)",
        1.0 / period.as_secs_f64(),
        p50 / 2.0,
        p99 / 2.0
    );
}

fn flood(lcm: &Lcm, rate: u64, secs: u64) -> (u64, u64) {
    let count = Arc::new(AtomicI64::new(-1));
    let c = Arc::clone(&count);
    let _s = lcm
        .subscribe("COUNT", move |r: Received<HeartbeatT>| {
            c.store(r.message.unwrap().messages_in, Ordering::SeqCst)
        })
        .unwrap();
    let bytes = pose(0).encode().unwrap();
    let n = rate * secs;
    let start = Instant::now();
    for i in 0..n {
        let due = start + Duration::from_secs_f64(i as f64 / rate as f64);
        while Instant::now() < due {}
        lcm.publish_raw("FLOOD", &bytes).unwrap();
    }
    lcm.publish(
        "DONE",
        &HeartbeatT {
            messages_out: n as i64,
            ..Default::default()
        },
    )
    .unwrap();
    while count.load(Ordering::SeqCst) < 0 {
        lcm.handle_timeout(Duration::from_millis(100)).unwrap();
    }
    (n, count.load(Ordering::SeqCst) as u64)
}

fn main() {
    match std::env::var(ROLE).as_deref() {
        Ok("echo") => return echo(),
        Ok("sink") => return sink(),
        _ => {}
    }
    if std::env::args().any(|a| a == "--list" || a == "--test") {
        return; // cargo test --benches probes bench binaries this way
    }
    let secs: u64 = std::env::var("BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let exe = std::env::current_exe().unwrap();
    let lcm = Lcm::new(Some(URL)).unwrap();

    let mut child = Command::new(&exe)
        .env(ROLE, "echo")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    wait_ready(&lcm);
    latency(&lcm, 3000, Duration::from_micros(33_333) / 10); // warm up at 300 Hz
    latency(&lcm, 900, Duration::from_micros(33_333));
    latency(&lcm, 10_000, Duration::from_millis(1));
    lcm.publish("PING", &pose(-1)).unwrap();
    child.wait().unwrap();

    let mut child = Command::new(&exe)
        .env(ROLE, "sink")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    wait_ready(&lcm);
    let mut best = 0;
    for rate in [
        1_000u64, 5_000, 10_000, 20_000, 30_000, 50_000, 75_000, 100_000,
    ] {
        let (sent, got) = flood(&lcm, rate, secs);
        println!(
            "flood {rate} msg/s for {secs} s ({} B each): sent {sent}, received {got}, lost {}",
            pose(0).encode().unwrap().len(),
            sent - got.min(sent)
        );
        if got >= sent {
            best = rate;
        } else {
            break;
        }
    }
    println!("highest zero-loss rate tried: {best} msg/s for {secs} s");
    lcm.publish(
        "DONE",
        &HeartbeatT {
            messages_out: -2,
            ..Default::default()
        },
    )
    .unwrap();
    child.wait().unwrap();
}
