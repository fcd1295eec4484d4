//! Training-time corruption of base-layer token sequences and the loss on them.
//!
//! Per sample: draw `t ~ U(0, 1)`, mask `max(1, round(n cos(pi t / 2)))` random non-pad
//! positions (n = sequence length); of those, 10 % become a random code, 88 % of the rest the
//! mask token, the others keep their code (BERT's recipe, as MoMask does it).

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

/// Which positions the cross-entropy covers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossTokens {
    /// Every non-pad token (MaskControl's objective: the base model must also be right where
    /// the input already shows the code, since logits optimisation edits every position).
    #[default]
    All,
    /// Only the masked tokens (MoMask's objective).
    Masked,
}

/// A corrupted batch: transformer input ids and the labels of the loss (`-1` = no loss).
#[derive(Clone, Debug, PartialEq)]
pub struct Corrupted {
    pub input: Vec<i64>,
    pub labels: Vec<i64>,
}

/// Corrupt `ids` (`[b][n]`, flattened; positions `>= lens[k]` are padding) with the uniform
/// random numbers `uniform()` draws.
pub fn corrupt(ids: &[i64], lens: &[usize], n: usize, num_codes: usize, loss: LossTokens, uniform: &mut dyn FnMut() -> f64) -> Corrupted {
    let (mask_id, pad_id) = (num_codes as i64, num_codes as i64 + 1);
    let mut input = Vec::with_capacity(ids.len());
    let mut labels = Vec::with_capacity(ids.len());
    for (k, len) in lens.iter().enumerate() {
        let row = &ids[k * n..(k + 1) * n];
        let ratio = (std::f64::consts::FRAC_PI_2 * uniform()).cos();
        let count = ((n as f64 * ratio).round() as usize).max(1);
        // A random permutation: rank positions by random keys.
        let keys: Vec<f64> = (0..n).map(|_| uniform()).collect();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|a, b| keys[*a].total_cmp(&keys[*b]));
        let mut masked = vec![false; n];
        for &p in order.iter().take(count) {
            masked[p] = p < *len;
        }
        for p in 0..n {
            if p >= *len {
                input.push(pad_id);
                labels.push(-1);
                continue;
            }
            let (r1, r2, r3) = (uniform(), uniform(), uniform());
            let token = if !masked[p] {
                row[p]
            } else if r1 < 0.1 {
                ((r3 * num_codes as f64) as i64).min(num_codes as i64 - 1)
            } else if r2 < 0.88 {
                mask_id
            } else {
                row[p]
            };
            input.push(token);
            labels.push(if masked[p] || loss == LossTokens::All { row[p] } else { -1 });
        }
    }
    Corrupted { input, labels }
}

/// Mean cross-entropy of `logits` `[b, n, c]` over the positions whose label is not `-1`, and
/// the accuracy there.
pub fn cross_entropy(logits: Tensor<3>, labels: Tensor<2, Int>) -> (Tensor<1>, Tensor<1>) {
    let [b, n, _] = logits.dims();
    let valid = labels.clone().greater_equal_elem(0).float();
    let index = labels.clamp_min(0).reshape([b, n, 1]);
    let logp = log_softmax(logits.clone(), 2);
    let picked = logp.gather(2, index.clone()).reshape([b, n]);
    let count = valid.clone().sum().clamp_min(1.0);
    let loss = -(picked * valid.clone()).sum() / count.clone();
    let hit = logits.argmax(2).equal(index).float().reshape([b, n]);
    let accuracy = (hit * valid).sum() / count;
    (loss, accuracy.detach())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn corruption_respects_padding_and_objective() {
        let n = 10;
        let ids: Vec<i64> = (0..2 * n as i64).map(|i| i % 7).collect();
        let lens = [10, 6];
        let mut u = lcg(3);
        let all = corrupt(&ids, &lens, n, 8, LossTokens::All, &mut u);
        for p in 6..10 {
            assert_eq!(all.input[n + p], 9, "pad id");
            assert_eq!(all.labels[n + p], -1);
        }
        // MaskControl: every real token is a label, with its true code.
        for p in 0..6 {
            assert_eq!(all.labels[n + p], ids[n + p]);
        }
        assert!(all.input.contains(&8), "some tokens are masked");
        let mut u = lcg(3);
        let masked = corrupt(&ids, &lens, n, 8, LossTokens::Masked, &mut u);
        assert!(masked.labels.iter().filter(|l| **l >= 0).count() < all.labels.iter().filter(|l| **l >= 0).count());
    }

    #[test]
    fn cross_entropy_ignores_unlabelled_positions() {
        let device = Device::flex();
        let logits = Tensor::<3>::from_floats([[[10.0, 0.0], [0.0, 10.0], [5.0, 5.0]]], &device);
        let labels = Tensor::<2, Int>::from_ints([[0, 1, -1]], &device);
        let (loss, acc) = cross_entropy(logits, labels);
        assert!(loss.into_scalar::<f32>() < 1e-3);
        assert!((acc.into_scalar::<f32>() - 1.0).abs() < 1e-6);
    }
}
