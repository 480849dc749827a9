//! The rig, described once: which nodes it has ([`Role`], whose name is the one in their
//! heartbeats), in which order they start, and with which settings ([`NodeSpec`]). Every way
//! of running the rig is built from it:
//!
//! - `telestudy node …` parses its command line into a [`NodeSpec`] and [`NodeSpec::build`]s
//!   the node;
//! - `telestudy rig up` starts one child per spec of a [`Topology`], in its order, each with
//!   the command line [`NodeSpec::args`] writes (a test parses every one of them back);
//! - the lockstep rig ([`Topology::lockstep`]) builds the same nodes in one process.

use std::path::PathBuf;
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::time::Duration;

use planner::{Planner, Search};

use crate::bus::{Lockstep, LockstepError, Node};
use crate::calibration::Rigid;
use crate::camera::CameraTracker;
use crate::clock::{Clock, ManualClock};
use crate::kinova_arm::{Feed, KinovaArm, KinovaConfig};
use crate::landmarks::LandmarksTracker;
use crate::mico::{DriverError, MicoConfig, MicoNode, SimArm, HOME};
use crate::operator::{Operator, OperatorConfig, Profile};
use crate::planner_node::{NodeConfig, PlannerNode, PlannerNodeError};
use crate::role::Role;
use crate::supervisor::ChildSpec;
use crate::world::{World, WorldConfig};

/// Where the tracker's hand comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TrackerSource {
    /// The simulated operator drawn from this seed (the same seed, the same participant);
    /// `hand_in_view`: between trials the hand stays over the table (rehearsing `rig check`).
    Sim {
        participant_seed: u64,
        hand_in_view: bool,
    },
    /// MediaPipe-Hands-style landmarks as JSON lines on stdin.
    Landmarks,
    /// The depth camera bridge's lines: the camera (`realsense`, a recording or a recorded
    /// folder) and the calibration file `tracker calibrate` wrote.
    Camera { input: String, calibration: PathBuf },
}

/// Which arm the MICO driver node drives.
#[derive(Debug, Clone, PartialEq)]
pub enum Arm {
    /// The simulated MICO.
    Sim,
    /// The real MICO through Kinova's SDK in this folder (or the stand-in SDK).
    Kinova {
        sdk: PathBuf,
        /// Kinova's base frame turned about the vertical from the table frame, degrees.
        base_yaw_deg: f64,
        feed: Feed,
    },
}

impl Arm {
    /// Kinova's base x axis along the table's −x: the MICO's home (Kinova's −y side of its
    /// base) faces the cup (the table's +y).
    pub const DEFAULT_BASE_YAW_DEG: f64 = 180.0;
}

/// The settings of one node: what `telestudy node …` takes, and what [`NodeSpec::build`]
/// builds from.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeSpec {
    Mico {
        /// `MICO_STATUS` rate, Hz.
        status_hz: f64,
        /// Halt when no valid command came for this long while moving.
        watchdog: Duration,
        arm: Arm,
    },
    World,
    Planner {
        /// Robot and human model files (default: fitted from the shipped demonstrations).
        model: Option<PathBuf>,
        human_model: Option<PathBuf>,
        /// A hand sample older than this is stale (the node then holds).
        stale_after: Duration,
        heartbeat: Duration,
        /// Stop after this many heartbeats (bounded runs).
        heartbeats: Option<u64>,
        /// How Intent Only and KNITRO search (the protocol's `[planner] search`).
        search: Search,
    },
    Tracker {
        source: TrackerSource,
        /// `HAND_POSE` rate, Hz (simulated operator).
        rate_hz: f64,
    },
}

impl NodeSpec {
    /// The simulated MICO as `rig up` and the lockstep rig run it.
    pub fn mico() -> NodeSpec {
        NodeSpec::Mico {
            status_hz: 10.0,
            watchdog: MicoConfig::default().watchdog,
            arm: Arm::Sim,
        }
    }

    pub fn planner() -> NodeSpec {
        NodeSpec::Planner {
            model: None,
            human_model: None,
            stale_after: NodeConfig::default().stale_after,
            heartbeat: Duration::from_millis(500),
            heartbeats: None,
            // The shipped protocol's; a session's rig takes its frozen protocol's.
            search: Search::Local,
        }
    }

    pub fn sim_tracker(participant_seed: u64, rate_hz: f64) -> NodeSpec {
        NodeSpec::Tracker {
            source: TrackerSource::Sim {
                participant_seed,
                hand_in_view: false,
            },
            rate_hz,
        }
    }

    pub fn role(&self) -> Role {
        match self {
            NodeSpec::Mico { .. } => Role::Mico,
            NodeSpec::World => Role::World,
            NodeSpec::Planner { .. } => Role::Planner,
            NodeSpec::Tracker { .. } => Role::Tracker,
        }
    }

    /// The `telestudy` arguments that run this node as a process (the inverse of the CLI's
    /// `node` command).
    pub fn args(&self) -> Vec<String> {
        let mut a: Vec<String> = vec!["node".into()];
        match self {
            NodeSpec::Mico {
                status_hz,
                watchdog,
                arm,
            } => {
                a.push("mico".into());
                let mut push = |k: &str, v: String| a.extend([k.to_string(), v]);
                match arm {
                    Arm::Sim => a.push("--sim".into()),
                    Arm::Kinova {
                        sdk,
                        base_yaw_deg,
                        feed,
                    } => {
                        push("--kinova-sdk", sdk.display().to_string());
                        push("--base-yaw-deg", base_yaw_deg.to_string());
                        push("--feed", feed.name().to_string());
                    }
                }
                let mut push = |k: &str, v: String| a.extend([k.to_string(), v]);
                push("--status-hz", status_hz.to_string());
                push("--watchdog-ms", watchdog.as_millis().to_string());
            }
            NodeSpec::World => a.push("world".into()),
            NodeSpec::Planner {
                model,
                human_model,
                stale_after,
                heartbeat,
                heartbeats,
                search,
            } => {
                a.push("planner".into());
                a.extend(["--search".to_string(), search.name().to_string()]);
                let mut push = |k: &str, v: String| a.extend([k.to_string(), v]);
                if let Some(m) = model {
                    push("--model", m.display().to_string());
                }
                if let Some(m) = human_model {
                    push("--human-model", m.display().to_string());
                }
                push("--stale-ms", stale_after.as_millis().to_string());
                push("--heartbeat-ms", heartbeat.as_millis().to_string());
                if let Some(n) = heartbeats {
                    push("--heartbeats", n.to_string());
                }
            }
            NodeSpec::Tracker { source, rate_hz } => {
                a.push("tracker".into());
                let mut push = |k: &str, v: String| a.extend([k.to_string(), v]);
                match source {
                    TrackerSource::Sim {
                        participant_seed,
                        hand_in_view,
                    } => {
                        push("--source", "sim".into());
                        push("--participant-seed", participant_seed.to_string());
                        push("--rate-hz", rate_hz.to_string());
                        if *hand_in_view {
                            a.push("--hand-in-view".into());
                        }
                    }
                    TrackerSource::Landmarks => {
                        push("--source", "landmarks".into());
                        push("--rate-hz", rate_hz.to_string());
                    }
                    TrackerSource::Camera { input, calibration } => {
                        push("--source", "camera".into());
                        push("--rate-hz", rate_hz.to_string());
                        push("--input", input.clone());
                        push("--calibration", calibration.display().to_string());
                    }
                }
            }
        }
        a
    }

    /// Builds the node. `deps` holds what a spec cannot: the planner (loaded from the model
    /// files by the caller), the clock that times solves, the landmark lines.
    pub fn build(&self, now: i64, deps: Deps) -> Result<Box<dyn Node>, TopologyError> {
        Ok(match self {
            NodeSpec::Mico {
                status_hz,
                watchdog,
                arm,
            } => {
                let cfg = MicoConfig {
                    // Whole microseconds, as every utime: 10 Hz is exactly 100 000 µs.
                    status_period: Duration::from_micros((1e6 / status_hz).round() as u64),
                    watchdog: *watchdog,
                    ..Default::default()
                };
                match arm {
                    Arm::Sim => Box::new(MicoNode::new(SimArm::new(HOME), cfg, now)),
                    Arm::Kinova {
                        sdk,
                        base_yaw_deg,
                        feed,
                    } => {
                        let kinova = KinovaConfig {
                            sdk: sdk.clone(),
                            frame: kinova::frames::BaseFrame {
                                origin: cfg.scene.robot_base,
                                yaw: base_yaw_deg.to_radians(),
                            },
                            feed: *feed,
                        };
                        let driver = KinovaArm::open(&kinova).map_err(TopologyError::Arm)?;
                        Box::new(MicoNode::new(driver, cfg, now))
                    }
                }
            }
            NodeSpec::World => Box::new(World::new(WorldConfig::default(), now)),
            NodeSpec::Planner {
                stale_after,
                heartbeat,
                heartbeats,
                search,
                ..
            } => {
                let planner = deps
                    .planner
                    .ok_or(TopologyError::NoPlanner)?
                    .with_search(*search);
                let cfg = NodeConfig {
                    stale_after: *stale_after,
                    ..Default::default()
                };
                let mut node =
                    PlannerNode::new(planner, cfg)?.with_heartbeats(*heartbeat, *heartbeats);
                if let Some(s) = deps.stopwatch {
                    node = node.with_stopwatch(s);
                }
                Box::new(node)
            }
            NodeSpec::Tracker {
                source:
                    TrackerSource::Sim {
                        participant_seed,
                        hand_in_view,
                    },
                rate_hz,
            } => {
                let cfg = OperatorConfig {
                    rate_hz: *rate_hz,
                    idle_in_view: *hand_in_view,
                    ..Default::default()
                };
                let profile = Profile::for_participant(*participant_seed);
                Box::new(Operator::new(profile, cfg, now))
            }
            NodeSpec::Tracker {
                source: TrackerSource::Landmarks,
                ..
            } => {
                let lines = deps.lines.ok_or(TopologyError::NoLandmarks)?;
                Box::new(LandmarksTracker::new(lines, now))
            }
            NodeSpec::Tracker {
                source: TrackerSource::Camera { .. },
                ..
            } => {
                let lines = deps.lines.ok_or(TopologyError::NoLandmarks)?;
                let cal = deps.camera_to_table.ok_or(TopologyError::NoCalibration)?;
                Box::new(CameraTracker::new(lines, cal, now))
            }
        })
    }
}

/// What building a node may need beyond its spec.
#[derive(Default)]
pub struct Deps {
    /// The planner node's planner.
    pub planner: Option<Planner>,
    /// The clock that times the planner's solves (default: the wall clock).
    pub stopwatch: Option<Arc<dyn Clock>>,
    /// The landmark or camera tracker's input lines.
    pub lines: Option<Receiver<String>>,
    /// The camera tracker's calibration (camera → table).
    pub camera_to_table: Option<Rigid>,
}

#[derive(Debug, thiserror::Error)]
pub enum TopologyError {
    #[error("the planner node needs a planner")]
    NoPlanner,
    #[error("the landmarks or camera tracker needs its input lines")]
    NoLandmarks,
    #[error("the camera tracker needs its calibration")]
    NoCalibration,
    #[error("planner node")]
    Planner(#[from] PlannerNodeError),
    #[error("the MICO")]
    Arm(#[source] DriverError),
    #[error("lockstep rig")]
    Lockstep(#[from] LockstepError),
}

/// The rig's nodes, in the order they start: each is up (its first heartbeat seen) before the
/// next starts, sinks first, so the tracker's first sample finds a planner and the planner's
/// first command finds an arm.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    pub nodes: Vec<NodeSpec>,
}

impl Topology {
    /// The simulated rig: MICO driver, world, planner, simulated operator.
    pub fn sim(participant_seed: u64, tracker_hz: f64) -> Topology {
        Topology {
            nodes: vec![
                NodeSpec::mico(),
                NodeSpec::World,
                NodeSpec::planner(),
                NodeSpec::sim_tracker(participant_seed, tracker_hz),
            ],
        }
    }

    /// The lab's rig on this PC: the MICO driver on `arm`, the planner, and the camera tracker
    /// when the camera is here (`input`, `calibration`); no simulated world: the experimenter
    /// judges the trials.
    pub fn real(arm: Arm, camera: Option<(String, PathBuf)>) -> Topology {
        let mut nodes = vec![NodeSpec::mico(), NodeSpec::planner()];
        if let Some((input, calibration)) = camera {
            nodes.push(NodeSpec::Tracker {
                source: TrackerSource::Camera { input, calibration },
                rate_hz: 30.0,
            });
        }
        Topology { nodes }.with_arm(arm)
    }

    /// The same rig with the MICO driver on `arm`.
    pub fn with_arm(mut self, arm: Arm) -> Topology {
        for n in &mut self.nodes {
            if let NodeSpec::Mico { arm: a, .. } = n {
                *a = arm.clone();
            }
        }
        self
    }

    /// The same rig with the planner searching by `search`.
    pub fn with_search(mut self, search: Search) -> Topology {
        for n in &mut self.nodes {
            if let NodeSpec::Planner { search: s, .. } = n {
                *s = search;
            }
        }
        self
    }

    /// The same rig with the simulated operator's hand in view between trials.
    pub fn with_hand_in_view(mut self) -> Topology {
        for n in &mut self.nodes {
            if let NodeSpec::Tracker {
                source: TrackerSource::Sim { hand_in_view, .. },
                ..
            } = n
            {
                *hand_in_view = true;
            }
        }
        self
    }

    /// One supervisor child per node, in start order; `shared` (bus URL, clock) is appended
    /// to every command line.
    pub fn children(&self, shared: &[String]) -> Vec<ChildSpec> {
        self.nodes
            .iter()
            .map(|n| ChildSpec {
                name: n.role().name().to_string(),
                args: n.args().into_iter().chain(shared.iter().cloned()).collect(),
            })
            .collect()
    }

    /// The whole rig in this process on `memq://`, driven by `driver` (the trial runner or
    /// the orchestrator), on `clock`. The planner's solves are timed on `clock` too (they take
    /// no virtual time), so nothing in the stream depends on the machine's speed.
    pub fn lockstep(
        &self,
        driver: (Role, Box<dyn Node>),
        planner: Planner,
        clock: Arc<ManualClock>,
    ) -> Result<Lockstep, TopologyError> {
        let now = clock.now_utime();
        let mut nodes = vec![driver];
        let mut planner = Some(planner);
        for spec in &self.nodes {
            let stopwatch: Arc<dyn Clock> = clock.clone();
            let deps = Deps {
                planner: if spec.role() == Role::Planner {
                    planner.take()
                } else {
                    None
                },
                stopwatch: Some(stopwatch),
                lines: None,
                camera_to_table: None,
            };
            nodes.push((spec.role(), spec.build(now, deps)?));
        }
        nodes.sort_by_key(|(role, _)| role.flow_rank());
        let nodes = nodes.into_iter().map(|(_, n)| n).collect();
        Ok(Lockstep::new(nodes, clock)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sim_rig_starts_sinks_first_and_names_its_children_by_role() {
        let t = Topology::sim(3, 30.0);
        let names: Vec<String> = t.children(&[]).into_iter().map(|c| c.name).collect();
        assert_eq!(names, ["mico", "world", "planner", "tracker"]);
        let c = t.children(&["--lcm-url".into(), "memq://".into()]);
        assert_eq!(
            c[3].args,
            [
                "node",
                "tracker",
                "--source",
                "sim",
                "--participant-seed",
                "3",
                "--rate-hz",
                "30",
                "--lcm-url",
                "memq://"
            ]
        );
        assert_eq!(c[0].args[..3], ["node", "mico", "--sim"]);
    }

    #[test]
    fn the_real_rig_has_no_simulated_world_and_its_camera_when_here() {
        let arm = Arm::Kinova {
            sdk: "/opt/kinova".into(),
            base_yaw_deg: 180.0,
            feed: Feed::Replace,
        };
        let t = Topology::real(arm.clone(), Some(("realsense".into(), "cam.toml".into())));
        let names: Vec<String> = t.children(&[]).into_iter().map(|c| c.name).collect();
        assert_eq!(names, ["mico", "planner", "tracker"]);
        let c = t.children(&[]);
        assert_eq!(
            c[0].args[..6],
            [
                "node",
                "mico",
                "--kinova-sdk",
                "/opt/kinova",
                "--base-yaw-deg",
                "180"
            ]
        );
        assert!(c[2]
            .args
            .windows(2)
            .any(|w| w == ["--calibration", "cam.toml"]));
        let robot_pc = Topology::real(arm, None);
        assert_eq!(robot_pc.nodes.len(), 2);
    }

    /// The name a node puts in its heartbeats is its role's, the one the supervisor waits for.
    #[test]
    fn every_built_node_is_named_by_its_role() {
        use planner::gmm::FitOptions;
        use planner::{GraspModel, Hand, Scene};
        let scene = Scene::default();
        let fit = |h| {
            GraspModel::fit(
                &crate::demonstrator::generate(h, &scene, 1, 30),
                &scene,
                &FitOptions::default(),
            )
            .unwrap()
        };
        let planner = Planner::new(fit(Hand::Mico3), &fit(Hand::Human)).unwrap();
        let (_tx, rx) = std::sync::mpsc::channel();
        let mut lines = Some(rx);
        let mut specs = Topology::sim(1, 30.0).nodes;
        specs.push(NodeSpec::Tracker {
            source: TrackerSource::Landmarks,
            rate_hz: 30.0,
        });
        for spec in specs {
            let landmarks = matches!(
                spec,
                NodeSpec::Tracker {
                    source: TrackerSource::Landmarks,
                    ..
                }
            );
            let deps = Deps {
                planner: Some(planner.clone()),
                stopwatch: None,
                lines: if landmarks { lines.take() } else { None },
                camera_to_table: None,
            };
            let node = spec.build(0, deps).unwrap();
            assert_eq!(node.name(), spec.role().name());
        }
        assert!(matches!(
            NodeSpec::planner().build(0, Deps::default()),
            Err(TopologyError::NoPlanner)
        ));
    }
}
