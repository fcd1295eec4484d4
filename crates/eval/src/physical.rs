//! Physical checks of text-following: a "walk" motion must move the pelvis, a "wave" motion
//! must not, and "raise the right hand" must put the right wrist above the left one.

use maskcontrol_motion::Joints;
use serde::{Deserialize, Serialize};

const PELVIS: usize = 0;
const LEFT_WRIST: usize = 20;
const RIGHT_WRIST: usize = 21;

/// Largest horizontal distance (m) of the pelvis from where it starts.
pub fn pelvis_travel(joints: &Joints) -> f64 {
    let Some(first) = joints.frames.first() else { return 0.0 };
    let start = first[PELVIS];
    joints.frames.iter().map(|p| ((p[PELVIS][0] - start[0]).powi(2) + (p[PELVIS][2] - start[2]).powi(2)).sqrt()).fold(0.0, f64::max)
}

/// Mean horizontal speed (m/s) of the pelvis along its path at `fps` frames per second.
pub fn pelvis_speed(joints: &Joints, fps: f64) -> f64 {
    let f = &joints.frames;
    if f.len() < 2 {
        return 0.0;
    }
    let path: f64 =
        f.windows(2).map(|w| ((w[1][PELVIS][0] - w[0][PELVIS][0]).powi(2) + (w[1][PELVIS][2] - w[0][PELVIS][2]).powi(2)).sqrt()).sum();
    path / ((f.len() - 1) as f64 / fps)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// How much higher (m) the `side` wrist is than the other one on the frame where it is highest.
pub fn wrist_lift(joints: &Joints, side: Side) -> f64 {
    let (up, other) = match side {
        Side::Left => (LEFT_WRIST, RIGHT_WRIST),
        Side::Right => (RIGHT_WRIST, LEFT_WRIST),
    };
    joints.frames.iter().max_by(|a, b| a[up][1].total_cmp(&b[up][1])).map_or(0.0, |p| p[up][1] - p[other][1])
}

/// What a caption asks for, as far as the checks can tell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Expectation {
    /// Travel: the pelvis moves more than 1 m.
    Walk,
    /// Stay in place: the pelvis moves less than 0.3 m.
    Wave,
    /// Stay in place and lift that hand 0.2 m above the other one.
    RaiseHand(Side),
}

pub const WALK_MIN_TRAVEL: f64 = 1.0;
pub const STAY_MAX_TRAVEL: f64 = 0.3;
pub const RAISE_MIN_LIFT: f64 = 0.2;

/// The measurements and the verdict for one motion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub expectation: Expectation,
    pub travel: f64,
    pub lift: Option<f64>,
    pub pass: bool,
}

pub fn check(joints: &Joints, expectation: Expectation) -> Check {
    let travel = pelvis_travel(joints);
    let (lift, pass) = match expectation {
        Expectation::Walk => (None, travel > WALK_MIN_TRAVEL),
        Expectation::Wave => (None, travel < STAY_MAX_TRAVEL),
        Expectation::RaiseHand(side) => {
            let lift = wrist_lift(joints, side);
            (Some(lift), travel < STAY_MAX_TRAVEL && lift >= RAISE_MIN_LIFT)
        }
    };
    Check { expectation, travel, lift, pass }
}

/// The expectation of a Bandai-Namco content label, if the checks cover it.
pub fn expectation_of_label(content: &str) -> Option<Expectation> {
    match content {
        "walk" => Some(Expectation::Walk),
        "wave-both-hands" | "wave-left-hand" | "wave-right-hand" | "raise-up-both-hands" => Some(Expectation::Wave),
        "raise-up-right-hand" => Some(Expectation::RaiseHand(Side::Right)),
        "raise-up-left-hand" => Some(Expectation::RaiseHand(Side::Left)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(pelvis_z: f64, left_y: f64, right_y: f64) -> maskcontrol_motion::Pose {
        let mut p = [[0.0; 3]; 22];
        p[PELVIS] = [0.0, 0.9, pelvis_z];
        p[LEFT_WRIST] = [0.2, left_y, pelvis_z];
        p[RIGHT_WRIST] = [-0.2, right_y, pelvis_z];
        p
    }

    #[test]
    fn checks() {
        let walk = Joints { frames: (0..20).map(|t| pose(t as f64 * 0.1, 0.8, 0.8)).collect() };
        assert!(check(&walk, Expectation::Walk).pass);
        assert!(!check(&walk, Expectation::Wave).pass);
        let raise = Joints { frames: vec![pose(0.0, 0.8, 0.8), pose(0.0, 0.8, 1.7), pose(0.0, 0.8, 1.2)] };
        let c = check(&raise, Expectation::RaiseHand(Side::Right));
        assert!(c.pass && (c.lift.unwrap() - 0.9).abs() < 1e-12);
        assert!(!check(&raise, Expectation::RaiseHand(Side::Left)).pass);
    }
}
