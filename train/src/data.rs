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

    /// The frame count of every motion.
    pub fn lengths(&self) -> Vec<usize> {
        (0..self.len()).map(|i| self.frames(i)).collect()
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

    /// Window length (frames, or tokens).
    pub fn window(&self) -> usize {
        self.window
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

/// Training windows of up to two lengths: `window` steps over the sequences that long, and
/// optionally `short` steps over the shorter ones, which one window length would never show the
/// model (on Bandai-Namco 39 % of the training motions are under 64 frames, among them most
/// runs: the fastest root motion of the data). A batch comes from one group, chosen with
/// probability proportional to the steps its sequences hold.
pub struct LengthGroups {
    groups: Vec<WindowSampler>,
    /// Probability of the first group (the long windows).
    long_share: f64,
}

impl LengthGroups {
    pub fn new(lengths: &[usize], window: usize, short: Option<usize>) -> Result<Self> {
        let long = WindowSampler::from_lengths(lengths.iter().copied(), window)?;
        let short = short.filter(|s| *s < window).unwrap_or(window);
        let in_short = |len: usize| (short..window).contains(&len);
        let short_steps: usize = lengths.iter().filter(|l| in_short(**l)).sum();
        if short_steps == 0 {
            return Ok(Self { groups: vec![long], long_share: 1.0 });
        }
        let long_steps: usize = lengths.iter().filter(|l| **l >= window).sum();
        let sampler = WindowSampler::from_lengths(lengths.iter().map(|l| if in_short(*l) { *l } else { 0 }), short)?;
        Ok(Self { groups: vec![long, sampler], long_share: long_steps as f64 / (long_steps + short_steps) as f64 })
    }

    /// The group of the next batch (draws from `rng` only when there are two).
    pub fn pick_group(&self, rng: &mut ChaCha8Rng) -> &WindowSampler {
        if self.groups.len() == 1 || rng.random::<f64>() < self.long_share {
            &self.groups[0]
        } else {
            &self.groups[1]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn short_motions_get_their_own_windows_in_proportion_to_their_frames() {
        // Two motions too short for 64-frame windows (40 and 60 frames) and one of 100.
        let groups = LengthGroups::new(&[40, 100, 60], 64, Some(32)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut short, draws) = (0, 20_000);
        for _ in 0..draws {
            let sampler = groups.pick_group(&mut rng);
            let (motion, start) = sampler.pick(&mut rng);
            let len = [40, 100, 60][motion];
            assert!(start + sampler.window() <= len, "window past the end of motion {motion}");
            match sampler.window() {
                32 => {
                    assert_ne!(motion, 1, "the long motion is in the 64-frame group only");
                    short += 1;
                }
                64 => assert_eq!(motion, 1),
                w => panic!("window {w}"),
            }
        }
        // 100 short frames against 100 long ones.
        let share = short as f64 / draws as f64;
        assert!((share - 0.5).abs() < 0.02, "short share {share}");
        // Without a short window only the long motion is drawn, and no extra draw is made.
        let single = LengthGroups::new(&[40, 100, 60], 64, None).unwrap();
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(2));
        let plain = WindowSampler::from_lengths([40, 100, 60], 64).unwrap();
        for _ in 0..100 {
            assert_eq!(single.pick_group(&mut a).pick(&mut a), plain.pick(&mut b));
        }
    }
}
