use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Subcommand;
use maskcontrol_pipeline::text::TextEncoder;

use crate::backend::{self, Backend};

#[derive(Subcommand)]
pub enum Text {
    /// Sentence embeddings of captions, written as an [n, dim] float32 .npy.
    Embed {
        /// A caption; repeat for several.
        #[arg(long = "text", required = true)]
        texts: Vec<String>,
        #[arg(long)]
        out: PathBuf,
        /// Encoder folder (config.json, model.safetensors, tokenizer.json) [default:
        /// $MASKCONTROL_TEXT_ENCODER, else $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
        #[arg(long)]
        model_dir: Option<PathBuf>,
    },
}

pub fn run(cmd: Text, backend: Option<Backend>) -> Result<()> {
    let Text::Embed { texts, out, model_dir } = cmd;
    if texts.iter().any(|t| t.trim().is_empty()) {
        bail!("--text must not be empty");
    }
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let dir = super::text_encoder_dir(model_dir)?;
    let encoder = TextEncoder::load(&dir, &device)?;
    let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
    let embeddings = encoder.embed(&refs, 64, &device)?;
    let flat: Vec<f32> = embeddings.iter().flatten().copied().collect();
    maskcontrol_data::npy::write_f32(&out, &[texts.len(), encoder.dim()], &flat)?;
    println!("{} x {} embeddings ({}) -> {}", texts.len(), encoder.dim(), encoder.name, out.display());
    Ok(())
}
