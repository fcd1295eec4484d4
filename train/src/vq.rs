//! Training and evaluating the RVQ-VAE tokenizer.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_motion::{recover_from_ric, Features, Normalizer, FEATURE_DIM};
use maskcontrol_rvq::{reconstruction_loss, RvqVae, RvqVaeConfig};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{assign_path_ids, find_checkpoint, load_weights, write_checkpoint, TrainState};
use crate::config::{self, DataSection, OptimSection, RunSection};
use crate::data::{MotionSet, WindowSampler};
use crate::metrics::{mpjpe_mm, CodebookUsage};
use crate::model_dir::write_component;
use crate::rng::{generator, mix, Stream};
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
}

fn half() -> f64 {
    0.5
}

fn commit() -> f64 {
    0.02
}

impl Default for VqLoss {
    fn default() -> Self {
        Self { ric_weight: half(), commit_weight: commit() }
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

/// How to run a training command.
pub struct RunOptions {
    /// Autodiff device to train on.
    pub device: Device,
    /// Continue from the run folder's checkpoint.
    pub resume: bool,
    /// Stop (with a checkpoint) after this many iterations in this invocation.
    pub stop_after: Option<u64>,
    pub progress: bool,
}

/// Metrics of the tokenizer on a set of motions.
#[derive(Clone, Debug, Serialize)]
pub struct VqEvaluation {
    pub motions: usize,
    /// Mean per-joint position error of the reconstructed global joints, in millimetres.
    pub mpjpe_mm: f64,
    pub usage: Vec<CodebookUsage>,
    /// Fraction of codes per layer whose EMA count is below 1 (the ones the next training step
    /// would reset).
    pub dead: Vec<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    pub iteration: u64,
    pub elapsed_secs: f64,
    pub last_loss: f64,
    pub validation: Option<VqEvaluation>,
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
pub fn evaluate(model: &RvqVae, set: &MotionSet, normalizer: &Normalizer, device: &Device) -> Result<VqEvaluation> {
    let model = model.valid();
    let layers = model.num_quantizers();
    let codes = model.codebook(0).dims()[0];
    let mut counts = vec![vec![0u64; codes]; layers];
    let (mut error_sum, mut frames_sum) = (0.0, 0usize);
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
        frames_sum += frames;
    }
    let dead = (0..layers).map(|l| model.dead_code_fraction(l)).collect();
    Ok(VqEvaluation {
        motions: set.len(),
        mpjpe_mm: error_sum / frames_sum.max(1) as f64,
        usage: counts.iter().map(|c| CodebookUsage::from_counts(c)).collect(),
        dead,
    })
}

trait DeadCodes {
    fn dead_code_fraction(&self, layer: usize) -> f64;
}

impl DeadCodes for RvqVae {
    fn dead_code_fraction(&self, layer: usize) -> f64 {
        let counts = floats(self.code_counts(layer).into_data()).unwrap_or_default();
        counts.iter().filter(|c| **c < 1.0).count() as f64 / counts.len().max(1) as f64
    }
}

/// Keep only the metrics lines up to `iteration` (a resumed run rewrites what came after).
fn truncate_metrics(path: &Path, iteration: u64) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    let kept: String = text
        .lines()
        .filter(|l| serde_json::from_str::<serde_json::Value>(l).ok().and_then(|v| v["iteration"].as_u64()).is_some_and(|i| i <= iteration))
        .map(|l| format!("{l}\n"))
        .collect();
    maskcontrol_data::fsutil::write_text_atomic(path, &kept)?;
    Ok(())
}

fn append_metrics(path: &Path, value: &serde_json::Value) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| TrainError::Checkpoint(format!("{}: cannot write metrics: {e}", path.display())))?;
    writeln!(f, "{value}").map_err(|e| TrainError::Checkpoint(format!("{}: cannot write metrics: {e}", path.display())))
}

/// Train the tokenizer as `config` says. The run folder gets the model folder files
/// (`manifest.json`, `vq.json`, `vq.safetensors`, `Mean.npy`, `Std.npy`), the training config
/// (`train.toml`), `metrics.jsonl` and `checkpoint/`.
pub fn train(config_text: &str, config: &VqTrainConfig, options: &RunOptions) -> Result<TrainSummary> {
    let out: &PathBuf = &config.run.out;
    let model_config = config.model_config()?;
    let device = &options.device;
    let existing = find_checkpoint(out);
    if existing.is_some() && !options.resume {
        return Err(TrainError::Config(format!("{} already holds a training run; pass --resume to continue it or choose another [run] out", out.display())));
    }
    if existing.is_none() && options.resume {
        return Err(TrainError::Config(format!("{}: no checkpoint to resume from", out.display())));
    }
    std::fs::create_dir_all(out).map_err(|e| TrainError::Checkpoint(format!("{}: cannot create: {e}", out.display())))?;

    let dataset = Dataset::open(&config.data.dataset)?;
    let normalizer = dataset.normalizer()?;
    let train_set = MotionSet::load(&dataset, Split::Train, &normalizer, config.data.window, 0)?;
    let sampler = WindowSampler::new(&train_set, config.data.window)?;
    let val_set = MotionSet::load(&dataset, Split::Val, &normalizer, 4, config.data.val_motions)?;

    device.seed(mix(config.run.seed, 0, Stream::Init));
    let mut model = assign_path_ids(model_config.init(device));
    let mut optimizer = AdamWConfig::new()
        .with_beta_1(config.optim.beta1)
        .with_beta_2(config.optim.beta2)
        .with_weight_decay(config.optim.weight_decay)
        .with_grad_clipping(config.optim.grad_clip.map(burn::grad_clipping::GradientClippingConfig::Norm))
        .init();
    let mut state = TrainState { iteration: 0, seed: config.run.seed, config: config_text.to_string(), elapsed_secs: 0.0 };
    let metrics = out.join("metrics.jsonl");
    if let Some(checkpoint) = &existing {
        let saved = checkpoint.read_state()?;
        if config::without_iterations(&saved.config) != config::without_iterations(config_text) {
            return Err(TrainError::Config(format!(
                "{}: the checkpoint was made with another config (only [run] iterations may change on --resume)",
                checkpoint.state().display()
            )));
        }
        model = load_weights(model, &checkpoint.weights())?;
        optimizer = optimizer.load_record(checkpoint.read_optimizer()?);
        state = TrainState { config: config_text.to_string(), ..saved };
        truncate_metrics(&metrics, state.iteration)?;
    } else {
        let _ = std::fs::remove_file(&metrics);
    }
    maskcontrol_data::fsutil::write_text_atomic(&out.join("train.toml"), config_text)?;
    let dataset_name = config.data.dataset.to_string_lossy().into_owned();

    let total = config.run.iterations;
    let stop = options.stop_after.map_or(total, |n| (state.iteration + n).min(total));
    let bar = if options.progress { indicatif::ProgressBar::new(total) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("[{elapsed_precise}] {wide_bar} {pos}/{len} it ({per_sec}, ETA {eta}) {msg}").expect("template"),
    );
    bar.set_position(state.iteration);
    bar.reset_eta();
    let started = Instant::now();
    let elapsed_before = state.elapsed_secs;
    let mut last_loss = f64::NAN;
    let mut validation = None;
    let layers = model_config.num_quantizers;
    let mut window_start = Instant::now();
    let mut window_iters = 0u64;

    while state.iteration < stop {
        let it = state.iteration;
        device.seed(mix(config.run.seed, it, Stream::Device));
        let mut data_rng = generator(config.run.seed, it, Stream::Data);
        let batch = batch_tensor(sampler.batch(&train_set, &mut data_rng, config.data.batch_size), config.data.batch_size, config.data.window, device);
        if !model.codebooks_initialized() {
            model = model.initialize_codebooks(batch.clone());
        }
        let mut model_rng = generator(config.run.seed, it, Stream::Model);
        // Quantize dropout: with this probability, train with layers 0..=k only, k uniform.
        let active = if model_rng.random::<f64>() < model_config.quantize_dropout_prob { model_rng.random_range(0..layers) + 1 } else { layers };
        let output = model.forward_train(batch.clone(), active, model_config.gumbel_temperature);
        let loss = reconstruction_loss(output.reconstruction, batch, output.commit_loss, config.loss.ric_weight, config.loss.commit_weight);
        let lr = config.optim.schedule.at(it);
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        model = optimizer.step(lr, model, grads);
        model = model.apply_ema(&output.stats, model_config.ema_decay);
        state.iteration += 1;
        window_iters += 1;
        state.elapsed_secs = elapsed_before + started.elapsed().as_secs_f64();
        bar.set_position(state.iteration);

        if state.iteration % config.run.log_every == 0 || state.iteration == stop {
            let scalar = |t: Tensor<1>| t.into_scalar::<f32>() as f64;
            last_loss = scalar(loss.total);
            if !last_loss.is_finite() {
                return Err(TrainError::Config(format!("the loss became {last_loss} at iteration {}; lower the learning rate", state.iteration)));
            }
            let its = window_iters as f64 / window_start.elapsed().as_secs_f64();
            bar.set_message(format!("loss {last_loss:.4} lr {lr:.2e}"));
            append_metrics(
                &metrics,
                &serde_json::json!({
                    "iteration": state.iteration, "loss": last_loss, "reconstruction": scalar(loss.reconstruction),
                    "ric": scalar(loss.ric), "lr": lr, "iterations_per_sec": its, "elapsed_secs": state.elapsed_secs,
                }),
            )?;
            window_start = Instant::now();
            window_iters = 0;
        }
        let validate = state.iteration % config.run.validate_every == 0 || state.iteration == total;
        if validate && !val_set.is_empty() {
            let eval = evaluate(&model, &val_set, &normalizer, device)?;
            bar.println(format!(
                "iteration {}: val MPJPE {:.1} mm, codes used per layer {:?}",
                state.iteration,
                eval.mpjpe_mm,
                eval.usage.iter().map(|u| format!("{:.0}%", u.used * 100.0)).collect::<Vec<_>>()
            ));
            append_metrics(&metrics, &serde_json::json!({ "iteration": state.iteration, "validation": eval }))?;
            validation = Some(eval);
        }
        if state.iteration % config.run.checkpoint_every == 0 || state.iteration == stop {
            write_checkpoint(out, &model, optimizer.to_record(), &state)?;
            write_component(out, "vq", &model_config, &model, &normalizer, Some(&dataset_name))?;
        }
    }
    bar.finish_and_clear();
    Ok(TrainSummary { iteration: state.iteration, elapsed_secs: state.elapsed_secs, last_loss, validation })
}
