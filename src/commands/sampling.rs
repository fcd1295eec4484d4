//! Command-line options shared by the commands that generate: the sampler and Logits
//! Optimization.

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use maskcontrol_control::{OptimizationConfig, Preset};
use maskcontrol_mmm::generate::GenerationConfig;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SamplingArg {
    /// MaskControl's sampler: Gumbel-softmax soft embeddings, decode from the logits, argmax
    /// residual layers.
    Soft,
    /// MoMask's: ids drawn from the top-k softmax at the temperature, decode from ids, residual
    /// layers drawn from their top-k.
    Ids,
}

impl SamplingArg {
    /// The sampler's defaults.
    pub fn config(self) -> GenerationConfig {
        match self {
            SamplingArg::Soft => GenerationConfig::default(),
            SamplingArg::Ids => GenerationConfig::momask(),
        }
    }
}

#[derive(Args, Clone, Debug)]
pub struct SamplerArgs {
    /// Unmasking steps.
    #[arg(long, default_value_t = 10)]
    pub steps: usize,
    /// Classifier-free guidance scale of the base layer.
    #[arg(long, default_value_t = 4.0)]
    pub cfg: f64,
    /// Classifier-free guidance scale of the residual layers.
    #[arg(long, default_value_t = 5.0)]
    pub res_cfg: f64,
    /// Softmax temperature of the base layer's sampling and decoding.
    #[arg(long, default_value_t = 1.0)]
    pub temperature: f64,
    /// Keep only the top (1 - ratio) of the codes before sampling [default: none for soft,
    /// 0.9 for ids].
    #[arg(long)]
    pub topk: Option<f64>,
    #[arg(long, value_enum, default_value_t = SamplingArg::Soft)]
    pub sampling: SamplingArg,
    /// Soft sampling without Gumbel noise on the logits.
    #[arg(long)]
    pub no_gumbel: bool,
}

impl SamplerArgs {
    pub fn config(&self) -> Result<GenerationConfig> {
        if self.steps == 0 {
            bail!("--steps must be at least 1");
        }
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            bail!("--temperature must be a positive number");
        }
        let base = self.sampling.config();
        let topk_ratio = match self.sampling {
            SamplingArg::Soft => self.topk,
            SamplingArg::Ids => Some(self.topk.unwrap_or(0.9)),
        };
        Ok(GenerationConfig {
            steps: self.steps,
            cond_scale: self.cfg,
            res_cond_scale: self.res_cfg,
            temperature: self.temperature,
            topk_ratio,
            gumbel: base.gumbel && !self.no_gumbel,
            ..base
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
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
    /// The paper's fast: 100 iterations on the final latent.
    PaperFast,
    /// The paper's medium: 600 iterations on the final latent.
    PaperMedium,
    /// The paper's accurate: 100 iterations after each unmasking step, then 600 on the final latent.
    PaperAccurate,
    /// No Logits Optimization (the regularizer alone, or the base).
    Off,
}

impl PresetArg {
    pub fn preset(self) -> Option<Preset> {
        match self {
            PresetArg::Fast => Some(Preset::Fast),
            PresetArg::Balanced => Some(Preset::Balanced),
            PresetArg::Medium => Some(Preset::Medium),
            PresetArg::Accurate => Some(Preset::Accurate),
            PresetArg::PaperFast => Some(Preset::PaperFast),
            PresetArg::PaperMedium => Some(Preset::PaperMedium),
            PresetArg::PaperAccurate => Some(Preset::PaperAccurate),
            PresetArg::Off => None,
        }
    }
}

#[derive(Args, Clone, Debug)]
pub struct OptimizationArgs {
    /// Logits Optimization preset (reference §6.4).
    #[arg(long, value_enum, default_value_t = PresetArg::Accurate)]
    pub preset: PresetArg,
    /// Iterations on the logits after each unmasking step [default: the preset's].
    #[arg(long)]
    pub step_iters: Option<usize>,
    /// Iterations on the final latent [default: the preset's].
    #[arg(long)]
    pub final_iters: Option<usize>,
    /// Iterations of the decoder-free polish of the decoded features after the final latent
    /// (root and joint-position channels, smoothed over neighbouring frames; each costs about a
    /// hundredth of a decoder pass; 0: none, as the reference) [default: the preset's, 200 for
    /// accurate, else 0].
    #[arg(long)]
    pub polish_iters: Option<usize>,
    /// With a polish: the final latent stops once every target is within this many metres and
    /// the polish takes it down to --tolerance (0: the latent runs to --tolerance itself)
    /// [default: the preset's, 0.03 for accurate; 0.03 too where --polish-iters adds a polish
    /// to a preset without one].
    #[arg(long)]
    pub handover: Option<f64>,
    /// AdamW learning rate (the per-step stage, and the final one unless it runs L-BFGS)
    /// [default: 0.06, the paper's].
    #[arg(long)]
    pub lr: Option<f64>,
    /// Let the AdamW rate fall geometrically over each stage to this value [default: none; the
    /// paper keeps the rate constant].
    #[arg(long)]
    pub lr_final: Option<f64>,
    /// A motion stops optimising once every target is within this many metres and its
    /// obstacle and floor terms are zero (0: always run every iteration, as the reference).
    #[arg(long, default_value_t = 0.001)]
    pub tolerance: f64,
    /// Optimiser of the final latent: the reference's AdamW, or L-BFGS (a quasi-Newton method
    /// with a backtracking line search; --final-iters then counts its decoder passes) [default:
    /// the preset's].
    #[arg(long, value_enum)]
    pub final_optimizer: Option<FinalOptimizerArg>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FinalOptimizerArg {
    Adamw,
    Lbfgs,
}

impl OptimizationArgs {
    pub fn config(&self) -> Result<OptimizationConfig> {
        let positive = |v: Option<f64>| v.is_none_or(|x| x.is_finite() && x > 0.0);
        if !positive(self.lr) || !positive(self.lr_final) {
            bail!("--lr and --lr-final must be positive numbers");
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            bail!("--tolerance must be a number of metres >= 0");
        }
        let mut c = self.preset.preset().map_or_else(OptimizationConfig::off, OptimizationConfig::preset);
        c.step_iters = self.step_iters.unwrap_or(c.step_iters);
        c.final_iters = self.final_iters.unwrap_or(c.final_iters);
        c.polish_iters = self.polish_iters.unwrap_or(c.polish_iters);
        if let Some(h) = self.handover {
            if !(h.is_finite() && h >= 0.0) {
                bail!("--handover must be a number of metres >= 0");
            }
            c.handover = (h > 0.0).then_some(h);
        } else if c.polish_iters > 0 && c.handover.is_none() && self.polish_iters.is_some() {
            c.handover = Some(maskcontrol_control::ACCURATE_HANDOVER_M);
        }
        c.adam.lr = self.lr.unwrap_or(c.adam.lr);
        c.adam.lr_final = self.lr_final.or(c.adam.lr_final);
        match self.final_optimizer {
            Some(FinalOptimizerArg::Adamw) => c.lbfgs = None,
            Some(FinalOptimizerArg::Lbfgs) => c.lbfgs = Some(c.lbfgs.unwrap_or_default()),
            None => {}
        }
        if (self.lr.is_some() || self.lr_final.is_some()) && c.step_iters == 0 && c.lbfgs.is_some() {
            bail!(
                "--lr and --lr-final set AdamW's rate, and --preset {} runs only L-BFGS (on the final latent): \
                 add --final-optimizer adamw, or --step-iters N for AdamW after each unmasking step",
                self.name()
            );
        }

        c.tolerance = (self.tolerance > 0.0).then_some(self.tolerance);
        Ok(c)
    }

    pub fn name(&self) -> &'static str {
        self.preset.preset().map_or("off", Preset::name)
    }

    /// What a row name adds when `config`'s polish departs from the preset's (`, no polish`,
    /// `, polish 200`), so tables of both stay readable.
    pub fn polish_suffix(&self, config: &OptimizationConfig) -> String {
        let preset = self.preset.preset().map(OptimizationConfig::preset);
        let (iters, handover) = preset.map_or((0, None), |p| (p.polish_iters, p.handover));
        match (config.polish_iters, config.handover) {
            (n, h) if n == iters && h == handover => String::new(),
            (0, _) => ", no polish".to_string(),
            (n, Some(h)) => format!(", polish {n} from {:.1} cm", h * 100.0),
            (n, None) => format!(", polish {n}"),
        }
    }
}

/// What a row or curve name adds for a number of unmasking steps other than the sampler's
/// default (`, 1 step`, `, 4 steps`), so tables of several runs stay readable.
pub fn steps_suffix(steps: usize) -> String {
    match steps {
        n if n == GenerationConfig::default().steps => String::new(),
        1 => ", 1 step".to_string(),
        n => format!(", {n} steps"),
    }
}

/// Total optimisation iterations one batch of `config` runs at most.
pub fn planned_iterations(config: &OptimizationConfig, steps: usize) -> u64 {
    (config.step_iters * steps + config.final_iters + config.polish_iters) as u64
}
