use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use maskcontrol_pipeline::model_dir::{pack, upgrade, ModelDir};

#[derive(Subcommand)]
pub enum Model {
    /// Gather trained components (vq, mmm, residual, regularizer, evaluator) from run folders into one model folder.
    /// Refused, writing nothing, when a transformer was trained on another tokenizer than the
    /// one packed.
    Pack {
        /// Run or model folders. Each component comes from the (last) folder whose run trained
        /// it, with that run's config and log summary (`training/<component>.*`); a component
        /// no given run trained is copied from the last folder holding it.
        #[arg(long = "from", required = true)]
        from: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Store these components' weights in half precision (comma-separated: residual,
        /// regularizer, evaluator); loading widens them to f32.
        #[arg(long, value_delimiter = ',')]
        half: Vec<String>,
    },
    /// What a model folder holds; checks its weight hashes and that its transformers were
    /// trained on its tokenizer.
    Info {
        /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
        #[arg(long)]
        model: Option<PathBuf>,
    },
    /// Rewrite a model folder of an older format in the current one (in place, atomically).
    Upgrade {
        #[arg(long)]
        model: PathBuf,
    },
}

pub fn run(cmd: Model) -> Result<()> {
    match cmd {
        Model::Pack { from, out, half } => {
            let packed = pack(&from, &out, &half)?;
            let size: u64 = walk_size(&out);
            println!("packed {} into {} ({:.1} MB)", packed.join(", "), out.display(), size as f64 / 1e6);
        }
        Model::Info { model } => {
            let model = super::model_dir(model)?;
            let dir = ModelDir::open(&model)?;
            println!("{}", serde_json::to_string_pretty(&dir.manifest)?);
            println!("{:.1} MB on disk", walk_size(&model) as f64 / 1e6);
            dir.verify_files()?;
            dir.check_consistency()?;
            println!("weights match their recorded hashes; the components agree on the tokenizer");
        }
        Model::Upgrade { model } => {
            let device = crate::backend::device(crate::backend::Backend::Cpu)?;
            if upgrade(&model, &device)? {
                println!("{}: upgraded to format {}", model.display(), maskcontrol_pipeline::model_dir::FORMAT_VERSION);
            } else {
                println!("{}: already format {}", model.display(), maskcontrol_pipeline::model_dir::FORMAT_VERSION);
            }
        }
    }
    Ok(())
}

fn walk_size(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| {
                    let p = e.path();
                    if p.is_dir() {
                        walk_size(&p)
                    } else {
                        e.metadata().map_or(0, |m| m.len())
                    }
                })
                .sum()
        })
        .unwrap_or(0)
}
