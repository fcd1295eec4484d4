//! The generative masked motion model of MoMask (Guo et al., CVPR 2024,
//! <https://arxiv.org/abs/2312.00063>) as MaskControl (Pinyoanuntapong et al., ICCV 2025,
//! <https://arxiv.org/abs/2410.10780>) retrains it.
//!
//! - [`MaskTransformer`]: predicts base-layer (quantizer 0) codes from a partially masked
//!   sequence, conditioned on a text embedding prepended as token 0. MaskControl trains it with
//!   cross-entropy on *all* non-pad tokens and feeds it soft embeddings at inference.
//! - [`ResidualTransformer`]: predicts the codes of quantizer layer `q` (1..5) from the sum of
//!   the embeddings of layers `< q`, with input and output tables shared across layers.
//! - [`masking`]: the training-time corruption (cosine ratio, BERT-style 10 % random / 88 % mask)
//!   and the cross-entropy;
//! - [`generate`]: iterative unmasking with classifier-free guidance on a fixed canvas, generic
//!   over the model ([`generate::MaskedModel`]) with a per-step hook, then the residual layers;
//! - [`noise`]: one seeded random stream per sample;
//! - [`nn`]: the trunk both transformers share, guidance, and the regularizer's injections.
//!
//! Token ids: codes `0..num_codes`, then `mask_id = num_codes`, `pad_id = num_codes + 1` for
//! the base model; the residual model has only `pad_id = num_codes`.

pub mod config;
pub mod generate;
pub mod masking;
pub mod nn;
pub mod noise;
pub mod residual;
pub mod transformer;

pub use config::{MaskTransformerConfig, ResidualTransformerConfig, TransformerSizes};
pub use nn::Injections;
pub use noise::SampleRngs;
pub use residual::ResidualTransformer;
pub use transformer::MaskTransformer;
