//! Evaluation of generated motions.
//!
//! - [`physical`]: checks of whether a motion does what its text says, from physical facts
//!   (how far the pelvis travels, which wrist goes up), usable without a learned evaluator.
//!
//! The paper's metrics (FID, R-precision, diversity, foot skating, control errors) come with
//! the evaluation issue.

pub mod physical;
