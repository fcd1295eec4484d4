//! `maskcontrol bench`: generation and its parts timed at a model size with random weights.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use maskcontrol_control::Preset;
use maskcontrol_harness::bench::{self, Run, Sizes, Timing};
use maskcontrol_pipeline::text::TextEncoder;

use crate::backend::{self, Backend};

#[derive(Args)]
pub struct BenchArgs {
    #[arg(long, value_enum, default_value_t = Sizes::Paper)]
    sizes: Sizes,
    /// Requests generated together (the official figures are at batch 1).
    #[arg(long, default_value_t = 1)]
    batch: usize,
    /// End-to-end runs to time, comma-separated: base, regularizer and any preset (fast,
    /// balanced, medium, accurate, paper-fast, paper-medium, paper-accurate); `none` for the parts only.
    #[arg(long, default_value = "base,regularizer,fast,balanced,paper-fast,paper-medium,paper-accurate", value_delimiter = ',')]
    presets: Vec<String>,
    /// Run the presets without the Logits Regularizer (as with a model folder that has none,
    /// like `models/cpu`); the `regularizer` run keeps it.
    #[arg(long)]
    no_regularizer: bool,
    /// Timed runs of each measurement (after one untimed warm-up); the median is reported.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Sentence encoder folder [default: $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    /// Write the figures as JSON: `presets` maps each run to {seconds, min, max}, `parts` each
    /// part to {ms, min_ms, max_ms}.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn runs(names: &[String]) -> Result<Vec<Run>> {
    names
        .iter()
        .map(|n| n.trim())
        .filter(|n| !matches!(*n, "" | "none"))
        .map(|n| match n {
            "base" => Ok(Run::Base),
            "regularizer" => Ok(Run::Regularizer),
            other => Preset::from_name(other).map(Run::Preset).ok_or_else(|| {
                let presets: Vec<&str> = Preset::OPTIMIZING.iter().map(|p| p.name()).collect();
                anyhow::anyhow!("--presets: unknown run '{other}' (base, regularizer, {}, none)", presets.join(", "))
            }),
        })
        .collect()
}

/// The process's peak resident memory (MB), where the system says (Linux).
fn peak_memory_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub fn run(a: BenchArgs, backend: Option<Backend>) -> Result<()> {
    anyhow::ensure!(a.batch >= 1 && a.runs >= 1, "--batch and --runs must be at least 1");
    let ends = runs(&a.presets)?;
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let encoder = TextEncoder::load(&super::text_encoder_dir(a.text_encoder.clone())?, &device)?;
    let sizes = a.sizes;
    let generator = bench::random_generator(sizes, encoder, &device);
    let spinner = indicatif::ProgressBar::new_spinner();
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    let plan = bench::BenchPlan { sizes, batch: a.batch, runs: a.runs, ends, regularize: !a.no_regularizer };
    let report = bench::bench(&generator, &plan, &mut |what| spinner.set_message(format!("timing {what}")))?;
    spinner.finish_and_clear();
    let peak = peak_memory_mb();
    println!("{:?} sizes, random weights, batch {}, {} timed runs each (median, min - max)", sizes, a.batch, a.runs);
    let line = |name: &str, t: &Timing, scale: f64, unit: &str| {
        println!("  {name:<42} {:>10.2} {unit}   ({:.2} - {:.2})", t.median * scale, t.min * scale, t.max * scale)
    };
    println!("parts:");
    for (name, t) in &report.parts {
        line(name, t, 1000.0, "ms");
    }
    let with = if report.regularized_presets { "with" } else { "without" };
    println!("end to end (196 frames, pelvis and left wrist at every frame; presets {with} the regularizer):");
    for (name, t) in &report.presets {
        line(name, t, 1.0, "s");
    }
    if let Some(mb) = peak {
        println!("peak memory: {mb:.0} MB");
    }
    if let Some(path) = &a.json {
        let parts: serde_json::Map<String, serde_json::Value> = report
            .parts
            .iter()
            .map(|(n, t)| {
                (n.clone(), serde_json::json!({ "ms": t.median * 1e3, "min_ms": t.min * 1e3, "max_ms": t.max * 1e3, "runs": t.runs }))
            })
            .collect();
        let presets: serde_json::Map<String, serde_json::Value> = report
            .presets
            .iter()
            .map(|(n, t)| (n.clone(), serde_json::json!({ "seconds": t.median, "min": t.min, "max": t.max, "runs": t.runs })))
            .collect();
        let json = serde_json::json!({
            "sizes": report.sizes, "batch": report.batch, "weights": "random", "regularized_presets": report.regularized_presets,
            "threads": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            "parts": parts, "presets": presets, "peak_memory_mb": peak,
        });
        maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(&json)?)?;
    }
    Ok(())
}
