//! Timing generation and its parts at a model size, with random weights: the request of the
//! official demo (196 frames, one text, the pelvis and the left wrist controlled at every
//! frame), at a batch size. Random weights change no cost: every preset runs its full iteration
//! count (`tolerance` off), as the reference always does.

use std::time::Instant;

use burn::prelude::*;
use burn::tensor::Distribution;
use maskcontrol_control::{optimize_latent, LbfgsSettings, Objective, OptimizationConfig, Preset, Weights};
use maskcontrol_mmm::generate::{padding_mask, GenerationConfig, MaskedModel, StepInput};
use maskcontrol_mmm::{MaskTransformerConfig, ResidualTransformerConfig};
use maskcontrol_regularizer::{ControlBranch, LogitsRegularizerConfig, CONTROL_JOINTS};
use maskcontrol_rvq::RvqVaeConfig;
use serde::Serialize;

use maskcontrol_pipeline::control_file::{ControlInput, Target};
use maskcontrol_pipeline::text::TextEncoder;
use maskcontrol_pipeline::{Generator, Parts, Request, Result};

/// The demo's prompt.
pub const PROMPT: &str = "a person walks in a circle while waving the left hand";
/// The demo's length.
pub const FRAMES: usize = 196;

/// Which model sizes to build. With the `clap` feature it is also `bench`'s `--sizes` value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Sizes {
    /// The published sizes (width 512 tokenizer, 8-layer transformers of width 384; the text
    /// width is the sentence encoder's, 384 for MiniLM where the paper's CLIP gives 512).
    Paper,
    /// The committed `cpu` sizes.
    Cpu,
    /// Tiny models, for tests.
    Tiny,
}

/// A generator of random weights at `sizes`, with the all-joint regularizer.
pub fn random_generator(sizes: Sizes, encoder: TextEncoder, device: &Device) -> Generator {
    let (vq, mut mmm, mut residual, regularizer) = match sizes {
        Sizes::Paper => {
            (RvqVaeConfig::paper(), MaskTransformerConfig::paper(), ResidualTransformerConfig::paper(), LogitsRegularizerConfig::paper())
        }
        Sizes::Cpu => (RvqVaeConfig::cpu(), MaskTransformerConfig::cpu(), ResidualTransformerConfig::cpu(), LogitsRegularizerConfig::cpu()),
        Sizes::Tiny => {
            (RvqVaeConfig::tiny(), MaskTransformerConfig::tiny(), ResidualTransformerConfig::tiny(), LogitsRegularizerConfig::tiny())
        }
    };
    mmm.text_dim = encoder.dim();
    residual.text_dim = encoder.dim();
    let regularizer = LogitsRegularizerConfig { base: mmm.clone(), ..regularizer };
    let base = mmm.init(device);
    let branch = ControlBranch::from_base(&base, &regularizer, device);
    let normalizer =
        maskcontrol_motion::Normalizer::new(vec![0.0; maskcontrol_motion::FEATURE_DIM], vec![1.0; maskcontrol_motion::FEATURE_DIM])
            .expect("unit statistics");
    let parts = Parts {
        vq: vq.init(device),
        mmm: base,
        residual: Some(residual.init(device)),
        regularizer: Some((branch, CONTROL_JOINTS.to_vec())),
        normalizer,
        encoder,
    };
    Generator::from_parts(parts, device)
}

/// Median, fastest and slowest of the timed runs, in seconds.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Timing {
    pub median: f64,
    pub min: f64,
    pub max: f64,
    pub runs: usize,
}

/// `runs` timings of `f` after one untimed warm-up run.
pub fn time(runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<Timing> {
    f()?;
    let mut seconds = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let clock = Instant::now();
        f()?;
        seconds.push(clock.elapsed().as_secs_f64());
    }
    seconds.sort_by(f64::total_cmp);
    let n = seconds.len();
    Ok(Timing { median: (seconds[(n - 1) / 2] + seconds[n / 2]) / 2.0, min: seconds[0], max: seconds[n - 1], runs: n })
}

/// Wait for a tensor's value (backends may run asynchronously).
fn sync<const D: usize>(t: Tensor<D>) {
    let _ = t.sum().into_scalar::<f32>();
}

/// The demo's control: the pelvis along a 1 m circle at walking height and the left wrist
/// beside it, at every frame.
pub fn demo_control() -> ControlInput {
    let mut targets = Vec::new();
    for frame in 0..FRAMES {
        let a = std::f32::consts::TAU * frame as f32 / FRAMES as f32;
        let pelvis = [a.sin(), 0.95, 1.0 - a.cos()];
        targets.push(Target { frame, joint: 0, position: pelvis });
        targets.push(Target { frame, joint: 20, position: [pelvis[0] + 0.2, 1.4 + 0.2 * (4.0 * a).sin(), pelvis[2]] });
    }
    ControlInput { length: Some(FRAMES), text: Some(PROMPT.into()), targets, ..Default::default() }
}

/// Timings of one part and of the presets.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub sizes: Sizes,
    pub batch: usize,
    /// Whether the presets ran with the regularizer.
    pub regularized_presets: bool,
    /// `(name, timing)` of each part, in the order measured.
    pub parts: Vec<(String, Timing)>,
    /// `(name, timing)` of each end-to-end run (`base`, `regularizer`, then the presets).
    pub presets: Vec<(String, Timing)>,
}

/// Which end-to-end runs to time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Run {
    /// Text to motion, no control.
    Base,
    /// The regularizer alone (no optimisation).
    Regularizer,
    Preset(Preset),
}

impl Run {
    pub fn name(self) -> &'static str {
        match self {
            Run::Base => "base",
            Run::Regularizer => "regularizer",
            Run::Preset(p) => p.name(),
        }
    }
}

/// What `bench` measures.
#[derive(Clone, Debug)]
pub struct BenchPlan {
    /// The sizes `generator` was built at (for the report).
    pub sizes: Sizes,
    pub batch: usize,
    /// Timed runs of each measurement (after a warm-up).
    pub runs: usize,
    /// The end-to-end runs.
    pub ends: Vec<Run>,
    /// Whether the presets run with the regularizer.
    pub regularize: bool,
}

/// Time the parts at `plan.batch` (`plan.runs` each) and the chosen end-to-end runs;
/// `progress` hears the name of each measurement as it starts.
pub fn bench(generator: &Generator, plan: &BenchPlan, progress: &mut dyn FnMut(&str)) -> Result<BenchReport> {
    let BenchPlan { sizes, batch, runs, ref ends, regularize } = *plan;
    let device = generator.device().clone();
    let config = GenerationConfig::default();
    let texts = vec![PROMPT; batch];
    let text = generator.embed(&texts)?;
    let mmm = generator.mmm();
    let canvas = generator.lengths().canvas_tokens();
    let padding = padding_mask(&vec![canvas; batch], canvas, &device);
    let all_masked = Tensor::<2, Int>::full([batch, canvas], mmm.mask_id() as i64, &device);
    let embeddings = mmm.embed_ids(all_masked.clone());
    let is_mask = all_masked.equal_elem(mmm.mask_id() as i64);
    let codes = mmm.num_codes();
    let logits = Tensor::<3>::random([batch, canvas, codes], Distribution::Normal(0.0, 1.0), &device);
    let control = demo_control();
    let controls = vec![control.clone(); batch];
    let targets = generator.targets(&controls, FRAMES);
    let first_step = StepInput {
        step: 0,
        embeddings: &embeddings,
        padding: &padding,
        is_mask: &is_mask,
        previous_logits: None,
        text: &text,
        cond_scale: config.cond_scale,
    };
    let later_step = StepInput { step: 1, previous_logits: Some(&logits), ..first_step };
    let mut parts = Vec::new();
    let mut part = |name: &str, f: &mut dyn FnMut() -> Result<()>| -> Result<()> {
        progress(name);
        parts.push((name.to_string(), time(runs, f)?));
        Ok(())
    };
    part("text_encoding", &mut || generator.embed(&texts).map(sync))?;
    part("masked_transformer_pass", &mut || {
        sync(mmm.guided_logits(&first_step));
        Ok(())
    })?;
    if let Some(regularized) = generator.regularized(&targets) {
        // Steps after the first decode the previous logits for the control signal: included.
        part("masked_transformer_pass_with_regularizer", &mut || {
            sync(regularized.guided_logits(&later_step));
            Ok(())
        })?;
    }
    if let Some(residual) = generator.residual() {
        let code_dim = embeddings.dims()[2];
        let history = Tensor::<3>::random([batch, canvas, code_dim], Distribution::Normal(0.0, 1.0), &device);
        part("residual_transformer_pass", &mut || {
            sync(residual.forward_guided(history.clone(), 1, text.clone(), padding.clone(), config.res_cond_scale));
            Ok(())
        })?;
    }
    // The transformers' code embeddings live in the tokenizer's code space.
    let code_dim = embeddings.dims()[2];
    let latent = Tensor::<3>::random([batch, canvas, code_dim], Distribution::Normal(0.0, 1.0), &device);
    part("decoder_forward", &mut || {
        sync(generator.decode().joints(latent.clone()));
        Ok(())
    })?;
    let objective = Objective {
        targets: targets.clone(),
        obstacles: vec![vec![]; batch],
        floor: vec![false; batch],
        weights: vec![Weights::default(); batch],
        lengths: vec![FRAMES; batch],
    };
    // One iteration (decoder forward, loss, backward to the latent, AdamW step; or one
    // L-BFGS pass, the same with the host-side step): the stage with ten iterations less the
    // median stage with none (which still decodes and scores its result once), divided by ten.
    const ITERATIONS: usize = 10;
    let (start, objective) = (&latent, &objective);
    let lo = |config: OptimizationConfig| {
        move || -> Result<()> {
            sync(optimize_latent(generator.decode(), start.clone(), objective, &config, &mut |_| {}).0);
            Ok(())
        }
    };
    for (name, lbfgs) in [("logits_optimization_iteration", None), ("lbfgs_pass", Some(LbfgsSettings::default()))] {
        progress(name);
        let stage = |iterations: usize| OptimizationConfig { final_iters: iterations, tolerance: None, lbfgs, ..OptimizationConfig::off() };
        let empty = time(runs, lo(stage(0)))?;
        let full = time(runs, lo(stage(ITERATIONS)))?;
        let per = |t: f64| ((t - empty.median) / ITERATIONS as f64).max(0.0);
        parts.push((name.to_string(), Timing { median: per(full.median), min: per(full.min), max: per(full.max), runs: full.runs }));
    }
    let requests: Vec<Request> = (0..batch).map(|k| Request { text: PROMPT.into(), frames: FRAMES, seed: k as u64 }).collect();
    let mut presets = Vec::new();
    for run in ends {
        progress(run.name());
        let optimization = match run {
            Run::Base | Run::Regularizer => OptimizationConfig::off(),
            Run::Preset(p) => OptimizationConfig { tolerance: None, ..OptimizationConfig::preset(*p) },
        };
        let timing = time(runs, || match run {
            Run::Base => generator.generate(&requests, &config).map(|_| ()),
            // The `regularizer` run is the regularizer whatever the presets do.
            _ => {
                let regularized = regularize || *run == Run::Regularizer;
                generator.generate_controlled(&requests, &controls, &config, regularized, &optimization, &mut |_| {}).map(|_| ())
            }
        })?;
        presets.push((run.name().to_string(), timing));
    }
    Ok(BenchReport { sizes, batch, regularized_presets: regularize, parts, presets })
}
