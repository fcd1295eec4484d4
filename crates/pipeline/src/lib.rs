//! The inference core of MaskControl: everything between a trained model folder and a motion.
//!
//! - [`model_dir`]: model folders (manifest, configs, shape-checked safetensors weights with
//!   their hashes, consistency between a tokenizer and the transformers trained on it), loaded
//!   through one generic [`model_dir::Component`] trait;
//! - [`weights`]: safetensors save/load with shape checks, atomic writes;
//! - [`text`]: the frozen sentence encoder (all-MiniLM-L6-v2 or CLIP's text transformer) from a
//!   Hugging Face folder;
//! - [`bench`]: timings of generation and its parts at a model size, with random weights;
//! - [`control_eval`]: control error against real motions' joints, with and without the
//!   Logits Regularizer;
//! - [`control_file`]: control inputs (a versioned JSON file or a dense `.npy`), with errors
//!   that name the file and the problem;
//! - [`generator`]: text -> base tokens -> residual tokens -> latent -> joints, on a fixed
//!   canvas with one seeded random stream per request;
//! - [`reconstruct`]: motion -> tokens -> motion;
//! - [`lengths`]: the one rule for legal motion lengths;
//! - [`home`]: where the default model and encoder are, wherever the program runs;
//! - [`text_checks`]: physical checks that generated motion follows its text;
//! - [`text_motion_eval`]: FID, R-precision, matching score and diversity with the folder's
//!   evaluator network.
//!
//! The training crate builds on this one, never the reverse.

pub mod bench;
pub mod control_eval;
pub mod control_file;
pub mod generator;
pub mod home;
pub mod lengths;
pub mod model_dir;
pub mod reconstruct;
pub mod tensors;
pub mod text;
pub mod text_checks;
pub mod text_motion_eval;
pub mod weights;

pub use generator::{ControlReport, Controlled, Generator, Parts, Request, Seconds};
pub use lengths::LengthRule;
pub use model_dir::{Component, ModelDir};

/// A problem loading a model or running it, always naming the file or input concerned.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Data(#[from] maskcontrol_data::DataError),
    /// A model folder, weight file or encoder that is missing, damaged or mismatched.
    #[error("{0}")]
    Model(String),
    /// A request the models cannot serve (a length out of range, an empty prompt).
    #[error("{0}")]
    Input(String),
}

pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
