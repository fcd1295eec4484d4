//! How physical a motion is, beside its target errors (issue 38; ours, not the paper's): bones
//! that hold their length, feet that neither sink through the floor nor hover while they stand,
//! and how smooth the joints move. Every figure has a ground-truth value for scale in the
//! evaluation tables.

use maskcontrol_motion::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};
use maskcontrol_motion::Joints;
use serde::Serialize;

use crate::control::{distance, foot_skating_ratio};

/// The toe joints (HumanML3D 10 and 11), whose height is the floor contact.
const TOES: [usize; 2] = [10, 11];

/// Below this horizontal speed (m/s) a toe counts as standing for [`Realism::float_m`]: the
/// data's stance toes move at 0.003 m/s in the median, 0.07 at the 90th percentile.
pub const STANDING_SPEED: f64 = 0.1;

/// The realism figures of one motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Realism {
    /// OmniControl's foot skating ratio ([`foot_skating_ratio`]).
    pub foot_skating_ratio: f64,
    /// Each bone's length range (max - min over the motion, m), averaged over the 21 bones.
    pub bone_range_mean_m: f64,
    /// The largest bone-length range (m) and its bone (named by its child joint).
    pub bone_range_worst_m: f64,
    pub bone_range_worst: &'static str,
    /// How far the lowest joint goes below the floor (`y = 0`), averaged over frames (m; 0 for
    /// frames above it).
    pub penetration_mean_m: f64,
    /// The deepest any joint goes below the floor (m).
    pub penetration_worst_m: f64,
    /// The mean height (m) of a standing toe (slower than [`STANDING_SPEED`]) above the floor:
    /// a foot that hovers while it stands. `0` when no toe stands.
    pub float_m: f64,
    /// The mean magnitude of the joints' jerk (third difference of position, m/s³).
    pub jerk: f64,
}

/// Each bone's (named by its child) length range over `joints` (m).
pub fn bone_ranges(joints: &Joints) -> [f64; NUM_JOINTS - 1] {
    std::array::from_fn(|b| {
        let (j, p) = (b + 1, PARENTS[b + 1] as usize);
        let lengths = joints.frames.iter().map(|f| (0..3).map(|i| (f[j][i] - f[p][i]).powi(2)).sum::<f64>().sqrt());
        let (lo, hi) = lengths.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), l| (lo.min(l), hi.max(l)));
        if hi >= lo {
            hi - lo
        } else {
            0.0
        }
    })
}

impl Realism {
    /// The figures of `joints` at `fps` frames per second (HumanML3D's frame: Y up, floor at 0).
    pub fn of(joints: &Joints, fps: f64) -> Self {
        let f = &joints.frames;
        let ranges = bone_ranges(joints);
        let (worst, worst_m) = ranges.iter().enumerate().fold((0, 0.0), |(w, m), (b, r)| if *r > m { (b, *r) } else { (w, m) });
        let depth: Vec<f64> = f.iter().map(|p| (-p.iter().map(|v| v[1]).fold(f64::INFINITY, f64::min)).max(0.0)).collect();
        let mut standing = vec![];
        for t in 0..f.len().saturating_sub(1) {
            for toe in TOES {
                let speed = ((f[t + 1][toe][0] - f[t][toe][0]).powi(2) + (f[t + 1][toe][2] - f[t][toe][2]).powi(2)).sqrt() * fps;
                if speed < STANDING_SPEED {
                    standing.push(f[t][toe][1].max(0.0));
                }
            }
        }
        let jerk: Vec<f64> = (0..f.len().saturating_sub(3))
            .flat_map(|t| {
                (0..NUM_JOINTS).map(move |j| {
                    let d: [f64; 3] = std::array::from_fn(|i| f[t + 3][j][i] - 3.0 * f[t + 2][j][i] + 3.0 * f[t + 1][j][i] - f[t][j][i]);
                    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * fps.powi(3)
                })
            })
            .collect();
        let mean = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
        Self {
            foot_skating_ratio: foot_skating_ratio(joints, fps),
            bone_range_mean_m: mean(&ranges),
            bone_range_worst_m: worst_m,
            bone_range_worst: JOINT_NAMES[worst + 1],
            penetration_mean_m: mean(&depth),
            penetration_worst_m: depth.iter().copied().fold(0.0, f64::max),
            float_m: mean(&standing),
            jerk: mean(&jerk),
        }
    }
}

/// The mean of each figure over `motions` (the worst bone's name is the most frequent one's).
/// Per frame-to-frame step, the speed of the fastest joint (m/s): a seam or a window's join
/// that jumps shows here, where the data's own steps give the scale.
pub fn max_joint_speed(joints: &Joints, fps: f64) -> Vec<f64> {
    joints.frames.windows(2).map(|w| (0..NUM_JOINTS).map(|j| distance(w[1][j], w[0][j]) * fps).fold(0.0, f64::max)).collect()
}

/// The `q` quantile (0..=1) of `values`, by the nearest rank (`None` for no values).
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

pub fn mean_realism(motions: &[Realism]) -> Option<Realism> {
    let n = motions.len() as f64;
    if motions.is_empty() {
        return None;
    }
    let avg = |f: fn(&Realism) -> f64| motions.iter().map(f).sum::<f64>() / n;
    let mut counts = std::collections::BTreeMap::<&'static str, usize>::new();
    motions.iter().for_each(|m| *counts.entry(m.bone_range_worst).or_default() += 1);
    let worst = counts.into_iter().max_by_key(|(_, c)| *c).map(|(n, _)| n).unwrap_or(JOINT_NAMES[1]);
    Some(Realism {
        foot_skating_ratio: avg(|m| m.foot_skating_ratio),
        bone_range_mean_m: avg(|m| m.bone_range_mean_m),
        bone_range_worst_m: avg(|m| m.bone_range_worst_m),
        bone_range_worst: worst,
        penetration_mean_m: avg(|m| m.penetration_mean_m),
        penetration_worst_m: avg(|m| m.penetration_worst_m),
        float_m: avg(|m| m.float_m),
        jerk: avg(|m| m.jerk),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(y: f64, forearm: f64) -> maskcontrol_motion::Pose {
        let mut p = [[0.0; 3]; NUM_JOINTS];
        for (j, q) in p.iter_mut().enumerate() {
            *q = [0.01 * j as f64, y + 0.05 * j as f64, 0.0];
        }
        p[21] = [p[19][0], p[19][1] - forearm, 0.0];
        p
    }

    #[test]
    fn a_stretching_forearm_a_sinking_body_and_a_hovering_toe() {
        // The right forearm (wrist 21 under elbow 19) grows from 0.25 to 0.35 m.
        let j = Joints { frames: (0..11).map(|t| pose(0.0, 0.25 + 0.01 * t as f64)).collect() };
        let r = Realism::of(&j, 20.0);
        assert!((r.bone_range_worst_m - 0.1).abs() < 1e-9 && r.bone_range_worst == "right_wrist", "{r:?}");
        assert!((r.bone_range_mean_m - 0.1 / 21.0).abs() < 1e-9);
        // Standing still: the toes stand at 0.5 and 0.55 m; nothing below the floor; no jerk.
        assert!((r.float_m - 0.525).abs() < 1e-9 && r.penetration_worst_m == 0.0, "{r:?}");
        assert!(r.jerk < 1e-6, "{}", r.jerk);
        // 5 cm below the floor: the pelvis (lowest joint) is at -0.05.
        let sunk = Joints { frames: vec![pose(-0.05, 0.25); 4] };
        let s = Realism::of(&sunk, 20.0);
        assert!((s.penetration_mean_m - 0.05).abs() < 1e-9 && (s.penetration_worst_m - 0.05).abs() < 1e-9);
        assert_eq!(s.bone_range_mean_m, 0.0);
        let both = mean_realism(&[r, s]).unwrap();
        assert!((both.penetration_mean_m - 0.025).abs() < 1e-9);
        assert_eq!(mean_realism(&[]), None);
    }
}
