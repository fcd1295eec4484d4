//! Training configs in TOML. A model section names a preset (`paper`, `cpu`, `tiny`) and may
//! override any of its fields; the other sections describe data, optimiser, loss and run.

use std::path::{Path, PathBuf};

use maskcontrol_pipeline::LengthRule;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::schedule::LrSchedule;
use crate::{Result, TrainError};

/// A model config from `preset` plus the other keys of a TOML `[model]` table.
pub fn model_from_section<C: Serialize + DeserializeOwned>(section: &toml::Table, presets: &[(&str, C)]) -> Result<C> {
    let preset = section.get("preset").and_then(|v| v.as_str()).unwrap_or(presets[0].0);
    let (_, base) = presets.iter().find(|(n, _)| *n == preset).ok_or_else(|| {
        let names: Vec<&str> = presets.iter().map(|(n, _)| *n).collect();
        TrainError::Config(format!("[model] preset = \"{preset}\" is unknown (presets: {})", names.join(", ")))
    })?;
    let mut value = serde_json::to_value(base).expect("config serialises");
    let object = value.as_object_mut().expect("model configs are structs");
    for (key, v) in section {
        if key == "preset" {
            continue;
        }
        if !object.contains_key(key) {
            let known: Vec<&String> = object.keys().collect();
            return Err(TrainError::Config(format!("[model] has no setting '{key}' (settings: {known:?})")));
        }
        object.insert(key.clone(), serde_json::to_value(v).map_err(|e| TrainError::Config(e.to_string()))?);
    }
    serde_json::from_value(value).map_err(|e| TrainError::Config(format!("[model]: {e}")))
}

/// `[data]` of the trainings on captioned motions: the masked and residual transformers, the
/// regularizer and the evaluator.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CaptionedData {
    /// HumanML3D-layout dataset folder; its Mean/Std normalise the motions.
    pub dataset: PathBuf,
    /// Model folder of the trained tokenizer (frozen), whose codes the transformers and the
    /// regularizer learn; the evaluator reads motions and takes none.
    #[serde(default)]
    pub vq: Option<PathBuf>,
    /// Sentence encoder folder (frozen) [default: `$MASKCONTROL_HOME`'s
    /// data/text-encoder/all-MiniLM-L6-v2].
    #[serde(default)]
    pub text_encoder: Option<PathBuf>,
    pub batch_size: usize,
    /// Motions (or tagged sub-motions) shorter than this are skipped (HumanML3D: 40).
    #[serde(default = "min_frames")]
    pub min_frames: usize,
    /// And longer than this (HumanML3D: 196, the generation canvas).
    #[serde(default = "max_frames")]
    pub max_frames: usize,
    /// The share of the train split's clips to train on, in (0, 1] (a learning curve's sizes):
    /// a fixed shuffle of the clips, a mirrored clip with its original, so a smaller share
    /// is a subset of a larger one. Default 1: all of them.
    #[serde(default = "whole_split")]
    pub train_share: f64,
}

fn whole_split() -> f64 {
    1.0
}

// The length rule's bounds do not depend on the tokenizer's down-sampling.
pub(crate) fn min_frames() -> usize {
    LengthRule::humanml3d(1).min_frames
}

pub(crate) fn max_frames() -> usize {
    LengthRule::humanml3d(1).max_frames
}

impl CaptionedData {
    /// The tokenizer folder (`vq`), which the token trainings need.
    pub fn tokenizer(&self) -> Result<&Path> {
        self.vq.as_deref().ok_or_else(|| TrainError::Config("[data] needs `vq`, the model folder of the trained tokenizer".into()))
    }

    /// `Ok` when `[data]` names a tokenizer exactly when `needs_tokenizer` and `train_share`
    /// is a share in (0, 1].
    pub fn check(&self, needs_tokenizer: bool, origin: &str) -> Result<()> {
        match (needs_tokenizer, &self.vq) {
            (true, None) => Err(TrainError::Config(format!("{origin}: [data] needs `vq`, the model folder of the trained tokenizer"))),
            (false, Some(_)) => Err(TrainError::Config(format!("{origin}: [data] vq: this training reads motions, not tokens; remove it"))),
            _ => Ok(()),
        }?;
        if !(self.train_share > 0.0 && self.train_share <= 1.0) {
            return Err(TrainError::Config(format!("{origin}: [data] train_share is {}; give a share in (0, 1]", self.train_share)));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DataSection {
    /// HumanML3D-layout dataset folder (relative paths are from the working directory).
    pub dataset: PathBuf,
    /// Training window in frames (a multiple of 4); shorter motions are not used for training,
    /// unless `short_window` takes them.
    pub window: usize,
    /// Motions shorter than `window` but at least this long (a multiple of 4) train in batches
    /// of their own, in windows of this length. Unset: only `window`.
    #[serde(default)]
    pub short_window: Option<usize>,
    /// Motions at least this long (a multiple of 4 above `window`) train in windows of this
    /// length, in batches of `batch_size * window / long_window` (about as many frames as a
    /// batch of `window`). Unset: none.
    #[serde(default)]
    pub long_window: Option<usize>,
    /// How windows are drawn: "windows" (default, uniform over window positions, as MoMask)
    /// or "frames" (a motion in proportion to its length, so every frame weighs the same).
    #[serde(default)]
    pub sampling: crate::data::Sampling,
    pub batch_size: usize,
    /// Validation motions used for the periodic metrics (0 = the whole val split).
    #[serde(default)]
    pub val_motions: usize,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OptimSection {
    #[serde(flatten)]
    pub schedule: LrSchedule,
    #[serde(default = "beta1")]
    pub beta1: f32,
    #[serde(default = "beta2")]
    pub beta2: f32,
    #[serde(default)]
    pub weight_decay: f32,
    /// Clip gradients to this global norm.
    #[serde(default)]
    pub grad_clip: Option<f32>,
}

fn beta1() -> f32 {
    0.9
}

fn beta2() -> f32 {
    0.99
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    pub iterations: u64,
    #[serde(default)]
    pub seed: u64,
    /// Run folder: the model folder, the checkpoint and the metrics log go there.
    pub out: PathBuf,
    #[serde(default = "thousand")]
    pub checkpoint_every: u64,
    #[serde(default = "thousand")]
    pub validate_every: u64,
    #[serde(default = "fifty")]
    pub log_every: u64,
    /// `cpu`, `ndarray` or `wgpu`; the command line's `--backend` wins.
    #[serde(default)]
    pub backend: Option<String>,
}

fn thousand() -> u64 {
    1000
}

fn fifty() -> u64 {
    50
}

pub fn parse<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| TrainError::Config(format!("{origin}: {e}")))
}

/// The config without its iteration count, to check that a resume continues the same run.
pub fn without_iterations(text: &str) -> String {
    match text.parse::<toml::Table>() {
        Ok(mut t) => {
            if let Some(run) = t.get_mut("run").and_then(|r| r.as_table_mut()) {
                run.remove("iterations");
            }
            t.to_string()
        }
        Err(_) => text.to_string(),
    }
}
