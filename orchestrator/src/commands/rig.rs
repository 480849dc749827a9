//! `telestudy rig …`: the rig as a whole, built from its [`Topology`].

use std::path::PathBuf;
use std::time::Duration;

use clap::Subcommand;
use orchestrator::planning::models;
use planner::{Controller, Gain, Hand, Task};
use rig::clock::{Clock, WallClock};
use rig::topology::Topology;
use rig::trials::{TrialRunner, TrialSpec};

use super::node::NodeArgs;
use crate::cli::{parse_controller, parse_task, positive_rate, positive_seconds};

#[derive(Debug, Subcommand)]
pub enum RigCommand {
    /// Start the rig's nodes as child processes, print their heartbeats, stop them on Ctrl-C.
    Up {
        #[command(flatten)]
        common: NodeArgs,
        /// The simulated rig: simulated operator, MICO (unless --kinova-sdk) and world.
        /// Without it, the lab's rig on this PC: the MICO on --kinova-sdk, the planner, and the
        /// camera tracker when --camera is given.
        #[arg(long, required_unless_present = "kinova_sdk")]
        sim: bool,
        /// The real rig's camera (realsense, a recording or a recorded folder), as
        /// `node tracker --source camera --input` takes it.
        #[arg(long, conflicts_with = "sim", requires = "calibration")]
        camera: Option<String>,
        /// The camera's calibration file (`tracker calibrate`).
        #[arg(long, requires = "camera")]
        calibration: Option<PathBuf>,
        /// Also run trials back to back (tasks and controllers in turn), for soak tests.
        #[arg(long, requires = "sim")]
        loop_trials: bool,
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        tracker_hz: f64,
        /// Stop after this many seconds; default: until Ctrl-C/SIGTERM.
        #[arg(long, value_parser = positive_seconds)]
        duration_s: Option<f64>,
        /// The simulated operator keeps a hand over the table between trials (rehearsing
        /// `rig check`).
        #[arg(long, requires = "sim")]
        hand_in_view: bool,
        /// The MICO driver on Kinova's SDK (the real arm, or the stand-in) instead of the
        /// simulated arm.
        #[command(flatten)]
        kinova: super::node::KinovaArgs,
        /// Only these of the rig's nodes (e.g. `mico,planner,world` on the robot PC, the
        /// tracker on the camera PC with `node tracker`); default: all of them.
        #[arg(long, value_delimiter = ',')]
        nodes: Option<Vec<String>>,
        /// A node that dies is started again this many times (per node; 0: never). A
        /// session aborts a trial a required node died in, and runs it again.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(0..=100))]
        restarts: u32,
    },
    /// A live view of the bus, like lcm-spy: per channel rate, bytes/s, last seen, sequence
    /// gaps and decode errors, and the nodes' heartbeats.
    Status {
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Print every this many seconds.
        #[arg(long, default_value_t = 1.0, value_parser = positive_seconds)]
        every_s: f64,
        /// Stop after this many seconds; default: until Ctrl-C/SIGTERM.
        #[arg(long, value_parser = positive_seconds)]
        duration_s: Option<f64>,
    },
    /// Is the rig fit for a session? Listens, tries the e-stop (latch and reset), and prints
    /// one line per check: the tracker (rate, latency, lost share, a hand, depth), the arm
    /// (answers, inside the workspace, e-stop round trip), every node's heartbeat and clock,
    /// the multicast route and TTL. Exits non-zero when a check fails.
    Check {
        #[command(flatten)]
        check: CheckArgs,
    },
    /// Publish one trial's TRIAL_CONTROL start, wait for the world's verdict, publish the end
    /// and print the outcome as JSON (or, with --loop, trials in turn until stopped).
    Trial {
        #[command(flatten)]
        common: NodeArgs,
        /// use, transfer or handover.
        #[arg(long, default_value = "use", value_parser = parse_task)]
        task: Task,
        /// mimic, intent or knitro.
        #[arg(long, default_value = "knitro", value_parser = parse_controller)]
        controller: Controller,
        /// Arbitration gain on the mimic term (1 = as fitted).
        #[arg(long, default_value = "1")]
        gain: Gain,
        /// A trial without a verdict ends as a timeout after this many seconds.
        #[arg(long, default_value_t = 20.0, value_parser = positive_seconds)]
        timeout_s: f64,
        /// Every task under every controller in turn, until stopped.
        #[arg(long = "loop")]
        repeat: bool,
    },
    /// The whole simulated rig in this process on memq:// with a virtual clock: the same
    /// seed gives the same message stream, byte for byte. Writes it as an LCM event log.
    Lockstep {
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        /// Trials of the rotation (every task under every controller) to run.
        #[arg(long, default_value_t = 9, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        trials: u64,
        /// Virtual seconds to run.
        #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
        seconds: f64,
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        tracker_hz: f64,
        /// A trial without a verdict ends as a timeout after this many (virtual) seconds.
        #[arg(long, default_value_t = 20.0, value_parser = positive_seconds)]
        timeout_s: f64,
        /// Event log to write (must not exist); readable by lcm-logplayer and lcm-spy.
        #[arg(long)]
        log: PathBuf,
    },
}

pub fn run(command: RigCommand) -> anyhow::Result<()> {
    match command {
        RigCommand::Up {
            common,
            sim,
            camera,
            calibration,
            loop_trials,
            participant_seed,
            tracker_hz,
            duration_s,
            hand_in_view,
            kinova,
            nodes,
            restarts,
        } => {
            let epoch = common.time_epoch.unwrap_or_else(|| WallClock.now_utime());
            let mut topology = if sim {
                Topology::sim(participant_seed, tracker_hz).with_arm(kinova.arm()?)
            } else {
                Topology::real(kinova.arm()?, camera.zip(calibration))
            };
            if hand_in_view {
                topology = topology.with_hand_in_view();
            }
            let mut children = topology.children(&common.to_args(epoch));
            if let Some(only) = &nodes {
                let known: Vec<String> = children.iter().map(|c| c.name.clone()).collect();
                if let Some(bad) = only.iter().find(|n| !known.contains(n)) {
                    anyhow::bail!(
                        "--nodes: this rig has no node {bad:?} (it has {})",
                        known.join(", ")
                    );
                }
                children.retain(|c| only.contains(&c.name));
            }
            if loop_trials {
                let mut trials = rig::trials::loop_child();
                trials.args.extend(common.to_args(epoch));
                children.push(trials);
            }
            let cfg = rig::supervisor::SupervisorConfig {
                exe: std::env::current_exe()?,
                children,
                duration: duration_s.map(Duration::from_secs_f64),
                report_every: Duration::from_secs(2),
                silent_after: Duration::from_secs(3),
                start_timeout: Duration::from_secs(15),
                restarts,
                child_stderr: None,
            };
            let stdout = std::io::stdout();
            let ends =
                rig::supervisor::supervise(&cfg, common.lcm_url.as_ref(), &mut stdout.lock())?;
            let died: Vec<_> = ends.iter().filter(|e| e.died).collect();
            anyhow::ensure!(
                died.is_empty(),
                "{} node(s) died while the rig ran: {}",
                died.len(),
                died.iter()
                    .map(|e| format!("{} ({})", e.name, e.how))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        RigCommand::Check { check: args } => {
            eprintln!("rig check: hold a hand over the table, in the camera's view");
            let lines = check(&args)?;
            for l in &lines {
                outln!("{l}");
            }
            let failed = rig::check::failed(&lines);
            anyhow::ensure!(
                failed.is_empty(),
                "{} of {} checks failed: {}",
                failed.len(),
                lines.len(),
                failed.join(", ")
            );
            outln!("rig check: all {} checks passed", lines.len());
        }
        RigCommand::Status {
            lcm_url,
            every_s,
            duration_s,
        } => {
            let stdout = std::io::stdout();
            rig::supervisor::status(
                lcm_url.as_ref(),
                Duration::from_secs_f64(every_s),
                duration_s.map(Duration::from_secs_f64),
                &mut stdout.lock(),
            )?;
        }
        RigCommand::Trial {
            common,
            task,
            controller,
            gain,
            timeout_s,
            repeat,
        } => {
            let clock = common.clock()?;
            let specs = if repeat {
                TrialSpec::rotation()
            } else {
                vec![TrialSpec {
                    task,
                    controller,
                    gain,
                }]
            };
            // Give the nodes a moment (of rig time) to subscribe before the first start.
            let mut runner = TrialRunner::new(
                specs,
                repeat,
                clock.now_utime() + 500_000,
                Some(rig::repeat::EVERY),
            );
            runner.timeout = Duration::from_secs_f64(timeout_s);
            rig::supervisor::run_node(
                &mut runner,
                common.lcm_url.as_ref(),
                clock.as_ref(),
                common.exit_with_parent,
                rig::supervisor::stop_on_signals()?,
            )?;
            for o in runner.outcomes() {
                outln!("{}", serde_json::to_string(&o)?);
            }
        }
        RigCommand::Lockstep {
            participant_seed,
            trials,
            seconds,
            tracker_hz,
            timeout_s,
            log,
        } => {
            let p = models::load_planner(Hand::Mico3, None, None)?;
            let specs = TrialSpec::rotation()
                .into_iter()
                .cycle()
                .take(usize::try_from(trials)?)
                .collect();
            let cfg = rig::sim::SimConfig {
                participant_seed,
                trials: specs,
                tracker_hz,
                trial_timeout: Duration::from_secs_f64(timeout_s),
            };
            let (mut rig, outcomes) = rig::sim::lockstep_with_outcomes(p, &cfg)?;
            let t0 = std::time::Instant::now();
            let end = rig::sim::EPOCH + rig::clock::micros(Duration::from_secs_f64(seconds));
            rig.run_until(end)?;
            let wall = t0.elapsed().as_secs_f64();
            let outcomes = outcomes.lock().unwrap_or_else(|e| e.into_inner()).clone();
            for o in &outcomes {
                outln!("{}", serde_json::to_string(o)?);
            }
            eprintln!(
                "{} trials, {} successes, in {wall:.1} s of wall time",
                outcomes.len(),
                outcomes.iter().filter(|o| o.success).count()
            );
            let mut w = lcm::EventLogWriter::create(&log)?;
            for m in rig.log() {
                w.write_event(m.utime, &m.channel, &m.data)?;
            }
            eprintln!(
                "wrote {} messages ({} s of virtual time) to {}",
                rig.log().len(),
                seconds,
                log.display()
            );
        }
    }
    Ok(())
}

/// What `rig check` takes (and `session run` on a live rig).
#[derive(Debug, Clone, clap::Args)]
pub struct CheckArgs {
    /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
    #[arg(long, value_parser = lcm::Url::parse)]
    pub lcm_url: Option<lcm::Url>,
    /// How long to listen before judging, seconds.
    #[arg(long, default_value_t = 3.0, value_parser = positive_seconds)]
    pub listen_s: f64,
    /// How many PCs the rig spans (more than one needs a TTL of at least 1).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub hosts: u32,
    /// The nodes that must be there.
    #[arg(long, value_delimiter = ',', default_value = "mico,planner,tracker")]
    pub expect: Vec<String>,
    /// The largest clock difference between a node's host and this one, ms.
    #[arg(long, default_value_t = rig::check::Bounds::default().max_clock_skew_ms, value_parser = positive_ms)]
    pub max_clock_skew_ms: f64,
    /// A simulated rig run faster than the wall clock (`rig up --sim --time-scale`): judge
    /// its clocks on its scaled clock (with its --time-epoch).
    #[arg(long, default_value_t = 1.0, value_parser = crate::cli::positive_scale)]
    pub time_scale: f64,
    /// With --time-scale: the instant (µs since the epoch) the rig's scaled clocks agree on.
    #[arg(long)]
    pub time_epoch: Option<i64>,
}

fn positive_ms(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of milliseconds")),
    }
}

impl CheckArgs {
    /// The default check on `url` (what `session run` does before a live session).
    pub fn on(url: Option<lcm::Url>) -> CheckArgs {
        CheckArgs {
            lcm_url: url,
            listen_s: 3.0,
            hosts: 1,
            expect: rig::check::CheckConfig::default().expected_nodes,
            max_clock_skew_ms: rig::check::Bounds::default().max_clock_skew_ms,
            time_scale: 1.0,
            time_epoch: None,
        }
    }
}

/// Runs the rig check on the bus.
pub fn check(args: &CheckArgs) -> anyhow::Result<Vec<rig::check::Check>> {
    let url = lcm::Url::effective(args.lcm_url.as_ref())?;
    let lcm = lcm::Lcm::new(Some(url.as_str()))?;
    let mut cfg = rig::check::CheckConfig {
        listen: Duration::from_secs_f64(args.listen_s),
        expected_nodes: args.expect.clone(),
        hosts: args.hosts,
        ..Default::default()
    };
    cfg.bounds.max_clock_skew_ms = args.max_clock_skew_ms;
    if args.time_scale == 1.0 && args.time_epoch.is_none() {
        return Ok(rig::check::run(&lcm, &url, &WallClock, &cfg)?);
    }
    let epoch = args.time_epoch.unwrap_or_else(|| WallClock.now_utime());
    let clock = rig::clock::ScaledClock::new(epoch, args.time_scale)
        .ok_or_else(|| anyhow::anyhow!("invalid time scale {}", args.time_scale))?;
    Ok(rig::check::run(&lcm, &url, &clock, &cfg)?)
}
