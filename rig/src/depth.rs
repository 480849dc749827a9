//! Depth geometry for an RGB-D camera bridge: the bridge (Python, sensor I/O only) sends pixel
//! landmarks, the raw 16-bit depth samples of the palm's patch and the camera's intrinsics;
//! everything metric is done here. The depth image is aligned to the colour image, so one
//! pinhole model serves both.
//!
//! - [`Intrinsics::deproject`]: pixel (u, v) at depth z to the camera frame (x right, y down,
//!   z forward, metres), as `rs2_deproject_pixel_to_point` does for an undistorted model. A
//!   model with distortion coefficients is refused rather than silently treated as pinhole.
//! - [`palm_depth`]: holes (0) and samples outside the sensor's range are dropped; a plane is
//!   fitted robustly to the rest (a seeded consensus of three-sample planes, then least
//!   squares on its inliers), so flying pixels (at the hand's edge, mixing hand and
//!   background) and background seen through the fingers drop out, and a palm seen at a slant
//!   keeps its depth; the plane's depth along the palm pixel's ray is the palm's. Too few
//!   samples, a patch with no dominant surface, or a palm seen edge-on is an error with its
//!   reason: never a made-up depth.

/// Samples within half this distance of the fitted plane are the palm (a palm is within a
/// centimetre of flat).
pub const PALM_BAND: f64 = 0.015;
/// At least this share of a patch must be valid depth.
pub const MIN_VALID_SHARE: f64 = 0.3;
/// And at least this many samples, whatever the patch's size.
pub const MIN_SAMPLES: usize = 5;
/// The sensor's usable range, metres.
pub const RANGE: (f64, f64) = (0.1, 10.0);

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    #[error("bad intrinsics: {0}")]
    Intrinsics(String),
    #[error("no depth samples in the palm's patch")]
    NoSamples,
    #[error("depth missing: {valid} of {total} samples in the palm's patch are valid")]
    TooFewValid { valid: usize, total: usize },
    #[error(
        "no dominant surface in the palm's patch: {kept} of {valid} valid samples near its median"
    )]
    Scattered { kept: usize, valid: usize },
    #[error("the palm is seen edge-on: its depth along the palm pixel's ray is not known")]
    EdgeOn,
    #[error("pixel ({0}, {1}) is outside the {2}x{3} image")]
    OutsideImage(f64, f64, u32, u32),
}

/// A crop of the aligned depth image, as the bridge sends it: raw units, row-major, its
/// top-left pixel at (x0, y0).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct DepthCrop {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
    pub data: Vec<u16>,
}

/// A pinhole camera, as the bridge reports it (RealSense's `rs2_intrinsics`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    /// Focal lengths and principal point, pixels.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Metres per depth unit (RealSense: usually 0.001).
    pub depth_scale: f64,
}

impl Intrinsics {
    /// Checks the model: positive focal lengths and depth scale, the principal point inside
    /// the image, and no distortion (`coeffs` all zero).
    pub fn new(
        (width, height): (u32, u32),
        (fx, fy): (f64, f64),
        (cx, cy): (f64, f64),
        depth_scale: f64,
        coeffs: &[f64],
    ) -> Result<Intrinsics, DepthError> {
        let bad = |what: String| Err(DepthError::Intrinsics(what));
        if width == 0 || height == 0 {
            return bad(format!("image size {width}x{height}"));
        }
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return bad(format!("focal lengths {fx}, {fy}"));
        }
        // (A NaN is in no range.)
        if !(0.0..=f64::from(width)).contains(&cx) || !(0.0..=f64::from(height)).contains(&cy) {
            return bad(format!("principal point ({cx}, {cy}) outside the image"));
        }
        if !(depth_scale.is_finite() && depth_scale > 0.0) {
            return bad(format!("depth scale {depth_scale}"));
        }
        if coeffs.iter().any(|c| *c != 0.0) {
            return bad(format!(
                "distortion coefficients {coeffs:?}: the bridge must send an undistorted (aligned) stream's model"
            ));
        }
        Ok(Intrinsics {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            depth_scale,
        })
    }

    /// The camera-frame point (metres) seen at pixel (u, v) at depth `z` (metres).
    pub fn deproject(&self, (u, v): (f64, f64), z: f64) -> Result<[f64; 3], DepthError> {
        if !(0.0..=f64::from(self.width)).contains(&u)
            || !(0.0..=f64::from(self.height)).contains(&v)
        {
            return Err(DepthError::OutsideImage(u, v, self.width, self.height));
        }
        Ok([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z])
    }

    /// The pixel a camera-frame point projects to (for calibration and tests).
    pub fn project(&self, p: [f64; 3]) -> (f64, f64) {
        (
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        )
    }
}

/// How many planes through three samples the palm's fit tries (a fixed, seeded draw: the same
/// patch gives the same depth).
const PLANE_TRIALS: usize = 64;

/// The palm's depth (metres) along the ray of pixel `centre`, from the raw samples of its
/// patch (each with its pixel). Holes and samples out of range are dropped; a plane is fitted
/// to the rest robustly (the plane through three samples that most samples lie within
/// [`PALM_BAND`] / 2 of, refitted by least squares to those), so a palm seen at a slant keeps
/// its depth and the table seen through the fingers, or a flying pixel at the hand's edge,
/// does not pull it. The palm must be most of what the patch sees, and not seen edge-on.
pub fn palm_depth(
    k: &Intrinsics,
    centre: (f64, f64),
    samples: &[((f64, f64), u16)],
) -> Result<f64, DepthError> {
    use nalgebra::{Matrix3, Vector3};
    if samples.is_empty() {
        return Err(DepthError::NoSamples);
    }
    let mut points = Vec::new();
    for (pixel, raw) in samples {
        let z = f64::from(*raw) * k.depth_scale;
        if *raw != 0 && (RANGE.0..=RANGE.1).contains(&z) {
            points.push(Vector3::from(k.deproject(*pixel, z)?));
        }
    }
    let (valid, total) = (points.len(), samples.len());
    if valid < MIN_SAMPLES || (valid as f64) < MIN_VALID_SHARE * total as f64 {
        return Err(DepthError::TooFewValid { valid, total });
    }
    let near = |n: &Vector3<f64>, c: &Vector3<f64>, p: &Vector3<f64>| {
        n.dot(&(p - c)).abs() <= PALM_BAND / 2.0
    };
    let mut rng = crate::random::SplitMix64::new(0x9a1b);
    let mut best: Option<(usize, Vector3<f64>, Vector3<f64>)> = None;
    for _ in 0..PLANE_TRIALS {
        let pick = |rng: &mut crate::random::SplitMix64| (rng.next_u64() % valid as u64) as usize;
        let (a, b, c) = (
            points[pick(&mut rng)],
            points[pick(&mut rng)],
            points[pick(&mut rng)],
        );
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-9 {
            continue;
        }
        let n = n.normalize();
        let count = points.iter().filter(|p| near(&n, &a, p)).count();
        if best.as_ref().is_none_or(|(k, ..)| count > *k) {
            best = Some((count, n, a));
        }
    }
    let Some((_, n, a)) = best else {
        return Err(DepthError::Scattered { kept: 0, valid });
    };
    let inliers: Vec<Vector3<f64>> = points.iter().filter(|p| near(&n, &a, p)).copied().collect();
    // The palm must be most of what the patch sees: otherwise no surface is the palm (a hand
    // over the table's edge, a patch mostly background).
    if 2 * inliers.len() <= valid {
        return Err(DepthError::Scattered {
            kept: inliers.len(),
            valid,
        });
    }
    let c = inliers.iter().sum::<Vector3<f64>>() / inliers.len() as f64;
    let cov = inliers
        .iter()
        .map(|p| (p - c) * (p - c).transpose())
        .sum::<Matrix3<f64>>();
    let eig = cov.symmetric_eigen();
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))
        .ok_or(DepthError::NoSamples)?;
    let normal = eig.eigenvectors.column(i).into_owned();
    let ray = Vector3::new((centre.0 - k.cx) / k.fx, (centre.1 - k.cy) / k.fy, 1.0);
    let den = normal.dot(&ray);
    // Seen within 15° of edge-on, the plane's depth along the ray is not to be trusted.
    if den.abs() < 0.26 * ray.norm() {
        return Err(DepthError::EdgeOn);
    }
    let z = normal.dot(&c) / den;
    if !(RANGE.0..=RANGE.1).contains(&z) {
        return Err(DepthError::Scattered {
            kept: inliers.len(),
            valid,
        });
    }
    Ok(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d435() -> Intrinsics {
        Intrinsics::new((640, 480), (615.2, 615.7), (321.4, 238.9), 0.001, &[0.0; 5]).unwrap()
    }

    /// Deterministic ±amp noise (no generator needed for a fixed pattern).
    fn wobble(i: usize, amp: f64) -> f64 {
        amp * ((i as f64) * 12.9898).sin()
    }

    fn mm(z: f64) -> u16 {
        (z * 1000.0).round() as u16
    }

    #[test]
    fn deprojection_inverts_projection_and_the_principal_point_is_the_axis() {
        let k = d435();
        assert_eq!(k.deproject((k.cx, k.cy), 0.8).unwrap(), [0.0, 0.0, 0.8]);
        // fx/4 pixels right of the principal point at 1 m is 25 cm right.
        let p = k.deproject((k.cx + 0.25 * k.fx, k.cy), 1.0).unwrap();
        assert!((p[0] - 0.25).abs() < 1e-12 && p[1].abs() < 1e-12);
        for i in 0..200 {
            let (u, v) = (3.2 * i as f64, 2.4 * i as f64);
            let z = 0.3 + 0.01 * i as f64;
            let p = k.deproject((u, v), z).unwrap();
            let (u2, v2) = k.project(p);
            assert!((u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9, "{i}");
            assert_eq!(p[2], z);
        }
        assert!(matches!(
            k.deproject((641.0, 10.0), 1.0),
            Err(DepthError::OutsideImage(..))
        ));
    }

    #[test]
    fn a_model_that_is_not_a_plain_pinhole_is_refused() {
        let new = |fx, coeffs: &[f64]| {
            Intrinsics::new((640, 480), (fx, 600.0), (320.0, 240.0), 0.001, coeffs)
        };
        assert!(new(600.0, &[0.0; 5]).is_ok());
        for e in [
            new(0.0, &[]),
            new(f64::NAN, &[]),
            new(600.0, &[0.1, 0.0, 0.0, 0.0, 0.0]),
            Intrinsics::new((640, 480), (600.0, 600.0), (700.0, 240.0), 0.001, &[]),
            Intrinsics::new((640, 480), (600.0, 600.0), (320.0, 240.0), 0.0, &[]),
            Intrinsics::new((0, 480), (600.0, 600.0), (0.0, 240.0), 0.001, &[]),
        ] {
            assert!(matches!(e, Err(DepthError::Intrinsics(_))), "{e:?}");
        }
    }

    /// A 20 x 20 patch around (u0, v0), each pixel's raw sample from `f(i, u, v)`.
    fn patch(u0: f64, v0: f64, f: impl Fn(usize, f64, f64) -> u16) -> Vec<((f64, f64), u16)> {
        (0..400)
            .map(|i| {
                let (u, v) = (u0 - 10.0 + (i % 20) as f64, v0 - 10.0 + (i / 20) as f64);
                ((u, v), f(i, u, v))
            })
            .collect()
    }

    #[test]
    fn holes_and_flying_pixels_do_not_move_the_palm() {
        let k = d435();
        let palm = 0.6;
        let centre = (k.cx, k.cy + k.fy * 0.25);
        let p = patch(centre.0, centre.1, |i, _, _| {
            if i % 5 == 0 {
                0 // holes
            } else if i % 11 == 1 {
                mm(1.4) // the table behind, through the fingers
            } else if i % 13 == 2 {
                mm(0.6 + 0.05 + wobble(i, 0.03)) // flying pixels at the edge
            } else {
                mm(palm + wobble(i, 0.002))
            }
        });
        let z = palm_depth(&k, centre, &p).unwrap();
        assert!((z - palm).abs() < 0.001, "{z}");
        // The mean would have been pulled far off: the fit's inliers are what hold.
        let valid: Vec<f64> = p
            .iter()
            .filter(|s| s.1 != 0)
            .map(|s| f64::from(s.1) * 0.001)
            .collect();
        let mean = valid.iter().sum::<f64>() / valid.len() as f64;
        assert!((mean - palm).abs() > 0.05, "{mean}");
        let point = k.deproject(centre, z).unwrap();
        assert!((point[1] - 0.25 * z).abs() < 1e-12 && point[0].abs() < 1e-12);
    }

    #[test]
    fn a_palm_seen_at_a_slant_keeps_its_depth_at_the_centre() {
        let k = d435();
        // The plane z = 0.7 + 0.8 x (about 39° from facing the camera), with noise and
        // a third of the patch on the table 40 cm behind.
        let depth_at = |u: f64, v: f64| {
            let (rx, _ry) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
            0.7 / (1.0 - 0.8 * rx)
        };
        let centre = (k.cx + 40.0, k.cy - 20.0);
        let p = patch(centre.0, centre.1, |i, u, v| {
            if i % 3 == 0 {
                mm(depth_at(u, v) + 0.4)
            } else {
                mm(depth_at(u, v) + wobble(i, 0.0015))
            }
        });
        let z = palm_depth(&k, centre, &p).unwrap();
        assert!((z - depth_at(centre.0, centre.1)).abs() < 0.001, "{z}");
        // A median-and-band rule would have called this patch scattered: its depth spans
        // more than the band.
        let span = depth_at(centre.0 + 10.0, centre.1) - depth_at(centre.0 - 10.0, centre.1);
        assert!(span > PALM_BAND, "{span}");
    }

    #[test]
    fn missing_or_ambiguous_depth_is_an_error_never_a_depth() {
        let k = d435();
        let c = (k.cx, k.cy);
        assert_eq!(palm_depth(&k, c, &[]), Err(DepthError::NoSamples));
        assert_eq!(
            palm_depth(&k, c, &patch(c.0, c.1, |_, _, _| 0)),
            Err(DepthError::TooFewValid {
                valid: 0,
                total: 400
            })
        );
        // Out of range counts as missing (a sample at 5 cm is the sensor's minimum-range noise).
        let mostly_holes = patch(c.0, c.1, |i, _, _| match i % 10 {
            0 | 1 => 600,
            2 | 3 => 50,
            _ => 0,
        });
        assert_eq!(
            palm_depth(&k, c, &mostly_holes),
            Err(DepthError::TooFewValid {
                valid: 80,
                total: 400
            })
        );
        let four: Vec<((f64, f64), u16)> = (0..4).map(|i| ((c.0 + i as f64, c.1), 600)).collect();
        assert!(matches!(
            palm_depth(&k, c, &four),
            Err(DepthError::TooFewValid { valid: 4, .. })
        ));
        // Half on the hand, half on the floor beyond its edge: no dominant surface (or, what
        // the fit may find instead, a plane through both seen edge-on).
        let split = patch(c.0, c.1, |_, u, _| if u < c.0 { 500 } else { 900 });
        let r = palm_depth(&k, c, &split);
        assert!(
            matches!(r, Err(DepthError::Scattered { .. } | DepthError::EdgeOn)),
            "{r:?}"
        );
    }
}
