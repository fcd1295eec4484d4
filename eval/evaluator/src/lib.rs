//! A text-motion evaluator: one embedding per motion and one per text, close together when the
//! text describes the motion. FID, R-precision, the matching score and diversity
//! (`maskcontrol_metrics::text_motion`, reference §7.3) are computed on these embeddings.
//!
//! The literature's evaluator (Guo et al., CVPR 2022, <https://arxiv.org/abs/2204.14109>) is a
//! convolutional movement encoder, a bidirectional GRU over its output and a GRU text encoder over
//! GloVe vectors, trained on HumanML3D. That network cannot be had here, so this one is trained on
//! our own data, and its figures compare models on that data with each other, never with the
//! paper's numbers. It keeps the movement encoder's shape (§7.3: two `Conv1d(k4, s2, p1)`, dropout,
//! LeakyReLU(0.2), a linear, on normalised features without the 4 foot contacts), replaces the GRU
//! by a small transformer encoder with a masked mean over time, and reads the frozen sentence
//! encoder's embedding through a two-layer head:
//!
//! ```text
//! m = MovementEncoder(x[..., :259])                  frames -> frames / 4, width
//! z_motion = normalize(Head(mean_t Transformer(m + PE)))
//! z_text   = normalize(TextHead(sentence_embedding))
//! ```
//!
//! Both embeddings are unit vectors, trained with a contrastive (InfoNCE) loss over cosine
//! similarity: for unit vectors the Euclidean distances the metrics use rank as the similarities
//! do.

mod config;
mod inputs;
mod model;

pub use config::EvaluatorConfig;
pub use inputs::{embed_inputs, embedding_rows, evaluator_input};
pub use model::{contrastive_loss, TextMotionEvaluator};

/// The features the evaluator reads: HumanML3D's 263 without the 4 foot contacts at the end.
pub const MOTION_FEATURES: usize = 259;
