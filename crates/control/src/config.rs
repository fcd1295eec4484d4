//! How much optimisation to run (reference §6.4).

use serde::{Deserialize, Serialize};

/// AdamW as MaskControl runs it for the logits and the latent (reference §6.2: lr 0.06, betas
/// (0.5, 0.9), weight decay 1e-6; epsilon 1e-8 is PyTorch's default, Burn's is 1e-5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamSettings {
    pub lr: f64,
    /// With a value, the rate falls geometrically from `lr` at a stage's first iteration to
    /// this at its last (the reference keeps `lr` throughout).
    #[serde(default)]
    pub lr_final: Option<f64>,
    pub beta1: f32,
    pub beta2: f32,
    pub epsilon: f32,
    pub weight_decay: f32,
}

impl Default for AdamSettings {
    fn default() -> Self {
        Self { lr: 0.06, lr_final: None, beta1: 0.5, beta2: 0.9, epsilon: 1e-8, weight_decay: 1e-6 }
    }
}

impl AdamSettings {
    /// The rate of iteration `it` of a stage of `iterations`.
    pub fn lr_at(&self, it: usize, iterations: usize) -> f64 {
        match self.lr_final {
            Some(end) if iterations > 1 => self.lr * (end / self.lr).powf(it as f64 / (iterations - 1) as f64),
            _ => self.lr,
        }
    }
}

/// How much optimisation to run. The `paper-*` presets are the paper's three schedules
/// (appendix A.6, Table 8), and `medium` and `accurate` keep them under their old names;
/// `fast` and `balanced` are cheaper schedules chosen on the validation split (RESULTS.md,
/// "Fewer decoder passes"): `fast` reaches about what `paper-fast` reaches with a fifth of its
/// passes, `balanced` reaches accurate-level precision on the evaluation protocol (targets from
/// a clip's own motion) with a sixth of `accurate`'s, but not on requests far from what the text
/// gives (a circle), where the per-step optimisation of `accurate` is what works.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// `FAST_FINAL_ITERS` iterations on the final latent at a high rate.
    Fast,
    /// `BALANCED_FINAL_ITERS` iterations on the final latent, none per step.
    Balanced,
    /// No per-step optimisation, 600 on the final latent (= `paper-medium`).
    Medium,
    /// 100 iterations after each unmasking step, 600 on the final latent (= `paper-accurate`).
    Accurate,
    /// The paper's fast: no per-step optimisation, 100 iterations on the final latent.
    PaperFast,
    /// The paper's medium: no per-step optimisation, 600 on the final latent.
    PaperMedium,
    /// The paper's accurate: 100 iterations after each unmasking step, 600 on the final latent.
    PaperAccurate,
}

/// `fast`'s final-latent budget and rate: the fewest iterations at which the validation split
/// reached what `paper-fast`'s 100 at 0.06 reach (Avg. Err. and Traj. Err., pelvis and cross).
pub const FAST_FINAL_ITERS: usize = 20;
const FAST_LR: f64 = 0.5;
/// `balanced`'s final-latent budget and rate: the fewest iterations found to reach
/// accurate-level precision (Traj. and Loc. Err. 0, Avg. Err. under 1 cm, pelvis and cross) on
/// the validation split; the paper's 0.06 needs 300, falling rates did worse.
pub const BALANCED_FINAL_ITERS: usize = 250;
const BALANCED_LR: f64 = 0.1;

impl Preset {
    pub const ALL: [Preset; 7] =
        [Preset::Fast, Preset::Balanced, Preset::Medium, Preset::Accurate, Preset::PaperFast, Preset::PaperMedium, Preset::PaperAccurate];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Fast => "fast",
            Preset::Balanced => "balanced",
            Preset::Medium => "medium",
            Preset::Accurate => "accurate",
            Preset::PaperFast => "paper-fast",
            Preset::PaperMedium => "paper-medium",
            Preset::PaperAccurate => "paper-accurate",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// `(iterations after each unmasking step, iterations on the final latent)`.
    pub fn schedule(self) -> (usize, usize) {
        match self {
            Preset::Fast => (0, FAST_FINAL_ITERS),
            Preset::Balanced => (0, BALANCED_FINAL_ITERS),
            Preset::PaperFast => (0, 100),
            Preset::Medium | Preset::PaperMedium => (0, 600),
            Preset::Accurate | Preset::PaperAccurate => (100, 600),
        }
    }

    /// The optimiser: the reference's for the paper's schedules; higher rates for the shorter ones.
    pub fn adam(self) -> AdamSettings {
        let lr = match self {
            Preset::Fast => FAST_LR,
            Preset::Balanced => BALANCED_LR,
            _ => return AdamSettings::default(),
        };
        AdamSettings { lr, ..AdamSettings::default() }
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
        let (step_iters, final_iters) = preset.schedule();
        Self { step_iters, final_iters, adam: preset.adam(), ..Self::off() }
    }

    pub fn is_off(&self) -> bool {
        self.step_iters == 0 && self.final_iters == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_falls_geometrically_from_lr_to_lr_final() {
        let constant = AdamSettings::default();
        assert_eq!((constant.lr_at(0, 100), constant.lr_at(99, 100)), (0.06, 0.06));
        let falling = AdamSettings { lr: 0.3, lr_final: Some(0.03), ..AdamSettings::default() };
        assert!((falling.lr_at(0, 11) - 0.3).abs() < 1e-12 && (falling.lr_at(10, 11) - 0.03).abs() < 1e-12);
        assert!((falling.lr_at(5, 11) - (0.3f64 * 0.03).sqrt()).abs() < 1e-12, "halfway: the geometric mean");
        assert_eq!(falling.lr_at(0, 1), 0.3, "a one-iteration stage keeps lr");
    }

    #[test]
    fn every_preset_has_a_name_and_the_paper_schedules_stay() {
        for p in Preset::ALL {
            assert_eq!(Preset::from_name(p.name()), Some(p));
        }
        assert_eq!(Preset::PaperFast.schedule(), (0, 100));
        assert_eq!(Preset::PaperMedium.schedule(), (0, 600));
        assert_eq!(Preset::PaperAccurate.schedule(), (100, 600));
        assert_eq!((Preset::Accurate.schedule(), Preset::Accurate.adam()), (Preset::PaperAccurate.schedule(), AdamSettings::default()));
        assert_eq!(OptimizationConfig::preset(Preset::PaperAccurate).adam, AdamSettings::default());
    }
}
