//! Demonstrated grasps of one hand (the data a grasp model is fitted to) and their CSV form.

use crate::model_error::ModelError;
use crate::schema::{Hand, Scene, Schema};
use crate::task::{Combination, Task};

/// Demonstrated grasps of one hand: features in its schema, and the combination each satisfies.
#[derive(Debug, Clone, PartialEq)]
pub struct Demos {
    pub hand: Hand,
    pub features: Vec<Vec<f64>>,
    pub combinations: Vec<Combination>,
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
            out.push_str(&k.name());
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
            let k = Combination::parse(fields[d]).ok_or_else(|| {
                err(
                    i + 1,
                    format!(
                        "`{}` is not a set of tasks ({} or none)",
                        fields[d],
                        Task::ALL.map(Task::name).join(", ")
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

/// Synthetic demonstrations for tests and benchmarks: one cluster per combination, spread
/// over the box, from a seeded LCG. Not the simulated world's ground truth (the rig owns that).
/// Public only for the benchmarks (through `planner::bench`).
#[doc(hidden)]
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
    for k in Combination::all() {
        for _ in 0..per_combination {
            let x: Vec<f64> = (0..schema.dim())
                .map(|i| {
                    let mid = 0.5 * (schema.lower[i] + schema.upper[i]);
                    mid + 0.3 * (k.index() as f64 - 3.5) * schema.scale[i]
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

    #[test]
    fn csv_round_trips_and_errors_name_the_line() {
        let d = synthetic_demos(Hand::Mico3, 3, 40);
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
    }
}
