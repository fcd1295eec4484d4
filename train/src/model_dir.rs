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
        let config = self.vq_config()?;
        let model = assign_path_ids(config.init(device));
        load_weights(model, &self.root.join(&self.component("vq")?.weights))
    }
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
    });
    manifest.components.insert(name.to_string(), component);
    if let Some(d) = dataset {
        manifest.dataset = Some(d.to_string());
        if d.contains("bandai") {
            manifest.license = Some("CC BY-NC 4.0 (trained on the Bandai-Namco-Research-Motiondataset, (c) 2022 Bandai Namco Research Inc.; see NOTICE.md)".into());
            write_text_atomic(&root.join("NOTICE.md"), maskcontrol_data::bandai::ATTRIBUTION)?;
        }
    }
    Ok(write_text_atomic(&root.join(MANIFEST), &serde_json::to_string_pretty(&manifest).expect("manifest serialises"))?)
}
