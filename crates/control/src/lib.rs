//! Logits Optimization (MaskControl, Pinyoanuntapong et al., ICCV 2025,
//! <https://arxiv.org/abs/2410.10780>; reference §6).
//!
//! The Logits Regularizer only nudges the masked transformer towards the targets; this crate
//! makes the motion hit them. Differentiable Expectation Sampling makes the decoded joints a
//! differentiable function of the logits (`softmax(l / t + g) @ C_0 -> decoder ->
//! recover_from_ric`), so gradient descent can move the logits themselves:
//!
//! - after each unmasking step, all positions' logits ([`LogitsOptimization`], a step hook of
//!   the sampler; fresh Gumbel noise each iteration, §6.2);
//! - at the end, the continuous latent `e_c` = the expectation of the last logits plus the
//!   residual codes ([`optimize_latent`], §6.3).
//!
//! Both minimise an [`Objective`]: the per-sample normalised masked MSE to the targets of §6.1
//! (any of the 22 joints), plus optional obstacle and floor terms (§6.5) and a bone-length
//! term, each weighted. The reference runs a fresh-state AdamW at every stage (lr 0.06, betas
//! (0.5, 0.9), epsilon 1e-8, weight decay 1e-6; §6.2, §9 item 6), kept in the `paper-*`
//! presets; the others run L-BFGS on the final latent ([`LbfgsSettings`]), which reaches the
//! paper's precision in a sixth to a tenth of the decoder passes, and `accurate` ends with a
//! decoder-free polish of the decoded features ([`polish_features`], ours). A sample stops when every target
//! is within the tolerance and the other terms are zero, so its result does not depend on the
//! batch it ran in. Last, every preset by default, [`settle_body`] (ours) makes the joints a
//! rigid skeleton whose feet plant where the decoded contacts put them down.

mod body;
mod config;
mod lbfgs;
mod objective;
mod optimize;
mod polish;
mod stage;

pub use body::{settle_body, BodySettings, BODY_ITERS, BODY_SMOOTHNESS};
pub use config::{AdamSettings, OptimizationConfig, Preset, ACCURATE_HANDOVER_M};
pub use lbfgs::LbfgsSettings;
pub use objective::{Objective, Sphere, TermValues, Weights};
pub use optimize::{optimize_latent, LogitsOptimization};
pub use polish::{polish_features, OWN_FRAME_SHARE, POSITION_CHANNELS, SMOOTHING_FRAMES};
pub use stage::{ErrorTrace, Progress, StageReport, StepTrace, Tick};
