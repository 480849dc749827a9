//! Grasp models for the CLI and the nodes: the shipped demonstrations, fitting, model files,
//! the divergence matrix, and the batch planner (`telestudy plan`).

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use planner::gmm::{Covariance, FitOptions};
use planner::model::{
    combination_name, divergence, projection_matrix, Demos, Divergence, ModelError, COMBINATIONS,
    TASKS,
};
use planner::{
    Controller, GraspModel, Hand, HandSample, PlanRequest, PlanStatus, Planner, Probability, Scene,
};
use serde::{Deserialize, Serialize};

/// The demonstration sets shipped with telestudy: `telestudy model demos --seed 1
/// --per-combination 100` for each hand (a test checks they are exactly that).
pub const SHIPPED_SEED: u64 = 1;
pub const SHIPPED_PER_COMBINATION: usize = 100;

pub fn shipped_demos(hand: Hand) -> &'static str {
    match hand {
        Hand::Human => include_str!("../../data/demos/human.csv"),
        Hand::Mico3 => include_str!("../../data/demos/mico3.csv"),
        Hand::Gripper2 => include_str!("../../data/demos/gripper2.csv"),
        Hand::Hand5 => include_str!("../../data/demos/hand5.csv"),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ModelsError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a grasp model file: {source}", path.display())]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{}", path.display())]
    Model { path: PathBuf, source: ModelError },
    #[error("{} already exists: refusing to overwrite it", path.display())]
    Exists { path: PathBuf },
    #[error("the shipped demonstrations of {hand} do not fit")]
    Shipped {
        hand: &'static str,
        source: ModelError,
    },
    #[error("writing output")]
    Output(#[source] std::io::Error),
}

fn read(path: &Path) -> Result<String, ModelsError> {
    std::fs::read_to_string(path).map_err(|e| ModelsError::Io {
        path: path.to_owned(),
        source: e,
    })
}

/// Writes a new file; never replaces an existing one (nothing recorded is lost).
pub fn write_new(path: &Path, text: &str) -> Result<(), ModelsError> {
    use std::fs::OpenOptions;
    let mut f = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                ModelsError::Exists {
                    path: path.to_owned(),
                }
            } else {
                ModelsError::Io {
                    path: path.to_owned(),
                    source: e,
                }
            }
        })?;
    f.write_all(text.as_bytes()).map_err(|e| ModelsError::Io {
        path: path.to_owned(),
        source: e,
    })
}

pub fn fit_options(covariance: Covariance) -> FitOptions {
    FitOptions {
        covariance,
        ..FitOptions::default()
    }
}

/// The model of `hand` fitted from the shipped demonstrations.
pub fn default_model(hand: Hand, scene: &Scene) -> Result<GraspModel, ModelsError> {
    let shipped = |source| ModelsError::Shipped {
        hand: hand.name(),
        source,
    };
    let schema = planner::Schema::new(hand, scene);
    let demos = Demos::from_csv(hand, &schema, shipped_demos(hand)).map_err(shipped)?;
    GraspModel::fit(&demos, scene, &fit_options(Covariance::Diagonal)).map_err(shipped)
}

/// A model from a file (checked), or the default one.
pub fn load_model(hand: Hand, path: Option<&Path>) -> Result<GraspModel, ModelsError> {
    let Some(path) = path else {
        return default_model(hand, &Scene::default());
    };
    let m: GraspModel = serde_json::from_str(&read(path)?).map_err(|e| ModelsError::Json {
        path: path.to_owned(),
        source: e,
    })?;
    let model_err = |source| ModelsError::Model {
        path: path.to_owned(),
        source,
    };
    if m.hand != hand {
        return Err(model_err(ModelError::WrongHand {
            expected: hand.name(),
            found: m.hand.name(),
        }));
    }
    m.gmm().map_err(model_err)?;
    Ok(m)
}

pub fn load_planner(
    hand: Hand,
    model: Option<&Path>,
    human: Option<&Path>,
) -> Result<Planner, ModelsError> {
    let robot = load_model(hand, model)?;
    let human_model = load_model(Hand::Human, human)?;
    Planner::new(robot, &human_model).map_err(|source| ModelsError::Model {
        path: model.map_or_else(|| PathBuf::from("(default model)"), Path::to_owned),
        source,
    })
}

/// `telestudy model demos`.
pub fn write_demos(
    hand: Hand,
    seed: u64,
    per_combination: usize,
    out: &Path,
) -> Result<usize, ModelsError> {
    let scene = Scene::default();
    let demos = rig::demos::generate(hand, &scene, seed, per_combination);
    write_new(out, &demos.to_csv(&planner::Schema::new(hand, &scene)))?;
    Ok(demos.features.len())
}

/// `telestudy model fit`.
pub fn fit(
    hand: Hand,
    demos: &Path,
    covariance: Covariance,
    out: &Path,
) -> Result<GraspModel, ModelsError> {
    let scene = Scene::default();
    let schema = planner::Schema::new(hand, &scene);
    let model_err = |source| ModelsError::Model {
        path: demos.to_owned(),
        source,
    };
    let d = Demos::from_csv(hand, &schema, &read(demos)?).map_err(model_err)?;
    let m = GraspModel::fit(&d, &scene, &fit_options(covariance)).map_err(model_err)?;
    let json = serde_json::to_string_pretty(&m).map_err(|e| ModelsError::Json {
        path: out.to_owned(),
        source: e,
    })?;
    write_new(out, &json)?;
    Ok(m)
}

/// Everything needed to rebuild the objective independently (`telestudy model show`).
#[derive(Debug, Serialize)]
pub struct ModelReport {
    pub hand: Hand,
    pub scene: Scene,
    pub feature_names: Vec<String>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub scale: Vec<f64>,
    pub tasks: Vec<&'static str>,
    /// Index k = bitmask: bit 0 use, bit 1 transfer, bit 2 handover.
    pub combinations: Vec<String>,
    pub covariance: Covariance,
    pub components: Vec<ComponentReport>,
    pub arbitration: planner::model::Arbitration,
    /// c_i at gain 1: the mimic term is Σ_i c_i (R_i − H_i)², scaled linearly by the gain.
    pub mimic_coefficients: Vec<f64>,
    pub objective: &'static str,
    pub retargeting: &'static str,
    /// The human model (human schema), for inferring intent when a request has none.
    pub human_components: Vec<ComponentReport>,
}

#[derive(Debug, Serialize)]
pub struct ComponentReport {
    pub combination: String,
    pub mean: Vec<f64>,
    pub cov: Vec<Vec<f64>>,
    pub prior: f64,
}

fn components(g: &planner::gmm::Gmm) -> Vec<ComponentReport> {
    g.components()
        .iter()
        .enumerate()
        .map(|(k, c)| ComponentReport {
            combination: combination_name(k),
            mean: c.mean.clone(),
            cov: c.cov.clone(),
            prior: c.prior,
        })
        .collect()
}

pub fn report(p: &Planner, human: &GraspModel) -> Result<ModelReport, ModelError> {
    let m = p.model();
    Ok(ModelReport {
        hand: m.hand,
        scene: m.scene,
        feature_names: m.schema.names.clone(),
        lower: m.schema.lower.clone(),
        upper: m.schema.upper.clone(),
        scale: m.schema.scale.clone(),
        tasks: TASKS.to_vec(),
        combinations: (0..COMBINATIONS).map(combination_name).collect(),
        covariance: m.covariance,
        components: components(p.gmm()),
        arbitration: p.arbitration().clone(),
        mimic_coefficients: p.arbitration().coefficients(1.0, &m.schema.scale),
        objective: "knitro: 0.5 * sum_k (p_robot_k - p_human_k)^2 + gain * sum_i c_i * (R_i - H_i)^2; intent: the first term only; \
                    p_robot_k = prior_k N(R; mean_k, cov_k) / sum_j prior_j N(R; mean_j, cov_j); \
                    p_human_k = prod_{j in k} P(w_j) prod_{j not in k} (1 - P(w_j)); lower <= R <= upper",
        retargeting: "H = [palm position - scene.object (m), rotation vector of the palm quaternion (rad), fingers]; \
                      mico3 fingers = [thumb, (index+middle)/2, (ring+little)/2]; gripper2 = [(thumb+index)/2]; hand5/human = as given",
        human_components: components(&human.gmm()?),
    })
}

/// The divergence matrix over the hand structures (rows P, columns Q): KL(P ‖ Q) over the
/// features they share (the hand with more fingers is mapped onto the other's schema).
#[derive(Debug, Serialize)]
pub struct DivergenceMatrix {
    pub hands: Vec<Hand>,
    /// `cells[p][q]`.
    pub cells: Vec<Vec<Divergence>>,
}

pub fn divergence_matrix() -> Result<DivergenceMatrix, ModelsError> {
    let scene = Scene::default();
    let hands = Hand::ALL.to_vec();
    let models: Vec<planner::gmm::Gmm> = hands
        .iter()
        .map(|h| {
            default_model(*h, &scene).and_then(|m| {
                m.gmm().map_err(|source| ModelsError::Shipped {
                    hand: h.name(),
                    source,
                })
            })
        })
        .collect::<Result<_, _>>()?;
    let mut cells = Vec::new();
    for (i, p) in hands.iter().enumerate() {
        let mut row = Vec::new();
        for (j, q) in hands.iter().enumerate() {
            let shared = if p.fingers() <= q.fingers() { *p } else { *q };
            let on = |h: Hand, g: &planner::gmm::Gmm| {
                projection_matrix(h, shared)
                    .ok_or(ModelError::Projection(shared.name()))
                    .and_then(|a| g.linear_map(&a).map_err(ModelError::from))
            };
            let cell = on(*p, &models[i])
                .and_then(|gp| Ok((gp, on(*q, &models[j])?)))
                .and_then(|(gp, gq)| divergence(&gp, &gq))
                .map_err(|source| ModelsError::Shipped {
                    hand: p.name(),
                    source,
                })?;
            row.push(cell);
        }
        cells.push(row);
    }
    Ok(DivergenceMatrix { hands, cells })
}

impl DivergenceMatrix {
    /// Table VIII style: one block overall, one per task.
    pub fn render(&self) -> String {
        let mut out = String::new();
        // None: the whole configuration; Some(t): task t.
        let blocks = std::iter::once(None).chain((0..TASKS.len()).map(Some));
        for block in blocks {
            let name = block.map_or("overall", |t| TASKS[t]);
            let f = |d: &Divergence| block.map_or(d.overall, |t| d.per_task[t]);
            out.push_str(&format!(
                "KL(P || Q), {name} (rows P, columns Q)\n{:<10}",
                ""
            ));
            for q in &self.hands {
                out.push_str(&format!("{:>10}", q.name()));
            }
            out.push('\n');
            for (i, p) in self.hands.iter().enumerate() {
                out.push_str(&format!("{:<10}", p.name()));
                for cell in &self.cells[i] {
                    out.push_str(&format!("{:>10.3}", f(cell)));
                }
                out.push('\n');
            }
            out.push('\n');
        }
        out
    }
}

/// One line of `telestudy plan` input.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanLine {
    controller: Controller,
    hand: HandLine,
    #[serde(default)]
    intent: Option<[f64; 3]>,
    #[serde(default)]
    gain: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct HandLine {
    position: [f64; 3],
    orientation: [f64; 4],
    fingers: [f64; 5],
}

#[derive(Debug, Serialize)]
struct PlanOut<'a> {
    robot: &'a [f64],
    human_features: &'a [f64],
    intent: [f64; 3],
    p_human: &'a [f64],
    p_robot: &'a [f64],
    weights: &'a [f64],
    gamma: f64,
    objective: f64,
    iterations: u32,
    solve_us: u64,
    status: PlanStatus,
}

fn parse_request(line: &str) -> Result<PlanRequest, String> {
    let l: PlanLine = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let sample = HandSample::new(l.hand.position, l.hand.orientation, l.hand.fingers)
        .map_err(|e| e.to_string())?;
    let intent = l
        .intent
        .map(|v| -> Result<[Probability; 3], String> {
            let mut out = [Probability::ZERO; 3];
            for (o, p) in out.iter_mut().zip(v) {
                *o = Probability::new(p).map_err(|e| format!("intent: {e}"))?;
            }
            Ok(out)
        })
        .transpose()?;
    let gain = l.gain.unwrap_or(1.0);
    if !(0.0..=planner::model::MAX_GAIN).contains(&gain) {
        return Err(format!(
            "gain {gain} must be within [0, {}]",
            planner::model::MAX_GAIN
        ));
    }
    Ok(PlanRequest {
        controller: l.controller,
        sample,
        intent,
        gain,
    })
}

/// Summary of a `plan` run.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct PlanRun {
    pub planned: usize,
    pub errors: usize,
}

/// `telestudy plan`: one JSON problem per input line, one JSON answer per line; a bad line gets
/// `{"line": N, "error": "..."}` and the rest still run. Each line is solved cold (no warm
/// start), so the answers do not depend on the order of the lines.
pub fn plan_lines(
    p: &Planner,
    input: impl BufRead,
    mut out: impl Write,
) -> Result<PlanRun, ModelsError> {
    let mut run = PlanRun::default();
    for (i, line) in input.lines().enumerate() {
        let n = i + 1;
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                run.errors += 1;
                writeln!(
                    out,
                    "{}",
                    serde_json::json!({"line": n, "error": format!("unreadable line: {e}")})
                )
                .map_err(ModelsError::Output)?;
                continue;
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        match parse_request(&line) {
            Ok(req) => {
                let t0 = Instant::now();
                let plan = p.plan(&req, None);
                let solve_us = t0.elapsed().as_micros() as u64;
                let o = PlanOut {
                    robot: &plan.robot,
                    human_features: &plan.human_features,
                    intent: plan.intent,
                    p_human: &plan.p_human,
                    p_robot: &plan.p_robot,
                    weights: &plan.weights,
                    gamma: plan.gamma,
                    objective: plan.objective,
                    iterations: plan.iterations,
                    solve_us,
                    status: plan.status,
                };
                let s = serde_json::to_string(&o).map_err(|e| ModelsError::Output(e.into()))?;
                writeln!(out, "{s}").map_err(ModelsError::Output)?;
                run.planned += 1;
            }
            Err(e) => {
                run.errors += 1;
                writeln!(out, "{}", serde_json::json!({"line": n, "error": e}))
                    .map_err(ModelsError::Output)?;
            }
        }
    }
    out.flush().map_err(ModelsError::Output)?;
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped CSVs are exactly what the documented generator makes.
    #[test]
    fn shipped_demos_are_the_seeded_generator_output() {
        let scene = Scene::default();
        for hand in Hand::ALL {
            let d = rig::demos::generate(hand, &scene, SHIPPED_SEED, SHIPPED_PER_COMBINATION);
            assert_eq!(
                d.to_csv(&planner::Schema::new(hand, &scene)),
                shipped_demos(hand),
                "{hand:?}"
            );
        }
    }

    #[test]
    fn divergence_matrix_is_asymmetric_and_nearest_is_most_alike() {
        let m = divergence_matrix().unwrap();
        let idx = |h: Hand| m.hands.iter().position(|x| *x == h).unwrap();
        let kl = |p: Hand, q: Hand| m.cells[idx(p)][idx(q)].overall;
        for p in Hand::ALL {
            assert!(kl(p, p).abs() < 1e-9);
            for q in Hand::ALL {
                if p != q {
                    assert!((kl(p, q) - kl(q, p)).abs() > 1e-3, "{p:?} {q:?}");
                }
            }
        }
        // The operator's hand is closest to the five-finger robot hand; the MICO to the gripper.
        let nearest = |p: Hand| {
            Hand::ALL
                .into_iter()
                .filter(|q| *q != p)
                .min_by(|a, b| kl(p, *a).total_cmp(&kl(p, *b)))
                .unwrap()
        };
        assert_eq!(nearest(Hand::Human), Hand::Hand5);
        assert_eq!(nearest(Hand::Hand5), Hand::Human);
        assert_eq!(nearest(Hand::Mico3), Hand::Gripper2);
    }

    #[test]
    fn plan_lines_reports_bad_lines_and_runs_the_rest() {
        let p = load_planner(Hand::Mico3, None, None).unwrap();
        let input = "{\"controller\": \"mimic\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}}\n\
                     garbage\n\
                     \n\
                     {\"controller\": \"knitro\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 2, 0, 0]}}\n\
                     {\"controller\": \"fast\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}}\n\
                     {\"controller\": \"intent\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0, 0, 0, 0, 0]}, \"intent\": [0.2, 1.5, 0]}\n\
                     {\"controller\": \"knitro\", \"hand\": {\"position\": [0, 0.45, 0.1], \"orientation\": [1, 0, 0, 0], \"fingers\": [0.5, 0.5, 0.5, 0.5, 0.5]}, \"intent\": [0.8, 0.3, 0.78], \"gain\": 0.5}\n";
        let mut out = Vec::new();
        let run = plan_lines(&p, input.as_bytes(), &mut out).unwrap();
        assert_eq!(
            run,
            PlanRun {
                planned: 2,
                errors: 4
            }
        );
        let lines: Vec<serde_json::Value> = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 6);
        assert_eq!(lines[1]["line"], 2);
        assert_eq!(lines[2]["line"], 4);
        assert!(lines[2]["error"].as_str().unwrap().contains("closure 2"));
        assert_eq!(lines[3]["line"], 5);
        assert!(lines[4]["error"].as_str().unwrap().contains("intent"));
        assert_eq!(lines[5]["p_human"][7].as_f64().unwrap(), 0.8 * 0.3 * 0.78);
        for key in [
            "robot",
            "human_features",
            "intent",
            "p_human",
            "p_robot",
            "weights",
            "gamma",
            "objective",
            "iterations",
            "solve_us",
            "status",
        ] {
            assert!(lines[5].get(key).is_some(), "{key}");
        }
    }
}
