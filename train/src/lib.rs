//! Training infrastructure shared by every MaskControl model, and the training loops.
//!
//! - [`config`]: TOML training configs (model sizes by preset + overrides, data, optimiser,
//!   schedule, run);
//! - [`schedule`]: warm-up + step-decay learning rate, a pure function of the iteration;
//! - [`rng`]: per-iteration random streams, so that a resumed run draws what an uninterrupted
//!   one would;
//! - [`data`]: random windows of normalised motions from a HumanML3D-layout dataset;
//! - [`checkpoint`]: safetensors weights with shape checks, optimiser state, atomic checkpoints;
//! - [`model_dir`]: the model folder (manifest, configs, weights, normalisation);
//! - [`metrics`]: MPJPE, codebook usage and perplexity;
//! - [`vq`]: the RVQ-VAE training loop and its evaluation.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod generation;
pub mod harness;
pub mod metrics;
pub mod model_dir;
pub mod rng;
pub mod schedule;
pub mod t2m;
pub mod text;
pub mod text_checks;
pub mod transformers;
pub mod vq;

/// A training or loading problem, always naming the file or setting concerned.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Data(#[from] maskcontrol_data::DataError),
    #[error("{0}")]
    Config(String),
    #[error("{0}")]
    Checkpoint(String),
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;
