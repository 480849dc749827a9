//! A trial in the engine's hands: under way ([`Running`]: its attempts, measurements and bus)
//! or ended ([`Finished`]: its outcome and the operator's experience), what ends it
//! ([`Running::verdict`]) and what is committed of it ([`Finished::record`]).

use rig::monitor::BusMonitor;
use store::{Attempt, AttemptResult, ChannelStat, Decider, Grasp, NodeHealth, Outcome, RunCommit};

use super::api::{Experience, PlanItem, Rules};
use super::measures::Measures;

/// A trial under way.
#[derive(Debug, Clone)]
pub(super) struct Running {
    pub(super) item: PlanItem,
    pub(super) run_id: i64,
    pub(super) started: i64,
    pub(super) attempts: Vec<Attempt>,
    pub(super) world_attempts: i32,
    pub(super) seen_fresh_world: bool,
    pub(super) measures: Measures,
    /// The bus during the trial (per-channel counts, node health at its end).
    pub(super) bus: BusMonitor,
}

/// A trial that ended, waiting for its questionnaire (or for its commit to be retried).
#[derive(Debug, Clone)]
pub(super) struct Finished {
    pub(super) running: Running,
    pub(super) outcome: Outcome,
    pub(super) decided_by: Decider,
    pub(super) ended: i64,
    pub(super) experience: Experience,
}

impl Running {
    /// What each channel carried during the run up to `at` (`channel_stats`).
    pub(super) fn channel_stats(&self, at: i64) -> Vec<ChannelStat> {
        self.bus
            .clone()
            .snapshot(at)
            .channels
            .into_iter()
            .map(|c| ChannelStat {
                channel: c.channel,
                messages: c.messages,
                bytes: c.bytes,
                seq_gaps: c.seq_gaps,
                decode_errors: c.decode_errors,
            })
            .collect()
    }

    /// The outcome, if the running trial's attempts, the time or a mark end it.
    pub(super) fn verdict(&self, rules: &Rules, by: Decider, now: i64) -> Option<Outcome> {
        let r = self;
        let failed = r
            .attempts
            .iter()
            .filter(|a| a.result != AttemptResult::Success)
            .count() as u32;
        let last = r.attempts.last().map(|a| a.result);
        if last == Some(AttemptResult::Success) {
            Some(Outcome::Success)
        } else if last == Some(AttemptResult::Fell)
            && (rules.end_on_fall || by == Decider::Experimenter)
        {
            Some(Outcome::Fell)
        } else if failed >= rules.max_attempts {
            Some(Outcome::AttemptLimit)
        } else if now.saturating_sub(r.started) >= rules.timeout {
            Some(Outcome::Timeout)
        } else {
            None
        }
    }
}

impl Finished {
    /// The run's commit with `answers`: outcome, attempts, paths, the grasp (the last plan and
    /// arm status), and the bus during the trial.
    pub(super) fn record(&self, answers: Vec<u8>) -> RunCommit {
        let f = self;
        let r = &f.running;
        let m = &r.measures;
        let grasp = m.last_plan.as_ref().map(|p| Grasp {
            plan_utime: p.utime,
            human_features: p.human_features.clone(),
            robot_features: p.robot_features.clone(),
            p_task: p.p_task.clone(),
            p_robot: p.p_robot.clone(),
            objective: p.objective,
            arm_position: m.last_arm.as_ref().map(|a| a.position.clone()),
            arm_orientation: m.last_arm.as_ref().map(|a| a.orientation.clone()),
            finger_turns: m.last_arm.as_ref().map(|a| a.finger_turns.clone()),
        });
        RunCommit {
            run_id: r.run_id,
            end_utime: f.ended,
            outcome: f.outcome,
            decided_by: f.decided_by,
            attempts: r.attempts.clone(),
            completion_s: (f.outcome == Outcome::Success)
                .then(|| (m.completed.unwrap_or(f.ended) - r.started) as f64 * 1e-6),
            hand_path_m: m.hand_path,
            robot_path_m: m.robot_path,
            grasp,
            answers,
            health: r
                .bus
                .nodes()
                .iter()
                .map(|(node, b)| NodeHealth {
                    node: node.clone(),
                    state: b.heartbeat.state,
                    messages_in: b.heartbeat.messages_in,
                    messages_out: b.heartbeat.messages_out,
                    decode_errors: b.heartbeat.decode_errors,
                    seq_gaps: b.heartbeat.seq_gaps,
                    detail: b.heartbeat.detail.clone(),
                    beat_utime: b.recv_utime,
                })
                .collect(),
            channels: r.channel_stats(f.ended),
        }
    }
}
