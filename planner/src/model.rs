//! Grasp models of one hand, demonstrations, arbitration weights (eq. 8–9) and the planner that
//! puts them together with the three controllers.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::gmm::{kl_normal, kl_normal_1d, Component, Covariance, FitOptions, Gmm, GmmError};
use crate::intent::{descriptor, Probability};
use crate::schema::{Hand, HandSample, Scene, Schema};
use crate::sqp::{self, Memory, Objective, SolveResult, SolveStatus, SqpOptions};

/// The study's tasks, in bit order of the combination index.
pub const TASKS: [&str; 3] = ["use", "transfer", "handover"];
/// Largest accepted arbitration gain (beyond it the mimic term is Mimic in all but name).
pub const MAX_GAIN: f64 = 1e6;
/// Number of task combinations, 2^m.
pub const COMBINATIONS: usize = 1 << TASKS.len();

/// The name of combination `k`: its tasks joined by `+`, or `none`.
pub fn combination_name(k: usize) -> String {
    let parts: Vec<&str> = (0..TASKS.len())
        .filter(|j| k & (1 << j) != 0)
        .map(|j| TASKS[j])
        .collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join("+")
    }
}

/// Parses `use+handover`, `none`, or an empty field, into a combination index.
pub fn parse_combination(s: &str) -> Option<usize> {
    let s = s.trim();
    if s.is_empty() || s == "none" {
        return Some(0);
    }
    let mut k = 0;
    for part in s.split(['+', '|']) {
        let j = TASKS.iter().position(|t| *t == part.trim())?;
        k |= 1 << j;
    }
    Some(k)
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("demonstrations, line {line}: {what}")]
    Csv { line: usize, what: String },
    #[error("fitting the grasp model")]
    Fit(#[from] GmmError),
    #[error("model is for hand {found}, expected {expected}")]
    WrongHand {
        expected: &'static str,
        found: &'static str,
    },
    #[error("model has {found} components, expected one per task combination ({expected})")]
    Components { expected: usize, found: usize },
    #[error("model schema has {found} features, hand {hand} has {expected}")]
    Schema {
        hand: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("the human model cannot be mapped onto {0}")]
    Projection(&'static str),
    #[error("divergence between the models is not finite")]
    Divergence,
    #[error("model schema (names, bounds or scales) differs from the one of hand {0} in its scene: the features, the table floor and the reach are not to be edited")]
    SchemaChanged(&'static str),
    #[error("the scene is not usable (non-finite, no reach, or the cup out of reach)")]
    Scene,
    #[error("the human and robot models describe different scenes")]
    Scenes,
}

/// Demonstrated grasps of one hand: features in its schema, and the combination each satisfies.
#[derive(Debug, Clone, PartialEq)]
pub struct Demos {
    pub hand: Hand,
    pub features: Vec<Vec<f64>>,
    pub combinations: Vec<usize>,
}

impl Demos {
    /// CSV: a header with the schema's feature names and `tasks`, one grasp per row; `tasks` is
    /// `none` or tasks joined by `+` (e.g. `use+handover`).
    pub fn to_csv(&self, schema: &Schema) -> String {
        let mut out = schema.names.join(",");
        out.push_str(",tasks\n");
        for (x, k) in self.features.iter().zip(&self.combinations) {
            let row: Vec<String> = x.iter().map(|v| format!("{v:.6}")).collect();
            out.push_str(&row.join(","));
            out.push(',');
            out.push_str(&combination_name(*k));
            out.push('\n');
        }
        out
    }

    pub fn from_csv(hand: Hand, schema: &Schema, text: &str) -> Result<Demos, ModelError> {
        let err = |line: usize, what: String| ModelError::Csv { line, what };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
        let (hl, header) = lines.next().ok_or_else(|| err(1, "empty file".into()))?;
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut want: Vec<&str> = schema.names.iter().map(String::as_str).collect();
        want.push("tasks");
        if cols != want {
            return Err(err(
                hl + 1,
                format!(
                    "header must be `{}` for hand {}",
                    want.join(","),
                    hand.name()
                ),
            ));
        }
        let d = schema.dim();
        let mut demos = Demos {
            hand,
            features: Vec::new(),
            combinations: Vec::new(),
        };
        for (i, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != d + 1 {
                return Err(err(
                    i + 1,
                    format!("{} fields, expected {}", fields.len(), d + 1),
                ));
            }
            let mut x = Vec::with_capacity(d);
            for (j, f) in fields[..d].iter().enumerate() {
                let v: f64 = f.parse().map_err(|_| {
                    err(
                        i + 1,
                        format!("`{f}` in column {} is not a number", schema.names[j]),
                    )
                })?;
                if !v.is_finite() {
                    return Err(err(
                        i + 1,
                        format!("column {} is not finite", schema.names[j]),
                    ));
                }
                x.push(v);
            }
            let k = parse_combination(fields[d]).ok_or_else(|| {
                err(
                    i + 1,
                    format!(
                        "`{}` is not a set of tasks ({} or none)",
                        fields[d],
                        TASKS.join(", ")
                    ),
                )
            })?;
            demos.features.push(x);
            demos.combinations.push(k);
        }
        if demos.features.is_empty() {
            return Err(err(hl + 1, "no demonstrations".into()));
        }
        Ok(demos)
    }
}

/// A fitted grasp model of one hand, as stored in `model.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspModel {
    pub hand: Hand,
    pub scene: Scene,
    pub schema: Schema,
    pub covariance: Covariance,
    /// Index k = combination bitmask (bit 0 use, bit 1 transfer, bit 2 handover).
    pub components: Vec<Component>,
}

impl GraspModel {
    pub fn fit(demos: &Demos, scene: &Scene, opts: &FitOptions) -> Result<GraspModel, ModelError> {
        let schema = Schema::new(demos.hand, scene);
        let gmm = Gmm::fit(
            &demos.features,
            &demos.combinations,
            COMBINATIONS,
            &schema.scale,
            opts,
        )?;
        Ok(GraspModel {
            hand: demos.hand,
            scene: *scene,
            schema,
            covariance: opts.covariance,
            components: gmm.components().to_vec(),
        })
    }

    /// Checks a model (e.g. read from a file) and prepares it for evaluation.
    pub fn gmm(&self) -> Result<Gmm, ModelError> {
        if self.components.len() != COMBINATIONS {
            return Err(ModelError::Components {
                expected: COMBINATIONS,
                found: self.components.len(),
            });
        }
        // The schema is derived from the hand and the scene; a file may not widen the bounds
        // (the table floor is a safety bound) or change the scales (up to rounding by other
        // tools' JSON writers).
        if !self.scene.is_valid() {
            return Err(ModelError::Scene);
        }
        let derived = Schema::new(self.hand, &self.scene);
        let close = |a: &[f64], b: &[f64]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-9 * (1.0 + y.abs()))
        };
        if self.schema.hand != self.hand
            || self.schema.names != derived.names
            || !close(&self.schema.lower, &derived.lower)
            || !close(&self.schema.upper, &derived.upper)
            || !close(&self.schema.scale, &derived.scale)
        {
            return Err(ModelError::SchemaChanged(self.hand.name()));
        }
        let g = Gmm::new(self.components.clone())?;
        if g.dim() != self.hand.dim() {
            return Err(ModelError::Schema {
                hand: self.hand.name(),
                expected: self.hand.dim(),
                found: g.dim(),
            });
        }
        if self.covariance == Covariance::Diagonal
            && self.components.iter().any(|c| {
                c.cov
                    .iter()
                    .enumerate()
                    .any(|(i, row)| row.iter().enumerate().any(|(j, v)| i != j && *v != 0.0))
            })
        {
            return Err(ModelError::Fit(GmmError::Component {
                index: 0,
                what: "a diagonal model has off-diagonal covariance".into(),
            }));
        }
        Ok(g)
    }
}

/// The linear map of features of `from` into the schema of `to` (finger averaging), as a matrix.
pub fn projection_matrix(from: Hand, to: Hand) -> Option<DMatrix<f64>> {
    let (n, m) = (from.dim(), to.dim());
    let mut a = DMatrix::zeros(m, n);
    for j in 0..n {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        let col = from.project(to, &e)?;
        for i in 0..m {
            a[(i, j)] = col[i];
        }
    }
    Some(a)
}

/// Divergences between a human (or other) model `p` and a robot model `q` over the features
/// they share, computed from the models' moments (a mixture has no closed-form KL: each side
/// is replaced by the Gaussian with its mean and covariance, overall or restricted to the
/// combinations that include a task).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    /// Whole configuration (eq. 9).
    pub overall: f64,
    /// Per task (use, transfer, handover).
    pub per_task: Vec<f64>,
    /// Per feature (eq. 8), overall.
    pub per_feature: Vec<f64>,
}

/// KL(P ‖ Q) in standard notation, E_P[ln P/Q], between two models on the same features.
pub fn divergence(p: &Gmm, q: &Gmm) -> Result<Divergence, ModelError> {
    if p.dim() != q.dim() {
        return Err(ModelError::Divergence);
    }
    let whole = |pm: &Gmm, qm: &Gmm, sel: &dyn Fn(usize) -> bool| -> Result<f64, ModelError> {
        let (mp, sp) = pm.moments(sel).ok_or(ModelError::Divergence)?;
        let (mq, sq) = qm.moments(sel).ok_or(ModelError::Divergence)?;
        kl_normal(&mp, &sp, &mq, &sq).ok_or(ModelError::Divergence)
    };
    let overall = whole(p, q, &|_| true)?;
    let per_task = (0..TASKS.len())
        .map(|j| whole(p, q, &|k| k & (1 << j) != 0))
        .collect::<Result<_, _>>()?;
    let (mp, sp) = p.moments(|_| true).ok_or(ModelError::Divergence)?;
    let (mq, sq) = q.moments(|_| true).ok_or(ModelError::Divergence)?;
    if p.dim() != q.dim() {
        return Err(ModelError::Divergence);
    }
    let per_feature = (0..p.dim())
        .map(|i| kl_normal_1d(mp[i], sp[(i, i)], mq[i], sq[(i, i)]).ok_or(ModelError::Divergence))
        .collect::<Result<_, _>>()?;
    Ok(Divergence {
        overall,
        per_task,
        per_feature,
    })
}

/// Arbitration between the mimic and the intent terms (eq. 7–9).
///
/// The paper writes the weights as 1/γ and 1/λ_i, yet says the weighted term "approaches 1" for
/// identical hands and 0 for divergent ones; literal reciprocals would be infinite for identical
/// hands. We keep the paper's divergences and use the monotone map w = 1/(1 + KL), which is 1
/// for identical hands and tends to 0 as they diverge. The divergences are eq. 8–9 as written
/// there: in standard notation KL(R ‖ H), with the robot model as the "true population".
/// The mimic term is made dimensionless by the feature scales s_i, and multiplied by a
/// per-operator gain α (1 = as fitted): c_i = α · w_γ · w_i / s_i².
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Arbitration {
    /// λ_i per common feature.
    pub lambda: Vec<f64>,
    /// γ over the whole configuration.
    pub gamma: f64,
    /// 1 / (1 + λ_i).
    pub weights: Vec<f64>,
    /// 1 / (1 + γ).
    pub gamma_weight: f64,
}

impl Arbitration {
    pub fn from_divergence(d: &Divergence) -> Arbitration {
        Arbitration {
            lambda: d.per_feature.clone(),
            gamma: d.overall,
            weights: d.per_feature.iter().map(|l| 1.0 / (1.0 + l)).collect(),
            gamma_weight: 1.0 / (1.0 + d.overall),
        }
    }

    /// c_i = gain · w_γ · w_i / s_i².
    pub fn coefficients(&self, gain: f64, scale: &[f64]) -> Vec<f64> {
        self.weights
            .iter()
            .zip(scale)
            .map(|(w, s)| gain * self.gamma_weight * w / (s * s))
            .collect()
    }
}

/// The three controllers of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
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
    pub fn name(self) -> &'static str {
        match self {
            Controller::Mimic => "mimic",
            Controller::Intent => "intent",
            Controller::Knitro => "knitro",
        }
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
    pub gain: f64,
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

/// A robot model, the human model, and what is derived from them.
#[derive(Debug, Clone)]
pub struct Planner {
    robot: GraspModel,
    robot_gmm: Gmm,
    human_gmm: Gmm,
    arbitration: Arbitration,
    options: SqpOptions,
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
        })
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
        for (k, pk) in post.iter().enumerate() {
            for (j, pj) in p.iter_mut().enumerate() {
                if k & (1 << j) != 0 {
                    *pj += pk;
                }
            }
        }
        p.map(|v| Probability::new(v.clamp(0.0, 1.0)).unwrap_or(Probability::ZERO))
    }

    /// Starts of the multi-start search, and how many of them must run: the clipped human
    /// input, the previous frame's solution, the (clipped) means of the two most likely
    /// combinations by P^H always; the other means as candidates ranked by objective.
    /// The starts the issue names: the clipped human input, the previous frame's solution and
    /// the means of the two most likely combinations (ties: the lower index).
    fn starts(&self, human: &[f64], p_human: &[f64], warm: Option<&[f64]>) -> Vec<Vec<f64>> {
        let s = &self.robot.schema;
        let mut starts = vec![s.clip(human)];
        if let Some(w) = warm.filter(|w| w.len() == s.dim()) {
            starts.push(s.clip(w));
        }
        let mut order: Vec<usize> = (0..p_human.len()).collect();
        order.sort_by(|a, b| p_human[*b].total_cmp(&p_human[*a]).then(a.cmp(b)));
        for k in order.into_iter().take(2) {
            starts.push(s.clip(&self.robot_gmm.components()[k].mean));
        }
        starts
    }

    /// Plans one hand sample on its own, with the whole multistart ([`sqp::solve`]). `warm` is
    /// the previous frame's solution, if any.
    pub fn plan(&self, req: &PlanRequest, warm: Option<&[f64]>) -> Plan {
        self.plan_with(req, |obj, human, p_human| {
            sqp::solve(obj, &self.starts(human, p_human, warm), &self.options)
        })
    }

    /// Plans one frame of a stream ([`sqp::solve_tracked`]): the multistart is spread over
    /// frames and `memory` carries the local minima from one frame to the next. For the node,
    /// where a frame's cost is what counts; a new `Memory` starts a new stream.
    pub fn plan_tracked(&self, req: &PlanRequest, memory: &mut Memory) -> Plan {
        self.plan_with(req, |obj, human, p_human| {
            sqp::solve_tracked(
                obj,
                &self.starts(human, p_human, None),
                memory,
                &self.options,
            )
        })
    }

    fn plan_with(
        &self,
        req: &PlanRequest,
        solve: impl FnOnce(&Objective<'_>, &[f64], &[f64]) -> SolveResult,
    ) -> Plan {
        let schema = &self.robot.schema;
        let human = req.sample.features(self.robot.hand, &self.robot.scene);
        let intent = req.intent.unwrap_or_else(|| self.infer_intent(&req.sample));
        let p_human = descriptor(&intent);
        let mimic = schema.clip(&human);
        let gain = if req.gain.is_finite() && req.gain >= 0.0 {
            req.gain
        } else {
            1.0
        };
        let coefficients = match req.controller {
            Controller::Knitro => self.arbitration.coefficients(gain, &schema.scale),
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
                let r = solve(&obj, &human, &p_human);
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

/// Synthetic demonstrations for tests and benchmarks: one cluster per combination, spread
/// over the box, from a seeded LCG. Not the simulated world's ground truth (the rig owns that).
pub fn synthetic_demos(hand: Hand, seed: u64, per_combination: usize) -> Demos {
    let schema = Schema::new(hand, &Scene::default());
    let mut s = seed;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut d = Demos {
        hand,
        features: Vec::new(),
        combinations: Vec::new(),
    };
    for k in 0..COMBINATIONS {
        for _ in 0..per_combination {
            let x: Vec<f64> = (0..schema.dim())
                .map(|i| {
                    let mid = 0.5 * (schema.lower[i] + schema.upper[i]);
                    mid + 0.3 * (k as f64 - 3.5) * schema.scale[i]
                        + schema.scale[i] * (next() - 0.5)
                })
                .collect();
            d.features.push(schema.clip(&x));
            d.combinations.push(k);
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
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
    fn csv_round_trips_and_errors_name_the_line() {
        let d = demos(Hand::Mico3, 3);
        let schema = Schema::new(Hand::Mico3, &Scene::default());
        let text = d.to_csv(&schema);
        let back = Demos::from_csv(Hand::Mico3, &schema, &text).unwrap();
        assert_eq!(back.combinations, d.combinations);
        assert!(back
            .features
            .iter()
            .zip(&d.features)
            .all(|(a, b)| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)));
        let bad = text.replacen("none", "drink", 1);
        assert!(matches!(
            Demos::from_csv(Hand::Mico3, &schema, &bad),
            Err(ModelError::Csv { line: 2, .. })
        ));
        assert!(matches!(
            Demos::from_csv(
                Hand::Human,
                &Schema::new(Hand::Human, &Scene::default()),
                &text
            ),
            Err(ModelError::Csv { line: 1, .. })
        ));
        assert_eq!(parse_combination("use+handover"), Some(5));
        assert_eq!(combination_name(7), "use+transfer+handover");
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
                gain: 1.0,
            };
            let full = p.plan(&req, None);
            let mut memory = Memory::default();
            let mut tracked = Vec::new();
            // Two starts beyond the human input and the samples, one explored per frame; each
            // run gets `frame_iterations` per frame, so a full run's budget takes
            // max/frame frames.
            let o = &p.options;
            let frames = (2 + o.sample_runs + 1) * (o.max_iterations / o.frame_iterations) as usize;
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

    #[test]
    fn controllers_behave_as_specified() {
        let p = planner();
        let intent = Some([0.8, 0.3, 0.78].map(|v| Probability::new(v).unwrap()));
        let req = |controller| PlanRequest {
            controller,
            sample: sample(),
            intent,
            gain: 1.0,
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
                gain: 2.0,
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
                gain: 1.0,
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
            let plan = p.plan(&PlanRequest { controller, sample, intent, gain: 1.0 }, None);
            prop_assert!(p.schema().contains(&plan.robot));
            prop_assert!(plan.robot.iter().chain(&plan.p_robot).all(|v| v.is_finite()));
            prop_assert!(plan.objective.is_finite());
            prop_assert!((plan.p_human.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}
