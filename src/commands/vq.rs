use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use maskcontrol_data::humanml3d::{read_features, write_features, write_joints, Dataset, Split};
use maskcontrol_metrics::reconstruction::mpjpe_mm;
use maskcontrol_motion::recover_from_ric;
use maskcontrol_pipeline::reconstruct::reconstruct;
use maskcontrol_pipeline::ModelDir;
use maskcontrol_train::data::MotionSet;
use maskcontrol_train::vq::evaluate;

use crate::backend::{self, Backend};

#[derive(Subcommand)]
pub enum Vq {
    /// Encode a motion into tokens and decode it back; prints the MPJPE against the input.
    Reconstruct {
        /// Model folder (from `maskcontrol train vq`) [default: $MASKCONTROL_HOME/models/cpu].
        #[arg(long)]
        model: Option<PathBuf>,
        /// Raw features (frames x 263), as in new_joint_vecs/.
        #[arg(long)]
        features: PathBuf,
        /// Reconstructed joint positions (frames x 22 x 3).
        #[arg(long)]
        out: PathBuf,
        /// Also write the reconstructed features (frames x 263, raw scale like the input).
        #[arg(long)]
        features_out: Option<PathBuf>,
    },
    /// MPJPE and codebook usage of the tokenizer on a dataset split.
    Eval {
        /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
        #[arg(long)]
        model: Option<PathBuf>,
        /// HumanML3D-layout dataset folder.
        #[arg(long)]
        data: PathBuf,
        #[arg(long, value_enum, default_value_t = Split::Test)]
        split: Split,
        /// Write the metrics as JSON here too.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write one CSV line per motion here (id, frames, MPJPE, root-aligned MPJPE, pelvis
        /// path length of the input and of the reconstruction, end-point error), to see which
        /// motions the error comes from.
        #[arg(long)]
        per_motion: Option<PathBuf>,
    },
}

pub fn run(cmd: Vq, backend: Option<Backend>) -> Result<()> {
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    match cmd {
        Vq::Reconstruct { model, features, out, features_out } => {
            let dir = ModelDir::open(super::model_dir(model)?)?;
            let vq = dir.load_vq(&device)?;
            let normalizer = dir.normalizer()?;
            let input = read_features(&features)?;
            let output = reconstruct(&vq, &normalizer, &input, &device)?;
            let joints = recover_from_ric(&output);
            let reference = recover_from_ric(&input);
            write_joints(&out, &joints)?;
            if let Some(path) = features_out {
                write_features(&path, &output)?;
            }
            println!(
                "{} frames -> {} tokens x {} layers -> {}; MPJPE {:.1} mm",
                output.len(),
                output.len() / vq.downsampling(),
                vq.num_quantizers(),
                out.display(),
                mpjpe_mm(&joints, &reference)
            );
        }
        Vq::Eval { model, data, split, json, per_motion } => {
            let dir = ModelDir::open(super::model_dir(model)?)?;
            let vq = dir.load_vq(&device)?;
            let normalizer = dir.normalizer()?;
            let dataset = Dataset::open(&data)?;
            let set = MotionSet::load(&dataset, split, &normalizer, 4, 0)?;
            let threshold = dir.vq_config()?.reset_threshold;
            let eval = evaluate(&vq, &set, &normalizer, threshold, &device)?;
            println!(
                "{} motions: MPJPE {:.2} mm (global joints), {:.2} mm root-aligned",
                eval.motions, eval.mpjpe_mm, eval.root_aligned_mpjpe_mm
            );
            println!(
                "  with the input's root channels: {:.2} mm; with its angular velocity only: {:.2} mm; unquantized latent: {:.2} mm",
                eval.true_root_mpjpe_mm, eval.true_heading_mpjpe_mm, eval.unquantized_mpjpe_mm
            );
            for (l, (u, d)) in eval.usage.iter().zip(&eval.dead).enumerate() {
                println!(
                    "  layer {l}: {:.1}% of codes used, perplexity {:.1}, {:.1}% dead (EMA count < {threshold})",
                    u.used * 100.0,
                    u.perplexity,
                    d * 100.0
                );
            }
            if let Some(path) = json {
                maskcontrol_data::fsutil::write_text_atomic(&path, &serde_json::to_string_pretty(&eval)?)?;
            }
            if let Some(path) = per_motion {
                let mut text = String::from("id,frames,mpjpe_mm,root_aligned_mpjpe_mm,path_m,reconstructed_path_m,end_error_m\n");
                for m in &eval.per_motion {
                    text += &format!(
                        "{},{},{:.2},{:.2},{:.3},{:.3},{:.3}\n",
                        m.id, m.frames, m.mpjpe_mm, m.root_aligned_mpjpe_mm, m.path_m, m.reconstructed_path_m, m.end_error_m
                    );
                }
                maskcontrol_data::fsutil::write_text_atomic(&path, &text)?;
            }
        }
    }
    Ok(())
}
