use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use maskcontrol_data::bvh::{write_bvh, Bvh, SMPL_NAMES};
use maskcontrol_data::humanml3d::{read_joints, FPS};
use maskcontrol_motion::Joints;

#[derive(Subcommand)]
pub enum Export {
    /// Joint positions (frames x 22 x 3, e.g. a generated joints.npy) -> BVH on the 22-joint
    /// SMPL-named skeleton (metres, Y up, 20 fps; rotations solved from the positions, rest pose
    /// = the first frame), importable by Blender (File > Import > Motion Capture).
    Bvh(BvhArgs),
}

#[derive(Args)]
pub struct BvhArgs {
    #[arg(long)]
    joints: PathBuf,
    #[arg(long)]
    out: PathBuf,
}

pub fn run(cmd: Export) -> Result<()> {
    match cmd {
        Export::Bvh(a) => {
            let joints = read_joints(&a.joints)?;
            let error = write_bvh_file(&joints, &a.out).with_context(|| format!("{}: cannot export", a.joints.display()))?;
            println!("{} frames -> {} (read back: joints within {:.2} mm)", joints.len(), a.out.display(), error * 1000.0);
            Ok(())
        }
    }
}

/// Write `joints` as BVH to `path` and read the file back: the largest distance (m) between a
/// joint and where the BVH puts it.
pub fn write_bvh_file(joints: &Joints, path: &Path) -> Result<f64> {
    let rig = maskcontrol_motion::rig::solve(joints)?;
    let text = write_bvh(&rig, FPS);
    let back = Bvh::parse(&text).map_err(|e| anyhow::anyhow!("the written BVH does not parse: {e}"))?;
    let positions = back.global_positions();
    let index: Vec<usize> = SMPL_NAMES.iter().map(|n| back.joint_index(n).expect("every joint is written")).collect();
    let error = joints
        .frames
        .iter()
        .zip(&positions)
        .flat_map(|(frame, read)| frame.iter().zip(&index).map(move |(p, i)| maskcontrol_metrics::control::distance(*p, read[*i])))
        .fold(0.0, f64::max);
    maskcontrol_data::fsutil::write_text_atomic(path, &text)?;
    Ok(error)
}
