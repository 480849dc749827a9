//! Counterfactual re-planning: a logged trial's HAND_POSE stream run through a fresh planner
//! node again, in the logged order and at the logged receive times, with the recorded
//! controller and gain (TRIAL_CONTROL, as logged) or with others. With the recorded ones the
//! plans must be the recorded plans (record == re-plan); with others they say what the other
//! controller would have done, frame by frame and at the grasp.

use lcm::Message;
use lcmtypes::channels;
use lcmtypes::telestudy::{GraspPlanT, TrialControlT};
use planner::{Controller, Gain, Planner, Task};
use rig::planner_node::{NodeConfig, PlannerNode};
use rig::wire::Code;
use store::{MessageScope, Store};

/// One frame: the recorded plan and the re-planned one for the same hand sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub hand_seq: i64,
    pub recorded: Option<GraspPlanT>,
    pub replanned: GraspPlanT,
}

/// What a plan decides, without what only the moment of planning knows (its time, its
/// sequence number, how long the solve took).
pub fn decision(p: &GraspPlanT) -> impl PartialEq + std::fmt::Debug + '_ {
    (
        p.hand_seq,
        p.controller,
        &p.p_task,
        &p.p_human,
        &p.p_robot,
        &p.human_features,
        &p.robot_features,
        &p.weights,
        p.gamma.to_bits(),
        p.objective.to_bits(),
        p.iterations,
        p.status,
    )
}

/// Pᴿ of `task`: the robot model's mass on the combinations containing it.
pub fn p_robot_of(p: &GraspPlanT, task: Task) -> f64 {
    p.p_robot
        .iter()
        .enumerate()
        .filter(|(k, _)| k & (1 << task.index()) != 0)
        .map(|(_, v)| v)
        .sum()
}

#[derive(Debug, Clone, PartialEq)]
pub struct Replan {
    pub run: i64,
    pub task: Option<Task>,
    pub recorded_controller: Option<Controller>,
    pub frames: Vec<Frame>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplanError {
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error("trial {0} has no committed run to re-plan")]
    NoRun(i64),
    #[error("the planner node")]
    Node(#[from] rig::planner_node::PlannerNodeError),
}

/// Re-plans trial `trial` (`trial_results.trial_id`), with `with` instead of the recorded
/// controller and gain if given.
pub fn replan(
    store: &Store,
    planner: Planner,
    trial: i64,
    with: Option<(Controller, Gain)>,
) -> Result<Replan, ReplanError> {
    let run = store
        .committed_run(trial)?
        .ok_or(ReplanError::NoRun(trial))?;
    let mut node = PlannerNode::new(planner, NodeConfig::default())?;
    let mut recorded: std::collections::HashMap<i64, GraspPlanT> = Default::default();
    let mut frames = Vec::new();
    let (mut task, mut recorded_controller) = (None, None);
    let mut after = 0;
    loop {
        let page =
            store.messages_after(MessageScope::Run(run), after, 10_000, study::rows::encode)?;
        let Some(last) = page.last() else { break };
        after = last.id;
        for m in &page {
            match m.channel.as_str() {
                channels::TRIAL_CONTROL => {
                    if let Ok(tc) = TrialControlT::decode(&m.payload) {
                        task = task.or(Task::from_code(tc.task).ok());
                        recorded_controller =
                            recorded_controller.or(Controller::from_code(tc.controller).ok());
                        node.on_trial_control(&tc);
                        if let Some((c, g)) = with {
                            node.set_controller(c, g);
                        }
                    }
                }
                channels::HAND_POSE => {
                    if let Ok(h) = lcmtypes::decode_hand_pose(&m.payload) {
                        if let Some(out) = node.on_hand_pose(&h, m.recv_utime) {
                            frames.push(Frame {
                                hand_seq: h.seq,
                                recorded: None,
                                replanned: out.plan,
                            });
                        }
                    }
                }
                channels::GRASP_PLAN => {
                    if let Ok(p) = GraspPlanT::decode(&m.payload) {
                        recorded.insert(p.hand_seq, p);
                    }
                }
                _ => {}
            }
        }
    }
    for f in &mut frames {
        f.recorded = recorded.remove(&f.hand_seq);
    }
    Ok(Replan {
        run,
        task,
        recorded_controller,
        frames,
    })
}

impl Replan {
    /// Frames whose re-planned decision is the recorded one.
    pub fn identical(&self) -> usize {
        self.frames
            .iter()
            .filter(|f| {
                f.recorded
                    .as_ref()
                    .is_some_and(|r| decision(r) == decision(&f.replanned))
            })
            .count()
    }

    /// The summary, and with `frames` one line per frame.
    pub fn render(&self, frames: bool) -> String {
        let mut out = String::new();
        let dist = |f: &Frame| {
            f.recorded.as_ref().map(|r| {
                r.robot_features
                    .iter()
                    .zip(&f.replanned.robot_features)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt()
            })
        };
        if frames {
            out.push_str("hand_seq  |dR|      dP_R(task)  d_objective\n");
            for f in &self.frames {
                let (dp, dobj) = match (&f.recorded, self.task) {
                    (Some(r), Some(t)) => (
                        format!("{:+.4}", p_robot_of(&f.replanned, t) - p_robot_of(r, t)),
                        format!("{:+.4}", f.replanned.objective - r.objective),
                    ),
                    _ => ("-".into(), "-".into()),
                };
                out.push_str(&format!(
                    "{:<9} {:<9} {:<11} {}\n",
                    f.hand_seq,
                    dist(f).map_or("-".into(), |d| format!("{d:.4}")),
                    dp,
                    dobj
                ));
            }
        }
        let with_record = self.frames.iter().filter(|f| f.recorded.is_some()).count();
        out.push_str(&format!(
            "run {}: {} frames re-planned, {} with a recorded plan, {} identical to it\n",
            self.run,
            self.frames.len(),
            with_record,
            self.identical()
        ));
        if let (Some(last), Some(t)) = (self.frames.last(), self.task) {
            if let Some(r) = &last.recorded {
                out.push_str(&format!(
                    "at the grasp (last frame): |dR| {:.4}, P_R({}) {:.3} recorded, {:.3} re-planned, objective {:.4} recorded, {:.4} re-planned\n",
                    dist(last).unwrap_or(0.0),
                    t.name(),
                    p_robot_of(r, t),
                    p_robot_of(&last.replanned, t),
                    r.objective,
                    last.replanned.objective
                ));
            }
        }
        out
    }
}
