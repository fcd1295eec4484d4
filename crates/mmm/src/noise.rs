//! Explicit randomness for sampling: one seeded generator per sample.
//!
//! Sample k draws only from its own stream, so what it gets depends on its seed alone: not on
//! which prompts share its batch, nor on anything that ran earlier in the process (Burn's device
//! RNG is global, and other code draws from it). The draws happen on the host, so every backend
//! sees the same numbers.

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One random stream per sample of a batch.
#[derive(Clone, Debug)]
pub struct SampleRngs {
    rngs: Vec<ChaCha8Rng>,
}

impl SampleRngs {
    /// A stream per seed, in batch order.
    pub fn new(seeds: &[u64]) -> Self {
        Self { rngs: seeds.iter().map(|s| ChaCha8Rng::seed_from_u64(*s)).collect() }
    }

    pub fn len(&self) -> usize {
        self.rngs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rngs.is_empty()
    }

    /// A uniform number in `[0, 1)` from sample `k`'s stream.
    pub fn uniform(&mut self, k: usize) -> f64 {
        self.rngs[k].random::<f64>()
    }

    /// `per_sample` Gumbel draws `-ln(-ln u)` from each sample's stream, flat `[b * per_sample]`
    /// (both logarithms clamped at 1e-20, as MoMask's `gumbel_noise`).
    pub fn gumbel(&mut self, per_sample: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.rngs.len() * per_sample);
        for rng in &mut self.rngs {
            out.extend((0..per_sample).map(|_| gumbel(rng.random::<f64>())));
        }
        out
    }

    /// Gumbel noise `[b, n, c]` on `device` (`b` = the number of streams), a constant for autodiff.
    pub fn gumbel_tensor(&mut self, n: usize, c: usize, device: &Device) -> Tensor<3> {
        let b = self.rngs.len();
        Tensor::from_data(TensorData::new(self.gumbel(n * c), [b, n, c]), device)
    }
}

fn gumbel(u: f64) -> f32 {
    -((-(u.max(1e-20).ln())).max(1e-20).ln()) as f32
}

/// `softmax(row * scale)` in f64 (the row's largest value subtracted first).
pub fn softmax(row: &[f32], scale: f64) -> Vec<f64> {
    let max = row.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v as f64 * scale));
    let exp: Vec<f64> = row.iter().map(|v| (*v as f64 * scale - max).exp()).collect();
    let sum: f64 = exp.iter().sum();
    exp.into_iter().map(|e| e / sum).collect()
}

/// The index that a uniform draw `u` picks from the probabilities `p` (inverse CDF; rounding
/// leftovers go to the last index with mass).
pub fn categorical(p: &[f64], u: f64) -> usize {
    let total: f64 = p.iter().sum();
    let mut acc = 0.0;
    let target = u * total;
    for (i, q) in p.iter().enumerate() {
        acc += q;
        if target < acc {
            return i;
        }
    }
    p.iter().rposition(|q| *q > 0.0).unwrap_or(0)
}

/// Index of the largest value (the first one on ties).
pub fn argmax(row: &[f32]) -> usize {
    row.iter().enumerate().fold((0, f32::NEG_INFINITY), |(bi, bv), (i, v)| if *v > bv { (i, *v) } else { (bi, bv) }).0
}

/// Keep the largest `ceil((1 - ratio) c)` values of a row, the rest become -inf (MoMask's
/// `top_k` with `topk_filter_thres = ratio`).
pub fn top_k(row: &[f32], ratio: f64) -> Vec<f32> {
    let c = row.len();
    let k = (((1.0 - ratio) * c as f64).ceil() as usize).clamp(1, c);
    let mut sorted = row.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let kth = sorted[k - 1];
    row.iter().map(|v| if *v >= kth { *v } else { f32::NEG_INFINITY }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_depend_on_the_seed_only() {
        let mut a = SampleRngs::new(&[7, 8]);
        let mut b = SampleRngs::new(&[8]);
        let from_a = a.gumbel(5);
        assert_eq!(&from_a[5..], &b.gumbel(5)[..], "sample 1 of a batch draws what it draws alone");
        assert_ne!(&from_a[..5], &from_a[5..]);
    }

    #[test]
    fn host_sampling_helpers() {
        let p = softmax(&[0.0, 0.0f32.ln_1p(), 2.0f32.ln()], 1.0);
        assert!((p[2] - 0.5).abs() < 1e-6 && (p[0] - 0.25).abs() < 1e-6);
        assert_eq!(categorical(&p, 0.0), 0);
        assert_eq!(categorical(&p, 0.3), 1);
        assert_eq!(categorical(&p, 0.9999), 2);
        assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), 1);
        assert_eq!(top_k(&[1.0, 4.0, 3.0, 2.0], 0.5), vec![f32::NEG_INFINITY, 4.0, 3.0, f32::NEG_INFINITY]);
        // Gumbel-max picks categories with the softmax's probabilities.
        let mut rngs = SampleRngs::new(&[1]);
        let logits = [0.0f64, 1.0, 2.0];
        let mut counts = [0usize; 3];
        for _ in 0..20_000 {
            let g = rngs.gumbel(3);
            let best = (0..3).max_by(|a, b| (logits[*a] + g[*a] as f64).total_cmp(&(logits[*b] + g[*b] as f64))).unwrap();
            counts[best] += 1;
        }
        let expected = softmax(&[0.0, 1.0, 2.0], 1.0);
        for (c, e) in counts.iter().zip(&expected) {
            assert!((*c as f64 / 20_000.0 - e).abs() < 0.015, "{counts:?} vs {expected:?}");
        }
    }
}
