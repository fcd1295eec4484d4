//! The training loop every model shares: seeded per-iteration randomness, AdamW with the
//! warm-up/step schedule, a progress bar, the metrics log, periodic validation, atomic
//! checkpoints, and `--resume` that ends exactly where an uninterrupted run would.
//!
//! A model plugs in through [`Task`]: how to build it, one training step, validation, and how
//! to write it into the model folder.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::store::ModuleSnapshot;

use crate::checkpoint::{assign_path_ids, find_checkpoint, load_weights, write_checkpoint, TrainState};
use crate::config::{self, OptimSection, RunSection};
use crate::rng::{mix, Stream};
use crate::{Result, TrainError};

/// One training step's result.
pub struct Step<M> {
    pub loss: Tensor<1>,
    /// Other scalars to log (detached).
    pub logs: Vec<(&'static str, Tensor<1>)>,
    /// Applied to the model after the optimiser step (e.g. the tokenizer's EMA codebooks).
    pub after: Option<AfterStep<M>>,
}

/// A change applied to the model after the optimiser step.
pub type AfterStep<M> = Box<dyn FnOnce(M) -> M>;

pub trait Task {
    type Model: Module + ModuleSnapshot;

    /// A freshly initialised model (the device RNG is already seeded).
    fn init(&self, device: &Device) -> Result<Self::Model>;

    /// Called before every step; the tokenizer initialises its codebooks here on the first one.
    fn before_step(&self, model: Self::Model, _iteration: u64, _device: &Device) -> Result<Self::Model> {
        Ok(model)
    }

    /// One training step at `iteration`: its randomness comes from `crate::rng` streams of
    /// `(seed, iteration)`.
    fn step(&self, model: &Self::Model, iteration: u64, seed: u64, device: &Device) -> Result<Step<Self::Model>>;

    /// Validation metrics (JSON) and a one-line summary, in inference mode.
    fn validate(&self, model: &Self::Model, device: &Device) -> Result<Option<(serde_json::Value, String)>>;

    /// Write the model into the run folder's model files.
    fn save(&self, out: &Path, model: &Self::Model) -> Result<()>;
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

#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainSummary {
    pub iteration: u64,
    pub elapsed_secs: f64,
    pub last_loss: f64,
    pub validation: Option<serde_json::Value>,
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
    let problem = |e: std::io::Error| TrainError::Checkpoint(format!("{}: cannot write metrics: {e}", path.display()));
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(problem)?;
    writeln!(f, "{value}").map_err(problem)
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

/// Train `task` with the optimiser and run settings of its config (`config_text` is the whole
/// TOML, kept with the checkpoint to check resumes).
pub fn train<T: Task>(task: &T, config_text: &str, optim: &OptimSection, run: &RunSection, options: &RunOptions) -> Result<TrainSummary> {
    let out = &run.out;
    let device = &options.device;
    let existing = find_checkpoint(out);
    if existing.is_some() && !options.resume {
        return Err(TrainError::Config(format!(
            "{} already holds a training run; pass --resume to continue it or choose another [run] out",
            out.display()
        )));
    }
    if existing.is_none() && options.resume {
        return Err(TrainError::Config(format!("{}: no checkpoint to resume from", out.display())));
    }
    std::fs::create_dir_all(out).map_err(|e| TrainError::Checkpoint(format!("{}: cannot create: {e}", out.display())))?;

    device.seed(mix(run.seed, 0, Stream::Init));
    let mut model = assign_path_ids(task.init(device)?);
    let mut optimizer = AdamWConfig::new()
        .with_beta_1(optim.beta1)
        .with_beta_2(optim.beta2)
        .with_weight_decay(optim.weight_decay)
        .with_grad_clipping(optim.grad_clip.map(burn::grad_clipping::GradientClippingConfig::Norm))
        .init();
    let mut state = TrainState { iteration: 0, seed: run.seed, config: config_text.to_string(), elapsed_secs: 0.0 };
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

    let total = run.iterations;
    let stop = options.stop_after.map_or(total, |n| (state.iteration + n).min(total));
    let bar = if options.progress { indicatif::ProgressBar::new(total) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("[{elapsed_precise}] {wide_bar} {pos}/{len} it ({per_sec}, ETA {eta}) {msg}")
            .expect("template"),
    );
    bar.set_position(state.iteration);
    bar.reset_eta();
    let started = Instant::now();
    let elapsed_before = state.elapsed_secs;
    let mut last_loss = f64::NAN;
    let mut validation = None;
    let mut window = (Instant::now(), 0u64);

    while state.iteration < stop {
        let it = state.iteration;
        device.seed(mix(run.seed, it, Stream::Device));
        model = task.before_step(model, it, device)?;
        let step = task.step(&model, it, run.seed, device)?;
        let lr = optim.schedule.at(it);
        let grads = GradientsParams::from_grads(step.loss.backward(), &model);
        model = optimizer.step(lr, model, grads);
        if let Some(after) = step.after {
            model = after(model);
        }
        state.iteration += 1;
        window.1 += 1;
        state.elapsed_secs = elapsed_before + started.elapsed().as_secs_f64();
        bar.set_position(state.iteration);

        if state.iteration.is_multiple_of(run.log_every) || state.iteration == stop {
            last_loss = scalar(step.loss);
            if !last_loss.is_finite() {
                return Err(TrainError::Config(format!(
                    "the loss became {last_loss} at iteration {}; lower the learning rate",
                    state.iteration
                )));
            }
            let mut line = serde_json::json!({
                "iteration": state.iteration, "loss": last_loss, "lr": lr,
                "iterations_per_sec": window.1 as f64 / window.0.elapsed().as_secs_f64(), "elapsed_secs": state.elapsed_secs,
            });
            for (name, value) in step.logs {
                line[name] = serde_json::json!(scalar(value));
            }
            bar.set_message(format!("loss {last_loss:.4} lr {lr:.2e}"));
            append_metrics(&metrics, &line)?;
            window = (Instant::now(), 0);
        }
        if state.iteration.is_multiple_of(run.validate_every) || state.iteration == total {
            if let Some((value, summary)) = task.validate(&model, device)? {
                bar.println(format!("iteration {}: {summary}", state.iteration));
                append_metrics(&metrics, &serde_json::json!({ "iteration": state.iteration, "validation": value }))?;
                validation = Some(value);
            }
        }
        if state.iteration.is_multiple_of(run.checkpoint_every) || state.iteration == stop {
            write_checkpoint(out, &model, optimizer.to_record(), &state)?;
            task.save(out, &model)?;
        }
    }
    bar.finish_and_clear();
    Ok(TrainSummary { iteration: state.iteration, elapsed_secs: state.elapsed_secs, last_loss, validation })
}
