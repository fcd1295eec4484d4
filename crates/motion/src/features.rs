//! The 263-dimensional HumanML3D pose feature and its inverse, `recover_from_ric`.
//!
//! Per frame (22 joints):
//!
//! | slice | size | meaning |
//! |---|---|---|
//! | `0` | 1 | root angular velocity about Y (a *half* angle per frame) |
//! | `1..3` | 2 | root linear velocity (x, z) in the root's facing frame |
//! | `3` | 1 | root height |
//! | `4..67` | 21x3 | "ric": joints 1..21 relative to the root's xz, in the facing frame |
//! | `67..193` | 21x6 | local joint rotations, continuous 6D |
//! | `193..259` | 22x3 | joint velocities in the facing frame |
//! | `259..263` | 4 | foot contacts: left ankle, left foot, right ankle, right foot |

use std::ops::Range;

use crate::quat::{qinv, qrot, y_rotation_half_angle, Vec3};
use crate::skeleton::NUM_JOINTS;
use crate::MotionError;

pub const FEATURE_DIM: usize = 263;
pub const ROOT_ROT_VEL: Range<usize> = 0..1;
pub const ROOT_LIN_VEL: Range<usize> = 1..3;
pub const ROOT_Y: Range<usize> = 3..4;
pub const RIC: Range<usize> = 4..67;
pub const ROTATIONS: Range<usize> = 67..193;
pub const LOCAL_VELOCITIES: Range<usize> = 193..259;
pub const FOOT_CONTACTS: Range<usize> = 259..263;

/// The feature groups in order, with the names used in reports.
pub const GROUPS: [(&str, Range<usize>); 7] = [
    ("root_rot_vel", ROOT_ROT_VEL),
    ("root_lin_vel", ROOT_LIN_VEL),
    ("root_y", ROOT_Y),
    ("ric", RIC),
    ("rotations", ROTATIONS),
    ("local_velocities", LOCAL_VELOCITIES),
    ("foot_contacts", FOOT_CONTACTS),
];

/// Global joint positions of one frame.
pub type Pose = [Vec3; NUM_JOINTS];

/// A motion as global joint positions, `frames x 22 x 3`, in metres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Joints {
    pub frames: Vec<Pose>,
}

/// A motion as raw (un-normalised) HumanML3D features, `frames x 263`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features {
    pub frames: Vec<[f64; FEATURE_DIM]>,
}

impl Joints {
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// From a flat row-major `frames x 22 x 3` buffer.
    pub fn from_flat(data: &[f32]) -> Result<Self, MotionError> {
        let per = NUM_JOINTS * 3;
        if !data.len().is_multiple_of(per) {
            return Err(MotionError::Shape(format!("{} values is not a whole number of 22x3 frames", data.len())));
        }
        check_finite(data)?;
        let frames =
            data.chunks_exact(per).map(|f| std::array::from_fn(|j| [f[3 * j] as f64, f[3 * j + 1] as f64, f[3 * j + 2] as f64])).collect();
        Ok(Self { frames })
    }

    pub fn to_flat(&self) -> Vec<f32> {
        self.frames.iter().flat_map(|p| p.iter().flat_map(|v| v.iter().map(|x| *x as f32))).collect()
    }
}

impl Features {
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// From a flat row-major `frames x 263` buffer.
    pub fn from_flat(data: &[f32]) -> Result<Self, MotionError> {
        if !data.len().is_multiple_of(FEATURE_DIM) {
            return Err(MotionError::Shape(format!("{} values is not a whole number of 263-d frames", data.len())));
        }
        check_finite(data)?;
        let frames = data.chunks_exact(FEATURE_DIM).map(|f| std::array::from_fn(|i| f[i] as f64)).collect();
        Ok(Self { frames })
    }

    pub fn to_flat(&self) -> Vec<f32> {
        self.frames.iter().flat_map(|f| f.iter().map(|x| *x as f32)).collect()
    }
}

pub(crate) fn check_finite(data: &[f32]) -> Result<(), MotionError> {
    match data.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(MotionError::NotFinite(format!("value #{i} is {}", data[i]))),
        None => Ok(()),
    }
}

/// Root rotation (about Y) and root position of every frame, from features 0..4
/// (HumanML3D `recover_root_rot_pos`).
pub fn recover_root(features: &Features) -> (Vec<[f64; 4]>, Vec<Vec3>) {
    let mut rotations = Vec::with_capacity(features.len());
    let mut positions = Vec::with_capacity(features.len());
    let mut angle = 0.0;
    let mut root = [0.0; 3];
    for (t, f) in features.frames.iter().enumerate() {
        // Exclusive cumulative sum: frame t uses the velocities of frames < t.
        if t > 0 {
            let prev = &features.frames[t - 1];
            angle += prev[0];
        }
        let q = y_rotation_half_angle(angle);
        if t > 0 {
            let prev = &features.frames[t - 1];
            let step = qrot(qinv(q), [prev[1], 0.0, prev[2]]);
            root = [root[0] + step[0], 0.0, root[2] + step[2]];
        }
        rotations.push(q);
        positions.push([root[0], f[3], root[2]]);
    }
    (rotations, positions)
}

/// Global joint positions from raw features (HumanML3D `recover_from_ric`): integrate the root,
/// then un-rotate the ric positions and put them on the root's xz.
pub fn recover_from_ric(features: &Features) -> Joints {
    let (rotations, roots) = recover_root(features);
    let frames = features
        .frames
        .iter()
        .zip(rotations.iter().zip(&roots))
        .map(|(f, (q, root))| {
            let inv = qinv(*q);
            std::array::from_fn(|j| {
                if j == 0 {
                    return *root;
                }
                let o = RIC.start + 3 * (j - 1);
                let p = qrot(inv, [f[o], f[o + 1], f[o + 2]]);
                [p[0] + root[0], p[1], p[2] + root[2]]
            })
        })
        .collect();
    Joints { frames }
}

/// Z-normalisation statistics (`Mean.npy` / `Std.npy`, or MaskControl's `moment.npy`).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    pub fn new(mean: Vec<f32>, std: Vec<f32>) -> Result<Self, MotionError> {
        if mean.len() != FEATURE_DIM || std.len() != FEATURE_DIM {
            return Err(MotionError::Shape(format!("mean and std must have {FEATURE_DIM} values, got {} and {}", mean.len(), std.len())));
        }
        check_finite(&mean)?;
        check_finite(&std)?;
        if let Some(i) = std.iter().position(|s| *s <= 0.0) {
            return Err(MotionError::Shape(format!("std[{i}] = {} is not positive", std[i])));
        }
        Ok(Self { mean, std })
    }

    pub fn normalize(&self, features: &Features) -> Features {
        self.map(features, |x, m, s| (x - m) / s)
    }

    pub fn denormalize(&self, features: &Features) -> Features {
        self.map(features, |x, m, s| x * s + m)
    }

    fn map(&self, features: &Features, f: impl Fn(f64, f64, f64) -> f64) -> Features {
        let frames = features.frames.iter().map(|fr| std::array::from_fn(|i| f(fr[i], self.mean[i] as f64, self.std[i] as f64))).collect();
        Features { frames }
    }

    /// HumanML3D's statistics over a set of clips (see [`FeatureMoments`]).
    pub fn from_clips<'a>(clips: impl IntoIterator<Item = &'a Features>) -> Result<Self, MotionError> {
        let mut moments = FeatureMoments::default();
        for clip in clips {
            moments.add(clip);
        }
        moments.normalizer()
    }
}

/// The factor MoMask's tokenizer training divides the root and foot-contact stds by
/// (reference §1.4: 5, applied twice in place).
pub const MOMASK_FEAT_BIAS: f64 = 25.0;

/// Running sums for dataset statistics, mergeable across threads.
#[derive(Clone, Debug)]
pub struct FeatureMoments {
    sum: [f64; FEATURE_DIM],
    sum_sq: [f64; FEATURE_DIM],
    frames: usize,
}

impl Default for FeatureMoments {
    fn default() -> Self {
        Self { sum: [0.0; FEATURE_DIM], sum_sq: [0.0; FEATURE_DIM], frames: 0 }
    }
}

impl FeatureMoments {
    pub fn add(&mut self, clip: &Features) {
        for f in &clip.frames {
            for ((s, q), x) in self.sum.iter_mut().zip(self.sum_sq.iter_mut()).zip(f) {
                *s += x;
                *q += x * x;
            }
        }
        self.frames += clip.len();
    }

    pub fn merge(mut self, other: &Self) -> Self {
        for i in 0..FEATURE_DIM {
            self.sum[i] += other.sum[i];
            self.sum_sq[i] += other.sum_sq[i];
        }
        self.frames += other.frames;
        self
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The per-dimension mean, and a std averaged within each feature group (so that, e.g.,
    /// every ric coordinate has the same scale), as HumanML3D's `cal_mean_variance` computes.
    pub fn normalizer(&self) -> Result<Normalizer, MotionError> {
        self.normalizer_with_bias(1.0)
    }

    /// [`Self::normalizer`] with the std of the root channels (0..4) and the foot contacts
    /// divided by `feat_bias`, so that they weigh `feat_bias` times more in a loss on
    /// normalised features. MoMask trains its tokenizer with [`MOMASK_FEAT_BIAS`] (its
    /// `MotionDataset` divides those stds by 5, twice), which is what MaskControl's
    /// `moment.npy` holds: it keeps the root trajectory, whose small errors integrate into
    /// drift, accurate.
    pub fn normalizer_with_bias(&self, feat_bias: f64) -> Result<Normalizer, MotionError> {
        if !(feat_bias.is_finite() && feat_bias > 0.0) {
            return Err(MotionError::Shape(format!("feat_bias must be positive, got {feat_bias}")));
        }
        let n = self.frames as f64;
        if self.frames == 0 {
            return Err(MotionError::Shape("no frames to compute statistics from".into()));
        }
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let var: Vec<f64> = (0..FEATURE_DIM).map(|i| (self.sum_sq[i] / n - mean[i] * mean[i]).max(0.0)).collect();
        let mut std = vec![0.0f32; FEATURE_DIM];
        for (_, range) in GROUPS {
            let group = range.clone().map(|i| var[i].sqrt()).sum::<f64>() / range.len() as f64;
            // A constant group (e.g. no contacts at all) would divide by zero later.
            let group = if group > 1e-8 { group } else { 1.0 };
            let biased = range.end <= RIC.start || range.start >= FOOT_CONTACTS.start;
            let group = if biased { group / feat_bias } else { group };
            for i in range {
                std[i] = group as f32;
            }
        }
        Normalizer::new(mean.iter().map(|m| *m as f32).collect(), std)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_covers_263_without_gaps() {
        let mut next = 0;
        for (_, r) in GROUPS {
            assert_eq!(r.start, next);
            next = r.end;
        }
        assert_eq!(next, FEATURE_DIM);
        assert_eq!(RIC.len(), 21 * 3);
        assert_eq!(ROTATIONS.len(), 21 * 6);
        assert_eq!(LOCAL_VELOCITIES.len(), 22 * 3);
    }

    #[test]
    fn constant_forward_velocity_walks_along_z() {
        let mut f = [0.0; FEATURE_DIM];
        f[2] = 0.05; // 5 cm per frame forward
        f[3] = 0.9;
        let joints = recover_from_ric(&Features { frames: vec![f; 11] });
        let last = joints.frames[10][0];
        assert!((last[2] - 0.5).abs() < 1e-12 && last[0].abs() < 1e-12 && (last[1] - 0.9).abs() < 1e-12);
    }

    #[test]
    fn normalizer_round_trips_and_rejects_zero_std() {
        let mean = (0..FEATURE_DIM).map(|i| i as f32 * 0.01).collect::<Vec<_>>();
        let std = vec![0.5f32; FEATURE_DIM];
        let n = Normalizer::new(mean.clone(), std).unwrap();
        let f = Features { frames: vec![[1.0; FEATURE_DIM]] };
        let back = n.denormalize(&n.normalize(&f));
        assert!((back.frames[0][100] - 1.0).abs() < 1e-6);
        assert!(Normalizer::new(mean, vec![0.0; FEATURE_DIM]).is_err());
    }

    #[test]
    fn feat_bias_scales_only_root_and_contact_stds() {
        let mut moments = FeatureMoments::default();
        let frames = (0..10).map(|t| std::array::from_fn(|i| ((t * (i + 1)) % 7) as f64)).collect();
        moments.add(&Features { frames });
        let plain = moments.normalizer().unwrap();
        let biased = moments.normalizer_with_bias(MOMASK_FEAT_BIAS).unwrap();
        for i in 0..FEATURE_DIM {
            let expected = if !(RIC.start..FOOT_CONTACTS.start).contains(&i) { plain.std[i] / 25.0 } else { plain.std[i] };
            assert!((biased.std[i] - expected).abs() <= 1e-6 * expected, "channel {i}: {} vs {expected}", biased.std[i]);
            assert_eq!(biased.mean[i], plain.mean[i]);
        }
        assert!(moments.normalizer_with_bias(0.0).is_err());
    }

    #[test]
    fn flat_buffers_reject_bad_shapes_and_nan() {
        assert!(Features::from_flat(&[0.0; 264]).is_err());
        assert!(Joints::from_flat(&[0.0; 67]).is_err());
        let mut data = vec![0.0f32; 66];
        data[5] = f32::NAN;
        assert!(matches!(Joints::from_flat(&data), Err(MotionError::NotFinite(_))));
    }
}
