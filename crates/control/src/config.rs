//! How much optimisation to run (reference §6.4).

use serde::{Deserialize, Serialize};

/// AdamW as MaskControl runs it for the logits and the latent (reference §6.2: lr 0.06, betas
/// (0.5, 0.9), weight decay 1e-6; epsilon 1e-8 is PyTorch's default, Burn's is 1e-5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamSettings {
    pub lr: f64,
    pub beta1: f32,
    pub beta2: f32,
    pub epsilon: f32,
    pub weight_decay: f32,
}

impl Default for AdamSettings {
    fn default() -> Self {
        Self { lr: 0.06, beta1: 0.5, beta2: 0.9, epsilon: 1e-8, weight_decay: 1e-6 }
    }
}

/// The paper's three settings (appendix A.6, Table 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// No per-step optimisation, 100 iterations on the final latent.
    Fast,
    /// No per-step optimisation, 600 on the final latent.
    Medium,
    /// 100 iterations after each unmasking step, 600 on the final latent.
    Accurate,
}

impl Preset {
    pub const ALL: [Preset; 3] = [Preset::Fast, Preset::Medium, Preset::Accurate];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Fast => "fast",
            Preset::Medium => "medium",
            Preset::Accurate => "accurate",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimizationConfig {
    /// Iterations on the logits after each unmasking step (reference `each_iter`).
    pub step_iters: usize,
    /// Iterations on the final continuous latent (reference `last_iter`).
    pub final_iters: usize,
    pub adam: AdamSettings,
    /// Softmax temperature of the expectation during the per-step optimisation (reference: 1).
    pub temperature: f64,
    /// A sample stops once every target is within this distance (metres) and its other terms
    /// are zero; `None` always runs every iteration (the reference's behaviour).
    pub tolerance: Option<f64>,
}

impl OptimizationConfig {
    /// No optimisation at all (the regularizer or the base alone).
    pub fn off() -> Self {
        Self { step_iters: 0, final_iters: 0, adam: AdamSettings::default(), temperature: 1.0, tolerance: Some(1e-3) }
    }

    pub fn preset(preset: Preset) -> Self {
        let (step_iters, final_iters) = match preset {
            Preset::Fast => (0, 100),
            Preset::Medium => (0, 600),
            Preset::Accurate => (100, 600),
        };
        Self { step_iters, final_iters, ..Self::off() }
    }

    pub fn is_off(&self) -> bool {
        self.step_iters == 0 && self.final_iters == 0
    }
}
