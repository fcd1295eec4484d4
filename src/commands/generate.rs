use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use maskcontrol_data::humanml3d::{write_features, write_joints, FPS};
use maskcontrol_data::viewer;
use maskcontrol_mmm::generate::{GenerationConfig, Sampling};
use maskcontrol_motion::recover_from_ric;
use maskcontrol_train::generation::Generator;

use crate::backend::{self, Backend};

/// The model folder used when `--model` is not given.
pub const DEFAULT_MODEL: &str = "models/cpu";

#[derive(Args)]
pub struct GenerateArgs {
    /// Model folder (tokenizer, masked and residual transformers) [default: models/cpu].
    #[arg(long)]
    model: Option<PathBuf>,
    /// What the person does.
    #[arg(long, conflicts_with = "prompts", required_unless_present = "prompts")]
    text: Option<String>,
    /// Length in frames at 20 fps (40..196, a multiple of 4; others are rounded).
    #[arg(long, default_value_t = 120)]
    length: usize,
    /// A file of `caption#length` lines (a batch of prompts).
    #[arg(long)]
    prompts: Option<PathBuf>,
    /// Motions per prompt.
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    #[arg(long, default_value_t = 10107)]
    seed: u64,
    /// Unmasking steps.
    #[arg(long, default_value_t = 10)]
    steps: usize,
    /// Classifier-free guidance scale of the base layer.
    #[arg(long, default_value_t = 4.0)]
    cfg: f64,
    /// Classifier-free guidance scale of the residual layers.
    #[arg(long, default_value_t = 5.0)]
    res_cfg: f64,
    #[arg(long, default_value_t = 1.0)]
    temperature: f64,
    /// Keep only the top (1 - ratio) of the codes before sampling (MoMask: 0.9).
    #[arg(long)]
    topk: Option<f64>,
    /// `soft` (MaskControl: soft embeddings, decode logits) or `ids` (MoMask: hard ids).
    #[arg(long, default_value = "soft")]
    sampling: String,
    /// No Gumbel noise in sampling.
    #[arg(long)]
    no_gumbel: bool,
    /// Sentence encoder folder [default: data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    /// Output folder: joints.npy, features.npy and motion.html per motion.
    #[arg(long)]
    out: PathBuf,
}

/// A length the models take: a multiple of 4 in 40..=196.
pub fn legal_length(frames: usize) -> usize {
    (((frames + 2) / 4) * 4).clamp(40, 196)
}

fn read_prompts(path: &Path) -> Result<Vec<(String, usize)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let mut prompts = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let (caption, length) =
            line.rsplit_once('#').with_context(|| format!("{} line {}: expected 'caption#length'", path.display(), i + 1))?;
        let length: usize = length
            .trim()
            .parse()
            .with_context(|| format!("{} line {}: '{}' is not a length in frames", path.display(), i + 1, length.trim()))?;
        if caption.trim().is_empty() {
            bail!("{} line {}: empty caption", path.display(), i + 1);
        }
        prompts.push((caption.trim().to_string(), length));
    }
    if prompts.is_empty() {
        bail!("{}: no prompts", path.display());
    }
    Ok(prompts)
}

pub fn run(a: GenerateArgs, backend: Option<Backend>) -> Result<()> {
    let model = a.model.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_MODEL));
    if !model.join("manifest.json").is_file() {
        bail!("{}: no model folder there (train one, see README, or pass --model)", model.display());
    }
    let mut prompts = match (&a.text, &a.prompts) {
        (Some(t), _) if !t.trim().is_empty() => vec![(t.trim().to_string(), a.length)],
        (Some(_), _) => bail!("--text must not be empty"),
        (None, Some(p)) => read_prompts(p)?,
        (None, None) => bail!("give --text or --prompts"),
    };
    for (caption, frames) in prompts.iter_mut() {
        let legal = legal_length(*frames);
        if legal != *frames {
            eprintln!("warning: length {frames} for \"{caption}\" rounded to {legal} frames (40..196, a multiple of 4)");
            *frames = legal;
        }
    }
    if a.repeats == 0 || a.steps == 0 {
        bail!("--repeats and --steps must be at least 1");
    }
    let sampling = match a.sampling.as_str() {
        "soft" => Sampling::SoftEmbedding,
        "ids" => Sampling::Ids,
        other => bail!("--sampling must be soft or ids, not '{other}'"),
    };
    let config = GenerationConfig {
        steps: a.steps,
        cond_scale: a.cfg,
        res_cond_scale: a.res_cfg,
        temperature: a.temperature,
        topk_ratio: a.topk,
        gumbel: !a.no_gumbel,
        sampling,
    };
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let encoder = super::text_encoder_dir(a.text_encoder.clone())?;
    let start = std::time::Instant::now();
    let generator = Generator::load(&model, &encoder, &device)?;
    let batch: Vec<(String, usize)> = prompts.iter().flat_map(|p| std::iter::repeat_n(p.clone(), a.repeats)).collect();
    let motions = generator.generate(&batch, &config, a.seed)?;
    let single = motions.len() == 1;
    for (i, (features, (caption, _))) in motions.iter().zip(&batch).enumerate() {
        let dir = if single { a.out.clone() } else { a.out.join(format!("{:03}-{}", i / a.repeats, i % a.repeats)) };
        let joints = recover_from_ric(features);
        write_features(&dir.join("features.npy"), features)?;
        write_joints(&dir.join("joints.npy"), &joints)?;
        viewer::write(&dir.join("motion.html"), &joints, caption, FPS, &[])?;
        maskcontrol_data::fsutil::write_text_atomic(&dir.join("prompt.txt"), &format!("{caption}#{}\n", features.len()))?;
    }
    println!(
        "{} motion(s) in {:.1} s -> {} (open {} in a browser)",
        motions.len(),
        start.elapsed().as_secs_f64(),
        a.out.display(),
        if single { a.out.join("motion.html").display().to_string() } else { a.out.join("000-0/motion.html").display().to_string() }
    );
    Ok(())
}
