//! `telestudy node …`: one node of the rig as this process, built from its
//! [`rig::topology::NodeSpec`].

use std::time::Duration;

use orchestrator::models;
use planner::Hand;
use rig::clock::{Clock, ScaledClock, WallClock};
use rig::topology::{Deps, NodeSpec, TrackerSource};

use crate::cli::{NodeArgs, NodeCommand, Source};

impl NodeArgs {
    /// The clock the node runs on: the wall clock, or the rig's scaled clock.
    pub fn clock(&self) -> anyhow::Result<Box<dyn Clock>> {
        if self.time_scale == 1.0 && self.time_epoch.is_none() {
            return Ok(Box::new(WallClock));
        }
        let epoch = self.time_epoch.unwrap_or_else(|| WallClock.now_utime());
        let c = ScaledClock::new(epoch, self.time_scale)
            .ok_or_else(|| anyhow::anyhow!("invalid time scale {}", self.time_scale))?;
        Ok(Box::new(c))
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
        v
    }
}

/// The node's spec and the options every node takes.
pub fn spec(node: NodeCommand) -> (NodeArgs, NodeSpec) {
    match node {
        NodeCommand::Planner {
            common,
            model,
            human_model,
            stale_ms,
            heartbeat_ms,
            heartbeats,
        } => (
            common,
            NodeSpec::Planner {
                model,
                human_model,
                stale_after: Duration::from_millis(stale_ms),
                heartbeat: Duration::from_millis(heartbeat_ms),
                heartbeats,
            },
        ),
        NodeCommand::Mico {
            common,
            sim: _,
            status_hz,
            watchdog_ms,
        } => (
            common,
            NodeSpec::Mico {
                status_hz,
                watchdog: Duration::from_millis(watchdog_ms),
            },
        ),
        NodeCommand::World { common } => (common, NodeSpec::World),
        NodeCommand::Tracker {
            common,
            source,
            participant_seed,
            rate_hz,
        } => {
            let source = match source {
                Source::Sim => TrackerSource::Sim { participant_seed },
                Source::Landmarks => TrackerSource::Landmarks,
            };
            (common, NodeSpec::Tracker { source, rate_hz })
        }
    }
}

pub fn run(node: NodeCommand) -> anyhow::Result<()> {
    let (common, spec) = spec(node);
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
    let mut node = spec.build(clock.now_utime(), deps)?;
    rig::supervisor::run_node(
        node.as_mut(),
        common.lcm_url.as_ref(),
        clock.as_ref(),
        common.exit_with_parent,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;
    use crate::cli::{Cli, Command};

    /// Every node of the rig's topology, as `rig up` starts it, parses back into its own spec:
    /// the command lines the topology writes and the CLI that reads them agree.
    #[test]
    fn every_topology_command_line_parses_back_into_its_spec() {
        let mut t = rig::topology::Topology::sim(42, 45.0);
        // And the settings the simulated rig leaves at their defaults.
        t.nodes.extend([
            NodeSpec::Planner {
                model: Some("robot model.json".into()),
                human_model: Some("human.json".into()),
                stale_after: Duration::from_millis(150),
                heartbeat: Duration::from_millis(250),
                heartbeats: Some(3),
            },
            NodeSpec::Tracker {
                source: TrackerSource::Landmarks,
                rate_hz: 60.0,
            },
            NodeSpec::Mico {
                status_hz: 12.5,
                watchdog: Duration::from_millis(300),
            },
        ]);
        for (child, want) in t.children(&[]).iter().zip(&t.nodes) {
            let argv = std::iter::once("telestudy".to_string()).chain(child.args.clone());
            let Command::Node { node } = Cli::try_parse_from(argv).unwrap().command else {
                panic!("{:?} is not a node command", child.args);
            };
            assert_eq!(&spec(node).1, want, "{}", child.name);
        }
    }
}
