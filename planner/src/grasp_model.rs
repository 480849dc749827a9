//! A fitted grasp model of one hand (eq. 2–3), as stored in `model.json`, and its checks.

use serde::{Deserialize, Serialize};

use crate::demonstrations::Demos;
use crate::gmm::{Component, Covariance, FitOptions, Gmm, GmmError};
use crate::model_error::ModelError;
use crate::schema::{Hand, Scene, Schema};
use crate::task::COMBINATIONS;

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
        let labels: Vec<usize> = demos.combinations.iter().map(|k| k.index()).collect();
        let gmm = Gmm::fit(&demos.features, &labels, COMBINATIONS, &schema.scale, opts)?;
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
