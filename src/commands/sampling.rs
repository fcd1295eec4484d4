//! Command-line options shared by the commands that generate: the sampler and Logits
//! Optimization.

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use maskcontrol_control::{BodySettings, OptimizationConfig, Preset};
use maskcontrol_mmm::generate::{GenerationConfig, Sampling};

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
    #[arg(long, value_enum, default_value_t = Sampling::SoftEmbedding)]
    pub sampling: Sampling,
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
        let base = GenerationConfig::of(self.sampling);
        let topk_ratio = self.topk.or(base.topk_ratio);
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

#[derive(Args, Clone, Debug)]
pub struct OptimizationArgs {
    /// Logits Optimization preset (reference §6.4).
    #[arg(long, value_enum, default_value_t = Preset::Accurate)]
    pub preset: Preset,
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
    /// A motion stops optimising once every target is within this many metres and its
    /// obstacle and floor terms are zero (0: always run every iteration, as the reference).
    #[arg(long, default_value_t = 0.001)]
    pub tolerance: f64,
    /// Optimiser of the final latent: the reference's AdamW, or L-BFGS (a quasi-Newton method
    /// with a backtracking line search; --final-iters then counts its decoder passes) [default:
    /// the preset's].
    #[arg(long, value_enum)]
    pub final_optimizer: Option<FinalOptimizerArg>,
    /// Keep the decoder's feet: no foot locking where the decoded contacts put a foot down
    /// (ours, not the paper's; on by default).
    #[arg(long)]
    pub no_foot_lock: bool,
    /// Keep the decoder's bone lengths: no rigid skeleton (ours, not the paper's; on by default).
    #[arg(long)]
    pub no_rigid: bool,
    /// L-BFGS passes of the body stage that makes the skeleton rigid and plants the feet (each a
    /// pass over the joints alone, no decoder; 0: off) [default: 150].
    #[arg(long)]
    pub body_iters: Option<usize>,
    /// Weight of the motion's own jerk in the body stage: smooths the shake the optimisation
    /// leaves (ours; the default brings the jerk to the data's at +0.001 FID; 0: off)
    /// [default: 0.03].
    #[arg(long, value_parser = non_negative)]
    pub body_smoothness: Option<f64>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FinalOptimizerArg {
    Adamw,
    Lbfgs,
}

impl OptimizationArgs {
    pub fn config(&self) -> Result<OptimizationConfig> {
        if !self.lr.is_none_or(|x| x.is_finite() && x > 0.0) {
            bail!("--lr must be a positive number");
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            bail!("--tolerance must be a number of metres >= 0");
        }
        let mut c = OptimizationConfig::preset(self.preset);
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
        match self.final_optimizer {
            Some(FinalOptimizerArg::Adamw) => c.lbfgs = None,
            Some(FinalOptimizerArg::Lbfgs) => c.lbfgs = Some(c.lbfgs.unwrap_or_default()),
            None => {}
        }
        if self.lr.is_some() && c.step_iters == 0 && c.lbfgs.is_some() {
            bail!(
                "--lr sets AdamW's rate, and --preset {} runs only L-BFGS (on the final latent): \
                 add --final-optimizer adamw, or --step-iters N for AdamW after each unmasking step",
                self.preset.name()
            );
        }

        c.tolerance = (self.tolerance > 0.0).then_some(self.tolerance);
        c.body = self.body();
        Ok(c)
    }

    /// The body stage's settings from `--no-foot-lock`, `--no-rigid`, `--body-iters` and
    /// `--body-smoothness`.
    pub fn body(&self) -> BodySettings {
        let on = BodySettings::default();
        BodySettings {
            rigid: !self.no_rigid,
            foot_lock: !self.no_foot_lock,
            iters: self.body_iters.unwrap_or(on.iters),
            smoothness: self.body_smoothness.unwrap_or(on.smoothness),
        }
    }
}

/// A weight: finite and at least 0.
fn non_negative(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("'{text}' is not a finite number at least 0")),
    }
}
