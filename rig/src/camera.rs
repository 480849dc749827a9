//! The depth camera's tracker (`telestudy node tracker --source camera`): lines from the
//! camera bridge (`scripts/camera_bridge.py`, sensor I/O only) become `hand_pose_t`. All the
//! geometry is here and in [`crate::depth`], [`crate::calibration`], [`crate::landmarks`].
//!
//! The bridge writes one JSON object per line:
//!
//! ```json
//! {"type": "intrinsics", "width": 640, "height": 480, "fx": 615.2, "fy": 615.7,
//!  "cx": 321.4, "cy": 238.9, "depth_scale": 0.001, "coeffs": [0, 0, 0, 0, 0]}
//! {"type": "frame", "frame": 17, "capture_utime": 1700000000000000,
//!  "hand": {"label": "Left", "score": 0.97, "pixels": [[u, v], ... 21],
//!           "world": [[x, y, z], ... 21]},
//!  "depth": {"x0": 300, "y0": 200, "width": 80, "height": 90, "data": [612, 0, ...]}}
//! ```
//!
//! `hand` is null when MediaPipe found none; `depth` is the aligned depth image's crop around
//! the palm (raw units, row-major), null when the frame had no depth. `label` is MediaPipe's,
//! which assumes a mirrored (selfie) image: a depth camera's image is not mirrored, so the
//! label is swapped here. `world` is MediaPipe's metric hand-centred landmarks in the camera's
//! axes; `capture_utime` is the sensor's timestamp on the host clock (a recorded input's frame
//! is stamped when the bridge reads it, so that it is fresh to the planner).
//!
//! Per frame: the palm pixel is the mean of the wrist's and the four MCPs' pixels; its depth
//! is [`crate::depth::palm_depth`] (a robust plane) of the crop's samples within a disc of radius
//! [`PATCH_RADIUS`] × (wrist to middle-MCP pixel distance); that pixel deprojected at that
//! depth and moved into the table frame is the palm position (the palm's visible surface).
//! The world landmarks, turned into the table frame, give the orientation and closures
//! ([`crate::landmarks::pose`]). A sample that cannot be made is published as not tracking,
//! with its reason in `lost` (and on stderr), never as a made-up position.

use std::sync::mpsc::Receiver;

use lcmtypes::channels;
use lcmtypes::telestudy::HandPoseT;
use serde::Deserialize;

use crate::bus::Node;
use crate::calibration::Rigid;
use crate::depth::{palm_depth, DepthCrop, DepthError, Intrinsics};
use crate::landmarks::{self, LandmarkError, LineInput};
use crate::node_core::NodeCore;
use crate::outbox::Outbox;
use crate::role::Role;

/// The palm patch's radius, as a share of the wrist-to-middle-MCP distance in pixels (the
/// palm's width is about half its length: the disc stays on the palm).
pub const PATCH_RADIUS: f64 = 0.25;
/// No frame from the bridge for this long: the tracker says so (`LOST_STALE`), µs.
pub const STALE_AFTER: i64 = 300_000;
/// How often the tracker prints and publishes its numbers, µs.
pub const REPORT_EVERY: i64 = 5_000_000;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum BridgeLine {
    Intrinsics(IntrinsicsLine),
    Frame {
        frame: u64,
        capture_utime: i64,
        hand: Option<BridgeHand>,
        depth: Option<DepthCrop>,
    },
    /// What the ArUco detector saw in one frame (`bridge detect`, for calibration).
    Markers(crate::calibration::MarkerFrame),
}

/// The camera's model as the bridge reads it (RealSense's `rs2_intrinsics`, the folder's
/// `intrinsics.json`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct IntrinsicsLine {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub depth_scale: f64,
    #[serde(default)]
    pub coeffs: Vec<f64>,
}

impl IntrinsicsLine {
    /// The checked model (see [`Intrinsics::new`]).
    pub fn check(&self) -> Result<Intrinsics, DepthError> {
        Intrinsics::new(
            (self.width, self.height),
            (self.fx, self.fy),
            (self.cx, self.cy),
            self.depth_scale,
            &self.coeffs,
        )
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct BridgeHand {
    pub label: String,
    pub score: f64,
    pub pixels: Vec<[f64; 2]>,
    pub world: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BridgeError {
    #[error("not a bridge line: {0}")]
    Json(String),
    #[error("a frame before the camera's intrinsics")]
    NoIntrinsics,
    #[error("{0}")]
    Intrinsics(DepthError),
    #[error("depth crop of {width}x{height} has {len} samples")]
    Crop { width: u32, height: u32, len: usize },
}

/// Why a frame gave no hand: the `lost` code and its explanation.
#[derive(Debug, Clone, PartialEq)]
pub struct Lost {
    pub code: i8,
    pub reason: String,
}

impl Lost {
    fn new(code: i8, reason: impl Into<String>) -> Lost {
        Lost {
            code,
            reason: reason.into(),
        }
    }
}

impl From<DepthError> for Lost {
    fn from(e: DepthError) -> Lost {
        let code = match e {
            DepthError::Scattered { .. } | DepthError::EdgeOn => HandPoseT::LOST_BAD_DEPTH,
            DepthError::OutsideImage(..) | DepthError::Intrinsics(_) => HandPoseT::LOST_BAD_HAND,
            DepthError::NoSamples | DepthError::TooFewValid { .. } => HandPoseT::LOST_NO_DEPTH,
        };
        Lost::new(code, e.to_string())
    }
}

impl From<LandmarkError> for Lost {
    fn from(e: LandmarkError) -> Lost {
        Lost::new(HandPoseT::LOST_BAD_HAND, e.to_string())
    }
}

/// The name of a `lost` code, as the `hand_samples` view spells it.
pub fn lost_name(code: i8) -> &'static str {
    match code {
        HandPoseT::LOST_NONE => "none",
        HandPoseT::LOST_NO_HAND => "no_hand",
        HandPoseT::LOST_NO_DEPTH => "no_depth",
        HandPoseT::LOST_BAD_DEPTH => "bad_depth",
        HandPoseT::LOST_BAD_HAND => "bad_hand",
        HandPoseT::LOST_STALE => "stale",
        _ => "other",
    }
}

/// The hand of one frame in the table frame.
pub fn locate(
    k: &Intrinsics,
    camera_to_table: &Rigid,
    hand: &BridgeHand,
    depth: Option<&DepthCrop>,
) -> Result<landmarks::Pose, Lost> {
    if hand.pixels.len() != 21 || hand.world.len() != 21 {
        return Err(LandmarkError::Count(hand.pixels.len().min(hand.world.len())).into());
    }
    // MediaPipe's label assumes a mirrored image; the camera's is not.
    let handedness = match hand.label.as_str() {
        "Left" => "Right",
        "Right" => "Left",
        other => return Err(LandmarkError::Handedness(other.to_string()).into()),
    };
    let px = &hand.pixels;
    if px.iter().flatten().any(|v| !v.is_finite()) {
        return Err(LandmarkError::NotFinite.into());
    }
    let palm_idx = [0, 5, 9, 13, 17];
    let centre = |i: usize| palm_idx.iter().map(|k| px[*k][i]).sum::<f64>() / 5.0;
    let (u, v) = (centre(0), centre(1));
    let Some(d) = depth else {
        return Err(Lost::new(
            HandPoseT::LOST_NO_DEPTH,
            "no depth frame with this colour frame",
        ));
    };
    if !(0.0..f64::from(k.width)).contains(&u) || !(0.0..f64::from(k.height)).contains(&v) {
        return Err(DepthError::OutsideImage(u, v, k.width, k.height).into());
    }
    let (w, h) = (d.width as usize, d.height as usize);
    let length = ((px[9][0] - px[0][0]).powi(2) + (px[9][1] - px[0][1]).powi(2)).sqrt();
    let r = (PATCH_RADIUS * length).max(2.0);
    let mut patch = Vec::new();
    for (i, s) in d.data.iter().enumerate().take(w * h) {
        let (x, y) = (
            f64::from(d.x0) + (i % w) as f64,
            f64::from(d.y0) + (i / w) as f64,
        );
        if (x - u).powi(2) + (y - v).powi(2) <= r * r {
            patch.push(((x, y), *s));
        }
    }
    let z = palm_depth(k, (u, v), &patch)?;
    let palm = camera_to_table.apply(k.deproject((u, v), z)?);
    let frame = landmarks::Frame {
        utime: None,
        handedness: Some(handedness.to_string()),
        score: Some(hand.score),
        landmarks: Some(
            hand.world
                .iter()
                .map(|p| camera_to_table.rotate(*p))
                .collect(),
        ),
        palm_position: Some(palm),
    };
    Ok(landmarks::pose(&frame)?.ok_or(LandmarkError::Count(0))?)
}

/// What the tracker measured over a window: frames, rate, latency (capture → `HAND_POSE`),
/// lost frames by reason. A report window keeps its latencies (for the median: 5 s of
/// frames); the run's totals keep only their sum and maximum, so that an hour's session does
/// not grow the tracker.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Window {
    pub frames: u64,
    pub lost: [u64; 6],
    pub latencies_us: Vec<i64>,
    /// Keep every latency (a report window) or only their sum and maximum (the totals).
    pub keep: bool,
    pub latency_sum_us: i64,
    pub latency_max_us: Option<i64>,
    pub started: Option<i64>,
}

impl Window {
    /// A report window (latencies kept for their median).
    pub fn report() -> Window {
        Window {
            keep: true,
            ..Window::default()
        }
    }

    pub fn add(&mut self, now: i64, capture: i64, lost: i8) {
        self.started.get_or_insert(now);
        self.frames += 1;
        if let Some(c) = self.lost.get_mut(lost as usize) {
            if lost != HandPoseT::LOST_NONE {
                *c += 1;
            }
        }
        let latency = now.saturating_sub(capture);
        self.latency_sum_us = self.latency_sum_us.saturating_add(latency);
        self.latency_max_us = Some(self.latency_max_us.map_or(latency, |m| m.max(latency)));
        if self.keep {
            self.latencies_us.push(latency);
        }
    }

    /// One line: rate, latency p50 (a report window) or mean (the totals) and max, share
    /// lost and why.
    pub fn summary(&mut self, now: i64) -> String {
        let secs = self.started.map(|s| (now - s) as f64 / 1e6).unwrap_or(0.0);
        let lost: u64 = self.lost.iter().sum();
        self.latencies_us.sort_unstable();
        let ms = |us: i64| us as f64 / 1000.0;
        let (centre, value) = if self.keep {
            let v = &self.latencies_us;
            let mid = v.get(v.len().saturating_sub(1) / 2).copied();
            ("p50", mid.map_or(f64::NAN, ms))
        } else if self.frames > 0 {
            ("mean", ms(self.latency_sum_us) / self.frames as f64)
        } else {
            ("mean", f64::NAN)
        };
        let max = self.latency_max_us.map_or(f64::NAN, ms);
        let reasons: Vec<String> = (1..6)
            .filter(|c| self.lost[*c] > 0)
            .map(|c| format!("{}={}", lost_name(c as i8), self.lost[c]))
            .collect();
        format!(
            "frames={} fps={:.1} latency_ms_{centre}={value:.1} latency_ms_max={max:.1} lost={:.1}% ({})",
            self.frames,
            if secs > 0.0 {
                self.frames as f64 / secs
            } else {
                0.0
            },
            if self.frames > 0 {
                100.0 * lost as f64 / self.frames as f64
            } else {
                0.0
            },
            if reasons.is_empty() {
                "none".into()
            } else {
                reasons.join(" ")
            }
        )
    }
}

/// The camera tracker: bridge lines in (read on another thread, handed over by `lines`),
/// `HAND_POSE` out, one per frame.
pub struct CameraTracker {
    input: LineInput,
    reported_end: bool,
    camera_to_table: Rigid,
    intrinsics: Option<Intrinsics>,
    seq: i64,
    core: NodeCore,
    next_poll: i64,
    last_frame: Option<i64>,
    last_stale: i64,
    window: Window,
    total: Window,
    last_report: i64,
    last_summary: String,
}

const POLL: i64 = 2_000;

impl CameraTracker {
    pub fn new(lines: Receiver<String>, camera_to_table: Rigid, now: i64) -> CameraTracker {
        CameraTracker {
            input: LineInput::new(lines),
            reported_end: false,
            camera_to_table,
            intrinsics: None,
            seq: 0,
            core: NodeCore::new(Role::Tracker.name(), now, std::time::Duration::from_secs(1)),
            next_poll: now,
            last_frame: None,
            last_stale: now,
            window: Window::report(),
            total: Window::default(),
            last_report: now,
            last_summary: String::new(),
        }
    }

    fn lost_sample(&mut self, utime: i64, lost: i8) -> HandPoseT {
        self.seq += 1;
        HandPoseT {
            utime,
            seq: self.seq,
            tracking: false,
            confidence: 0.0,
            position: vec![0.0; 3],
            orientation: vec![1.0, 0.0, 0.0, 0.0],
            fingers: vec![0.0; 5],
            lost,
        }
    }

    /// The sample for one line (`None` for an intrinsics line), `Err` for a line that is not
    /// valid; a frame whose hand cannot be located is a sample that is not tracking.
    pub fn line(&mut self, line: &str, now: i64) -> Result<Option<HandPoseT>, BridgeError> {
        let parsed: BridgeLine =
            serde_json::from_str(line).map_err(|e| BridgeError::Json(e.to_string()))?;
        match parsed {
            BridgeLine::Intrinsics(line) => {
                self.intrinsics = Some(line.check().map_err(BridgeError::Intrinsics)?);
                Ok(None)
            }
            BridgeLine::Frame {
                frame,
                capture_utime,
                hand,
                depth,
            } => {
                let k = self.intrinsics.ok_or(BridgeError::NoIntrinsics)?;
                if let Some(d) = &depth {
                    if d.data.len() != d.width as usize * d.height as usize {
                        return Err(BridgeError::Crop {
                            width: d.width,
                            height: d.height,
                            len: d.data.len(),
                        });
                    }
                }
                self.last_frame = Some(now);
                let located = match &hand {
                    None => Err(Lost::new(HandPoseT::LOST_NO_HAND, "no hand in view")),
                    Some(h) => locate(&k, &self.camera_to_table, h, depth.as_ref()),
                };
                let m = match located {
                    Ok(p) => {
                        self.seq += 1;
                        HandPoseT {
                            utime: capture_utime,
                            seq: self.seq,
                            tracking: true,
                            confidence: hand
                                .as_ref()
                                .map(|h| h.score)
                                .filter(|s| s.is_finite())
                                .unwrap_or(0.0)
                                .clamp(0.0, 1.0) as f32,
                            position: p.position.to_vec(),
                            orientation: p.orientation.to_vec(),
                            fingers: p.fingers.map(|f| f as f32).to_vec(),
                            lost: HandPoseT::LOST_NONE,
                        }
                    }
                    Err(lost) => {
                        if lost.code != HandPoseT::LOST_NO_HAND {
                            eprintln!("tracker: frame {frame}: {}", lost.reason);
                        }
                        self.lost_sample(capture_utime, lost.code)
                    }
                };
                self.window.add(now, capture_utime, m.lost);
                self.total.add(now, capture_utime, m.lost);
                Ok(Some(m))
            }
            BridgeLine::Markers(_) => Err(BridgeError::Json(
                "a marker line: the bridge runs `detect`, not `track`".into(),
            )),
        }
    }

    /// Everything since the start, as printed at the end.
    pub fn totals(&mut self, now: i64) -> String {
        self.total.summary(now)
    }
}

impl Node for CameraTracker {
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
        // One frame per wake-up, then straight back: each frame is stamped with the time it
        // is published (latency is measured on it), not with the time a backlog began.
        let mut more = false;
        while let Some(line) = self.input.next(&mut self.core) {
            match self.line(&line, now) {
                Ok(Some(m)) => {
                    out.publish(channels::HAND_POSE, &m);
                    more = true;
                    break;
                }
                Ok(None) => {}
                Err(e) => {
                    self.core.rejected();
                    eprintln!("tracker: line {}: {e}", self.input.line_no);
                }
            }
        }
        if self.input.ended && !self.reported_end {
            self.reported_end = true;
            eprintln!("tracker: input ended: {}", self.totals(now));
        }
        // The camera went quiet: say so (the planner would hold on age alone, the console
        // would not know why).
        let quiet_since = self.last_frame.unwrap_or(self.last_stale);
        if !self.input.ended
            && now - quiet_since > STALE_AFTER
            && now - self.last_stale > STALE_AFTER
        {
            self.last_stale = now;
            let m = self.lost_sample(now, HandPoseT::LOST_STALE);
            out.publish(channels::HAND_POSE, &m);
        }
        if now - self.last_report >= REPORT_EVERY {
            self.last_report = now;
            self.last_summary = self.window.summary(now);
            eprintln!("tracker: {}", self.last_summary);
            self.window = Window::report();
        }
        self.next_poll = if more { now } else { now + POLL };
        let summary = self.last_summary.clone();
        self.core.beat_if_due(now, out, |c| {
            format!("source=camera {summary} rejected={}", c.rejected)
        });
    }

    fn finished(&self) -> bool {
        self.input.ended
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{angle_between, rotate};
    use crate::landmarks::{model_hand, FIST_FINGER};
    use crate::random::SplitMix64;
    use crate::synthetic_camera::{Faults, SyntheticCamera};

    fn camera() -> SyntheticCamera {
        SyntheticCamera::over_table()
    }

    fn whole(k: &Intrinsics, data: Vec<u16>) -> DepthCrop {
        DepthCrop {
            x0: 0,
            y0: 0,
            width: k.width,
            height: k.height,
            data,
        }
    }

    #[test]
    fn a_hand_over_noisy_depth_is_found_where_it_is() {
        let cam = camera();
        let mut rng = SplitMix64::new(7);
        for i in 0..6 {
            let t = i as f64 / 6.0;
            // Palm toward the camera, tilted up to 40° from facing it and turned about it.
            let q = cam.facing(2.0 * t, (40.0 * t).to_radians());
            let at = [-0.05 + 0.02 * i as f64, 0.3 + 0.01 * i as f64, 0.12];
            let bend = 0.1 * i as f64;
            let left = i % 2 == 1;
            let table = model_hand(q, at, bend, left);
            let hand = cam.hand(&table, left);
            let depth = cam.depth(Some(&table), Faults::default(), &mut rng);
            let p = locate(
                &cam.k,
                &cam.camera_to_table,
                &hand,
                Some(&whole(&cam.k, depth)),
            )
            .unwrap();
            let truth = crate::geometry::add3(at, rotate(q, [0.0, 0.064, 0.0]));
            let err = norm(sub(p.position, truth));
            assert!(err < 0.005, "{i}: {err} m");
            // A left hand in the mirror posture has the right hand's frame.
            let angle = angle_between(p.orientation, q).to_degrees();
            assert!(angle < 3.0, "{i}: {angle}°");
            for f in &p.fingers[1..] {
                assert!(
                    (f - (3.0 * bend / FIST_FINGER)).abs() < 0.05,
                    "{i}: {:?}",
                    p.fingers
                );
            }
        }
    }

    fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        crate::geometry::sub3(a, b)
    }

    fn norm(a: [f64; 3]) -> f64 {
        crate::geometry::norm3(a)
    }

    fn intrinsics_line(k: &Intrinsics) -> String {
        serde_json::json!({"type": "intrinsics", "width": k.width, "height": k.height,
            "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "depth_scale": k.depth_scale,
            "coeffs": [0, 0, 0, 0, 0]})
        .to_string()
    }

    fn frame_line(n: u64, hand: Option<&BridgeHand>, depth: Option<&DepthCrop>) -> String {
        let hand = hand.map(|h| {
            serde_json::json!({"label": h.label, "score": h.score, "pixels": h.pixels, "world": h.world})
        });
        let depth = depth.map(|d| {
            serde_json::json!({"x0": d.x0, "y0": d.y0, "width": d.width, "height": d.height, "data": d.data})
        });
        serde_json::json!({"type": "frame", "frame": n, "capture_utime": 1000 + n as i64,
            "hand": hand, "depth": depth})
        .to_string()
    }

    #[test]
    fn a_frame_without_hand_or_depth_is_lost_with_its_reason_never_tracked() {
        let cam = camera();
        let (_tx, rx) = std::sync::mpsc::channel();
        let mut t = CameraTracker::new(rx, cam.camera_to_table, 0);
        let table = model_hand([1.0, 0.0, 0.0, 0.0], [0.0, 0.3, 0.1], 0.2, false);
        let hand = cam.hand(&table, false);
        assert_eq!(
            t.line(&frame_line(1, Some(&hand), None), 5),
            Err(BridgeError::NoIntrinsics)
        );
        assert_eq!(t.line(&intrinsics_line(&cam.k), 5), Ok(None));
        let mut rng = SplitMix64::new(1);
        let good = whole(&cam.k, cam.depth(Some(&table), Faults::default(), &mut rng));
        let m = t
            .line(&frame_line(2, Some(&hand), Some(&good)), 10)
            .unwrap()
            .unwrap();
        assert!(m.tracking && m.lost == HandPoseT::LOST_NONE && m.utime == 1002);
        let expect_lost = |t: &mut CameraTracker, line: String, code: i8| {
            let m = t.line(&line, 20).unwrap().unwrap();
            assert!(!m.tracking, "{line:.80}");
            assert_eq!(m.lost, code);
            assert_eq!(
                (m.position.clone(), m.fingers.clone()),
                (vec![0.0; 3], vec![0.0; 5])
            );
        };
        expect_lost(
            &mut t,
            frame_line(3, None, Some(&good)),
            HandPoseT::LOST_NO_HAND,
        );
        expect_lost(
            &mut t,
            frame_line(4, Some(&hand), None),
            HandPoseT::LOST_NO_DEPTH,
        );
        let holes = whole(&cam.k, vec![0; good.data.len()]);
        expect_lost(
            &mut t,
            frame_line(5, Some(&hand), Some(&holes)),
            HandPoseT::LOST_NO_DEPTH,
        );
        // The palm's patch half on the hand, half 40 cm behind it.
        let mut split = good.clone();
        for (i, s) in split.data.iter_mut().enumerate() {
            if i % 2 == 0 {
                *s += 400;
            }
        }
        expect_lost(
            &mut t,
            frame_line(6, Some(&hand), Some(&split)),
            HandPoseT::LOST_BAD_DEPTH,
        );
        let mut off = hand.clone();
        off.pixels.iter_mut().for_each(|p| p[0] += 2000.0);
        expect_lost(
            &mut t,
            frame_line(7, Some(&off), Some(&good)),
            HandPoseT::LOST_BAD_HAND,
        );
        let mut both = hand.clone();
        both.label = "Both".into();
        expect_lost(
            &mut t,
            frame_line(8, Some(&both), Some(&good)),
            HandPoseT::LOST_BAD_HAND,
        );
        let mut short = good.clone();
        short.data.pop();
        assert!(matches!(
            t.line(&frame_line(9, Some(&hand), Some(&short)), 20),
            Err(BridgeError::Crop { .. })
        ));
        assert!(matches!(t.line("{}", 20), Err(BridgeError::Json(_))));
        // Sequence numbers count samples, tracked or not.
        assert_eq!(t.seq, 7);
        let s = t.totals(1_000_020);
        assert!(
            s.contains("frames=7") && s.contains("no_depth=2") && s.contains("bad_hand=2"),
            "{s}"
        );
        // The run's totals hold no latency list: a session's length does not grow them.
        assert!(
            s.contains("latency_ms_mean=") && t.total.latencies_us.is_empty(),
            "{s}"
        );
        assert!(t.window.summary(1_000_020).contains("latency_ms_p50="));
    }

    #[test]
    fn a_camera_that_goes_quiet_is_reported_stale() {
        let cam = camera();
        let (tx, rx) = std::sync::mpsc::channel();
        let mut t = CameraTracker::new(rx, cam.camera_to_table, 0);
        tx.send(intrinsics_line(&cam.k)).unwrap();
        tx.send(frame_line(1, None, None)).unwrap();
        let mut out = Outbox::default();
        t.on_wake(0, &mut out);
        let hands = |out: &Outbox| {
            out.messages()
                .iter()
                .filter(|(c, _)| c == channels::HAND_POSE)
                .map(|(_, d)| lcmtypes::decode_hand_pose(d).unwrap().lost)
                .collect::<Vec<_>>()
        };
        assert_eq!(hands(&out), [HandPoseT::LOST_NO_HAND]);
        let mut out = Outbox::default();
        t.on_wake(STALE_AFTER, &mut out);
        assert!(hands(&out).is_empty(), "not yet");
        t.on_wake(STALE_AFTER + 1, &mut out);
        assert_eq!(hands(&out), [HandPoseT::LOST_STALE]);
        drop(tx);
        let mut out = Outbox::default();
        t.on_wake(STALE_AFTER * 3, &mut out);
        assert!(t.finished() && hands(&out).is_empty());
    }
}
