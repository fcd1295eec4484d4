//! Weights on disk: safetensors files, checked on load, written atomically.
//!
//! Loading refuses a file whose tensors do not match the model exactly (a checkpoint of another
//! size, a truncated file, another model's file), naming the file and the first problems. Burn
//! keys optimiser state by parameter id, and safetensors keeps no ids, so [`assign_path_ids`]
//! gives every parameter an id derived from its path: a model built again from its config then
//! matches the optimiser state it was saved with. A file may store its floats in half precision
//! ([`halve_weights`], to keep a model folder small): loading widens them to f32.

use std::io::Read;
use std::path::Path;

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::store::{ApplyError, FloatCastAdapter, ModuleSnapshot, SafetensorsStore};
use burn::tensor::{DType, Tensor};
use sha2::{Digest, Sha256};

use crate::{PipelineError, Result};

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

fn weights_error(path: &Path, problem: impl std::fmt::Display) -> PipelineError {
    PipelineError::Model(format!("{}: {problem}", path.display()))
}

/// Save weights as safetensors, atomically.
pub fn save_weights<M: ModuleSnapshot>(module: &M, path: &Path) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| weights_error(parent, format!("cannot create folder: {e}")))?;
    }
    let tmp = maskcontrol_data::fsutil::temporary_sibling(path);
    let mut store = SafetensorsStore::from_file(&tmp);
    let written = module.save_into(&mut store).map_err(|e| weights_error(path, format!("cannot write weights: {e}")));
    let renamed = written.and_then(|_| std::fs::rename(&tmp, path).map_err(|e| weights_error(path, format!("cannot write weights: {e}"))));
    if renamed.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    renamed
}

/// Load safetensors weights into `module`, refusing a file whose tensors do not match it.
pub fn load_weights<M: ModuleSnapshot + Module>(module: M, path: &Path) -> Result<M> {
    load_weights_renamed(module, path, &[])
}

/// [`load_weights`] with the file's tensor names rewritten first: `(regex, replacement)` pairs,
/// applied in order (for weight files of an older layout).
pub fn load_weights_renamed<M: ModuleSnapshot + Module>(mut module: M, path: &Path, renames: &[(&str, &str)]) -> Result<M> {
    if !path.is_file() {
        return Err(weights_error(path, "weight file not found"));
    }
    // Every model here computes in f32; a half-precision file is widened as it loads.
    let mut store =
        SafetensorsStore::from_file(path).validate(false).allow_partial(true).with_from_adapter(FloatCastAdapter::to(DType::F32));
    for (from, to) in renames {
        store = store.with_key_remapping(*from, *to);
    }
    let result = module.load_from(&mut store).map_err(|e| weights_error(path, format!("not a readable safetensors file ({e})")))?;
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
        return Err(weights_error(path, format!("does not match the model: {}{more}", shown.join("; "))));
    }
    Ok(assign_path_ids(module))
}

/// Rewrite a safetensors file with its f32 tensors stored as f16 (other dtypes and the metadata
/// as they are), atomically. Halves the file; [`load_weights`] widens the values back, each
/// within f16's relative rounding of 2^-11.
pub fn halve_weights(path: &Path) -> Result<()> {
    use safetensors::tensor::{Dtype, SafeTensors, TensorView};
    let bytes = std::fs::read(path).map_err(|e| weights_error(path, format!("cannot read: {e}")))?;
    let bad = |e: safetensors::SafeTensorError| weights_error(path, format!("not a readable safetensors file ({e})"));
    let (_, metadata) = SafeTensors::read_metadata(&bytes).map_err(bad)?;
    let file = SafeTensors::deserialize(&bytes).map_err(bad)?;
    let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, view) in file.tensors() {
        let (dtype, data) = match view.dtype() {
            Dtype::F32 => (
                Dtype::F16,
                view.data()
                    .chunks_exact(4)
                    .flat_map(|b| half::f16::from_f32(f32::from_le_bytes([b[0], b[1], b[2], b[3]])).to_le_bytes())
                    .collect(),
            ),
            other => (other, view.data().to_vec()),
        };
        tensors.push((name, dtype, view.shape().to_vec(), data));
    }
    let views = tensors
        .iter()
        .map(|(name, dtype, shape, data)| TensorView::new(*dtype, shape.clone(), data).map(|v| (name.clone(), v)))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(bad)?;
    let out = safetensors::serialize(views, metadata.metadata().clone()).map_err(bad)?;
    maskcontrol_data::fsutil::write_atomic(path, |w| w.write_all(&out)).map_err(|e| PipelineError::Model(e.to_string()))
}

/// The SHA-256 of a file's bytes, in lower-case hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    let mut file = std::fs::File::open(path).map_err(|e| weights_error(path, format!("cannot read: {e}")))?;
    let mut hasher = Sha256::new();
    let mut buffer = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buffer).map_err(|e| weights_error(path, format!("cannot read: {e}")))?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
    }
    Ok(hasher.finalize().iter().map(|b| format!("{b:02x}")).collect())
}
