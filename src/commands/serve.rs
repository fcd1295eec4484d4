use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use maskcontrol_pipeline::Generator;
use maskcontrol_studio::{Engine, Limits, Server};

use crate::backend::{self, Backend};

#[derive(Args)]
pub struct ServeArgs {
    /// Port to listen on (0: any free port).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Address to listen on. The default is the loopback interface, reachable from this
    /// machine only; any other address serves everyone who can reach it (there is no login).
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
    #[arg(long)]
    model: Option<PathBuf>,
    /// Sentence encoder folder [default: $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    /// Jobs generated at once [default: one per core: a single job leaves cores idle].
    #[arg(long)]
    workers: Option<usize>,
    /// Jobs waiting beyond the running ones; more are answered 429 with a Retry-After.
    #[arg(long, default_value_t = 16)]
    queue: usize,
    /// A job still running after this many seconds is stopped (timed_out).
    #[arg(long, default_value_t = 300)]
    job_timeout: u64,
    /// Finished jobs kept (with their files); the oldest are dropped first.
    #[arg(long, default_value_t = 100)]
    keep: usize,
    /// Minutes a finished job is kept.
    #[arg(long, default_value_t = 60)]
    keep_minutes: u64,
}

pub fn run(a: ServeArgs, backend: Option<Backend>) -> Result<()> {
    if a.queue == 0 || a.keep == 0 || a.job_timeout == 0 || a.workers == Some(0) {
        bail!("--queue, --keep, --job-timeout and --workers must be at least 1");
    }
    let model = super::model_dir(a.model)?;
    let encoder = super::text_encoder_dir(a.text_encoder)?;
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let generator = Generator::load(&model, &encoder, &device)?;
    let defaults = Limits::default();
    let limits = Limits {
        workers: a.workers.unwrap_or(defaults.workers),
        queue: a.queue,
        job_time: Duration::from_secs(a.job_timeout),
        keep_jobs: a.keep,
        keep_time: Duration::from_secs(a.keep_minutes * 60),
    };
    if !a.host.is_loopback() {
        eprintln!(
            "warning: serving on {} reaches every machine that can connect to it, with no login; the default 127.0.0.1 is this machine only",
            a.host
        );
    }
    let name = model.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let server = Server::start(Engine::new(generator), name, limits, SocketAddr::new(a.host, a.port))
        .with_context(|| format!("cannot listen on {}:{}", a.host, a.port))?;
    println!(
        "the studio is at http://{} ({} worker(s), queue {}, {} s per job); Ctrl-C stops it",
        server.addr, limits.workers, limits.queue, a.job_timeout
    );
    server.run_until_interrupted()?;
    Ok(())
}
