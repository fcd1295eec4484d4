//! Weights, optimiser state and training state on disk.
//!
//! Weights are safetensors files, checked on load: every tensor the model expects must be there
//! with its shape, and nothing else. Burn keys optimiser state by parameter id, and safetensors
//! keeps no ids, so [`assign_path_ids`] gives every parameter an id derived from its path: a
//! model built again from its config then matches the optimiser state it was saved with.

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::optim::record::OptimizerRecord;
use burn::store::{ApplyError, ModuleSnapshot, SafetensorsStore};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

struct PathIds {
    path: Vec<String>,
}

impl ModuleMapper for PathIds {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let grad = param.is_require_grad();
        let id = maskcontrol_data::captions::stable_hash(&self.path.join("."));
        Param::initialized(ParamId::from(id), param.val()).set_require_grad(grad)
    }
}

/// Give every float parameter an id that is a hash of its path in the module tree.
pub fn assign_path_ids<M: Module>(module: M) -> M {
    module.map(&mut PathIds { path: Vec::new() })
}

fn tmp_path(path: &Path) -> PathBuf {
    maskcontrol_data::fsutil::temporary_sibling(path)
}

fn checkpoint_error(path: &Path, problem: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint(format!("{}: {problem}", path.display()))
}

/// Save weights as safetensors, atomically.
pub fn save_weights<M: ModuleSnapshot>(module: &M, path: &Path) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| checkpoint_error(parent, format!("cannot create folder: {e}")))?;
    }
    let tmp = tmp_path(path);
    let mut store = SafetensorsStore::from_file(&tmp);
    module.save_into(&mut store).map_err(|e| checkpoint_error(path, format!("cannot write weights: {e}")))?;
    std::fs::rename(&tmp, path).map_err(|e| checkpoint_error(path, format!("cannot write weights: {e}")))
}

/// Load safetensors weights into `module`, refusing a file whose tensors do not match the
/// model exactly (a checkpoint of another size, a truncated file, another model's file).
pub fn load_weights<M: ModuleSnapshot>(mut module: M, path: &Path) -> Result<M> {
    if !path.is_file() {
        return Err(checkpoint_error(path, "weight file not found"));
    }
    let mut store = SafetensorsStore::from_file(path).validate(false).allow_partial(true);
    let result = module.load_from(&mut store).map_err(|e| checkpoint_error(path, format!("not a readable safetensors file ({e})")))?;
    let mut problems: Vec<String> = result
        .errors
        .iter()
        .map(|e| match e {
            ApplyError::ShapeMismatch { path, expected, found } => {
                format!("'{path}' has shape {:?}, the model expects {:?}", found.as_slice(), expected.as_slice())
            }
            other => format!("{other:?}"),
        })
        .collect();
    problems.extend(result.missing.iter().map(|(p, _)| format!("'{p}' is missing")));
    problems.extend(result.unused.iter().map(|p| format!("'{p}' is not part of this model")));
    if !problems.is_empty() {
        let shown: Vec<&str> = problems.iter().take(5).map(String::as_str).collect();
        let more = if problems.len() > 5 { format!(" (and {} more)", problems.len() - 5) } else { String::new() };
        return Err(checkpoint_error(path, format!("does not match the model: {}{more}", shown.join("; "))));
    }
    Ok(assign_path_ids(module))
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
