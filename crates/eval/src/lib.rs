//! Evaluation of motions: joints in, numbers out (no files, no models).
//!
//! - [`physical`]: checks of whether a motion does what its text says, from physical facts
//!   (how far the pelvis travels, which wrist goes up), usable without a learned evaluator;
//! - [`reconstruction`]: the tokenizer's metrics (MPJPE, root-aligned MPJPE, codebook usage);
//! - [`control`]: the paper's control errors (Traj. Err., Loc. Err., Avg. Err.) and the foot
//!   skating ratio.
//!
//! The text-motion metrics (FID, R-precision, diversity) come with the evaluation issue.

pub mod control;
pub mod physical;
pub mod reconstruction;
