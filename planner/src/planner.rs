//! The planner: a robot model, the human model, what is derived from them, and the three
//! controllers of the study (Mimic, eq. 6; Intent Only, eq. 4; KNITRO, eq. 7; all under eq. 5).

use serde::{Deserialize, Serialize};

use crate::arbitration::{Arbitration, Gain};
use crate::divergence::{divergence, projection_matrix};
use crate::gmm::Gmm;
use crate::grasp_model::GraspModel;
use crate::intent::{descriptor, Probability};
use crate::model_error::ModelError;
use crate::schema::{Hand, HandSample, Schema};
use crate::sqp::{self, Memory, Objective, SolveResult, SolveStatus, SqpOptions};
use crate::task::Combination;

/// The three controllers of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Controller {
    /// R = H within the bounds (eq. 6 under eq. 5).
    Mimic,
    /// Eq. 4 under eq. 5.
    Intent,
    /// Eq. 7 under eq. 5.
    Knitro,
}

impl Controller {
    pub const ALL: [Controller; 3] = [Controller::Mimic, Controller::Intent, Controller::Knitro];

    pub const fn name(self) -> &'static str {
        match self {
            Controller::Mimic => "mimic",
            Controller::Intent => "intent",
            Controller::Knitro => "knitro",
        }
    }

    pub fn parse(s: &str) -> Option<Controller> {
        Controller::ALL.into_iter().find(|c| c.name() == s)
    }
}

impl std::fmt::Display for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How a plan came about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    Ok,
    MaxIterations,
    /// The solver failed on every start: R is the Mimic solution.
    FallbackMimic,
}

/// One planning problem.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    pub controller: Controller,
    pub sample: HandSample,
    /// P(w_m) per task; `None`: inferred from the hand with the human grasp model.
    pub intent: Option<[Probability; 3]>,
    /// Per-operator gain on the mimic term (1 = as fitted).
    pub gain: Gain,
}

/// The planner's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub robot: Vec<f64>,
    pub human_features: Vec<f64>,
    pub intent: [f64; 3],
    pub p_human: Vec<f64>,
    pub p_robot: Vec<f64>,
    /// Arbitration weights 1/(1+λ_i) per feature.
    pub weights: Vec<f64>,
    pub gamma: f64,
    /// The effective coefficients c_i of the mimic term used (0 for Mimic and Intent).
    pub coefficients: Vec<f64>,
    pub objective: f64,
    pub iterations: u32,
    pub status: PlanStatus,
}

/// How Intent Only and KNITRO search for their plan.
/// No `Default`: a study's is its protocol's (the shipped one says `local`, the paper's
/// described behaviour; see ARCHITECTURE.md), a protocol frozen before the setting ran
/// `global`, and a problem planned on its own (`telestudy plan`, [`Planner::new`]) gets the
/// multistart's lowest objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Search {
    /// The global multistart: the operator's retargeted hand, the two combination means of
    /// lowest objective (under eq. 7 the lowest, and the two leads toward other components'
    /// edges, [`sqp::leads`]), and samples of the region where a lower minimum can lie; the
    /// lowest objective wins (spread over frames, with hysteresis, in a stream).
    Global,
    /// A local solve started at the operator's retargeted hand (in a stream: then at the last
    /// frame's plan, which the plan keeps within the hysteresis), as a local NLP solver runs
    /// unless told otherwise.
    Local,
}

impl Search {
    pub fn name(self) -> &'static str {
        match self {
            Search::Global => "global",
            Search::Local => "local",
        }
    }

    pub fn parse(s: &str) -> Option<Search> {
        match s {
            "global" => Some(Search::Global),
            "local" => Some(Search::Local),
            _ => None,
        }
    }
}

/// A robot model, the human model, and what is derived from them.
#[derive(Debug, Clone)]
pub struct Planner {
    robot: GraspModel,
    robot_gmm: Gmm,
    human_gmm: Gmm,
    arbitration: Arbitration,
    options: SqpOptions,
    search: Search,
}

impl Planner {
    pub fn new(robot: GraspModel, human: &GraspModel) -> Result<Planner, ModelError> {
        if human.hand != Hand::Human {
            return Err(ModelError::WrongHand {
                expected: Hand::Human.name(),
                found: human.hand.name(),
            });
        }
        let robot_gmm = robot.gmm()?;
        let human_gmm = human.gmm()?;
        if robot.scene != human.scene {
            return Err(ModelError::Scenes);
        }
        let a = projection_matrix(Hand::Human, robot.hand)
            .ok_or(ModelError::Projection(robot.hand.name()))?;
        let human_in_robot = human_gmm.linear_map(&a)?;
        // Eq. 8–9 as written: robot model as the "true population" (see Arbitration).
        let arbitration = Arbitration::from_divergence(&divergence(&robot_gmm, &human_in_robot)?);
        Ok(Planner {
            robot,
            robot_gmm,
            human_gmm,
            arbitration,
            options: SqpOptions::default(),
            search: Search::Global,
        })
    }

    /// The same planner searching by `search`.
    pub fn with_search(mut self, search: Search) -> Planner {
        self.search = search;
        self
    }

    /// The solver's options for this search: the local one runs no samples of the region,
    /// only its starts, and takes conservative steps.
    fn options(&self) -> SqpOptions {
        match self.search {
            Search::Global => self.options,
            // The local search descends from the hand and must stay in its basin: the model
            // keeps |λ| and the steps are neither bent nor extended. With the multistart's
            // long steps the default demo's Intent Only plans hopped 25.6 times a trial (the
            // hand still), with the bend alone 3.0, with neither 2.0.
            Search::Local => SqpOptions {
                sample_runs: 0,
                // Its two runs (the hand's and the last plan's) have no staircase of minima to
                // descend: it keeps the radius it was measured with (the demo's views).
                abandon_radius: 0.1,
                abandon_posterior: 0.0,
                // It follows the hand's basin: it does not look beyond a ridge.
                edge_points: 0,
                negative_curvature: 1.0,
                geodesic: false,
                extrapolation: 0,
                ..self.options
            },
        }
    }

    pub fn search(&self) -> Search {
        self.search
    }

    pub fn model(&self) -> &GraspModel {
        &self.robot
    }

    pub fn schema(&self) -> &Schema {
        &self.robot.schema
    }

    pub fn gmm(&self) -> &Gmm {
        &self.robot_gmm
    }

    pub fn arbitration(&self) -> &Arbitration {
        &self.arbitration
    }

    /// P(w_m | H) = Σ over combinations containing task m of P(k | H), from the human model.
    /// Independent per task: they need not sum to one.
    pub fn infer_intent(&self, sample: &HandSample) -> [Probability; 3] {
        let x = sample.features(Hand::Human, &self.robot.scene);
        let post = self.human_gmm.posterior(&x);
        let mut p = [0.0; 3];
        for (k, pk) in Combination::all().zip(&post) {
            for t in k.tasks() {
                p[t.index()] += pk;
            }
        }
        p.map(|v| Probability::new(v.clamp(0.0, 1.0)).unwrap_or(Probability::ZERO))
    }

    /// Starts of the multi-start search: the clipped human input, the previous frame's solution
    /// (if any) and, for the global search, the two clipped combination means with the lowest
    /// objective (ties: the lower index); under eq. 7 the lowest mean and the two
    /// [`sqp::leads`], toward minima on other components' edges near the hand. Ranked by the
    /// objective, not by P^H: under eq. 7 the means near the hand are the promising ones, and
    /// an ambiguous P^H ranks none (the first two by index were chosen; `bench/` lost 2
    /// basins that way).
    fn starts(&self, obj: &Objective<'_>, warm: Option<&[f64]>) -> Vec<Vec<f64>> {
        let s = &self.robot.schema;
        let mut starts = vec![s.clip(obj.human)];
        if let Some(w) = warm.filter(|w| w.len() == s.dim()) {
            starts.push(s.clip(w));
        }
        if self.search == Search::Local {
            return starts;
        }
        let mut means: Vec<(f64, Vec<f64>)> = self
            .robot_gmm
            .components()
            .iter()
            .map(|c| {
                let m = s.clip(&c.mean);
                (obj.value(&m), m)
            })
            .collect();
        let leads = sqp::leads(
            obj,
            &starts[0],
            &means.iter().map(|m| &m.1[..]).collect::<Vec<_>>(),
            self.options.lead_points,
        );
        // Stable: ties keep the lower index.
        means.sort_by(|a, b| a.0.total_cmp(&b.0));
        // With the leads, the second mean found no basin they did not (`bench/`, seeds 1–5)
        // and cost a sixth of a KNITRO problem's time.
        let taken = if leads.is_empty() { 2 } else { 1 };
        starts.extend(means.into_iter().take(taken).map(|(_, m)| m));
        starts.extend(leads);
        starts
    }

    /// Plans one hand sample on its own, with the whole multistart (every start in turn, then
    /// the samples). `warm` is the previous frame's solution, if any.
    pub fn plan(&self, req: &PlanRequest, warm: Option<&[f64]>) -> Plan {
        self.plan_with(req, |obj| {
            sqp::solve(obj, &self.starts(obj, warm), &self.options())
        })
    }

    /// Plans one frame of a stream: the multistart is spread over frames and `memory` carries
    /// the local minima from one frame to the next. For the node, where a frame's cost is what
    /// counts; a new `Memory` starts a new stream.
    pub fn plan_tracked(&self, req: &PlanRequest, memory: &mut Memory) -> Plan {
        self.plan_with(req, |obj| match self.search {
            Search::Global => {
                sqp::solve_tracked(obj, &self.starts(obj, None), memory, &self.options())
            }
            Search::Local => sqp::solve_local_tracked(
                obj,
                &self.robot.schema.clip(obj.human),
                memory,
                &self.options(),
            ),
        })
    }

    fn plan_with(
        &self,
        req: &PlanRequest,
        solve: impl FnOnce(&Objective<'_>) -> SolveResult,
    ) -> Plan {
        let schema = &self.robot.schema;
        let human = req.sample.features(self.robot.hand, &self.robot.scene);
        let intent = req.intent.unwrap_or_else(|| self.infer_intent(&req.sample));
        let p_human = descriptor(&intent);
        let mimic = schema.clip(&human);
        let coefficients = match req.controller {
            Controller::Knitro => self.arbitration.coefficients(req.gain, &schema.scale),
            Controller::Mimic | Controller::Intent => vec![0.0; schema.dim()],
        };
        let obj = Objective {
            gmm: &self.robot_gmm,
            p_human: &p_human,
            human: &human,
            c: &coefficients,
            lower: &schema.lower,
            upper: &schema.upper,
            scale: &schema.scale,
        };
        let (robot, iterations, status) = match req.controller {
            Controller::Mimic => (mimic, 0, PlanStatus::Ok),
            Controller::Intent | Controller::Knitro => {
                let r = solve(&obj);
                match r.status {
                    SolveStatus::Failed | SolveStatus::Abandoned => {
                        (mimic, r.iterations, PlanStatus::FallbackMimic)
                    }
                    _ if !schema.contains(&r.x) || r.x.iter().any(|v| !v.is_finite()) => {
                        (mimic, r.iterations, PlanStatus::FallbackMimic)
                    }
                    SolveStatus::Converged => (r.x, r.iterations, PlanStatus::Ok),
                    SolveStatus::MaxIterations => (r.x, r.iterations, PlanStatus::MaxIterations),
                }
            }
        };
        let objective = match req.controller {
            Controller::Mimic => 0.0,
            _ => obj.value(&robot),
        };
        Plan {
            p_robot: self.robot_gmm.posterior(&robot),
            robot,
            human_features: human,
            intent: intent.map(Probability::get),
            p_human,
            weights: self.arbitration.weights.clone(),
            gamma: self.arbitration.gamma,
            coefficients,
            objective,
            iterations,
            status,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrations::{synthetic_demos, Demos};
    use crate::divergence::divergence;
    use crate::gmm::{Covariance, FitOptions};
    use crate::schema::Scene;
    use proptest::prelude::*;

    fn demos(hand: Hand, seed: u64) -> Demos {
        synthetic_demos(hand, seed, 40)
    }

    fn planner() -> Planner {
        let scene = Scene::default();
        let robot =
            GraspModel::fit(&demos(Hand::Mico3, 1), &scene, &FitOptions::default()).unwrap();
        let human =
            GraspModel::fit(&demos(Hand::Human, 2), &scene, &FitOptions::default()).unwrap();
        Planner::new(robot, &human).unwrap()
    }

    fn sample() -> HandSample {
        HandSample::new([-0.05, 0.45, 0.08], [0.8253, 0.0, 0.5646, 0.0], [0.7; 5]).unwrap()
    }

    #[test]
    fn tracked_planning_finds_what_the_full_multistart_finds() {
        let p = planner();
        for (i, intent) in [[0.8, 0.3, 0.78], [0.1, 0.9, 0.2], [0.5, 0.5, 0.5]]
            .into_iter()
            .enumerate()
        {
            let req = PlanRequest {
                controller: if i == 1 {
                    Controller::Intent
                } else {
                    Controller::Knitro
                },
                sample: sample(),
                intent: Some(intent.map(|v| Probability::new(v).unwrap())),
                gain: Gain::ONE,
            };
            let full = p.plan(&req, None);
            let mut memory = Memory::default();
            let mut tracked = Vec::new();
            // Three starts beyond the human input, the samples and the next edge, one explored
            // per frame; each run gets `frame_iterations` per frame, so a full run's budget
            // takes max/frame frames.
            let o = &p.options;
            let frames = (2 + o.sample_runs + 2) * (o.max_iterations / o.frame_iterations) as usize;
            for _ in 0..frames {
                tracked.push(p.plan_tracked(&req, &mut memory));
            }
            let last = tracked.last().unwrap();
            assert!(p.schema().contains(&last.robot));
            // Within the 1e-6 the quality criterion allows (a run restarts its trust region
            // each frame, so a long valley is finished to within rounding, not bit for bit).
            assert!(
                last.objective <= full.objective + 1e-6,
                "{intent:?}: tracked {} full {}",
                last.objective,
                full.objective
            );
            // Frame by frame the objective never rises for the same input, and the memory
            // holds the solution of the last frame.
            for w in tracked.windows(2) {
                assert!(w[1].objective <= w[0].objective + 1e-12);
            }
            assert_eq!(memory.minima()[0], last.robot);
            // The same input and memory give the same plan.
            let mut again = Memory::default();
            let replay: Vec<Plan> = (0..tracked.len())
                .map(|_| p.plan_tracked(&req, &mut again))
                .collect();
            assert_eq!(replay, tracked);
        }
    }

    /// The local search starts at the retargeted hand only (and the warm start), with no
    /// samples and conservative steps.
    #[test]
    fn the_local_search_starts_at_the_hand_only() {
        let global = planner();
        let local = planner().with_search(Search::Local);
        assert_eq!(
            (global.search(), local.search()),
            (Search::Global, Search::Local)
        );
        assert_eq!(local.options().sample_runs, 0);
        let req = PlanRequest {
            controller: Controller::Intent,
            sample: sample(),
            intent: Some([0.1, 0.9, 0.2].map(|v| Probability::new(v).unwrap())),
            gain: Gain::ONE,
        };
        let human = req.sample.features(Hand::Mico3, &Scene::default());
        let p = descriptor(&req.intent.unwrap());
        let schema = local.schema();
        let obj = Objective {
            gmm: &local.robot_gmm,
            p_human: &p,
            human: &human,
            c: &vec![0.0; schema.dim()],
            lower: &schema.lower,
            upper: &schema.upper,
            scale: &schema.scale,
        };
        assert_eq!(local.starts(&obj, None), [schema.clip(&human)]);
        assert_eq!(global.starts(&obj, None).len(), 3);
        // Under eq. 7: the hand, the lowest mean and the two leads; the local search still
        // starts at the hand alone.
        let c = vec![1.0; schema.dim()];
        let eq7 = Objective { c: &c, ..obj };
        let starts = global.starts(&eq7, None);
        assert_eq!(starts.len(), 4, "{starts:?}");
        assert!(starts.iter().all(|s| schema.contains(s)));
        assert_eq!(local.starts(&eq7, None), [schema.clip(&human)]);
        // Its steps are the conservative ones (the multistart's are longer, so the two need
        // not end in the same basin even from the same start: which search finds the lower
        // minimum on a real mixture is measured, not asserted; on three components it is
        // `sqp::multistart`'s test).
        let o = local.options();
        assert_eq!(
            (o.negative_curvature, o.geodesic, o.extrapolation),
            (1.0, false, 0)
        );
        let l = local.plan(&req, None);
        assert!(local.schema().contains(&l.robot) && l.objective.is_finite());
        // And back: the global search with its samples again.
        let back = local.with_search(Search::Global);
        assert_eq!(back.options(), SqpOptions::default());
        assert_eq!(Search::parse("local").map(Search::name), Some("local"));
        assert_eq!(Search::parse("nearest"), None);
    }

    #[test]
    fn controllers_behave_as_specified() {
        let p = planner();
        let intent = Some([0.8, 0.3, 0.78].map(|v| Probability::new(v).unwrap()));
        let req = |controller| PlanRequest {
            controller,
            sample: sample(),
            intent,
            gain: Gain::ONE,
        };
        let mimic = p.plan(&req(Controller::Mimic), None);
        assert_eq!(mimic.robot, p.schema().clip(&mimic.human_features));
        assert!(
            (mimic.p_human[1] - 0.1232).abs() < 1e-12 && (mimic.p_human[7] - 0.1872).abs() < 1e-12
        );
        for c in [Controller::Intent, Controller::Knitro] {
            let a = p.plan(&req(c), None);
            let b = p.plan(&req(c), None);
            assert_eq!(a, b, "deterministic");
            assert!(p.schema().contains(&a.robot));
            assert!(a.objective.is_finite() && a.objective >= 0.0);
            // Never worse than doing nothing clever: the clipped human input is a start.
            let obj_at_mimic = Objective {
                gmm: p.gmm(),
                p_human: &a.p_human,
                human: &a.human_features,
                c: &a.coefficients,
                lower: &p.schema().lower,
                upper: &p.schema().upper,
                scale: &p.schema().scale,
            }
            .value(&mimic.robot);
            assert!(a.objective <= obj_at_mimic + 1e-12);
            assert!((a.p_robot.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
        // Intent only has no mimic term; KNITRO's coefficients follow the gain.
        assert!(p
            .plan(&req(Controller::Intent), None)
            .coefficients
            .iter()
            .all(|c| *c == 0.0));
        let k2 = p.plan(
            &PlanRequest {
                gain: Gain::new(2.0).unwrap(),
                ..req(Controller::Knitro)
            },
            None,
        );
        let k1 = p.plan(&req(Controller::Knitro), None);
        for (a, b) in k2.coefficients.iter().zip(&k1.coefficients) {
            assert!((a - 2.0 * b).abs() < 1e-12);
        }
    }

    #[test]
    fn inferred_intent_is_per_task_and_bounded() {
        let p = planner();
        let w = p.infer_intent(&sample());
        assert!(w.iter().all(|v| (0.0..=1.0).contains(&v.get())));
        let plan = p.plan(
            &PlanRequest {
                controller: Controller::Knitro,
                sample: sample(),
                intent: None,
                gain: Gain::ONE,
            },
            None,
        );
        assert_eq!(plan.intent, w.map(Probability::get));
    }

    #[test]
    fn arbitration_weights_are_one_for_identical_hands() {
        let scene = Scene::default();
        let m = GraspModel::fit(&demos(Hand::Hand5, 4), &scene, &FitOptions::default()).unwrap();
        let g = m.gmm().unwrap();
        let d = divergence(&g, &g).unwrap();
        let a = Arbitration::from_divergence(&d);
        assert!(
            a.weights.iter().all(|w| (w - 1.0).abs() < 1e-9) && (a.gamma_weight - 1.0).abs() < 1e-9
        );
        let other = GraspModel::fit(
            &demos(Hand::Hand5, 9),
            &scene,
            &FitOptions {
                covariance: Covariance::Full,
                ..Default::default()
            },
        )
        .unwrap()
        .gmm()
        .unwrap();
        let d2 = divergence(&g, &other).unwrap();
        assert!(d2.overall > 0.0 && Arbitration::from_divergence(&d2).gamma_weight < 1.0);
    }

    proptest! {
        // Each case plans twice with the multi-start solver: keep the debug-build run short.
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// Whatever the hand (far outside the bounds, degenerate closures, any orientation) and
        /// the intent, the plan is finite and inside the bounds.
        #[test]
        fn plans_are_finite_and_bounded(
            pos in prop::array::uniform3(-5.0f64..5.0),
            rot in prop::array::uniform3(-3.0f64..3.0),
            fingers in prop::array::uniform5(prop_oneof![Just(0.0f64), Just(1.0), 0.0f64..1.0]),
            intent in prop::option::of(prop::array::uniform3(prop_oneof![Just(0.0f64), Just(1.0), Just(0.5), 0.0f64..1.0])),
            knitro in any::<bool>(),
        ) {
            let p = planner();
            let q = crate::schema::rotvec_to_quaternion(rot);
            let sample = HandSample::new(pos, q, fingers).unwrap();
            let intent = intent.map(|v| v.map(|x| Probability::new(x).unwrap()));
            let controller = if knitro { Controller::Knitro } else { Controller::Intent };
            let plan = p.plan(&PlanRequest { controller, sample, intent, gain: Gain::ONE }, None);
            prop_assert!(p.schema().contains(&plan.robot));
            prop_assert!(plan.robot.iter().chain(&plan.p_robot).all(|v| v.is_finite()));
            prop_assert!(plan.objective.is_finite());
            prop_assert!((plan.p_human.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}
