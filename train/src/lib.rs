//! Training infrastructure shared by every MaskControl model, and the training loops.
//!
//! - [`config`]: TOML training configs (model sizes by preset + overrides, data, optimiser,
//!   schedule, run);
//! - [`schedule`]: warm-up + step-decay learning rate, a pure function of the iteration;
//! - [`rng`]: per-iteration random streams, so that a resumed run draws what an uninterrupted
//!   one would;
//! - [`data`]: random windows of normalised motions from a HumanML3D-layout dataset;
//! - [`checkpoint`]: optimiser state and atomic checkpoints (weights through
//!   `maskcontrol_pipeline::weights`);
//! - [`harness`]: the training loop every model shares;
//! - [`vq`]: the RVQ-VAE training loop and its evaluation;
//! - [`t2m`], [`transformers`]: text-motion samples and the two transformers' training loops;
//! - [`regularizer`]: the Logits Regularizer's training loop on a frozen tokenizer and base.
//!
//! Model folders, weight loading, the text encoder and generation live in
//! `maskcontrol-pipeline`, which this crate builds on.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod evaluator;
pub mod harness;
pub mod regularizer;
pub mod rng;
pub mod schedule;
pub mod t2m;
pub mod transformers;
pub mod vq;

/// A training or loading problem, always naming the file or setting concerned.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Data(#[from] maskcontrol_data::DataError),
    #[error(transparent)]
    Pipeline(#[from] maskcontrol_pipeline::PipelineError),
    #[error("{0}")]
    Config(String),
    #[error("{0}")]
    Checkpoint(String),
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;
