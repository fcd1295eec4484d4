//! Evaluation of motions: joints in, numbers out (no files, no models).
//!
//! - [`physical`]: checks of whether a motion does what its text says, from physical facts
//!   (how far the pelvis travels, which wrist goes up), usable without a learned evaluator;
//! - [`reconstruction`]: the tokenizer's metrics (MPJPE, root-aligned MPJPE, codebook usage).
//!
//! The paper's metrics (FID, R-precision, diversity, foot skating, control errors) come with
//! the evaluation issue.

pub mod physical;
pub mod reconstruction;
