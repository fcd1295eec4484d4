//! Joint positions -> 263-d HumanML3D features (HumanML3D's `process_file`).
//!
//! Reproduces the original Python processing to ~5e-6 per feature on the fixture clip, including
//! two of its quirks that the released data depends on (see [`inverse_kinematics`]).

use crate::features::{Features, Joints, Pose, FEATURE_DIM, FOOT_CONTACTS, LOCAL_VELOCITIES, RIC, ROTATIONS};
use crate::quat::{cross, normalize, qinv, qmul, qrot, sub, to_cont6d, Quat, Vec3, IDENTITY};
use crate::retarget::{canonicalize, rotation_between, to_humanml3d_skeleton};
use crate::skeleton::{KINEMATIC_CHAINS, LEFT_FOOT_JOINTS, NUM_JOINTS, RAW_OFFSETS, RIGHT_FOOT_JOINTS};
use crate::MotionError;

/// How the root's facing direction is taken for the rotation-invariant features.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Facing {
    /// HumanML3D: Gaussian-smoothed over time (sigma 20 frames). Matches HumanML3D data and every
    /// model trained on it, but the joints -> features -> joints round trip can drift a little
    /// on clips that turn early.
    #[default]
    Smoothed,
    /// The raw per-frame facing direction: an exact round trip, but features that differ from
    /// HumanML3D's on turning clips.
    Exact,
}

/// Options of the joints -> features conversion.
#[derive(Clone, Copy, Debug)]
pub struct ProcessOptions {
    /// Squared per-frame displacement (m^2) under which a foot joint is in contact (HumanML3D: 0.002).
    pub foot_contact_threshold: f64,
    pub facing: Facing,
    /// Re-pose onto HumanML3D's uniform skeleton first (HumanML3D always does).
    pub uniform_skeleton: bool,
}

impl Default for ProcessOptions {
    fn default() -> Self {
        Self { foot_contact_threshold: 0.002, facing: Facing::Smoothed, uniform_skeleton: true }
    }
}

/// Gaussian smoothing sigma (frames) of HumanML3D's facing direction.
const FACING_SIGMA: f64 = 20.0;

/// HumanML3D features of a motion given as global joint positions (any bone lengths, any
/// placement). `N` frames give `N - 1` feature frames, since velocities are forward differences.
pub fn joints_to_features(joints: &Joints, options: &ProcessOptions) -> Result<Features, MotionError> {
    Ok(process(joints, options)?.0)
}

/// Like [`joints_to_features`], also returning the canonical joints (uniform skeleton, floor at
/// 0, facing +Z at the start) the features were computed from.
pub fn process(joints: &Joints, options: &ProcessOptions) -> Result<(Features, Joints), MotionError> {
    if joints.len() < 2 {
        return Err(MotionError::TooShort { frames: joints.len(), needed: 2 });
    }
    let positions = if options.uniform_skeleton { to_humanml3d_skeleton(joints)? } else { joints.clone() };
    let positions = canonicalize(&positions)?;
    Ok((features_of_positions(&positions, options)?, positions))
}

/// HumanML3D features of joints already in the features' own frame, as [`crate::recover_from_ric`]
/// gives them (frame 0's root at the origin and facing +Z, the floor at `y = 0`): nothing is
/// re-posed or moved, the facing is HumanML3D's smoothed one ([`Facing::Smoothed`], as the data
/// the models learnt from; the round trip is exact either way, since the ric positions are
/// rotated back by the same facing) and a last frame is extrapolated at the motion's final
/// velocity, so that there is one feature frame per joint frame and `recover_from_ric` of the
/// result gives the joints back. Contacts are HumanML3D's
/// speed test. For a motion changed after decoding (the body stage), whose decoded rotations,
/// velocities and contacts no longer describe it.
pub fn features_in_place(joints: &Joints) -> Result<Features, MotionError> {
    let f = &joints.frames;
    if f.len() < 2 {
        return Err(MotionError::TooShort { frames: f.len(), needed: 2 });
    }
    let (last, before) = (f[f.len() - 1], f[f.len() - 2]);
    let mut extended = joints.clone();
    extended.frames.push(std::array::from_fn(|j| std::array::from_fn(|i| 2.0 * last[j][i] - before[j][i])));
    features_of_positions(&extended, &ProcessOptions { facing: Facing::Smoothed, uniform_skeleton: false, ..ProcessOptions::default() })
}

/// The features of `N` frames of placed joints: `N - 1` frames (velocities are forward differences).
fn features_of_positions(positions: &Joints, options: &ProcessOptions) -> Result<Features, MotionError> {
    let p = &positions.frames;
    let n = p.len() - 1;

    let contacts = |ids: [usize; 2]| -> Vec<[f64; 2]> {
        (0..n)
            .map(|t| {
                ids.map(|j| {
                    let d = sub(p[t + 1][j], p[t][j]);
                    let moved = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    if moved < options.foot_contact_threshold {
                        1.0
                    } else {
                        0.0
                    }
                })
            })
            .collect()
    };
    let left = contacts(LEFT_FOOT_JOINTS);
    let right = contacts(RIGHT_FOOT_JOINTS);

    let rotations = fix_sign_flips(inverse_kinematics(p, options.facing)?);
    let root: Vec<Quat> = rotations.iter().map(|r| r[0]).collect();

    let mut frames = vec![[0.0; FEATURE_DIM]; n];
    for (t, f) in frames.iter_mut().enumerate() {
        // Root: angular velocity (asin of the y part of the frame-to-frame turn), linear velocity in
        // the next frame's facing frame, height.
        let turn = qmul(root[t + 1], qinv(root[t]));
        f[0] = turn[2].asin();
        let v = qrot(root[t + 1], sub(p[t + 1][0], p[t][0]));
        f[1] = v[0];
        f[2] = v[2];
        f[3] = p[t][0][1];
        for j in 1..NUM_JOINTS {
            let rel = [p[t][j][0] - p[t][0][0], p[t][j][1], p[t][j][2] - p[t][0][2]];
            let ric = qrot(root[t], rel);
            f[RIC.start + 3 * (j - 1)..][..3].copy_from_slice(&ric);
            f[ROTATIONS.start + 6 * (j - 1)..][..6].copy_from_slice(&to_cont6d(rotations[t][j]));
        }
        for j in 0..NUM_JOINTS {
            let vel = qrot(root[t], sub(p[t + 1][j], p[t][j]));
            f[LOCAL_VELOCITIES.start + 3 * j..][..3].copy_from_slice(&vel);
        }
        f[FOOT_CONTACTS.start..FOOT_CONTACTS.end].copy_from_slice(&[left[t][0], left[t][1], right[t][0], right[t][1]]);
    }
    Ok(Features { frames })
}

/// Per-frame root rotation (world -> facing frame) and local joint rotations, as HumanML3D's
/// `Skeleton.inverse_kinematics_np` computes them. Two quirks are reproduced on purpose:
/// its facing vector adds `(l_hip - r_hip)` to `(r_shoulder - l_shoulder)` (it unpacks the face
/// joints in another order than the canonicalisation does), and frame 0's root rotation is
/// forced to the identity.
fn inverse_kinematics(p: &[Pose], facing: Facing) -> Result<Vec<[Quat; NUM_JOINTS]>, MotionError> {
    let mut forward: Vec<Vec3> = p
        .iter()
        .map(|pose| {
            let across = crate::quat::add(sub(pose[1], pose[2]), sub(pose[17], pose[16]));
            cross([0.0, 1.0, 0.0], normalize(across))
        })
        .collect();
    if facing == Facing::Smoothed {
        forward = gaussian_filter_nearest(&forward, FACING_SIGMA);
    }
    let mut out = Vec::with_capacity(p.len());
    for (t, (pose, fwd)) in p.iter().zip(&forward).enumerate() {
        let fwd = normalize(*fwd);
        if !fwd.iter().all(|x| x.is_finite()) {
            return Err(MotionError::Degenerate(format!("frame {t} has no horizontal facing direction")));
        }
        let root = if t == 0 { IDENTITY } else { rotation_between(fwd, [0.0, 0.0, 1.0]) };
        let mut q = [IDENTITY; NUM_JOINTS];
        q[0] = root;
        for chain in KINEMATIC_CHAINS {
            let mut global = root;
            for pair in chain.windows(2) {
                let bone = normalize(sub(pose[pair[1]], pose[pair[0]]));
                let to_bone = rotation_between(RAW_OFFSETS[pair[1]], bone);
                let local = qmul(qinv(global), to_bone);
                q[pair[1]] = local;
                global = qmul(global, local);
            }
        }
        out.push(q);
    }
    Ok(out)
}

/// Flip quaternion signs so that consecutive frames have a non-negative dot product
/// (HumanML3D `qfix`): keeps the 6D features and the root turn continuous.
fn fix_sign_flips(mut q: Vec<[Quat; NUM_JOINTS]>) -> Vec<[Quat; NUM_JOINTS]> {
    for t in 1..q.len() {
        let (before, after) = q.split_at_mut(t);
        for (prev, cur) in before[t - 1].iter().zip(after[0].iter_mut()) {
            let d: f64 = prev.iter().zip(cur.iter()).map(|(a, b)| a * b).sum();
            if d < 0.0 {
                *cur = cur.map(|x| -x);
            }
        }
    }
    q
}

/// `scipy.ndimage.gaussian_filter1d(x, sigma, axis=0, mode='nearest')` (truncate 4).
pub fn gaussian_filter_nearest(x: &[Vec3], sigma: f64) -> Vec<Vec3> {
    let radius = (4.0 * sigma + 0.5) as i64;
    let weights: Vec<f64> = (-radius..=radius).map(|k| (-0.5 * (k * k) as f64 / (sigma * sigma)).exp()).collect();
    let total: f64 = weights.iter().sum();
    let last = x.len() as i64 - 1;
    (0..x.len() as i64)
        .map(|i| {
            let mut acc = [0.0; 3];
            for (w, k) in weights.iter().zip(-radius..=radius) {
                let v = x[(i + k).clamp(0, last) as usize];
                for c in 0..3 {
                    acc[c] += w * v[c];
                }
            }
            acc.map(|a| a / total)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::recover_from_ric;
    use crate::test_support::standing_pose;

    fn walking_in_a_curve(frames: usize) -> Joints {
        let base = standing_pose();
        let frames = (0..frames)
            .map(|t| {
                let a = t as f64 * 0.02;
                let q = [(a / 2.0).cos(), 0.0, (a / 2.0).sin(), 0.0];
                let offset = [t as f64 * 0.03, 0.0, t as f64 * 0.05];
                std::array::from_fn(|j| crate::quat::add(qrot(q, base[j]), offset))
            })
            .collect();
        Joints { frames }
    }

    #[test]
    fn exact_facing_round_trips() {
        let joints = walking_in_a_curve(60);
        let opts = ProcessOptions { facing: Facing::Exact, ..Default::default() };
        let (features, canonical) = process(&joints, &opts).unwrap();
        assert_eq!(features.len(), 59);
        let back = recover_from_ric(&features);
        for (a, b) in back.frames.iter().zip(&canonical.frames) {
            for j in 0..NUM_JOINTS {
                assert!(crate::quat::norm(sub(a[j], b[j])) < 1e-9);
            }
        }
    }

    #[test]
    fn features_in_place_give_the_same_joints_back_frame_for_frame() {
        // A decoded motion: frame 0's root at the origin, but the body turned a little and
        // lifted off the floor, which `process` would move.
        let (_, canonical) = process(&walking_in_a_curve(40), &ProcessOptions { facing: Facing::Exact, ..Default::default() }).unwrap();
        let q = [(0.05f64).cos(), 0.0, (0.05f64).sin(), 0.0];
        let root = canonical.frames[0][0];
        let frames: Vec<Pose> = canonical
            .frames
            .iter()
            .map(|p| std::array::from_fn(|j| crate::quat::add(qrot(q, sub(p[j], [root[0], 0.0, root[2]])), [0.0, 0.04, 0.0])))
            .collect();
        let joints = Joints { frames };
        let features = features_in_place(&joints).unwrap();
        assert_eq!(features.len(), 40, "one feature frame per joint frame");
        let back = recover_from_ric(&features);
        for (a, b) in back.frames.iter().zip(&joints.frames) {
            for j in 0..NUM_JOINTS {
                assert!(crate::quat::norm(sub(a[j], b[j])) < 1e-9, "{:?} {:?}", a[j], b[j]);
            }
        }
    }

    #[test]
    fn standing_still_has_contacts_and_no_velocity() {
        let joints = Joints { frames: vec![standing_pose(); 10] };
        let f = joints_to_features(&joints, &ProcessOptions::default()).unwrap();
        assert!(f.frames.iter().all(|fr| fr[259..263] == [1.0; 4]));
        assert!(f.frames.iter().all(|fr| fr[1].abs() < 1e-12 && fr[2].abs() < 1e-12));
        // Frame 0's root rotation is forced to the identity while frame 1 gets the (quirky) IK
        // facing, so HumanML3D records one small turn at the start even for a still pose.
        assert!(f.frames[1..].iter().all(|fr| fr[0].abs() < 1e-12));
    }

    #[test]
    fn one_frame_is_too_short() {
        let joints = Joints { frames: vec![standing_pose()] };
        assert!(matches!(joints_to_features(&joints, &ProcessOptions::default()), Err(MotionError::TooShort { frames: 1, needed: 2 })));
    }

    #[test]
    fn gaussian_of_a_constant_is_the_constant() {
        let x = vec![[1.0, -2.0, 0.5]; 7];
        for v in gaussian_filter_nearest(&x, 20.0) {
            assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] + 2.0).abs() < 1e-12);
        }
    }
}
