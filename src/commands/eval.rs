use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use maskcontrol_data::humanml3d::Dataset;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_pipeline::{text_checks, Generator};

use crate::backend::{self, Backend};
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
    /// Control error against real motions' joints (the clips' own ground truth as targets), with
    /// and without the Logits Regularizer, on the same clips and seeds.
    Control {
        #[command(flatten)]
        io: EvalIo,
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
        /// `soft` (MaskControl's sampler) or `ids` (MoMask's).
        #[arg(long, default_value = "soft")]
        sampling: String,
    },
}

pub fn run(cmd: Eval, backend: Option<Backend>) -> Result<()> {
    match cmd {
        Eval::TextChecks { io, split, per_category, seeds } => text_checks(io, split, per_category, seeds, backend),
        Eval::Control { io, split, clips, protocol, seed } => control(io, split, clips, &protocol, seed, backend),
        Eval::WalkSpeed { io, split, seeds, cfg, temperature, sampling } => {
            let config = match sampling.as_str() {
                "soft" => GenerationConfig::default(),
                "ids" => GenerationConfig::momask(),
                other => anyhow::bail!("--sampling must be soft or ids, not '{other}'"),
            };
            let config = GenerationConfig { cond_scale: cfg, temperature, ..config };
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

fn control(io: EvalIo, split: SplitArg, clips: usize, protocol: &str, seed: u64, backend: Option<Backend>) -> Result<()> {
    use maskcontrol_pipeline::control_eval::{self, Protocol};
    let protocols = match protocol {
        "pelvis" => vec![Protocol::Pelvis],
        "random-joint" => vec![Protocol::RandomJoint],
        "cross" => vec![Protocol::Cross],
        "all" => vec![Protocol::Pelvis, Protocol::RandomJoint, Protocol::Cross],
        other => anyhow::bail!("--protocol must be pelvis, random-joint, cross or all, not '{other}'"),
    };
    let (model, dataset, generator) = load(&io, backend)?;
    if generator.regularizer_joints().is_none() {
        anyhow::bail!("{}: the model folder has no Logits Regularizer to evaluate", model.display());
    }
    let mut reports = Vec::new();
    println!("{:<13} {:>6} {:>22} {:>22}", "protocol", "clips", "regularizer: err / >50cm", "base: err / >50cm");
    for p in protocols {
        let cases = control_eval::cases(&dataset, split.into(), clips, p, seed, &generator)?;
        let report = control_eval::run(&generator, p, cases, seed, &GenerationConfig::default())?;
        let (r, b) = (&report.regularized_summary, &report.base_summary);
        println!(
            "{:<13} {:>6} {:>12.3} m / {:>4.1}% {:>12.3} m / {:>4.1}%",
            format!("{p:?}"),
            report.cases.len(),
            r.control_error,
            r.missed_50cm * 100.0,
            b.control_error,
            b.missed_50cm * 100.0
        );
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
