//! Probabilities and the intent descriptor over task combinations (paper, eq. 1).

/// A probability: a finite number in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Probability(f64);

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{0} is not a probability (must be finite and within [0, 1])")]
pub struct ProbabilityError(pub f64);

impl Probability {
    pub const ZERO: Probability = Probability(0.0);

    pub fn new(p: f64) -> Result<Self, ProbabilityError> {
        if p.is_finite() && (0.0..=1.0).contains(&p) {
            Ok(Probability(p))
        } else {
            Err(ProbabilityError(p))
        }
    }

    pub fn get(self) -> f64 {
        self.0
    }

    pub fn complement(self) -> Self {
        Probability(1.0 - self.0)
    }
}

impl TryFrom<f64> for Probability {
    type Error = ProbabilityError;
    fn try_from(p: f64) -> Result<Self, Self::Error> {
        Probability::new(p)
    }
}

/// Eq. 1: from independent per-task probabilities P(w_j), the probability of each of the 2^m
/// task combinations. Index k is a bitmask: bit j set means task j is part of combination k
/// (so with tasks use, transfer, handover: k = 1 is "use only", k = 7 all three, k = 0 none).
/// The entries sum to 1.
pub fn descriptor(tasks: &[Probability]) -> Vec<f64> {
    (0..1usize << tasks.len())
        .map(|k| {
            tasks
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    if k & (1 << j) != 0 {
                        p.get()
                    } else {
                        p.complement().get()
                    }
                })
                .product()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probs(v: &[f64]) -> Vec<Probability> {
        v.iter().map(|p| Probability::new(*p).unwrap()).collect()
    }

    #[test]
    fn the_papers_worked_example() {
        // Paper, Methods B: P(w) = [0.8, 0.3, 0.78] gives P1 = 0.1232 and P7 = 0.1872.
        let d = descriptor(&probs(&[0.8, 0.3, 0.78]));
        assert_eq!(d.len(), 8);
        assert!((d[1] - 0.1232).abs() < 1e-12, "{}", d[1]);
        assert!((d[7] - 0.1872).abs() < 1e-12, "{}", d[7]);
        assert!((d.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn probabilities_are_checked() {
        for bad in [f64::NAN, -0.1, 1.0001, f64::INFINITY] {
            assert!(Probability::new(bad).is_err());
        }
        assert_eq!(Probability::new(1.0).unwrap().complement().get(), 0.0);
        assert_eq!(descriptor(&[]), vec![1.0]);
    }
}
