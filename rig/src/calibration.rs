//! The camera in the table frame, from a printed ArUco marker lying flat on the table at a
//! known place (`telestudy tracker calibrate`). The bridge finds the marker's four corners in
//! the colour image (OpenCV's `aruco`); everything metric is here:
//!
//! - [`marker_pose`]: the marker in the camera frame from its corners (a plane-to-image
//!   homography by DLT, decomposed into a rotation and translation, then refined by
//!   Gauss–Newton on the reprojection error), with the RMS reprojection error in pixels.
//! - [`plane_check`]: the depth samples inside the marker's outline against its plane, which
//!   catches what reprojection cannot see (a wrong marker size puts the plane at the wrong
//!   distance; depth not aligned to colour; a marker not flat on the table).
//! - [`Calibration`]: camera→table, `p_table = R p_camera + t`, stored as TOML.
//!
//! Frames: the marker's own is OpenCV's (x right, y up as printed, z out of the print), its
//! corners in ArUco's order (top-left, top-right, bottom-right, bottom-left). Lying face up on
//! the table, its z is the table's z (up); `--marker-yaw` turns its x from the table's x.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::depth::Intrinsics;

/// Reprojection error above which the corners are not the marker's (pixels, RMS).
pub const MAX_REPROJECTION_PX: f64 = 1.0;
/// Median distance of the depth samples from the marker's plane above which the calibration
/// is refused (metres).
pub const MAX_PLANE_M: f64 = 0.010;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("the marker's corners do not make a plane-to-image mapping (collinear or repeated)")]
    Degenerate,
    #[error("the marker is behind the camera")]
    Behind,
    #[error(
        "reprojection error {rms_px:.2} px (at most {MAX_REPROJECTION_PX} px): the corners are not a flat square; is the marker flat and the image sharp?"
    )]
    Reprojection { rms_px: f64 },
    #[error(
        "the depth puts the marker {median_mm:.1} mm from the plane its corners give (at most {} mm): is --marker-size the printed size, is the marker flat on the table, is depth aligned to colour?",
        MAX_PLANE_M * 1000.0
    )]
    Plane { median_mm: f64 },
    #[error("the calibration file {0}")]
    File(String),
    #[error("the bridge sent no intrinsics before its frames")]
    NoIntrinsics,
    #[error("no frames from the camera")]
    NoFrames,
    #[error(
        "marker {id} is cut off by the image's edge: move the camera or the marker until all of it is in view"
    )]
    CutOff { id: i64 },
    #[error(
        "no marker {id} found in {frames} frames, and a square that could be it cannot be read: the image is blurred (sharpness {sharpness:.1}, a focused view is above {MIN_SHARPNESS}); focus the camera, light the table, hold it still"
    )]
    Blurred {
        id: i64,
        frames: usize,
        sharpness: f64,
    },
    #[error(
        "no marker {id} found in {frames} frames, but a square that could be it cannot be read in a sharp view (sharpness {sharpness:.1}): is the print of another dictionary or id, damaged or glossy, or seen too obliquely?"
    )]
    Unreadable {
        id: i64,
        frames: usize,
        sharpness: f64,
    },
    #[error(
        "no marker {id} in view in {frames} frames{}: is it printed from `telestudy tracker marker` with the same dictionary and id, flat and whole in view?",
        if others.is_empty() { String::new() } else { format!(" (markers {others:?} are)") }
    )]
    NotInView {
        id: i64,
        frames: usize,
        others: Vec<i64>,
    },
    #[error("marker {id} appears {count} times in one frame: show one")]
    Twice { id: i64, count: usize },
}

/// A square candidate the detector could not read, at least this large (pixels²), may be the
/// marker; smaller ones are the scene's clutter.
pub const MIN_CANDIDATE_PX2: f64 = 400.0;
/// Below this sharpness (the bridge's: variance of the Laplacian of the grey image at half
/// size) a view is blurred. Measured on synthetic views with sensor noise (σ 1.5 and 3 grey
/// levels): a focused marker 190, blurred by σ = 3 px 15–19, by 6 px 5–10.
pub const MIN_SHARPNESS: f64 = 50.0;
/// A corner this close to the image's edge (pixels) is of a marker the edge may cut.
pub const EDGE_PX: f64 = 3.0;

/// One frame of `bridge detect`: the marker's corners where found, the other markers' ids,
/// the detector's rejected square candidates, the image's sharpness, the depth of the
/// marker's bounding box.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct MarkerFrame {
    pub frame: u64,
    pub id: i64,
    pub found: Vec<[[f64; 2]; 4]>,
    #[serde(default)]
    pub other_ids: Vec<i64>,
    #[serde(default)]
    pub rejected: Vec<[[f64; 2]; 4]>,
    pub sharpness: f64,
    pub depth: Option<crate::depth::DepthCrop>,
}

/// What [`calibrate`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrated {
    pub camera_to_table: Rigid,
    /// Frames the marker was found in, of all.
    pub used: usize,
    pub frames: usize,
    pub reprojection_rms_px: f64,
    pub plane: PlaneCheck,
}

fn near_edge(k: &Intrinsics, q: &[[f64; 2]; 4]) -> bool {
    q.iter().any(|[u, v]| {
        *u < EDGE_PX
            || *v < EDGE_PX
            || *u > f64::from(k.width) - 1.0 - EDGE_PX
            || *v > f64::from(k.height) - 1.0 - EDGE_PX
    })
}

/// The camera in the table frame from the detector's frames: the marker's corners (median
/// over the frames it was found in) give its pose; a cut, blurred or missing marker, a
/// reprojection error above [`MAX_REPROJECTION_PX`] or depth off the marker's plane by more
/// than [`MAX_PLANE_M`] is an error saying which.
pub fn calibrate(
    k: &Intrinsics,
    frames: &[MarkerFrame],
    size: f64,
    on_table: &Rigid,
) -> Result<Calibrated, CalibrationError> {
    let id = frames.first().ok_or(CalibrationError::NoFrames)?.id;
    let mut seen = Vec::new();
    for f in frames {
        match f.found.len() {
            0 => {}
            1 => seen.push(f),
            count => return Err(CalibrationError::Twice { id, count }),
        }
    }
    // A square candidate touching the edge that is not the image's own outline: the marker
    // (or part of it) lies across the edge.
    let area = |q: &[[f64; 2]; 4]| {
        (0..4)
            .map(|i| q[i][0] * q[(i + 1) % 4][1] - q[(i + 1) % 4][0] * q[i][1])
            .sum::<f64>()
            .abs()
            / 2.0
    };
    let outline = |q: &[[f64; 2]; 4]| area(q) > 0.8 * f64::from(k.width) * f64::from(k.height);
    let cut = |f: &MarkerFrame| {
        f.found.iter().any(|q| near_edge(k, q))
            || f.rejected.iter().any(|q| near_edge(k, q) && !outline(q))
    };
    if seen.is_empty() {
        if frames.iter().any(cut) {
            return Err(CalibrationError::CutOff { id });
        }
        let mut sharp: Vec<f64> = frames.iter().map(|f| f.sharpness).collect();
        sharp.sort_by(f64::total_cmp);
        let sharpness = sharp[sharp.len() / 2];
        let unreadable = frames.iter().any(|f| {
            f.rejected
                .iter()
                .any(|q| !outline(q) && area(q) >= MIN_CANDIDATE_PX2)
        });
        if unreadable && sharpness < MIN_SHARPNESS {
            return Err(CalibrationError::Blurred {
                id,
                frames: frames.len(),
                sharpness,
            });
        }
        if unreadable {
            return Err(CalibrationError::Unreadable {
                id,
                frames: frames.len(),
                sharpness,
            });
        }
        let mut others: Vec<i64> = frames.iter().flat_map(|f| f.other_ids.clone()).collect();
        others.sort_unstable();
        others.dedup();
        return Err(CalibrationError::NotInView {
            id,
            frames: frames.len(),
            others,
        });
    }
    if seen.iter().any(|f| cut(f)) {
        return Err(CalibrationError::CutOff { id });
    }
    let corners: [[f64; 2]; 4] = std::array::from_fn(|c| {
        std::array::from_fn(|x| {
            let mut v: Vec<f64> = seen.iter().map(|f| f.found[0][c][x]).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            }
        })
    });
    let (pose, rms_px) = marker_pose(k, size, &corners)?;
    if rms_px > MAX_REPROJECTION_PX {
        return Err(CalibrationError::Reprojection { rms_px });
    }
    let plane = seen
        .iter()
        .find_map(|f| f.depth.as_ref())
        .map(|d| plane_check(k, &pose, &corners, (d.x0, d.y0, d.width, &d.data)))
        .unwrap_or(PlaneCheck {
            samples: 0,
            total: 0,
            median: None,
        });
    if let Some(m) = plane.median {
        if m > MAX_PLANE_M {
            return Err(CalibrationError::Plane {
                median_mm: m * 1000.0,
            });
        }
    }
    Ok(Calibrated {
        camera_to_table: camera_to_table(&pose, on_table),
        used: seen.len(),
        frames: frames.len(),
        reprojection_rms_px: rms_px,
        plane,
    })
}

/// A rigid transform `p ↦ R p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
}

impl Rigid {
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.rotation * Vector3::from(p) + self.translation;
        [q.x, q.y, q.z]
    }

    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let q = self.rotation * Vector3::from(v);
        [q.x, q.y, q.z]
    }

    pub fn inverse(&self) -> Rigid {
        let r = self.rotation.inverse();
        Rigid {
            rotation: r,
            translation: -(r * self.translation),
        }
    }

    /// `self ∘ other`: other first.
    pub fn then_after(&self, other: &Rigid) -> Rigid {
        Rigid {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// The marker's pose on the table: centre at (x, y, 0), turned by `yaw` about z.
    pub fn on_table(x: f64, y: f64, yaw: f64) -> Rigid {
        Rigid {
            rotation: Rotation3::from_axis_angle(&Vector3::z_axis(), yaw),
            translation: Vector3::new(x, y, 0.0),
        }
    }
}

/// The marker's corners in its own frame (metres), ArUco's order.
pub fn marker_corners(size: f64) -> [[f64; 3]; 4] {
    let h = size / 2.0;
    [[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]]
}

fn project(k: &Intrinsics, pose: &Rigid, p: [f64; 3]) -> Option<(f64, f64)> {
    let c = pose.apply(p);
    (c[2] > 1e-6).then(|| k.project(c))
}

fn rms(k: &Intrinsics, pose: &Rigid, size: f64, corners: &[[f64; 2]; 4]) -> f64 {
    let m = marker_corners(size);
    let mut s = 0.0;
    for (p, c) in m.iter().zip(corners) {
        match project(k, pose, *p) {
            Some((u, v)) => s += (u - c[0]).powi(2) + (v - c[1]).powi(2),
            None => return f64::INFINITY,
        }
    }
    (s / 4.0).sqrt()
}

/// The marker's pose in the camera frame (marker → camera) and its RMS reprojection error.
pub fn marker_pose(
    k: &Intrinsics,
    size: f64,
    corners: &[[f64; 2]; 4],
) -> Result<(Rigid, f64), CalibrationError> {
    // A marker smaller than 5 x 5 pixels (or corners collapsed together) says nothing.
    let area = (0..4)
        .map(|i| {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0;
    if area.is_nan() || area.abs() < 25.0 || !(size.is_finite() && size > 0.0) {
        return Err(CalibrationError::Degenerate);
    }
    // The plane-to-image homography: normalised image point ~ H (X, Y, 1) for the
    // marker-plane point (X, Y), from the four correspondences exactly (H's last entry fixed
    // at 1: the marker's centre, at the plane's origin, is in front of the camera).
    let m = marker_corners(size);
    let mut a = nalgebra::SMatrix::<f64, 8, 8>::zeros();
    let mut b = nalgebra::SVector::<f64, 8>::zeros();
    for (i, (p, c)) in m.iter().zip(corners).enumerate() {
        let (x, y) = ((c[0] - k.cx) / k.fx, (c[1] - k.cy) / k.fy);
        let (px, py) = (p[0], p[1]);
        let r0 = [px, py, 1.0, 0.0, 0.0, 0.0, -x * px, -x * py];
        let r1 = [0.0, 0.0, 0.0, px, py, 1.0, -y * px, -y * py];
        for j in 0..8 {
            a[(2 * i, j)] = r0[j];
            a[(2 * i + 1, j)] = r1[j];
        }
        b[2 * i] = x;
        b[2 * i + 1] = y;
    }
    let h8 = a.lu().solve(&b).ok_or(CalibrationError::Degenerate)?;
    let h: Vec<f64> = h8.iter().copied().chain([1.0]).collect();
    let hm = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let (h1, h2, h3) = (hm.column(0), hm.column(1), hm.column(2));
    let scale = 2.0 / (h1.norm() + h2.norm());
    if !scale.is_finite() || h1.norm() < 1e-12 || h2.norm() < 1e-12 {
        return Err(CalibrationError::Degenerate);
    }
    // The marker is in front of the camera: t_z > 0.
    let sign = if h3[2] < 0.0 { -1.0 } else { 1.0 };
    let (r1, r2, t) = (
        h1 * scale * sign,
        h2 * scale * sign,
        h3.into_owned() * scale * sign,
    );
    let r3 = r1.cross(&r2);
    let approx = Matrix3::from_columns(&[r1.into_owned(), r2.into_owned(), r3]);
    // The nearest rotation (the homography's columns are only nearly orthonormal).
    let svd = approx.svd(true, true);
    let (u, vt) = (
        svd.u.ok_or(CalibrationError::Degenerate)?,
        svd.v_t.ok_or(CalibrationError::Degenerate)?,
    );
    let r = u * vt;
    if r.determinant() < 0.0 {
        return Err(CalibrationError::Degenerate);
    }
    let mut pose = Rigid {
        rotation: Rotation3::from_matrix_unchecked(r),
        translation: t,
    };
    if pose.translation.z <= 0.0 {
        return Err(CalibrationError::Behind);
    }
    // Gauss–Newton on the 8 pixel residuals over 6 parameters (a rotation-vector increment,
    // left-multiplied, and a translation increment), forward-difference Jacobian.
    let residuals = |p: &Rigid| -> Option<[f64; 8]> {
        let mut r = [0.0; 8];
        for (i, (q, c)) in m.iter().zip(corners).enumerate() {
            let (u, v) = project(k, p, *q)?;
            r[2 * i] = u - c[0];
            r[2 * i + 1] = v - c[1];
        }
        Some(r)
    };
    let step = |p: &Rigid, d: &[f64; 6]| Rigid {
        rotation: Rotation3::new(Vector3::new(d[0], d[1], d[2])) * p.rotation,
        translation: p.translation + Vector3::new(d[3], d[4], d[5]),
    };
    for _ in 0..30 {
        let Some(r0) = residuals(&pose) else { break };
        let mut j = nalgebra::SMatrix::<f64, 8, 6>::zeros();
        for c in 0..6 {
            let mut d = [0.0; 6];
            d[c] = 1e-7;
            let Some(r1) = residuals(&step(&pose, &d)) else {
                return Err(CalibrationError::Behind);
            };
            for i in 0..8 {
                j[(i, c)] = (r1[i] - r0[i]) / 1e-7;
            }
        }
        let jtj = j.transpose() * j;
        let jtr = j.transpose() * nalgebra::SVector::<f64, 8>::from(r0);
        let Some(delta) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else {
            break;
        };
        let d: [f64; 6] = std::array::from_fn(|i| delta[i]);
        let next = step(&pose, &d);
        if rms(k, &next, size, corners) > rms(k, &pose, size, corners) {
            break;
        }
        pose = next;
        if delta.norm() < 1e-12 {
            break;
        }
    }
    if pose.translation.z <= 0.0 {
        return Err(CalibrationError::Behind);
    }
    Ok((pose, rms(k, &pose, size, corners)))
}

/// Whether (u, v) lies inside the convex quadrilateral `q` (either winding).
pub fn inside_quad(q: &[[f64; 2]; 4], (u, v): (f64, f64)) -> bool {
    let mut sign = 0.0;
    for i in 0..4 {
        let (a, b) = (q[i], q[(i + 1) % 4]);
        let c = (b[0] - a[0]) * (v - a[1]) - (b[1] - a[1]) * (u - a[0]);
        if c != 0.0 {
            if sign != 0.0 && c.signum() != sign {
                return false;
            }
            sign = c.signum();
        }
    }
    true
}

/// What the depth says of the marker's plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneCheck {
    /// Valid depth samples inside the marker's outline, and all samples there.
    pub samples: usize,
    pub total: usize,
    /// Median distance of the valid samples from the plane (metres); `None` when too few
    /// samples were valid to say (a print that the depth camera does not see).
    pub median: Option<f64>,
}

/// The depth crop `(x0, y0, width, data)` against the marker's plane (marker → camera pose).
pub fn plane_check(
    k: &Intrinsics,
    pose: &Rigid,
    corners: &[[f64; 2]; 4],
    crop: (u32, u32, u32, &[u16]),
) -> PlaneCheck {
    let (x0, y0, w, data) = crop;
    let n = pose.rotation * Vector3::z();
    let d = n.dot(&pose.translation);
    let mut dist = Vec::new();
    let mut total = 0;
    for (i, raw) in data.iter().enumerate() {
        let (u, v) = (
            f64::from(x0) + (i as u32 % w.max(1)) as f64,
            f64::from(y0) + (i as u32 / w.max(1)) as f64,
        );
        if !inside_quad(corners, (u, v)) {
            continue;
        }
        total += 1;
        let z = f64::from(*raw) * k.depth_scale;
        if *raw == 0 || !(crate::depth::RANGE.0..=crate::depth::RANGE.1).contains(&z) {
            continue;
        }
        if let Ok(p) = k.deproject((u, v), z) {
            dist.push((n.dot(&Vector3::from(p)) - d).abs());
        }
    }
    let samples = dist.len();
    let median = (samples >= crate::depth::MIN_SAMPLES
        && samples as f64 >= crate::depth::MIN_VALID_SHARE * total as f64)
        .then(|| {
            dist.sort_by(f64::total_cmp);
            dist[samples / 2]
        });
    PlaneCheck {
        samples,
        total,
        median,
    }
}

/// Camera → table, as the tracker reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub camera_to_table: CameraToTable,
    /// How it was made and checked (informative: the tracker reads only `camera_to_table`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check: Option<Check>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraToTable {
    /// Rows of R (p_table = R p_camera + t).
    pub rotation: [[f64; 3]; 3],
    /// t, metres.
    pub translation: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub made: String,
    pub marker_id: i64,
    pub marker_size_m: f64,
    pub marker_at_m: [f64; 2],
    pub marker_yaw_deg: f64,
    pub frames: usize,
    pub reprojection_rms_px: f64,
    /// Median distance of the depth from the marker's plane, mm; absent when not checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane_median_mm: Option<f64>,
    pub plane_samples: usize,
}

impl Calibration {
    pub fn new(camera_to_table: &Rigid, check: Option<Check>) -> Calibration {
        let m = camera_to_table.rotation.matrix();
        Calibration {
            camera_to_table: CameraToTable {
                rotation: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
                translation: [
                    camera_to_table.translation.x,
                    camera_to_table.translation.y,
                    camera_to_table.translation.z,
                ],
            },
            check,
        }
    }

    /// Parses and checks a calibration file's text: R must be a rotation (orthonormal within
    /// 1e-6, determinant +1), t finite and within 10 m.
    pub fn parse(text: &str) -> Result<Calibration, CalibrationError> {
        let c: Calibration = toml::from_str(text)
            .map_err(|e| CalibrationError::File(format!("is not a calibration: {e}")))?;
        c.rigid()?;
        Ok(c)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The transform, checked.
    pub fn rigid(&self) -> Result<Rigid, CalibrationError> {
        let r = &self.camera_to_table.rotation;
        let m = Matrix3::from_fn(|i, j| r[i][j]);
        let t = Vector3::from(self.camera_to_table.translation);
        let bad = |what: &str| Err(CalibrationError::File(what.to_string()));
        if !m.iter().chain(t.iter()).all(|v| v.is_finite()) || t.amax() > 10.0 {
            return bad("has a rotation or translation that is not finite or beyond 10 m");
        }
        if (m.transpose() * m - Matrix3::identity()).amax() > 1e-6 || m.determinant() < 0.0 {
            return bad("has a `rotation` that is not a rotation matrix (orthonormal, det +1)");
        }
        Ok(Rigid {
            rotation: Rotation3::from_matrix_unchecked(m),
            translation: t,
        })
    }
}

/// Camera → table from the marker's pose in the camera and on the table.
pub fn camera_to_table(marker_in_camera: &Rigid, marker_on_table: &Rigid) -> Rigid {
    marker_on_table.then_after(&marker_in_camera.inverse())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The angle between two rotations (radians), robust near zero.
    fn angle(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
        nalgebra::UnitQuaternion::from_rotation_matrix(&(a.inverse() * b)).angle()
    }

    fn k() -> Intrinsics {
        Intrinsics::new((640, 480), (615.0, 615.0), (320.0, 240.0), 0.001, &[]).unwrap()
    }

    fn looking_down(tilt_deg: f64, at: [f64; 3]) -> Rigid {
        // Marker → camera: the camera above the marker, tilted about its x.
        Rigid {
            rotation: Rotation3::from_euler_angles(
                std::f64::consts::PI + tilt_deg.to_radians(),
                0.1,
                0.3,
            ),
            translation: Vector3::from(at),
        }
    }

    fn corners_of(pose: &Rigid, size: f64) -> [[f64; 2]; 4] {
        marker_corners(size).map(|p| {
            let (u, v) = project(&k(), pose, p).unwrap();
            [u, v]
        })
    }

    #[test]
    fn exact_corners_give_the_pose_back() {
        for (tilt, at) in [
            (0.0, [0.0, 0.0, 0.7]),
            (30.0, [0.05, -0.03, 0.8]),
            (-45.0, [-0.1, 0.08, 1.1]),
        ] {
            let truth = looking_down(tilt, at);
            let (pose, err) = marker_pose(&k(), 0.1, &corners_of(&truth, 0.1)).unwrap();
            assert!(err < 1e-6, "{err}");
            assert!((pose.translation - truth.translation).norm() < 1e-6);
            assert!(angle(&pose.rotation, &truth.rotation) < 1e-6);
        }
    }

    #[test]
    fn noisy_corners_still_give_the_pose_and_a_wrong_square_is_refused() {
        let truth = looking_down(20.0, [0.02, 0.01, 0.75]);
        let mut c = corners_of(&truth, 0.1);
        for (i, p) in c.iter_mut().enumerate() {
            p[0] += 0.1 * ((i as f64) * 1.7).sin();
            p[1] -= 0.1 * ((i as f64) * 2.3).cos();
        }
        let (pose, err) = marker_pose(&k(), 0.1, &c).unwrap();
        assert!(err < 0.2);
        assert!((pose.translation - truth.translation).norm() < 0.002);
        assert!(angle(&pose.rotation, &truth.rotation).to_degrees() < 0.5);
        // One corner dragged 6 px: not a square any more.
        c[2][0] += 6.0;
        let (_, err) = marker_pose(&k(), 0.1, &c).unwrap();
        assert!(err > MAX_REPROJECTION_PX, "{err}");
        let same = [[100.0, 100.0]; 4];
        assert!(marker_pose(&k(), 0.1, &same).is_err());
    }

    #[test]
    fn the_depth_catches_a_wrong_marker_size() {
        let truth = looking_down(10.0, [0.0, 0.0, 0.7]);
        let corners = corners_of(&truth, 0.1);
        // Render the plane's depth over the marker's bounding box.
        let (x0, y0, w, h) = (200u32, 120u32, 240u32, 240u32);
        let n = truth.rotation * Vector3::z();
        let d = n.dot(&truth.translation);
        let kk = k();
        let data: Vec<u16> = (0..w * h)
            .map(|i| {
                let (u, v) = (f64::from(x0 + i % w), f64::from(y0 + i / w));
                let ray = Vector3::new((u - kk.cx) / kk.fx, (v - kk.cy) / kk.fy, 1.0);
                ((d / n.dot(&ray)) * 1000.0).round() as u16
            })
            .collect();
        let (pose, _) = marker_pose(&kk, 0.1, &corners).unwrap();
        let ok = plane_check(&kk, &pose, &corners, (x0, y0, w, &data));
        assert!(ok.median.unwrap() < 0.001, "{ok:?}");
        assert!(ok.samples > 1000 && ok.samples == ok.total);
        // Told the marker is 12 cm, the corners put it 20 % farther than the depth sees it.
        let (wrong, err) = marker_pose(&kk, 0.12, &corners).unwrap();
        assert!(err < 1e-6);
        let bad = plane_check(&kk, &wrong, &corners, (x0, y0, w, &data));
        assert!(bad.median.unwrap() > 0.1, "{bad:?}");
        // A print the depth does not see: no verdict rather than a wrong one.
        let holes = vec![0u16; data.len()];
        assert_eq!(
            plane_check(&kk, &pose, &corners, (x0, y0, w, &holes)).median,
            None
        );
    }

    #[test]
    fn the_camera_goes_into_the_table_frame_and_the_file_round_trips() {
        let in_cam = looking_down(25.0, [0.03, -0.02, 0.9]);
        let on_table = Rigid::on_table(0.1, 0.4, 30f64.to_radians());
        let cam = camera_to_table(&in_cam, &on_table);
        // A marker corner reaches the table frame the same way both ways round.
        let corner = marker_corners(0.1)[1];
        let via_camera = cam.apply(in_cam.apply(corner));
        let direct = on_table.apply(corner);
        assert!((0..3).all(|i| (via_camera[i] - direct[i]).abs() < 1e-12));
        assert!(direct[2].abs() < 1e-12);
        let file = Calibration::new(&cam, None);
        let back = Calibration::parse(&file.to_toml())
            .unwrap()
            .rigid()
            .unwrap();
        assert!(angle(&back.rotation, &cam.rotation) < 1e-12);
        let mut broken = file.clone();
        broken.camera_to_table.rotation[0][0] = 2.0;
        assert!(Calibration::parse(&broken.to_toml()).is_err());
        assert!(Calibration::parse("camera_to_table = 3").is_err());
    }

    #[test]
    fn what_the_detector_saw_decides_the_error() {
        let kk = k();
        let truth = looking_down(15.0, [0.0, 0.0, 0.7]);
        let good = corners_of(&truth, 0.1);
        let frame =
            |found: Vec<[[f64; 2]; 4]>, rejected: Vec<[[f64; 2]; 4]>, sharpness| MarkerFrame {
                frame: 0,
                id: 0,
                found,
                other_ids: vec![],
                rejected,
                sharpness,
                depth: None,
            };
        let table = Rigid::on_table(0.0, 0.3, 0.0);
        // Found in two of three frames: calibrated, depth not checked (none sent).
        let ok = calibrate(
            &kk,
            &[
                frame(vec![good], vec![], 300.0),
                frame(vec![], vec![], 300.0),
                frame(vec![good], vec![], 300.0),
            ],
            0.1,
            &table,
        )
        .unwrap();
        assert_eq!((ok.used, ok.frames, ok.plane.median), (2, 3, None));
        let small = [
            [300.0, 200.0],
            [330.0, 200.0],
            [330.0, 230.0],
            [300.0, 230.0],
        ];
        let at_edge = [
            [620.0, 200.0],
            [639.0, 200.0],
            [639.0, 230.0],
            [620.0, 230.0],
        ];
        let outline = [[-1.0, -1.0], [640.0, -1.0], [640.0, 480.0], [-1.0, 480.0]];
        let err = |frames: &[MarkerFrame]| calibrate(&kk, frames, 0.1, &table).unwrap_err();
        assert_eq!(
            err(&[frame(vec![at_edge], vec![], 300.0)]),
            CalibrationError::CutOff { id: 0 }
        );
        assert_eq!(
            err(&[frame(vec![], vec![at_edge, outline], 300.0)]),
            CalibrationError::CutOff { id: 0 }
        );
        assert!(matches!(
            err(&[frame(vec![], vec![small, outline], 2.0)]),
            CalibrationError::Blurred { .. }
        ));
        // The same square in a sharp view: not blur, the print.
        assert!(matches!(
            err(&[frame(vec![], vec![small, outline], 300.0)]),
            CalibrationError::Unreadable { .. }
        ));
        // Only clutter too small to be the marker, or the image's own outline: not in view.
        let clutter = [
            [300.0, 200.0],
            [310.0, 200.0],
            [310.0, 210.0],
            [300.0, 210.0],
        ];
        assert!(matches!(
            err(&[frame(vec![], vec![clutter], 300.0)]),
            CalibrationError::NotInView { .. }
        ));
        let mut other = frame(vec![], vec![outline], 1.0);
        other.other_ids = vec![3, 3];
        assert_eq!(
            err(&[other]),
            CalibrationError::NotInView {
                id: 0,
                frames: 1,
                others: vec![3]
            }
        );
        assert_eq!(
            err(&[frame(vec![good, good], vec![], 300.0)]),
            CalibrationError::Twice { id: 0, count: 2 }
        );
        assert_eq!(err(&[]), CalibrationError::NoFrames);
    }
}
