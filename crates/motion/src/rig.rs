//! Joint rotations solved from joint positions, for exporting a motion to rigs (BVH).
//!
//! The rest pose is the motion's first frame, with each bone at its mean length over the
//! motion: every rotation of frame 0 is the identity, and a later frame's rotations carry each
//! bone onto its direction in that frame. A joint with one child swings its bone by the
//! shortest rotation from where its parent's rotation leaves it (no twist is invented); a joint
//! with several children (pelvis, spine3) takes the rotation that maps the frame built from its
//! children's offsets (the up-most child, and the difference of the other two) onto the same
//! frame in this pose, which is exact for a rigid body. End joints keep their parent's rotation.

use crate::features::Joints;
use crate::quat::{cross, matmul3, matvec3, norm, normalize, qbetween, scale, sub, to_matrix, Vec3, MAT_IDENTITY};
use crate::skeleton::{NUM_JOINTS, PARENTS};
use crate::MotionError;

pub type Mat3 = [[f64; 3]; 3];

/// A motion as a rig: fixed offsets and per-frame local rotations.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// Each joint's offset from its parent in the rest pose (the root's is zero).
    pub offsets: [Vec3; NUM_JOINTS],
    /// The root's position per frame.
    pub root: Vec<Vec3>,
    /// Local rotation (row-major, column vectors: `global = parent_global * local`) of every
    /// joint per frame.
    pub local: Vec<[Mat3; NUM_JOINTS]>,
}

fn transpose(m: &Mat3) -> Mat3 {
    let mut t = [[0.0; 3]; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            t[j][i] = *v;
        }
    }
    t
}

/// The orthonormal frame (as matrix columns) of a primary and a secondary direction.
fn frame(primary: Vec3, secondary: Vec3) -> Mat3 {
    let e1 = normalize(primary);
    let e2 = normalize(cross(e1, secondary));
    let e3 = cross(e2, e1);
    [[e1[0], e2[0], e3[0]], [e1[1], e2[1], e3[1]], [e1[2], e2[2], e3[2]]]
}

fn children(j: usize) -> Vec<usize> {
    (0..NUM_JOINTS).filter(|c| PARENTS[*c] == j as i32).collect()
}

/// The two directions a multi-child joint's frame is built from: its up-most child's offset and
/// the difference of the other two children's.
fn frame_directions(kids: &[usize], offset: &dyn Fn(usize) -> Vec3, rest: &[Vec3; NUM_JOINTS]) -> (Vec3, Vec3) {
    let up = *kids.iter().max_by(|a, b| rest[**a][1].abs().total_cmp(&rest[**b][1].abs())).expect("children");
    let others: Vec<usize> = kids.iter().copied().filter(|c| *c != up).collect();
    (offset(up), sub(offset(others[0]), offset(others[1])))
}

/// Solve the rig of `joints` (22 joints per frame, any length of at least one frame).
pub fn solve(joints: &Joints) -> Result<Rig, MotionError> {
    let frames = &joints.frames;
    let first = frames.first().ok_or(MotionError::TooShort { frames: 0, needed: 1 })?;
    if frames.iter().flatten().flatten().any(|v| !v.is_finite()) {
        return Err(MotionError::NotFinite("a joint position".into()));
    }
    let mut offsets = [[0.0; 3]; NUM_JOINTS];
    for j in 1..NUM_JOINTS {
        let p = PARENTS[j] as usize;
        let length = frames.iter().map(|f| norm(sub(f[j], f[p]))).sum::<f64>() / frames.len() as f64;
        let direction = sub(first[j], first[p]);
        if norm(direction) < 1e-9 {
            return Err(MotionError::Degenerate(format!("joint {j} sits on its parent in frame 0")));
        }
        offsets[j] = scale(normalize(direction), length);
    }
    let mut local = Vec::with_capacity(frames.len());
    for pose in frames {
        let mut global = [MAT_IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let parent = if j == 0 { MAT_IDENTITY } else { global[PARENTS[j] as usize] };
            let kids = children(j);
            global[j] = match kids.len() {
                0 => parent,
                1 => {
                    let c = kids[0];
                    let now = matvec3(&parent, offsets[c]);
                    let want = sub(pose[c], pose[j]);
                    if norm(want) < 1e-9 {
                        parent
                    } else {
                        matmul3(&to_matrix(qbetween(now, want)), &parent)
                    }
                }
                _ => {
                    let (a0, b0) = frame_directions(&kids, &|c| offsets[c], &offsets);
                    let (a1, b1) = frame_directions(&kids, &|c| sub(pose[c], pose[j]), &offsets);
                    matmul3(&frame(a1, b1), &transpose(&frame(a0, b0)))
                }
            };
        }
        let mut l = [MAT_IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            l[j] = if j == 0 { global[0] } else { matmul3(&transpose(&global[PARENTS[j] as usize]), &global[j]) };
        }
        local.push(l);
    }
    Ok(Rig { offsets, root: frames.iter().map(|f| f[0]).collect(), local })
}

impl Rig {
    /// Joint positions by forward kinematics.
    pub fn positions(&self) -> Joints {
        let frames = self
            .local
            .iter()
            .zip(&self.root)
            .map(|(local, root)| {
                let mut global = [MAT_IDENTITY; NUM_JOINTS];
                let mut pos = [[0.0; 3]; NUM_JOINTS];
                global[0] = local[0];
                pos[0] = *root;
                for j in 1..NUM_JOINTS {
                    let p = PARENTS[j] as usize;
                    pos[j] = crate::quat::add(pos[p], matvec3(&global[p], self.offsets[j]));
                    global[j] = matmul3(&global[p], &local[j]);
                }
                pos
            })
            .collect();
        Joints { frames }
    }
}

/// `(z, y, x)` Euler angles in degrees with `m = Rz(z) Ry(y) Rx(x)` (BVH's
/// `Zrotation Yrotation Xrotation` channel order).
pub fn euler_zyx_degrees(m: &Mat3) -> [f64; 3] {
    let sy = (-m[2][0]).clamp(-1.0, 1.0);
    let y = sy.asin();
    let (z, x) = if (m[0][0].powi(2) + m[1][0].powi(2)).sqrt() > 1e-9 {
        (m[1][0].atan2(m[0][0]), m[2][1].atan2(m[2][2]))
    } else {
        // Gimbal lock (y = +-90 degrees): put the whole turn about the shared axis in z.
        ((-m[0][1]).atan2(m[1][1]), 0.0)
    };
    [z.to_degrees(), y.to_degrees(), x.to_degrees()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quat::axis_rotation;
    use crate::test_support::*;

    #[test]
    fn euler_angles_round_trip() {
        for (z, y, x) in [(10.0, 20.0, 30.0), (-170.0, 45.0, 5.0), (0.0, -80.0, 120.0)] {
            let m = matmul3(&matmul3(&axis_rotation(2, z), &axis_rotation(1, y)), &axis_rotation(0, x));
            let [a, b, c] = euler_zyx_degrees(&m);
            let back = matmul3(&matmul3(&axis_rotation(2, a), &axis_rotation(1, b)), &axis_rotation(0, c));
            for i in 0..3 {
                for j in 0..3 {
                    assert!((m[i][j] - back[i][j]).abs() < 1e-9);
                }
            }
        }
    }

    /// A rigid skeleton moved by arbitrary local rotations (twists on every joint included)
    /// and a drifting root.
    fn rigid_motion(frames: usize) -> Joints {
        let pose = standing_pose();
        let mut offsets = [[0.0; 3]; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            offsets[j] = sub(pose[j], pose[PARENTS[j] as usize]);
        }
        let local = (0..frames)
            .map(|t| {
                let mut l = [MAT_IDENTITY; NUM_JOINTS];
                for (j, m) in l.iter_mut().enumerate() {
                    let a = (t as f64 * 0.3 + j as f64).sin() * 40.0;
                    *m = matmul3(&matmul3(&axis_rotation(2, a), &axis_rotation(1, 0.7 * a + 10.0)), &axis_rotation(0, -0.5 * a));
                }
                l
            })
            .collect();
        let root = (0..frames).map(|t| [0.02 * t as f64, 0.9, 0.05 * t as f64]).collect();
        Rig { offsets, root, local }.positions()
    }

    #[test]
    fn a_rigid_motion_comes_back_exactly() {
        let joints = rigid_motion(40);
        let rig = solve(&joints).unwrap();
        let back = rig.positions();
        let worst =
            joints.frames.iter().zip(&back.frames).flat_map(|(a, b)| a.iter().zip(b).map(|(p, q)| norm(sub(*p, *q)))).fold(0.0, f64::max);
        assert!(worst < 1e-6, "{worst}");
        for j in 1..NUM_JOINTS {
            let d: f64 =
                (0..3).flat_map(|a| (0..3).map(move |b| (a, b))).map(|(a, b)| (rig.local[0][j][a][b] - MAT_IDENTITY[a][b]).abs()).sum();
            assert!(d < 1e-9, "frame 0 is the rest pose (joint {j}: {d})");
        }
        assert!(solve(&Joints { frames: vec![] }).is_err());
    }
}
