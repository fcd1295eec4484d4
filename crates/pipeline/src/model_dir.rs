//! The model folder: one directory that holds every trained component with its config, the
//! normalisation statistics and a manifest.
//!
//! ```text
//! manifest.json      format version, components (with weight hashes), normalisation, dataset, licence
//! vq.json            RvqVaeConfig                 vq.safetensors        tokenizer weights
//! mmm.json           MaskTransformerConfig        mmm.safetensors       masked transformer
//! residual.json      ResidualTransformerConfig    residual.safetensors  residual transformer
//! Mean.npy Std.npy   feature statistics the models were trained with
//! LICENSE NOTICE.md  the training data's licence and attribution, when it has them
//! ```
//!
//! Every component is loaded the same way ([`ModelDir::load`] over the [`Component`] trait), so
//! a new model kind plugs in with an `impl Component` and no loading code of its own.
//!
//! Consistency: the manifest records each weight file's SHA-256, and for each component that
//! reads or predicts tokenizer codes the hash and code count of the tokenizer it was trained on.
//! A folder whose transformers were trained on another tokenizer than its `vq` is refused
//! ([`ModelDir::check_consistency`]) by generation, by `model pack` and by the trainers.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleSnapshot;
use burn::tensor::Device;
use maskcontrol_data::fsutil::{read_text, temporary_sibling, write_text_atomic};
use maskcontrol_data::humanml3d::{read_normalizer, write_normalizer};
use maskcontrol_evaluator::{EvaluatorConfig, TextMotionEvaluator};
use maskcontrol_mmm::{MaskTransformer, MaskTransformerConfig, ResidualTransformer, ResidualTransformerConfig};
use maskcontrol_motion::Normalizer;
use maskcontrol_regularizer::{ControlBranch, LogitsRegularizerConfig};
use maskcontrol_rvq::{RvqVae, RvqVaeConfig};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::weights::{load_weights_renamed, save_weights, sha256_file};
use crate::{PipelineError, Result};

/// Version 2 renamed the transformers' shared parts (`input_process`, `cond_emb`, `encoder`,
/// `head` moved under `trunk.`) and added weight hashes; version-1 folders still load.
pub const FORMAT_VERSION: u32 = 2;
pub const MANIFEST: &str = "manifest.json";
const READABLE_VERSIONS: [u32; 2] = [1, 2];

/// A trained model kind that lives in a model folder under [`Component::NAME`].
pub trait Component: Module + ModuleSnapshot + Sized {
    /// Its name in the manifest and its files' stem (`vq`, `mmm`, `residual`, ...).
    const NAME: &'static str;
    type Config: Serialize + DeserializeOwned;
    fn build(config: &Self::Config, device: &Device) -> Self;
    /// How many tokenizer codes it reads or predicts; `None` for components that do not depend
    /// on a tokenizer's codes (the tokenizer itself).
    fn codes(config: &Self::Config) -> Option<usize>;
    /// Weight-name rewrites `(regex, replacement)` from a folder of format `version` to the
    /// current names.
    fn renames(_version: u32) -> Vec<(&'static str, &'static str)> {
        Vec::new()
    }
}

impl Component for RvqVae {
    const NAME: &'static str = "vq";
    type Config = RvqVaeConfig;
    fn build(config: &RvqVaeConfig, device: &Device) -> Self {
        config.init(device)
    }
    fn codes(_: &RvqVaeConfig) -> Option<usize> {
        None
    }
}

/// Format 1 kept the trunk's parts at the top level of the transformers.
fn trunk_renames(version: u32) -> Vec<(&'static str, &'static str)> {
    match version {
        // input_process.weight -> trunk.input_process.weight, encoder.layers.0... -> trunk.encoder.layers.0...
        1 => vec![(r"^(input_process|cond_emb|encoder|head)\.", "trunk.$1.")],
        _ => Vec::new(),
    }
}

impl Component for MaskTransformer {
    const NAME: &'static str = "mmm";
    type Config = MaskTransformerConfig;
    fn build(config: &MaskTransformerConfig, device: &Device) -> Self {
        config.init(device)
    }
    fn codes(config: &MaskTransformerConfig) -> Option<usize> {
        Some(config.num_codes)
    }
    fn renames(version: u32) -> Vec<(&'static str, &'static str)> {
        trunk_renames(version)
    }
}

impl Component for ResidualTransformer {
    const NAME: &'static str = "residual";
    type Config = ResidualTransformerConfig;
    fn build(config: &ResidualTransformerConfig, device: &Device) -> Self {
        config.init(device)
    }
    fn codes(config: &ResidualTransformerConfig) -> Option<usize> {
        Some(config.num_codes)
    }
    fn renames(version: u32) -> Vec<(&'static str, &'static str)> {
        trunk_renames(version)
    }
}

impl Component for ControlBranch {
    const NAME: &'static str = "regularizer";
    type Config = LogitsRegularizerConfig;
    fn build(config: &LogitsRegularizerConfig, device: &Device) -> Self {
        config.init(device)
    }
    fn codes(config: &LogitsRegularizerConfig) -> Option<usize> {
        Some(config.base.num_codes)
    }
}

impl Component for TextMotionEvaluator {
    const NAME: &'static str = "evaluator";
    type Config = EvaluatorConfig;
    fn build(config: &EvaluatorConfig, device: &Device) -> Self {
        config.init(device)
    }
    fn codes(_: &EvaluatorConfig) -> Option<usize> {
        None
    }
}

/// Record in `root`'s manifest that component `name` was trained on the masked transformer
/// whose weights hash to `sha256`.
pub fn set_base(root: &Path, name: &str, sha256: &str) -> Result<()> {
    let mut manifest = read_manifest(root)?;
    let entry = manifest.components.get_mut(name).ok_or_else(|| model_error(&root.join(MANIFEST), format!("no component '{name}'")))?;
    entry.base = Some(sha256.to_string());
    write_manifest(root, &manifest)
}

/// One component's files and provenance.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ComponentEntry {
    pub config: String,
    pub weights: String,
    /// SHA-256 of the weights file (absent in format-1 folders).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
    /// The tokenizer this component was trained on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tokenizer: Option<TokenizerRef>,
    /// SHA-256 of the masked transformer's weights this component was trained on (the Logits
    /// Regularizer steers that base and no other).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
}

/// Which tokenizer a component was trained on.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct TokenizerRef {
    /// SHA-256 of the tokenizer's weights file.
    pub sha256: String,
    /// Codes per codebook.
    pub codes: usize,
}

impl std::fmt::Display for TokenizerRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "tokenizer {} ({} codes)", &self.sha256[..self.sha256.len().min(12)], self.codes)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format_version: u32,
    pub components: BTreeMap<String, ComponentEntry>,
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

impl Manifest {
    fn empty() -> Self {
        Self {
            format_version: FORMAT_VERSION,
            components: BTreeMap::new(),
            mean: "Mean.npy".into(),
            std: "Std.npy".into(),
            dataset: None,
            license: None,
            text_encoder: None,
            trained: None,
        }
    }

    /// The problems that make the components disagree with `vq`, the folder's tokenizer: a
    /// component trained on another tokenizer, or one expecting another number of codes.
    fn inconsistencies(&self, vq: Option<&TokenizerRef>) -> Vec<String> {
        let Some(vq) = vq else { return Vec::new() };
        let mut problems = Vec::new();
        for (name, entry) in &self.components {
            let Some(trained_on) = &entry.tokenizer else { continue };
            if trained_on.sha256 != vq.sha256 {
                problems.push(format!(
                    "'{name}' was trained on {trained_on}, but the folder's tokenizer is {vq}; retrain '{name}' on this tokenizer or use the one it was trained on"
                ));
            } else if trained_on.codes != vq.codes {
                problems.push(format!("'{name}' expects {} codes, the folder's tokenizer has {}", trained_on.codes, vq.codes));
            }
        }
        let base = self.components.get(MaskTransformer::NAME).and_then(|e| e.sha256.as_deref());
        for (name, entry) in &self.components {
            if let (Some(trained_on), Some(base)) = (&entry.base, base) {
                if trained_on != base {
                    problems.push(format!(
                        "'{name}' was trained on the masked transformer {}, but the folder's 'mmm' is {}; retrain '{name}' on this one",
                        &trained_on[..trained_on.len().min(12)],
                        &base[..base.len().min(12)]
                    ));
                }
            }
        }
        problems
    }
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

fn model_error(path: &Path, problem: impl std::fmt::Display) -> PipelineError {
    PipelineError::Model(format!("{}: {problem}", path.display()))
}

fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("plain data serialises")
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
        if !READABLE_VERSIONS.contains(&manifest.format_version) {
            return Err(model_error(
                &path,
                format!("format version {} is not supported (this build reads {READABLE_VERSIONS:?})", manifest.format_version),
            ));
        }
        // Every file a manifest names lives in the folder itself.
        let names = manifest.components.values().flat_map(|e| [&e.config, &e.weights]).chain([&manifest.mean, &manifest.std]);
        if let Some(bad) = names.into_iter().find(|n| Path::new(n.as_str()).file_name().is_none_or(|f| f != n.as_str())) {
            return Err(model_error(&path, format!("'{bad}' is not a file name in the model folder")));
        }
        Ok(Self { root, manifest })
    }

    pub fn normalizer(&self) -> Result<Normalizer> {
        Ok(read_normalizer(&self.root.join(&self.manifest.mean), &self.root.join(&self.manifest.std))?)
    }

    pub fn entry(&self, name: &str) -> Result<&ComponentEntry> {
        self.manifest
            .components
            .get(name)
            .ok_or_else(|| model_error(&self.root.join(MANIFEST), format!("the model has no '{name}' component")))
    }

    /// The tokenizer component `name` was trained on, as the manifest records it.
    pub fn trained_on(&self, name: &str) -> Result<Option<&TokenizerRef>> {
        Ok(self.entry(name)?.tokenizer.as_ref())
    }

    pub fn has(&self, name: &str) -> bool {
        self.manifest.components.contains_key(name)
    }

    /// The config of component `C`.
    pub fn config<C: Component>(&self) -> Result<C::Config> {
        let path = self.root.join(&self.entry(C::NAME)?.config);
        serde_json::from_str(&read_text(&path)?).map_err(|e| model_error(&path, format!("not a {} config: {e}", C::NAME)))
    }

    /// Component `C`, its weights checked against its config.
    pub fn load<C: Component>(&self, device: &Device) -> Result<C> {
        self.load_as::<C>(&self.config::<C>()?, device)
    }

    /// Component `C`'s weights in a model built from `config`, which may differ from the
    /// folder's in training-only settings such as dropout (the shapes are checked).
    pub fn load_as<C: Component>(&self, config: &C::Config, device: &Device) -> Result<C> {
        let path = self.root.join(&self.entry(C::NAME)?.weights);
        // Built lazily: the random initialisation is never drawn, the weights replace it.
        load_weights_renamed(C::build(config, device), &path, &C::renames(self.manifest.format_version))
    }

    /// The tokenizer config.
    pub fn vq_config(&self) -> Result<RvqVaeConfig> {
        self.config::<RvqVae>()
    }

    /// The tokenizer, weights checked against its config.
    pub fn load_vq(&self, device: &Device) -> Result<RvqVae> {
        self.load::<RvqVae>(device)
    }

    /// What components trained on this folder's tokenizer record about it.
    pub fn tokenizer_ref(&self) -> Result<TokenizerRef> {
        folder_tokenizer(&self.root, &self.manifest)?
            .ok_or_else(|| model_error(&self.root.join(MANIFEST), "the model has no 'vq' component"))
    }

    /// Refuse a folder whose components were trained on another tokenizer than its `vq`.
    pub fn check_consistency(&self) -> Result<()> {
        check_manifest(&self.root, &self.manifest, folder_tokenizer(&self.root, &self.manifest)?.as_ref())
    }

    /// Hash every weights file again and compare with the manifest.
    pub fn verify_files(&self) -> Result<()> {
        for entry in self.manifest.components.values() {
            let path = self.root.join(&entry.weights);
            if let Some(recorded) = &entry.sha256 {
                let actual = sha256_file(&path)?;
                if &actual != recorded {
                    return Err(model_error(
                        &path,
                        format!("SHA-256 {actual} differs from the manifest's {recorded}: the file was changed or damaged"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Whether this folder's own training run made `name` (folders written before `trained` was
    /// recorded count when `name` is their only component).
    fn trained_here(&self, name: &str) -> bool {
        match &self.manifest.trained {
            Some(t) => t == name,
            None => self.manifest.components.len() == 1 && self.has(name),
        }
    }
}

fn read_manifest(root: &Path) -> Result<Manifest> {
    Ok(ModelDir::open(root)?.manifest)
}

/// The manifest of a folder about to be written to, if it is a model folder already; one of an
/// older format must be upgraded first (its other weights would not load under the new one).
fn writable_manifest(root: &Path) -> Result<Option<Manifest>> {
    if !root.join(MANIFEST).is_file() {
        return Ok(None);
    }
    let manifest = read_manifest(root)?;
    if manifest.format_version != FORMAT_VERSION {
        return Err(model_error(
            root,
            format!(
                "a model folder of format {}; run `maskcontrol model upgrade --model {}` first",
                manifest.format_version,
                root.display()
            ),
        ));
    }
    Ok(Some(manifest))
}

fn write_manifest(root: &Path, manifest: &Manifest) -> Result<()> {
    Ok(write_text_atomic(&root.join(MANIFEST), &to_json(manifest))?)
}

/// Refuse a manifest whose components disagree with the tokenizer `vq`.
fn check_manifest(root: &Path, manifest: &Manifest, vq: Option<&TokenizerRef>) -> Result<()> {
    let problems = manifest.inconsistencies(vq);
    if problems.is_empty() {
        Ok(())
    } else {
        Err(model_error(root, format!("inconsistent model folder: {}", problems.join("; "))))
    }
}

fn copy_file(from: &Path, to: &Path) -> Result<()> {
    let tmp = temporary_sibling(to);
    std::fs::copy(from, &tmp).and_then(|_| std::fs::rename(&tmp, to)).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        model_error(from, format!("cannot copy to {}: {e}", to.display()))
    })
}

/// The tokenizer of the folder `root` whose manifest is `manifest`: its recorded hash (or the
/// hash of its weights, for a folder that records none) and its code count. None without one.
fn folder_tokenizer(root: &Path, manifest: &Manifest) -> Result<Option<TokenizerRef>> {
    let Some(entry) = manifest.components.get(RvqVae::NAME) else { return Ok(None) };
    let path = root.join(&entry.config);
    let config: RvqVaeConfig = serde_json::from_str(&read_text(&path)?).map_err(|e| model_error(&path, format!("not a vq config: {e}")))?;
    let sha256 = match &entry.sha256 {
        Some(s) => s.clone(),
        None => sha256_file(&root.join(&entry.weights))?,
    };
    Ok(Some(TokenizerRef { sha256, codes: config.num_codes }))
}

/// Check that `to` can take component `name` trained on (or being) the tokenizer `tokenizer`
/// without becoming inconsistent, before any training time is spent on it.
pub fn check_destination(to: &Path, name: &str, tokenizer: &TokenizerRef) -> Result<()> {
    let Some(manifest) = writable_manifest(to)? else { return Ok(()) };
    for (other, entry) in &manifest.components {
        if other == name || other == RvqVae::NAME {
            continue;
        }
        if entry.tokenizer.as_ref() != Some(tokenizer) {
            let was = entry.tokenizer.as_ref().map_or("an unrecorded tokenizer".to_string(), |t| t.to_string());
            return Err(model_error(to, format!("holds '{other}' trained on {was}, not on {tokenizer}; choose another output folder")));
        }
    }
    Ok(())
}

/// Check that a new tokenizer can be trained into `to`: no component there was trained on
/// another one (it would be orphaned when the new tokenizer is written).
pub fn check_tokenizer_destination(to: &Path) -> Result<()> {
    let Some(manifest) = writable_manifest(to)? else { return Ok(()) };
    match manifest.components.iter().find(|(_, e)| e.tokenizer.is_some()) {
        Some((name, entry)) => Err(model_error(
            to,
            format!(
                "holds '{name}' trained on {}, which a new tokenizer would orphan; choose another output folder",
                entry.tokenizer.as_ref().expect("found by it")
            ),
        )),
        None => Ok(()),
    }
}

/// Copy one component (config, weights, statistics) from one model folder into another.
pub fn copy_component(from: &Path, to: &Path, name: &str) -> Result<()> {
    let source = ModelDir::open(from)?;
    let mut entry = source.entry(name)?.clone();
    if entry.sha256.is_none() {
        entry.sha256 = Some(sha256_file(&from.join(&entry.weights))?);
    }
    std::fs::create_dir_all(to).map_err(|e| model_error(to, format!("cannot create: {e}")))?;
    let mut manifest = writable_manifest(to)?.unwrap_or(Manifest { components: BTreeMap::new(), trained: None, ..source.manifest.clone() });
    manifest.format_version = FORMAT_VERSION;
    manifest.components.insert(name.to_string(), entry.clone());
    let vq = if name == RvqVae::NAME { Some(source.tokenizer_ref()?) } else { folder_tokenizer(to, &manifest)? };
    check_manifest(to, &manifest, vq.as_ref())?;
    for file in [&entry.config, &entry.weights, &source.manifest.mean, &source.manifest.std] {
        copy_file(&from.join(file), &to.join(file))?;
    }
    for file in ["LICENSE", "NOTICE.md"] {
        if from.join(file).is_file() {
            copy_file(&from.join(file), &to.join(file))?;
        }
    }
    write_manifest(to, &manifest)
}

/// Record which sentence encoder the folder's transformers expect.
pub fn set_text_encoder(root: &Path, name: &str, dim: usize) -> Result<()> {
    let mut manifest = read_manifest(root)?;
    manifest.text_encoder = Some(TextEncoderInfo { name: name.to_string(), dim });
    write_manifest(root, &manifest)
}

/// The first line of the CC BY-NC 4.0 legal code, to recognise a dataset under it.
const CC_BY_NC: &str = "Attribution-NonCommercial 4.0 International";

/// Write (or update) component `C` of a model folder, with the folder's statistics and
/// manifest. `tokenizer`: the tokenizer it was trained on (for components that use codes).
/// `dataset`: the training data, whose `LICENSE` and `NOTICE.md` are copied along.
///
/// Training writes a component again at every checkpoint, so its entry records no hash of its
/// weights: the manifest then stays the same from one save to the next, and replacing the
/// weights (an atomic rename) never leaves a reader a manifest that disagrees with them. The
/// hash is recorded when the component is copied into another folder (`pack`), and computed
/// on demand before that ([`ModelDir::tokenizer_ref`]).
pub fn write_component<C: Component>(
    root: &Path,
    config: &C::Config,
    model: &C,
    normalizer: &Normalizer,
    dataset: Option<&Path>,
    tokenizer: Option<TokenizerRef>,
) -> Result<()> {
    let name = C::NAME;
    let mut manifest = writable_manifest(root)?.unwrap_or_else(Manifest::empty);
    let entry =
        ComponentEntry { config: format!("{name}.json"), weights: format!("{name}.safetensors"), sha256: None, tokenizer, base: None };
    manifest.components.insert(name.to_string(), entry.clone());
    manifest.trained = Some(name.to_string());
    // Refused before anything is written: a new tokenizer would orphan every component trained
    // on the old one; another component must have been trained on the folder's tokenizer.
    if name == RvqVae::NAME {
        check_tokenizer_destination(root)?;
    } else {
        check_manifest(root, &manifest, folder_tokenizer(root, &manifest)?.as_ref())?;
    }
    save_weights(model, &root.join(&entry.weights))?;
    write_text_atomic(&root.join(&entry.config), &to_json(config))?;
    write_normalizer(root, normalizer)?;
    if let Some(d) = dataset {
        manifest.dataset = Some(d.to_string_lossy().into_owned());
        for file in ["LICENSE", "NOTICE.md"] {
            if d.join(file).is_file() {
                copy_file(&d.join(file), &root.join(file))?;
            }
        }
        if std::fs::read_to_string(d.join("LICENSE")).is_ok_and(|t| t.trim_start().starts_with(CC_BY_NC)) {
            manifest.license = Some("CC BY-NC 4.0: trained on data under that licence (see LICENSE and NOTICE.md)".into());
        }
    }
    write_manifest(root, &manifest)
}

/// Gather components from training runs into one model folder: for each of `vq`, `mmm`,
/// `residual`, `regularizer`, `evaluator`, the last run in `runs` that trained it (or, failing that, the last that holds it:
/// runs copy the tokenizer in). The training run's config and the last lines of its metrics
/// log go along (`training/<component>.toml`, `training/<component>.jsonl`), so the folder
/// documents how it was made. A set whose transformers were trained on another tokenizer than
/// the packed one is refused, and nothing is written. The components named in `half` are stored
/// in half precision (loading widens them to f32); the tokenizer and the base cannot be, as
/// the components trained on them record their files' hashes. Returns the components packed.
pub fn pack(runs: &[PathBuf], out: &Path, half: &[String]) -> Result<Vec<String>> {
    if let Some(name) =
        half.iter().find(|n| ![ResidualTransformer::NAME, ControlBranch::NAME, TextMotionEvaluator::NAME].contains(&n.as_str()))
    {
        return Err(PipelineError::Input(format!(
            "--half {name}: only residual, regularizer and evaluator can be stored in half precision (the tokenizer's and the base's hashes are recorded by the components trained on them)"
        )));
    }
    build_in_place_of(out, "partial", |staging| {
        let mut packed = Vec::new();
        std::fs::create_dir_all(staging.join("training")).map_err(|e| model_error(staging, format!("cannot create: {e}")))?;
        for component in [RvqVae::NAME, MaskTransformer::NAME, ResidualTransformer::NAME, ControlBranch::NAME, TextMotionEvaluator::NAME] {
            let holders: Vec<(&PathBuf, ModelDir)> =
                runs.iter().filter_map(|r| ModelDir::open(r).ok().map(|d| (r, d))).filter(|(_, d)| d.has(component)).collect();
            let trainer = holders.iter().rev().find(|(_, d)| d.trained_here(component));
            let Some((run, source)) = trainer.or(holders.last()) else { continue };
            copy_component(run, staging, component)
                .map_err(|e| PipelineError::Model(format!("cannot pack '{component}' from {}: {e}", run.display())))?;
            let mut manifest = read_manifest(staging)?;
            manifest.dataset = manifest.dataset.or(source.manifest.dataset.clone());
            manifest.license = manifest.license.or(source.manifest.license.clone());
            manifest.text_encoder = manifest.text_encoder.or(source.manifest.text_encoder.clone());
            write_manifest(staging, &manifest)?;
            if trainer.is_some() {
                write_training_record(run, staging, component)?;
            } else {
                // A run folder holds copies of the components it was trained on, without their
                // records: take them from a folder that holds the same weights with records.
                let weights = |r: &Path, d: &ModelDir| d.entry(component).ok().and_then(|e| sha256_file(&r.join(&e.weights)).ok());
                let chosen = weights(run, source);
                let keeper = holders.iter().rev().find(|(r, d)| !training_records(r, component).is_empty() && weights(r, d) == chosen);
                carry_training_records(keeper.map_or(run.as_path(), |(r, _)| r.as_path()), staging, component)?;
            }
            packed.push(component.to_string());
        }
        if packed.is_empty() {
            return Err(PipelineError::Input("none of the given folders holds a model component".into()));
        }
        for name in half {
            halve_component(staging, name)?;
        }
        ModelDir::open(staging)?.check_consistency()?;
        Ok(packed)
    })
}

/// Store `name`'s weights in half precision and record the new file's hash.
fn halve_component(root: &Path, name: &str) -> Result<()> {
    let mut manifest = read_manifest(root)?;
    let entry = manifest
        .components
        .get_mut(name)
        .ok_or_else(|| PipelineError::Input(format!("--half {name}: none of the given folders holds a '{name}'")))?;
    let weights = root.join(&entry.weights);
    crate::weights::halve_weights(&weights)?;
    entry.sha256 = Some(sha256_file(&weights)?);
    write_manifest(root, &manifest)
}

/// Build a folder beside `out` with `build`, then put it in place of `out` (two renames:
/// readers see the old folder or the new one). On an error the partial folder is removed and
/// `out` is left as it was.
fn build_in_place_of<T>(out: &Path, tag: &str, build: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let name = out.file_name().unwrap_or_default().to_string_lossy().into_owned();
    let staging = out.with_file_name(format!(".{name}.{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    match build(&staging) {
        Ok(value) => {
            replace_dir(&staging, out)?;
            Ok(value)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// Put the finished folder `staging` in place of `out` (two renames: readers see the old folder
/// or the new one).
fn replace_dir(staging: &Path, out: &Path) -> Result<()> {
    let name = out.file_name().unwrap_or_default().to_string_lossy().into_owned();
    let old = out.with_file_name(format!(".{name}.old-{}", std::process::id()));
    if out.exists() {
        std::fs::rename(out, &old).map_err(|e| model_error(out, format!("cannot replace: {e}")))?;
    }
    std::fs::rename(staging, out).map_err(|e| model_error(out, format!("cannot write: {e}")))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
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

/// A packed model folder's records of how `component` was trained (`training/<component>.*`),
/// as (file name, path); none when the folder has no `training/`.
fn training_records(folder: &Path, component: &str) -> Vec<(String, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(folder.join("training")) else { return Vec::new() };
    let prefix = format!("{component}.");
    entries
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .filter(|(name, _)| name.starts_with(&prefix))
        .collect()
}

/// Carry `folder`'s records of `component` along when the component is packed from it again.
fn carry_training_records(folder: &Path, staging: &Path, component: &str) -> Result<()> {
    for (name, path) in training_records(folder, component) {
        copy_file(&path, &staging.join("training").join(&name))?;
    }
    Ok(())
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

/// Rewrite a model folder in the current format: transformer weights under their current names,
/// every weight file hashed, and the folder's own tokenizer recorded as the one its transformers
/// were trained on (a format-1 folder could not say; this assumes it was made consistently, as
/// the trainers and `pack` made them). Written beside the folder, then swapped in. Returns
/// whether anything changed.
pub fn upgrade(root: &Path, device: &Device) -> Result<bool> {
    let dir = ModelDir::open(root)?;
    if dir.manifest.format_version == FORMAT_VERSION {
        return Ok(false);
    }
    build_in_place_of(root, "upgrade", |staging| {
        copy_tree(root, staging)?;
        let mut manifest = dir.manifest.clone();
        manifest.format_version = FORMAT_VERSION;
        if dir.has(MaskTransformer::NAME) {
            save_weights(&dir.load::<MaskTransformer>(device)?, &staging.join(&dir.entry(MaskTransformer::NAME)?.weights))?;
        }
        if dir.has(ResidualTransformer::NAME) {
            save_weights(&dir.load::<ResidualTransformer>(device)?, &staging.join(&dir.entry(ResidualTransformer::NAME)?.weights))?;
        }
        let tokenizer = if dir.has(RvqVae::NAME) { Some(dir.tokenizer_ref()?) } else { None };
        for (component, entry) in manifest.components.iter_mut() {
            entry.sha256 = Some(sha256_file(&staging.join(&entry.weights))?);
            if component != RvqVae::NAME {
                entry.tokenizer = tokenizer.clone();
            }
        }
        write_manifest(staging, &manifest)?;
        ModelDir::open(staging)?.check_consistency()?;
        Ok(true)
    })
}

fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| model_error(to, format!("cannot create: {e}")))?;
    let entries = std::fs::read_dir(from).map_err(|e| model_error(from, format!("cannot read: {e}")))?;
    for entry in entries {
        let entry = entry.map_err(|e| model_error(from, format!("cannot read: {e}")))?;
        let (a, b) = (entry.path(), to.join(entry.file_name()));
        if a.is_dir() {
            copy_tree(&a, &b)?;
        } else {
            std::fs::copy(&a, &b).map_err(|e| model_error(&a, format!("cannot copy to {}: {e}", b.display())))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::store::SafetensorsStore;

    fn normalizer() -> Normalizer {
        Normalizer::new(vec![0.0; 263], vec![1.0; 263]).unwrap()
    }

    /// Every tensor of a module by name, as bytes.
    fn values<M: ModuleSnapshot>(m: &M) -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<(String, Vec<u8>)> = m
            .collect(None, None, false)
            .into_iter()
            .map(|t| {
                let (name, _, _, _, bytes) = t.into_parts().unwrap();
                (name, bytes.to_vec())
            })
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// A folder with a tiny tokenizer and a masked transformer trained "on" it.
    fn folder(root: &Path, device: &Device) -> (RvqVae, MaskTransformer) {
        let vq_config = RvqVaeConfig::tiny();
        let vq = vq_config.init(device);
        write_component(root, &vq_config, &vq, &normalizer(), None, None).unwrap();
        let tokenizer = ModelDir::open(root).unwrap().tokenizer_ref().unwrap();
        let config = MaskTransformerConfig::tiny();
        let mmm = config.init(device);
        write_component(root, &config, &mmm, &normalizer(), None, Some(tokenizer)).unwrap();
        (vq, mmm)
    }

    #[test]
    fn components_load_back_and_folders_stay_consistent() {
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        let (_, mmm) = folder(dir.path(), &device);
        let model = ModelDir::open(dir.path()).unwrap();
        model.check_consistency().unwrap();
        model.verify_files().unwrap();
        assert_eq!(values(&model.load::<MaskTransformer>(&device).unwrap()), values(&mmm));
        // Another tokenizer written over the first would orphan the transformer: refused,
        // and the folder keeps its tokenizer.
        let before = sha256_file(&dir.path().join("vq.safetensors")).unwrap();
        let other = RvqVaeConfig::tiny().init(&device);
        let error = write_component(dir.path(), &RvqVaeConfig::tiny(), &other, &normalizer(), None, None).unwrap_err().to_string();
        assert!(error.contains("holds 'mmm' trained on tokenizer") && error.contains("orphan"), "{error}");
        assert_eq!(sha256_file(&dir.path().join("vq.safetensors")).unwrap(), before);
        // A training run's folder records no hashes of its own weights (they change at every
        // save); copying a component records them, and a damaged weight file is then named.
        assert!(model.manifest.components.values().all(|e| e.sha256.is_none()));
        let packed = tempfile::tempdir().unwrap();
        for name in ["vq", "mmm"] {
            copy_component(dir.path(), packed.path(), name).unwrap();
        }
        let copied = ModelDir::open(packed.path()).unwrap();
        copied.check_consistency().unwrap();
        copied.verify_files().unwrap();
        assert_eq!(copied.manifest.components["vq"].sha256.as_deref(), Some(before.as_str()));
        let mut bytes = std::fs::read(packed.path().join("mmm.safetensors")).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(packed.path().join("mmm.safetensors"), bytes).unwrap();
        let error = ModelDir::open(packed.path()).unwrap().verify_files().unwrap_err().to_string();
        assert!(error.contains("mmm.safetensors") && error.contains("changed or damaged"), "{error}");
    }

    #[test]
    fn a_component_packed_in_half_precision_loads_within_its_rounding() {
        let device = Device::flex();
        let run = tempfile::tempdir().unwrap();
        folder(run.path(), &device);
        let tokenizer = ModelDir::open(run.path()).unwrap().tokenizer_ref().unwrap();
        let config = ResidualTransformerConfig::tiny();
        let residual = config.init(&device);
        write_component(run.path(), &config, &residual, &normalizer(), None, Some(tokenizer)).unwrap();
        let out = tempfile::tempdir().unwrap();
        let out = out.path().join("model");
        let error = pack(&[run.path().to_path_buf()], &out, &["vq".into()]).unwrap_err().to_string();
        assert!(error.contains("--half vq") && !out.exists(), "{error}");
        pack(&[run.path().to_path_buf()], &out, &["residual".into()]).unwrap();
        // Packed again after a folder that holds the same tokenizer without its records (as a
        // regularizer run copies it in): the records come along from the folder that has them.
        std::fs::write(out.join("training/vq.toml"), "# how the tokenizer was trained").unwrap();
        let copy = tempfile::tempdir().unwrap();
        for name in ["vq", "mmm"] {
            copy_component(&out, copy.path(), name).unwrap();
        }
        let again = out.with_file_name("again");
        pack(&[out.clone(), copy.path().to_path_buf()], &again, &[]).unwrap();
        assert!(again.join("training/vq.toml").is_file(), "the tokenizer's records were dropped");
        let size = |dir: &Path| std::fs::metadata(dir.join("residual.safetensors")).unwrap().len() as f64;
        let ratio = size(&out) / size(run.path());
        assert!((0.45..0.56).contains(&ratio), "half the bytes (and the header): {ratio}");
        let model = ModelDir::open(&out).unwrap();
        model.verify_files().unwrap();
        model.check_consistency().unwrap();
        assert_eq!(sha256_file(&out.join("mmm.safetensors")).unwrap(), sha256_file(&run.path().join("mmm.safetensors")).unwrap());
        let loaded = model.load::<ResidualTransformer>(&device).unwrap();
        let floats = |m: &ResidualTransformer| -> Vec<(String, Vec<f32>)> {
            let mut v: Vec<_> = m
                .collect(None, None, false)
                .into_iter()
                .map(|t| {
                    let (name, dtype, _, _, bytes) = t.into_parts().unwrap();
                    assert_eq!(dtype, burn::tensor::DType::F32, "{name}: widened on load");
                    (name, bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
                })
                .collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        let (a, b) = (floats(&residual), floats(&loaded));
        assert_eq!(a.len(), b.len());
        let mut changed = 0;
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            for (p, q) in x.iter().zip(y) {
                assert!((p - q).abs() <= p.abs() * 2f32.powi(-11) + 1e-7, "{name}: {p} came back as {q}");
                changed += usize::from(p != q);
            }
        }
        assert!(changed > 0, "the values were rounded to f16");
    }

    #[test]
    fn a_hand_made_mismatch_is_refused_with_the_reason() {
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        folder(dir.path(), &device);
        let path = dir.path().join(MANIFEST);
        let mut manifest = read_manifest(dir.path()).unwrap();
        manifest.components.get_mut("mmm").unwrap().tokenizer = Some(TokenizerRef { sha256: "ab".repeat(32), codes: 256 });
        std::fs::write(&path, to_json(&manifest)).unwrap();
        let error = ModelDir::open(dir.path()).unwrap().check_consistency().unwrap_err().to_string();
        assert!(
            error.contains("'mmm' was trained on tokenizer abababababab (256 codes), but the folder's tokenizer is tokenizer"),
            "{error}"
        );
        // The right tokenizer, but another code count.
        let sha256 = ModelDir::open(dir.path()).unwrap().tokenizer_ref().unwrap().sha256;
        manifest.components.get_mut("mmm").unwrap().tokenizer = Some(TokenizerRef { sha256, codes: 256 });
        std::fs::write(&path, to_json(&manifest)).unwrap();
        let error = ModelDir::open(dir.path()).unwrap().check_consistency().unwrap_err().to_string();
        assert!(error.contains("'mmm' expects 256 codes, the folder's tokenizer has 32"), "{error}");
    }

    #[test]
    fn a_manifest_may_only_name_files_inside_its_folder() {
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        folder(dir.path(), &device);
        let path = dir.path().join(MANIFEST);
        let good = read_manifest(dir.path()).unwrap();
        for bad in ["../vq.safetensors", "/etc/passwd", "sub/vq.safetensors", ""] {
            let mut manifest = good.clone();
            manifest.components.get_mut("vq").unwrap().weights = bad.into();
            std::fs::write(&path, to_json(&manifest)).unwrap();
            let error = ModelDir::open(dir.path()).err().expect("refused").to_string();
            assert!(error.contains(&format!("'{bad}' is not a file name in the model folder")), "{error}");
            assert!(error.contains(MANIFEST), "{error}");
        }
        let mut manifest = good.clone();
        manifest.std = "../Std.npy".into();
        std::fs::write(&path, to_json(&manifest)).unwrap();
        assert!(ModelDir::open(dir.path()).is_err());
    }

    #[test]
    fn format_1_folders_load_and_upgrade() {
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        let (_, mmm) = folder(dir.path(), &device);
        // Rewrite it as format 1 wrote it: the trunk's parts at the top level, no hashes.
        let weights = dir.path().join("mmm.safetensors");
        mmm.save_into(&mut SafetensorsStore::from_file(&weights).overwrite(true).with_key_remapping(r"^trunk\.", "")).unwrap();
        let mut manifest = read_manifest(dir.path()).unwrap();
        manifest.format_version = 1;
        for entry in manifest.components.values_mut() {
            entry.sha256 = None;
            entry.tokenizer = None;
        }
        std::fs::write(dir.path().join(MANIFEST), to_json(&manifest)).unwrap();
        let header = std::fs::read(&weights).unwrap();
        assert!(String::from_utf8_lossy(&header[..4000.min(header.len())]).contains("\"encoder.layers.0"), "old names written");
        let old = ModelDir::open(dir.path()).unwrap();
        assert_eq!(values(&old.load::<MaskTransformer>(&device).unwrap()), values(&mmm));
        // Writing into it is refused until it is upgraded.
        let error = write_component(dir.path(), &MaskTransformerConfig::tiny(), &mmm, &normalizer(), None, None).unwrap_err().to_string();
        assert!(error.contains("model upgrade"), "{error}");
        assert!(upgrade(dir.path(), &device).unwrap());
        let new = ModelDir::open(dir.path()).unwrap();
        assert_eq!(new.manifest.format_version, FORMAT_VERSION);
        new.check_consistency().unwrap();
        new.verify_files().unwrap();
        assert_eq!(new.manifest.components["mmm"].tokenizer, Some(new.tokenizer_ref().unwrap()));
        assert_eq!(values(&new.load::<MaskTransformer>(&device).unwrap()), values(&mmm));
        assert!(!upgrade(dir.path(), &device).unwrap(), "nothing left to do");
    }
}
