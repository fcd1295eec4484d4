//! The 22-joint SMPL skeleton that HumanML3D (and therefore MaskControl) uses.
//!
//! Y is up, units are metres, and a canonical motion starts at the origin facing +Z with the
//! person's left side towards +X.

/// Number of joints in the HumanML3D skeleton.
pub const NUM_JOINTS: usize = 22;

/// Joint names in SMPL order (the index is the joint id used everywhere, e.g. in control targets).
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
];

/// Parent of each joint (`-1` for the pelvis), derived from [`KINEMATIC_CHAINS`].
pub const PARENTS: [i32; NUM_JOINTS] = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19];

/// HumanML3D's kinematic chains: right leg, left leg, spine to head, right arm, left arm.
/// The order matters: inverse kinematics walks them in this order.
pub const KINEMATIC_CHAINS: [&[usize]; 5] =
    [&[0, 2, 5, 8, 11], &[0, 1, 4, 7, 10], &[0, 3, 6, 9, 12, 15], &[9, 14, 17, 19, 21], &[9, 13, 16, 18, 20]];

/// Rest-pose bone directions (HumanML3D `t2m_raw_offsets`); the local rotations in features
/// 67..193 rotate these onto the actual bone directions.
pub const RAW_OFFSETS: [[f64; 3]; NUM_JOINTS] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, 1.0],
    [0.0, 1.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
];

/// Bone lengths (metres, joint `i` to its parent) of HumanML3D's uniform skeleton. Every
/// `new_joints` file of HumanML3D has exactly these lengths (they come from its example clip
/// 000021); the values here were read off frame 0 of `012314_new_joints.npy` and a test checks
/// them against that file.
pub const HUMANML3D_BONE_LENGTHS: [f64; NUM_JOINTS] = [
    0.0, 0.10307395, 0.10988335, 0.13156825, 0.39362317, 0.39018813, 0.14319026, 0.43243300, 0.42564332, 0.05736470, 0.14338176,
    0.14941867, 0.21936000, 0.13748683, 0.14338283, 0.10303926, 0.13161398, 0.12298431, 0.25683984, 0.26309186, 0.26601186, 0.26987630,
];

/// Left ankle and left foot: the joints whose speed decides the left foot contact.
pub const LEFT_FOOT_JOINTS: [usize; 2] = [7, 10];
/// Right ankle and right foot.
pub const RIGHT_FOOT_JOINTS: [usize; 2] = [8, 11];

/// Joints that MaskControl can control, in the order of its 36-channel control signal.
pub const CONTROL_JOINTS: [usize; 6] = [0, 10, 11, 15, 20, 21];

/// Left/right counterpart of each joint (itself for the spine), for mirror augmentation.
pub const MIRROR: [usize; NUM_JOINTS] = [0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20];

/// Joint id for a name: the names of [`JOINT_NAMES`], plus the short aliases users type
/// (`root`, `l_wrist`, `right_hand`, ...). Case-insensitive; `-` and ` ` count as `_`.
pub fn joint_index(name: &str) -> Option<usize> {
    let n = name.trim().to_ascii_lowercase().replace(['-', ' '], "_");
    let canonical = match n.as_str() {
        "root" | "hips" | "trajectory" => "pelvis",
        other => other,
    };
    let expanded = canonical
        .strip_prefix("l_")
        .map(|rest| format!("left_{rest}"))
        .or_else(|| canonical.strip_prefix("r_").map(|rest| format!("right_{rest}")))
        .unwrap_or_else(|| canonical.to_string());
    let expanded = match expanded.as_str() {
        "left_hand" => "left_wrist".to_string(),
        "right_hand" => "right_wrist".to_string(),
        _ => expanded,
    };
    JOINT_NAMES.iter().position(|j| *j == expanded)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_follow_the_chains() {
        for chain in KINEMATIC_CHAINS {
            for pair in chain.windows(2) {
                assert_eq!(PARENTS[pair[1]], pair[0] as i32);
            }
        }
        assert_eq!(PARENTS.iter().filter(|p| **p < 0).count(), 1);
    }

    #[test]
    fn mirror_is_an_involution_that_swaps_sides() {
        for j in 0..NUM_JOINTS {
            assert_eq!(MIRROR[MIRROR[j]], j);
            let name = JOINT_NAMES[j];
            let other = JOINT_NAMES[MIRROR[j]];
            if let Some(rest) = name.strip_prefix("left_") {
                assert_eq!(other, format!("right_{rest}"));
            }
        }
    }

    #[test]
    fn joint_names_and_aliases() {
        assert_eq!(joint_index("pelvis"), Some(0));
        assert_eq!(joint_index("Root"), Some(0));
        assert_eq!(joint_index("l_foot"), Some(10));
        assert_eq!(joint_index("right-hand"), Some(21));
        assert_eq!(joint_index("left wrist"), Some(20));
        assert_eq!(joint_index("tail"), None);
    }
}
