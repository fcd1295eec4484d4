use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use maskcontrol_data::humanml3d::{write_features, write_joints, FPS};
use maskcontrol_data::viewer;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::{recover_from_ric, JOINT_NAMES};
use maskcontrol_pipeline::control_file::ControlInput;
use maskcontrol_pipeline::{Generator, Request};

use crate::backend::{self, Backend};

#[derive(Args)]
pub struct GenerateArgs {
    /// Model folder (tokenizer, masked and residual transformers) [default:
    /// $MASKCONTROL_HOME/models/cpu, MASKCONTROL_HOME defaulting to the repository this was built from].
    #[arg(long)]
    model: Option<PathBuf>,
    /// What the person does [default: the control file's text].
    #[arg(long, conflicts_with = "prompts", required_unless_present_any = ["prompts", "control"])]
    text: Option<String>,
    /// Length in frames at 20 fps (40..196, a multiple of 4; others are rounded) [default: the
    /// control file's length, else 120].
    #[arg(long)]
    length: Option<usize>,
    /// A file of `caption#length` lines (a batch of prompts).
    #[arg(long, conflicts_with = "control")]
    prompts: Option<PathBuf>,
    /// Joint targets: a control file (.json, see README "Control files") or a dense
    /// `[frames, 22, 3]` .npy with NaN for "not controlled". The model folder's Logits
    /// Regularizer steers the motion towards them.
    #[arg(long)]
    control: Option<PathBuf>,
    /// With --control: generate without the Logits Regularizer (text only; for comparison).
    #[arg(long, requires = "control")]
    no_regularizer: bool,
    /// Motions per prompt.
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    /// Seed of each prompt's first motion; repeat r uses seed + r. A motion depends only on its
    /// text, length and seed, not on the other prompts of the run.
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
    /// Keep only the top (1 - ratio) of the codes before sampling [default: none for soft,
    /// 0.9 for ids].
    #[arg(long)]
    topk: Option<f64>,
    /// `soft`: MaskControl's sampler (Gumbel-softmax soft embeddings, decode from the logits,
    /// argmax residual layers); `ids`: MoMask's (ids drawn from the top-k softmax at the
    /// temperature, decode from ids, residual layers drawn from their top-k).
    #[arg(long, default_value = "soft")]
    sampling: String,
    /// Soft sampling without Gumbel noise on the logits.
    #[arg(long)]
    no_gumbel: bool,
    /// Sentence encoder folder [default: $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    /// Output folder: joints.npy, features.npy and motion.html per motion.
    #[arg(long)]
    out: PathBuf,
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
    let model = super::model_dir(a.model.clone())?;
    let control = a.control.as_deref().map(ControlInput::read).transpose()?;
    let control_text = control.as_ref().and_then(|c| c.text.clone());
    let length = a.length.or(control.as_ref().and_then(|c| c.length)).unwrap_or(120);
    let prompts = match (a.text.clone().or(control_text), &a.prompts) {
        (Some(t), _) if !t.trim().is_empty() => vec![(t.trim().to_string(), length)],
        (Some(_), _) => bail!("--text must not be empty"),
        (None, Some(p)) => read_prompts(p)?,
        (None, None) => bail!("give --text or --prompts (or a control file with a \"text\")"),
    };
    if a.repeats == 0 || a.steps == 0 {
        bail!("--repeats and --steps must be at least 1");
    }
    let config = match a.sampling.as_str() {
        "soft" => GenerationConfig { topk_ratio: a.topk, gumbel: !a.no_gumbel, ..GenerationConfig::default() },
        "ids" => GenerationConfig { topk_ratio: Some(a.topk.unwrap_or(0.9)), ..GenerationConfig::momask() },
        other => bail!("--sampling must be soft or ids, not '{other}'"),
    };
    let config = GenerationConfig { steps: a.steps, cond_scale: a.cfg, res_cond_scale: a.res_cfg, temperature: a.temperature, ..config };
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let encoder = super::text_encoder_dir(a.text_encoder.clone())?;
    let start = std::time::Instant::now();
    let generator = Generator::load(&model, &encoder, &device)?;
    let lengths = generator.lengths();
    let mut requests = Vec::with_capacity(prompts.len() * a.repeats);
    for (caption, frames) in &prompts {
        let legal = lengths.nearest(*frames);
        if legal != *frames {
            eprintln!(
                "warning: length {frames} for \"{caption}\" rounded to {legal} frames ({}..{}, a multiple of {})",
                lengths.min_frames, lengths.max_frames, lengths.multiple
            );
        }
        requests.extend((0..a.repeats as u64).map(|r| Request { text: caption.clone(), frames: legal, seed: a.seed + r }));
    }
    let (motions, offset) = match &control {
        None => (generator.generate(&requests, &config)?, [0.0; 3]),
        Some(c) => {
            let origin = a.control.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
            c.check_length(requests[0].frames, &origin)?;
            warn_about_control(&generator, c, a.no_regularizer);
            let offset = c.start_offset();
            let shifted = vec![c.shifted(offset); requests.len()];
            (generator.generate_controlled(&requests, &shifted, &config, !a.no_regularizer)?, offset)
        }
    };
    let single = motions.len() == 1;
    for (i, (features, request)) in motions.iter().zip(&requests).enumerate() {
        let dir = if single { a.out.clone() } else { a.out.join(format!("{:03}-{}", i / a.repeats, i % a.repeats)) };
        let mut joints = recover_from_ric(features);
        // Back into the control file's frame (features are always in the canonical one).
        for pose in &mut joints.frames {
            for p in pose.iter_mut() {
                for (v, o) in p.iter_mut().zip(offset) {
                    *v += o as f64;
                }
            }
        }
        write_features(&dir.join("features.npy"), features)?;
        write_joints(&dir.join("joints.npy"), &joints)?;
        let markers: Vec<viewer::Marker> = control
            .iter()
            .flat_map(|c| &c.targets)
            .map(|t| viewer::Marker { frame: Some(t.frame), position: t.position.map(|v| v as f64) })
            .collect();
        viewer::write(&dir.join("motion.html"), &joints, &request.text, FPS, &markers)?;
        maskcontrol_data::fsutil::write_text_atomic(&dir.join("prompt.txt"), &format!("{}#{}\n", request.text, features.len()))?;
        if let Some(c) = &control {
            maskcontrol_data::fsutil::write_text_atomic(&dir.join("control.json"), &c.to_json())?;
            let (mean, worst) = control_error(c, &joints);
            eprintln!(
                "{}: control error over {} targets: mean {:.1} cm, worst {:.1} cm",
                dir.display(),
                c.targets.len(),
                mean * 100.0,
                worst * 100.0
            );
        }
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

/// Say what the regularizer will not do for this control input.
fn warn_about_control(generator: &Generator, control: &ControlInput, off: bool) {
    match generator.regularizer_joints() {
        _ if off => eprintln!("note: --no-regularizer: the targets are drawn but not followed"),
        None => eprintln!("warning: the model folder has no Logits Regularizer: the motion follows the text only; the targets are drawn"),
        Some(joints) => {
            let ignored: std::collections::BTreeSet<&str> =
                control.targets.iter().filter(|t| !joints.contains(&t.joint)).map(|t| JOINT_NAMES[t.joint]).collect();
            if !ignored.is_empty() {
                let known: Vec<&str> = joints.iter().map(|j| JOINT_NAMES[*j]).collect();
                eprintln!(
                    "warning: the regularizer controls {} only; the targets on {} are drawn but not steered",
                    known.join(", "),
                    ignored.into_iter().collect::<Vec<_>>().join(", ")
                );
            }
        }
    }
}

/// Mean and largest distance (metres) between the targets and the motion's joints.
fn control_error(control: &ControlInput, joints: &maskcontrol_motion::Joints) -> (f64, f64) {
    let d: Vec<f64> = control
        .targets
        .iter()
        .filter(|t| t.frame < joints.frames.len())
        .map(|t| {
            let p = joints.frames[t.frame][t.joint];
            (0..3).map(|a| (p[a] - t.position[a] as f64).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    if d.is_empty() {
        return (0.0, 0.0);
    }
    (d.iter().sum::<f64>() / d.len() as f64, d.iter().cloned().fold(0.0, f64::max))
}
