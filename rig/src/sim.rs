//! The simulated rig in one process: a trial driver and the nodes of
//! [`Topology::sim`](crate::topology::Topology::sim) (simulated operator and tracker, planner
//! node, simulated MICO and world) on `memq://` with a virtual clock ([`Lockstep`]). The
//! nodes are the ones the processes run; only the transport and the clock differ.

use std::sync::Arc;
use std::time::Duration;

use planner::Planner;

use crate::bus::Lockstep;
use crate::clock::{Clock, ManualClock};
use crate::role::Role;
use crate::topology::{Topology, TopologyError};
use crate::trials::{Outcomes, TrialRunner, TrialSpec};

/// Virtual time a lockstep run starts at: 2026-01-01T00:00:00Z (any fixed time would do; a
/// fixed one makes the message stream reproducible).
pub const EPOCH: i64 = 1_767_225_600_000_000;

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub participant_seed: u64,
    pub trials: Vec<TrialSpec>,
    pub tracker_hz: f64,
    /// A trial without a verdict ends as a timeout after this long.
    pub trial_timeout: Duration,
}

/// Builds the lockstep rig, driven by a trial runner.
pub fn lockstep(planner: Planner, config: &SimConfig) -> Result<Lockstep, TopologyError> {
    lockstep_with_outcomes(planner, config).map(|(l, _)| l)
}

/// [`lockstep`], with the trial runner's outcomes as they come.
pub fn lockstep_with_outcomes(
    planner: Planner,
    config: &SimConfig,
) -> Result<(Lockstep, Outcomes), TopologyError> {
    let clock = Arc::new(ManualClock::new(EPOCH));
    let now = clock.now_utime();
    let mut runner = TrialRunner::new(config.trials.clone(), false, now + 500_000, None);
    runner.timeout = config.trial_timeout;
    let outcomes = runner.outcomes_handle();
    let rig = Topology::sim(config.participant_seed, config.tracker_hz).lockstep(
        (Role::Trials, Box::new(runner)),
        planner,
        clock,
    )?;
    Ok((rig, outcomes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcm::Message;
    use lcmtypes::channels;
    use lcmtypes::telestudy::{ArmStatusT, GraspPlanT, HandPoseT};
    use planner::gmm::FitOptions;
    use planner::{GraspModel, Hand, Scene};

    fn planner() -> Planner {
        let scene = Scene::default();
        let fit = |h| {
            GraspModel::fit(
                &crate::demonstrator::generate(h, &scene, 1, 60),
                &scene,
                &FitOptions::default(),
            )
            .unwrap()
        };
        Planner::new(fit(Hand::Mico3), &fit(Hand::Human)).unwrap()
    }

    fn run(seed: u64, p: &Planner) -> Lockstep {
        let trials = TrialSpec::rotation().into_iter().step_by(4).collect();
        let config = SimConfig {
            participant_seed: seed,
            trials,
            tracker_hz: 30.0,
            trial_timeout: Duration::from_secs(35),
        };
        let mut rig = lockstep(p.clone(), &config).unwrap();
        rig.run_until(EPOCH + 110_000_000).unwrap();
        rig
    }

    #[test]
    fn lockstep_runs_are_byte_identical_for_the_same_seed() {
        let p = planner();
        let a = run(11, &p);
        let b = run(11, &p);
        assert!(a.log().len() > 1000, "{} messages", a.log().len());
        assert_eq!(a.log(), b.log(), "same seed, same stream");
        let c = run(12, &p);
        assert_ne!(a.log(), c.log(), "another participant, another stream");

        let count = |ch: &str| a.log().iter().filter(|m| m.channel == ch).count();
        let hands = count(channels::HAND_POSE);
        // One plan per hand sample at 30 Hz of virtual time, and one command per plan that is
        // not a hold (between trials the hand is out of view: the planner holds).
        assert_eq!(count(channels::GRASP_PLAN), hands);
        assert!((hands as i64 - 30 * 110).abs() <= 1, "{hands}");
        let plans: Vec<GraspPlanT> = a
            .log()
            .iter()
            .filter(|m| m.channel == channels::GRASP_PLAN)
            .filter_map(|m| GraspPlanT::decode(&m.data).ok())
            .collect();
        let moving = plans
            .iter()
            .filter(|g| g.status != GraspPlanT::STATUS_HOLD)
            .count();
        assert_eq!(count(channels::MICO_COMMAND), moving);
        assert!(moving > 0 && moving < hands, "{moving} of {hands}");
        let status = a
            .log()
            .iter()
            .filter(|m| m.channel == channels::MICO_STATUS)
            .filter_map(|m| ArmStatusT::decode(&m.data).ok())
            .count();
        assert!(status >= 1000, "{status}");
        for m in a.log() {
            if m.channel == channels::HAND_POSE {
                HandPoseT::decode(&m.data).unwrap();
            } else if m.channel == channels::GRASP_PLAN {
                let g = GraspPlanT::decode(&m.data).unwrap();
                assert_eq!(g.solve_us, 0, "virtual time: solves take none");
            }
        }
        // The trials ran: started, ended, and the world judged grasps.
        let ends: Vec<_> = a
            .log()
            .iter()
            .filter(|m| m.channel == channels::TRIAL_CONTROL)
            .filter_map(|m| lcmtypes::telestudy::TrialControlT::decode(&m.data).ok())
            .filter(|t| t.phase == lcmtypes::telestudy::TrialControlT::PHASE_END)
            .collect();
        assert_eq!(ends.len(), 3);
        let attempted = a
            .log()
            .iter()
            .filter(|m| m.channel == channels::WORLD_STATE)
            .filter_map(|m| lcmtypes::telestudy::WorldStateT::decode(&m.data).ok())
            .any(|w| w.attempts > 0);
        assert!(attempted);
    }
}
