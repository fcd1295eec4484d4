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

/// How training windows are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampling {
    /// Uniform over every window position of every motion, as MoMask's `MotionDataset` does:
    /// a motion of `L` frames is drawn in proportion to `L - window + 1`, so the frames of
    /// motions just over the window length are seldom seen (a 70-frame motion's frames 7x less
    /// often than a 196-frame one's).
    #[default]
    Windows,
    /// A motion in proportion to its length, then a uniform start: every frame weighs about
    /// the same, as it does in a per-frame metric such as MPJPE.
    Frames,
}

/// Random windows of a fixed length over sequences of several lengths.
pub struct WindowSampler {
    window: usize,
    sampling: Sampling,
    /// Cumulative weight (window positions, or frames) up to and including each motion.
    cumulative: Vec<u64>,
    /// Window positions of each motion.
    positions: Vec<u64>,
}

impl WindowSampler {
    /// Windows of `window` steps over sequences of the given lengths (frames, or tokens),
    /// uniform over window positions.
    pub fn from_lengths(lengths: impl IntoIterator<Item = usize>, window: usize) -> Result<Self> {
        Self::with_sampling(lengths, window, Sampling::Windows)
    }

    pub fn with_sampling(lengths: impl IntoIterator<Item = usize>, window: usize, sampling: Sampling) -> Result<Self> {
        let lengths: Vec<usize> = lengths.into_iter().collect();
        let positions: Vec<u64> = lengths.iter().map(|len| (len + 1).saturating_sub(window) as u64).collect();
        let mut total = 0u64;
        let cumulative = lengths
            .iter()
            .zip(&positions)
            .map(|(len, p)| {
                // A motion too short for one window is never drawn, in either mode.
                total += match sampling {
                    Sampling::Windows => *p,
                    Sampling::Frames if *p > 0 => *len as u64,
                    Sampling::Frames => 0,
                };
                total
            })
            .collect();
        if total == 0 {
            return Err(TrainError::Config(format!("no training motion has the {window} frames a window needs")));
        }
        Ok(Self { window, sampling, cumulative, positions })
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
        let start = match self.sampling {
            Sampling::Windows => r - if motion == 0 { 0 } else { self.cumulative[motion - 1] },
            Sampling::Frames => rng.random_range(0..self.positions[motion]),
        };
        (motion, start as usize)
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

/// Training windows of up to three lengths: `window` steps over the sequences that long;
/// optionally `short` steps over the shorter ones, which one window length would never show the
/// model (on Bandai-Namco 39 % of the training motions are under 64 frames, among them most
/// runs: the fastest root motion of the data); and optionally `long` steps over the sequences
/// that long, in batches smaller by `window / long` so that every batch holds about as many
/// steps (a heading error early in a window displaces everything after it, so only long windows
/// weigh trajectory drift as a whole motion does). A batch comes from one group, chosen with
/// probability proportional to the steps its sequences hold.
pub struct LengthGroups {
    groups: Vec<WindowSampler>,
    /// Batch size of each group.
    batches: Vec<usize>,
    /// Cumulative probability of each group.
    cumulative: Vec<f64>,
}

impl LengthGroups {
    pub fn new(
        lengths: &[usize],
        window: usize,
        short: Option<usize>,
        long: Option<usize>,
        sampling: Sampling,
        batch: usize,
    ) -> Result<Self> {
        let short = short.filter(|s| *s < window).unwrap_or(window);
        let long = long.filter(|l| *l > window).unwrap_or(usize::MAX);
        // (shortest member, first length of the next group, batch size); a group's window is its shortest member.
        let mut bounds = vec![(window, long, batch)];
        if short < window {
            bounds.push((short, window, batch));
        }
        if long < usize::MAX {
            bounds.push((long, usize::MAX, (batch * window / long).max(1)));
        }
        let (mut groups, mut batches, mut steps) = (Vec::new(), Vec::new(), Vec::new());
        for (i, (from, to, b)) in bounds.into_iter().enumerate() {
            let member = |len: usize| (from..to).contains(&len);
            let held: usize = lengths.iter().filter(|l| member(**l)).sum();
            // The main group must exist (its error names the window); the others only when they hold motions.
            if held == 0 && i > 0 {
                continue;
            }
            groups.push(WindowSampler::with_sampling(lengths.iter().map(|l| if member(*l) { *l } else { 0 }), from, sampling)?);
            batches.push(b);
            steps.push(held as f64);
        }
        let total: f64 = steps.iter().sum();
        let cumulative = steps.iter().scan(0.0, |acc, s| {
            *acc += s / total;
            Some(*acc)
        });
        Ok(Self { groups, batches, cumulative: cumulative.collect() })
    }

    /// The group of the next batch and its batch size (draws from `rng` only when there are
    /// several groups).
    pub fn pick_group(&self, rng: &mut ChaCha8Rng) -> (&WindowSampler, usize) {
        let i = if self.groups.len() == 1 {
            0
        } else {
            let r = rng.random::<f64>();
            self.cumulative.iter().position(|c| r < *c).unwrap_or(self.groups.len() - 1)
        };
        (&self.groups[i], self.batches[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn frame_sampling_weighs_motions_by_length_not_by_window_positions() {
        // 7 window positions against 133: by positions the short motion gets 5 % of the draws,
        // by frames 70 / 266.
        let lengths = [70, 196];
        for (sampling, expected) in [(Sampling::Windows, 7.0 / 140.0), (Sampling::Frames, 70.0 / 266.0)] {
            let sampler = WindowSampler::with_sampling(lengths, 64, sampling).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            let (mut first, mut starts, draws) = (0, std::collections::BTreeSet::new(), 20_000);
            for _ in 0..draws {
                let (motion, start) = sampler.pick(&mut rng);
                assert!(start + 64 <= lengths[motion], "{sampling:?}: window past the end of motion {motion}");
                if motion == 0 {
                    first += 1;
                    starts.insert(start);
                }
            }
            let share = first as f64 / draws as f64;
            assert!((share - expected).abs() < 0.01, "{sampling:?}: share {share}, expected {expected}");
            assert_eq!(starts.len(), 7, "{sampling:?}: every start of the short motion is drawn");
        }
    }

    #[test]
    fn short_motions_get_their_own_windows_in_proportion_to_their_frames() {
        // Two motions too short for 64-frame windows (40 and 60 frames) and one of 100.
        let groups = LengthGroups::new(&[40, 100, 60], 64, Some(32), None, Sampling::Windows, 8).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut short, draws) = (0, 20_000);
        for _ in 0..draws {
            let (sampler, batch) = groups.pick_group(&mut rng);
            assert_eq!(batch, 8);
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
        let single = LengthGroups::new(&[40, 100, 60], 64, None, None, Sampling::Windows, 8).unwrap();
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(2));
        let plain = WindowSampler::from_lengths([40, 100, 60], 64).unwrap();
        for _ in 0..100 {
            assert_eq!(single.pick_group(&mut a).0.pick(&mut a), plain.pick(&mut b));
        }
    }

    #[test]
    fn long_motions_get_long_windows_in_smaller_batches() {
        // 40 frames (short group), 100 (64-frame windows), 130 and 200 (128-frame windows).
        let lengths = [40, 100, 130, 200];
        let groups = LengthGroups::new(&lengths, 64, Some(32), Some(128), Sampling::Frames, 32).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut counts, draws) = ([0usize; 3], 30_000);
        for _ in 0..draws {
            let (sampler, batch) = groups.pick_group(&mut rng);
            let (motion, start) = sampler.pick(&mut rng);
            assert!(start + sampler.window() <= lengths[motion], "window past the end of motion {motion}");
            let (group, expected_batch, members): (usize, usize, &[usize]) = match sampler.window() {
                32 => (0, 32, &[0]),
                64 => (1, 32, &[1]),
                128 => (2, 16, &[2, 3]),
                w => panic!("window {w}"),
            };
            assert_eq!(batch, expected_batch, "window {}", sampler.window());
            assert!(members.contains(&motion), "motion {motion} in the {}-frame group", sampler.window());
            counts[group] += 1;
        }
        // Groups in proportion to their frames: 40, 100 and 330 of 470.
        for (count, frames) in counts.iter().zip([40.0, 100.0, 330.0]) {
            let share = *count as f64 / draws as f64;
            assert!((share - frames / 470.0).abs() < 0.01, "share {share} for {frames} frames");
        }
    }
}
