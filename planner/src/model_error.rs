//! Why a grasp model, its demonstrations or a planner built on them is refused
//! ([`ModelError`]): the one error of the demonstrations, the models, their divergences and
//! the planner.

use crate::gmm::GmmError;

/// Why a model, its demonstrations or a planner built on them is refused.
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
