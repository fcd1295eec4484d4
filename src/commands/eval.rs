use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use maskcontrol_data::humanml3d::Dataset;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_pipeline::{text_checks, Generator};

use crate::backend::{self, Backend};
use crate::commands::sampling::{planned_iterations, OptimizationArgs, SamplingArg};
use crate::commands::vq::SplitArg;

/// What every evaluation reads and writes.
#[derive(Args)]
pub struct EvalIo {
    /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
    #[arg(long)]
    model: Option<PathBuf>,
    /// HumanML3D-layout dataset (Bandai-Namco clip names for text-checks and walk-speed).
    #[arg(long)]
    data: PathBuf,
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    /// Write the full report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum Eval {
    /// Physical checks of text-following on captions of a split: walking moves the pelvis more
    /// than 1 m, waving / raising hands less than 0.3 m, a raised hand ends 0.2 m above the other.
    TextChecks {
        #[command(flatten)]
        io: EvalIo,
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
        /// Prompts per kind (walk, wave, raise right hand, raise left hand).
        #[arg(long, default_value_t = 5)]
        per_category: usize,
        /// Seeds per prompt.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
    },
    /// Control error against real motions' joints (the clips' own ground truth as targets): the
    /// model's control (its Logits Regularizer and Logits Optimization as --preset says) and the
    /// base alone, on the same clips and seeds.
    Control {
        #[command(flatten)]
        io: EvalIo,
        #[command(flatten)]
        optimization: OptimizationArgs,
        /// Skip the base-alone reference row.
        #[arg(long)]
        no_base: bool,
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
        /// Clips per protocol, spread over the split.
        #[arg(long, default_value_t = 200)]
        clips: usize,
        /// `pelvis`, `random-joint`, `cross`, or `all`.
        #[arg(long, default_value = "all")]
        protocol: String,
        /// Seed of the target draws; clip k is generated with seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Median pelvis speed of generated walks against the ground-truth walks of the same
    /// captions (every straight-walk clip of the split, its first caption, its length).
    WalkSpeed {
        #[command(flatten)]
        io: EvalIo,
        #[arg(long, value_enum, default_value_t = SplitArg::Val)]
        split: SplitArg,
        /// Seeds per caption (100, 101, ...).
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        /// Classifier-free guidance scale of the base layer.
        #[arg(long, default_value_t = 4.0)]
        cfg: f64,
        /// Softmax temperature of the base layer's sampling and decoding.
        #[arg(long, default_value_t = 1.0)]
        temperature: f64,
        #[arg(long, value_enum, default_value_t = SamplingArg::Soft)]
        sampling: SamplingArg,
    },
}

pub fn run(cmd: Eval, backend: Option<Backend>) -> Result<()> {
    match cmd {
        Eval::TextChecks { io, split, per_category, seeds } => text_checks(io, split, per_category, seeds, backend),
        Eval::Control { io, optimization, no_base, split, clips, protocol, seed } => {
            control(io, &optimization, !no_base, split, clips, &protocol, seed, backend)
        }
        Eval::WalkSpeed { io, split, seeds, cfg, temperature, sampling } => {
            let config = GenerationConfig { cond_scale: cfg, temperature, ..sampling.config() };
            walk_speed(io, split, seeds, config, backend)
        }
    }
}

/// The model folder, the dataset and a generator on the chosen backend.
fn load(io: &EvalIo, backend: Option<Backend>) -> Result<(PathBuf, Dataset, Generator)> {
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let model = super::model_dir(io.model.clone())?;
    let dataset = Dataset::open(&io.data)?;
    let generator = Generator::load(&model, &super::text_encoder_dir(io.text_encoder.clone())?, &device)?;
    Ok((model, dataset, generator))
}

/// The full report as JSON, when asked for.
fn write_json<T: serde::Serialize>(io: &EvalIo, report: &T) -> Result<()> {
    if let Some(path) = &io.json {
        maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(report)?)?;
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn control(
    io: EvalIo,
    optimization: &OptimizationArgs,
    with_base: bool,
    split: SplitArg,
    clips: usize,
    protocol: &str,
    seed: u64,
    backend: Option<Backend>,
) -> Result<()> {
    use maskcontrol_pipeline::control_eval::{self, Protocol};
    let protocols = match protocol {
        "pelvis" => vec![Protocol::Pelvis],
        "random-joint" => vec![Protocol::RandomJoint],
        "cross" => vec![Protocol::Cross],
        "all" => vec![Protocol::Pelvis, Protocol::RandomJoint, Protocol::Cross],
        other => anyhow::bail!("--protocol must be pelvis, random-joint, cross or all, not '{other}'"),
    };
    let config = optimization.config()?;
    let (model, dataset, generator) = load(&io, backend)?;
    if generator.regularizer_joints().is_none() && config.is_off() {
        anyhow::bail!("{}: the model folder has no Logits Regularizer and --preset is off: nothing to evaluate", model.display());
    }
    let control_name = match (generator.regularizer_joints().is_some(), config.is_off()) {
        (true, true) => "regularizer".to_string(),
        (true, false) => format!("regularizer + {}", optimization.name()),
        (false, _) => optimization.name().to_string(),
    };
    let mut reports = Vec::new();
    println!(
        "{:<13} {:>5}  {:<24} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "protocol", "clips", "row", "avg err", "traj 50", "loc 50", "max err", "skating", "s/sample"
    );
    for p in protocols {
        let cases = control_eval::cases(&dataset, split.into(), clips, p, seed, &generator)?;
        let runs = cases.len().div_ceil(32) as u64;
        let bar = super::progress_bar(runs * planned_iterations(&config, GenerationConfig::default().steps), "optimisation iterations");
        let report = control_eval::run(&generator, p, cases, seed, &GenerationConfig::default(), &config, with_base, &mut |n| bar.inc(n))?;
        bar.finish_and_clear();
        let row = |name: &str, s: &control_eval::Summary| {
            println!(
                "{:<13} {:>5}  {:<24} {:>8.3}m {:>9.3} {:>9.3} {:>8.3}m {:>9.3} {:>8.2}",
                format!("{p:?}"),
                report.cases.len(),
                name,
                s.avg_err_m,
                s.traj_err_50cm,
                s.loc_err_50cm,
                s.max_err_m,
                s.foot_skating_ratio,
                s.seconds_per_sample
            )
        };
        row(&control_name, &report.controlled_summary);
        if let Some(b) = &report.base_summary {
            row("base", b);
        }
        reports.push(report);
    }
    write_json(&io, &reports)
}

fn walk_speed(io: EvalIo, split: SplitArg, seeds: u64, config: GenerationConfig, backend: Option<Backend>) -> Result<()> {
    let (_, dataset, generator) = load(&io, backend)?;
    let seeds: Vec<u64> = (0..seeds).map(|s| 100 + s).collect();
    let report = text_checks::walk_speeds(&generator, &dataset, split.into(), &seeds, &config)?;
    if report.results.is_empty() {
        anyhow::bail!("{}: no straight-walk clips in that split", io.data.display());
    }
    println!("{:<48} {:>6} {:>8} {:>10}", "caption", "frames", "truth", "generated");
    for r in &report.results {
        let caption: String = r.caption.chars().take(48).collect();
        let g: Vec<String> = r.generated.iter().map(|v| format!("{v:.2}")).collect();
        println!("{caption:<48} {:>6} {:>8.2} {:>10}", r.frames, r.truth, g.join(" "));
    }
    println!(
        "median pelvis speed: generated {:.3} m/s, ground truth {:.3} m/s, ratio {:.3} ({} clips x {} seeds)",
        report.generated_median,
        report.truth_median,
        report.ratio,
        report.results.len(),
        seeds.len()
    );
    write_json(&io, &report)
}

fn text_checks(io: EvalIo, split: SplitArg, per_category: usize, seeds: u64, backend: Option<Backend>) -> Result<()> {
    let (_, dataset, generator) = load(&io, backend)?;
    let cases = text_checks::select(&dataset, split.into(), per_category, generator.lengths())?;
    if cases.is_empty() {
        anyhow::bail!("{}: no walk / wave / raise-hand clips in that split", io.data.display());
    }
    let seeds: Vec<u64> = (0..seeds).map(|s| 1000 + s).collect();
    let report = text_checks::run(&generator, &dataset, &cases, &seeds, &GenerationConfig::default())?;
    println!("{:<55} {:>7} {:>10} {:>14}", "caption", "kind", "truth", "generated");
    for r in &report.results {
        let passed = r.generated.iter().filter(|c| c.pass).count();
        let kind = match r.case.expectation {
            maskcontrol_eval::physical::Expectation::Walk => "walk",
            maskcontrol_eval::physical::Expectation::Wave => "stay",
            maskcontrol_eval::physical::Expectation::RaiseHand(maskcontrol_eval::physical::Side::Right) => "raise R",
            maskcontrol_eval::physical::Expectation::RaiseHand(maskcontrol_eval::physical::Side::Left) => "raise L",
        };
        let caption: String = r.case.caption.chars().take(55).collect();
        println!("{caption:<55} {kind:>7} {:>10} {:>11}/{}", if r.ground_truth.pass { "pass" } else { "FAIL" }, passed, r.generated.len());
    }
    println!(
        "pass rate: generated {:.1}% ({} prompts x {} seeds), ground truth {:.1}%",
        report.generated_pass_rate * 100.0,
        report.results.len(),
        seeds.len(),
        report.ground_truth_pass_rate * 100.0
    );
    write_json(&io, &report)
}
