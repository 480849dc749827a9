//! The one place where the study's frames and units meet Kinova's.
//!
//! - **Position**: the study works in the table frame (metres, z up, the MICO's base at
//!   `Scene::robot_base`). Kinova's Cartesian positions are metres in the arm's base frame
//!   (kinova-ros' README: origin where the base's bottom plane meets its axis, z up, +x to the
//!   left and +y toward a person facing the base panel). [`BaseFrame`] places that frame in the
//!   table frame: its origin and its turn about the vertical (`yaw`).
//! - **Orientation**: the study uses unit quaternions (w, x, y, z); Kinova uses Euler angles
//!   `ThetaX, ThetaY, ThetaZ`, radians, in the XYZ convention kinova-ros converts with
//!   (`EulerXYZ2Matrix3x3`): R = Rx(θx) · Ry(θy) · Rz(θz).
//! - **Fingers**: the study's finger targets are already in Kinova's finger units (kinova-ros:
//!   "0 to about 6800"), so they pass as they are, clamped to that range, as `f32`.
//! - **Velocities** (`CARTESIAN_VELOCITY` points) are vectors: turned into the base frame, not
//!   moved.

use crate::types::{CartesianInfo, FingersPosition};

/// A unit quaternion, w first.
pub type Quat = [f64; 4];

/// The largest finger value the driver sends (a closed MICO finger).
pub const FINGER_MAX: f64 = 6800.0;

/// The rotation `a` after `b` (Hamilton product).
pub fn compose(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn about(axis: usize, angle: f64) -> Quat {
    let mut q = [(angle / 2.0).cos(), 0.0, 0.0, 0.0];
    q[axis + 1] = (angle / 2.0).sin();
    q
}

fn rotate(q: Quat, v: [f64; 3]) -> [f64; 3] {
    let p = compose(
        compose(q, [0.0, v[0], v[1], v[2]]),
        [q[0], -q[1], -q[2], -q[3]],
    );
    [p[1], p[2], p[3]]
}

/// The unit quaternion turning by |v| radians about v.
pub fn from_rotation_vector(v: [f64; 3]) -> Quat {
    let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if angle < 1e-15 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let s = (angle / 2.0).sin() / angle;
    [(angle / 2.0).cos(), v[0] * s, v[1] * s, v[2] * s]
}

/// The rotation vector (axis × angle, angle in [0, π]) of the unit quaternion `q`.
pub fn rotation_vector(q: Quat) -> [f64; 3] {
    let q = if q[0] < 0.0 { q.map(|v| -v) } else { q };
    let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if s < 1e-15 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.atan2(q[0]);
    [q[1] * angle / s, q[2] * angle / s, q[3] * angle / s]
}

/// The rotation R = Rx(tx) · Ry(ty) · Rz(tz) as a unit quaternion.
pub fn quat_from_euler_xyz([tx, ty, tz]: [f64; 3]) -> Quat {
    compose(compose(about(0, tx), about(1, ty)), about(2, tz))
}

/// The Euler-XYZ angles of `q` (unit): θy in [−π/2, π/2], θx and θz in (−π, π].
pub fn euler_xyz_from_quat(q: Quat) -> [f64; 3] {
    let [w, x, y, z] = q;
    // The matrix entries the angles come from (R = Rx Ry Rz: r13 = sin θy, r23 = −cos θy sin θx,
    // r33 = cos θy cos θx, r12 = −cos θy sin θz, r11 = cos θy cos θz).
    let r11 = 1.0 - 2.0 * (y * y + z * z);
    let r12 = 2.0 * (x * y - w * z);
    let r13 = 2.0 * (x * z + w * y);
    let r23 = 2.0 * (y * z - w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    let ty = r13.clamp(-1.0, 1.0).asin();
    if r13.abs() > 1.0 - 1e-12 {
        // Gimbal lock: θx and θz turn about the same axis; put it all in θx.
        let r21 = 2.0 * (x * y + w * z);
        let r22 = 1.0 - 2.0 * (x * x + z * z);
        return [r21.atan2(r22), ty, 0.0];
    }
    [(-r23).atan2(r33), ty, (-r12).atan2(r11)]
}

/// Kinova's base frame in the table frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseFrame {
    /// The base frame's origin in the table frame, m.
    pub origin: [f64; 3],
    /// The base frame's turn about the table's z axis, rad: its x axis is the table's x axis
    /// turned by `yaw`.
    pub yaw: f64,
}

impl BaseFrame {
    fn turn(&self) -> Quat {
        about(2, self.yaw)
    }

    /// A table-frame pose as Kinova's Cartesian values.
    pub fn to_kinova(&self, position: [f64; 3], orientation: Quat) -> CartesianInfo {
        let inv = {
            let t = self.turn();
            [t[0], -t[1], -t[2], -t[3]]
        };
        let d = std::array::from_fn(|i| position[i] - self.origin[i]);
        let p = rotate(inv, d);
        let e = euler_xyz_from_quat(compose(inv, orientation));
        CartesianInfo {
            x: p[0] as f32,
            y: p[1] as f32,
            z: p[2] as f32,
            theta_x: e[0] as f32,
            theta_y: e[1] as f32,
            theta_z: e[2] as f32,
        }
    }

    /// Kinova's Cartesian values as a table-frame pose (the quaternion with w ≥ 0).
    pub fn from_kinova(&self, c: &CartesianInfo) -> ([f64; 3], Quat) {
        let t = self.turn();
        let p = rotate(t, [c.x as f64, c.y as f64, c.z as f64]);
        let q = compose(
            t,
            quat_from_euler_xyz([c.theta_x as f64, c.theta_y as f64, c.theta_z as f64]),
        );
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let s = if q[0] < 0.0 { -1.0 / n } else { 1.0 / n };
        (
            std::array::from_fn(|i| self.origin[i] + p[i]),
            q.map(|v| v * s),
        )
    }

    /// A table-frame vector (a velocity) in the base frame.
    pub fn vector_to_kinova(&self, v: [f64; 3]) -> [f64; 3] {
        let t = self.turn();
        rotate([t[0], -t[1], -t[2], -t[3]], v)
    }
}

/// The study's finger targets as the SDK's finger values.
pub fn fingers_to_sdk(turns: [f64; 3]) -> FingersPosition {
    let f = turns.map(|t| t.clamp(0.0, FINGER_MAX) as f32);
    FingersPosition {
        finger1: f[0],
        finger2: f[1],
        finger3: f[2],
    }
}

/// The SDK's finger values in the study's units.
pub fn fingers_from_sdk(f: &FingersPosition) -> [f64; 3] {
    [f.finger1 as f64, f.finger2 as f64, f.finger3 as f64]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    fn same_rotation(a: Quat, b: Quat) -> bool {
        let d: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        d.abs() > 1.0 - 1e-9
    }

    #[test]
    fn euler_xyz_is_kinovas_matrix() {
        // kinova-ros' EulerXYZ2Matrix3x3, first row: (cz·cy, −sz·cy, sy); third column:
        // (sy, −cy·sx, cy·cx).
        let (tx, ty, tz) = (0.3, -0.7, 1.9);
        let q = quat_from_euler_xyz([tx, ty, tz]);
        let col = |v: [f64; 3]| rotate(q, v);
        let (x, z) = (col([1.0, 0.0, 0.0]), col([0.0, 0.0, 1.0]));
        let y = col([0.0, 1.0, 0.0]);
        let (sx, cx, sy, cy, sz, cz) = (tx.sin(), tx.cos(), ty.sin(), ty.cos(), tz.sin(), tz.cos());
        assert!(close(&[x[0], y[0], z[0]], &[cz * cy, -sz * cy, sy], 1e-12));
        assert!(close(&[z[0], z[1], z[2]], &[sy, -cy * sx, cy * cx], 1e-12));
    }

    #[test]
    fn euler_round_trips_including_gimbal_lock() {
        for e in [
            [0.3, -0.7, 1.9],
            [-3.0, 1.2, -0.1],
            [0.0, 0.0, 0.0],
            [PI, 0.2, -PI / 3.0],
        ] {
            let q = quat_from_euler_xyz(e);
            assert!(
                same_rotation(quat_from_euler_xyz(euler_xyz_from_quat(q)), q),
                "{e:?}"
            );
        }
        let locked = quat_from_euler_xyz([0.4, FRAC_PI_2, 0.3]);
        let e = euler_xyz_from_quat(locked);
        assert!(same_rotation(quat_from_euler_xyz(e), locked), "{e:?}");
    }

    #[test]
    fn table_poses_round_trip_through_the_base_frame() {
        let frame = BaseFrame {
            origin: [0.1, -0.05, 0.0],
            yaw: PI,
        };
        let q = quat_from_euler_xyz([0.2, 0.5, -1.0]);
        let c = frame.to_kinova([0.0, 0.45, 0.3], q);
        // Turned half a turn: the table's +y (the cup) is the base's −y.
        assert!(close(
            &[c.x as f64, c.y as f64, c.z as f64],
            &[0.1, -0.5, 0.3],
            1e-6
        ));
        let (p, back) = frame.from_kinova(&c);
        assert!(close(&p, &[0.0, 0.45, 0.3], 1e-6));
        assert!(same_rotation(back, q));
        assert!(close(
            &frame.vector_to_kinova([1.0, 0.0, 0.0]),
            &[-1.0, 0.0, 0.0],
            1e-12
        ));
    }

    #[test]
    fn rotation_vectors_round_trip() {
        for v in [[0.3, -0.2, 0.1], [0.0, 0.0, 3.0], [0.0; 3]] {
            let back = rotation_vector(from_rotation_vector(v));
            assert!(close(&back, &v, 1e-12), "{v:?} -> {back:?}");
        }
        let q = compose(about(2, 0.5), about(2, 0.25));
        assert!(close(&rotation_vector(q), &[0.0, 0.0, 0.75], 1e-12));
    }

    #[test]
    fn fingers_pass_in_kinova_units_clamped() {
        let f = fingers_to_sdk([-5.0, 3400.0, 9000.0]);
        assert_eq!(fingers_from_sdk(&f), [0.0, 3400.0, FINGER_MAX]);
    }
}
