//! Small f64 vector and quaternion helpers for the array (non-tensor) code paths.
//! Quaternions are `[w, x, y, z]`, as in HumanML3D.

pub type Vec3 = [f64; 3];
pub type Quat = [f64; 4];

pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

pub fn normalize(a: Vec3) -> Vec3 {
    scale(a, 1.0 / norm(a))
}

pub fn lerp(a: Vec3, b: Vec3, t: f64) -> Vec3 {
    add(a, scale(sub(b, a), t))
}

pub fn qmul(a: Quat, b: Quat) -> Quat {
    let [w1, x1, y1, z1] = a;
    let [w2, x2, y2, z2] = b;
    [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]
}

/// Conjugate, which is the inverse for unit quaternions.
pub fn qinv(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Rotate `v` by the unit quaternion `q`: `v + 2 (w (u x v) + u x (u x v))`.
pub fn qrot(q: Quat, v: Vec3) -> Vec3 {
    let u = [q[1], q[2], q[3]];
    let uv = cross(u, v);
    let uuv = cross(u, uv);
    add(v, scale(add(scale(uv, q[0]), uuv), 2.0))
}

/// The shortest rotation taking direction `a` onto direction `b` (HumanML3D's `qbetween`).
pub fn qbetween(a: Vec3, b: Vec3) -> Quat {
    let v = cross(a, b);
    let w = (dot(a, a) * dot(b, b)).sqrt() + dot(a, b);
    let n = (w * w + dot(v, v)).sqrt();
    [w / n, v[0] / n, v[1] / n, v[2] / n]
}

/// Rotation matrix of a unit quaternion, row-major.
pub fn to_matrix(q: Quat) -> [[f64; 3]; 3] {
    let [w, x, y, z] = q;
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// Continuous 6D rotation (Zhou et al. 2019): the first two columns of the rotation matrix,
/// laid out as `[m00, m10, m20, m01, m11, m21]`.
pub fn to_cont6d(q: Quat) -> [f64; 6] {
    let m = to_matrix(q);
    [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]]
}

/// Rotation about +Y whose quaternion is `(cos a, 0, sin a, 0)`. Note `a` is the half angle:
/// HumanML3D's root-rotation feature integrates to this quantity directly.
pub fn y_rotation_half_angle(a: f64) -> Quat {
    [a.cos(), 0.0, a.sin(), 0.0]
}

/// Rotation matrix (row-major) about one axis, angle in degrees.
pub fn axis_rotation(axis: usize, degrees: f64) -> [[f64; 3]; 3] {
    let (s, c) = degrees.to_radians().sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

pub fn matmul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

pub fn matvec3(m: &[[f64; 3]; 3], v: Vec3) -> Vec3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

pub const MAT_IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: Vec3) -> bool {
        norm(sub(a, b)) < 1e-12
    }

    #[test]
    fn qbetween_maps_a_onto_b() {
        let a = normalize([0.3, -0.2, 0.9]);
        let b = normalize([-0.5, 0.1, 0.4]);
        assert!(close(qrot(qbetween(a, b), a), b));
    }

    #[test]
    fn matrix_agrees_with_qrot() {
        let q = qbetween(normalize([1.0, 2.0, 3.0]), normalize([-2.0, 0.5, 1.0]));
        let v = [0.7, -1.1, 0.2];
        assert!(close(matvec3(&to_matrix(q), v), qrot(q, v)));
        assert!(close(qrot(qmul(q, qinv(q)), v), v));
    }

    #[test]
    fn half_angle_y_rotation_turns_z_towards_x() {
        // Half angle pi/4 is a 90 degree turn: +Z goes to +X.
        let q = y_rotation_half_angle(std::f64::consts::FRAC_PI_4);
        assert!(close(qrot(q, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]));
        let m = axis_rotation(1, 90.0);
        assert!(close(matvec3(&m, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]));
    }
}
