//! Putting any 22-joint motion onto HumanML3D's conventions: its uniform skeleton, the floor at
//! y = 0, the start at the origin facing +Z, 20 fps. Also mirroring (left <-> right).

use crate::features::{Joints, Pose};
use crate::quat::{cross, lerp, norm, normalize, qbetween, qrot, scale, sub, Quat};
use crate::skeleton::{HUMANML3D_BONE_LENGTHS, MIRROR, NUM_JOINTS, PARENTS};
use crate::MotionError;

/// Bone length (to the parent) of every joint in one pose; 0 for the pelvis.
pub fn bone_lengths(pose: &Pose) -> [f64; NUM_JOINTS] {
    std::array::from_fn(|j| if j == 0 { 0.0 } else { norm(sub(pose[j], pose[PARENTS[j] as usize])) })
}

/// Re-pose the motion on a skeleton with the given bone lengths, keeping every bone's
/// direction (HumanML3D's `uniform_skeleton`). The root trajectory is scaled by the ratio of
/// the right shin + thigh lengths, measured on the first frame as HumanML3D does.
pub fn uniform_skeleton(joints: &Joints, target: &[f64; NUM_JOINTS]) -> Result<Joints, MotionError> {
    let first = joints.frames.first().ok_or(MotionError::TooShort { frames: 0, needed: 1 })?;
    let source = bone_lengths(first);
    let leg = source[5] + source[8];
    if leg < 1e-9 {
        return Err(MotionError::Degenerate("the right leg has zero length on frame 0".into()));
    }
    let ratio = (target[5] + target[8]) / leg;
    let mut frames = Vec::with_capacity(joints.len());
    for (t, pose) in joints.frames.iter().enumerate() {
        let out = with_bone_lengths(pose, target).map_err(|j| {
            MotionError::Degenerate(format!(
                "bone {} -> {} has zero length on frame {t}, and so has every joint after it",
                crate::skeleton::JOINT_NAMES[PARENTS[j] as usize],
                crate::skeleton::JOINT_NAMES[j]
            ))
        })?;
        // The root trajectory scales with the legs; the rest follows it.
        let shift = sub(scale(pose[0], ratio), pose[0]);
        frames.push(out.map(|p| crate::quat::add(p, shift)));
    }
    Ok(Joints { frames })
}

/// `pose` with every bone at `lengths`, each bone's direction kept ([`bone_direction`]) and the
/// root where it is; `Err(j)` names the first joint whose bone and chain below have no length.
pub fn with_bone_lengths(pose: &Pose, lengths: &[f64; NUM_JOINTS]) -> Result<Pose, usize> {
    let mut out = [[0.0; 3]; NUM_JOINTS];
    out[0] = pose[0];
    // Parents come before children in SMPL order, so one pass suffices.
    for j in 1..NUM_JOINTS {
        let direction = bone_direction(pose, j).ok_or(j)?;
        out[j] = crate::quat::add(out[PARENTS[j] as usize], scale(direction, lengths[j]));
    }
    Ok(out)
}

/// The unit direction of the bone from `j`'s parent to `j`. Where the source skeleton puts the
/// two at the same place (real exports do: CMU's collars sit on the upper spine), the direction
/// from the parent to the first joint further down the chain that is elsewhere (the shoulder):
/// the joint then lies on the way there, at its own bone length.
fn bone_direction(pose: &Pose, j: usize) -> Option<[f64; 3]> {
    let p = PARENTS[j] as usize;
    let mut k = j;
    loop {
        let bone = sub(pose[k], pose[p]);
        let len = norm(bone);
        if len >= 1e-9 {
            return Some(scale(bone, 1.0 / len));
        }
        // The first child in SMPL order continues the chain (spine3 -> neck, collar -> shoulder).
        k = (k + 1..NUM_JOINTS).find(|c| PARENTS[*c] as usize == k)?;
    }
}

/// [`uniform_skeleton`] onto HumanML3D's bone lengths.
pub fn to_humanml3d_skeleton(joints: &Joints) -> Result<Joints, MotionError> {
    uniform_skeleton(joints, &HUMANML3D_BONE_LENGTHS)
}

/// The horizontal direction a pose faces, from the hips and shoulders
/// (`(r_hip - l_hip) + (r_shoulder - l_shoulder)`, turned 90 degrees about +Y).
pub fn facing_direction(pose: &Pose) -> [f64; 3] {
    let across = crate::quat::add(sub(pose[2], pose[1]), sub(pose[17], pose[16]));
    let forward = cross([0.0, 1.0, 0.0], normalize(across));
    normalize(forward)
}

/// Floor at y = 0 (lowest joint over the clip), first root at the origin, first frame facing +Z.
pub fn canonicalize(joints: &Joints) -> Result<Joints, MotionError> {
    let first = joints.frames.first().ok_or(MotionError::TooShort { frames: 0, needed: 1 })?;
    let floor = joints.frames.iter().flat_map(|p| p.iter().map(|v| v[1])).fold(f64::INFINITY, f64::min);
    let origin = [first[0][0], floor, first[0][2]];
    let forward = facing_direction(first);
    if !forward.iter().all(|x| x.is_finite()) {
        return Err(MotionError::Degenerate("the first frame has no horizontal facing direction".into()));
    }
    let turn = rotation_between(forward, [0.0, 0.0, 1.0]);
    let frames = joints.frames.iter().map(|p| std::array::from_fn(|j| qrot(turn, sub(p[j], origin)))).collect();
    Ok(Joints { frames })
}

/// [`qbetween`], made safe for opposite directions (where any half turn will do).
pub fn rotation_between(a: [f64; 3], b: [f64; 3]) -> Quat {
    let q = qbetween(a, b);
    if q.iter().all(|x| x.is_finite()) {
        return q;
    }
    let helper = if a[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let axis = normalize(cross(a, helper));
    [0.0, axis[0], axis[1], axis[2]]
}

/// Swap left and right: negate x and exchange each joint with its counterpart (HumanML3D's
/// mirror augmentation, which also swaps "left" and "right" in the captions).
pub fn mirror(joints: &Joints) -> Joints {
    let frames = joints
        .frames
        .iter()
        .map(|p| {
            std::array::from_fn(|j| {
                let v = p[MIRROR[j]];
                [-v[0], v[1], v[2]]
            })
        })
        .collect();
    Joints { frames }
}

/// Resample by linear interpolation of joint positions from `source_fps` to `target_fps`.
/// The output covers the same time span: frame k is at time k / target_fps.
pub fn resample(joints: &Joints, source_fps: f64, target_fps: f64) -> Result<Joints, MotionError> {
    if !(source_fps > 0.0 && target_fps > 0.0) {
        return Err(MotionError::Shape(format!("frame rates must be positive, got {source_fps} -> {target_fps}")));
    }
    let n = joints.len();
    if n == 0 {
        return Ok(Joints::default());
    }
    // Up-sampling more than 100 times is no frame rate motion capture has (a header's frame
    // time of hours would ask for terabytes): refused before anything is allocated.
    if target_fps > 100.0 * source_fps {
        return Err(MotionError::Shape(format!(
            "a source rate of {source_fps} fps is too low to resample to {target_fps} fps (check the frame time)"
        )));
    }
    let duration = (n - 1) as f64 / source_fps;
    let out_len = (duration * target_fps + 1e-9).floor() as usize + 1;
    let frames = (0..out_len)
        .map(|k| {
            let s = k as f64 * source_fps / target_fps;
            let i = (s.floor() as usize).min(n - 1);
            let frac = s - i as f64;
            if i + 1 >= n || frac < 1e-12 {
                return joints.frames[i];
            }
            std::array::from_fn(|j| lerp(joints.frames[i][j], joints.frames[i + 1][j], frac))
        })
        .collect();
    Ok(Joints { frames })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::standing_pose;

    #[test]
    fn uniform_skeleton_sets_humanml3d_lengths() {
        let mut pose = standing_pose();
        // Stretch the right forearm: the direction must survive, the length must not.
        pose[21] = crate::quat::add(pose[19], scale(sub(pose[21], pose[19]), 1.7));
        let out = to_humanml3d_skeleton(&Joints { frames: vec![pose] }).unwrap();
        let lengths = bone_lengths(&out.frames[0]);
        for j in 1..NUM_JOINTS {
            assert!((lengths[j] - HUMANML3D_BONE_LENGTHS[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn a_zero_length_bone_takes_the_direction_of_the_chain_after_it() {
        let mut pose = standing_pose();
        // The left collar on the upper spine, as CMU exports put it.
        pose[13] = pose[9];
        let out = to_humanml3d_skeleton(&Joints { frames: vec![pose] }).unwrap();
        let lengths = bone_lengths(&out.frames[0]);
        for j in 1..NUM_JOINTS {
            assert!((lengths[j] - HUMANML3D_BONE_LENGTHS[j]).abs() < 1e-12, "joint {j}");
        }
        // The collar lies on the way from spine3 to the left shoulder of the source.
        let towards = normalize(sub(pose[16], pose[9]));
        let collar = normalize(sub(out.frames[0][13], out.frames[0][9]));
        assert!(norm(sub(towards, collar)) < 1e-9);
        // A zero-length bone at the end of a chain has no direction to take.
        let mut tip = standing_pose();
        tip[20] = tip[18];
        let err = to_humanml3d_skeleton(&Joints { frames: vec![tip] }).unwrap_err().to_string();
        assert!(err.contains("left_elbow -> left_wrist"), "{err}");
    }

    #[test]
    fn canonical_start_faces_z_at_origin_on_the_floor() {
        let pose = standing_pose();
        let turned: Pose = std::array::from_fn(|j| {
            let v = pose[j];
            // 90 degrees about Y, then shifted away from the origin.
            [v[2] + 3.0, v[1] + 0.4, -v[0] - 2.0]
        });
        let out = canonicalize(&Joints { frames: vec![turned] }).unwrap();
        let p = &out.frames[0];
        assert!(p[0][0].abs() < 1e-12 && p[0][2].abs() < 1e-12);
        let floor = p.iter().map(|v| v[1]).fold(f64::INFINITY, f64::min);
        assert!(floor.abs() < 1e-12);
        let f = facing_direction(p);
        assert!((f[2] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_half_turn_is_handled() {
        let q = rotation_between([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]);
        let v = qrot(q, [0.0, 0.0, -1.0]);
        assert!((v[2] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mirror_twice_is_identity_and_swaps_hands() {
        let j = Joints { frames: vec![standing_pose()] };
        let m = mirror(&j);
        assert!((m.frames[0][20][0] + j.frames[0][21][0]).abs() < 1e-12);
        assert_eq!(mirror(&m), j);
    }

    #[test]
    fn an_absurdly_low_source_rate_is_refused() {
        let frames: Vec<Pose> = vec![[[0.0; 3]; NUM_JOINTS]; 12];
        let err = resample(&Joints { frames }, 1.0 / 4294967295.0, 20.0).unwrap_err().to_string();
        assert!(err.contains("too low"), "{err}");
    }

    #[test]
    fn resample_30_to_20_fps() {
        let frames: Vec<Pose> = (0..31).map(|t| [[t as f64, 0.0, 0.0]; NUM_JOINTS]).collect();
        let out = resample(&Joints { frames }, 30.0, 20.0).unwrap();
        assert_eq!(out.len(), 21);
        // Frame 1 at 20 fps is source frame 1.5.
        assert!((out.frames[1][0][0] - 1.5).abs() < 1e-12);
        assert!((out.frames[20][0][0] - 30.0).abs() < 1e-12);
    }
}
