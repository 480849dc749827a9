//! `telestudy rig check`: is the rig fit for a session? It listens to the bus for a while, then
//! runs an e-stop round trip, and judges what it saw: one [`Check`] per line, pass or fail with
//! its number and bound.
//!
//! - tracker: `HAND_POSE` rate, latency (the camera's own figure from its heartbeat, else the
//!   samples' age on arrival), share of samples lost, a hand tracked, depth valid;
//! - arm: `MICO_STATUS` rate and no fault, its position inside the workspace, the e-stop round
//!   trip (latched and reset, unless someone's e-stop is already latched: that is a failure the
//!   check does not undo);
//! - nodes: every expected node's heartbeat, and each node's clock against this host's
//!   ([`ClockOffset`] over its heartbeats: its lead less the least delay);
//! - network: a route for the multicast group and a TTL that leaves the host when the rig spans
//!   several.
//!
//! [`Observations`] and [`evaluate`] are pure (fed messages with their receive times); [`run`]
//! does the listening and the round trip on a real bus.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcm::{Lcm, Message, RawMessage};
use lcmtypes::channels;
use lcmtypes::telestudy::{ArmStatusT, EstopT, HandPoseT, HeartbeatT};
use planner::Scene;

use crate::clock::{arrival, Clock, ClockOffset};
use crate::geometry::{norm3, sub3};
use crate::mico::clamp_to_workspace;

/// What passes.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    pub min_tracker_hz: f64,
    pub max_tracker_latency_ms: f64,
    /// Share of hand samples not tracked, for any reason.
    pub max_lost_share: f64,
    /// Share of hand samples lost for their depth (no depth, or depth that makes no palm).
    pub max_depth_lost_share: f64,
    pub min_status_hz: f64,
    /// E-stop published → the arm's latched status received, and the same for the reset.
    pub max_estop_ms: f64,
    /// A node's clock against this host's (the planner holds on samples older than 200 ms by
    /// its own clock: the hosts must agree to a few milliseconds).
    pub max_clock_skew_ms: f64,
    pub max_beat_age_s: f64,
}

/// How far a node's clock may be from this host's (`rig check`, the console's nodes panel).
pub const MAX_CLOCK_SKEW_MS: f64 = 20.0;

impl Default for Bounds {
    fn default() -> Self {
        Bounds {
            min_tracker_hz: 25.0,
            max_tracker_latency_ms: 100.0,
            max_lost_share: 0.2,
            max_depth_lost_share: 0.1,
            min_status_hz: 5.0,
            max_estop_ms: 250.0,
            max_clock_skew_ms: MAX_CLOCK_SKEW_MS,
            max_beat_age_s: 2.5,
        }
    }
}

/// One line of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub name: String,
    pub pass: bool,
    /// What was measured, with its unit ("29.9 Hz", "no samples").
    pub value: String,
    /// What passes ("≥ 25 Hz").
    pub bound: String,
}

impl std::fmt::Display for Check {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let word = if self.pass { "PASS" } else { "FAIL" };
        write!(f, "{word}  {:<28} {}", self.name, self.value)?;
        if !self.bound.is_empty() {
            write!(f, " ({})", self.bound)?;
        }
        Ok(())
    }
}

/// The names of the checks that failed.
pub fn failed(lines: &[Check]) -> Vec<&str> {
    lines
        .iter()
        .filter(|c| !c.pass)
        .map(|c| c.name.as_str())
        .collect()
}

fn check(name: impl Into<String>, pass: bool, value: String, bound: String) -> Check {
    Check {
        name: name.into(),
        pass,
        value,
        bound,
    }
}

#[derive(Debug, Clone, Default)]
struct Beats {
    count: u64,
    last_recv: i64,
    /// Its clock against this host's.
    clock: ClockOffset,
    detail: String,
}

/// What the bus showed during the listening window.
#[derive(Debug, Clone, Default)]
pub struct Observations {
    hand_samples: u64,
    tracked: u64,
    lost: u64,
    depth_lost: u64,
    /// Receive − send times of hand samples, µs (bounded: the window is seconds long).
    hand_ages_us: Vec<i64>,
    status: u64,
    last_status: Option<ArmStatusT>,
    beats: BTreeMap<String, Beats>,
}

const MAX_AGES: usize = 100_000;

impl Observations {
    /// One message, received at `recv` (this host's clock, µs). What does not decode is
    /// `rig status`'s to count, not a check's: it is skipped.
    pub fn observe(&mut self, channel: &str, data: &[u8], recv: i64) {
        match channel {
            channels::HAND_POSE => {
                let Ok(h) = lcmtypes::decode_hand_pose(data) else {
                    return;
                };
                self.hand_samples += 1;
                if h.lost == HandPoseT::LOST_NONE && h.tracking {
                    self.tracked += 1;
                } else {
                    self.lost += 1;
                }
                if matches!(h.lost, HandPoseT::LOST_NO_DEPTH | HandPoseT::LOST_BAD_DEPTH) {
                    self.depth_lost += 1;
                }
                if self.hand_ages_us.len() < MAX_AGES {
                    self.hand_ages_us.push(recv - h.utime);
                }
            }
            channels::MICO_STATUS => {
                if let Ok(s) = ArmStatusT::decode(data) {
                    self.status += 1;
                    self.last_status = Some(s);
                }
            }
            channels::HEARTBEAT => {
                let Ok(h) = HeartbeatT::decode(data) else {
                    return;
                };
                let b = self.beats.entry(h.node.clone()).or_default();
                b.count += 1;
                b.last_recv = recv;
                b.clock.observe(h.utime, recv);
                b.detail = h.detail;
            }
            _ => {}
        }
    }

    /// The arm's last status, if one came.
    pub fn last_status(&self) -> Option<&ArmStatusT> {
        self.last_status.as_ref()
    }
}

/// How the e-stop round trip went.
#[derive(Debug, Clone, PartialEq)]
pub enum EstopTrip {
    /// Latched and reset, each answered after this long, ms.
    Done { engage_ms: f64, reset_ms: f64 },
    /// Latched, but the reset was not answered (the arm stays stopped: reset it by hand).
    NotReset { engage_ms: f64 },
    /// No latched status came back.
    NoAnswer,
    /// The arm was e-stopped before the check (not undone by it).
    AlreadyLatched(String),
    /// No arm on the bus to try it on.
    NoArm,
}

/// The network as this host sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    pub url: String,
    /// The URL's TTL (liblcm's default 0 when it names none).
    pub ttl: u32,
    /// How many hosts the rig spans (the experimenter says).
    pub hosts: u32,
    /// The interface multicast leaves by, and by which route, if any.
    pub route: Option<String>,
}

/// The route multicast takes, from `/proc/net/route`'s text: a 224.0.0.0/4 route, else the
/// default route (what the kernel would use), with its interface.
pub fn multicast_route(proc_net_route: &str) -> Option<String> {
    let mut default = None;
    for line in proc_net_route.lines().skip(1) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let (Some(iface), Some(dest), Some(mask)) = (f.first(), f.get(1), f.get(7)) else {
            continue;
        };
        // Addresses are little-endian hex: 224.0.0.0 is 000000E0, /4 is 000000F0.
        if dest.eq_ignore_ascii_case("000000E0") && mask.eq_ignore_ascii_case("000000F0") {
            return Some(format!("224.0.0.0/4 on {iface}"));
        }
        if *dest == "00000000" && *mask == "00000000" && default.is_none() {
            default = Some(format!("the default route on {iface}"));
        }
    }
    default
}

fn median(v: &mut [i64]) -> Option<i64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    Some(v[(v.len() - 1) / 2])
}

/// The camera tracker's own latency figure from its heartbeat detail (`latency_ms_p50=` or
/// `latency_ms_mean=`), if it gives one.
fn reported_latency_ms(detail: &str) -> Option<f64> {
    detail.split_whitespace().find_map(|kv| {
        let (k, v) = kv.split_once('=')?;
        (k == "latency_ms_p50" || k == "latency_ms_mean")
            .then(|| v.parse().ok())
            .flatten()
    })
}

/// Judges what was seen over `window_s` seconds, ending at `now` (µs, this host's clock).
pub fn evaluate(
    obs: &Observations,
    window_s: f64,
    now: i64,
    cfg: &CheckConfig,
    estop: &EstopTrip,
    net: &Network,
) -> Vec<Check> {
    let mut out = Vec::new();
    let b = &cfg.bounds;
    let scene = &cfg.scene;

    // Tracker.
    let rate = obs.hand_samples as f64 / window_s;
    out.push(check(
        "tracker rate",
        rate >= b.min_tracker_hz,
        format!("{rate:.1} Hz"),
        format!("≥ {} Hz", b.min_tracker_hz),
    ));
    let reported = obs
        .beats
        .get("tracker")
        .and_then(|t| reported_latency_ms(&t.detail));
    let mut ages = obs.hand_ages_us.clone();
    let latency = reported.or(median(&mut ages).map(|us| us as f64 / 1000.0));
    out.push(match latency {
        Some(ms) => check(
            "tracker latency",
            ms <= b.max_tracker_latency_ms,
            format!(
                "{ms:.1} ms ({})",
                if reported.is_some() {
                    "the camera's frame to sample"
                } else {
                    "the samples' age on arrival"
                }
            ),
            format!("≤ {} ms", b.max_tracker_latency_ms),
        ),
        None => check(
            "tracker latency",
            false,
            "no samples".into(),
            format!("≤ {} ms", b.max_tracker_latency_ms),
        ),
    });
    let share = |n: u64| n as f64 / obs.hand_samples.max(1) as f64;
    let some = obs.hand_samples > 0;
    out.push(check(
        "tracker lost share",
        some && share(obs.lost) <= b.max_lost_share,
        if some {
            format!(
                "{:.1} % of {} samples",
                100.0 * share(obs.lost),
                obs.hand_samples
            )
        } else {
            "no samples".into()
        },
        format!("≤ {} %", 100.0 * b.max_lost_share),
    ));
    out.push(check(
        "a hand tracked",
        obs.tracked > 0,
        format!("{} tracked samples", obs.tracked),
        "≥ 1".into(),
    ));
    out.push(check(
        "depth valid",
        some && share(obs.depth_lost) <= b.max_depth_lost_share,
        if some {
            format!("{:.1} % lost for depth", 100.0 * share(obs.depth_lost))
        } else {
            "no samples".into()
        },
        format!("≤ {} %", 100.0 * b.max_depth_lost_share),
    ));

    // Arm.
    let status_hz = obs.status as f64 / window_s;
    let fault = obs
        .last_status
        .as_ref()
        .filter(|s| s.state == ArmStatusT::STATE_FAULT)
        .map(|s| s.fault.clone());
    out.push(check(
        "arm answers",
        status_hz >= b.min_status_hz && fault.is_none(),
        match &fault {
            Some(f) => format!("{status_hz:.1} Hz, fault: {f}"),
            None => format!("{status_hz:.1} Hz status"),
        },
        format!("≥ {} Hz, no fault", b.min_status_hz),
    ));
    out.push(match &obs.last_status {
        Some(s) if s.position.len() == 3 => {
            let p = [s.position[0], s.position[1], s.position[2]];
            let off = norm3(sub3(clamp_to_workspace(p, scene), p));
            check(
                "arm inside the workspace",
                off <= 1e-3,
                format!(
                    "({:.3}, {:.3}, {:.3}) m, {:.1} mm outside",
                    p[0],
                    p[1],
                    p[2],
                    off * 1e3
                ),
                "≤ 1 mm outside".into(),
            )
        }
        _ => check(
            "arm inside the workspace",
            false,
            "no status".into(),
            String::new(),
        ),
    });
    let max = b.max_estop_ms;
    out.push(match estop {
        EstopTrip::Done {
            engage_ms,
            reset_ms,
        } => check(
            "e-stop round trip",
            *engage_ms <= max && *reset_ms <= max,
            format!("latched in {engage_ms:.1} ms, reset in {reset_ms:.1} ms"),
            format!("≤ {max} ms each"),
        ),
        EstopTrip::NotReset { engage_ms } => check(
            "e-stop round trip",
            false,
            format!("latched in {engage_ms:.1} ms, the reset unanswered: reset the arm's e-stop"),
            format!("≤ {max} ms each"),
        ),
        EstopTrip::NoAnswer => check(
            "e-stop round trip",
            false,
            "no latched status came back".into(),
            format!("≤ {max} ms"),
        ),
        EstopTrip::AlreadyLatched(why) => check(
            "e-stop round trip",
            false,
            format!("the arm is e-stopped already ({why}): reset it first"),
            String::new(),
        ),
        EstopTrip::NoArm => check(
            "e-stop round trip",
            false,
            "no arm on the bus".into(),
            String::new(),
        ),
    });

    // Nodes.
    let mut names: Vec<&str> = cfg.expected_nodes.iter().map(String::as_str).collect();
    for n in obs.beats.keys() {
        if !names.contains(&n.as_str()) {
            names.push(n);
        }
    }
    for name in &names {
        out.push(match obs.beats.get(*name) {
            Some(beat) => {
                let age = (now - beat.last_recv) as f64 / 1e6;
                check(
                    format!("heartbeat {name}"),
                    age <= b.max_beat_age_s,
                    format!("{} beats, last {age:.1} s ago", beat.count),
                    format!("≤ {} s", b.max_beat_age_s),
                )
            }
            None => check(
                format!("heartbeat {name}"),
                false,
                "none".into(),
                format!("≤ {} s", b.max_beat_age_s),
            ),
        });
    }
    if obs.beats.is_empty() {
        out.push(check(
            "clocks agree",
            false,
            "no heartbeat to compare".into(),
            format!("≤ {} ms", b.max_clock_skew_ms),
        ));
    }
    for (name, beat) in &obs.beats {
        let max = b.max_clock_skew_ms;
        let ms = beat.clock.ahead_us().unwrap_or(0) as f64 / 1000.0;
        out.push(check(
            format!("clock {name}"),
            ms.abs() <= max,
            format!("{ms:+.1} ms ahead of this host (less the least delay)"),
            format!("within ± {max} ms"),
        ));
    }

    // Network.
    out.push(check(
        "multicast route",
        net.route.is_some(),
        match &net.route {
            Some(r) => format!("{} by {r}", net.url),
            None => format!("{}: no route for multicast", net.url),
        },
        String::new(),
    ));
    out.push(check(
        "multicast ttl",
        net.hosts <= 1 || net.ttl >= 1,
        format!("ttl={} for {} host(s)", net.ttl, net.hosts),
        if net.hosts > 1 {
            "≥ 1 across hosts".into()
        } else {
            String::new()
        },
    ));
    out
}

/// How to run a check.
#[derive(Debug, Clone)]
pub struct CheckConfig {
    pub listen: Duration,
    pub bounds: Bounds,
    pub expected_nodes: Vec<String>,
    pub scene: Scene,
    /// How long to wait for the arm's answer to an e-stop (or its reset).
    pub estop_timeout: Duration,
    pub hosts: u32,
}

impl Default for CheckConfig {
    fn default() -> Self {
        CheckConfig {
            listen: Duration::from_secs(3),
            bounds: Bounds::default(),
            expected_nodes: ["mico", "planner", "tracker"].map(String::from).to_vec(),
            scene: Scene::default(),
            estop_timeout: Duration::from_secs(1),
            hosts: 1,
        }
    }
}

/// Listens on `lcm` (whose URL is `url`), tries the e-stop, and judges.
pub fn run(
    lcm: &Lcm,
    url: &lcm::Url,
    clock: &dyn Clock,
    cfg: &CheckConfig,
) -> Result<Vec<Check>, lcm::Error> {
    let queue: Arc<Mutex<VecDeque<RawMessage>>> = Arc::default();
    let q = Arc::clone(&queue);
    let _sub = lcm.subscribe_raw(".*", move |m| {
        q.lock().unwrap_or_else(|e| e.into_inner()).push_back(m)
    })?;
    let mut obs = Observations::default();
    let start = clock.now_utime();
    let end = start + cfg.listen.as_micros() as i64;
    // Takes what arrived; true once `until` holds for a status received now.
    let pump =
        |obs: &mut Observations, until: &dyn Fn(&ArmStatusT) -> bool| -> Result<bool, lcm::Error> {
            lcm.handle_timeout(Duration::from_millis(20))?;
            let mut hit = false;
            loop {
                let m = queue.lock().unwrap_or_else(|e| e.into_inner()).pop_front();
                let Some(m) = m else { break };
                // When it arrived, not when this loop got to it: a heartbeat handled late
                // would lower its node's clock estimate by the lag.
                let recv = arrival(clock, m.recv_utime, clock.now_utime());
                obs.observe(&m.channel, &m.data, recv);
                if m.channel == channels::MICO_STATUS {
                    hit |= ArmStatusT::decode(&m.data).is_ok_and(|s| until(&s));
                }
            }
            Ok(hit)
        };
    while clock.now_utime() < end {
        pump(&mut obs, &|_| false)?;
    }
    let window_s = (clock.now_utime() - start) as f64 / 1e6;
    let last = obs.last_status().cloned();
    let trip = match last {
        None => EstopTrip::NoArm,
        Some(s) if s.estop_latched => EstopTrip::AlreadyLatched(s.fault.clone()),
        Some(_) => {
            let mut trip = |engage: bool, seq: i64| -> Result<Option<f64>, lcm::Error> {
                let sent = clock.now_utime();
                let m = EstopT {
                    utime: sent,
                    seq,
                    engage,
                    source: "rig check".into(),
                    reason: "e-stop round trip".into(),
                };
                lcm.publish(channels::ESTOP, &m)?;
                let give_up = sent + cfg.estop_timeout.as_micros() as i64;
                while clock.now_utime() < give_up {
                    if pump(&mut obs, &|s| s.estop_latched == engage)? {
                        return Ok(Some((clock.now_utime() - sent) as f64 / 1000.0));
                    }
                }
                Ok(None)
            };
            match trip(true, 1)? {
                None => EstopTrip::NoAnswer,
                Some(engage_ms) => match trip(false, 2)? {
                    Some(reset_ms) => EstopTrip::Done {
                        engage_ms,
                        reset_ms,
                    },
                    None => EstopTrip::NotReset { engage_ms },
                },
            }
        }
    };
    let net = Network {
        url: url.as_str().to_string(),
        ttl: url.option("ttl").and_then(|t| t.parse().ok()).unwrap_or(0),
        hosts: cfg.hosts,
        route: std::fs::read_to_string("/proc/net/route")
            .ok()
            .and_then(|t| multicast_route(&t)),
    };
    Ok(evaluate(
        &obs,
        window_s,
        clock.now_utime(),
        cfg,
        &trip,
        &net,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::telestudy::HandPoseT;

    fn hand(utime: i64, lost: i8) -> Vec<u8> {
        HandPoseT {
            utime,
            tracking: lost == HandPoseT::LOST_NONE,
            lost,
            position: vec![0.0; 3],
            orientation: vec![1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    fn beat(node: &str, utime: i64, detail: &str) -> Vec<u8> {
        HeartbeatT {
            utime,
            node: node.into(),
            detail: detail.into(),
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    fn status(utime: i64, p: [f64; 3]) -> Vec<u8> {
        ArmStatusT {
            utime,
            position: p.to_vec(),
            orientation: vec![1.0, 0.0, 0.0, 0.0],
            finger_turns: vec![0.0; 3],
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    fn net(route: bool, ttl: u32, hosts: u32) -> Network {
        Network {
            url: "udpm://239.255.76.67:7667".into(),
            ttl,
            hosts,
            route: route.then(|| "224.0.0.0/4 on lo".into()),
        }
    }

    fn healthy(skew_us: i64, lost_every: u64) -> Observations {
        let mut o = Observations::default();
        for i in 0..90i64 {
            let t = i * 33_333;
            let lost = if lost_every > 0 && (i as u64).is_multiple_of(lost_every) {
                HandPoseT::LOST_NO_DEPTH
            } else {
                HandPoseT::LOST_NONE
            };
            o.observe(channels::HAND_POSE, &hand(t, lost), t + 2_000);
            if i % 3 == 0 {
                o.observe(
                    channels::MICO_STATUS,
                    &status(t, [0.0, 0.25, 0.3]),
                    t + 1_000,
                );
            }
            if i % 30 == 0 {
                for n in ["mico", "planner"] {
                    o.observe(channels::HEARTBEAT, &beat(n, t, ""), t + 500);
                }
                let tracker = beat("tracker", t - skew_us, "latency_ms_p50=15.2");
                o.observe(channels::HEARTBEAT, &tracker, t + 500);
            }
        }
        o
    }

    fn failed(lines: &[Check]) -> Vec<String> {
        lines
            .iter()
            .filter(|c| !c.pass)
            .map(|c| c.name.clone())
            .collect()
    }

    const DONE: EstopTrip = EstopTrip::Done {
        engage_ms: 3.0,
        reset_ms: 2.0,
    };

    fn judge(o: &Observations, trip: &EstopTrip, n: &Network) -> Vec<Check> {
        evaluate(o, 3.0, 3_000_000, &CheckConfig::default(), trip, n)
    }

    #[test]
    fn a_healthy_rig_passes_every_line() {
        let lines = judge(&healthy(0, 0), &DONE, &net(true, 0, 1));
        assert!(failed(&lines).is_empty(), "{lines:#?}");
        let latency = lines.iter().find(|c| c.name == "tracker latency").unwrap();
        assert!(
            latency.value.starts_with("15.2 ms (the camera's"),
            "{latency}"
        );
        assert_eq!(
            lines
                .iter()
                .filter(|c| c.name.starts_with("clock "))
                .count(),
            3
        );
    }

    #[test]
    fn each_fault_fails_its_own_line() {
        assert_eq!(
            failed(&judge(&healthy(50_000, 0), &DONE, &net(true, 0, 1))),
            ["clock tracker"]
        );
        assert_eq!(
            failed(&judge(&healthy(0, 4), &DONE, &net(true, 0, 1))),
            ["tracker lost share", "depth valid"]
        );
        assert_eq!(
            failed(&judge(
                &healthy(0, 0),
                &EstopTrip::NoAnswer,
                &net(true, 0, 1)
            )),
            ["e-stop round trip"]
        );
        assert_eq!(
            failed(&judge(&healthy(0, 0), &DONE, &net(false, 0, 2))),
            ["multicast route", "multicast ttl"]
        );
        let mut outside = healthy(0, 0);
        outside.observe(channels::MICO_STATUS, &status(0, [0.0, 0.9, 0.3]), 1);
        assert_eq!(
            failed(&judge(&outside, &DONE, &net(true, 1, 2))),
            ["arm inside the workspace"]
        );
    }

    #[test]
    fn an_empty_bus_fails_everything_but_the_network() {
        let lines = judge(
            &Observations::default(),
            &EstopTrip::NoArm,
            &net(true, 0, 1),
        );
        let f = failed(&lines);
        assert_eq!(f.len(), lines.len() - 2, "{lines:#?}");
        assert!(lines.iter().any(|c| c.name == "clocks agree" && !c.pass));
        assert!(lines
            .iter()
            .any(|c| c.name == "heartbeat tracker" && c.value == "none"));
    }

    #[test]
    fn routes_are_read_from_the_kernels_table() {
        let table = "Iface\tDestination\tGateway\tFlags\tRefCnt\tUse\tMetric\tMask\n\
                     eth0\t00000000\t0102A8C0\t0003\t0\t0\t0\t00000000\n\
                     lo\t000000E0\t00000000\t0001\t0\t0\t0\t000000F0\n";
        assert_eq!(multicast_route(table).as_deref(), Some("224.0.0.0/4 on lo"));
        let only_default = "Iface\tDestination\tGateway\tFlags\tRefCnt\tUse\tMetric\tMask\n\
                            eth0\t00000000\t0102A8C0\t0003\t0\t0\t0\t00000000\n";
        assert_eq!(
            multicast_route(only_default).as_deref(),
            Some("the default route on eth0")
        );
        assert_eq!(multicast_route("Iface\tDestination\n"), None);
    }
}
