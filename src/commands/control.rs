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
    /// Write a control file with a common trajectory for one joint, in the motion's start
    /// frame (it starts at the origin facing +Z, +X on its left), e.g.
    /// `control make circle --joint pelvis --radius 1 --frames 0:196:4 --out c.json`.
    Make(MakeArgs),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Shape {
    /// A circle through the start, first heading +Z, turning left, closed at the last frame.
    Circle,
    /// Straight ahead (+Z) over --distance metres.
    Line,
    /// Ahead over --distance metres, swinging --width metres to each side --turns times.
    Zigzag,
}

#[derive(Args)]
pub struct MakeArgs {
    #[arg(value_enum)]
    shape: Shape,
    /// The joint to control, by name or index.
    #[arg(long, default_value = "pelvis")]
    joint: String,
    /// Frames as start:end:step (end excluded), e.g. 0:196:4.
    #[arg(long, default_value = "0:196:4")]
    frames: String,
    /// Circle radius (m).
    #[arg(long, default_value_t = 1.0)]
    radius: f64,
    /// Length of a line or zigzag (m).
    #[arg(long, default_value_t = 4.0)]
    distance: f64,
    /// Zigzag amplitude to each side (m).
    #[arg(long, default_value_t = 0.5)]
    width: f64,
    /// Zigzag swings.
    #[arg(long, default_value_t = 3)]
    turns: usize,
    /// Height of the joint (m) [default: a standing adult's: pelvis 0.95, head 1.6, wrists
    /// and elbows 1.0, shoulders and neck 1.4, knees 0.5, feet 0.05].
    #[arg(long)]
    height: Option<f64>,
    /// The motion's length in frames [default: the frames' end].
    #[arg(long)]
    length: Option<usize>,
    /// The text to store with the targets.
    #[arg(long)]
    text: Option<String>,
    /// Output control file (.json).
    #[arg(long)]
    out: PathBuf,
}

/// A standing adult's height of each HumanML3D joint (metres), for targets on the ground plane.
fn default_height(joint: usize) -> f64 {
    match joint {
        0..=3 => 0.95,
        4 | 5 => 0.5,
        6 => 1.15,
        7 | 8 => 0.08,
        9 => 1.3,
        10 | 11 => 0.05,
        12..=14 => 1.4,
        15 => 1.6,
        16 | 17 => 1.4,
        _ => 1.0,
    }
}

fn parse_frames(spec: &str) -> Result<Vec<usize>> {
    let parts: Vec<&str> = spec.split(':').collect();
    let number = |s: &str| s.trim().parse::<usize>().with_context(|| format!("--frames {spec:?}: {s:?} is not a frame number"));
    let (start, end, step) = match parts.as_slice() {
        [a, b] => (number(a)?, number(b)?, 1),
        [a, b, c] => (number(a)?, number(b)?, number(c)?),
        _ => bail!("--frames {spec:?}: expected start:end:step, e.g. 0:196:4"),
    };
    if step == 0 || end <= start {
        bail!("--frames {spec:?}: the step must be at least 1 and the end after the start");
    }
    Ok((start..end).step_by(step).collect())
}

/// The shape's ground-plane point `(x, z)` at `t` in 0..=1.
fn shape_point(a: &MakeArgs, t: f64) -> (f64, f64) {
    use std::f64::consts::TAU;
    match a.shape {
        Shape::Circle => (a.radius * (1.0 - (TAU * t).cos()), a.radius * (TAU * t).sin()),
        Shape::Line => (0.0, a.distance * t),
        Shape::Zigzag => {
            // A triangle wave: 0 -> +w -> 0 -> -w -> 0 per swing.
            let phase = (a.turns as f64 * t).fract();
            let tri = if phase < 0.25 {
                4.0 * phase
            } else if phase < 0.75 {
                2.0 - 4.0 * phase
            } else {
                4.0 * phase - 4.0
            };
            (a.width * tri, a.distance * t)
        }
    }
}

fn make(a: MakeArgs) -> Result<()> {
    let joint = joint_index(&a.joint).with_context(|| format!("--joint: unknown joint {:?}", a.joint))?;
    let frames = parse_frames(&a.frames)?;
    let rule = LengthRule::humanml3d(4);
    let last = *frames.last().expect("at least one frame");
    let length = a.length.unwrap_or(((last + 1).div_ceil(rule.multiple) * rule.multiple).max(rule.min_frames));
    if rule.problem(length).is_some() || last >= length {
        bail!(
            "--length {length}: the frames end at {last}; a motion has {}..={} frames, a multiple of {}",
            rule.min_frames,
            rule.max_frames,
            rule.multiple
        );
    }
    for (name, v) in [("--radius", a.radius), ("--distance", a.distance), ("--width", a.width)] {
        if !(v.is_finite() && v > 0.0 && v < 100.0) {
            bail!("{name} {v}: give a positive number of metres under 100");
        }
    }
    let height = a.height.unwrap_or_else(|| default_height(joint));
    let span = (frames.len().max(2) - 1) as f64;
    let targets = frames
        .iter()
        .enumerate()
        .map(|(k, frame)| {
            let (x, z) = shape_point(&a, k as f64 / span);
            Target { frame: *frame, joint, position: [x as f32, height as f32, z as f32] }
        })
        .collect();
    let control = ControlInput { length: Some(length), text: a.text.clone(), targets, ..Default::default() };
    maskcontrol_data::fsutil::write_text_atomic(&a.out, &control.to_json())?;
    println!(
        "{:?} of {} targets on {} ({length} frames) -> {}",
        a.shape,
        frames.len(),
        maskcontrol_motion::JOINT_NAMES[joint],
        a.out.display()
    );
    Ok(())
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
        Control::Make(a) => make(a),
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
