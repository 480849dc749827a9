//! Arbitration between the mimic and the intent terms (eq. 7–9), and the per-operator gain.

use serde::{Deserialize, Serialize};

use crate::divergence::Divergence;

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
    pub fn coefficients(&self, gain: Gain, scale: &[f64]) -> Vec<f64> {
        let gain = gain.get();
        self.weights
            .iter()
            .zip(scale)
            .map(|(w, s)| gain * self.gamma_weight * w / (s * s))
            .collect()
    }
}

/// Largest accepted arbitration gain (beyond it the mimic term is Mimic in all but name).
pub const MAX_GAIN: f64 = 1e6;

/// The per-operator arbitration gain α on the mimic term of eq. 7 (1 = as fitted): finite and
/// within [0, [`MAX_GAIN`]], checked once where it enters (CLI, protocol, `trial_control_t`).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Gain(f64);

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("arbitration gain {0} must be a number within [0, {MAX_GAIN}]")]
pub struct GainError(pub f64);

impl Gain {
    /// The mimic term as the divergences weigh it.
    pub const ONE: Gain = Gain(1.0);

    pub fn new(g: f64) -> Result<Gain, GainError> {
        if (0.0..=MAX_GAIN).contains(&g) {
            Ok(Gain(g))
        } else {
            Err(GainError(g))
        }
    }

    pub fn get(self) -> f64 {
        self.0
    }
}

impl Default for Gain {
    fn default() -> Self {
        Gain::ONE
    }
}

impl TryFrom<f64> for Gain {
    type Error = GainError;
    fn try_from(g: f64) -> Result<Self, Self::Error> {
        Gain::new(g)
    }
}

impl From<Gain> for f64 {
    fn from(g: Gain) -> f64 {
        g.0
    }
}

impl std::str::FromStr for Gain {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
        Gain::new(v).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_are_checked_once() {
        assert_eq!(Gain::new(2.5).unwrap().get(), 2.5);
        assert!(Gain::new(0.0).is_ok() && Gain::new(MAX_GAIN).is_ok());
        for bad in [-0.1, f64::NAN, f64::INFINITY, 2.0 * MAX_GAIN] {
            assert!(Gain::new(bad).is_err(), "{bad}");
        }
        assert!("x".parse::<Gain>().is_err() && "-1".parse::<Gain>().is_err());
        assert_eq!("0.5".parse::<Gain>().unwrap(), Gain::new(0.5).unwrap());
    }
}
