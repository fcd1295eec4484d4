use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use maskcontrol_train::evaluator::{train_evaluator, EvaluatorTrainConfig};
use maskcontrol_train::harness::RunOptions;
use maskcontrol_train::regularizer::{train_regularizer, RegularizerTrainConfig};
use maskcontrol_train::transformers::{train_mmm, train_residual, T2mTrainConfig};
use maskcontrol_train::vq::{self, VqTrainConfig};

use crate::backend::{self, Backend};

#[derive(Subcommand)]
pub enum Train {
    /// Train the RVQ-VAE motion tokenizer.
    Vq(TrainArgs),
    /// Train the masked (base-layer) transformer on a trained tokenizer.
    Mmm(TrainArgs),
    /// Train the residual transformer on a trained tokenizer.
    Residual(TrainArgs),
    /// Train the Logits Regularizer (the control branch) on a frozen tokenizer and base
    /// masked transformer, e.g. configs/cpu/regularizer.toml.
    Regularizer(TrainArgs),
    /// Train the text-motion evaluator (motion and text embeddings for FID, R-precision and
    /// the matching score) on a dataset, e.g. configs/cpu/evaluator.toml.
    Evaluator(TrainArgs),
}

#[derive(Args)]
pub struct TrainArgs {
    /// Training config (TOML), e.g. configs/cpu/vq.toml.
    #[arg(long)]
    config: PathBuf,
    /// Continue the run in the config's [run] out folder from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Stop after this many iterations (writing a checkpoint), e.g. to train in sessions.
    #[arg(long)]
    stop_after: Option<u64>,
    /// Override [run] out.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override [data] dataset.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Override [run] iterations.
    #[arg(long)]
    iterations: Option<u64>,
    /// Override [finetune] from (train vq with a [finetune] config only): the tokenizer the
    /// fine-tune starts from, e.g. the output of the same config's previous run.
    #[arg(long)]
    from: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(cmd: Train, backend: Option<Backend>) -> Result<()> {
    let (kind, a) = match cmd {
        Train::Vq(a) => ("vq", a),
        Train::Mmm(a) => ("mmm", a),
        Train::Residual(a) => ("residual", a),
        Train::Regularizer(a) => ("regularizer", a),
        Train::Evaluator(a) => ("evaluator", a),
    };
    let origin = a.config.display().to_string();
    let mut text = std::fs::read_to_string(&a.config).with_context(|| format!("{origin}: cannot read"))?;
    // Command-line overrides are written into the config text, so that the run folder's copy
    // (and the resume check) sees what was really used.
    let mut table: toml::Table = text.parse().with_context(|| format!("{origin}: invalid TOML"))?;
    let mut set = |section: &str, key: &str, value: toml::Value| {
        let entry = table.entry(section.to_string()).or_insert_with(|| toml::Value::Table(Default::default()));
        if let Some(t) = entry.as_table_mut() {
            t.insert(key.to_string(), value);
        }
    };
    if let Some(out) = &a.out {
        set("run", "out", toml::Value::String(out.to_string_lossy().into_owned()));
    }
    if let Some(d) = &a.dataset {
        set("data", "dataset", toml::Value::String(d.to_string_lossy().into_owned()));
    }
    if let Some(n) = a.iterations {
        set("run", "iterations", toml::Value::Integer(n as i64));
    }
    if let Some(from) = &a.from {
        match table.get_mut("finetune").and_then(|f| f.as_table_mut()) {
            Some(finetune) if kind == "vq" => finetune.insert("from".into(), toml::Value::String(from.to_string_lossy().into_owned())),
            _ => anyhow::bail!("{origin}: --from needs a `train vq` config with a [finetune] section"),
        };
    }
    if a.out.is_some() || a.dataset.is_some() || a.iterations.is_some() || a.from.is_some() {
        text = table.to_string();
    }
    let (run, summary) = match kind {
        "vq" => {
            let config = VqTrainConfig::parse(&text, &origin)?;
            let options = options(backend, config.run.backend.as_deref(), &a)?;
            (config.run.clone(), vq::train(&text, &config, &options)?)
        }
        "regularizer" => {
            let config = RegularizerTrainConfig::parse(&text, &origin)?;
            let options = options(backend, config.run.backend.as_deref(), &a)?;
            (config.run.clone(), train_regularizer(&text, &config, &options)?)
        }
        "evaluator" => {
            let config = EvaluatorTrainConfig::parse(&text, &origin)?;
            let options = options(backend, config.run.backend.as_deref(), &a)?;
            (config.run.clone(), train_evaluator(&text, &config, &options)?)
        }
        _ => {
            let config = T2mTrainConfig::parse(&text, &origin)?;
            let options = options(backend, config.run.backend.as_deref(), &a)?;
            let summary = if kind == "mmm" { train_mmm(&text, &config, &options)? } else { train_residual(&text, &config, &options)? };
            (config.run.clone(), summary)
        }
    };
    println!(
        "trained to iteration {} of {} ({:.1} min in all), last loss {:.4}; model folder: {}",
        summary.iteration,
        run.iterations,
        summary.elapsed_secs / 60.0,
        summary.last_loss,
        run.out.display()
    );
    if let Some(v) = summary.validation {
        println!("last validation: {v}");
    }
    Ok(())
}

fn options(flag: Option<Backend>, configured: Option<&str>, a: &TrainArgs) -> Result<RunOptions> {
    let backend = flag.map(Ok).unwrap_or_else(|| backend::parse(configured.unwrap_or("cpu")))?;
    let device = backend::device(backend)?.autodiff();
    Ok(RunOptions { device, resume: a.resume, stop_after: a.stop_after, progress: !a.quiet })
}
