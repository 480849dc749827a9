//! The camera seam (`telestudy node tracker --source landmarks`): MediaPipe-Hands-style
//! landmarks as JSON lines on stdin become `hand_pose_t`. One line per camera frame:
//!
//! ```json
//! {"utime": 1700000000000000, "handedness": "Right", "score": 0.97,
//!  "landmarks": [[x, y, z], ... 21 points, metres, table frame],
//!  "palm_position": [x, y, z]}
//! ```
//!
//! `utime` (the camera's timestamp) and `palm_position` (the depth camera's palm centre) are
//! optional; `"landmarks": null` means the hand is not in view (a `tracking = false` sample).
//! Landmark indices are MediaPipe's: 0 wrist; thumb 1–4; index 5–8; middle 9–12; ring 13–16;
//! little 17–20 (MCP, PIP, DIP, tip for the fingers).
//!
//! - Palm position: `palm_position` if given, else the mean of the wrist and the four MCPs.
//! - Orientation: x = index MCP − little MCP (toward the thumb side), y = middle MCP − wrist
//!   made orthogonal to x, z = x × y, the palm normal. A left hand is the mirror image, so
//!   its x × y leaves the back of the hand: for it x and z are negated (a half turn about y,
//!   so the frame stays right-handed). Then z leaves the palm for both hands, and a left hand
//!   in the mirror posture of a right hand gets the same orientation.
//! - Closures: per finger, the flexion (π minus the joint angle) summed over its joints (MCP,
//!   PIP, DIP; the thumb's MCP and IP), divided by the flexion of a full fist
//!   ([`FIST_FINGER`], [`FIST_THUMB`]), clamped to 0 … 1.

use std::sync::mpsc::{Receiver, TryRecvError};

use lcmtypes::channels;
use lcmtypes::telestudy::HandPoseT;
use serde::Deserialize;

use crate::node_core::NodeCore;
use crate::role::Role;

use crate::bus::Node;
use crate::geometry::{cross, dot3, norm3, quat_from_columns, rotate, scale3, sub3, Quat};
use crate::outbox::Outbox;

/// Summed flexion of a finger in a full fist: MCP 90°, PIP 110°, DIP 80° (radians).
pub const FIST_FINGER: f64 = 280.0 * std::f64::consts::PI / 180.0;
/// Summed flexion of a closed thumb: MCP 60°, IP 80°.
pub const FIST_THUMB: f64 = 140.0 * std::f64::consts::PI / 180.0;

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Frame {
    pub utime: Option<i64>,
    pub handedness: Option<String>,
    pub score: Option<f64>,
    pub landmarks: Option<Vec<[f64; 3]>>,
    pub palm_position: Option<[f64; 3]>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LandmarkError {
    #[error("not a landmarks line: {0}")]
    Json(String),
    #[error("{0} landmarks, expected 21")]
    Count(usize),
    #[error("a landmark or the palm position is not finite or farther than 10 m")]
    NotFinite,
    #[error("handedness must be \"Left\" or \"Right\", not {0:?}")]
    Handedness(String),
    #[error("degenerate palm: wrist and MCP landmarks do not span a plane")]
    Degenerate,
}

/// The hand as the tracker publishes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: Quat,
    /// Thumb, index, middle, ring, little; 0 open … 1 closed.
    pub fingers: [f64; 5],
}

fn flexion(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let (u, v) = (sub3(b, a), sub3(c, b));
    let (nu, nv) = (norm3(u), norm3(v));
    if nu < 1e-9 || nv < 1e-9 {
        return 0.0;
    }
    // Angle between the bone directions: 0 when the joint is straight.
    (dot3(u, v) / (nu * nv)).clamp(-1.0, 1.0).acos()
}

/// The pose of one frame's landmarks.
pub fn pose(frame: &Frame) -> Result<Option<Pose>, LandmarkError> {
    let Some(l) = &frame.landmarks else {
        return Ok(None);
    };
    if l.len() != 21 {
        return Err(LandmarkError::Count(l.len()));
    }
    // Finite and within 10 m of the table frame's origin (as the planner requires), so no
    // norm below overflows into NaN.
    let sane = |v: &f64| v.is_finite() && v.abs() <= planner::schema::MAX_POSITION;
    let finite =
        l.iter().flatten().all(sane) && frame.palm_position.is_none_or(|p| p.iter().all(sane));
    if !finite {
        return Err(LandmarkError::NotFinite);
    }
    let left = match frame.handedness.as_deref() {
        None | Some("Right") => false,
        Some("Left") => true,
        Some(other) => return Err(LandmarkError::Handedness(other.to_string())),
    };
    let position = frame.palm_position.unwrap_or_else(|| {
        let pts = [0, 5, 9, 13, 17];
        std::array::from_fn(|i| pts.iter().map(|k| l[*k][i]).sum::<f64>() / pts.len() as f64)
    });
    let across = sub3(l[5], l[17]);
    let along = sub3(l[9], l[0]);
    let nx = norm3(across);
    if nx < 1e-6 {
        return Err(LandmarkError::Degenerate);
    }
    let mut x = scale3(across, 1.0 / nx);
    let y_raw = sub3(along, scale3(x, dot3(along, x)));
    let ny = norm3(y_raw);
    if ny < 1e-6 {
        return Err(LandmarkError::Degenerate);
    }
    let y = scale3(y_raw, 1.0 / ny);
    let mut z = cross(x, y);
    if left {
        x = scale3(x, -1.0);
        z = scale3(z, -1.0);
    }
    let orientation = quat_from_columns(x, y, z).ok_or(LandmarkError::Degenerate)?;
    let thumb = flexion(l[1], l[2], l[3]) + flexion(l[2], l[3], l[4]);
    let finger = |k: usize| {
        flexion(l[0], l[k], l[k + 1])
            + flexion(l[k], l[k + 1], l[k + 2])
            + flexion(l[k + 1], l[k + 2], l[k + 3])
    };
    let fingers = [
        (thumb / FIST_THUMB).clamp(0.0, 1.0),
        (finger(5) / FIST_FINGER).clamp(0.0, 1.0),
        (finger(9) / FIST_FINGER).clamp(0.0, 1.0),
        (finger(13) / FIST_FINGER).clamp(0.0, 1.0),
        (finger(17) / FIST_FINGER).clamp(0.0, 1.0),
    ];
    Ok(Some(Pose {
        position,
        orientation,
        fingers,
    }))
}

/// Parses one line.
pub fn parse(line: &str) -> Result<Frame, LandmarkError> {
    serde_json::from_str(line).map_err(|e| LandmarkError::Json(e.to_string()))
}

/// Lines handed over by a reader thread (stdin, the camera bridge), counted as they are
/// taken; the end of the input is remembered.
pub struct LineInput {
    lines: Receiver<String>,
    /// Lines taken so far (the number of the last one).
    pub line_no: u64,
    /// The input has ended.
    pub ended: bool,
}

impl LineInput {
    pub fn new(lines: Receiver<String>) -> LineInput {
        LineInput {
            lines,
            line_no: 0,
            ended: false,
        }
    }

    /// The next line that is not blank, each line counted as received by `core`; `None`
    /// when no line is waiting, or the input has ended (`ended`).
    pub fn next(&mut self, core: &mut NodeCore) -> Option<String> {
        loop {
            match self.lines.try_recv() {
                Ok(line) => {
                    self.line_no += 1;
                    core.received();
                    if !line.trim().is_empty() {
                        return Some(line);
                    }
                }
                Err(TryRecvError::Empty) => return None,
                Err(TryRecvError::Disconnected) => {
                    self.ended = true;
                    return None;
                }
            }
        }
    }
}

/// The tracker fed by landmark lines (read on another thread, handed over by `lines`). A line
/// that is not valid is counted as rejected and reported on stderr with its number; the
/// tracker goes on. At the end of the input the node is finished.
pub struct LandmarksTracker {
    input: LineInput,
    seq: i64,
    core: NodeCore,
    next_poll: i64,
}

/// How often the tracker looks for new lines, µs (a camera frame is 33 ms at 30 Hz).
const POLL: i64 = 2_000;

impl LandmarksTracker {
    pub fn new(lines: Receiver<String>, now: i64) -> LandmarksTracker {
        LandmarksTracker {
            input: LineInput::new(lines),
            seq: 0,
            core: NodeCore::new(Role::Tracker.name(), now, std::time::Duration::from_secs(1)),
            next_poll: now,
        }
    }

    /// The sample for one line, `Err` (with the reason) for a line that is not valid.
    pub fn sample(&mut self, line: &str, now: i64) -> Result<HandPoseT, LandmarkError> {
        let frame = parse(line)?;
        let p = pose(&frame)?;
        self.seq += 1;
        let confidence = frame
            .score
            .filter(|s| s.is_finite())
            .unwrap_or(1.0)
            .clamp(0.0, 1.0);
        Ok(match p {
            Some(p) => HandPoseT {
                utime: frame.utime.unwrap_or(now),
                seq: self.seq,
                tracking: true,
                confidence: confidence as f32,
                position: p.position.to_vec(),
                orientation: p.orientation.to_vec(),
                fingers: p.fingers.map(|f| f as f32).to_vec(),
                lost: HandPoseT::LOST_NONE,
            },
            None => HandPoseT {
                utime: frame.utime.unwrap_or(now),
                seq: self.seq,
                tracking: false,
                confidence: 0.0,
                position: vec![0.0; 3],
                orientation: vec![1.0, 0.0, 0.0, 0.0],
                fingers: vec![0.0; 5],
                lost: HandPoseT::LOST_NO_HAND,
            },
        })
    }
}

impl Node for LandmarksTracker {
    fn core(&self) -> &NodeCore {
        &self.core
    }

    fn core_mut(&mut self) -> &mut NodeCore {
        &mut self.core
    }

    fn channels(&self) -> Vec<&'static str> {
        Vec::new()
    }

    fn on_message(&mut self, _channel: &str, _data: &[u8], _now: i64, _out: &mut Outbox) {}

    fn next_wake(&self) -> i64 {
        self.next_poll.min(self.core.next_beat())
    }

    fn on_wake(&mut self, now: i64, out: &mut Outbox) {
        // One sample per wake-up, then straight back: each is stamped with the time it is
        // made, not the time a backlog began.
        let mut more = false;
        while let Some(line) = self.input.next(&mut self.core) {
            match self.sample(&line, now) {
                Ok(m) => {
                    out.publish(channels::HAND_POSE, &m);
                    more = true;
                    break;
                }
                Err(e) => {
                    self.core.rejected();
                    eprintln!("tracker: line {}: {e}", self.input.line_no);
                }
            }
        }
        self.next_poll = if more { now } else { now + POLL };
        let lines = self.input.line_no;
        self.core.beat_if_due(now, out, |c| {
            format!("source=landmarks lines={lines} rejected={}", c.rejected)
        });
    }

    fn finished(&self) -> bool {
        self.input.ended
    }
}

/// A model hand's 21 landmarks (for tests and synthetic clips): a right hand in its own frame (x toward the thumb side, y toward the fingers, z out of
/// the palm), each finger bent by `bend` radians at each of its joints, then rotated by `q`
/// and moved to `at`.
pub fn model_hand(q: Quat, at: [f64; 3], bend: f64, left: bool) -> Vec<[f64; 3]> {
    let mut pts = vec![[0.0; 3]; 21];
    // MCPs across the palm, 8 cm from the wrist; thumb from the side.
    let mcp_x = [0.03, 0.01, -0.01, -0.03];
    for (f, x) in mcp_x.iter().enumerate() {
        let base = 5 + 4 * f;
        let mut p = [*x, 0.08, 0.0];
        pts[base] = p;
        // Straight, a finger goes on along its metacarpal (wrist → MCP); it curls toward
        // the palm side (+z) by `bend` at each joint.
        let m = scale3(p, 1.0 / norm3(p));
        for j in 1..4 {
            let a = bend * j as f64;
            let dir = [m[0] * a.cos(), m[1] * a.cos(), a.sin()];
            p = [
                p[0] + 0.03 * dir[0],
                p[1] + 0.03 * dir[1],
                p[2] + 0.03 * dir[2],
            ];
            pts[base + j] = p;
        }
    }
    pts[1] = [0.03, 0.02, 0.0];
    let mut p = [0.05, 0.04, 0.0];
    pts[2] = p;
    for (j, slot) in pts.iter_mut().enumerate().take(5).skip(3) {
        let a = bend * (j - 2) as f64;
        let d = [a.cos() * 0.7, 0.7, a.sin()];
        p = [
            p[0] + 0.025 * d[0],
            p[1] + 0.025 * d[1],
            p[2] + 0.025 * d[2],
        ];
        *slot = p;
    }
    pts.iter()
        .map(|v| {
            // A left hand is the mirror image across the palm's y–z plane.
            let v = if left { [-v[0], v[1], v[2]] } else { *v };
            let r = rotate(q, v);
            [r[0] + at[0], r[1] + at[1], r[2] + at[2]]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::model_hand as hand;
    use super::*;
    use crate::geometry::{angle_between, rotate};

    fn frame(l: Vec<[f64; 3]>, handedness: &str) -> Frame {
        Frame {
            utime: Some(5),
            handedness: Some(handedness.into()),
            score: Some(0.9),
            landmarks: Some(l),
            palm_position: None,
        }
    }

    #[test]
    fn an_open_hand_gives_its_frame_and_open_fingers() {
        let q = crate::geometry::normalize([0.8, 0.1, 0.5, -0.2]).unwrap();
        let p = pose(&frame(hand(q, [0.1, 0.4, 0.2], 0.0, false), "Right"))
            .unwrap()
            .unwrap();
        assert!(
            angle_between(p.orientation, q) < 1e-9,
            "{:?}",
            p.orientation
        );
        assert!(p.fingers.iter().all(|f| *f < 1e-6), "{:?}", p.fingers);
        // Mean of the wrist and MCPs: 4 cm up the palm from the wrist.
        let want = rotate(q, [0.0, 0.064, 0.0]);
        assert!((0..3).all(|i| (p.position[i] - (want[i] + [0.1, 0.4, 0.2][i])).abs() < 1e-9));
    }

    #[test]
    fn a_fist_closes_every_finger_and_a_left_hand_has_the_same_frame() {
        let q = [1.0, 0.0, 0.0, 0.0];
        // 90° per joint: 270° of the fist's 280°.
        let p = pose(&frame(
            hand(q, [0.0; 3], std::f64::consts::FRAC_PI_2, false),
            "Right",
        ))
        .unwrap()
        .unwrap();
        for f in &p.fingers[1..] {
            assert!((f - 270.0 / 280.0).abs() < 1e-6, "{:?}", p.fingers);
        }
        assert!(p.fingers[0] > 0.5);
        let half = pose(&frame(hand(q, [0.0; 3], 0.4, false), "Right"))
            .unwrap()
            .unwrap();
        assert!(half.fingers[1] > 0.1 && half.fingers[1] < p.fingers[1]);
        // The mirrored hand, declared left, gets the right hand's orientation (z out of the
        // palm for both); declared right, its normal would leave the back of the hand.
        let mirrored = hand(q, [0.0; 3], 0.0, true);
        let l = pose(&frame(mirrored.clone(), "Left")).unwrap().unwrap();
        let r = pose(&frame(hand(q, [0.0; 3], 0.0, false), "Right"))
            .unwrap()
            .unwrap();
        assert!(angle_between(l.orientation, r.orientation) < 1e-9);
        let wrong = pose(&frame(mirrored, "Right")).unwrap().unwrap();
        let z = rotate(wrong.orientation, [0.0, 0.0, 1.0]);
        assert!((z[2] + 1.0).abs() < 1e-9, "{z:?}");
        assert!(l.fingers.iter().all(|f| *f < 1e-6), "{:?}", l.fingers);
    }

    #[test]
    fn bad_lines_are_errors_and_a_missing_hand_is_not_tracking() {
        let (_tx, rx) = std::sync::mpsc::channel();
        let mut t = LandmarksTracker::new(rx, 0);
        assert!(matches!(
            t.sample("not json", 0),
            Err(LandmarkError::Json(_))
        ));
        assert!(matches!(
            t.sample(r#"{"landmarks": [[0,0,0]]}"#, 0),
            Err(LandmarkError::Count(1))
        ));
        let flat = serde_json::to_string(&vec![[0.0, 0.0, 0.0]; 21]).unwrap();
        let line = format!(r#"{{"landmarks": {flat}}}"#);
        assert_eq!(t.sample(&line, 0), Err(LandmarkError::Degenerate));
        let line = format!(r#"{{"landmarks": {flat}, "handedness": "Both"}}"#);
        assert!(matches!(
            t.sample(&line, 0),
            Err(LandmarkError::Handedness(_))
        ));
        let far = serde_json::to_string(&vec![[1e300, 0.0, 0.0]; 21]).unwrap();
        let line = format!(r#"{{"landmarks": {far}}}"#);
        assert_eq!(t.sample(&line, 0), Err(LandmarkError::NotFinite));
        let m = t.sample(r#"{"utime": 42, "landmarks": null}"#, 7).unwrap();
        assert!(!m.tracking && m.utime == 42 && m.seq == 1);
        let q = [1.0, 0.0, 0.0, 0.0];
        let line =
            serde_json::json!({"handedness": "Right", "landmarks": hand(q, [0.0; 3], 0.2, false)})
                .to_string();
        let m = t.sample(&line, 9).unwrap();
        assert!(m.tracking && m.utime == 9 && m.seq == 2);
        let n: f64 = m.orientation.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-9);
        // What the planner node requires of a sample holds.
        assert!(m.fingers.iter().all(|f| (0.0..=1.0).contains(f)));
    }
}
