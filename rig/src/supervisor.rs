//! Processes: a node as a process ([`run_node`]), the supervisor that starts the rig's nodes as
//! children (`telestudy rig up`), and the live bus view (`telestudy rig status`).
//!
//! Children are started with `--exit-with-parent`: if the supervisor dies without stopping
//! them (kill -9), they notice that their parent changed and exit, so no node is orphaned.
//! SIGINT and SIGTERM become flags (signal-hook), never an abrupt exit: the supervisor sends
//! SIGTERM to every child, waits for each, and reports how each one ended.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcm::{Lcm, Message, Url};
use lcmtypes::channels;
use lcmtypes::telestudy::HeartbeatT;

use crate::bus::{run_process, Node, StopWhen};
use crate::clock::Clock;
use crate::counters::SeqGaps;

#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    #[error("LCM")]
    Lcm(#[from] lcm::Error),
    #[error("cannot install the signal handler")]
    Signal(#[source] std::io::Error),
    #[error("cannot start node {name}")]
    Spawn {
        name: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write the report")]
    Output(#[source] std::io::Error),
}

/// A flag set by SIGINT or SIGTERM.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>, SupervisorError> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&flag)).map_err(SupervisorError::Signal)?;
    }
    Ok(flag)
}

/// Runs one node as this process until SIGINT/SIGTERM, its own end, or (with
/// `exit_with_parent`) its parent's death.
pub fn run_node(
    node: &mut dyn Node,
    url: Option<&Url>,
    clock: &dyn Clock,
    exit_with_parent: bool,
) -> Result<(), SupervisorError> {
    let lcm = Lcm::new(url.map(Url::as_str))?;
    let stop = StopWhen {
        flag: Some(stop_on_signals()?),
        parent_exits: exit_with_parent,
    };
    run_process(node, &lcm, clock, &stop)?;
    Ok(())
}

/// One child of the supervisor: a name and the `telestudy` arguments that start it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildSpec {
    pub name: String,
    pub args: Vec<String>,
}

#[derive(Debug, Clone)]
pub struct SupervisorConfig {
    /// The `telestudy` binary (normally the running one).
    pub exe: PathBuf,
    pub children: Vec<ChildSpec>,
    /// Stop after this long (bounded runs, tests); default: until SIGINT/SIGTERM.
    pub duration: Option<Duration>,
    /// How often the heartbeat table is printed.
    pub report_every: Duration,
    /// A node silent for this long is reported as such.
    pub silent_after: Duration,
    /// How long to wait for a node's first heartbeat before starting the next one anyway.
    pub start_timeout: Duration,
}

/// How each child ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChildEnd {
    pub name: String,
    pub pid: u32,
    /// `exit 0`, `exit 3`, `signal 9`, ….
    pub how: String,
    /// It died while the rig ran (not stopped by the supervisor).
    pub died: bool,
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

#[derive(Debug, Clone, Default)]
struct Beat {
    last: Option<Instant>,
    message: HeartbeatT,
}

/// Starts the children, prints their heartbeats, reports any that dies, and stops them all on
/// SIGINT/SIGTERM (or after `duration`).
pub fn supervise(
    config: &SupervisorConfig,
    url: Option<&Url>,
    out: &mut dyn Write,
) -> Result<Vec<ChildEnd>, SupervisorError> {
    let stop = stop_on_signals()?;
    let lcm = Lcm::new(url.map(Url::as_str))?;
    let beats: Arc<Mutex<BTreeMap<String, Beat>>> = Arc::default();
    let b = Arc::clone(&beats);
    let _sub = lcm.subscribe(channels::HEARTBEAT, move |r: lcm::Received<HeartbeatT>| {
        if let Ok(m) = r.message {
            let mut beats = b.lock().unwrap_or_else(|e| e.into_inner());
            beats.insert(
                m.node.clone(),
                Beat {
                    last: Some(Instant::now()),
                    message: m,
                },
            );
        }
    })?;
    let mut running: Vec<(ChildSpec, Child)> = Vec::new();
    for spec in &config.children {
        let mut cmd = Command::new(&config.exe);
        cmd.args(&spec.args)
            .arg("--exit-with-parent")
            .stdin(Stdio::null());
        match cmd.spawn() {
            Ok(child) => {
                writeln!(out, "rig: started {} (pid {})", spec.name, child.id())
                    .map_err(SupervisorError::Output)?;
                running.push((spec.clone(), child));
                // In order: each node is up (its first heartbeat says it has subscribed)
                // before the next starts, so the tracker's first sample finds a planner.
                let up = Instant::now();
                while !beats
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .contains_key(&spec.name)
                    && up.elapsed() < config.start_timeout
                    && !stop.load(Ordering::SeqCst)
                {
                    lcm.handle_timeout(Duration::from_millis(50))?;
                }
            }
            Err(source) => {
                stop_children(&mut running, out)?;
                return Err(SupervisorError::Spawn {
                    name: spec.name.clone(),
                    source,
                });
            }
        }
    }
    let started = Instant::now();
    let mut next_report = started + config.report_every;
    let mut ends: Vec<ChildEnd> = Vec::new();
    while !stop.load(Ordering::SeqCst) && config.duration.is_none_or(|d| started.elapsed() < d) {
        lcm.handle_timeout(Duration::from_millis(100))?;
        // A child that died on its own is reported at once, with how it ended.
        let mut i = 0;
        while i < running.len() {
            if let Ok(Some(status)) = running[i].1.try_wait() {
                let (spec, child) = running.remove(i);
                let end = ChildEnd {
                    name: spec.name.clone(),
                    pid: child.id(),
                    how: describe(status),
                    died: true,
                };
                writeln!(
                    out,
                    "rig: node {} (pid {}) died: {}",
                    end.name, end.pid, end.how
                )
                .map_err(SupervisorError::Output)?;
                ends.push(end);
            } else {
                i += 1;
            }
        }
        if Instant::now() >= next_report {
            next_report += config.report_every;
            let beats = beats.lock().unwrap_or_else(|e| e.into_inner()).clone();
            report(&beats, &running, config.silent_after, out).map_err(SupervisorError::Output)?;
        }
    }
    writeln!(out, "rig: stopping {} nodes", running.len()).map_err(SupervisorError::Output)?;
    ends.extend(stop_children(&mut running, out)?);
    Ok(ends)
}

fn report(
    beats: &BTreeMap<String, Beat>,
    running: &[(ChildSpec, Child)],
    silent_after: Duration,
    out: &mut dyn Write,
) -> std::io::Result<()> {
    for (spec, child) in running {
        let line = match beats.get(&spec.name) {
            Some(Beat {
                last: Some(t),
                message: m,
            }) => {
                let age = t.elapsed();
                let state = match m.state {
                    HeartbeatT::STATE_RUNNING => "running",
                    HeartbeatT::STATE_DEGRADED => "DEGRADED",
                    HeartbeatT::STATE_STARTING => "starting",
                    HeartbeatT::STATE_STOPPING => "stopping",
                    _ => "?",
                };
                let silent = if age > silent_after { " SILENT" } else { "" };
                format!(
                    "{:8} pid {:6} {state:8}{silent} beat {:5.1} s ago  in {} out {} decode_errors {} seq_gaps {}  {}",
                    spec.name,
                    child.id(),
                    age.as_secs_f64(),
                    m.messages_in,
                    m.messages_out,
                    m.decode_errors,
                    m.seq_gaps,
                    m.detail
                )
            }
            _ => format!("{:8} pid {:6} no heartbeat yet", spec.name, child.id()),
        };
        writeln!(out, "rig: {line}")?;
    }
    Ok(())
}

/// SIGTERM to every child (through kill(1): std sends only SIGKILL), then waits up to 3 s for
/// each before SIGKILL.
fn stop_children(
    running: &mut Vec<(ChildSpec, Child)>,
    out: &mut dyn Write,
) -> Result<Vec<ChildEnd>, SupervisorError> {
    for (_, child) in running.iter() {
        let _ = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .stderr(Stdio::null())
            .status();
    }
    let mut ends = Vec::new();
    for (spec, mut child) in running.drain(..) {
        let deadline = Instant::now() + Duration::from_secs(3);
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20));
                }
                _ => {
                    let _ = child.kill();
                    break child.wait().ok();
                }
            }
        };
        let how = status.map_or("unknown".into(), describe);
        writeln!(
            out,
            "rig: {} (pid {}) stopped: {how}",
            spec.name,
            child.id()
        )
        .map_err(SupervisorError::Output)?;
        ends.push(ChildEnd {
            name: spec.name,
            pid: child.id(),
            how,
            died: false,
        });
    }
    Ok(ends)
}

/// Per channel, what `rig status` shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelStats {
    pub messages: u64,
    pub bytes: u64,
    pub decode_errors: u64,
    pub seq_gaps: i64,
    pub last_recv_utime: i64,
    /// Messages and bytes since the last report (for rates).
    window_messages: u64,
    window_bytes: u64,
}

/// Per channel stats, sequence numbers seen, and the last heartbeat of every node.
type BusView = (
    BTreeMap<String, ChannelStats>,
    SeqGaps,
    BTreeMap<String, HeartbeatT>,
);

/// Watches every channel like lcm-spy: rates, bytes/s, last seen, sequence gaps and decode
/// errors (against the catalogue's type for the channel), and the nodes' heartbeats. Prints a
/// table every `every` until SIGINT/SIGTERM or `duration`.
pub fn status(
    url: Option<&Url>,
    every: Duration,
    duration: Option<Duration>,
    out: &mut dyn Write,
) -> Result<BTreeMap<String, ChannelStats>, SupervisorError> {
    let stop = stop_on_signals()?;
    let lcm = Lcm::new(url.map(Url::as_str))?;
    let stats: Arc<Mutex<BusView>> = Arc::default();
    let s = Arc::clone(&stats);
    let _sub = lcm.subscribe_raw(".*", move |m| {
        let mut guard = s.lock().unwrap_or_else(|e| e.into_inner());
        let (table, gaps, beats) = &mut *guard;
        let c = table.entry(m.channel.clone()).or_default();
        c.messages += 1;
        c.window_messages += 1;
        c.bytes += m.data.len() as u64;
        c.window_bytes += m.data.len() as u64;
        c.last_recv_utime = m.recv_utime;
        let ty = channels::CATALOGUE
            .iter()
            .find(|(ch, _)| *ch == m.channel)
            .map(|(_, t)| *t);
        match ty.and_then(|t| lcmtypes::reencode(t, &m.data)) {
            Some(Ok(_)) => {
                // Every catalogue type begins with utime then seq, after the fingerprint.
                // Sequence numbers are per publisher: heartbeats come from every node.
                let mut key = m.channel.clone();
                if m.channel == channels::HEARTBEAT {
                    if let Ok(h) = HeartbeatT::decode(&m.data) {
                        key = format!("{}/{}", m.channel, h.node);
                        // "Last beat" by this receiver's clock: a node may run a scaled one.
                        beats.insert(
                            h.node.clone(),
                            HeartbeatT {
                                utime: m.recv_utime,
                                ..h
                            },
                        );
                    }
                }
                if let Some(seq) = m.data.get(16..24).and_then(|b| b.try_into().ok()) {
                    c.seq_gaps += gaps.observe(&key, i64::from_be_bytes(seq));
                }
            }
            Some(Err(_)) => c.decode_errors += 1,
            // Not a catalogue channel: counted, not judged.
            None => {}
        }
    })?;
    let started = Instant::now();
    let mut last = Instant::now();
    loop {
        let done = stop.load(Ordering::SeqCst) || duration.is_some_and(|d| started.elapsed() >= d);
        lcm.handle_timeout(Duration::from_millis(50))?;
        // The last report covers what is left of the period, unless that is too short for a
        // rate to mean anything.
        if last.elapsed() >= every || (done && last.elapsed() >= every / 4) {
            let window = last.elapsed().as_secs_f64().max(1e-3);
            last = Instant::now();
            let now = crate::clock::WallClock.now_utime();
            let mut guard = stats.lock().unwrap_or_else(|e| e.into_inner());
            let (table, _, beats) = &mut *guard;
            let mut text = String::new();
            text.push_str(&format!(
                "{:14} {:>8} {:>10} {:>10} {:>8} {:>6} {:>6}\n",
                "channel", "msg/s", "bytes/s", "last seen", "total", "gaps", "errors"
            ));
            for (name, c) in table.iter_mut() {
                text.push_str(&format!(
                    "{:14} {:>8.1} {:>10.0} {:>8.2} s {:>8} {:>6} {:>6}\n",
                    name,
                    c.window_messages as f64 / window,
                    c.window_bytes as f64 / window,
                    (now - c.last_recv_utime) as f64 * 1e-6,
                    c.messages,
                    c.seq_gaps,
                    c.decode_errors
                ));
                c.window_messages = 0;
                c.window_bytes = 0;
            }
            for (node, h) in beats.iter() {
                text.push_str(&format!(
                    "node {:10} state {} in {} out {} decode_errors {} seq_gaps {} beat {:.1} s ago  {}\n",
                    node,
                    h.state,
                    h.messages_in,
                    h.messages_out,
                    h.decode_errors,
                    h.seq_gaps,
                    (now - h.utime) as f64 * 1e-6,
                    h.detail
                ));
            }
            writeln!(out, "{text}").map_err(SupervisorError::Output)?;
            out.flush().map_err(SupervisorError::Output)?;
        }
        if done {
            let guard = stats.lock().unwrap_or_else(|e| e.into_inner());
            return Ok(guard.0.clone());
        }
    }
}
