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
/// first (the state last, so a staging folder with a state is complete), which then replaces
/// the previous checkpoint in two renames. A process killed between them leaves the complete
/// staging or previous folder, which [`find_checkpoint`] takes; the next write removes them.
pub fn write_checkpoint<M: ModuleSnapshot>(run: &Path, model: &M, optimizer: OptimizerRecord, state: &TrainState) -> Result<Checkpoint> {
    let staging = Checkpoint { dir: run.join(format!("{PARTIAL}{}", std::process::id())) };
    let _ = std::fs::remove_dir_all(&staging.dir);
    std::fs::create_dir_all(&staging.dir).map_err(|e| checkpoint_error(&staging.dir, format!("cannot create: {e}")))?;
    save_weights(model, &staging.weights())?;
    optimizer
        .save(staging.optimizer())
        .map_err(|e| checkpoint_error(&staging.optimizer(), format!("cannot write optimiser state: {e:?}")))?;
    let json = serde_json::to_string_pretty(state).expect("state serialises");
    maskcontrol_data::fsutil::write_text_atomic(&staging.state(), &json)?;
    let done = Checkpoint { dir: run.join("checkpoint") };
    let old = run.join(format!("{OLD}{}", std::process::id()));
    if done.dir.exists() {
        std::fs::rename(&done.dir, &old).map_err(|e| checkpoint_error(&done.dir, format!("cannot replace: {e}")))?;
    }
    std::fs::rename(&staging.dir, &done.dir).map_err(|e| checkpoint_error(&done.dir, format!("cannot write: {e}")))?;
    // This run's previous checkpoint, and what killed runs left behind.
    for stale in leftover_dirs(run) {
        let _ = std::fs::remove_dir_all(stale);
    }
    for stale in stale_temporary_files(run) {
        let _ = std::fs::remove_file(stale);
    }
    Ok(done)
}

const PARTIAL: &str = ".checkpoint.partial-";
const OLD: &str = ".checkpoint.old-";

/// Staging and replaced checkpoint folders (of this process or of killed ones).
fn leftover_dirs(run: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(run) else { return Vec::new() };
    entries
        .flatten()
        .filter(|e| e.file_name().to_str().is_some_and(|n| n.starts_with(PARTIAL) || n.starts_with(OLD)))
        .map(|e| e.path())
        .collect()
}

/// Model files a killed process was writing (`write_atomic`'s `.<name>.tmp-<pid>`): never
/// renamed into place, so nothing reads them.
fn stale_temporary_files(run: &Path) -> Vec<PathBuf> {
    let own = format!(".tmp-{}", std::process::id());
    let Ok(entries) = std::fs::read_dir(run) else { return Vec::new() };
    entries
        .flatten()
        .filter(|e| e.file_name().to_str().is_some_and(|n| n.starts_with('.') && n.contains(".tmp-") && !n.ends_with(&own)))
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .map(|e| e.path())
        .collect()
}

fn complete(c: &Checkpoint) -> bool {
    c.state().is_file() && c.weights().is_file() && c.optimizer().is_file()
}

/// The newest complete checkpoint of a run folder: `checkpoint/`, or, if a process was killed
/// while replacing it, the staging or previous folder it left.
pub fn find_checkpoint(run: &Path) -> Option<Checkpoint> {
    let mut candidates: Vec<Checkpoint> =
        std::iter::once(run.join("checkpoint")).chain(leftover_dirs(run)).map(|dir| Checkpoint { dir }).collect();
    candidates.retain(complete);
    candidates.into_iter().filter_map(|c| c.read_state().ok().map(|s| (s.iteration, c))).max_by_key(|(i, _)| *i).map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake_checkpoint(dir: &Path, iteration: Option<u64>) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("weights.safetensors"), b"w").unwrap();
        std::fs::write(dir.join("optimizer.bpk"), b"o").unwrap();
        if let Some(iteration) = iteration {
            let state = TrainState { iteration, seed: 1, config: String::new(), elapsed_secs: 0.0 };
            std::fs::write(dir.join("state.json"), serde_json::to_string(&state).unwrap()).unwrap();
        }
    }

    #[test]
    fn a_kill_between_the_two_renames_leaves_a_checkpoint_that_is_found() {
        let run = tempfile::tempdir().unwrap();
        assert!(find_checkpoint(run.path()).is_none());
        // Killed after moving the old checkpoint aside, before the staged one took its name.
        fake_checkpoint(&run.path().join(".checkpoint.old-7"), Some(10));
        fake_checkpoint(&run.path().join(".checkpoint.partial-7"), Some(11));
        assert_eq!(find_checkpoint(run.path()).unwrap().read_state().unwrap().iteration, 11);
        // A staging folder without its state (written last) is incomplete and ignored.
        fake_checkpoint(&run.path().join(".checkpoint.partial-8"), None);
        fake_checkpoint(&run.path().join("checkpoint"), Some(9));
        assert_eq!(find_checkpoint(run.path()).unwrap().read_state().unwrap().iteration, 11);
        std::fs::write(run.path().join(".vq.safetensors.tmp-8"), b"cut").unwrap();
        std::fs::write(run.path().join("vq.safetensors"), b"whole").unwrap();
        assert_eq!(stale_temporary_files(run.path()), vec![run.path().join(".vq.safetensors.tmp-8")]);
        assert_eq!(leftover_dirs(run.path()).len(), 3);
    }
}
