//! `maskcontrol`: one command line for data preparation, training, generation and evaluation.

mod backend;
mod commands;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "maskcontrol", version, about = "MaskControl: controllable text-to-motion generation (ICCV 2025) on Burn")]
struct Cli {
    /// Compute backend for the tensor work [default: the config's, else cpu].
    #[arg(long, global = true, value_enum)]
    backend: Option<backend::Backend>,
    /// Worker threads for CPU work (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build training data from motion-capture files.
    #[command(subcommand)]
    Prepare(commands::prepare::Prepare),
    /// Inspect a HumanML3D-layout dataset.
    #[command(subcommand)]
    Dataset(commands::dataset::Dataset),
    /// Convert, compare and view single motions.
    #[command(subcommand)]
    Motion(commands::motion::Motion),
    /// Train a model from a TOML config.
    #[command(subcommand)]
    Train(commands::train::Train),
    /// Generate motions from text with a trained model folder, optionally with joint targets.
    Generate(commands::generate::GenerateArgs),
    /// Regenerate the frames (--keep) or body parts (--keep-joints) of a motion that are not
    /// kept, under a new text.
    Edit(commands::edit::EditArgs),
    /// Make control files (joint targets for `generate --control`).
    #[command(subcommand)]
    Control(commands::control::Control),
    /// Export motions to other formats (BVH).
    #[command(subcommand)]
    Export(commands::export::Export),
    /// Assemble and inspect model folders.
    #[command(subcommand)]
    Model(commands::model::Model),
    /// Evaluate trained models.
    #[command(subcommand)]
    Eval(commands::eval::Eval),
    /// Sentence embeddings with the frozen text encoder.
    #[command(subcommand)]
    Text(commands::text::Text),
    /// Use a trained motion tokenizer.
    #[command(subcommand)]
    Vq(commands::vq::Vq),
    /// Figures from evaluation reports, as PNG.
    #[command(subcommand)]
    Plot(commands::plot::Plot),
    /// Time generation and its parts at the paper's or the cpu sizes with random weights
    /// (the official demo's request: 196 frames, pelvis and left wrist at every frame).
    Bench(commands::bench::BenchArgs),
    /// List the compiled-in backends and check that the chosen one runs.
    Backends,
    /// The studio in a browser: type a prompt, draw a path, pin a joint, watch the motion
    /// (a web server with a JSON job API, on 127.0.0.1 unless --host says otherwise).
    Serve(commands::serve::ServeArgs),
}

fn main() -> ExitCode {
    // Bad input must end in a clear message, never in a backtrace; a panic is a bug.
    std::panic::set_hook(Box::new(|info| {
        eprintln!("internal error (a bug, please report it): {info}");
    }));
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            eprintln!("error: cannot set {n} threads: {e}");
            return ExitCode::FAILURE;
        }
    }
    let result = match cli.command {
        Command::Prepare(c) => commands::prepare::run(c),
        Command::Dataset(c) => commands::dataset::run(c),
        Command::Motion(c) => commands::motion::run(c),
        Command::Train(c) => commands::train::run(c, cli.backend),
        Command::Vq(c) => commands::vq::run(c, cli.backend),
        Command::Text(c) => commands::text::run(c, cli.backend),
        Command::Generate(c) => commands::generate::run(c, cli.backend),
        Command::Edit(c) => commands::edit::run(c, cli.backend),
        Command::Control(c) => commands::control::run(c),
        Command::Export(c) => commands::export::run(c),
        Command::Eval(c) => commands::eval::run(c, cli.backend),
        Command::Model(c) => commands::model::run(c),
        Command::Plot(c) => commands::plot::run(c),
        Command::Bench(c) => commands::bench::run(c, cli.backend),
        Command::Serve(c) => commands::serve::run(c, cli.backend),
        Command::Backends => backend::check(cli.backend.unwrap_or(backend::Backend::Cpu)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
