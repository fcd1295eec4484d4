use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use maskcontrol_data::humanml3d::read_joints;
use maskcontrol_pipeline::control_file::{joint_index, ControlInput, Target};
use maskcontrol_pipeline::LengthRule;

#[derive(Subcommand)]
pub enum Control {
    /// Write a control file whose targets are an existing motion's joints, e.g.
    /// `control from-motion --joints walk/joints.npy --joint pelvis --frames 0,20,40 --out c.json`.
    FromMotion(FromMotionArgs),
}

#[derive(Args)]
pub struct FromMotionArgs {
    /// Joint positions `[frames, 22, 3]` (.npy), e.g. a generated motion's joints.npy or
    /// `dataset/new_joints/<id>.npy`.
    #[arg(long)]
    joints: PathBuf,
    /// Joints to control, by name or index, comma-separated (pelvis, left_foot, right_foot,
    /// head, left_wrist, right_wrist are the regularizer's; aliases such as root, l_hand work).
    #[arg(long, value_delimiter = ',', default_value = "pelvis")]
    joint: Vec<String>,
    /// Frames to control, comma-separated. The control file's length is the motion's, cut to
    /// what generation takes (at most 196 frames, a multiple of 4).
    #[arg(long, value_delimiter = ',', conflicts_with = "every")]
    frames: Vec<usize>,
    /// Control every k-th frame (0, k, 2k, ...) instead of listing frames.
    #[arg(long)]
    every: Option<usize>,
    /// The text to store with the targets.
    #[arg(long)]
    text: Option<String>,
    /// Output control file (.json).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(cmd: Control) -> Result<()> {
    match cmd {
        Control::FromMotion(a) => from_motion(a),
    }
}

fn from_motion(a: FromMotionArgs) -> Result<()> {
    let joints = read_joints(&a.joints)?;
    // The longest length generation takes that fits the motion: targets beyond it could not be met.
    let rule = LengthRule::humanml3d(4);
    let length = (joints.len().min(rule.max_frames) / rule.multiple) * rule.multiple;
    if length < rule.min_frames {
        bail!("{}: {} frames, but generation needs at least {}", a.joints.display(), joints.len(), rule.min_frames);
    }
    let frames: Vec<usize> = match (a.every, a.frames.is_empty()) {
        (Some(0), _) => bail!("--every must be at least 1"),
        (Some(k), _) => (0..length).step_by(k).collect(),
        (None, false) => a.frames.clone(),
        (None, true) => bail!("give --frames or --every"),
    };
    if let Some(f) = frames.iter().find(|f| **f >= length) {
        bail!("--frames: frame {f} is beyond the {length} frames a motion made from {} can have", a.joints.display());
    }
    let mut ids = Vec::new();
    for name in &a.joint {
        ids.push(joint_index(name).with_context(|| format!("--joint: unknown joint {name:?}"))?);
    }
    let mut targets: Vec<Target> = frames
        .iter()
        .flat_map(|f| ids.iter().map(move |j| (*f, *j)))
        .map(|(frame, joint)| Target { frame, joint, position: joints.frames[frame][joint].map(|v| v as f32) })
        .collect();
    targets.sort_by_key(|t| (t.frame, t.joint));
    targets.dedup_by_key(|t| (t.frame, t.joint));
    let control = ControlInput { length: Some(length), text: a.text.clone(), targets, ..Default::default() };
    maskcontrol_data::fsutil::write_text_atomic(&a.out, &control.to_json())?;
    println!("{} targets ({} joint(s) x {} frame(s)) -> {}", control.targets.len(), ids.len(), frames.len(), a.out.display());
    Ok(())
}
