//! Grasp models for the CLI and the nodes: the shipped demonstrations, fitting, and model
//! files (checked on loading).

use std::io::Write;
use std::path::{Path, PathBuf};

use planner::gmm::{Covariance, FitOptions};
use planner::{Demos, GraspModel, Hand, ModelError, Planner, Scene};

/// The demonstration sets shipped with telestudy: `telestudy model demos --seed 1
/// --per-combination 100` for each hand (a test checks they are exactly that).
pub const SHIPPED_SEED: u64 = 1;
pub const SHIPPED_PER_COMBINATION: usize = 100;

pub fn shipped_demos(hand: Hand) -> &'static str {
    match hand {
        Hand::Human => include_str!("../../../data/demos/human.csv"),
        Hand::Mico3 => include_str!("../../../data/demos/mico3.csv"),
        Hand::Gripper2 => include_str!("../../../data/demos/gripper2.csv"),
        Hand::Hand5 => include_str!("../../../data/demos/hand5.csv"),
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
    let demos = rig::demonstrator::generate(hand, &scene, seed, per_combination);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_demos_are_the_seeded_generator_output() {
        let scene = Scene::default();
        for hand in Hand::ALL {
            let d =
                rig::demonstrator::generate(hand, &scene, SHIPPED_SEED, SHIPPED_PER_COMBINATION);
            assert_eq!(
                d.to_csv(&planner::Schema::new(hand, &scene)),
                shipped_demos(hand),
                "{hand:?}"
            );
        }
    }
}
