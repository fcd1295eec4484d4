//! Motions from a dataset split, normalised, and random training windows over them.

use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_motion::{Features, Normalizer, FEATURE_DIM};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::{Result, TrainError};

/// The motions of one split, normalised, as flat `frames x 263` buffers.
pub struct MotionSet {
    pub ids: Vec<String>,
    pub motions: Vec<Vec<f32>>,
}

impl MotionSet {
    /// Load a split, keeping motions of at least `min_frames` frames and at most `limit` motions
    /// (0 = all, else every k-th one so that the subset spans the split).
    pub fn load(dataset: &Dataset, split: Split, normalizer: &Normalizer, min_frames: usize, limit: usize) -> Result<Self> {
        let mut ids = dataset.ids(split)?;
        if limit > 0 && ids.len() > limit {
            let step = ids.len() as f64 / limit as f64;
            ids = (0..limit).map(|i| ids[(i as f64 * step) as usize].clone()).collect();
        }
        let mut kept = Vec::new();
        let mut motions = Vec::new();
        for id in ids {
            let features: Features = dataset.features(&id)?;
            if features.len() >= min_frames {
                motions.push(normalizer.normalize(&features).to_flat());
                kept.push(id);
            }
        }
        Ok(Self { ids: kept, motions })
    }

    pub fn frames(&self, i: usize) -> usize {
        self.motions[i].len() / FEATURE_DIM
    }

    pub fn len(&self) -> usize {
        self.motions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.motions.is_empty()
    }
}

/// Uniform sampling over every window position of every motion (so a long motion is drawn
/// more often than a short one, as MoMask's `MotionDataset` does).
pub struct WindowSampler {
    window: usize,
    /// Cumulative number of window positions up to and including each motion.
    cumulative: Vec<u64>,
}

impl WindowSampler {
    /// Windows of `window` frames over the motions of `set`.
    pub fn new(set: &MotionSet, window: usize) -> Result<Self> {
        Self::from_lengths((0..set.len()).map(|i| set.frames(i)), window)
    }

    /// Windows of `window` steps over sequences of the given lengths (frames, or tokens).
    pub fn from_lengths(lengths: impl IntoIterator<Item = usize>, window: usize) -> Result<Self> {
        let mut total = 0u64;
        let cumulative = lengths
            .into_iter()
            .map(|len| {
                total += (len + 1).saturating_sub(window) as u64;
                total
            })
            .collect();
        if total == 0 {
            return Err(TrainError::Config(format!("no training motion has the {window} frames a window needs")));
        }
        Ok(Self { window, cumulative })
    }

    pub fn windows(&self) -> u64 {
        *self.cumulative.last().unwrap_or(&0)
    }

    /// A random window: (sequence index, first step).
    pub fn pick(&self, rng: &mut ChaCha8Rng) -> (usize, usize) {
        let r = rng.random_range(0..self.windows());
        let motion = self.cumulative.partition_point(|c| *c <= r);
        (motion, (r - if motion == 0 { 0 } else { self.cumulative[motion - 1] }) as usize)
    }

    /// `batch` windows, flat `[batch, window, 263]`.
    pub fn batch(&self, set: &MotionSet, rng: &mut ChaCha8Rng, batch: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(batch * self.window * FEATURE_DIM);
        for _ in 0..batch {
            let (motion, start) = self.pick(rng);
            out.extend_from_slice(&set.motions[motion][start * FEATURE_DIM..(start + self.window) * FEATURE_DIM]);
        }
        out
    }
}
