//! The motion tokenizer: a residual vector-quantised VAE (RVQ-VAE) over HumanML3D features.
//!
//! MoMask (Guo et al., CVPR 2024, <https://arxiv.org/abs/2312.00063>) introduced it and
//! MaskControl (Pinyoanuntapong et al., ICCV 2025, <https://arxiv.org/abs/2410.10780>) reuses it
//! unchanged: a 1D-convolutional encoder down-samples a motion 4x in time, a stack of residual
//! quantizers turns each latent into one code per layer, and a convolutional decoder maps the
//! summed codes back to features. MaskControl also decodes *continuous* latents (expectations
//! over the base codebook), which is why [`RvqVae::decode_latent`] is differentiable.
//!
//! - [`RvqVaeConfig`]: every size, with [`RvqVaeConfig::paper`], [`RvqVaeConfig::cpu`],
//!   [`RvqVaeConfig::tiny`];
//! - [`encdec`]: `ResConv1dBlock`, `Resnet1d`, `Encoder`, `Decoder`, and `DecoderBackward`, the
//!   frozen decoder's input gradient written out (the logits optimisation's inner loop);
//! - [`conv`]: their stride-1 convolutions as one matrix product each (im2col);
//! - [`quantizer`]: one EMA codebook with dead-code reset;
//! - [`residual`]: the residual stack with quantize dropout;
//! - [`model`]: the full model, its training step and its loss;
//! - [`expectation`]: Differentiable Expectation Sampling, the frozen decode path from logits or
//!   latents to joints that control differentiates.

pub mod config;
pub mod conv;
pub mod encdec;
pub mod expectation;
pub mod model;
pub mod quantizer;
pub mod residual;

pub use config::RvqVaeConfig;
pub use expectation::DifferentiableExpectation;
pub use model::{reconstruction_loss, RvqVae, TrainOutput};
pub use quantizer::EmaStatistics;
