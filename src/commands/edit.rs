//! `maskcontrol edit`: regenerate the frames or body parts of a motion that are not kept.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use maskcontrol_data::fsutil::write_text_atomic;
use maskcontrol_data::humanml3d::{read_joints, write_features, write_joints, FPS};
use maskcontrol_data::viewer;
use maskcontrol_metrics::realism::max_joint_speed;
use maskcontrol_motion::features_in_place;
use maskcontrol_pipeline::edit::{edit_request, kept_error, restore, Keep};
use maskcontrol_pipeline::Generator;

use crate::backend::{self, Backend};
use crate::commands::generate::print_realism;
use crate::commands::sampling::{OptimizationArgs, SamplerArgs};

#[derive(Args)]
pub struct EditArgs {
    /// The motion to edit: joints `[frames, 22, 3]` (.npy, as `generate` writes them).
    #[arg(long)]
    motion: PathBuf,
    /// Frames to keep as they are, `START:END` spans (end excluded), comma-separated: the
    /// others are regenerated (temporal inpainting), e.g. `0:60,140:196`.
    #[arg(long, default_value = "", required_unless_present = "keep_joints")]
    keep: String,
    /// Body parts to keep at every frame (left_arm, right_arm, legs, head, spine;
    /// comma-separated): the others are regenerated, e.g. `legs` for new arms over kept legs.
    #[arg(long, default_value = "")]
    keep_joints: String,
    /// What the regenerated frames and parts do.
    #[arg(long)]
    text: String,
    /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
    #[arg(long)]
    model: Option<PathBuf>,
    /// Sentence encoder folder [default: $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    #[arg(long, default_value_t = 10107)]
    seed: u64,
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Logits Optimization holds the kept joints (`accurate`: within 1 mm).
    #[command(flatten)]
    optimization: OptimizationArgs,
    /// Output folder: joints.npy, features.npy, motion.html, report.json.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: EditArgs, backend: Option<Backend>) -> Result<()> {
    if a.text.trim().is_empty() {
        bail!("--text must not be empty");
    }
    let keep = Keep { frames: Keep::parse_frames(&a.keep)?, parts: Keep::parse_parts(&a.keep_joints)? };
    let motion = read_joints(&a.motion)?;
    let origin = a.motion.display().to_string();
    let request = edit_request(&motion, &keep, a.text.trim(), a.seed, &origin)?;
    let config = a.sampler.config()?;
    let optimization = a.optimization.config()?;
    if optimization.is_off() {
        bail!("--preset off: only Logits Optimization holds the kept frames; choose another preset");
    }
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let generator = Generator::load(&super::model_dir(a.model.clone())?, &super::text_encoder_dir(a.text_encoder.clone())?, &device)?;
    let start = std::time::Instant::now();
    let windows = maskcontrol_pipeline::long::plan_windows(motion.len(), &[], &generator.lengths(), maskcontrol_pipeline::long::OVERLAP);
    let bar = super::progress_bar(windows.len() as u64 * optimization.planned_iterations(config.steps), "optimisation iterations");
    let mut out = generator.generate_long(std::slice::from_ref(&request), &config, true, &optimization, &mut |t| bar.inc(t.iterations))?;
    bar.finish_and_clear();
    let mut edited = out.remove(0);
    let optimised = kept_error(&motion, &edited.joints, &keep);
    restore(&motion, &mut edited.joints, &keep);
    edited.features = features_in_place(&edited.joints)?;
    let kept = kept_error(&motion, &edited.joints, &keep);
    let speeds = max_joint_speed(&edited.joints, FPS);
    let seams: Vec<(usize, f64)> = keep.seams(motion.len()).into_iter().map(|t| (t, speeds[t - 1])).collect();
    write_features(&a.out.join("features.npy"), &edited.features)?;
    write_joints(&a.out.join("joints.npy"), &edited.joints)?;
    // The kept spans as bars, the seams where they meet the regenerated frames.
    let bands: Vec<viewer::Band> = keep.frames.iter().map(|r| viewer::Band { label: "kept".into(), start: r.start, end: r.end }).collect();
    let seam_frames: Vec<usize> = seams.iter().map(|(t, _)| *t).collect();
    viewer::write_with(&a.out.join("motion.html"), &edited.joints, a.text.trim(), FPS, &[], &bands, &seam_frames)?;
    let report = serde_json::json!({
        "text": a.text.trim(), "motion": origin, "keep_frames": a.keep, "keep_joints": a.keep_joints,
        "kept_worst_error_m": kept, "kept_worst_error_before_restore_m": optimised,
        "seams": seams.iter().map(|(t, v)| serde_json::json!({"frame": t, "fastest_joint_m_per_s": v})).collect::<Vec<_>>(),
        "control": serde_json::from_str::<serde_json::Value>(&edited.report.to_json())?,
    });
    write_text_atomic(&a.out.join("report.json"), &serde_json::to_string_pretty(&report)?)?;
    eprintln!(
        "{}: kept joints within {:.2} mm at worst ({:.1} mm after the optimisation, put back exactly); seam speeds (fastest joint) {}",
        a.out.display(),
        kept * 1000.0,
        optimised * 1000.0,
        seams.iter().map(|(t, v)| format!("frame {t}: {v:.2} m/s")).collect::<Vec<_>>().join(", ")
    );
    print_realism(&a.out, &edited.joints);
    println!("edited {} frames in {:.1} s -> {}", motion.len(), start.elapsed().as_secs_f64(), a.out.display());
    Ok(())
}
