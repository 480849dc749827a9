//! Depth geometry for an RGB-D camera bridge: the bridge (Python, sensor I/O only) sends pixel
//! landmarks, the raw 16-bit depth samples of the palm's patch and the camera's intrinsics;
//! everything metric is done here. The depth image is aligned to the colour image, so one
//! pinhole model serves both.
//!
//! - [`Intrinsics::deproject`]: pixel (u, v) at depth z to the camera frame (x right, y down,
//!   z forward, metres), as `rs2_deproject_pixel_to_point` does for an undistorted model. A
//!   model with distortion coefficients is refused rather than silently treated as pinhole.
//! - [`palm_depth`]: holes (0) and samples outside the sensor's range are dropped; the median
//!   of the rest is taken, and every sample farther from it than [`PALM_BAND`] is dropped as a
//!   flying pixel (a pixel at the hand's edge that mixes hand and background) or background
//!   seen through the fingers; the median of what remains is the palm's depth. Too few samples,
//!   or a patch with no dominant surface, is an error with its reason: never a made-up depth.

/// Samples within this distance of the patch's median are the palm (a palm facing the camera
/// is within a centimetre of flat; a finger's width in front of it still counts).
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
    #[error("pixel ({0}, {1}) is outside the {2}x{3} image")]
    OutsideImage(f64, f64, u32, u32),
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

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The palm's depth (metres) from the raw samples of its patch.
pub fn palm_depth(samples: &[u16], depth_scale: f64) -> Result<f64, DepthError> {
    if samples.is_empty() {
        return Err(DepthError::NoSamples);
    }
    let mut valid: Vec<f64> = samples
        .iter()
        .filter(|s| **s != 0)
        .map(|s| f64::from(*s) * depth_scale)
        .filter(|z| (RANGE.0..=RANGE.1).contains(z))
        .collect();
    let total = samples.len();
    if valid.len() < MIN_SAMPLES || (valid.len() as f64) < MIN_VALID_SHARE * total as f64 {
        return Err(DepthError::TooFewValid {
            valid: valid.len(),
            total,
        });
    }
    let centre = median(&mut valid);
    let mut near: Vec<f64> = valid
        .iter()
        .copied()
        .filter(|z| (z - centre).abs() <= PALM_BAND)
        .collect();
    // The palm must be most of what the patch sees: otherwise the median fell between two
    // surfaces (a hand over the table's edge) and no depth is trustworthy.
    if 2 * near.len() <= valid.len() {
        return Err(DepthError::Scattered {
            kept: near.len(),
            valid: valid.len(),
        });
    }
    Ok(median(&mut near))
}

/// The palm centre in the camera frame: its pixel deprojected at the patch's robust depth.
pub fn palm_point(
    k: &Intrinsics,
    pixel: (f64, f64),
    patch: &[u16],
) -> Result<[f64; 3], DepthError> {
    k.deproject(pixel, palm_depth(patch, k.depth_scale)?)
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

    #[test]
    fn holes_and_flying_pixels_do_not_move_the_palm() {
        let palm = 0.6;
        let mut patch: Vec<u16> = (0..200).map(|i| mm(palm + wobble(i, 0.002))).collect();
        for i in (0..200).step_by(5) {
            patch[i] = 0; // holes
        }
        for i in (1..200).step_by(11) {
            patch[i] = mm(1.4); // the table behind, through the fingers
        }
        for i in (2..200).step_by(13) {
            patch[i] = mm(0.6 + 0.05 + wobble(i, 0.03)); // flying pixels at the edge
        }
        let z = palm_depth(&patch, 0.001).unwrap();
        assert!((z - palm).abs() < 0.001, "{z}");
        // The mean would have been pulled far off: the median and the band are what hold.
        let valid: Vec<f64> = patch
            .iter()
            .filter(|s| **s != 0)
            .map(|s| f64::from(*s) * 0.001)
            .collect();
        let mean = valid.iter().sum::<f64>() / valid.len() as f64;
        assert!((mean - palm).abs() > 0.05, "{mean}");
        let k = d435();
        let p = palm_point(&k, (k.cx, k.cy + k.fy * 0.25), &patch).unwrap();
        assert!((p[1] - 0.25 * z).abs() < 1e-12 && p[0].abs() < 1e-12);
    }

    #[test]
    fn missing_or_ambiguous_depth_is_an_error_never_a_depth() {
        assert_eq!(palm_depth(&[], 0.001), Err(DepthError::NoSamples));
        assert_eq!(
            palm_depth(&[0; 50], 0.001),
            Err(DepthError::TooFewValid {
                valid: 0,
                total: 50
            })
        );
        // Out of range counts as missing (a sample at 5 cm is the sensor's minimum-range noise).
        let mut mostly_holes = vec![0u16; 100];
        mostly_holes[..20].fill(600);
        mostly_holes[20..40].fill(50);
        assert_eq!(
            palm_depth(&mostly_holes, 0.001),
            Err(DepthError::TooFewValid {
                valid: 20,
                total: 100
            })
        );
        assert!(matches!(
            palm_depth(&[600, 601, 602, 0], 0.001),
            Err(DepthError::TooFewValid { valid: 3, .. })
        ));
        // Half on the hand, half on the floor beyond it: no dominant surface.
        let split: Vec<u16> = (0..100)
            .map(|i| if i % 2 == 0 { 500 } else { 900 })
            .collect();
        assert!(matches!(
            palm_depth(&split, 0.001),
            Err(DepthError::Scattered { .. })
        ));
    }
}
