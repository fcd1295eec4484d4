//! The evaluation harness of MaskControl (Pinyoanuntapong et al., ICCV 2025,
//! <https://arxiv.org/abs/2410.10780>; reference §7): the paper's protocols run on a dataset
//! split with a model folder, and what turns their figures into tables and pictures.
//!
//! The figures themselves are computed by `maskcontrol_metrics` (joints and embeddings in,
//! numbers out) on the embeddings of `maskcontrol_evaluator` (the text-motion network); this
//! crate draws the cases, generates, measures and reports:
//!
//! - [`control`]: control error against real motions' joints (the clips' own ground truth as
//!   targets, reference §7.1-7.2), with and without the Logits Regularizer, beside the base and
//!   the ground truth;
//! - [`text_motion`]: FID, R-precision, matching score and diversity with the folder's
//!   evaluator, and its check on the ground truth beside two negative controls;
//! - [`text_checks`]: physical checks that generated motion follows its text;
//! - [`edit`]: `edit` on real clips beside a naive paste;
//! - [`timeline`]: an STMC-style benchmark of body-part timelines, ours beside the joined
//!   text and the naive stitching;
//! - [`table`]: `eval control`'s whole evaluation (every protocol over repeats), the rows of
//!   the results tables and their Markdown;
//! - [`figures`]: the paper's Figure 6 (error and FID against time) and convergence curves;
//! - [`bench`]: timings of generation and its parts at a model size, with random weights.

pub mod bench;
pub mod control;
pub mod edit;
pub mod figures;
pub mod table;
pub mod text_checks;
pub mod text_motion;
pub mod timeline;

/// A problem running an evaluation or reading its reports.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    #[error(transparent)]
    Pipeline(#[from] maskcontrol_pipeline::PipelineError),
    #[error(transparent)]
    Data(#[from] maskcontrol_data::DataError),
    /// A report file that is not what the harness wrote.
    #[error("{0}")]
    Report(String),
}

pub type Result<T, E = HarnessError> = std::result::Result<T, E>;
