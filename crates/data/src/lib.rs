//! Files and datasets at the edge of MaskControl: `.npy` arrays, HumanML3D dataset folders,
//! BVH motion capture (with joint maps onto the 22-joint skeleton), and the builder that turns
//! the Bandai-Namco motion-capture archives into a HumanML3D-layout dataset.
//!
//! Every error names the file it concerns; every writer writes to a temporary name and renames,
//! so an interrupted run never leaves a half-written output.

pub mod bandai;
pub mod bvh;
pub mod captions;
pub mod fsutil;
pub mod humanml3d;
pub mod jointmap;
pub mod npy;
pub mod picture;
pub mod plot;
pub mod prepare;
pub mod viewer;

use std::path::{Path, PathBuf};

/// A problem with an input or output file.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: {problem}", path.display())]
    File { path: PathBuf, problem: String },
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    pub fn file(path: impl AsRef<Path>, problem: impl Into<String>) -> Self {
        Self::File { path: path.as_ref().to_path_buf(), problem: problem.into() }
    }
}

pub type Result<T, E = DataError> = std::result::Result<T, E>;
