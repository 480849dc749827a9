//! A depth camera looking at a model hand, for the tests and the synthetic clips that check the
//! tracker without a camera: the hand's landmarks projected through known intrinsics, and a
//! rendered depth image (the palm as a flat plate over the table) with the faults of a real
//! one: noise, holes, and flying pixels at the hand's edge.

use crate::calibration::Rigid;
use crate::camera::BridgeHand;
use crate::depth::Intrinsics;
use crate::geometry::{cross, dot3, norm3, scale3, sub3, Quat};
use crate::random::{normal, uniform, SplitMix64};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The palm plate in the hand's own frame (metres): across x, from the wrist along y.
const PLATE_X: f64 = 0.035;
const PLATE_Y: (f64, f64) = (-0.01, 0.085);

/// What the camera sees and how badly.
#[derive(Debug, Clone, Copy)]
pub struct Faults {
    /// Depth noise, metres (standard deviation).
    pub noise: f64,
    /// Share of pixels with no depth.
    pub holes: f64,
    /// Pixels within this many pixels of the palm's outline mix palm and table.
    pub flying_band_px: f64,
}

impl Default for Faults {
    fn default() -> Faults {
        Faults {
            noise: 0.0015,
            holes: 0.03,
            flying_band_px: 1.5,
        }
    }
}

pub struct SyntheticCamera {
    pub k: Intrinsics,
    pub camera_to_table: Rigid,
}

impl SyntheticCamera {
    /// A D435-like camera 75 cm over the table's near edge, looking down and away.
    pub fn over_table() -> SyntheticCamera {
        let x = Vector3::new(1.0, 0.0, 0.0);
        let z = Vector3::new(0.0, 0.55, -0.835).normalize();
        let y = z.cross(&x);
        SyntheticCamera {
            k: Intrinsics::new((640, 480), (615.2, 615.7), (321.4, 238.9), 0.001, &[0.0; 5])
                .expect("valid intrinsics"),
            camera_to_table: Rigid {
                rotation: Rotation3::from_matrix(&Matrix3::from_columns(&[x, y, z])),
                translation: Vector3::new(0.0, -0.05, 0.75),
            },
        }
    }

    /// The D435-like camera at `eye` (table frame) looking at `target`, image rows downward.
    pub fn looking_at(eye: [f64; 3], target: [f64; 3]) -> SyntheticCamera {
        let z = (Vector3::from(target) - Vector3::from(eye)).normalize();
        let x = z.cross(&Vector3::z()).normalize();
        let y = z.cross(&x);
        SyntheticCamera {
            camera_to_table: Rigid {
                rotation: Rotation3::from_matrix(&Matrix3::from_columns(&[x, y, z])),
                translation: Vector3::from(eye),
            },
            ..SyntheticCamera::over_table()
        }
    }

    /// The table point (z = 0) seen at pixel (u, v), if the ray meets the table.
    pub fn table_point(&self, (u, v): (f64, f64)) -> Option<[f64; 3]> {
        let k = &self.k;
        let d = self
            .camera_to_table
            .rotate([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0]);
        let o = self.camera_to_table.apply([0.0; 3]);
        let t = -o[2] / d[2];
        (d[2].abs() > 1e-9 && t > 0.0).then(|| [o[0] + t * d[0], o[1] + t * d[1], 0.0])
    }

    /// A hand orientation with its palm (z) toward the camera, turned by `turn` about the
    /// view and tilted by `tilt` from it (radians).
    pub fn facing(&self, turn: f64, tilt: f64) -> Quat {
        let r = self.camera_to_table.rotation;
        let toward = -(r * Vector3::z());
        let x = r * Vector3::x();
        let base = Rotation3::from_matrix(&Matrix3::from_columns(&[x, toward.cross(&x), toward]));
        let q = UnitQuaternion::from_rotation_matrix(
            &(base * Rotation3::from_euler_angles(tilt, 0.0, turn)),
        );
        [q.w, q.i, q.j, q.k]
    }

    /// What MediaPipe would report of these table-frame landmarks of a right (or left) hand:
    /// their pixels, and the landmarks in the camera's axes about their centre. The label is
    /// MediaPipe's (mirrored-image) one.
    pub fn hand(&self, table: &[[f64; 3]], left: bool) -> BridgeHand {
        let to_cam = self.camera_to_table.inverse();
        let cam: Vec<[f64; 3]> = table.iter().map(|p| to_cam.apply(*p)).collect();
        let n = cam.len() as f64;
        let centre: [f64; 3] = std::array::from_fn(|i| cam.iter().map(|p| p[i]).sum::<f64>() / n);
        BridgeHand {
            label: if left { "Right" } else { "Left" }.into(),
            score: 0.95,
            pixels: cam
                .iter()
                .map(|p| {
                    let (u, v) = self.k.project(*p);
                    [u, v]
                })
                .collect(),
            world: cam.iter().map(|p| sub3(*p, centre)).collect(),
        }
    }

    /// [`SyntheticCamera::hand`] as a detector reports it: Gaussian noise on every pixel
    /// landmark (`pixel_sd`, pixels) and world landmark (`world_sd`, metres).
    pub fn noisy_hand(
        &self,
        table: &[[f64; 3]],
        left: bool,
        (pixel_sd, world_sd): (f64, f64),
        rng: &mut SplitMix64,
    ) -> BridgeHand {
        let mut h = self.hand(table, left);
        for p in h.pixels.iter_mut().flatten() {
            *p += pixel_sd * normal(rng);
        }
        for p in h.world.iter_mut().flatten() {
            *p += world_sd * normal(rng);
        }
        h
    }

    /// The aligned depth image (raw units, row-major) of the table (z = 0) with the hand's
    /// palm plate over it, if there is a hand.
    pub fn depth(
        &self,
        hand: Option<&[[f64; 3]]>,
        faults: Faults,
        rng: &mut SplitMix64,
    ) -> Vec<u16> {
        let k = &self.k;
        let to_cam = self.camera_to_table.inverse();
        // The table plane in the camera frame: n·p = d.
        let tn = to_cam.rotate([0.0, 0.0, 1.0]);
        let td = dot3(tn, to_cam.apply([0.0; 3]));
        // The palm plate's frame in the camera frame.
        let plate = hand.map(|l| {
            let (o, a, b) = (to_cam.apply(l[0]), to_cam.apply(l[5]), to_cam.apply(l[17]));
            let across = sub3(a, b);
            let x = scale3(across, 1.0 / norm3(across));
            let along = sub3(to_cam.apply(l[9]), o);
            let y_raw = sub3(along, scale3(x, dot3(along, x)));
            let y = scale3(y_raw, 1.0 / norm3(y_raw));
            (o, x, y, cross(x, y))
        });
        let hit = |n: [f64; 3], d: f64, ray: [f64; 3]| {
            let den = dot3(n, ray);
            (den.abs() > 1e-9).then(|| d / den).filter(|t| *t > 0.0)
        };
        let (w, h) = (k.width as usize, k.height as usize);
        let mut out = vec![0u16; w * h];
        for (i, px) in out.iter_mut().enumerate() {
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let ray = [(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0];
            let table = hit(tn, td, ray);
            // The palm's depth here, and how far inside its outline (pixels; < 0 outside).
            let palm = plate.and_then(|(o, x, y, z)| {
                let t = hit(z, dot3(z, o), ray)?;
                let p = scale3(ray, t);
                let (lx, ly) = (dot3(sub3(p, o), x), dot3(sub3(p, o), y));
                let inside_m = (PLATE_X - lx.abs()).min(ly - PLATE_Y.0).min(PLATE_Y.1 - ly);
                Some((t, inside_m * k.fx / t))
            });
            let z = match (palm, table) {
                (Some((pz, inside)), Some(tz)) if inside.abs() <= faults.flying_band_px => {
                    // A flying pixel: somewhere between the palm and the table.
                    pz + uniform(rng) * (tz - pz)
                }
                (Some((pz, inside)), _) if inside > 0.0 => pz,
                (_, Some(tz)) => tz,
                _ => continue,
            };
            if uniform(rng) < faults.holes {
                continue;
            }
            let z = z + faults.noise * normal(rng);
            *px = (z / k.depth_scale).round().clamp(0.0, f64::from(u16::MAX)) as u16;
        }
        out
    }
}
