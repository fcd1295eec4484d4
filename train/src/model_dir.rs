//! The model folder: one directory that holds every trained component with its config, the
//! normalisation statistics and a manifest.
//!
//! ```text
//! manifest.json      format version, components, normalisation, dataset, licence
//! vq.json            RvqVaeConfig            vq.safetensors   tokenizer weights
//! Mean.npy Std.npy   feature statistics the models were trained with
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use maskcontrol_data::fsutil::{read_text, write_text_atomic};
use maskcontrol_data::humanml3d::{read_normalizer, write_normalizer};
use maskcontrol_mmm::{MaskTransformer, MaskTransformerConfig, ResidualTransformer, ResidualTransformerConfig};
use maskcontrol_motion::Normalizer;
use maskcontrol_rvq::{RvqVae, RvqVaeConfig};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{assign_path_ids, load_weights, save_weights};
use crate::{Result, TrainError};

pub const FORMAT_VERSION: u32 = 1;
pub const MANIFEST: &str = "manifest.json";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Component {
    pub config: String,
    pub weights: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format_version: u32,
    pub components: BTreeMap<String, Component>,
    pub mean: String,
    pub std: String,
    #[serde(default)]
    pub dataset: Option<String>,
    #[serde(default)]
    pub license: Option<String>,
    /// The sentence encoder whose embeddings the transformers were trained on.
    #[serde(default)]
    pub text_encoder: Option<TextEncoderInfo>,
    /// The component this folder's training run trained (the others were copied in), so that
    /// `pack` files the run's config and log under the right name. None in packed folders.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trained: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TextEncoderInfo {
    pub name: String,
    pub dim: usize,
}

pub struct ModelDir {
    pub root: PathBuf,
    pub manifest: Manifest,
}

fn model_error(path: &Path, problem: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint(format!("{}: {problem}", path.display()))
}

impl ModelDir {
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let path = root.join(MANIFEST);
        if !path.is_file() {
            return Err(model_error(&root, "not a model folder (no manifest.json)"));
        }
        let manifest: Manifest =
            serde_json::from_str(&read_text(&path)?).map_err(|e| model_error(&path, format!("not a model manifest: {e}")))?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(model_error(
                &path,
                format!("format version {} is not supported (this build reads {FORMAT_VERSION})", manifest.format_version),
            ));
        }
        Ok(Self { root, manifest })
    }

    pub fn normalizer(&self) -> Result<Normalizer> {
        Ok(read_normalizer(&self.root.join(&self.manifest.mean), &self.root.join(&self.manifest.std))?)
    }

    fn component(&self, name: &str) -> Result<&Component> {
        self.manifest
            .components
            .get(name)
            .ok_or_else(|| model_error(&self.root.join(MANIFEST), format!("the model has no '{name}' component")))
    }

    pub fn config<C: DeserializeOwned>(&self, name: &str) -> Result<C> {
        let path = self.root.join(&self.component(name)?.config);
        serde_json::from_str(&read_text(&path)?).map_err(|e| model_error(&path, format!("not a {name} config: {e}")))
    }

    pub fn vq_config(&self) -> Result<RvqVaeConfig> {
        self.config("vq")
    }

    /// The tokenizer, weights checked against its config.
    pub fn load_vq(&self, device: &Device) -> Result<RvqVae> {
        self.load_vq_as(&self.vq_config()?, device)
    }

    /// The tokenizer's weights in a model built from `config`, which may differ from the
    /// folder's in training-only settings such as dropout (the shapes are checked).
    pub fn load_vq_as(&self, config: &RvqVaeConfig, device: &Device) -> Result<RvqVae> {
        let model = assign_path_ids(config.init(device));
        load_weights(model, &self.root.join(&self.component("vq")?.weights))
    }

    pub fn has(&self, name: &str) -> bool {
        self.manifest.components.contains_key(name)
    }

    /// Whether this folder's own training run made `name` (folders written before `trained` was
    /// recorded count when `name` is their only component).
    fn trained_here(&self, name: &str) -> bool {
        match &self.manifest.trained {
            Some(t) => t == name,
            None => self.manifest.components.len() == 1 && self.has(name),
        }
    }

    pub fn load_mmm(&self, device: &Device) -> Result<MaskTransformer> {
        let config: MaskTransformerConfig = self.config("mmm")?;
        load_weights(assign_path_ids(config.init(device)), &self.root.join(&self.component("mmm")?.weights))
    }

    pub fn load_residual(&self, device: &Device) -> Result<ResidualTransformer> {
        let config: ResidualTransformerConfig = self.config("residual")?;
        load_weights(assign_path_ids(config.init(device)), &self.root.join(&self.component("residual")?.weights))
    }
}

fn read_manifest(root: &Path) -> Result<Manifest> {
    Ok(ModelDir::open(root)?.manifest)
}

fn write_manifest(root: &Path, manifest: &Manifest) -> Result<()> {
    Ok(write_text_atomic(&root.join(MANIFEST), &serde_json::to_string_pretty(manifest).expect("manifest serialises"))?)
}

/// Copy one component (config, weights, statistics) from one model folder into another.
/// Copy one component (config, weights, statistics) from one model folder into another.
pub fn copy_component(from: &Path, to: &Path, name: &str) -> Result<()> {
    let source = ModelDir::open(from)?;
    let component = source.component(name)?.clone();
    std::fs::create_dir_all(to).map_err(|e| model_error(to, format!("cannot create: {e}")))?;
    for file in [&component.config, &component.weights, &source.manifest.mean, &source.manifest.std] {
        let (a, b) = (from.join(file), to.join(file));
        let tmp = maskcontrol_data::fsutil::temporary_sibling(&b);
        std::fs::copy(&a, &tmp)
            .and_then(|_| std::fs::rename(&tmp, &b))
            .map_err(|e| model_error(&a, format!("cannot copy to {}: {e}", b.display())))?;
    }
    let mut manifest = read_manifest(to).unwrap_or(Manifest { components: BTreeMap::new(), trained: None, ..source.manifest.clone() });
    manifest.components.insert(name.to_string(), component);
    write_manifest(to, &manifest)
}

/// Record which sentence encoder the folder's transformers expect.
pub fn set_text_encoder(root: &Path, name: &str, dim: usize) -> Result<()> {
    let mut manifest = read_manifest(root)?;
    manifest.text_encoder = Some(TextEncoderInfo { name: name.to_string(), dim });
    write_manifest(root, &manifest)
}

/// Write (or update) one component of a model folder, with the folder's statistics and manifest.
pub fn write_component<C: Serialize, M: burn::store::ModuleSnapshot>(
    root: &Path,
    name: &str,
    config: &C,
    model: &M,
    normalizer: &Normalizer,
    dataset: Option<&str>,
) -> Result<()> {
    let component = Component { config: format!("{name}.json"), weights: format!("{name}.safetensors") };
    write_text_atomic(&root.join(&component.config), &serde_json::to_string_pretty(config).expect("config serialises"))?;
    save_weights(model, &root.join(&component.weights))?;
    write_normalizer(root, normalizer)?;
    let mut manifest = ModelDir::open(root).map(|m| m.manifest).unwrap_or(Manifest {
        format_version: FORMAT_VERSION,
        components: BTreeMap::new(),
        mean: "Mean.npy".into(),
        std: "Std.npy".into(),
        dataset: None,
        license: None,
        text_encoder: None,
        trained: None,
    });
    manifest.components.insert(name.to_string(), component);
    manifest.trained = Some(name.to_string());
    if let Some(d) = dataset {
        manifest.dataset = Some(d.to_string());
        if d.contains("bandai") {
            manifest.license = Some(
                "CC BY-NC 4.0 (trained on the Bandai-Namco-Research-Motiondataset, (c) 2022 Bandai Namco Research Inc.; see NOTICE.md)"
                    .into(),
            );
            write_text_atomic(&root.join("NOTICE.md"), maskcontrol_data::bandai::ATTRIBUTION)?;
        }
    }
    write_manifest(root, &manifest)
}

/// Gather components from training runs into one model folder: for each of `vq`, `mmm`,
/// `residual`, the last run in `runs` that trained it (or, failing that, the last that holds it:
/// runs copy the tokenizer in). The training run's config and the last lines of its metrics
/// log go along (`training/<component>.toml`, `training/<component>.jsonl`),
/// so the folder documents how it was made. Returns the components packed.
pub fn pack(runs: &[PathBuf], out: &Path) -> Result<Vec<String>> {
    let mut packed = Vec::new();
    let staging = out.with_file_name(format!(".{}.partial-{}", out.file_name().unwrap_or_default().to_string_lossy(), std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(staging.join("training")).map_err(|e| model_error(&staging, format!("cannot create: {e}")))?;
    for name in ["vq", "mmm", "residual"] {
        let holders: Vec<(&PathBuf, ModelDir)> =
            runs.iter().filter_map(|r| ModelDir::open(r).ok().map(|d| (r, d))).filter(|(_, d)| d.has(name)).collect();
        let trainer = holders.iter().rev().find(|(_, d)| d.trained_here(name));
        let Some((run, source)) = trainer.or(holders.last()) else { continue };
        copy_component(run, &staging, name)?;
        let mut manifest = read_manifest(&staging)?;
        manifest.dataset = manifest.dataset.or(source.manifest.dataset.clone());
        manifest.license = manifest.license.or(source.manifest.license.clone());
        manifest.text_encoder = manifest.text_encoder.or(source.manifest.text_encoder.clone());
        write_manifest(&staging, &manifest)?;
        if trainer.is_some() {
            write_training_record(run, &staging, name)?;
        }
        if run.join("NOTICE.md").is_file() {
            write_text_atomic(&staging.join("NOTICE.md"), &read_text(&run.join("NOTICE.md"))?)?;
        }
        packed.push(name.to_string());
    }
    if packed.is_empty() {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(TrainError::Config("none of the given folders holds a model component".into()));
    }
    let old = out.with_file_name(format!(".{}.old-{}", out.file_name().unwrap_or_default().to_string_lossy(), std::process::id()));
    if out.exists() {
        std::fs::rename(out, &old).map_err(|e| model_error(out, format!("cannot replace: {e}")))?;
    }
    std::fs::rename(&staging, out).map_err(|e| model_error(out, format!("cannot write: {e}")))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(packed)
}

/// A run's config and the summary of its metrics log, filed under the component it trained.
/// A run that fine-tuned another (`[finetune] from`) brings that run's record too, as
/// `training/<component>.base.toml` and `.jsonl`.
fn write_training_record(run: &Path, staging: &Path, name: &str) -> Result<()> {
    write_record(run, staging, name)?;
    let base = std::fs::read_to_string(run.join("train.toml"))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("finetune")?.get("from")?.as_str().map(PathBuf::from));
    match base {
        Some(base) if base.join("train.toml").is_file() => write_record(&base, staging, &format!("{name}.base")),
        _ => Ok(()),
    }
}

fn write_record(run: &Path, staging: &Path, name: &str) -> Result<()> {
    if let Ok(config) = std::fs::read_to_string(run.join("train.toml")) {
        write_text_atomic(&staging.join("training").join(format!("{name}.toml")), &config)?;
    }
    if let Ok(log) = std::fs::read_to_string(run.join("metrics.jsonl")) {
        // The last training line and every validation line.
        let lines: Vec<&str> = log.lines().collect();
        let mut kept: Vec<&str> = lines.iter().copied().filter(|l| l.contains("\"validation\"")).collect();
        if let Some(last) = lines.iter().rev().find(|l| !l.contains("\"validation\"")) {
            kept.push(last);
        }
        write_text_atomic(&staging.join("training").join(format!("{name}.jsonl")), &(kept.join("\n") + "\n"))?;
    }
    Ok(())
}
