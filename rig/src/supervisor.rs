//! Processes: a node as a process ([`run_node`]), the supervisor that starts the rig's nodes as
//! children (`telestudy rig up`), and the live bus view (`telestudy rig status`).
//!
//! Children are started with `--exit-with-parent`: if the supervisor dies without stopping
//! them (kill -9), they notice that their parent changed and exit, so no node is orphaned.
//! SIGINT, SIGTERM and SIGHUP become flags (signal-hook), never an abrupt exit: the supervisor sends
//! SIGTERM to every child, waits for each, and reports how each one ended.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lcm::{Lcm, Url};
use lcmtypes::channels;

use crate::bus::{run_process, Node, StopWhen};
use crate::clock::{Clock, WallClock};
use crate::monitor::{BusMonitor, Snapshot};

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
    #[error("node {name} stopped: {why}")]
    NodeFailed { name: String, why: String },
}

/// A flag set by SIGINT, SIGTERM or SIGHUP.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>, SupervisorError> {
    let flag = Arc::new(AtomicBool::new(false));
    // SIGHUP: the experimenter's terminal went away; stop as cleanly as on Ctrl-C.
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(sig, Arc::clone(&flag)).map_err(SupervisorError::Signal)?;
    }
    Ok(flag)
}

/// Runs one node as this process until `signals` ([`stop_on_signals`], taken before the node
/// was built, so a signal while it starts, e.g. while the arm homes, still stops it cleanly),
/// its own end, or (with `exit_with_parent`) its parent's death.
pub fn run_node(
    node: &mut dyn Node,
    url: Option<&Url>,
    clock: &dyn Clock,
    exit_with_parent: bool,
    signals: Arc<AtomicBool>,
) -> Result<(), SupervisorError> {
    let lcm = Lcm::new(url.map(Url::as_str))?;
    let stop = StopWhen {
        flag: Some(signals),
        parent_exits: exit_with_parent,
    };
    run_process(node, &lcm, clock, &stop)?;
    match node.failure() {
        Some(why) => Err(SupervisorError::NodeFailed {
            name: node.name().to_string(),
            why,
        }),
        None => Ok(()),
    }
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
    /// How many times `supervise` starts a node again that died on its own (per node, over the
    /// rig's life; 0: never). A node that keeps dying is left dead and said so.
    pub restarts: u32,
    /// Append the children's stderr to this file instead of sharing ours (a full-screen
    /// console owns the terminal).
    pub child_stderr: Option<PathBuf>,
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

/// The rig's nodes as this process's children.
pub struct Children {
    running: Vec<(ChildSpec, Child)>,
    /// Per node, how many times it was started again.
    restarted: std::collections::BTreeMap<String, u32>,
}

/// Starts `spec` as a child of `config.exe`.
fn spawn(config: &SupervisorConfig, spec: &ChildSpec) -> Result<Child, SupervisorError> {
    let fail = |source| SupervisorError::Spawn {
        name: spec.name.clone(),
        source,
    };
    let mut cmd = Command::new(&config.exe);
    cmd.args(&spec.args)
        .arg("--exit-with-parent")
        .stdin(Stdio::null());
    if let Some(path) = &config.child_stderr {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(fail)?;
        cmd.stderr(file);
    }
    cmd.spawn().map_err(fail)
}

impl Children {
    /// Starts `config.children` in order, each once its first heartbeat is seen on `lcm` (it
    /// has subscribed) or after `start_timeout`, so the tracker's first sample finds a
    /// planner. A start that fails stops those already started.
    pub fn start(
        config: &SupervisorConfig,
        lcm: &Lcm,
        stop: &AtomicBool,
        out: &mut dyn Write,
    ) -> Result<Children, SupervisorError> {
        let beats = watch(lcm, channels::HEARTBEAT)?;
        let mut children = Children {
            running: Vec::new(),
            restarted: Default::default(),
        };
        for spec in &config.children {
            match spawn(config, spec) {
                Ok(child) => {
                    writeln!(out, "rig: started {} (pid {})", spec.name, child.id())
                        .map_err(SupervisorError::Output)?;
                    children.running.push((spec.clone(), child));
                    let up = Instant::now();
                    while beats
                        .0
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .node(&spec.name)
                        .is_none()
                        && up.elapsed() < config.start_timeout
                        && !stop.load(Ordering::SeqCst)
                    {
                        lcm.handle_timeout(Duration::from_millis(50))?;
                    }
                }
                Err(e) => {
                    children.stop(out)?;
                    return Err(e);
                }
            }
        }
        Ok(children)
    }

    /// The children that died since the last call, each reported on `out` with how it ended.
    pub fn reap(&mut self, out: &mut dyn Write) -> Result<Vec<ChildEnd>, SupervisorError> {
        let mut ends = Vec::new();
        let mut i = 0;
        while i < self.running.len() {
            if let Ok(Some(status)) = self.running[i].1.try_wait() {
                let (spec, child) = self.running.remove(i);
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
        Ok(ends)
    }

    /// Starts again each of `ends` that died, while its node has restarts left
    /// (`config.restarts`), and says so on `out` either way. Not waiting for its heartbeat:
    /// the rig's other nodes run on meanwhile.
    pub fn restart(
        &mut self,
        config: &SupervisorConfig,
        ends: &[ChildEnd],
        out: &mut dyn Write,
    ) -> Result<(), SupervisorError> {
        for end in ends.iter().filter(|e| e.died) {
            let Some(spec) = config.children.iter().find(|c| c.name == end.name) else {
                continue;
            };
            let used = self.restarted.entry(end.name.clone()).or_default();
            if *used >= config.restarts {
                writeln!(
                    out,
                    "rig: node {} not started again ({} restarts allowed, {} used)",
                    end.name, config.restarts, used
                )
                .map_err(SupervisorError::Output)?;
                continue;
            }
            *used += 1;
            let n = *used;
            let child = spawn(config, spec)?;
            writeln!(
                out,
                "rig: restarted {} (pid {}), restart {n} of {}",
                end.name,
                child.id(),
                config.restarts
            )
            .map_err(SupervisorError::Output)?;
            self.running.push((spec.clone(), child));
        }
        Ok(())
    }

    /// Stops every child still running and reports how each ended.
    pub fn stop(mut self, out: &mut dyn Write) -> Result<Vec<ChildEnd>, SupervisorError> {
        stop_children(&mut self.running, out)
    }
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
    let beats = watch(&lcm, channels::HEARTBEAT)?;
    let mut children = Children::start(config, &lcm, &stop, out)?;
    let started = Instant::now();
    let mut next_report = started + config.report_every;
    let mut ends: Vec<ChildEnd> = Vec::new();
    while !stop.load(Ordering::SeqCst) && config.duration.is_none_or(|d| started.elapsed() < d) {
        lcm.handle_timeout(Duration::from_millis(100))?;
        // A child that died on its own is reported at once, with how it ended, and started
        // again while it has restarts left.
        let died = children.reap(out)?;
        children.restart(config, &died, out)?;
        ends.extend(died);
        if Instant::now() >= next_report {
            next_report += config.report_every;
            let snapshot = beats
                .0
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .snapshot(WallClock.now_utime());
            report(&snapshot, &children.running, config.silent_after, out)
                .map_err(SupervisorError::Output)?;
        }
    }
    writeln!(out, "rig: stopping {} nodes", children.running.len())
        .map_err(SupervisorError::Output)?;
    ends.extend(children.stop(out)?);
    Ok(ends)
}

/// A [`BusMonitor`] fed by a subscription to `channels` (a regex) on `lcm`, with the
/// subscription that feeds it.
fn watch(
    lcm: &Lcm,
    channels: &str,
) -> Result<(Arc<Mutex<BusMonitor>>, lcm::Subscription), SupervisorError> {
    let monitor: Arc<Mutex<BusMonitor>> = Arc::default();
    let m = Arc::clone(&monitor);
    let sub = lcm.subscribe_raw(channels, move |msg| {
        m.lock().unwrap_or_else(|e| e.into_inner()).observe(
            &msg.channel,
            &msg.data,
            msg.recv_utime,
        );
    })?;
    Ok((monitor, sub))
}

fn report(
    snapshot: &Snapshot,
    running: &[(ChildSpec, Child)],
    silent_after: Duration,
    out: &mut dyn Write,
) -> std::io::Result<()> {
    for (spec, child) in running {
        let line = match snapshot.nodes.iter().find(|n| n.node == spec.name) {
            Some(n) => {
                let m = &n.heartbeat;
                let state = n.state.map_or("?", |s| s.name());
                let silent = if n.beat_age_s > silent_after.as_secs_f64() {
                    " SILENT"
                } else {
                    ""
                };
                format!(
                    "{:8} pid {:6} {state:8}{silent} beat {:5.1} s ago  in {} out {} decode_errors {} seq_gaps {}  {}",
                    spec.name,
                    child.id(),
                    n.beat_age_s,
                    m.messages_in,
                    m.messages_out,
                    m.decode_errors,
                    m.seq_gaps,
                    m.detail
                )
            }
            None => format!("{:8} pid {:6} no heartbeat yet", spec.name, child.id()),
        };
        writeln!(out, "rig: {line}")?;
    }
    Ok(())
}

/// Sends `SIG<name>` (e.g. "TERM", "INT") to `child` through kill(1): std sends only SIGKILL,
/// and this crate has no `unsafe`. A child that is gone already is no error.
pub fn signal(child: &Child, name: &str) {
    let _ = Command::new("kill")
        .args([format!("-{name}"), child.id().to_string()])
        .stderr(Stdio::null())
        .status();
}

/// SIGTERM to every child, then waits up to 3 s for each before SIGKILL.
fn stop_children(
    running: &mut Vec<(ChildSpec, Child)>,
    out: &mut dyn Write,
) -> Result<Vec<ChildEnd>, SupervisorError> {
    for (_, child) in running.iter() {
        signal(child, "TERM");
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

/// Watches every channel like lcm-spy (a [`BusMonitor`]) and prints its table every
/// `every` until SIGINT/SIGTERM or `duration`. Returns the last snapshot.
pub fn status(
    url: Option<&Url>,
    every: Duration,
    duration: Option<Duration>,
    out: &mut dyn Write,
) -> Result<Snapshot, SupervisorError> {
    let stop = stop_on_signals()?;
    let lcm = Lcm::new(url.map(Url::as_str))?;
    let (monitor, _sub) = watch(&lcm, ".*")?;
    let started = Instant::now();
    let mut last = Instant::now();
    let mut snapshot = None;
    loop {
        let done = stop.load(Ordering::SeqCst) || duration.is_some_and(|d| started.elapsed() >= d);
        lcm.handle_timeout(Duration::from_millis(50))?;
        // The last report covers what is left of the period, unless that is too short for a
        // rate to mean anything.
        if last.elapsed() >= every || (done && last.elapsed() >= every / 4) {
            last = Instant::now();
            let s = monitor
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .snapshot(WallClock.now_utime());
            writeln!(out, "{}", s.render()).map_err(SupervisorError::Output)?;
            out.flush().map_err(SupervisorError::Output)?;
            snapshot = Some(s);
        }
        if done {
            let now = WallClock.now_utime();
            return Ok(snapshot.unwrap_or_else(|| {
                monitor
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .snapshot(now)
            }));
        }
    }
}
