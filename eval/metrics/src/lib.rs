//! Evaluation of motions: joints in, numbers out (no files, no models).
//!
//! - [`physical`]: checks of whether a motion does what its text says, from physical facts
//!   (how far the pelvis travels, which wrist goes up), usable without a learned evaluator;
//! - [`reconstruction`]: the tokenizer's metrics (MPJPE, root-aligned MPJPE, codebook usage);
//! - [`control`]: the paper's control errors (Traj. Err., Loc. Err., Avg. Err.) and the foot
//!   skating ratio;
//! - [`realism`]: how physical a motion is (bone-length ranges, floor penetration, hovering
//!   feet, jerk, with the skating ratio);
//! - [`text_motion`]: the text-motion metrics on evaluator embeddings (FID, R-precision,
//!   matching score, diversity, multimodality) and the confidence interval over repeats.

pub mod control;
pub mod physical;
pub mod realism;
pub mod reconstruction;
pub mod text_motion;
