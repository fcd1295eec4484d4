//! Whether a body can do what a control input asks (issue 38, item 5; ours): targets that need a
//! limb longer than the skeleton's, or a speed beyond the data's fastest, named before
//! generation; the rigid body stage then comes as close as it can and the report says which
//! targets it gave up.

use maskcontrol_motion::skeleton::{HUMANML3D_BONE_LENGTHS, LEFT_FOOT_JOINTS, PARENTS, RIGHT_FOOT_JOINTS};
use maskcontrol_motion::JOINT_NAMES;

use crate::control_file::{ControlInput, Target};

/// The fastest horizontal pelvis speed (m/s) of the data: the largest frame-to-frame speed over
/// every third clip of the 3,076 Bandai-Namco ones (their 99th percentile per clip is 4.3).
pub const FASTEST_PELVIS_M_S: f64 = 4.8;

/// Slack (m) on a reach: the skeleton is HumanML3D's, a generated body may be a little longer.
const REACH_SLACK: f64 = 0.05;

/// The joints from `j` up to the root, `j` first.
fn up_to_root(mut j: usize) -> Vec<usize> {
    let mut path = vec![j];
    while PARENTS[j] >= 0 {
        j = PARENTS[j] as usize;
        path.push(j);
    }
    path
}

/// The length (m) of the chain of bones between joints `a` and `b` of HumanML3D's skeleton:
/// the farthest apart they can be.
pub fn chain_length(a: usize, b: usize) -> f64 {
    let (pa, pb) = (up_to_root(a), up_to_root(b));
    let common = *pa.iter().find(|j| pb.contains(j)).expect("the root is common");
    let sum = |path: &[usize]| path.iter().take_while(|j| **j != common).map(|j| HUMANML3D_BONE_LENGTHS[*j]).sum::<f64>();
    sum(&pa) + sum(&pb)
}

/// The highest (m) joint `j` can be with a toe on the floor.
pub fn height_reach(j: usize) -> f64 {
    [LEFT_FOOT_JOINTS[1], RIGHT_FOOT_JOINTS[1]].iter().map(|toe| chain_length(*toe, j)).fold(0.0, f64::max)
}

fn name(t: &Target) -> String {
    format!("{} at frame {}", JOINT_NAMES[t.joint], t.frame)
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f64 {
    (0..3).map(|i| f64::from(a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// What in `control` a body cannot do, each a sentence naming the targets: two targets of one
/// frame farther apart than the bones between them, a target higher than the body reaches
/// standing, and a pelvis that must move faster than the data's fastest (`fps` frames per
/// second).
pub fn beyond_a_body(control: &ControlInput, fps: f64) -> Vec<String> {
    let mut out = Vec::new();
    let targets = &control.targets;
    for (i, a) in targets.iter().enumerate() {
        for b in targets[i + 1..].iter().filter(|b| b.frame == a.frame) {
            let (apart, reach) = (distance(a.position, b.position), chain_length(a.joint, b.joint));
            if apart > reach + REACH_SLACK {
                out.push(format!("{} and {} are {apart:.2} m apart; the bones between them reach {reach:.2} m", name(a), name(b)));
            }
        }
    }
    // One sentence per joint for the targets above its reach.
    for (joint, joint_name) in JOINT_NAMES.iter().enumerate() {
        let reach = height_reach(joint);
        let high: Vec<&Target> = targets.iter().filter(|t| t.joint == joint && f64::from(t.position[1]) > reach + REACH_SLACK).collect();
        if let Some(top) = high.iter().map(|t| t.position[1]).reduce(f32::max) {
            let frames: Vec<String> = high.iter().map(|t| t.frame.to_string()).collect();
            out.push(format!(
                "{} is up to {top:.2} m high at frame(s) {}; standing, the body reaches {reach:.2} m (it will have to leave the floor)",
                joint_name,
                frames.join(", ")
            ));
        }
    }
    let mut pelvis: Vec<&Target> = targets.iter().filter(|t| t.joint == 0).collect();
    pelvis.sort_by_key(|t| t.frame);
    for w in pelvis.windows(2) {
        let seconds = (w[1].frame - w[0].frame) as f64 / fps;
        let flat = |p: [f32; 3]| [p[0], 0.0, p[2]];
        let speed = distance(flat(w[0].position), flat(w[1].position)) / seconds;
        if speed > FASTEST_PELVIS_M_S {
            out.push(format!(
                "the pelvis must go {speed:.1} m/s between frames {} and {}; the data's fastest is {FASTEST_PELVIS_M_S} m/s",
                w[0].frame, w[1].frame
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(joint: &str, frame: usize, position: [f32; 3]) -> Target {
        Target { frame, joint: maskcontrol_motion::joint_index(joint).unwrap(), position }
    }

    #[test]
    fn a_hand_beyond_the_arm_a_hand_above_the_reach_and_a_pelvis_too_fast() {
        // Wrist to pelvis: spine1..3, collar, shoulder, elbow, wrist.
        let arm = chain_length(21, 0);
        let bones: f64 = [21, 19, 17, 14, 9, 6, 3].iter().map(|j| HUMANML3D_BONE_LENGTHS[*j]).sum();
        assert!((arm - bones).abs() < 1e-12 && (arm - 1.13).abs() < 0.01, "{arm}");
        assert!((height_reach(20) - 2.2).abs() < 0.01, "a toe to a wrist: {}", height_reach(20));
        assert_eq!(chain_length(7, 4), HUMANML3D_BONE_LENGTHS[7], "ankle to its knee: one bone");
        let ok = ControlInput {
            targets: vec![
                target("pelvis", 10, [0.0, 0.9, 0.0]),
                target("right_wrist", 10, [0.3, 1.2, 0.2]),
                target("pelvis", 30, [1.0, 0.9, 0.0]),
            ],
            ..Default::default()
        };
        assert!(beyond_a_body(&ok, 20.0).is_empty(), "{:?}", beyond_a_body(&ok, 20.0));
        let far = ControlInput {
            targets: vec![
                target("pelvis", 10, [0.0, 0.9, 0.0]),
                target("right_wrist", 10, [2.0, 0.9, 0.0]),
                target("left_wrist", 20, [0.0, 2.6, 0.0]),
                target("pelvis", 11, [1.0, 0.9, 0.0]),
            ],
            ..Default::default()
        };
        let said = beyond_a_body(&far, 20.0);
        assert_eq!(said.len(), 3, "{said:?}");
        assert!(said[0].contains("pelvis at frame 10 and right_wrist at frame 10"), "{said:?}");
        assert!(said.iter().any(|s| s.contains("left_wrist is up to 2.60 m high at frame(s) 20;")), "{said:?}");
        assert!(said.iter().any(|s| s.contains("20.0 m/s between frames 10 and 11")), "{said:?}");
    }
}
