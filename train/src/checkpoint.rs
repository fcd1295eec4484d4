//! Optimiser state and training state on disk, beside the weights, in one atomic checkpoint.
//!
//! Weights go through `maskcontrol_pipeline::weights` (safetensors, checked on load). Burn keys
//! optimiser state by parameter id, and safetensors keeps no ids, so every parameter gets an id
//! derived from its path (`assign_path_ids`): a model built again from its config then matches
//! the optimiser state it was saved with.

use std::path::{Path, PathBuf};

use burn::optim::record::OptimizerRecord;
use burn::store::ModuleSnapshot;
pub use maskcontrol_pipeline::weights::{assign_path_ids, load_weights, save_weights};
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

fn checkpoint_error(path: &Path, problem: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint(format!("{}: {problem}", path.display()))
}

/// Where a training run is, saved with each checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Iterations completed.
    pub iteration: u64,
    pub seed: u64,
    /// The training config (TOML) that made this run; a resume must use the same one, apart from
    /// the number of iterations.
    pub config: String,
    /// Training wall time so far, in seconds.
    pub elapsed_secs: f64,
}

/// One checkpoint folder: `weights.safetensors`, `optimizer.bpk`, `state.json`.
pub struct Checkpoint {
    pub dir: PathBuf,
}

impl Checkpoint {
    pub fn weights(&self) -> PathBuf {
        self.dir.join("weights.safetensors")
    }

    pub fn optimizer(&self) -> PathBuf {
        self.dir.join("optimizer.bpk")
    }

    pub fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }

    pub fn read_state(&self) -> Result<TrainState> {
        let path = self.state();
        let text = std::fs::read_to_string(&path).map_err(|e| checkpoint_error(&path, format!("cannot read: {e}")))?;
        serde_json::from_str(&text).map_err(|e| checkpoint_error(&path, format!("not a training state: {e}")))
    }

    pub fn read_optimizer(&self) -> Result<OptimizerRecord> {
        let path = self.optimizer();
        OptimizerRecord::load(&path).map_err(|e| checkpoint_error(&path, format!("cannot read optimiser state: {e:?}")))
    }
}

/// Write a complete checkpoint into `<run>/checkpoint/`: everything goes to a staging folder
/// first, which then replaces the previous checkpoint in one rename.
pub fn write_checkpoint<M: ModuleSnapshot>(run: &Path, model: &M, optimizer: OptimizerRecord, state: &TrainState) -> Result<Checkpoint> {
    let staging = Checkpoint { dir: run.join(format!(".checkpoint.partial-{}", std::process::id())) };
    let _ = std::fs::remove_dir_all(&staging.dir);
    std::fs::create_dir_all(&staging.dir).map_err(|e| checkpoint_error(&staging.dir, format!("cannot create: {e}")))?;
    save_weights(model, &staging.weights())?;
    optimizer
        .save(staging.optimizer())
        .map_err(|e| checkpoint_error(&staging.optimizer(), format!("cannot write optimiser state: {e:?}")))?;
    let json = serde_json::to_string_pretty(state).expect("state serialises");
    maskcontrol_data::fsutil::write_text_atomic(&staging.state(), &json)?;
    let done = Checkpoint { dir: run.join("checkpoint") };
    let old = run.join(format!(".checkpoint.old-{}", std::process::id()));
    if done.dir.exists() {
        std::fs::rename(&done.dir, &old).map_err(|e| checkpoint_error(&done.dir, format!("cannot replace: {e}")))?;
    }
    std::fs::rename(&staging.dir, &done.dir).map_err(|e| checkpoint_error(&done.dir, format!("cannot write: {e}")))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(done)
}

/// The checkpoint of a run folder, if it has a complete one.
pub fn find_checkpoint(run: &Path) -> Option<Checkpoint> {
    let c = Checkpoint { dir: run.join("checkpoint") };
    (c.state().is_file() && c.weights().is_file() && c.optimizer().is_file()).then_some(c)
}
