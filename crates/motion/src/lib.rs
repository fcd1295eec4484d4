//! The HumanML3D motion representation that every MaskControl model and metric uses.
//!
//! - [`skeleton`]: the 22-joint SMPL skeleton (names, parents, chains, control joints);
//! - [`features`]: the 263-d per-frame feature, its inverse (`recover_from_ric`) and
//!   normalisation;
//! - [`process`]: joint positions -> features, as HumanML3D's processing script computes them;
//! - [`retarget`]: uniform skeleton, canonical placement, mirroring, resampling;
//! - [`rig`]: joint rotations solved from positions (for BVH export);
//! - [`targets`]: joint targets and which of them are controlled, as tensors;
//! - [`tensor`]: the same maths as batched, differentiable Burn tensor ops.
//!
//! This crate does no file or terminal I/O; see `maskcontrol-data` for that.

pub mod features;
pub mod process;
pub mod quat;
pub mod retarget;
pub mod rig;
pub mod skeleton;
pub mod targets;
pub mod tensor;

pub use features::{recover_from_ric, FeatureMoments, Features, Joints, Normalizer, Pose, FEATURE_DIM, MOMASK_FEAT_BIAS};
pub use process::{features_in_place, joints_to_features, Facing, ProcessOptions};
pub use skeleton::{joint_index, JOINT_NAMES, NUM_JOINTS};
pub use targets::ControlTargets;

/// What can be wrong with a motion handed to this crate.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MotionError {
    #[error("wrong shape: {0}")]
    Shape(String),
    #[error("not a finite number: {0}")]
    NotFinite(String),
    #[error("too short: {frames} frame(s), at least {needed} needed")]
    TooShort { frames: usize, needed: usize },
    #[error("degenerate pose: {0}")]
    Degenerate(String),
}

#[cfg(test)]
pub(crate) mod test_support {
    use crate::features::Pose;
    use crate::skeleton::{HUMANML3D_BONE_LENGTHS, NUM_JOINTS, PARENTS, RAW_OFFSETS};

    /// HumanML3D's rest pose (arms down, facing +Z), pelvis 0.9 m up, with a small bend at
    /// every joint so that no bone is parallel to its rest direction.
    pub fn standing_pose() -> Pose {
        let mut p = [[0.0; 3]; NUM_JOINTS];
        p[0] = [0.0, 0.9, 0.0];
        for j in 1..NUM_JOINTS {
            let d = RAW_OFFSETS[j];
            let bend = [d[0] + 0.05 * (j as f64).sin(), d[1] + 0.03, d[2] + 0.04 * (j as f64).cos()];
            let n = crate::quat::norm(bend);
            let parent = p[PARENTS[j] as usize];
            p[j] = crate::quat::add(parent, crate::quat::scale(bend, HUMANML3D_BONE_LENGTHS[j] / n));
        }
        p
    }
}
