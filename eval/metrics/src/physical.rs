//! Physical checks of text-following, with pass marks taken from real motions of the same
//! label ([`Thresholds`]): a walk travels, a wave stays in place and moves the named wrist more
//! than the other, a raised hand ends above the other one.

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

/// Mean speed (m/s) of a wrist relative to the pelvis, along its path: how much the arm moves,
/// whatever the body does.
pub fn wrist_activity(joints: &Joints, side: Side, fps: f64) -> f64 {
    let wrist = match side {
        Side::Left => LEFT_WRIST,
        Side::Right => RIGHT_WRIST,
    };
    let f = &joints.frames;
    if f.len() < 2 {
        return 0.0;
    }
    let relative = |p: &maskcontrol_motion::Pose| [0, 1, 2].map(|i| p[wrist][i] - p[PELVIS][i]);
    let path: f64 = f
        .windows(2)
        .map(|w| {
            let (a, b) = (relative(&w[0]), relative(&w[1]));
            (0..3).map(|i| (b[i] - a[i]).powi(2)).sum::<f64>().sqrt()
        })
        .sum();
    path / ((f.len() - 1) as f64 / fps)
}

/// What a caption asks for, as far as the checks can tell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Expectation {
    /// Travel, as real walks do.
    Walk,
    /// Stay in place and wave that hand: it moves, more than the other one.
    Wave(Side),
    /// Stay in place and lift that hand above the other one.
    RaiseHand(Side),
}

/// The expectation of a Bandai-Namco content label, if the checks cover it.
pub fn expectation_of_label(content: &str) -> Option<Expectation> {
    match content {
        "walk" => Some(Expectation::Walk),
        "wave-right-hand" => Some(Expectation::Wave(Side::Right)),
        "wave-left-hand" => Some(Expectation::Wave(Side::Left)),
        "raise-up-right-hand" => Some(Expectation::RaiseHand(Side::Right)),
        "raise-up-left-hand" => Some(Expectation::RaiseHand(Side::Left)),
        _ => None,
    }
}

/// The measurements of one motion the checks look at.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measures {
    /// Largest horizontal distance of the pelvis from its start, per second of motion (m/s).
    pub travel_per_s: f64,
    /// [`wrist_activity`] of the left and the right wrist (m/s).
    pub activity: [f64; 2],
    /// [`wrist_lift`] of the left and the right wrist (m).
    pub lift: [f64; 2],
}

impl Measures {
    pub fn of(joints: &Joints, fps: f64) -> Self {
        let seconds = (joints.frames.len().max(2) - 1) as f64 / fps;
        Self {
            travel_per_s: pelvis_travel(joints) / seconds,
            activity: [wrist_activity(joints, Side::Left, fps), wrist_activity(joints, Side::Right, fps)],
            lift: [wrist_lift(joints, Side::Left), wrist_lift(joints, Side::Right)],
        }
    }
}

fn index(side: Side) -> usize {
    match side {
        Side::Left => 0,
        Side::Right => 1,
    }
}

/// The median (NaN for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// Pass marks derived from the ground truth of each label: half of the median real value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// A walk travels at least this fast (m/s); anything else at most this fast.
    pub travel_per_s: f64,
    /// A wave's named wrist moves at least this fast relative to the pelvis (m/s).
    pub wave_activity: f64,
    /// A raised hand ends at least this far above the other one (m).
    pub raise_lift: f64,
}

impl Thresholds {
    /// Half of the median of real walks' travel, real waves' named-wrist activity and real
    /// raises' lift, from `truth` (each clip's expectation and measures). `None` when a kind
    /// has no clip.
    pub fn from_ground_truth(truth: &[(Expectation, Measures)]) -> Option<Self> {
        let of = |keep: &dyn Fn(&Expectation, &Measures) -> Option<f64>| -> Option<f64> {
            let v: Vec<f64> = truth.iter().filter_map(|(e, m)| keep(e, m)).collect();
            (!v.is_empty()).then(|| median(v) / 2.0)
        };
        Some(Self {
            travel_per_s: of(&|e, m| (*e == Expectation::Walk).then_some(m.travel_per_s))?,
            wave_activity: of(&|e, m| if let Expectation::Wave(s) = e { Some(m.activity[index(*s)]) } else { None })?,
            raise_lift: of(&|e, m| if let Expectation::RaiseHand(s) = e { Some(m.lift[index(*s)]) } else { None })?,
        })
    }

    /// Whether a motion with `m` does what `expectation` asks.
    pub fn pass(&self, expectation: Expectation, m: &Measures) -> bool {
        let stays = m.travel_per_s < self.travel_per_s;
        match expectation {
            Expectation::Walk => !stays,
            Expectation::Wave(side) => {
                let (named, other) = (m.activity[index(side)], m.activity[1 - index(side)]);
                stays && named >= self.wave_activity && named > other
            }
            Expectation::RaiseHand(side) => stays && m.lift[index(side)] >= self.raise_lift,
        }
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
        let fps = 20.0;
        let walk = Joints { frames: (0..21).map(|t| pose(t as f64 * 0.1, 0.8, 0.8)).collect() };
        let m = Measures::of(&walk, fps);
        assert!((m.travel_per_s - 2.0).abs() < 1e-12, "{m:?}");
        // The right wrist swings 10 cm up and down every frame: 2 m/s relative to the pelvis.
        let wave = Joints { frames: (0..21).map(|t| pose(0.0, 0.8, 1.2 + 0.1 * (t % 2) as f64)).collect() };
        let w = Measures::of(&wave, fps);
        assert!((w.activity[1] - 2.0).abs() < 1e-9 && w.activity[0] == 0.0, "{w:?}");
        assert!((w.lift[1] - 0.5).abs() < 1e-12);
        let truth = [(Expectation::Walk, m), (Expectation::Wave(Side::Right), w), (Expectation::RaiseHand(Side::Right), w)];
        let t = Thresholds::from_ground_truth(&truth).unwrap();
        assert_eq!((t.travel_per_s, t.raise_lift), (1.0, 0.25));
        assert!((t.wave_activity - 1.0).abs() < 1e-9);
        assert!(t.pass(Expectation::Walk, &m) && !t.pass(Expectation::Wave(Side::Right), &m));
        assert!(t.pass(Expectation::Wave(Side::Right), &w) && !t.pass(Expectation::Wave(Side::Left), &w));
        assert!(t.pass(Expectation::RaiseHand(Side::Right), &w) && !t.pass(Expectation::RaiseHand(Side::Left), &w));
        assert!(!t.pass(Expectation::Walk, &w));
        assert_eq!(Thresholds::from_ground_truth(&truth[..1]), None);
    }
}
