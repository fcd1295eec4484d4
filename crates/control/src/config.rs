//! How much optimisation to run (reference §6.4).

use serde::{Deserialize, Serialize};

use crate::LbfgsSettings;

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
/// (appendix A.6, Table 8: AdamW per step and on the final latent). The others optimise only
/// the final latent, by L-BFGS, with pass budgets chosen on the validation split (RESULTS.md,
/// "L-BFGS on the final latent"): `fast` reaches what `paper-fast` reaches, `balanced`
/// accurate-level precision on the evaluation protocol (targets from a clip's own motion),
/// `medium` what `paper-medium` reaches, and `accurate` every target within 1 cm on requests
/// far from what the text gives (circles, a hand above the head), in a sixth of
/// `paper-accurate`'s passes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// `FAST_PASSES` L-BFGS passes on the final latent.
    Fast,
    /// `BALANCED_PASSES` L-BFGS passes on the final latent.
    Balanced,
    /// `MEDIUM_PASSES` L-BFGS passes on the final latent.
    Medium,
    /// `ACCURATE_PASSES` L-BFGS passes on the final latent.
    Accurate,
    /// The paper's fast: no per-step optimisation, 100 AdamW iterations on the final latent.
    PaperFast,
    /// The paper's medium: no per-step optimisation, 600 on the final latent.
    PaperMedium,
    /// The paper's accurate: 100 iterations after each unmasking step, 600 on the final latent.
    PaperAccurate,
}

/// The fewest passes at which the validation split reached `paper-fast`'s Avg. and Traj. Err.
/// (pelvis and cross).
pub const FAST_PASSES: usize = 10;
/// Accurate-level precision on the validation split (Traj. and Loc. Err. 0, Avg. Err. under
/// 1 cm, pelvis and cross) from 37 passes; rounded up.
pub const BALANCED_PASSES: usize = 40;
/// The validation split reached `paper-medium`'s Avg. Err. (pelvis and cross) from 68 passes;
/// rounded up.
pub const MEDIUM_PASSES: usize = 80;
/// Every target within 1 cm on the far requests of RESULTS.md (a 1.5 m circle, a hand above
/// the head while walking), but for a sharp zigzag, which needs the reference's objective
/// (bone weight 0) and 600; and within 17 s at the paper's sizes on 2 cores (issue 18's bar).
pub const ACCURATE_PASSES: usize = 250;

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
            Preset::Fast => (0, FAST_PASSES),
            Preset::Balanced => (0, BALANCED_PASSES),
            Preset::Medium => (0, MEDIUM_PASSES),
            Preset::Accurate => (0, ACCURATE_PASSES),
            Preset::PaperFast => (0, 100),
            Preset::PaperMedium => (0, 600),
            Preset::PaperAccurate => (100, 600),
        }
    }

    /// L-BFGS for the final latent, or `None` for the paper's AdamW.
    pub fn lbfgs(self) -> Option<LbfgsSettings> {
        match self {
            Preset::PaperFast | Preset::PaperMedium | Preset::PaperAccurate => None,
            _ => Some(LbfgsSettings::default()),
        }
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
    /// With settings, the final latent is optimised by L-BFGS instead of AdamW (`adam` then
    /// applies to the per-step stage only) and `final_iters` counts its decoder passes.
    #[serde(default)]
    pub lbfgs: Option<LbfgsSettings>,
}

impl OptimizationConfig {
    /// No optimisation at all (the regularizer or the base alone).
    pub fn off() -> Self {
        Self { step_iters: 0, final_iters: 0, adam: AdamSettings::default(), temperature: 1.0, tolerance: Some(1e-3), lbfgs: None }
    }

    pub fn preset(preset: Preset) -> Self {
        let (step_iters, final_iters) = preset.schedule();
        Self { step_iters, final_iters, lbfgs: preset.lbfgs(), ..Self::off() }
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
        for p in [Preset::PaperFast, Preset::PaperMedium, Preset::PaperAccurate] {
            let c = OptimizationConfig::preset(p);
            assert_eq!((c.adam, c.lbfgs), (AdamSettings::default(), None), "{}: the reference's AdamW", p.name());
        }
        for p in [Preset::Fast, Preset::Balanced, Preset::Medium, Preset::Accurate] {
            let c = OptimizationConfig::preset(p);
            assert!(c.lbfgs.is_some() && c.step_iters == 0, "{}: L-BFGS on the final latent only", p.name());
        }
    }
}
