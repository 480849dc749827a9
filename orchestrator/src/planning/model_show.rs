//! What `telestudy model show` and `telestudy model divergence` print: everything needed to
//! rebuild the planner's objective, and the KL divergence matrix over the hand structures
//! (Table VIII).

use planner::divergence::{divergence, projection_matrix, Divergence};
use planner::gmm::Covariance;
use planner::{Combination, Gain, GraspModel, Hand, ModelError, Planner, Scene, Task};
use serde::Serialize;

use crate::planning::models::{default_model, ModelsError};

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
    pub arbitration: planner::Arbitration,
    /// c_i at gain 1: the mimic term is Σ_i c_i (R_i − H_i)², scaled linearly by the gain.
    pub mimic_coefficients: Vec<f64>,
    pub objective: &'static str,
    pub retargeting: String,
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
        .zip(Combination::all())
        .map(|(c, k)| ComponentReport {
            combination: k.name(),
            mean: c.mean.clone(),
            cov: c.cov.clone(),
            prior: c.prior,
        })
        .collect()
}

pub fn model_report(p: &Planner, human: &GraspModel) -> Result<ModelReport, ModelError> {
    let m = p.model();
    Ok(ModelReport {
        hand: m.hand,
        scene: m.scene,
        feature_names: m.schema.names.clone(),
        lower: m.schema.lower.clone(),
        upper: m.schema.upper.clone(),
        scale: m.schema.scale.clone(),
        tasks: Task::ALL.map(Task::name).to_vec(),
        combinations: Combination::all().map(Combination::name).collect(),
        covariance: m.covariance,
        components: components(p.gmm()),
        arbitration: p.arbitration().clone(),
        mimic_coefficients: p.arbitration().coefficients(Gain::ONE, &m.schema.scale),
        objective: "knitro: 0.5 * sum_k (p_robot_k - p_human_k)^2 + gain * sum_i c_i * (R_i - H_i)^2; intent: the first term only; \
                    p_robot_k = prior_k N(R; mean_k, cov_k) / sum_j prior_j N(R; mean_j, cov_j); \
                    p_human_k = prod_{j in k} P(w_j) prod_{j not in k} (1 - P(w_j)); lower <= R <= upper",
        retargeting: retargeting_text(),
        human_components: components(&human.gmm()?),
    })
}

/// How a tracked hand becomes features, in words; the finger part is written by the planner's
/// one finger map.
fn retargeting_text() -> String {
    let fingers = |to: Hand| Hand::Human.finger_map_text(to).unwrap_or_default();
    format!(
        "H = [palm position - scene.object (m), rotation vector of the palm quaternion (rad), fingers]; \
         mico3 fingers = {}; gripper2 = {}; hand5/human = as given",
        fingers(Hand::Mico3),
        fingers(Hand::Gripper2)
    )
}

impl ModelReport {
    /// The text form of `telestudy model show`.
    pub fn render(&self) -> String {
        let mut out = format!(
            "hand {}: features {}\n",
            self.hand.name(),
            self.feature_names.join(", ")
        );
        out.push_str(&format!(
            "lower {:?}\nupper {:?}\nscale {:?}\n",
            self.lower, self.upper, self.scale
        ));
        out.push_str(&format!(
            "gamma {:.4}, weights {:?}\n",
            self.arbitration.gamma, self.arbitration.weights
        ));
        for c in &self.components {
            out.push_str(&format!(
                "{:<22} prior {:.4} mean {:?}\n",
                c.combination, c.prior, c.mean
            ));
        }
        out
    }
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
        let blocks = std::iter::once(None).chain(Task::ALL.map(Some));
        for block in blocks {
            let name = block.map_or("overall", Task::name);
            let f = |d: &Divergence| block.map_or(d.overall, |t| d.per_task[t.index()]);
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
