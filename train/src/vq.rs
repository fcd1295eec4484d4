//! Training and evaluating the RVQ-VAE tokenizer.

use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_motion::{recover_from_ric, Features, Normalizer, FEATURE_DIM};
use maskcontrol_motion::tensor::{recover_from_ric as recover_tensor, NormalizerTensors};
use maskcontrol_rvq::model::smooth_l1;
use maskcontrol_rvq::{reconstruction_loss, RvqVae, RvqVaeConfig};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::config::{self, DataSection, OptimSection, RunSection};
use crate::harness::{self, RunOptions, Step, Task, TrainSummary};
use crate::data::{MotionSet, WindowSampler};
use crate::metrics::{mpjpe_mm, root_aligned_mpjpe_mm, CodebookUsage};
use crate::model_dir::write_component;
use crate::rng::{generator, Stream};
use crate::{Result, TrainError};

pub const PRESETS: fn() -> Vec<(&'static str, RvqVaeConfig)> =
    || vec![("paper", RvqVaeConfig::paper()), ("cpu", RvqVaeConfig::cpu()), ("tiny", RvqVaeConfig::tiny())];

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VqLoss {
    #[serde(default = "half")]
    pub ric_weight: f64,
    #[serde(default = "commit")]
    pub commit_weight: f64,
    /// Extra weight on the root channels 0..4 (angular and linear velocity, height): errors
    /// there integrate into drift of the whole body. 0 = MoMask's loss.
    #[serde(default)]
    pub root_weight: f64,
    /// Weight of an L1 loss (metres) on the global joint positions recovered from the
    /// reconstructed window, which penalises root drift directly. 0 = MoMask's loss.
    #[serde(default)]
    pub position_weight: f64,
}

fn half() -> f64 {
    0.5
}

fn commit() -> f64 {
    0.02
}

impl Default for VqLoss {
    fn default() -> Self {
        Self { ric_weight: half(), commit_weight: commit(), root_weight: 0.0, position_weight: 0.0 }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VqTrainConfig {
    #[serde(default)]
    pub model: toml::Table,
    pub data: DataSection,
    pub optim: OptimSection,
    #[serde(default)]
    pub loss: VqLoss,
    pub run: RunSection,
}

impl VqTrainConfig {
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let c: Self = config::parse(text, origin)?;
        if c.data.window == 0 || !c.data.window.is_multiple_of(4) {
            return Err(TrainError::Config(format!("{origin}: [data] window must be a positive multiple of 4, got {}", c.data.window)));
        }
        if c.data.batch_size == 0 || c.run.iterations == 0 {
            return Err(TrainError::Config(format!("{origin}: batch_size and iterations must be positive")));
        }
        c.model_config().map_err(|e| TrainError::Config(format!("{origin}: {e}")))?;
        Ok(c)
    }

    pub fn model_config(&self) -> Result<RvqVaeConfig> {
        config::model_from_section(&self.model, &PRESETS())
    }
}

/// Metrics of the tokenizer on a set of motions.
#[derive(Clone, Debug, Serialize)]
pub struct VqEvaluation {
    pub motions: usize,
    /// Mean per-joint position error of the reconstructed global joints, in millimetres.
    pub mpjpe_mm: f64,
    /// The same with the pelvis of both motions at the origin on every frame (MoMask's
    /// definition): the pose error without the trajectory drift.
    pub root_aligned_mpjpe_mm: f64,
    pub usage: Vec<CodebookUsage>,
    /// Fraction of codes per layer whose EMA count is below the reset threshold (the ones the
    /// next training step would reset).
    pub dead: Vec<f64>,
}

/// A tensor's values as f32 (whatever its float type).
pub fn floats(data: TensorData) -> Result<Vec<f32>> {
    data.convert::<f32>().try_into_vec::<f32>().map_err(|e| TrainError::Checkpoint(format!("cannot read tensor values: {e:?}")))
}

/// A tensor's values as i64 (whatever its int type).
pub fn ints(data: TensorData) -> Result<Vec<i64>> {
    data.convert::<i64>().try_into_vec::<i64>().map_err(|e| TrainError::Checkpoint(format!("cannot read tensor values: {e:?}")))
}

fn batch_tensor(data: Vec<f32>, batch: usize, frames: usize, device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, [batch, frames, FEATURE_DIM]), device)
}

/// Reconstruct raw (un-normalised) features through the tokenizer: encode, quantize with every
/// layer, decode. The motion is cropped to a multiple of 4 frames.
pub fn reconstruct(model: &RvqVae, normalizer: &Normalizer, features: &Features, device: &Device) -> Result<Features> {
    let frames = features.len() / model.downsampling() * model.downsampling();
    if frames == 0 {
        return Err(TrainError::Config(format!("a motion of {} frames is too short to tokenize", features.len())));
    }
    let cropped = Features { frames: features.frames[..frames].to_vec() };
    let x = batch_tensor(normalizer.normalize(&cropped).to_flat(), 1, frames, device);
    let y = model.decode_ids(model.encode(x));
    let values = floats(y.into_data())?;
    let out = Features::from_flat(&values).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    Ok(normalizer.denormalize(&out))
}

/// MPJPE and codebook usage over `set` (normalised motions), in inference mode.
pub fn evaluate(model: &RvqVae, set: &MotionSet, normalizer: &Normalizer, reset_threshold: f64, device: &Device) -> Result<VqEvaluation> {
    let model = model.valid();
    let layers = model.num_quantizers();
    let codes = model.codebook(0).dims()[0];
    let mut counts = vec![vec![0u64; codes]; layers];
    let (mut error_sum, mut aligned_sum, mut frames_sum) = (0.0, 0.0, 0usize);
    for motion in &set.motions {
        let frames = motion.len() / FEATURE_DIM / 4 * 4;
        if frames == 0 {
            continue;
        }
        let x = batch_tensor(motion[..frames * FEATURE_DIM].to_vec(), 1, frames, device);
        let ids = model.encode(x);
        let id_values = ints(ids.clone().into_data())?;
        for token in id_values.chunks(layers) {
            for (l, id) in token.iter().enumerate() {
                counts[l][*id as usize] += 1;
            }
        }
        let y = floats(model.decode_ids(ids).into_data())?;
        let to_joints = |v: &[f32]| -> Result<_> {
            let f = Features::from_flat(v).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
            Ok(recover_from_ric(&normalizer.denormalize(&f)))
        };
        let pred = to_joints(&y)?;
        let target = to_joints(&motion[..frames * FEATURE_DIM])?;
        error_sum += mpjpe_mm(&pred, &target) * frames as f64;
        aligned_sum += root_aligned_mpjpe_mm(&pred, &target) * frames as f64;
        frames_sum += frames;
    }
    let dead = (0..layers).map(|l| dead_code_fraction(&model, l, reset_threshold)).collect();
    Ok(VqEvaluation {
        motions: set.len(),
        mpjpe_mm: error_sum / frames_sum.max(1) as f64,
        root_aligned_mpjpe_mm: aligned_sum / frames_sum.max(1) as f64,
        usage: counts.iter().map(|c| CodebookUsage::from_counts(c)).collect(),
        dead,
    })
}

/// Fraction of a layer's codes whose EMA count is below the reset threshold.
fn dead_code_fraction(model: &RvqVae, layer: usize, threshold: f64) -> f64 {
    let counts = floats(model.code_counts(layer).into_data()).unwrap_or_default();
    counts.iter().filter(|c| (**c as f64) < threshold).count() as f64 / counts.len().max(1) as f64
}

/// The optional root and global-position terms of the tokenizer loss.
fn extra_losses(pred: &Tensor<3>, target: &Tensor<3>, loss: &VqLoss, stats: &NormalizerTensors) -> Option<Tensor<1>> {
    let mut total: Option<Tensor<1>> = None;
    let mut add = |t: Tensor<1>| total = Some(match total.take() { Some(a) => a + t, None => t });
    if loss.root_weight > 0.0 {
        add(smooth_l1(pred.clone().narrow(2, 0, 4), target.clone().narrow(2, 0, 4)) * loss.root_weight);
    }
    if loss.position_weight > 0.0 {
        let joints = |x: &Tensor<3>| recover_tensor(stats.denormalize(x.clone()));
        add((joints(pred) - joints(target).detach()).abs().mean() * loss.position_weight);
    }
    total
}

/// The tokenizer as a [`Task`] of the shared training loop.
pub struct VqTask {
    config: VqTrainConfig,
    model_config: RvqVaeConfig,
    train_set: MotionSet,
    sampler: WindowSampler,
    val_set: MotionSet,
    normalizer: Normalizer,
    norm_tensors: NormalizerTensors,
}

impl VqTask {
    pub fn new(config: &VqTrainConfig, device: &Device) -> Result<Self> {
        let dataset = Dataset::open(&config.data.dataset)?;
        let normalizer = dataset.normalizer()?;
        let train_set = MotionSet::load(&dataset, Split::Train, &normalizer, config.data.window, 0)?;
        let sampler = WindowSampler::new(&train_set, config.data.window)?;
        let val_set = MotionSet::load(&dataset, Split::Val, &normalizer, 4, config.data.val_motions)?;
        Ok(Self {
            config: config.clone(),
            model_config: config.model_config()?,
            norm_tensors: NormalizerTensors::new(&normalizer, device),
            train_set,
            sampler,
            val_set,
            normalizer,
        })
    }

    fn batch(&self, iteration: u64, device: &Device) -> Tensor<3> {
        let mut rng = generator(self.config.run.seed, iteration, Stream::Data);
        let data = self.sampler.batch(&self.train_set, &mut rng, self.config.data.batch_size);
        batch_tensor(data, self.config.data.batch_size, self.config.data.window, device)
    }
}

impl Task for VqTask {
    type Model = RvqVae;

    fn init(&self, device: &Device) -> Result<RvqVae> {
        Ok(self.model_config.init(device))
    }

    fn before_step(&self, model: RvqVae, iteration: u64, device: &Device) -> Result<RvqVae> {
        // MoMask initialises the codebooks from the first batch's latents.
        Ok(if model.codebooks_initialized() { model } else { model.initialize_codebooks(self.batch(iteration, device)) })
    }

    fn step(&self, model: &RvqVae, iteration: u64, seed: u64, device: &Device) -> Result<Step<RvqVae>> {
        let batch = self.batch(iteration, device);
        let layers = self.model_config.num_quantizers;
        let mut rng = generator(seed, iteration, Stream::Model);
        // Quantize dropout: with this probability, train with layers 0..=k only, k uniform.
        let active = if rng.random::<f64>() < self.model_config.quantize_dropout_prob { rng.random_range(0..layers) + 1 } else { layers };
        let output = model.forward_train(batch.clone(), active, self.model_config.gumbel_temperature);
        let loss_config = &self.config.loss;
        let extra = extra_losses(&output.reconstruction, &batch, loss_config, &self.norm_tensors);
        let mut loss = reconstruction_loss(output.reconstruction, batch, output.commit_loss, loss_config.ric_weight, loss_config.commit_weight);
        if let Some(extra) = extra {
            loss.total = loss.total + extra;
        }
        let (stats, decay, threshold) = (output.stats, self.model_config.ema_decay, self.model_config.reset_threshold);
        Ok(Step {
            loss: loss.total,
            logs: vec![("reconstruction", loss.reconstruction.detach()), ("ric", loss.ric.detach())],
            after: Some(Box::new(move |m: RvqVae| m.apply_ema(&stats, decay, threshold))),
        })
    }

    fn validate(&self, model: &RvqVae, device: &Device) -> Result<Option<(serde_json::Value, String)>> {
        if self.val_set.is_empty() {
            return Ok(None);
        }
        let eval = evaluate(model, &self.val_set, &self.normalizer, self.model_config.reset_threshold, device)?;
        let used: Vec<String> = eval.usage.iter().map(|u| format!("{:.0}%", u.used * 100.0)).collect();
        let summary = format!("val MPJPE {:.1} mm (root-aligned {:.1} mm), codes used per layer {used:?}", eval.mpjpe_mm, eval.root_aligned_mpjpe_mm);
        Ok(Some((serde_json::to_value(&eval).expect("serialises"), summary)))
    }

    fn save(&self, out: &Path, model: &RvqVae) -> Result<()> {
        let dataset = self.config.data.dataset.to_string_lossy();
        write_component(out, "vq", &self.model_config, model, &self.normalizer, Some(&dataset))
    }
}

/// Train the tokenizer as `config` says. The run folder gets the model folder files
/// (`manifest.json`, `vq.json`, `vq.safetensors`, `Mean.npy`, `Std.npy`), the training config
/// (`train.toml`), `metrics.jsonl` and `checkpoint/`.
pub fn train(config_text: &str, config: &VqTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let task = VqTask::new(config, &options.device)?;
    harness::train(&task, config_text, &config.optim, &config.run, options)
}
