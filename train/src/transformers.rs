//! Training the masked transformer (`train mmm`) and the residual transformer
//! (`train residual`) on a frozen tokenizer and a frozen text encoder.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_mmm::generate::padding_mask;
use maskcontrol_mmm::masking::{corrupt, cross_entropy, LossTokens};
use maskcontrol_mmm::{MaskTransformer, MaskTransformerConfig, ResidualTransformer, ResidualTransformerConfig};
use maskcontrol_motion::Normalizer;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::config::{self, CaptionedData, OptimSection, RunSection};
use crate::harness::{self, RunOptions, Step, Task, TrainSummary};
use maskcontrol_pipeline::model_dir::{
    check_destination, copy_component, set_text_encoder, write_component, Component, ModelDir, TokenizerRef,
};
use maskcontrol_pipeline::text::TextEncoder;
use maskcontrol_pipeline::LengthRule;

use crate::rng::{generator, Stream};
use crate::t2m::{Batch, TextMotion};
use crate::{Result, TrainError};

#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct T2mLoss {
    /// Cross-entropy on all tokens (MaskControl) or on masked ones only (MoMask).
    #[serde(default)]
    pub tokens: LossTokens,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct T2mTrainConfig {
    #[serde(default)]
    pub model: toml::Table,
    pub data: CaptionedData,
    pub optim: OptimSection,
    #[serde(default)]
    pub loss: T2mLoss,
    /// `train mmm` only: continue from a trained masked transformer instead of a fresh one.
    #[serde(default)]
    pub finetune: Option<T2mFinetune>,
    pub run: RunSection,
}

/// Where a continued training starts.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct T2mFinetune {
    /// A model or run folder with an `mmm` component trained on `[data] vq`'s tokenizer; its
    /// config is the model's (so `[model]` must be empty), its weights the start. The optimiser
    /// starts afresh: this is not `--resume`, which needs the run's own checkpoint.
    pub from: PathBuf,
}

impl T2mTrainConfig {
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let c: Self = config::parse(text, origin)?;
        if c.data.batch_size == 0 || c.run.iterations == 0 {
            return Err(TrainError::Config(format!("{origin}: batch_size and iterations must be positive")));
        }
        c.data.check(true, origin)?;
        if c.finetune.is_some() && !c.model.is_empty() {
            return Err(TrainError::Config(format!(
                "{origin}: a [finetune] run takes its model from the folder it starts from; remove [model]"
            )));
        }
        Ok(c)
    }
}

/// What both transformer tasks load: the frozen parts and the samples.
pub(crate) struct Shared {
    pub(crate) config: T2mTrainConfig,
    pub(crate) normalizer: Normalizer,
    pub(crate) train: TextMotion,
    pub(crate) val: Option<TextMotion>,
    pub(crate) text_encoder: String,
    /// The frozen tokenizer, as the model folder records it.
    pub(crate) tokenizer: TokenizerRef,
}

impl Shared {
    /// `name`: the component being trained; `codes`: how many codes it reads or predicts.
    /// `keep_features`: the samples keep their raw features (for targets built from them).
    pub(crate) fn load(
        config: &T2mTrainConfig,
        name: &str,
        codes: usize,
        text_dim_expected: usize,
        keep_features: bool,
        device: &Device,
    ) -> Result<Self> {
        let vq_dir = ModelDir::open(config.data.tokenizer()?)?;
        let tokenizer = vq_dir.tokenizer_ref()?;
        if tokenizer.codes != codes {
            return Err(TrainError::Config(format!(
                "[model] num_codes is {codes}, but the tokenizer in {} has {} codes",
                config.data.tokenizer()?.display(),
                tokenizer.codes
            )));
        }
        check_destination(&config.run.out, name, &tokenizer)?;
        let normalizer = vq_dir.normalizer()?;
        let vq = vq_dir.load_vq(device)?;
        let encoder_dir = config.data.text_encoder.clone().unwrap_or_else(maskcontrol_pipeline::home::default_text_encoder);
        let encoder = TextEncoder::load(&encoder_dir, &device.clone().inner())?;
        if encoder.dim() != text_dim_expected {
            return Err(TrainError::Config(format!(
                "the text encoder {} gives {}-d embeddings, but [model] text_dim is {text_dim_expected}",
                encoder_dir.display(),
                encoder.dim()
            )));
        }
        let dataset = Dataset::open(&config.data.dataset)?;
        let cache = config.run.out.join("text-cache");
        std::fs::create_dir_all(&cache).map_err(|e| TrainError::Checkpoint(format!("{}: cannot create: {e}", cache.display())))?;
        let inner = device.clone().inner();
        let lengths = LengthRule { min_frames: config.data.min_frames, max_frames: config.data.max_frames, multiple: vq.downsampling() };
        let mut train = TextMotion::load(
            &dataset,
            Split::Train,
            &normalizer,
            &vq,
            &encoder,
            lengths,
            Some(&cache.join("train")),
            keep_features,
            &inner,
        )?;
        train.keep_share(config.data.train_share);
        let val =
            TextMotion::load(&dataset, Split::Val, &normalizer, &vq, &encoder, lengths, Some(&cache.join("val")), keep_features, &inner)
                .ok();
        Ok(Self { config: config.clone(), normalizer, train, val, text_encoder: encoder.name, tokenizer })
    }

    /// Text embeddings with classifier-free-guidance dropout: each sample's text is zeroed
    /// with probability `p`.
    pub(crate) fn text(&self, batch: &Batch, p: f64, rng: &mut rand_chacha::ChaCha8Rng, device: &Device) -> Tensor<2> {
        let keep: Vec<f32> = (0..batch.size()).map(|_| if rng.random::<f64>() < p { 0.0 } else { 1.0 }).collect();
        let keep = Tensor::<2>::from_data(TensorData::new(keep, [batch.size(), 1]), device);
        batch.text_tensor(self.train.dim, device) * keep
    }

    fn save<C: Component>(&self, out: &Path, config: &C::Config, model: &C) -> Result<()> {
        copy_component(self.config.data.tokenizer()?, out, "vq")?;
        write_component(out, config, model, &self.normalizer, Some(&self.config.data.dataset), Some(self.tokenizer.clone()))?;
        Ok(set_text_encoder(out, &self.text_encoder, self.train.dim)?)
    }
}

pub(crate) fn ids_tensor(ids: Vec<i64>, b: usize, n: usize, device: &Device) -> Tensor<2, Int> {
    Tensor::from_data(TensorData::new(ids, [b, n]), device)
}

/// The masked transformer as a [`Task`].
pub struct MmmTask {
    shared: Shared,
    model_config: MaskTransformerConfig,
    /// The trained base a `[finetune]` run continues.
    start: Option<ModelDir>,
}

pub const MMM_PRESETS: fn() -> Vec<(&'static str, MaskTransformerConfig)> =
    || vec![("paper", MaskTransformerConfig::paper()), ("cpu", MaskTransformerConfig::cpu()), ("tiny", MaskTransformerConfig::tiny())];

pub const RESIDUAL_PRESETS: fn() -> Vec<(&'static str, ResidualTransformerConfig)> = || {
    vec![
        ("paper", ResidualTransformerConfig::paper()),
        ("cpu", ResidualTransformerConfig::cpu()),
        ("tiny", ResidualTransformerConfig::tiny()),
    ]
};

impl MmmTask {
    pub fn new(config: &T2mTrainConfig, device: &Device) -> Result<Self> {
        let start = config.finetune.as_ref().map(|f| ModelDir::open(&f.from)).transpose()?;
        let model_config: MaskTransformerConfig = match &start {
            Some(dir) => dir.config::<MaskTransformer>()?,
            None => config::model_from_section(&config.model, &MMM_PRESETS())?,
        };
        let shared = Shared::load(config, MaskTransformer::NAME, model_config.num_codes, model_config.text_dim, false, device)?;
        if let Some(dir) = &start {
            // Code ids mean nothing across tokenizers: the start must have read these very codes.
            if dir.trained_on(MaskTransformer::NAME)? != Some(&shared.tokenizer) {
                return Err(TrainError::Config(format!(
                    "[finetune] from {}: its masked transformer was trained on another tokenizer than [data] vq = {} ({})",
                    dir.root.display(),
                    config.data.tokenizer()?.display(),
                    shared.tokenizer
                )));
            }
        }
        Ok(Self { shared, model_config, start })
    }

    fn corrupted(
        &self,
        batch: &Batch,
        uniform: &mut dyn FnMut() -> f64,
        device: &Device,
    ) -> (Tensor<2, Int>, Tensor<2, Int>, Tensor<2, Bool>) {
        corrupted(batch, self.shared.train.layers, &self.model_config, self.shared.config.loss.tokens, uniform, device)
    }
}

/// Corrupted input ids, labels and padding of a batch (reference §3.2), for a masked
/// transformer of `config` over the base layer of `layers`.
pub(crate) fn corrupted(
    batch: &Batch,
    layers: usize,
    config: &MaskTransformerConfig,
    tokens: LossTokens,
    uniform: &mut dyn FnMut() -> f64,
    device: &Device,
) -> (Tensor<2, Int>, Tensor<2, Int>, Tensor<2, Bool>) {
    let (b, n) = (batch.size(), batch.n);
    let ids = batch.layer(0, layers, config.pad_id() as i64);
    let c = corrupt(&ids, &batch.lens, n, config.num_codes, tokens, uniform);
    (ids_tensor(c.input, b, n, device), ids_tensor(c.labels, b, n, device), padding_mask(&batch.lens, n, device))
}

impl Task for MmmTask {
    type Model = MaskTransformer;

    fn init(&self, device: &Device) -> Result<MaskTransformer> {
        match &self.start {
            Some(dir) => Ok(dir.load_as::<MaskTransformer>(&self.model_config, device)?),
            None => Ok(self.model_config.init(device)),
        }
    }

    fn step(&self, model: &MaskTransformer, iteration: u64, seed: u64, device: &Device) -> Result<Step<MaskTransformer>> {
        let batch = self.shared.train.random_batch(&mut generator(seed, iteration, Stream::Data), self.shared.config.data.batch_size);
        let mut rng = generator(seed, iteration, Stream::Model);
        let text = self.shared.text(&batch, self.model_config.cond_drop_prob, &mut rng, device);
        let (input, labels, padding) = self.corrupted(&batch, &mut || rng.random::<f64>(), device);
        let logits = model.forward_ids(input, text, padding);
        let (loss, accuracy) = cross_entropy(logits, labels);
        Ok(Step { loss, logs: vec![("accuracy", accuracy)], after: None })
    }

    fn validate(&self, model: &MaskTransformer, device: &Device) -> Result<Option<(serde_json::Value, String)>> {
        let Some(val) = &self.shared.val else { return Ok(None) };
        let model = model.valid();
        let device = device.clone().inner();
        let mut rng = generator(0, 0, Stream::Model);
        let (mut loss, mut acc, mut count) = (0.0, 0.0, 0.0);
        for batch in val.fixed_batches(64) {
            let (input, labels, padding) = self.corrupted(&batch, &mut || rng.random::<f64>(), &device);
            let logits = model.forward_ids(input, batch.text_tensor(val.dim, &device), padding);
            let (l, a) = cross_entropy(logits, labels);
            let w = batch.size() as f64;
            loss += l.into_scalar::<f32>() as f64 * w;
            acc += a.into_scalar::<f32>() as f64 * w;
            count += w;
        }
        let (loss, acc) = (loss / count, acc / count);
        Ok(Some((
            serde_json::json!({ "cross_entropy": loss, "accuracy": acc, "samples": val.samples.len() }),
            format!("val cross-entropy {loss:.3}, accuracy {:.1}%", acc * 100.0),
        )))
    }

    fn save(&self, out: &Path, model: &MaskTransformer) -> Result<()> {
        self.shared.save(out, &self.model_config, model)
    }
}

/// The residual transformer as a [`Task`].
pub struct ResidualTask {
    shared: Shared,
    model_config: ResidualTransformerConfig,
}

impl ResidualTask {
    pub fn new(config: &T2mTrainConfig, device: &Device) -> Result<Self> {
        if config.finetune.is_some() {
            return Err(TrainError::Config("[finetune] is for train mmm; train residual starts from scratch".into()));
        }
        let model_config: ResidualTransformerConfig = config::model_from_section(&config.model, &RESIDUAL_PRESETS())?;
        let shared = Shared::load(config, ResidualTransformer::NAME, model_config.num_codes, model_config.text_dim, false, device)?;
        if shared.train.layers != model_config.num_quantizers {
            return Err(TrainError::Config(format!(
                "[model] num_quantizers is {} but the tokenizer has {} layers",
                model_config.num_quantizers, shared.train.layers
            )));
        }
        Ok(Self { shared, model_config })
    }

    /// Summed embeddings of the layers below each sample's target layer, the target ids and the
    /// padding.
    fn inputs(
        &self,
        model: &ResidualTransformer,
        batch: &Batch,
        targets: &[usize],
        device: &Device,
    ) -> (Tensor<3>, Tensor<2, Int>, Tensor<2, Bool>) {
        let (b, n, layers) = (batch.size(), batch.n, self.shared.train.layers);
        let pad = model.pad_id() as i64;
        let mut history: Option<Tensor<3>> = None;
        for j in 0..layers - 1 {
            let below: Vec<f32> = targets.iter().map(|q| if j < *q { 1.0 } else { 0.0 }).collect();
            let below = Tensor::<3>::from_data(TensorData::new(below, [b, 1, 1]), device);
            let e = model.embed(j, ids_tensor(batch.layer(j, layers, pad), b, n, device)) * below;
            history = Some(match history {
                Some(h) => h + e,
                None => e,
            });
        }
        let labels: Vec<i64> =
            (0..b).flat_map(|k| (0..n).map(move |t| (k, t))).map(|(k, t)| batch.ids[(k * n + t) * layers + targets[k]]).collect();
        (history.expect("at least one layer"), ids_tensor(labels, b, n, device), padding_mask(&batch.lens, n, device))
    }
}

impl Task for ResidualTask {
    type Model = ResidualTransformer;

    fn init(&self, device: &Device) -> Result<ResidualTransformer> {
        Ok(self.model_config.init(device))
    }

    fn step(&self, model: &ResidualTransformer, iteration: u64, seed: u64, device: &Device) -> Result<Step<ResidualTransformer>> {
        let batch = self.shared.train.random_batch(&mut generator(seed, iteration, Stream::Data), self.shared.config.data.batch_size);
        let mut rng = generator(seed, iteration, Stream::Model);
        let text = self.shared.text(&batch, self.model_config.cond_drop_prob, &mut rng, device);
        // Target layer q in 1..layers, biased towards low layers (MoMask's q_schedule).
        let top = self.model_config.num_quantizers - 2;
        let targets: Vec<usize> = (0..batch.size())
            .map(|_| {
                let u: f64 = rng.random();
                ((1.0 - (std::f64::consts::FRAC_PI_2 * u).cos()) * top as f64).round() as usize + 1
            })
            .collect();
        let (history, labels, padding) = self.inputs(model, &batch, &targets, device);
        let logits = model.forward(history, &targets, text, padding);
        let (loss, accuracy) = cross_entropy(logits, labels);
        Ok(Step { loss, logs: vec![("accuracy", accuracy)], after: None })
    }

    fn validate(&self, model: &ResidualTransformer, device: &Device) -> Result<Option<(serde_json::Value, String)>> {
        let Some(val) = &self.shared.val else { return Ok(None) };
        let model = model.valid();
        let device = device.clone().inner();
        let layers = self.model_config.num_quantizers;
        let mut per_layer = vec![(0.0, 0.0, 0.0); layers - 1];
        for batch in val.fixed_batches(64) {
            for q in 1..layers {
                let targets = vec![q; batch.size()];
                let (history, labels, padding) = self.inputs(&model, &batch, &targets, &device);
                let logits = model.forward(history, &targets, batch.text_tensor(val.dim, &device), padding);
                let (l, a) = cross_entropy(logits, labels);
                let w = batch.size() as f64;
                let e = &mut per_layer[q - 1];
                e.0 += l.into_scalar::<f32>() as f64 * w;
                e.1 += a.into_scalar::<f32>() as f64 * w;
                e.2 += w;
            }
        }
        let acc: Vec<f64> = per_layer.iter().map(|e| e.1 / e.2).collect();
        let ce: Vec<f64> = per_layer.iter().map(|e| e.0 / e.2).collect();
        let summary = format!("val accuracy per layer {:?}", acc.iter().map(|a| format!("{:.1}%", a * 100.0)).collect::<Vec<_>>());
        Ok(Some((serde_json::json!({ "cross_entropy": ce, "accuracy": acc }), summary)))
    }

    fn save(&self, out: &Path, model: &ResidualTransformer) -> Result<()> {
        self.shared.save(out, &self.model_config, model)
    }
}

pub fn train_mmm(text: &str, config: &T2mTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let task = MmmTask::new(config, &options.device)?;
    harness::train(&task, text, &config.optim, &config.run, options)
}

pub fn train_residual(text: &str, config: &T2mTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let task = ResidualTask::new(config, &options.device)?;
    harness::train(&task, text, &config.optim, &config.run, options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_continued_run_takes_its_model_from_the_start_folder() {
        let text = include_str!("../../configs/cpu/mmm-continue.toml");
        let config = T2mTrainConfig::parse(text, "mmm-continue.toml").unwrap();
        assert_eq!(config.finetune.map(|f| f.from), Some(PathBuf::from("models/cpu")));
        let both = format!("[model]\npreset = \"cpu\"\n{text}");
        let err = T2mTrainConfig::parse(&both, "both.toml").unwrap_err().to_string();
        assert!(err.contains("both.toml") && err.contains("remove [model]"), "{err}");
    }
}
