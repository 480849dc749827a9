//! `telestudy node …`: one node of the rig as this process, built from its
//! [`rig::topology::NodeSpec`].

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use clap::{Subcommand, ValueEnum};
use orchestrator::planning::models;
use planner::Hand;
use rig::clock::{Clock, ScaledClock, WallClock};
use rig::kinova_arm::Feed;
use rig::topology::{Arm, Deps, NodeSpec, TrackerSource};

use crate::cli::{positive_rate, positive_scale};

/// What every node process takes: where the bus is, and how time runs.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// LCM URL; default: $LCM_DEFAULT_URL, else liblcm's default (udpm, ttl=0).
    #[arg(long, value_parser = lcm::Url::parse)]
    pub lcm_url: Option<lcm::Url>,
    /// Run time this many times faster than the wall clock (simulations only).
    #[arg(long, default_value_t = 1.0, value_parser = positive_scale)]
    pub time_scale: f64,
    /// The instant (µs since the epoch) the scaled clocks of a rig agree on; default: now.
    #[arg(long)]
    pub time_epoch: Option<i64>,
    /// Exit when the parent process goes away (the supervisor passes it to its children).
    #[arg(long)]
    pub exit_with_parent: bool,
    /// This node's clock runs this many milliseconds ahead of the host's (negative: behind):
    /// a PC whose clock is off, to rehearse `rig check` and the session's clock record.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = clock_offset)]
    pub clock_offset_ms: f64,
}

/// Milliseconds within a day either way.
fn clock_offset(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v.abs() <= 86_400_000.0 {
        Ok(v)
    } else {
        Err("must be within ± 86400000 ms".into())
    }
}

#[derive(Debug, Subcommand)]
pub enum NodeCommand {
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
        /// How Intent Only and KNITRO search: global (the multistart) or local (from the
        /// operator's retargeted hand); a session's rig takes its protocol's `[planner] search`.
        #[arg(long, default_value = "local", value_parser = parse_search)]
        search: planner::Search,
    },
    /// The MICO driver: MICO_COMMAND + ESTOP in, MICO_STATUS out (watchdog, e-stop latch).
    Mico {
        #[command(flatten)]
        common: NodeArgs,
        /// The simulated arm.
        #[arg(
            long,
            required_unless_present = "kinova_sdk",
            conflicts_with = "kinova_sdk"
        )]
        sim: bool,
        #[command(flatten)]
        kinova: KinovaArgs,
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
        /// The simulated operator keeps a hand over the table between trials (rehearsing
        /// `rig check`, where the experimenter holds one in the camera's view).
        #[arg(long)]
        hand_in_view: bool,
        /// HAND_POSE rate, Hz.
        #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
        rate_hz: f64,
        #[command(flatten)]
        camera: CameraArgs,
    },
}

/// The real MICO's options.
#[derive(Debug, Clone, clap::Args)]
pub struct KinovaArgs {
    /// The real MICO through Kinova's USB SDK: the folder holding USBCommandLayerUbuntu.so and
    /// USBCommLayerUbuntu.so (kinova-ros' kinova_driver/lib/x86_64-linux-gnu).
    #[arg(long)]
    pub kinova_sdk: Option<PathBuf>,
    /// Kinova's base frame turned about the vertical from the table frame, degrees (180: the
    /// arm's home side faces the cup).
    #[arg(long, default_value_t = Arm::DEFAULT_BASE_YAW_DEG, allow_negative_numbers = true)]
    pub base_yaw_deg: f64,
    /// How targets reach the arm's trajectory FIFO: replace (erase, then the target pose) or
    /// velocity (a velocity toward the target every period).
    #[arg(long, default_value = "replace", value_parser = parse_feed)]
    pub feed: Feed,
}

fn parse_search(s: &str) -> Result<planner::Search, String> {
    planner::Search::parse(s).ok_or_else(|| format!("unknown search {s:?} (global, local)"))
}

fn parse_feed(s: &str) -> Result<Feed, String> {
    Feed::parse(s).ok_or_else(|| format!("unknown feed {s:?} (replace, velocity)"))
}

impl KinovaArgs {
    pub fn arm(&self) -> anyhow::Result<Arm> {
        let Some(sdk) = &self.kinova_sdk else {
            return Ok(Arm::Sim);
        };
        anyhow::ensure!(
            self.base_yaw_deg.is_finite(),
            "--base-yaw-deg must be a number of degrees"
        );
        // An absolute folder: the node re-executes itself and a supervisor's children may
        // start elsewhere.
        let sdk = sdk
            .canonicalize()
            .with_context(|| format!("the Kinova SDK folder {}", sdk.display()))?;
        Ok(Arm::Kinova {
            sdk,
            base_yaw_deg: self.base_yaw_deg,
            feed: self.feed,
        })
    }
}

/// The command layer `dlopen`s the comm layer by bare name, which only the search path the
/// process started with can satisfy: when `sdk` is not on it, run this command again with it.
/// Returns only when nothing needs doing (or with the error of the attempt).
pub fn ensure_search_path(sdk: &std::path::Path) -> anyhow::Result<()> {
    const MARK: &str = "TELESTUDY_KINOVA_SEARCH_PATH_SET";
    let current = std::env::var_os("LD_LIBRARY_PATH");
    if kinova::search_path_holds(sdk, current.as_deref()) {
        return Ok(());
    }
    anyhow::ensure!(
        std::env::var_os(MARK).is_none(),
        "LD_LIBRARY_PATH still lacks {} after re-executing with it",
        sdk.display()
    );
    let mut dirs = vec![sdk.to_owned()];
    dirs.extend(current.iter().flat_map(std::env::split_paths));
    let path = std::env::join_paths(dirs).context("LD_LIBRARY_PATH")?;
    let exe = std::env::current_exe().context("this program's path")?;
    use std::os::unix::process::CommandExt as _;
    let e = std::process::Command::new(&exe)
        .args(std::env::args_os().skip(1))
        .env("LD_LIBRARY_PATH", path)
        .env(MARK, "1")
        .exec();
    Err(anyhow::Error::new(e).context(format!(
        "re-executing {} with the SDK's folder on LD_LIBRARY_PATH",
        exe.display()
    )))
}

/// The depth camera's options (`--source camera`).
#[derive(Debug, Clone, clap::Args)]
pub struct CameraArgs {
    /// realsense (a live camera), a RealSense recording (.db3 / .bag), or a recorded folder
    /// (`tracker record`).
    #[arg(long, required_if_eq("source", "camera"))]
    pub input: Option<String>,
    /// The calibration file `tracker calibrate` wrote (camera → table).
    #[arg(long, required_if_eq("source", "camera"))]
    pub calibration: Option<PathBuf>,
    /// Landmarks per frame instead of MediaPipe's (JSON lines; tests and re-runs).
    #[arg(long)]
    pub landmarks: Option<PathBuf>,
    /// The camera venv's Python; default $TELESTUDY_CAMERA_PYTHON, else ./.venv-camera/bin/python.
    #[arg(long)]
    pub python: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Source {
    /// The simulated operator.
    Sim,
    /// MediaPipe-Hands-style landmarks as JSON lines on stdin, metres, table frame.
    Landmarks,
    /// A depth camera (RealSense) or its recording, through the camera bridge.
    Camera,
}

impl NodeArgs {
    /// The clock the node runs on: the wall clock, or the rig's scaled clock.
    pub fn clock(&self) -> anyhow::Result<Box<dyn Clock>> {
        let clock: Box<dyn Clock> = if self.time_scale == 1.0 && self.time_epoch.is_none() {
            Box::new(WallClock)
        } else {
            let epoch = self.time_epoch.unwrap_or_else(|| WallClock.now_utime());
            Box::new(
                ScaledClock::new(epoch, self.time_scale)
                    .ok_or_else(|| anyhow::anyhow!("invalid time scale {}", self.time_scale))?,
            )
        };
        if self.clock_offset_ms == 0.0 {
            return Ok(clock);
        }
        Ok(Box::new(rig::clock::OffsetClock {
            inner: clock,
            ahead_us: (self.clock_offset_ms * 1000.0).round() as i64,
        }))
    }

    /// These options as arguments for a child process (with the rig's common epoch).
    pub fn to_args(&self, epoch: i64) -> Vec<String> {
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
        if self.clock_offset_ms != 0.0 {
            // The whole PC's clock is off: every node on it.
            v.extend([
                "--clock-offset-ms".to_string(),
                self.clock_offset_ms.to_string(),
            ]);
        }
        v
    }
}

/// The node's spec and the options every node takes.
pub fn spec(node: NodeCommand) -> anyhow::Result<(NodeArgs, NodeSpec)> {
    Ok(match node {
        NodeCommand::Planner {
            common,
            model,
            human_model,
            stale_ms,
            heartbeat_ms,
            heartbeats,
            search,
        } => (
            common,
            NodeSpec::Planner {
                model,
                human_model,
                stale_after: Duration::from_millis(stale_ms),
                heartbeat: Duration::from_millis(heartbeat_ms),
                heartbeats,
                search,
            },
        ),
        NodeCommand::Mico {
            common,
            sim: _,
            kinova,
            status_hz,
            watchdog_ms,
        } => (
            common,
            NodeSpec::Mico {
                status_hz,
                watchdog: Duration::from_millis(watchdog_ms),
                arm: kinova.arm()?,
            },
        ),
        NodeCommand::World { common } => (common, NodeSpec::World),
        NodeCommand::Tracker {
            common,
            source,
            participant_seed,
            hand_in_view,
            rate_hz,
            camera,
        } => {
            let source = match source {
                Source::Sim => TrackerSource::Sim {
                    participant_seed,
                    hand_in_view,
                },
                Source::Landmarks => TrackerSource::Landmarks,
                Source::Camera => {
                    let (input, calibration) = camera
                        .input
                        .clone()
                        .zip(camera.calibration.clone())
                        .ok_or_else(|| {
                            anyhow::anyhow!("--source camera needs --input and --calibration")
                        })?;
                    TrackerSource::Camera { input, calibration }
                }
            };
            (common, NodeSpec::Tracker { source, rate_hz })
        }
    })
}

pub fn run(node: NodeCommand) -> anyhow::Result<()> {
    let camera = match &node {
        NodeCommand::Tracker {
            source: Source::Camera,
            camera,
            ..
        } => Some(camera.clone()),
        _ => None,
    };
    let (common, spec) = spec(node)?;
    if let NodeSpec::Mico {
        arm: Arm::Kinova { sdk, .. },
        ..
    } = &spec
    {
        ensure_search_path(sdk)?;
    }
    let clock = common.clock()?;
    let mut deps = Deps::default();
    if let NodeSpec::Planner {
        model, human_model, ..
    } = &spec
    {
        deps.planner = Some(models::load_planner(
            Hand::Mico3,
            model.as_deref(),
            human_model.as_deref(),
        )?);
    }
    if let NodeSpec::Tracker {
        source: TrackerSource::Landmarks,
        ..
    } = &spec
    {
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
        deps.lines = Some(rx);
    }
    let mut bridge = None;
    if let (
        Some(c),
        NodeSpec::Tracker {
            source: TrackerSource::Camera { input, calibration },
            ..
        },
    ) = (camera, &spec)
    {
        let (input, cal) = (input.clone(), calibration);
        let text = std::fs::read_to_string(cal)
            .with_context(|| format!("reading the calibration {}", cal.display()))?;
        let rigid = rig::calibration::Calibration::parse(&text)
            .and_then(|c| c.rigid())
            .with_context(|| format!("the calibration {}", cal.display()))?;
        let python = orchestrator::camera::python(c.python.as_deref())?;
        let mut args = vec!["track".to_string(), "--input".into(), input];
        if let Some(l) = c.landmarks {
            args.extend(["--landmarks".into(), l.display().to_string()]);
        }
        let (b, rx) = orchestrator::camera::Bridge::spawn(&python, &args)?;
        bridge = Some(b);
        deps.lines = Some(rx);
        deps.camera_to_table = Some(rigid);
    }
    // Before the node is built: a signal while it starts (the arm homing) stops it cleanly
    // once it is up, rather than killing it with the SDK open.
    let signals = rig::supervisor::stop_on_signals()?;
    let mut node = spec.build(clock.now_utime(), deps)?;
    rig::supervisor::run_node(
        node.as_mut(),
        common.lcm_url.as_ref(),
        clock.as_ref(),
        common.exit_with_parent,
        signals,
    )?;
    if let Some(b) = bridge {
        b.wait()?;
    }
    Ok(())
}
