use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use maskcontrol_data::humanml3d::{read_features, read_joints, read_normalizer, write_features, write_joints, FPS};
use maskcontrol_data::{npy, viewer};
use maskcontrol_motion::features::GROUPS;
use maskcontrol_motion::process::process;
use maskcontrol_motion::{recover_from_ric, Facing, Features, Joints, ProcessOptions};

#[derive(Subcommand)]
pub enum Motion {
    /// HumanML3D features (frames x 263) -> joint positions (frames x 22 x 3).
    ToJoints(ToJoints),
    /// Joint positions (frames x 22 x 3) -> HumanML3D features ((frames - 1) x 263).
    ToFeatures(ToFeatures),
    /// Write a self-contained HTML page that plays the motion in 3D.
    View(View),
    /// One BVH file -> joints.npy, features.npy and motion.html, whole (no windows, no dataset
    /// split), in the frame control files use (start at the origin facing +Z, on the floor);
    /// `control from-motion --joints DIR/joints.npy` makes targets of it.
    FromBvh(FromBvh),
    /// Largest and mean absolute difference between two arrays of the same shape.
    Compare {
        a: PathBuf,
        b: PathBuf,
        /// Compare only the first N frames (e.g. features have one frame fewer than joints).
        #[arg(long)]
        frames: Option<usize>,
        /// Fail (exit 1) when the largest absolute difference is above this.
        #[arg(long)]
        max_diff: Option<f64>,
    },
}

#[derive(Args)]
pub struct Normalization {
    /// Mean.npy of normalised input (with --std).
    #[arg(long, requires = "std")]
    mean: Option<PathBuf>,
    /// Std.npy of normalised input (with --mean).
    #[arg(long, requires = "mean")]
    std: Option<PathBuf>,
}

impl Normalization {
    /// Read features, de-normalising them if statistics were given.
    fn read(&self, path: &Path) -> Result<Features> {
        let features = read_features(path)?;
        Ok(match (&self.mean, &self.std) {
            (Some(m), Some(s)) => read_normalizer(m, s)?.denormalize(&features),
            _ => features,
        })
    }
}

#[derive(Args)]
pub struct ToJoints {
    /// Raw features, as in new_joint_vecs/ (normalised ones with --mean/--std).
    #[arg(long)]
    features: PathBuf,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    norm: Normalization,
}

#[derive(Args)]
pub struct ToFeatures {
    /// Global joint positions in metres, Y up.
    #[arg(long)]
    joints: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Use the exact per-frame facing direction (exact round trip) instead of HumanML3D's
    /// smoothed one (compatible with HumanML3D data and models).
    #[arg(long)]
    exact_facing: bool,
    /// Foot contact threshold on the squared per-frame displacement (m^2).
    #[arg(long, default_value_t = 0.002)]
    foot_threshold: f64,
    /// Keep the input's bone lengths instead of re-posing on HumanML3D's skeleton.
    #[arg(long)]
    keep_skeleton: bool,
    /// Also write the canonical joints the features describe (floor at 0, facing +Z).
    #[arg(long)]
    canonical_out: Option<PathBuf>,
}

#[derive(Args)]
pub struct View {
    /// Joint positions (frames x 22 x 3).
    #[arg(long, conflicts_with = "features", required_unless_present = "features")]
    joints: Option<PathBuf>,
    /// Or HumanML3D features (frames x 263).
    #[arg(long)]
    features: Option<PathBuf>,
    #[command(flatten)]
    norm: Normalization,
    #[arg(long)]
    out: PathBuf,
    /// Page title (default: the input file name).
    #[arg(long)]
    title: Option<String>,
    #[arg(long, default_value_t = FPS)]
    fps: f64,
}

#[derive(Args)]
pub struct FromBvh {
    /// The BVH file.
    file: PathBuf,
    /// Built-in joint map: bandai-namco, cmu (the common 31-joint CMU conversion) or mixamo.
    #[arg(long, default_value = "bandai-namco", conflicts_with = "map")]
    preset: String,
    /// A joint map TOML file instead of a preset (see configs/bvh/).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

fn from_bvh(a: FromBvh) -> Result<()> {
    let map = super::prepare::joint_map(&a.preset, a.map.as_deref())?;
    let text = std::fs::read_to_string(&a.file).map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", a.file.display()))?;
    let (features, joints) = maskcontrol_data::prepare::convert_one(&text, &map, &ProcessOptions::default())
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.file.display()))?;
    write_features(&a.out.join("features.npy"), &features)?;
    write_joints(&a.out.join("joints.npy"), &joints)?;
    let title = a.file.file_name().unwrap_or_default().to_string_lossy().into_owned();
    viewer::write(&a.out.join("motion.html"), &joints, &title, FPS, &[])?;
    println!(
        "{}: {} frames at {FPS} fps ({:.1} s) -> {} (joints.npy, features.npy, motion.html)",
        a.file.display(),
        joints.len(),
        joints.len() as f64 / FPS,
        a.out.display()
    );
    super::generate::print_realism(&a.out, &joints);
    Ok(())
}

pub fn run(cmd: Motion) -> Result<()> {
    match cmd {
        Motion::FromBvh(a) => from_bvh(a)?,
        Motion::ToJoints(a) => {
            let joints = recover_from_ric(&a.norm.read(&a.features)?);
            write_joints(&a.out, &joints)?;
            println!("{} frames -> {}", joints.len(), a.out.display());
        }
        Motion::ToFeatures(a) => {
            let joints = read_joints(&a.joints)?;
            let options = ProcessOptions {
                foot_contact_threshold: a.foot_threshold,
                facing: if a.exact_facing { Facing::Exact } else { Facing::Smoothed },
                uniform_skeleton: !a.keep_skeleton,
            };
            let (features, canonical) = process(&joints, &options).map_err(|e| anyhow::anyhow!("{}: {e}", a.joints.display()))?;
            write_features(&a.out, &features)?;
            if let Some(path) = &a.canonical_out {
                write_joints(path, &canonical)?;
            }
            println!("{} frames -> {} feature frames -> {}", joints.len(), features.len(), a.out.display());
        }
        Motion::View(a) => {
            let (joints, source) = match (&a.joints, &a.features) {
                (Some(j), _) => (read_joints(j)?, j.clone()),
                (None, Some(f)) => (recover_from_ric(&a.norm.read(f)?), f.clone()),
                (None, None) => bail!("give --joints or --features"),
            };
            if joints.is_empty() {
                bail!("{}: the motion has no frames", source.display());
            }
            if a.fps.is_nan() || a.fps <= 0.0 {
                bail!("--fps must be positive");
            }
            let title = a.title.unwrap_or_else(|| source.file_name().unwrap_or_default().to_string_lossy().into_owned());
            viewer::write(&a.out, &joints, &title, a.fps, &[])?;
            println!("{} frames -> {} (open it in a browser)", joints.len(), a.out.display());
        }
        Motion::Compare { a, b, frames, max_diff } => compare(&a, &b, frames, max_diff)?,
    }
    Ok(())
}

fn compare(a: &Path, b: &Path, frames: Option<usize>, max_diff: Option<f64>) -> Result<()> {
    let (x, y) = (npy::read(a)?, npy::read(b)?);
    if x.shape[1..] != y.shape[1..] {
        bail!("shapes differ: {} is {:?}, {} is {:?}", a.display(), x.shape, b.display(), y.shape);
    }
    let row: usize = x.shape[1..].iter().product();
    let n = frames.unwrap_or(x.shape[0].min(y.shape[0])).min(x.shape[0]).min(y.shape[0]);
    if frames.is_none() && x.shape[0] != y.shape[0] {
        bail!("frame counts differ ({} vs {}); pass --frames to compare a prefix", x.shape[0], y.shape[0]);
    }
    let diff: Vec<f64> = x.data[..n * row].iter().zip(&y.data[..n * row]).map(|(p, q)| (*p as f64 - *q as f64).abs()).collect();
    let stats = |d: &mut dyn Iterator<Item = f64>| {
        let (mut max, mut sum, mut count) = (0.0f64, 0.0, 0usize);
        for v in d {
            max = max.max(v);
            sum += v;
            count += 1;
        }
        (max, sum / count.max(1) as f64)
    };
    let (max, mean) = stats(&mut diff.iter().copied());
    println!("{n} frames of {:?}: max abs difference {max:.3e}, mean {mean:.3e}", &x.shape[1..]);
    if row == maskcontrol_motion::FEATURE_DIM {
        for (name, range) in GROUPS {
            let (gmax, gmean) = stats(&mut (0..n).flat_map(|t| range.clone().map(move |i| t * row + i)).map(|i| diff[i]));
            println!("  {name:<17} max {gmax:.3e}  mean {gmean:.3e}");
        }
    }
    if row == 66 {
        let x = Joints::from_flat(&x.data[..n * row])?;
        let y = Joints::from_flat(&y.data[..n * row])?;
        let mut worst = 0.0f64;
        for (p, q) in x.frames.iter().zip(&y.frames) {
            for (u, v) in p.iter().zip(q) {
                worst = worst.max(maskcontrol_motion::quat::norm(maskcontrol_motion::quat::sub(*u, *v)));
            }
        }
        println!("  largest joint distance {worst:.3e} m");
    }
    // NaN differences fail too.
    if let Some(limit) = max_diff.filter(|l| max.is_nan() || max > *l) {
        bail!("{} and {} differ by up to {max:.3e}, more than --max-diff {limit:e}", a.display(), b.display());
    }
    Ok(())
}
