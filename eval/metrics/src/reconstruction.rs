//! Reconstruction and codebook metrics of the tokenizer.

use maskcontrol_motion::quat::{norm, sub};
use maskcontrol_motion::Joints;
use serde::Serialize;

/// Mean per-joint position error in millimetres, over the frames both motions have.
pub fn mpjpe_mm(pred: &Joints, target: &Joints) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (p, t) in pred.frames.iter().zip(&target.frames) {
        for (a, b) in p.iter().zip(t) {
            sum += norm(sub(*a, *b));
            n += 1;
        }
    }
    1000.0 * sum / n.max(1) as f64
}

/// MPJPE after putting both motions' pelvis at the origin on every frame (MoMask's
/// `calculate_mpjpe`): the pose error without the trajectory error.
pub fn root_aligned_mpjpe_mm(pred: &Joints, target: &Joints) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (p, t) in pred.frames.iter().zip(&target.frames) {
        for (a, b) in p.iter().zip(t) {
            sum += norm(sub(sub(*a, p[0]), sub(*b, t[0])));
            n += 1;
        }
    }
    1000.0 * sum / n.max(1) as f64
}

/// How one codebook is used over a set of motions.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CodebookUsage {
    /// Fraction of the codes chosen at least once.
    pub used: f64,
    /// `exp(entropy)` of the code distribution: the effective number of codes in use.
    pub perplexity: f64,
}

impl CodebookUsage {
    pub fn from_counts(counts: &[u64]) -> Self {
        let total: u64 = counts.iter().sum();
        let used = counts.iter().filter(|c| **c > 0).count() as f64 / counts.len().max(1) as f64;
        let entropy: f64 = counts
            .iter()
            .filter(|c| **c > 0)
            .map(|c| {
                let p = *c as f64 / total as f64;
                -p * p.ln()
            })
            .sum();
        Self { used, perplexity: entropy.exp() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perplexity_of_uniform_and_single_use() {
        let u = CodebookUsage::from_counts(&[5, 5, 5, 5]);
        assert!((u.perplexity - 4.0).abs() < 1e-9 && u.used == 1.0);
        let s = CodebookUsage::from_counts(&[9, 0, 0, 0]);
        assert!((s.perplexity - 1.0).abs() < 1e-9 && s.used == 0.25);
    }

    #[test]
    fn mpjpe_of_a_shift() {
        let a = Joints { frames: vec![[[0.0; 3]; 22]; 2] };
        let b = Joints { frames: vec![[[0.003, 0.004, 0.0]; 22]; 2] };
        assert!((mpjpe_mm(&a, &b) - 5.0).abs() < 1e-9);
    }
}
