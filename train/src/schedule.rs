//! Learning rate: linear warm-up to `lr`, then multiplied by `gamma` at each milestone
//! (MoMask's `lr (it + 1) / (warmup + 1)` warm-up followed by `MultiStepLR`).

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LrSchedule {
    pub lr: f64,
    #[serde(default)]
    pub warmup_iters: u64,
    #[serde(default)]
    pub milestones: Vec<u64>,
    #[serde(default = "default_gamma")]
    pub gamma: f64,
}

fn default_gamma() -> f64 {
    0.1
}

impl LrSchedule {
    pub fn at(&self, iteration: u64) -> f64 {
        if iteration < self.warmup_iters {
            return self.lr * (iteration + 1) as f64 / (self.warmup_iters + 1) as f64;
        }
        let passed = self.milestones.iter().filter(|m| iteration >= **m).count();
        self.lr * self.gamma.powi(passed as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_steps() {
        let s = LrSchedule { lr: 2e-4, warmup_iters: 2000, milestones: vec![150_000, 250_000], gamma: 0.1 };
        assert!((s.at(0) - 2e-4 / 2001.0).abs() < 1e-15);
        assert!((s.at(1999) - 2e-4 * 2000.0 / 2001.0).abs() < 1e-15);
        assert_eq!(s.at(2000), 2e-4);
        assert!((s.at(150_000) - 2e-5).abs() < 1e-15);
        assert!((s.at(300_000) - 2e-6).abs() < 1e-15);
    }
}
