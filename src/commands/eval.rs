use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use maskcontrol_data::humanml3d::Dataset;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_pipeline::{text_checks, Generator};

use crate::backend::{self, Backend};
use crate::commands::vq::SplitArg;

#[derive(Subcommand)]
pub enum Eval {
    /// Physical checks of text-following on captions of a split: walking moves the pelvis more
    /// than 1 m, waving / raising hands less than 0.3 m, a raised hand ends 0.2 m above the other.
    TextChecks {
        /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
        #[arg(long)]
        model: Option<PathBuf>,
        /// HumanML3D-layout dataset with Bandai-Namco clip names.
        #[arg(long)]
        data: PathBuf,
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
        /// Prompts per kind (walk, wave, raise right hand, raise left hand).
        #[arg(long, default_value_t = 5)]
        per_category: usize,
        /// Seeds per prompt.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[arg(long)]
        text_encoder: Option<PathBuf>,
        /// Write the full report as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

pub fn run(cmd: Eval, backend: Option<Backend>) -> Result<()> {
    let Eval::TextChecks { model, data, split, per_category, seeds, text_encoder, json } = cmd;
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let model = super::model_dir(model)?;
    let dataset = Dataset::open(&data)?;
    let encoder = super::text_encoder_dir(text_encoder)?;
    let generator = Generator::load(&model, &encoder, &device)?;
    let cases = text_checks::select(&dataset, split.into(), per_category, generator.lengths())?;
    if cases.is_empty() {
        anyhow::bail!("{}: no walk / wave / raise-hand clips in that split", data.display());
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
    if let Some(path) = json {
        maskcontrol_data::fsutil::write_text_atomic(&path, &serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}
