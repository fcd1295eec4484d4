//! `maskcontrol plot`: the evaluation's figures (`maskcontrol_harness::figures`) from the JSON
//! reports `eval control --json` writes (reference §7, appendix Figure 6).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;
use maskcontrol_data::plot::Panel;
use maskcontrol_harness::figures::{convergence_panels, curves_of, rows_of, tradeoff_panels, Curve};
use serde_json::Value;

#[derive(Subcommand)]
pub enum Plot {
    /// The paper's Figure 6: control error (Avg. Err.) and FID against seconds per sample, one
    /// point per row of `eval control --json` reports (the ground-truth rows left out), one
    /// line per protocol.
    Tradeoff {
        /// `eval control --json` reports, any number.
        #[arg(required = true)]
        reports: Vec<PathBuf>,
        /// Only these protocols (comma-separated, as the reports name them).
        #[arg(long)]
        protocol: Option<String>,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Control error and the share of motions within 1 cm against final-latent updates: the
    /// convergence curves of `eval control --json` reports (or a collection of them with a
    /// `runs` list, as docs/results/convergence-val.json), one panel per protocol.
    Convergence {
        #[arg(required = true)]
        reports: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(cmd: Plot) -> Result<()> {
    match cmd {
        Plot::Tradeoff { reports, protocol, out } => {
            let only: Option<Vec<String>> = protocol.map(|p| p.split(',').map(|s| s.trim().to_string()).collect());
            let mut rows = Vec::new();
            for path in &reports {
                rows.extend(rows_of(path, &read(path)?)?);
            }
            let panels = tradeoff_panels(&rows, only.as_deref())?;
            write(&out, "Control error and FID against time per sample", &panels, 2)
        }
        Plot::Convergence { reports, out } => {
            let mut curves = Vec::new();
            for path in &reports {
                curves.extend(curves_of(path, &read(path)?)?);
            }
            write_convergence(&out, &curves)
        }
    }
}

fn read(path: &Path) -> Result<Value> {
    let text = maskcontrol_data::fsutil::read_text(path)?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
}

fn write(out: &Path, title: &str, panels: &[Panel], columns: usize) -> Result<()> {
    maskcontrol_data::plot::write_png(out, title, panels, columns)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// The convergence figure of [`convergence_panels`] as PNG.
pub fn write_convergence(out: &Path, curves: &[Curve]) -> Result<()> {
    let panels = convergence_panels(curves)?;
    write(out, "Control error against final-latent updates", &panels, panels.len().div_ceil(2))
}
