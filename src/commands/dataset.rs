use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use maskcontrol_data::humanml3d::{Dataset as Hml, Split};

#[derive(Subcommand)]
pub enum Dataset {
    /// Clips, frames and captions per split, and a check that every listed file loads.
    Info {
        /// Dataset folder (HumanML3D layout).
        #[arg(long)]
        data: PathBuf,
    },
}

pub fn run(cmd: Dataset) -> Result<()> {
    let Dataset::Info { data } = cmd;
    let ds = Hml::open(&data)?;
    ds.normalizer()?;
    println!("{:<6} {:>8} {:>9} {:>9} {:>10} {:>10}", "split", "motions", "frames", "captions", "min len", "max len");
    for split in Split::ALL {
        let ids = ds.ids(split)?;
        let bar = super::progress_bar(ids.len() as u64, "motions");
        let (mut frames, mut captions, mut lo, mut hi) = (0usize, 0usize, usize::MAX, 0usize);
        for id in &ids {
            let n = ds.features(id)?.len();
            frames += n;
            lo = lo.min(n);
            hi = hi.max(n);
            captions += ds.captions(id)?.len();
            bar.inc(1);
        }
        bar.finish_and_clear();
        if ids.is_empty() {
            println!("{:<6} {:>8}", split.to_string(), 0);
            continue;
        }
        println!("{:<6} {:>8} {:>9} {:>9} {:>10} {:>10}", split.to_string(), ids.len(), frames, captions, lo, hi);
    }
    Ok(())
}
