//! Feature schemas of the hand structures, and retargeting of a tracked human hand into them.
//!
//! Every schema has the same layout: palm position relative to the object (x, y, z in metres,
//! table frame), palm orientation as a rotation vector (axis × angle in radians, table frame;
//! the log map of the unit quaternion, so identity is 0 and the 3-vector is unambiguous for
//! angles below π), then one closure per actuated finger (0 = open … 1 = closed).
//!
//! Bounds (eq. 5): the table is the lower bound of z (the palm stays `PALM_CLEARANCE` above the
//! table, the object standing on it); x and y stay within a box around the object, and the box
//! lies inside the MICO's ~0.7 m reach from its base (see [`Scene`]). Scales make the mimic term
//! dimensionless: a difference of one scale unit costs as much in every feature.

use serde::{Deserialize, Serialize};

/// The hand structures the planner knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum Hand {
    /// The operator's hand: five fingers.
    Human,
    /// Kinova MICO with three fingers: the study's robot.
    Mico3,
    /// A parallel two-finger gripper (one closure).
    Gripper2,
    /// A five-finger robot hand.
    Hand5,
}

impl Hand {
    pub const ALL: [Hand; 4] = [Hand::Human, Hand::Mico3, Hand::Gripper2, Hand::Hand5];

    pub fn name(self) -> &'static str {
        match self {
            Hand::Human => "human",
            Hand::Mico3 => "mico3",
            Hand::Gripper2 => "gripper2",
            Hand::Hand5 => "hand5",
        }
    }

    pub fn parse(s: &str) -> Option<Hand> {
        Hand::ALL.into_iter().find(|h| h.name() == s)
    }

    /// Actuated finger closures in this hand's schema.
    pub fn fingers(self) -> usize {
        match self {
            Hand::Human | Hand::Hand5 => 5,
            Hand::Mico3 => 3,
            Hand::Gripper2 => 1,
        }
    }

    pub fn finger_names(self) -> &'static [&'static str] {
        match self {
            Hand::Human | Hand::Hand5 => &["thumb", "index", "middle", "ring", "little"],
            Hand::Mico3 => &["finger1", "finger2", "finger3"],
            Hand::Gripper2 => &["grip"],
        }
    }

    /// Number of features: 3 position + 3 orientation + fingers.
    pub fn dim(self) -> usize {
        6 + self.fingers()
    }

    /// How the fingers of `self` map onto the fingers of `to` (retargeting): for each finger of
    /// `to`, the fingers of `self` whose closures are averaged. `None` unless `to` has at most
    /// as many fingers. Human or five-finger hand → MICO: thumb → finger 1, mean(index, middle)
    /// → finger 2, mean(ring, little) → finger 3; → gripper: mean(thumb, index), the pinch;
    /// MICO → gripper: finger 1 opposes finger 2, as a pinch; a hand → its own kind: as is.
    /// The one place finger averaging is written: features, projections of models and the
    /// text of `telestudy model show` all come from it.
    pub fn finger_map(self, to: Hand) -> Option<&'static [&'static [usize]]> {
        const SAME5: &[&[usize]] = &[&[0], &[1], &[2], &[3], &[4]];
        const SAME3: &[&[usize]] = &[&[0], &[1], &[2]];
        const FIVE_TO_THREE: &[&[usize]] = &[&[0], &[1, 2], &[3, 4]];
        const PINCH: &[&[usize]] = &[&[0, 1]];
        match (self.fingers(), to.fingers()) {
            (5, 5) => Some(SAME5),
            (3, 3) => Some(SAME3),
            (1, 1) => Some(&[&[0]]),
            (5, 3) => Some(FIVE_TO_THREE),
            (5, 1) | (3, 1) => Some(PINCH),
            _ => None,
        }
    }

    /// Closures of `self`'s fingers mapped onto `to`'s ([`Hand::finger_map`]).
    pub fn map_fingers(self, to: Hand, f: &[f64]) -> Option<Vec<f64>> {
        if f.len() != self.fingers() {
            return None;
        }
        let map = self.finger_map(to)?;
        Some(
            map.iter()
                .map(|src| src[1..].iter().fold(f[src[0]], |a, i| a + f[*i]) / src.len() as f64)
                .collect(),
        )
    }

    /// The retargeting of `self` onto `to` in words, e.g. `[thumb, (index+middle)/2, …]`.
    pub fn finger_map_text(self, to: Hand) -> Option<String> {
        let names = self.finger_names();
        let parts: Vec<String> = self
            .finger_map(to)?
            .iter()
            .map(|src| match src {
                [one] => names[*one].to_string(),
                many => format!(
                    "({})/{}",
                    many.iter().map(|i| names[*i]).collect::<Vec<_>>().join("+"),
                    many.len()
                ),
            })
            .collect();
        Some(format!("[{}]", parts.join(", ")))
    }

    /// Maps a feature vector of `self` into the schema of `to`, which must have no more fingers
    /// (the richer hand is reduced, as retargeting does). `None` if `to` has more fingers.
    pub fn project(self, to: Hand, x: &[f64]) -> Option<Vec<f64>> {
        if x.len() != self.dim() {
            return None;
        }
        let mut out = x[..6].to_vec();
        out.extend(self.map_fingers(to, &x[6..])?);
        Some(out)
    }
}

/// Where things are in the table frame (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The cup's base centre on the table.
    pub object: [f64; 3],
    /// The MICO's base.
    pub robot_base: [f64; 3],
    /// Reach of the arm from its base.
    pub reach: f64,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            object: [0.0, 0.45, 0.0],
            robot_base: [0.0, 0.0, 0.0],
            reach: 0.7,
        }
    }
}

impl Scene {
    /// A usable scene: finite, positive reach, and a non-empty box of palm positions.
    pub fn is_valid(&self) -> bool {
        let finite = self
            .object
            .iter()
            .chain(&self.robot_base)
            .all(|v| v.is_finite())
            && self.reach.is_finite();
        finite && self.reach > 0.0 && {
            let s = Schema::new(Hand::Mico3, self);
            s.lower.iter().zip(&s.upper).all(|(l, u)| l <= u)
        }
    }
}

/// Lowest palm height above the table (the table is z = 0).
pub const PALM_CLEARANCE: f64 = 0.02;

/// Names, bounds and scales of one hand's features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Schema {
    pub hand: Hand,
    pub names: Vec<String>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub scale: Vec<f64>,
}

/// Half-width of the position box around the object, metres.
const BOX_XY: f64 = 0.25;
/// Highest palm position above the table, metres.
const BOX_Z: f64 = 0.40;

impl Schema {
    pub fn new(hand: Hand, scene: &Scene) -> Schema {
        let mut names: Vec<String> = ["x", "y", "z", "rx", "ry", "rz"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        names.extend(hand.finger_names().iter().map(|s| s.to_string()));
        // The box around the object, cut to the part of it inside the reach sphere's bounding
        // box (the driver clamps to the sphere itself).
        let o = scene.object;
        let b = scene.robot_base;
        let lo = |i: usize, half: f64| (o[i] - half).max(b[i] - scene.reach) - o[i];
        let hi = |i: usize, half: f64| (o[i] + half).min(b[i] + scene.reach) - o[i];
        let mut lower = vec![lo(0, BOX_XY), lo(1, BOX_XY), PALM_CLEARANCE - o[2]];
        let mut upper = vec![
            hi(0, BOX_XY),
            hi(1, BOX_XY),
            (BOX_Z - o[2]).min(b[2] + scene.reach - o[2]),
        ];
        let pi = std::f64::consts::PI;
        lower.extend([-pi, -pi, -pi]);
        upper.extend([pi, pi, pi]);
        lower.extend(std::iter::repeat_n(0.0, hand.fingers()));
        upper.extend(std::iter::repeat_n(1.0, hand.fingers()));
        let mut scale = vec![0.05, 0.05, 0.05, 0.5, 0.5, 0.5];
        scale.extend(std::iter::repeat_n(0.25, hand.fingers()));
        Schema {
            hand,
            names,
            lower,
            upper,
            scale,
        }
    }

    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// The point of the box nearest to `x` (eq. 6 under eq. 5).
    pub fn clip(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(v, (l, u))| {
                if v.is_nan() {
                    0.5 * (l + u)
                } else {
                    v.clamp(*l, *u)
                }
            })
            .collect()
    }

    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.lower.iter().zip(&self.upper))
                .all(|(v, (l, u))| *l <= *v && *v <= *u)
    }
}

/// Why a hand sample is refused: the planner never plans on invalid input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampleError {
    #[error("{what} is not finite")]
    NotFinite { what: &'static str },
    #[error("orientation quaternion has norm {norm}, not 1 (tolerance 1e-3)")]
    NotUnit { norm: f64 },
    #[error("finger closure {index} is {value}, outside [0, 1]")]
    Closure { index: usize, value: f64 },
    #[error("palm position {value:.3e} m is more than {MAX_POSITION} m from the table origin")]
    TooFar { value: f64 },
}

/// Largest plausible palm coordinate, metres: anything beyond is a tracking error.
pub const MAX_POSITION: f64 = 10.0;

/// A validated sample of the operator's hand, as `hand_pose_t` carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandSample {
    /// Palm position, metres, table frame.
    pub position: [f64; 3],
    /// Unit quaternion w, x, y, z (normalised).
    pub orientation: [f64; 4],
    /// Thumb, index, middle, ring, little: 0 open … 1 closed.
    pub fingers: [f64; 5],
}

impl HandSample {
    pub fn new(
        position: [f64; 3],
        orientation: [f64; 4],
        fingers: [f64; 5],
    ) -> Result<Self, SampleError> {
        if position.iter().any(|v| !v.is_finite()) {
            return Err(SampleError::NotFinite { what: "position" });
        }
        if let Some(v) = position.iter().find(|v| v.abs() > MAX_POSITION) {
            return Err(SampleError::TooFar { value: *v });
        }
        if orientation.iter().any(|v| !v.is_finite()) {
            return Err(SampleError::NotFinite {
                what: "orientation",
            });
        }
        let norm = orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(SampleError::NotUnit { norm });
        }
        for (index, value) in fingers.iter().enumerate() {
            if !value.is_finite() {
                return Err(SampleError::NotFinite {
                    what: "finger closure",
                });
            }
            if !(0.0..=1.0).contains(value) {
                return Err(SampleError::Closure {
                    index,
                    value: *value,
                });
            }
        }
        let orientation = orientation.map(|v| v / norm);
        Ok(HandSample {
            position,
            orientation,
            fingers,
        })
    }

    /// The sample as features of `hand` (relative to the scene's object).
    pub fn features(&self, hand: Hand, scene: &Scene) -> Vec<f64> {
        let mut x: Vec<f64> = (0..3).map(|i| self.position[i] - scene.object[i]).collect();
        x.extend(quaternion_to_rotvec(self.orientation));
        // Five closures are a human hand's: every hand has at most five fingers.
        x.extend(
            Hand::Human
                .map_fingers(hand, &self.fingers)
                .unwrap_or_default(),
        );
        x
    }
}

/// Log map of a unit quaternion (w, x, y, z): axis × angle with angle in [0, π].
pub fn quaternion_to_rotvec(q: [f64; 4]) -> [f64; 3] {
    // q and -q are the same rotation: take the one with w >= 0 so the angle is at most π.
    let s = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let (w, v) = (s * q[0], [s * q[1], s * q[2], s * q[3]]);
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n < 1e-12 {
        // Small angle: rotvec ≈ 2 v.
        return [2.0 * v[0], 2.0 * v[1], 2.0 * v[2]];
    }
    let angle = 2.0 * n.atan2(w);
    [v[0] / n * angle, v[1] / n * angle, v[2] / n * angle]
}

/// Exp map: rotation vector → unit quaternion (w, x, y, z).
pub fn rotvec_to_quaternion(r: [f64; 3]) -> [f64; 4] {
    let angle = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if angle < 1e-12 {
        return [1.0, 0.5 * r[0], 0.5 * r[1], 0.5 * r[2]];
    }
    let (s, c) = (0.5 * angle).sin_cos();
    [c, r[0] / angle * s, r[1] / angle * s, r[2] / angle * s]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotvec_round_trips() {
        for r in [
            [0.0, 0.0, 0.0],
            [0.3, -0.2, 1.0],
            [0.0, 3.0, 0.0],
            [1e-9, 0.0, 0.0],
        ] {
            let back = quaternion_to_rotvec(rotvec_to_quaternion(r));
            for i in 0..3 {
                assert!((back[i] - r[i]).abs() < 1e-9, "{r:?} -> {back:?}");
            }
        }
        // -q is the same rotation.
        let q = rotvec_to_quaternion([0.1, 0.2, 0.3]);
        let back = quaternion_to_rotvec(q.map(|v| -v));
        assert!((back[2] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn samples_are_validated() {
        let ok = HandSample::new([0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.5; 5]).unwrap();
        assert_eq!(ok.features(Hand::Mico3, &Scene::default()).len(), 9);
        assert!(matches!(
            HandSample::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.5; 5]),
            Err(SampleError::NotFinite { .. })
        ));
        assert!(matches!(
            HandSample::new([0.0; 3], [2.0, 0.0, 0.0, 0.0], [0.5; 5]),
            Err(SampleError::NotUnit { .. })
        ));
        assert!(matches!(
            HandSample::new([0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.5, 1.5, 0.0, 0.0, 0.0]),
            Err(SampleError::Closure { index: 1, .. })
        ));
    }

    #[test]
    fn retargeting_and_projection_agree() {
        let s = HandSample::new(
            [0.1, 0.5, 0.1],
            rotvec_to_quaternion([0.0, 1.0, 0.0]),
            [0.1, 0.2, 0.4, 0.6, 0.8],
        )
        .unwrap();
        let scene = Scene::default();
        let human = s.features(Hand::Human, &scene);
        for to in [Hand::Mico3, Hand::Gripper2, Hand::Hand5] {
            assert_eq!(
                Hand::Human.project(to, &human).unwrap(),
                s.features(to, &scene)
            );
        }
        assert_eq!(
            s.features(Hand::Mico3, &scene)[6..],
            [0.1, 0.30000000000000004, 0.7]
        );
        assert!(Hand::Mico3
            .project(Hand::Human, &s.features(Hand::Mico3, &scene))
            .is_none());
    }

    #[test]
    fn bounds_hold_the_table_and_the_reach() {
        let scene = Scene::default();
        let s = Schema::new(Hand::Mico3, &scene);
        assert_eq!(s.dim(), 9);
        assert_eq!(s.lower[2], PALM_CLEARANCE);
        // Every corner of the position box is within the reach box of the base.
        for i in 0..3 {
            assert!(s.upper[i] + scene.object[i] <= scene.robot_base[i] + scene.reach + 1e-12);
            assert!(s.lower[i] + scene.object[i] >= scene.robot_base[i] - scene.reach - 1e-12);
        }
        let c = s.clip(&[9.0, -9.0, -1.0, 4.0, -4.0, 0.0, 2.0, -1.0, f64::NAN]);
        assert!(s.contains(&c));
    }
}
