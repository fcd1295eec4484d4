//! The inference core of MaskControl: everything between a trained model folder and a motion.
//!
//! - [`model_dir`]: model folders (manifest, configs, shape-checked safetensors weights with
//!   their hashes, consistency between a tokenizer and the transformers trained on it), loaded
//!   through one generic [`model_dir::Component`] trait;
//! - [`weights`]: safetensors save/load with shape checks, atomic writes;
//! - [`text`]: the frozen sentence encoder (all-MiniLM-L6-v2 or CLIP's text transformer) from a
//!   Hugging Face folder;
//! - [`control_file`]: control inputs (a versioned JSON file or a dense `.npy`), with errors
//!   that name the file and the problem;
//! - [`generator`]: text -> base tokens -> residual tokens -> latent -> joints, on a fixed
//!   canvas with one seeded random stream per request;
//! - [`edit`]: regenerating the frames or body parts of a motion that are not kept;
//! - [`long`]: motions longer than a canvas, in overlapping windows pinned to each other;
//! - [`timeline`]: body-part timelines (STMC's setting): the file, the SINC heuristic, the
//!   stitched motion and the targets of the final generation;
//! - [`reconstruct`]: motion -> tokens -> motion;
//! - [`report`]: what a controlled generation did (`report.json`);
//! - [`lengths`]: the one rule for legal motion lengths;
//! - [`home`]: where the default model and encoder are, wherever the program runs.
//!
//! The training crate and the evaluation harness (`eval/harness`) build on this one, never the
//! reverse.

pub mod control_file;
pub mod edit;
pub mod feasibility;
pub mod generator;
pub mod home;
pub mod lengths;
pub mod long;
pub mod model_dir;
pub mod reconstruct;
pub mod report;
pub mod tensors;
pub mod text;
pub mod timeline;
pub mod weights;

pub use generator::{ControlledMotion, Generator, Parts, Request};
pub use lengths::LengthRule;
pub use model_dir::{Component, ModelDir};
pub use report::ControlReport;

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
