//! Small pose helpers shared by the simulated arm, world and operator (quaternions w, x, y, z).

pub type Quat = [f64; 4];

pub fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `v` shortened to length `max` if it is longer.
pub fn clamp_norm3(v: [f64; 3], max: f64) -> [f64; 3] {
    let n = norm3(v);
    if n > max {
        v.map(|x| x * max / n)
    } else {
        v
    }
}

pub fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn scale3(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `None` for a zero or non-finite quaternion.
pub fn normalize(q: Quat) -> Option<Quat> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    (n.is_finite() && n > 1e-12).then(|| q.map(|v| v / n))
}

/// The rotation angle from `a` to `b` (both unit), in [0, π].
pub fn angle_between(a: Quat, b: Quat) -> f64 {
    let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]).abs();
    2.0 * d.min(1.0).acos()
}

/// Spherical interpolation from `a` to `b` (unit) by fraction `t` in [0, 1], the short way.
pub fn slerp(a: Quat, b: Quat, t: f64) -> Quat {
    let mut d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    let b = if d < 0.0 {
        d = -d;
        b.map(|v| -v)
    } else {
        b
    };
    if d > 0.9995 {
        let q = std::array::from_fn(|i| a[i] + t * (b[i] - a[i]));
        return normalize(q).unwrap_or(a);
    }
    let theta = d.min(1.0).acos();
    let (sa, sb) = (((1.0 - t) * theta).sin(), (t * theta).sin());
    let s = theta.sin();
    std::array::from_fn(|i| (a[i] * sa + b[i] * sb) / s)
}

/// Unit quaternion of a rotation matrix given by its columns.
pub fn quat_from_columns(x: [f64; 3], y: [f64; 3], z: [f64; 3]) -> Option<Quat> {
    let (m00, m11, m22) = (x[0], y[1], z[2]);
    let trace = m00 + m11 + m22;
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (y[2] - z[1]) / s,
            (z[0] - x[2]) / s,
            (x[1] - y[0]) / s,
        ]
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        [
            (y[2] - z[1]) / s,
            0.25 * s,
            (y[0] + x[1]) / s,
            (z[0] + x[2]) / s,
        ]
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        [
            (z[0] - x[2]) / s,
            (y[0] + x[1]) / s,
            0.25 * s,
            (z[1] + y[2]) / s,
        ]
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        [
            (x[1] - y[0]) / s,
            (z[0] + x[2]) / s,
            (z[1] + y[2]) / s,
            0.25 * s,
        ]
    };
    normalize(q)
}

/// Rotates `v` by the unit quaternion `q`.
pub fn rotate(q: Quat, v: [f64; 3]) -> [f64; 3] {
    let u = [q[1], q[2], q[3]];
    let t = scale3(cross(u, v), 2.0);
    add3(add3(v, scale3(t, q[0])), cross(u, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slerp_and_angles_agree() {
        let a = [1.0, 0.0, 0.0, 0.0];
        let half = std::f64::consts::FRAC_PI_4;
        let b = [half.cos(), 0.0, 0.0, half.sin()]; // 90° about z
        assert!((angle_between(a, b) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let m = slerp(a, b, 0.5);
        assert!((angle_between(a, m) - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
        // The same rotation as −b: the short way.
        assert!(
            (angle_between(a, slerp(a, b.map(|v| -v), 1.0)) - angle_between(a, b)).abs() < 1e-9
        );
        let r = rotate(b, [1.0, 0.0, 0.0]);
        assert!((r[0]).abs() < 1e-12 && (r[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn columns_to_quaternion_round_trips() {
        for q in [
            [1.0, 0.0, 0.0, 0.0],
            normalize([0.2, 0.9, -0.3, 0.1]).unwrap(),
            normalize([0.0, 0.0, 1.0, 0.0]).unwrap(),
            normalize([0.1, -0.2, 0.3, 0.9]).unwrap(),
        ] {
            let cols = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]].map(|e| rotate(q, e));
            let back = quat_from_columns(cols[0], cols[1], cols[2]).unwrap();
            assert!(angle_between(q, back) < 1e-9, "{q:?} {back:?}");
        }
    }
}
