//! How much optimisation to run (reference §6.4).

use serde::{Deserialize, Serialize};

use crate::{BodySettings, LbfgsSettings};

/// AdamW as MaskControl runs it for the logits and the latent (reference §6.2: lr 0.06, betas
/// (0.5, 0.9), weight decay 1e-6; epsilon 1e-8 is PyTorch's default, Burn's is 1e-5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamSettings {
    /// Constant over a stage, as the reference keeps it.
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

/// How much optimisation to run. The `paper-*` presets are the paper's three schedules
/// (appendix A.6, Table 8: AdamW per step and on the final latent). The others optimise only
/// the final latent, by L-BFGS, with pass budgets chosen on the validation split (docs/results/control.md,
/// "L-BFGS on the final latent"): `fast` reaches what `paper-fast` reaches, `balanced`
/// accurate-level precision on the evaluation protocol (targets from a clip's own motion),
/// `medium` what `paper-medium` reaches, and `accurate` every target within 1 mm, also on
/// requests far from what the text gives (circles, a hand above the head, a sharp turn, a
/// zigzag), by running the latent until every target is within 3 cm and polishing the decoded
/// features from there ([`crate::polish_features`]).
///
/// With the `clap` feature it is also the command line's `--preset` value; the doc comments
/// of the variants are its help, so they speak to users.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// 10 L-BFGS passes on the final latent: what paper-fast's 100 AdamW iterations reach.
    Fast,
    /// 40 L-BFGS passes: accurate-level precision (under 1 cm) on targets near what the text gives.
    Balanced,
    /// 80 L-BFGS passes: what paper-medium's 600 AdamW iterations reach.
    Medium,
    /// Up to 250 L-BFGS passes until every target is within 3 cm, then a decoder-free polish of
    /// the features: every target within 1 mm, also on requests far from the text (a 1.5 m
    /// circle, a hand above the head, a sharp turn, a zigzag).
    Accurate,
    /// The paper's fast: 100 AdamW iterations on the final latent.
    PaperFast,
    /// The paper's medium: 600 AdamW iterations on the final latent.
    PaperMedium,
    /// The paper's accurate: 100 iterations after each unmasking step, then 600 on the final latent.
    PaperAccurate,
    /// No Logits Optimization (the regularizer alone, or the base).
    #[default]
    Off,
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
/// The most final-latent passes of `accurate`: within 17 s at the paper's sizes on 2 cores
/// (issue 18's bar). The latent alone left a 90° turn and a sharp zigzag beyond 1 cm at this
/// budget; with the polish every far request of docs/results/control.md meets 1 mm.
pub const ACCURATE_PASSES: usize = 250;
/// The feature polish's budget in `accurate`: what the latent leaves closes in a few dozen
/// iterations, each about a hundredth of a decoder pass.
pub const ACCURATE_POLISH_ITERS: usize = 200;
/// Where `accurate`'s final latent hands over to the polish (metres): chosen on the validation
/// split over 1 and 3 cm (docs/results/control.md, "A decoder-free polish"): the same precision, FID and
/// skating, a third of the passes at 3 cm.
pub const ACCURATE_HANDOVER_M: f64 = 0.03;

impl Preset {
    /// Every preset that optimises (all but `Off`).
    pub const OPTIMIZING: [Preset; 7] =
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
            Preset::Off => "off",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::OPTIMIZING.into_iter().chain([Preset::Off]).find(|p| p.name() == name)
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
            Preset::Off => (0, 0),
        }
    }

    /// Iterations of the feature polish after the final latent: `accurate` only (the others keep
    /// what their pass budgets were chosen for, the `paper-*` ones the reference's method).
    pub fn polish_iters(self) -> usize {
        match self {
            Preset::Accurate => ACCURATE_POLISH_ITERS,
            _ => 0,
        }
    }

    /// L-BFGS for the final latent, or `None` for the paper's AdamW.
    pub fn lbfgs(self) -> Option<LbfgsSettings> {
        match self {
            Preset::PaperFast | Preset::PaperMedium | Preset::PaperAccurate | Preset::Off => None,
            _ => Some(LbfgsSettings::default()),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimizationConfig {
    /// The preset these settings started from (the fields below may depart from it).
    #[serde(default)]
    pub preset: Preset,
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
    /// Iterations of the decoder-free polish of the decoded features after the final latent
    /// ([`crate::polish_features`]; 0: none, the reference's behaviour).
    #[serde(default)]
    pub polish_iters: usize,
    /// With a polish, the final latent stops once every target is within this distance
    /// (metres) and the polish takes the rest down to `tolerance`: the latent's slow tail is
    /// what costs the passes, and a polish that moves the joints a centimetre or two leaves the
    /// motion as natural as the latent's (docs/results/control.md, "A decoder-free polish"). `None`: the
    /// latent runs to `tolerance` itself.
    #[serde(default)]
    pub handover: Option<f64>,
    /// The body stage after everything else ([`crate::settle_body`], ours): a rigid skeleton
    /// and planted feet; on by default, off for the reference's behaviour.
    #[serde(default)]
    pub body: BodySettings,
}

impl OptimizationConfig {
    /// No optimisation at all (the regularizer or the base alone).
    pub fn off() -> Self {
        Self {
            preset: Preset::Off,
            step_iters: 0,
            final_iters: 0,
            adam: AdamSettings::default(),
            temperature: 1.0,
            tolerance: Some(1e-3),
            lbfgs: None,
            polish_iters: 0,
            handover: None,
            body: BodySettings::default(),
        }
    }

    pub fn preset(preset: Preset) -> Self {
        let (step_iters, final_iters) = preset.schedule();
        let handover = (preset.polish_iters() > 0).then_some(ACCURATE_HANDOVER_M);
        Self { preset, step_iters, final_iters, lbfgs: preset.lbfgs(), polish_iters: preset.polish_iters(), handover, ..Self::off() }
    }

    /// The settings of the final-latent stage: stopping at the handover distance when a polish
    /// follows.
    pub fn latent_stage(&self) -> Self {
        match (self.polish_iters, self.handover, self.tolerance) {
            (1.., Some(handover), Some(tol)) => Self { tolerance: Some(tol.max(handover)), ..*self },
            _ => *self,
        }
    }

    pub fn is_off(&self) -> bool {
        self.step_iters == 0 && self.final_iters == 0 && self.polish_iters == 0
    }

    /// The most optimisation iterations one batch runs with `steps` unmasking steps (for a
    /// progress bar).
    pub fn planned_iterations(&self, steps: usize) -> u64 {
        let body = if self.body.is_on() { self.body.iters } else { 0 };
        (self.step_iters * steps + self.final_iters + self.polish_iters + body) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latent_hands_over_to_the_polish_only_when_one_follows() {
        let accurate = OptimizationConfig::preset(Preset::Accurate);
        assert_eq!((accurate.polish_iters, accurate.handover), (ACCURATE_POLISH_ITERS, Some(ACCURATE_HANDOVER_M)));
        assert_eq!(accurate.latent_stage().tolerance, Some(ACCURATE_HANDOVER_M), "the latent stops at the handover");
        let no_polish = OptimizationConfig { polish_iters: 0, ..accurate };
        assert_eq!(no_polish.latent_stage().tolerance, Some(1e-3), "without a polish the latent runs to the tolerance");
        let tight = OptimizationConfig { tolerance: Some(0.05), ..accurate };
        assert_eq!(tight.latent_stage().tolerance, Some(0.05), "a handover never tightens a looser tolerance");
        let exhaustive = OptimizationConfig { tolerance: None, ..accurate };
        assert_eq!(exhaustive.latent_stage().tolerance, None, "no tolerance: every pass runs, as the reference");
        for p in [Preset::Fast, Preset::Balanced, Preset::Medium, Preset::PaperFast, Preset::PaperMedium, Preset::PaperAccurate] {
            assert_eq!(OptimizationConfig::preset(p).polish_iters, 0, "{}: no polish", p.name());
        }
    }

    #[test]
    fn every_preset_has_a_name_and_the_paper_schedules_stay() {
        for p in Preset::OPTIMIZING.into_iter().chain([Preset::Off]) {
            assert_eq!(Preset::from_name(p.name()), Some(p));
        }
        assert_eq!(OptimizationConfig::preset(Preset::Off), OptimizationConfig::off());
        assert!(OptimizationConfig::preset(Preset::Off).is_off());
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
