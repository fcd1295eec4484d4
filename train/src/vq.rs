//! Training and evaluating the RVQ-VAE tokenizer.

use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_motion::tensor::{recover_from_ric as recover_tensor, NormalizerTensors};
use maskcontrol_motion::{recover_from_ric, Features, Normalizer, FEATURE_DIM};
use maskcontrol_rvq::{reconstruction_loss, RvqVae, RvqVaeConfig};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::config::{self, DataSection, OptimSection, RunSection};
use crate::data::{LengthGroups, MotionSet};
use crate::harness::{self, RunOptions, Step, Task, TrainSummary};
use crate::rng::{generator, Stream};
use crate::{Result, TrainError};
use maskcontrol_metrics::reconstruction::{mpjpe_mm, root_aligned_mpjpe_mm, CodebookUsage};
use maskcontrol_pipeline::model_dir::{check_tokenizer_destination, write_component, ModelDir};
use maskcontrol_pipeline::tensors::{floats, ints};

pub const PRESETS: fn() -> Vec<(&'static str, RvqVaeConfig)> =
    || vec![("paper", RvqVaeConfig::paper()), ("cpu", RvqVaeConfig::cpu()), ("tiny", RvqVaeConfig::tiny())];

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VqLoss {
    #[serde(default = "half")]
    pub ric_weight: f64,
    #[serde(default = "commit")]
    pub commit_weight: f64,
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
        Self { ric_weight: half(), commit_weight: commit(), position_weight: 0.0 }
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
    #[serde(default)]
    pub finetune: Option<Finetune>,
    pub run: RunSection,
}

/// A second training stage that starts from a trained tokenizer (its weights and codebooks;
/// the optimiser and schedule start afresh) with this config's data, loss and schedule.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Finetune {
    /// The tokenizer to start from: a run or model folder with a `vq` component.
    pub from: std::path::PathBuf,
    /// `true`: train the decoder only. The encoder and the codebooks stay as they are, so every
    /// motion keeps its code ids and a transformer trained on them stays valid; the decoder
    /// learns to decode the codes inference produces (argmin, from the whole motion) rather
    /// than stage one's Gumbel-sampled ones, on windows cut at token boundaries.
    /// `false`: train everything as stage one does (code ids change).
    #[serde(default)]
    pub decoder_only: bool,
    /// Dropout inside the residual blocks for this stage (default: the starting tokenizer's).
    /// Dropout makes the training-time decoder a noisy average of sub-networks; through the
    /// ReLUs its mean output differs slightly from the inference-time one, and on the root
    /// velocities such a bias integrates into trajectory drift.
    #[serde(default)]
    pub dropout: Option<f64>,
    /// Temperature of the Gumbel-sampled code assignment for this stage (default: the starting
    /// tokenizer's). 0 assigns by argmin, as inference does, so that encoder and decoder adapt
    /// to the codes they will get (at 0.5, sampling picks another code for 6-14 % of the tokens
    /// of the last three layers of the cpu tokenizer).
    #[serde(default)]
    pub gumbel_temperature: Option<f64>,
    /// Probability of a batch training with only the first k quantizers, for this stage
    /// (default: the starting tokenizer's, 0.2). Generation always decodes all layers, so a
    /// last stage may spend the whole model on the full stack.
    #[serde(default)]
    pub quantize_dropout: Option<f64>,
}

impl VqTrainConfig {
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let c: Self = config::parse(text, origin)?;
        if c.data.window == 0 || !c.data.window.is_multiple_of(4) {
            return Err(TrainError::Config(format!("{origin}: [data] window must be a positive multiple of 4, got {}", c.data.window)));
        }
        if let Some(short) = c.data.short_window.filter(|s| *s == 0 || !s.is_multiple_of(4) || *s >= c.data.window) {
            return Err(TrainError::Config(format!(
                "{origin}: [data] short_window must be a positive multiple of 4 below window ({}), got {short}",
                c.data.window
            )));
        }
        if let Some(long) = c.data.long_window.filter(|l| !l.is_multiple_of(4) || *l <= c.data.window) {
            return Err(TrainError::Config(format!(
                "{origin}: [data] long_window must be a multiple of 4 above window ({}), got {long}",
                c.data.window
            )));
        }
        if c.data.batch_size == 0 || c.run.iterations == 0 {
            return Err(TrainError::Config(format!("{origin}: batch_size and iterations must be positive")));
        }
        if c.finetune.is_some() && !c.model.is_empty() {
            return Err(TrainError::Config(format!(
                "{origin}: a [finetune] run takes its model from the tokenizer it starts from; remove [model]"
            )));
        }
        c.model_config().map_err(|e| TrainError::Config(format!("{origin}: {e}")))?;
        Ok(c)
    }

    /// The model config: `[model]`, or for a fine-tune the starting tokenizer's.
    pub fn model_config(&self) -> Result<RvqVaeConfig> {
        match &self.finetune {
            Some(f) => {
                let mut config = ModelDir::open(&f.from)?.vq_config()?;
                if let Some(p) = finetune_override(f.dropout, "dropout", |p| (0.0..1.0).contains(&p), "in [0, 1)")? {
                    config = config.with_dropout(p);
                }
                if let Some(t) = finetune_override(f.gumbel_temperature, "gumbel_temperature", |t| t.is_finite() && t >= 0.0, "0 or more")?
                {
                    config = config.with_gumbel_temperature(t);
                }
                if let Some(p) = finetune_override(f.quantize_dropout, "quantize_dropout", |p| (0.0..=1.0).contains(&p), "in [0, 1]")? {
                    config = config.with_quantize_dropout_prob(p);
                }
                Ok(config)
            }
            None => config::model_from_section(&self.model, &PRESETS()),
        }
    }
}

/// A `[finetune]` override of the starting tokenizer's config: `None` keeps its value, a value
/// outside `valid` is an error that names the key and its bound.
fn finetune_override(value: Option<f64>, key: &str, valid: impl Fn(f64) -> bool, bound: &str) -> Result<Option<f64>> {
    match value {
        Some(v) if !valid(v) => Err(TrainError::Config(format!("[finetune] {key} must be {bound}, got {v}"))),
        v => Ok(v),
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
    /// Global MPJPE with the reconstruction's root channels (0..4: angular and linear
    /// velocity, height) replaced by the input's: how much of the error is trajectory.
    pub true_root_mpjpe_mm: f64,
    /// The same with only the root's angular velocity (channel 0) replaced: the heading drift.
    pub true_heading_mpjpe_mm: f64,
    /// Global MPJPE of the decoder applied to the encoder's continuous latent, skipping the
    /// quantizer: what the codebooks cost.
    pub unquantized_mpjpe_mm: f64,
    pub usage: Vec<CodebookUsage>,
    /// Fraction of codes per layer whose EMA count is below the reset threshold (the ones the
    /// next training step would reset).
    pub dead: Vec<f64>,
    /// One line per motion (not in the JSON summary).
    #[serde(skip)]
    pub per_motion: Vec<MotionError>,
}

/// The reconstruction error of one motion.
#[derive(Clone, Debug, Serialize)]
pub struct MotionError {
    pub id: String,
    pub frames: usize,
    pub mpjpe_mm: f64,
    pub root_aligned_mpjpe_mm: f64,
    /// Length of the input's pelvis path on the ground plane, and of the reconstruction's.
    pub path_m: f64,
    pub reconstructed_path_m: f64,
    /// Ground-plane distance between the two pelvises on the last frame.
    pub end_error_m: f64,
}

/// Ground-plane distance between two points.
fn ground_distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[2] - b[2])
}

/// Length of the pelvis path on the ground plane.
fn path_length(joints: &maskcontrol_motion::Joints) -> f64 {
    joints.frames.windows(2).map(|w| ground_distance(w[0][0], w[1][0])).sum()
}

fn batch_tensor(data: Vec<f32>, batch: usize, frames: usize, device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(data, [batch, frames, FEATURE_DIM]), device)
}

/// MPJPE and codebook usage over `set` (normalised motions), in inference mode.
pub fn evaluate(model: &RvqVae, set: &MotionSet, normalizer: &Normalizer, reset_threshold: f64, device: &Device) -> Result<VqEvaluation> {
    let model = model.valid();
    let layers = model.num_quantizers();
    let codes = model.codebook(0).dims()[0];
    let mut counts = vec![vec![0u64; codes]; layers];
    let (mut error_sum, mut aligned_sum, mut frames_sum) = (0.0, 0.0, 0usize);
    let (mut true_root_sum, mut true_heading_sum, mut unquantized_sum) = (0.0, 0.0, 0.0);
    let mut per_motion = Vec::with_capacity(set.len());
    for (id, motion) in set.ids.iter().zip(&set.motions) {
        let frames = motion.len() / FEATURE_DIM / 4 * 4;
        if frames == 0 {
            continue;
        }
        let x = batch_tensor(motion[..frames * FEATURE_DIM].to_vec(), 1, frames, device);
        let latent = model.encode_latent(x);
        let ids = model.quantize(latent.clone());
        let id_values = ints(ids.clone())?;
        for token in id_values.chunks(layers) {
            for (l, id) in token.iter().enumerate() {
                counts[l][*id as usize] += 1;
            }
        }
        let y = floats(model.decode_ids(ids))?;
        let to_features = |v: &[f32]| -> Result<Features> {
            let f = Features::from_flat(v).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
            Ok(normalizer.denormalize(&f))
        };
        let (pred_features, target_features) = (to_features(&y)?, to_features(&motion[..frames * FEATURE_DIM])?);
        let pred = recover_from_ric(&pred_features);
        let target = recover_from_ric(&target_features);
        let (error, aligned) = (mpjpe_mm(&pred, &target), root_aligned_mpjpe_mm(&pred, &target));
        error_sum += error * frames as f64;
        aligned_sum += aligned * frames as f64;
        per_motion.push(MotionError {
            id: id.clone(),
            frames,
            mpjpe_mm: error,
            root_aligned_mpjpe_mm: aligned,
            path_m: path_length(&target),
            reconstructed_path_m: path_length(&pred),
            end_error_m: ground_distance(pred.frames[frames - 1][0], target.frames[frames - 1][0]),
        });
        let with_true = |channels: usize| {
            let mut f = pred_features.clone();
            for (p, t) in f.frames.iter_mut().zip(&target_features.frames) {
                p[..channels].copy_from_slice(&t[..channels]);
            }
            mpjpe_mm(&recover_from_ric(&f), &target) * frames as f64
        };
        true_root_sum += with_true(4);
        true_heading_sum += with_true(1);
        let unquantized = to_features(&floats(model.decode_latent(latent))?)?;
        unquantized_sum += mpjpe_mm(&recover_from_ric(&unquantized), &target) * frames as f64;
        frames_sum += frames;
    }
    let dead = (0..layers).map(|l| dead_code_fraction(&model, l, reset_threshold)).collect();
    Ok(VqEvaluation {
        motions: set.len(),
        mpjpe_mm: error_sum / frames_sum.max(1) as f64,
        root_aligned_mpjpe_mm: aligned_sum / frames_sum.max(1) as f64,
        true_root_mpjpe_mm: true_root_sum / frames_sum.max(1) as f64,
        true_heading_mpjpe_mm: true_heading_sum / frames_sum.max(1) as f64,
        unquantized_mpjpe_mm: unquantized_sum / frames_sum.max(1) as f64,
        usage: counts.iter().map(|c| CodebookUsage::from_counts(c)).collect(),
        dead,
        per_motion,
    })
}

/// Fraction of a layer's codes whose EMA count is below the reset threshold.
fn dead_code_fraction(model: &RvqVae, layer: usize, threshold: f64) -> f64 {
    let counts = floats(model.code_counts(layer)).unwrap_or_default();
    counts.iter().filter(|c| (**c as f64) < threshold).count() as f64 / counts.len().max(1) as f64
}

/// The optional global-position term of the tokenizer loss: L1 (metres) on the joints
/// recovered from the reconstructed window.
fn position_loss(pred: &Tensor<3>, target: &Tensor<3>, loss: &VqLoss, stats: &NormalizerTensors) -> Option<Tensor<1>> {
    (loss.position_weight > 0.0).then(|| {
        let joints = |x: &Tensor<3>| recover_tensor(stats.denormalize(x.clone()));
        (joints(pred) - joints(target).detach()).abs().mean() * loss.position_weight
    })
}

/// The tokenizer as a [`Task`] of the shared training loop.
pub struct VqTask {
    config: VqTrainConfig,
    model_config: RvqVaeConfig,
    train_set: MotionSet,
    sampler: LengthGroups,
    val_set: MotionSet,
    normalizer: Normalizer,
    norm_tensors: NormalizerTensors,
    /// For a decoder fine-tune: the inference codes of each training motion, and the windows
    /// over them (in tokens).
    codes: Option<(Vec<Vec<i64>>, LengthGroups)>,
}

/// The argmin code ids of each motion of `set`, flat `tokens x layers` (the motion cropped to
/// whole tokens).
fn inference_codes(model: &RvqVae, set: &MotionSet, device: &Device) -> Result<Vec<Vec<i64>>> {
    let model = model.valid();
    let down = model.downsampling();
    set.motions
        .iter()
        .map(|motion| {
            let frames = motion.len() / FEATURE_DIM / down * down;
            Ok(ints(model.encode(batch_tensor(motion[..frames * FEATURE_DIM].to_vec(), 1, frames, device)))?)
        })
        .collect()
}

impl VqTask {
    pub fn new(config: &VqTrainConfig, device: &Device) -> Result<Self> {
        check_tokenizer_destination(&config.run.out)?;
        let dataset = Dataset::open(&config.data.dataset)?;
        let normalizer = dataset.normalizer()?;
        let (window, short, long, batch) = (config.data.window, config.data.short_window, config.data.long_window, config.data.batch_size);
        let train_set = MotionSet::load(&dataset, Split::Train, &normalizer, short.unwrap_or(window), 0)?;
        let sampler = LengthGroups::new(&train_set.lengths(), window, short, long, config.data.sampling, batch)?;
        let val_set = MotionSet::load(&dataset, Split::Val, &normalizer, 4, config.data.val_motions)?;
        let model_config = config.model_config()?;
        let codes = match &config.finetune {
            Some(f) if f.decoder_only => {
                let dir = ModelDir::open(&f.from)?;
                if dir.normalizer()? != normalizer {
                    return Err(TrainError::Config(format!(
                        "{}: the tokenizer was trained with other normalisation statistics than {}",
                        f.from.display(),
                        config.data.dataset.display()
                    )));
                }
                let down = model_config.downsampling();
                let ids = inference_codes(&dir.load_vq(device)?, &train_set, &device.clone().inner())?;
                let tokens: Vec<usize> = ids.iter().map(|m| m.len() / model_config.num_quantizers).collect();
                let sampler = LengthGroups::new(
                    &tokens,
                    window / down,
                    short.map(|s| s / down),
                    long.map(|l| l / down),
                    config.data.sampling,
                    batch,
                )?;
                Some((ids, sampler))
            }
            _ => None,
        };
        Ok(Self {
            config: config.clone(),
            model_config,
            codes,
            norm_tensors: NormalizerTensors::new(&normalizer, device),
            train_set,
            sampler,
            val_set,
            normalizer,
        })
    }

    fn batch(&self, iteration: u64, device: &Device) -> Tensor<3> {
        let mut rng = generator(self.config.run.seed, iteration, Stream::Data);
        let (sampler, batch) = self.sampler.pick_group(&mut rng);
        let data = sampler.batch(&self.train_set, &mut rng, batch);
        batch_tensor(data, batch, sampler.window(), device)
    }
}

impl VqTask {
    /// One decoder fine-tuning step: fixed inference codes in, features out; no codebook update.
    fn decoder_step(
        &self,
        model: &RvqVae,
        codes: &[Vec<i64>],
        groups: &LengthGroups,
        iteration: u64,
        seed: u64,
        device: &Device,
    ) -> Step<RvqVae> {
        let (layers, down) = (self.model_config.num_quantizers, self.model_config.downsampling());
        let mut data_rng = generator(self.config.run.seed, iteration, Stream::Data);
        let (sampler, batch) = groups.pick_group(&mut data_rng);
        let tokens = sampler.window();
        let window = tokens * down;
        let mut model_rng = generator(seed, iteration, Stream::Model);
        let (mut ids, mut features) = (Vec::with_capacity(batch * tokens * layers), Vec::with_capacity(batch * window * FEATURE_DIM));
        for _ in 0..batch {
            let (motion, start) = sampler.pick(&mut data_rng);
            // Quantizer dropout as in stage one, so the decoder still reads partial stacks.
            let active = self.active_layers(&mut model_rng);
            for token in codes[motion][start * layers..(start + tokens) * layers].chunks(layers) {
                ids.extend(token.iter().enumerate().map(|(l, id)| if l < active { *id } else { -1 }));
            }
            let frame = start * down;
            features.extend_from_slice(&self.train_set.motions[motion][frame * FEATURE_DIM..(frame + window) * FEATURE_DIM]);
        }
        let ids = Tensor::<3, Int>::from_data(TensorData::new(ids, [batch, tokens, layers]), device);
        let target = batch_tensor(features, batch, window, device);
        let reconstruction = model.decode_latent(model.ids_to_latent(ids).detach());
        self.loss_step(reconstruction, target, None, None)
    }

    /// Quantizer dropout: with the config's probability, only layers `0..k` (k uniform), else all.
    fn active_layers(&self, rng: &mut rand_chacha::ChaCha8Rng) -> usize {
        let layers = self.model_config.num_quantizers;
        if rng.random::<f64>() < self.model_config.quantize_dropout_prob {
            rng.random_range(0..layers) + 1
        } else {
            layers
        }
    }

    /// The configured loss of a reconstruction (`commit`: the commitment loss, absent when the
    /// codebooks are fixed) as a training step.
    fn loss_step(
        &self,
        reconstruction: Tensor<3>,
        target: Tensor<3>,
        commit: Option<Tensor<1>>,
        after: Option<harness::AfterStep<RvqVae>>,
    ) -> Step<RvqVae> {
        let loss_config = &self.config.loss;
        let extra = position_loss(&reconstruction, &target, loss_config, &self.norm_tensors);
        let commit_weight = if commit.is_some() { loss_config.commit_weight } else { 0.0 };
        let commit = commit.unwrap_or_else(|| Tensor::<1>::zeros([1], &target.device()));
        let mut loss = reconstruction_loss(reconstruction, target, commit, loss_config.ric_weight, commit_weight);
        if let Some(extra) = extra {
            loss.total = loss.total + extra;
        }
        Step { loss: loss.total, logs: vec![("reconstruction", loss.reconstruction.detach()), ("ric", loss.ric.detach())], after }
    }
}

impl Task for VqTask {
    type Model = RvqVae;

    fn init(&self, device: &Device) -> Result<RvqVae> {
        match &self.config.finetune {
            Some(f) => Ok(ModelDir::open(&f.from)?.load_as::<RvqVae>(&self.model_config, device)?),
            None => Ok(self.model_config.init(device)),
        }
    }

    fn before_step(&self, model: RvqVae, iteration: u64, device: &Device) -> Result<RvqVae> {
        // MoMask initialises the codebooks from the first batch's latents.
        Ok(if model.codebooks_initialized() { model } else { model.initialize_codebooks(self.batch(iteration, device)) })
    }

    fn step(&self, model: &RvqVae, iteration: u64, seed: u64, device: &Device) -> Result<Step<RvqVae>> {
        if let Some((codes, sampler)) = &self.codes {
            return Ok(self.decoder_step(model, codes, sampler, iteration, seed, device));
        }
        let batch = self.batch(iteration, device);
        let mut rng = generator(seed, iteration, Stream::Model);
        let active = self.active_layers(&mut rng);
        let output = model.forward_train(batch.clone(), active, self.model_config.gumbel_temperature);
        let (stats, decay, threshold) = (output.stats, self.model_config.ema_decay, self.model_config.reset_threshold);
        let after: harness::AfterStep<RvqVae> = Box::new(move |m: RvqVae| m.apply_ema(&stats, decay, threshold));
        Ok(self.loss_step(output.reconstruction, batch, Some(output.commit_loss), Some(after)))
    }

    fn validate(&self, model: &RvqVae, device: &Device) -> Result<Option<(serde_json::Value, String)>> {
        if self.val_set.is_empty() {
            return Ok(None);
        }
        let eval = evaluate(model, &self.val_set, &self.normalizer, self.model_config.reset_threshold, device)?;
        let used: Vec<String> = eval.usage.iter().map(|u| format!("{:.0}%", u.used * 100.0)).collect();
        let summary =
            format!("val MPJPE {:.1} mm (root-aligned {:.1} mm), codes used per layer {used:?}", eval.mpjpe_mm, eval.root_aligned_mpjpe_mm);
        Ok(Some((serde_json::to_value(&eval).expect("serialises"), summary)))
    }

    fn save(&self, out: &Path, model: &RvqVae) -> Result<()> {
        Ok(write_component(out, &self.model_config, model, &self.normalizer, Some(&self.config.data.dataset), None)?)
    }
}

/// Train the tokenizer as `config` says. The run folder gets the model folder files
/// (`manifest.json`, `vq.json`, `vq.safetensors`, `Mean.npy`, `Std.npy`), the training config
/// (`train.toml`), `metrics.jsonl` and `checkpoint/`.
pub fn train(config_text: &str, config: &VqTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let task = VqTask::new(config, &options.device)?;
    harness::train(&task, config_text, &config.optim, &config.run, options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_position_term_is_the_mean_absolute_joint_error() {
        let device = Device::flex();
        let unit =
            maskcontrol_motion::Normalizer::new(vec![0.0; maskcontrol_motion::FEATURE_DIM], vec![1.0; maskcontrol_motion::FEATURE_DIM])
                .unwrap();
        let stats = NormalizerTensors::new(&unit, &device);
        let still = Tensor::<3>::zeros([1, 4, maskcontrol_motion::FEATURE_DIM], &device);
        // The root 0.1 m higher in every frame; the expected error from the host-side recovery.
        let raised = still.clone().slice_assign([0..1, 0..4, 3..4], Tensor::full([1, 4, 1], 0.1, &device));
        let host = |f: f64| {
            let mut frame = [0.0; maskcontrol_motion::FEATURE_DIM];
            frame[3] = f;
            maskcontrol_motion::recover_from_ric(&maskcontrol_motion::Features { frames: vec![frame; 4] })
        };
        let (a, b) = (host(0.1), host(0.0));
        let diffs: Vec<f64> = a
            .frames
            .iter()
            .zip(&b.frames)
            .flat_map(|(p, q)| p.iter().zip(q).flat_map(|(x, y)| (0..3).map(move |i| (x[i] - y[i]).abs())))
            .collect();
        let expected = 2.0 * diffs.iter().sum::<f64>() / diffs.len() as f64;
        assert!(expected > 0.0);
        let loss = VqLoss { position_weight: 2.0, ..VqLoss::default() };
        let value = position_loss(&raised, &still, &loss, &stats).unwrap().into_scalar::<f32>();
        assert!((f64::from(value) - expected).abs() < 1e-5, "{value} against {expected}");
        assert!(position_loss(&raised, &still, &VqLoss::default(), &stats).is_none(), "weight 0: no term");
        let error = toml::from_str::<VqLoss>("root_weight = 5.0").unwrap_err().to_string();
        assert!(error.contains("root_weight"), "a retired key is refused by name: {error}");
    }
}
