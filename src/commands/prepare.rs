use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use maskcontrol_data::humanml3d::Split;
use maskcontrol_data::jointmap::JointMap;
use maskcontrol_data::prepare::{prepare, speed_tag, PrepareOptions};
use maskcontrol_motion::Facing;

#[derive(Subcommand)]
pub enum Prepare {
    /// Convert a folder of BVH clips into a HumanML3D-layout dataset (joints, features,
    /// captions, train/val/test split, Mean/Std).
    Bvh(BvhArgs),
}

#[derive(Args)]
pub struct BvhArgs {
    /// Folder searched recursively for .bvh files (e.g. the unpacked Bandai-Namco archives).
    #[arg(long)]
    input: PathBuf,
    /// Output dataset folder (must not exist or be empty, unless --overwrite).
    #[arg(long)]
    out: PathBuf,
    /// Built-in joint map: bandai-namco, cmu (the common 31-joint CMU conversion) or mixamo (mixamorig:Hips, ...).
    #[arg(long, default_value = "bandai-namco", conflicts_with = "map")]
    preset: String,
    /// A joint map TOML file instead of a preset (see configs/bvh/).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Also write a left/right mirrored copy of every clip (ids prefixed with M).
    #[arg(long)]
    mirror: bool,
    /// Longest motion in frames at 20 fps; longer clips become overlapping windows.
    #[arg(long, default_value_t = 196)]
    max_frames: usize,
    /// Largest step between window starts, in frames.
    #[arg(long, default_value_t = 98)]
    window_stride: usize,
    /// Use the exact per-frame facing direction instead of HumanML3D's smoothed one.
    #[arg(long)]
    exact_facing: bool,
    /// Skip clips that fail to convert (they are listed) instead of stopping at the first.
    #[arg(long)]
    skip_invalid: bool,
    /// Replace the output folder if it exists.
    #[arg(long)]
    overwrite: bool,
    /// Divide the std of the root channels (0..4) and foot contacts (259..263) in Std.npy by
    /// this, so they weigh more in the tokenizer's loss. 25 is what MoMask trains with (and what
    /// MaskControl's moment.npy holds); 1 gives HumanML3D's plain statistics.
    #[arg(long, default_value_t = maskcontrol_motion::MOMASK_FEAT_BIAS)]
    feat_bias: f64,
    /// Speed augmentation: also write every train-split clip played this many times as fast,
    /// e.g. `--speeds 0.8,1.25` (ids suffixed -s080, -s125). Val and test stay as they are, and
    /// Mean.npy/Std.npy come from the clips at their own speed only.
    #[arg(long, value_delimiter = ',')]
    speeds: Vec<f64>,
}

/// A `--map` file, else the built-in `--preset`.
pub(crate) fn joint_map(preset: &str, map: Option<&std::path::Path>) -> Result<JointMap> {
    match map {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
            JointMap::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
        }
        None => JointMap::preset(preset).map_err(anyhow::Error::msg),
    }
}

pub fn run(cmd: Prepare) -> Result<()> {
    let Prepare::Bvh(a) = cmd;
    let map = joint_map(&a.preset, a.map.as_deref())?;
    if a.max_frames < 1 || a.window_stride < 1 {
        anyhow::bail!("--max-frames and --window-stride must be at least 1");
    }
    // The copies are named by the speed to the percent, so 1.0 (and speeds that round to it)
    // would overwrite the clip itself, and two speeds with one name each other.
    if let Some(bad) = a.speeds.iter().find(|s| !(0.25..=4.0).contains(*s) || speed_tag(**s) == speed_tag(1.0)) {
        anyhow::bail!("--speeds: {bad} is not a speed factor between 0.25 and 4 other than 1");
    }
    for (i, s) in a.speeds.iter().enumerate() {
        if let Some(t) = a.speeds[..i].iter().find(|t| speed_tag(**t) == speed_tag(*s)) {
            anyhow::bail!("--speeds: {t} and {s} give the same id suffix -{}", speed_tag(*s));
        }
    }
    let mut options = PrepareOptions::new(map);
    options.speeds = a.speeds.clone();
    options.mirror = a.mirror;
    options.max_frames = a.max_frames;
    options.window_stride = a.window_stride;
    options.skip_invalid = a.skip_invalid;
    options.overwrite = a.overwrite;
    options.feat_bias = a.feat_bias;
    if a.exact_facing {
        options.process.facing = Facing::Exact;
    }
    let count = maskcontrol_data::bandai::discover(&a.input)?.len();
    let bar = super::progress_bar(count as u64, "clips");
    let start = Instant::now();
    let report = prepare(&a.input, &a.out, &options, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    println!("{} clips converted in {:.1} s into {}", count - report.skipped.len(), secs, a.out.display());
    println!("{:<6} {:>6} {:>8} {:>9} {:>9}", "split", "clips", "motions", "frames", "captions");
    for s in Split::ALL {
        let st = report.split(s);
        println!("{:<6} {:>6} {:>8} {:>9} {:>9}", s.to_string(), st.clips, st.motions, st.frames, st.captions);
    }
    println!(
        "source clip lengths at 20 fps: {}..{} frames; {} shorter than 40, {} from 40 to 196, {} longer than 196 (windowed)",
        report.shortest, report.longest, report.shorter_than_40, report.from_40_to_196, report.longer_than_196
    );
    println!("largest joints -> features -> joints error: {:.2e} m", report.max_round_trip_error_m);
    for (path, why) in &report.skipped {
        println!("skipped {}: {why}", path.display());
    }
    Ok(())
}
