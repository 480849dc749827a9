//! `telestudy`: parse the command line, validate it into a typed config, dispatch.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use clap::{Parser, Subcommand, ValueEnum};
use orchestrator::models;
use planner::gmm::Covariance;
use planner::Hand;

/// telestudy: run, record, replay and analyse a shared-control telemanipulation study.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Publish one message on every catalogue channel over LCM and print what came back.
    Smoke {
        /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
        #[arg(long, value_parser = lcm::Url::parse)]
        lcm_url: Option<lcm::Url>,
        /// Seconds to wait for the messages to come back.
        #[arg(long, default_value_t = 5.0, value_parser = positive_seconds)]
        timeout: f64,
    },
    /// Grasp models: demonstrations, fitting, inspection, divergences.
    Model {
        #[command(subcommand)]
        command: ModelCommand,
    },
    /// Run one node of the rig.
    Node {
        #[command(subcommand)]
        node: NodeCommand,
    },
    /// The rig as a whole: start it, watch the bus, run trials without the orchestrator.
    Rig {
        #[command(subcommand)]
        command: RigCommand,
    },
    /// Plan JSON problems from stdin (one per line), one JSON answer per line on stdout.
    Plan {
        /// Robot hand: human, mico3, gripper2, hand5.
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        /// Robot model file (default: fitted from the shipped demonstrations).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Human model file, for intent inference and arbitration (default: shipped).
        #[arg(long)]
        human_model: Option<PathBuf>,
    },
}

/// What every node process takes: where the bus is, and how time runs.
#[derive(Debug, Clone, clap::Args)]
struct NodeArgs {
    /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
    #[arg(long, value_parser = lcm::Url::parse)]
    lcm_url: Option<lcm::Url>,
    /// Run time this many times faster than the wall clock (simulations only).
    #[arg(long, default_value_t = 1.0, value_parser = positive_scale)]
    time_scale: f64,
    /// The instant (µs since the epoch) the scaled clocks of a rig agree on; default: now.
    #[arg(long)]
    time_epoch: Option<i64>,
    /// Exit when the parent process goes away (the supervisor passes it to its children).
    #[arg(long)]
    exit_with_parent: bool,
}

#[derive(Debug, Subcommand)]
enum NodeCommand {
    /// HAND_POSE + TRIAL_CONTROL in; GRASP_PLAN, MICO_COMMAND and HEARTBEAT out.
    Planner {
        #[command(flatten)]
        common: NodeArgs,
        /// MICO model file (default: fitted from the shipped demonstrations).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        human_model: Option<PathBuf>,
        /// Milliseconds after which a hand sample is stale (the node then holds).
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
        stale_ms: u64,
        /// Heartbeat period in milliseconds (200 to 1000: 1 to 5 Hz).
        #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(200..=1000))]
        heartbeat_ms: u64,
        /// Stop after this many heartbeats (bounded runs); default: run until stopped.
        #[arg(long)]
        heartbeats: Option<u64>,
    },
    /// The MICO driver: MICO_COMMAND + ESTOP in, MICO_STATUS out (watchdog, e-stop latch).
    Mico {
        #[command(flatten)]
        common: NodeArgs,
        /// The simulated arm (the only backend built in; hardware implements rig::mico::Driver).
        #[arg(long, required = true)]
        sim: bool,
        /// MICO_STATUS rate, Hz.
        #[arg(long, default_value_t = 10.0, value_parser = positive_rate)]
        status_hz: f64,
        /// Halt when no valid command came for this long while moving, ms.
        #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(20..=5_000))]
        watchdog_ms: u64,
    },
    /// The simulated world: the cup, judged by the ground-truth affordances; WORLD_STATE out.
    World {
        #[command(flatten)]
        common: NodeArgs,
    },
    /// The hand tracker: HAND_POSE out.
    Tracker {
        #[command(flatten)]
        common: NodeArgs,
        #[arg(long, value_enum)]
        source: Source,
        /// The simulated participant (the same seed, the same participant).
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        /// HAND_POSE rate, Hz.
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        rate_hz: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Source {
    /// The simulated operator.
    Sim,
    /// MediaPipe-Hands-style landmarks as JSON lines on stdin (scripts/camera_landmarks.py).
    Landmarks,
}

#[derive(Debug, Subcommand)]
enum RigCommand {
    /// Start the rig's nodes as child processes, print their heartbeats, stop them on Ctrl-C.
    Up {
        #[command(flatten)]
        common: NodeArgs,
        /// The simulated rig: simulated operator, MICO and world (required until hardware).
        #[arg(long, required = true)]
        sim: bool,
        /// Also run trials back to back (tasks and controllers in turn), for soak tests.
        #[arg(long)]
        loop_trials: bool,
        #[arg(long, default_value_t = 1)]
        participant_seed: u64,
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        tracker_hz: f64,
        /// Stop after this many seconds; default: until Ctrl-C/SIGTERM.
        #[arg(long, value_parser = positive_seconds)]
        duration_s: Option<f64>,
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
    /// Publish one trial's TRIAL_CONTROL start, wait for the world's verdict, publish the end
    /// and print the outcome as JSON (or, with --loop, trials in turn until stopped).
    Trial {
        #[command(flatten)]
        common: NodeArgs,
        #[arg(long, value_enum, default_value_t = Task::Use)]
        task: Task,
        #[arg(long, value_enum, default_value_t = Ctl::Knitro)]
        controller: Ctl,
        /// Arbitration gain on the mimic term (1 = as fitted).
        #[arg(long, default_value_t = 1.0)]
        gain: f64,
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Task {
    Use,
    Transfer,
    Handover,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Ctl {
    Mimic,
    Intent,
    Knitro,
}

#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Generate seeded demonstrations from the simulated world's ground truth (CSV).
    Demos {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        #[arg(long, default_value_t = models::SHIPPED_SEED)]
        seed: u64,
        #[arg(long, default_value_t = models::SHIPPED_PER_COMBINATION)]
        per_combination: usize,
        /// Output CSV (must not exist).
        #[arg(long)]
        out: PathBuf,
    },
    /// Fit a grasp model (EM) to demonstrations.
    Fit {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        /// CSV: the schema's feature columns and `tasks`.
        #[arg(long)]
        demos: PathBuf,
        /// Output model file (must not exist).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Cov::Diagonal)]
        covariance: Cov,
    },
    /// Print everything needed to rebuild the planner's objective.
    Show {
        #[arg(long, value_parser = parse_hand)]
        hand: Hand,
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        human_model: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = Format::Json)]
        format: Format,
    },
    /// The KL divergence matrix over the four hand structures (rows P, columns Q).
    Divergence {
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Cov {
    Diagonal,
    Full,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    Json,
    Text,
}

fn parse_hand(s: &str) -> Result<Hand, String> {
    Hand::parse(s).ok_or_else(|| format!("unknown hand {s:?} (human, mico3, gripper2, hand5)"))
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

fn positive_scale(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(v),
        _ => Err(format!("{s:?} is not a time scale in (0, 1000]")),
    }
}

fn positive_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 100_000.0 => Ok(v),
        _ => Err(format!("{s:?} is not a rate in (0, 100000] Hz")),
    }
}

impl NodeArgs {
    /// The clock the node runs on: the wall clock, or the rig's scaled clock.
    fn clock(&self) -> anyhow::Result<Box<dyn rig::clock::Clock>> {
        if self.time_scale == 1.0 && self.time_epoch.is_none() {
            return Ok(Box::new(rig::clock::WallClock));
        }
        let epoch = self.time_epoch.unwrap_or_else(now_utime);
        let c = rig::clock::ScaledClock::new(epoch, self.time_scale)
            .ok_or_else(|| anyhow::anyhow!("invalid time scale {}", self.time_scale))?;
        Ok(Box::new(c))
    }

    /// These options as arguments for a child process (with the rig's common epoch).
    fn to_args(&self, epoch: i64) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(u) = &self.lcm_url {
            v.extend(["--lcm-url".to_string(), u.as_str().to_string()]);
        }
        if self.time_scale != 1.0 {
            v.extend([
                "--time-scale".to_string(),
                self.time_scale.to_string(),
                "--time-epoch".to_string(),
                epoch.to_string(),
            ]);
        }
        v
    }
}

fn task_code(t: Task) -> i8 {
    use lcmtypes::telestudy::TrialControlT as T;
    match t {
        Task::Use => T::TASK_USE,
        Task::Transfer => T::TASK_TRANSFER,
        Task::Handover => T::TASK_HANDOVER,
    }
}

fn controller_code(c: Ctl) -> i8 {
    use lcmtypes::telestudy::TrialControlT as T;
    match c {
        Ctl::Mimic => T::CONTROLLER_MIMIC,
        Ctl::Intent => T::CONTROLLER_INTENT,
        Ctl::Knitro => T::CONTROLLER_KNITRO,
    }
}

fn now_utime() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Smoke { lcm_url, timeout } => {
            let cfg = orchestrator::smoke::SmokeConfig {
                url: lcm_url,
                timeout: Duration::from_secs_f64(timeout),
            };
            let report = orchestrator::smoke::run(&cfg, now_utime())?;
            print!("{}", report.render());
            anyhow::ensure!(
                report.decode_errors() == 0,
                "{} catalogue messages did not decode",
                report.decode_errors()
            );
        }
        Command::Model { command } => match command {
            ModelCommand::Demos {
                hand,
                seed,
                per_combination,
                out,
            } => {
                let n = models::write_demos(hand, seed, per_combination, &out)?;
                eprintln!(
                    "wrote {n} demonstrations of {} to {}",
                    hand.name(),
                    out.display()
                );
            }
            ModelCommand::Fit {
                hand,
                demos,
                out,
                covariance,
            } => {
                let cov = match covariance {
                    Cov::Diagonal => Covariance::Diagonal,
                    Cov::Full => Covariance::Full,
                };
                let m = models::fit(hand, &demos, cov, &out)?;
                eprintln!(
                    "fitted {} components for {} to {}",
                    m.components.len(),
                    hand.name(),
                    out.display()
                );
            }
            ModelCommand::Show {
                hand,
                model,
                human_model,
                format,
            } => {
                let p = models::load_planner(hand, model.as_deref(), human_model.as_deref())?;
                let human = models::load_model(Hand::Human, human_model.as_deref())?;
                let r = models::report(&p, &human)?;
                if format == Format::Json {
                    println!("{}", serde_json::to_string_pretty(&r)?);
                } else {
                    println!(
                        "hand {}: features {}",
                        hand.name(),
                        r.feature_names.join(", ")
                    );
                    println!(
                        "lower {:?}\nupper {:?}\nscale {:?}",
                        r.lower, r.upper, r.scale
                    );
                    println!(
                        "gamma {:.4}, weights {:?}",
                        r.arbitration.gamma, r.arbitration.weights
                    );
                    for c in &r.components {
                        println!(
                            "{:<22} prior {:.4} mean {:?}",
                            c.combination, c.prior, c.mean
                        );
                    }
                }
            }
            ModelCommand::Divergence { format } => {
                let m = models::divergence_matrix()?;
                if format == Format::Json {
                    println!("{}", serde_json::to_string_pretty(&m)?);
                } else {
                    print!("{}", m.render());
                }
            }
        },
        Command::Node { node } => run_node(node)?,
        Command::Rig { command } => run_rig(command)?,
        Command::Plan {
            hand,
            model,
            human_model,
        } => {
            let p = models::load_planner(hand, model.as_deref(), human_model.as_deref())?;
            let stdin = std::io::stdin();
            let stdout = std::io::stdout();
            let r = models::plan_lines(&p, stdin.lock(), std::io::BufWriter::new(stdout.lock()))?;
            if r.errors > 0 {
                eprintln!(
                    "telestudy plan: {} problems planned, {} lines refused",
                    r.planned, r.errors
                );
            }
        }
    }
    Ok(())
}

fn run_node(node: NodeCommand) -> anyhow::Result<()> {
    use rig::bus::Node;
    let (common, mut node): (NodeArgs, Box<dyn Node>) = match node {
        NodeCommand::Planner {
            common,
            model,
            human_model,
            stale_ms,
            heartbeat_ms,
            heartbeats,
        } => {
            let p = models::load_planner(Hand::Mico3, model.as_deref(), human_model.as_deref())?;
            let cfg = rig::planner_node::NodeConfig {
                stale_after: Duration::from_millis(stale_ms),
                ..Default::default()
            };
            let node = rig::planner_node::PlannerNode::new(p, cfg)
                .map_err(anyhow::Error::msg)?
                .with_heartbeats(Duration::from_millis(heartbeat_ms), heartbeats);
            (common, Box::new(node))
        }
        NodeCommand::Mico {
            common,
            sim: _,
            status_hz,
            watchdog_ms,
        } => {
            let now = common.clock()?.now_utime();
            let cfg = rig::mico::MicoConfig {
                status_period: (1e6 / status_hz).round() as i64,
                watchdog: watchdog_ms as i64 * 1000,
                ..Default::default()
            };
            let arm = rig::mico::SimArm::new(rig::sim::HOME);
            (common, Box::new(rig::mico::MicoNode::new(arm, cfg, now)))
        }
        NodeCommand::World { common } => {
            let now = common.clock()?.now_utime();
            let w = rig::world::World::new(rig::world::WorldConfig::default(), now);
            (common, Box::new(w))
        }
        NodeCommand::Tracker {
            common,
            source: Source::Landmarks,
            ..
        } => {
            let now = common.clock()?.now_utime();
            let (tx, rx) = std::sync::mpsc::channel();
            // Stdin is read on its own thread; the node takes the lines as they come and ends
            // with the input.
            std::thread::spawn(move || {
                use std::io::BufRead;
                for line in std::io::stdin().lock().lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
            (
                common,
                Box::new(rig::landmarks::LandmarksTracker::new(rx, now)),
            )
        }
        NodeCommand::Tracker {
            common,
            source: Source::Sim,
            participant_seed,
            rate_hz,
        } => {
            let now = common.clock()?.now_utime();
            let cfg = rig::operator::OperatorConfig {
                rate_hz,
                ..Default::default()
            };
            let profile = rig::operator::Profile::for_participant(participant_seed);
            (
                common,
                Box::new(rig::operator::Operator::new(profile, cfg, now)),
            )
        }
    };
    let clock = common.clock()?;
    rig::supervisor::run_node(
        node.as_mut(),
        common.lcm_url.as_ref(),
        clock.as_ref(),
        common.exit_with_parent,
    )?;
    Ok(())
}

fn run_rig(command: RigCommand) -> anyhow::Result<()> {
    match command {
        RigCommand::Up {
            common,
            sim: _,
            loop_trials,
            participant_seed,
            tracker_hz,
            duration_s,
        } => {
            let epoch = common.time_epoch.unwrap_or_else(now_utime);
            let shared = common.to_args(epoch);
            let child = |name: &str, args: &[&str]| rig::supervisor::ChildSpec {
                name: name.to_string(),
                args: args
                    .iter()
                    .map(|s| s.to_string())
                    .chain(shared.iter().cloned())
                    .collect(),
            };
            let seed = participant_seed.to_string();
            let hz = tracker_hz.to_string();
            let mut children = vec![
                child("mico", &["node", "mico", "--sim"]),
                child("world", &["node", "world"]),
                child("planner", &["node", "planner"]),
                child(
                    "tracker",
                    &[
                        "node",
                        "tracker",
                        "--source",
                        "sim",
                        "--participant-seed",
                        &seed,
                        "--rate-hz",
                        &hz,
                    ],
                ),
            ];
            if loop_trials {
                children.push(child("trials", &["rig", "trial", "--loop"]));
            }
            let cfg = rig::supervisor::SupervisorConfig {
                exe: std::env::current_exe()?,
                children,
                duration: duration_s.map(Duration::from_secs_f64),
                report_every: Duration::from_secs(2),
                silent_after: Duration::from_secs(3),
                start_timeout: Duration::from_secs(15),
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
            anyhow::ensure!(
                (0.0..=planner::model::MAX_GAIN).contains(&gain),
                "--gain must be in [0, {}]",
                planner::model::MAX_GAIN
            );
            let clock = common.clock()?;
            let specs = if repeat {
                rig::trials::TrialSpec::rotation()
            } else {
                vec![rig::trials::TrialSpec {
                    task: task_code(task),
                    controller: controller_code(controller),
                    gain,
                }]
            };
            // Give the nodes a moment (of rig time) to subscribe before the first start.
            let mut runner =
                rig::trials::TrialRunner::new(specs, repeat, clock.now_utime() + 500_000);
            runner.timeout = (timeout_s * 1e6) as i64;
            rig::supervisor::run_node(
                &mut runner,
                common.lcm_url.as_ref(),
                clock.as_ref(),
                common.exit_with_parent,
            )?;
            for o in runner.outcomes() {
                println!("{}", serde_json::to_string(&o)?);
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
            let specs = rig::trials::TrialSpec::rotation()
                .into_iter()
                .cycle()
                .take(trials as usize)
                .collect();
            let cfg = rig::sim::SimConfig {
                participant_seed,
                trials: specs,
                tracker_hz,
                trial_timeout: (timeout_s * 1e6) as i64,
            };
            let (mut rig, outcomes) = rig::sim::lockstep_with_outcomes(p, &cfg)?;
            let t0 = std::time::Instant::now();
            rig.run_until(rig::sim::EPOCH + (seconds * 1e6) as i64)?;
            let wall = t0.elapsed().as_secs_f64();
            let outcomes = outcomes.lock().unwrap_or_else(|e| e.into_inner()).clone();
            for o in &outcomes {
                println!("{}", serde_json::to_string(o)?);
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The whole chain: what failed, and why, down to the root cause.
            eprintln!("telestudy: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
