//! Control metrics (reference §7.2; MaskControl's definitions, from OmniControl's): how far a
//! motion's joints are from their targets, and how much its feet skate.

use maskcontrol_motion::Joints;
use serde::Serialize;

/// One target: `joint` at `position` (metres) in `frame`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointTarget {
    pub frame: usize,
    pub joint: usize,
    pub position: [f64; 3],
}

/// A motion's control errors at a threshold (the paper reports 50 cm; 20 cm also appears).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ControlErrors {
    /// Traj. Err.: 1 when any controlled frame's error exceeds the threshold, else 0.
    pub traj_err: f64,
    /// Loc. Err.: the share of controlled frames whose error exceeds the threshold.
    pub loc_err: f64,
    /// Avg. Err.: the mean error over controlled frames (metres).
    pub avg_err_m: f64,
    /// The largest distance of any single target (metres).
    pub max_err_m: f64,
}

/// Which way to average the joints of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Averaging {
    /// MaskControl: a frame's error is the mean distance over its controlled joints; the
    /// statistics run over controlled frames.
    PerFrame,
    /// OmniControl: every (frame, joint) target counts on its own.
    PerEntry,
}

/// Euclidean distance (m) between two points.
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// Control errors of `joints` against `targets` at `threshold` metres; all zero without
/// targets. Targets beyond the motion's frames count as missed by infinity (an error, not a pass).
pub fn control_errors(joints: &Joints, targets: &[JointTarget], threshold: f64, averaging: Averaging) -> ControlErrors {
    if targets.is_empty() {
        return ControlErrors { traj_err: 0.0, loc_err: 0.0, avg_err_m: 0.0, max_err_m: 0.0 };
    }
    let d = |t: &JointTarget| joints.frames.get(t.frame).map_or(f64::INFINITY, |f| distance(f[t.joint], t.position));
    let per_unit: Vec<f64> = match averaging {
        Averaging::PerEntry => targets.iter().map(d).collect(),
        Averaging::PerFrame => {
            let mut frames: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
            for t in targets {
                let e = frames.entry(t.frame).or_insert((0.0, 0));
                e.0 += d(t);
                e.1 += 1;
            }
            frames.values().map(|(sum, n)| sum / *n as f64).collect()
        }
    };
    let n = per_unit.len() as f64;
    let missed = per_unit.iter().filter(|e| **e > threshold).count() as f64;
    ControlErrors {
        traj_err: if missed > 0.0 { 1.0 } else { 0.0 },
        loc_err: missed / n,
        avg_err_m: per_unit.iter().sum::<f64>() / n,
        max_err_m: targets.iter().map(d).fold(0.0, f64::max),
    }
}

/// The left and right foot joints the skating ratio watches (HumanML3D 10 and 11).
const FEET: [usize; 2] = [10, 11];

/// Foot skating ratio (reference §7.2, OmniControl's `calculate_skating_ratio`): the share of
/// frame transitions in which a foot touches the ground (below 5 cm at both ends) while moving
/// faster than 0.5 m/s horizontally, the speed also averaged over 5 frames above 0.5 m/s.
/// `fps` frames per second. The reference divides by 195 on a 196-frame padded canvas; this
/// divides by the motion's own transitions.
pub fn foot_skating_ratio(joints: &Joints, fps: f64) -> f64 {
    let f = &joints.frames;
    if f.len() < 2 {
        return 0.0;
    }
    let transitions = f.len() - 1;
    let mut skating = vec![false; transitions];
    for foot in FEET {
        let v: Vec<f64> = (0..transitions)
            .map(|t| ((f[t + 1][foot][0] - f[t][foot][0]).powi(2) + (f[t + 1][foot][2] - f[t][foot][2]).powi(2)).sqrt() * fps)
            .collect();
        // scipy's uniform_filter1d(size 5, mode 'constant'): zeros outside.
        let smooth: Vec<f64> =
            (0..transitions).map(|t| (t.saturating_sub(2)..(t + 3).min(transitions)).map(|i| v[i]).sum::<f64>() / 5.0).collect();
        for t in 0..transitions {
            let contact = f[t][foot][1] < 0.05 && f[t + 1][foot][1] < 0.05;
            skating[t] |= contact && v[t] > 0.5 && smooth[t] > 0.5;
        }
    }
    skating.iter().filter(|s| **s).count() as f64 / transitions as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still(frames: usize) -> Joints {
        let mut pose = [[0.0; 3]; 22];
        pose[0] = [0.0, 0.9, 0.0];
        Joints { frames: vec![pose; frames] }
    }

    #[test]
    fn one_frame_beyond_50_cm() {
        let j = still(10);
        let mut targets: Vec<JointTarget> = (0..4).map(|f| JointTarget { frame: f, joint: 0, position: [0.0, 0.9, 0.0] }).collect();
        targets[2].position = [0.6, 0.9, 0.0];
        let e = control_errors(&j, &targets, 0.5, Averaging::PerFrame);
        assert_eq!(e.traj_err, 1.0);
        assert!((e.loc_err - 0.25).abs() < 1e-12);
        assert!((e.avg_err_m - 0.15).abs() < 1e-12 && (e.max_err_m - 0.6).abs() < 1e-12);
        // Two joints in one frame: per frame averages them first (0.3 m, under 50 cm), per entry not.
        let two = [JointTarget { frame: 1, joint: 0, position: [0.6, 0.9, 0.0] }, JointTarget { frame: 1, joint: 5, position: [0.0; 3] }];
        let per_frame = control_errors(&j, &two, 0.5, Averaging::PerFrame);
        let per_entry = control_errors(&j, &two, 0.5, Averaging::PerEntry);
        assert_eq!((per_frame.traj_err, per_frame.loc_err), (0.0, 0.0));
        assert_eq!((per_entry.traj_err, per_entry.loc_err), (1.0, 0.5));
        assert!((per_frame.avg_err_m - 0.3).abs() < 1e-12 && (per_entry.avg_err_m - 0.3).abs() < 1e-12);
        assert_eq!(control_errors(&j, &[], 0.5, Averaging::PerFrame).traj_err, 0.0);
        let beyond = [JointTarget { frame: 10, joint: 0, position: [0.0; 3] }];
        assert_eq!(control_errors(&j, &beyond, 0.5, Averaging::PerFrame).traj_err, 1.0);
    }

    #[test]
    fn a_skating_foot() {
        // The left foot slides 5 cm per frame (1 m/s at 20 fps) on the ground for 10 frames.
        let mut j = still(11);
        for (t, pose) in j.frames.iter_mut().enumerate() {
            pose[10] = [0.05 * t as f64, 0.02, 0.0];
            pose[11] = [0.3, 0.02, 0.0];
        }
        assert!((foot_skating_ratio(&j, 20.0) - 1.0).abs() < 1e-12, "{}", foot_skating_ratio(&j, 20.0));
        // Lifted 10 cm: no contact, no skating; standing still: none either.
        for pose in &mut j.frames {
            pose[10][1] = 0.1;
        }
        assert_eq!(foot_skating_ratio(&j, 20.0), 0.0);
        assert_eq!(foot_skating_ratio(&still(11), 20.0), 0.0);
    }
}
