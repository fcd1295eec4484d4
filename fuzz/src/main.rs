//! `maskcontrol-fuzz`: every parser, many mutated inputs, in worker processes under a memory
//! limit and a per-input time limit, so that panics, aborts (a failed allocation, a stack
//! overflow) and hangs are all found and named by their replayable input index.
//!
//! ```sh
//! cargo run -p maskcontrol-fuzz -- --target all --inputs 1000000
//! cargo run -p maskcontrol-fuzz -- --target bvh --replay 4711 --out crash.bvh
//! ```

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use maskcontrol_fuzz::{select, Sources, Target};

#[derive(Parser)]
#[command(about = "Fuzz MaskControl's file parsers with mutated real files")]
struct Args {
    /// npy, bvh, joint-map, training-toml, manifest, safetensors, or all.
    #[arg(long, default_value = "all")]
    target: String,
    /// Inputs per target.
    #[arg(long, default_value_t = 1_000_000)]
    inputs: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// An input slower than this is reported as a hang; the worker is ended at 10x.
    #[arg(long, default_value_t = 2000)]
    time_limit_ms: u64,
    /// Address-space limit of a worker process (MiB): an input that allocates without bound
    /// ends the worker (an abort), which is reported.
    #[arg(long, default_value_t = 4096)]
    memory_mb: u64,
    /// Inputs per worker process.
    #[arg(long, default_value_t = 50_000)]
    batch: u64,
    /// Worker processes at a time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The repository (seed configs and models) [default: this checkout].
    #[arg(long)]
    repo: Option<PathBuf>,
    /// Write input `--replay N` of `--target` to `--out` instead of fuzzing.
    #[arg(long, requires = "out")]
    replay: Option<u64>,
    #[arg(long)]
    out: Option<PathBuf>,
    /// Internal: run inputs FROM..TO of one target and report on stdout.
    #[arg(long, hide = true, num_args = 2)]
    worker: Option<Vec<u64>>,
}

fn repo(a: &Args) -> PathBuf {
    a.repo.clone().unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
}

fn main() -> Result<()> {
    let a = Args::parse();
    let sources = Sources::beside(&repo(&a));
    if let Some(range) = &a.worker {
        return worker(&a, &sources, range[0], range[1]);
    }
    let targets = select(&sources, &a.target)?;
    if let (Some(index), Some(out)) = (a.replay, &a.out) {
        let [t] = targets.as_slice() else { bail!("--replay needs one --target") };
        std::fs::write(out, t.input(a.seed, index)).with_context(|| format!("{}: cannot write", out.display()))?;
        println!("input {index} of {} -> {}", t.name, out.display());
        return Ok(());
    }
    let mut clean = true;
    for t in &targets {
        clean &= fuzz(&a, t)?;
    }
    if !clean {
        bail!("findings above: replay each with --target T --replay N --out FILE");
    }
    Ok(())
}

/// A worker: inputs `from..to`, each under a watchdog. It reports `START i` before each input
/// (so that when an input ends the process, the parent knows which), `PANIC i message`,
/// `SLOW i ms`, `HANG i`, and at the end `DONE inputs max_rss_kib`.
fn worker(a: &Args, sources: &Sources, from: u64, to: u64) -> Result<()> {
    limit_memory(a.memory_mb);
    let targets = select(sources, &a.target)?;
    let [t] = targets.as_slice() else { bail!("a worker runs one target") };
    std::panic::set_hook(Box::new(|_| {}));
    let current = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(u64::MAX));
    let started = std::sync::Arc::new(std::sync::Mutex::new(Instant::now()));
    {
        let (current, started) = (current.clone(), started.clone());
        let hang = Duration::from_millis(a.time_limit_ms * 10);
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(100));
            let i = current.load(std::sync::atomic::Ordering::SeqCst);
            if i != u64::MAX && started.lock().map(|s| s.elapsed() > hang).unwrap_or(false) {
                println!("HANG {i}");
                std::process::exit(3);
            }
        });
    }
    for index in from..to {
        // The parent reads the index from here if the process dies on this input.
        println!("START {index}");
        *started.lock().expect("watchdog lock") = Instant::now();
        current.store(index, std::sync::atomic::Ordering::SeqCst);
        let findings = maskcontrol_fuzz::run_in_process(t, a.seed, index..index + 1, a.time_limit_ms as u128);
        current.store(u64::MAX, std::sync::atomic::Ordering::SeqCst);
        for (i, message) in findings.panics {
            println!("PANIC {i} {}", message.replace('\n', " "));
        }
        for (i, ms) in findings.slow {
            println!("SLOW {i} {ms}");
        }
    }
    println!("DONE {} {}", to - from, max_rss_kib());
    Ok(())
}

fn limit_memory(mb: u64) {
    let bytes = mb.saturating_mul(1 << 20);
    let limit = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
    // SAFETY: setrlimit reads the struct we pass and changes only this process's limit.
    unsafe {
        libc::setrlimit(libc::RLIMIT_AS, &limit);
    }
}

fn max_rss_kib() -> i64 {
    // SAFETY: getrusage fills the zeroed struct we own.
    unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut usage);
        usage.ru_maxrss
    }
}

/// Fuzz one target in batches of worker processes; prints findings; true when there were none.
fn fuzz(a: &Args, t: &Target) -> Result<bool> {
    let exe = std::env::current_exe()?;
    let start = Instant::now();
    let mut next = 0u64;
    let (mut done, mut peak, mut findings) = (0u64, 0i64, Vec::<String>::new());
    let mut running: Vec<(std::thread::JoinHandle<Result<Batch>>, u64)> = Vec::new();
    while next < a.inputs || !running.is_empty() {
        while running.len() < a.jobs && next < a.inputs {
            let to = (next + a.batch).min(a.inputs);
            let mut command = Command::new(&exe);
            command
                .args(["--target", t.name, "--seed", &a.seed.to_string(), "--time-limit-ms", &a.time_limit_ms.to_string()])
                .args(["--memory-mb", &a.memory_mb.to_string(), "--repo", &repo(a).to_string_lossy()])
                .args(["--worker", &next.to_string(), &to.to_string()]);
            running.push((std::thread::spawn(move || run_batch(command)), to - next));
            next = to;
        }
        let (handle, _) = running.remove(0);
        let batch = handle.join().map_err(|_| anyhow::anyhow!("worker thread failed"))??;
        done += batch.inputs;
        peak = peak.max(batch.max_rss_kib);
        findings.extend(batch.findings);
        // After a worker died on an input, the rest of its range runs in a new worker.
        if let Some(resume) = batch.resume {
            let mut command = Command::new(&exe);
            command
                .args(["--target", t.name, "--seed", &a.seed.to_string(), "--time-limit-ms", &a.time_limit_ms.to_string()])
                .args(["--memory-mb", &a.memory_mb.to_string(), "--repo", &repo(a).to_string_lossy()])
                .args(["--worker", &resume.0.to_string(), &resume.1.to_string()]);
            running.push((std::thread::spawn(move || run_batch(command)), resume.1 - resume.0));
        }
        eprint!("\r{}: {done} / {} inputs, {} findings, {:.0} s   ", t.name, a.inputs, findings.len(), start.elapsed().as_secs_f64());
    }
    eprintln!();
    println!(
        "{}: {done} inputs in {:.0} s, {} findings (panics, aborts, hangs), peak memory of a worker {:.0} MiB",
        t.name,
        start.elapsed().as_secs_f64(),
        findings.len(),
        peak as f64 / 1024.0
    );
    for f in &findings {
        println!("  {f}");
    }
    Ok(findings.is_empty())
}

struct Batch {
    inputs: u64,
    max_rss_kib: i64,
    findings: Vec<String>,
    /// When the worker died: the inputs after the one it died on.
    resume: Option<(u64, u64)>,
}

fn run_batch(mut command: Command) -> Result<Batch> {
    let args: Vec<String> = command.get_args().map(|s| s.to_string_lossy().into_owned()).collect();
    let to: u64 = args.last().and_then(|s| s.parse().ok()).context("worker range")?;
    let mut child = command.stdout(Stdio::piped()).stderr(Stdio::null()).spawn()?;
    let stdout = child.stdout.take().context("worker stdout")?;
    let (mut last, mut findings, mut done, mut max_rss, mut inputs) = (None, Vec::new(), false, 0, 0);
    for line in BufReader::new(stdout).lines() {
        let line = line?;
        let mut words = line.splitn(3, ' ');
        match (words.next(), words.next(), words.next()) {
            (Some("START"), Some(i), _) => {
                last = i.parse::<u64>().ok();
                inputs += 1;
            }
            (Some("PANIC"), Some(i), m) => findings.push(format!("panic on input {i}: {}", m.unwrap_or(""))),
            (Some("SLOW"), Some(i), Some(ms)) => findings.push(format!("hang: input {i} took {ms} ms")),
            (Some("HANG"), Some(i), _) => findings.push(format!("hang: input {i} ran past 10x the time limit (worker ended)")),
            (Some("DONE"), Some(_), Some(rss)) => {
                done = true;
                max_rss = rss.parse().unwrap_or(0);
            }
            _ => {}
        }
    }
    let status = child.wait()?;
    if done && status.success() {
        return Ok(Batch { inputs, max_rss_kib: max_rss, findings, resume: None });
    }
    let died_on = last.context("the worker died before its first input")?;
    if !findings.iter().any(|f| f.contains(&format!("input {died_on} "))) {
        findings.push(format!("abort on input {died_on}: the worker ended with {status}"));
    }
    let resume = (died_on + 1 < to).then_some((died_on + 1, to));
    Ok(Batch { inputs, max_rss_kib: max_rss, findings, resume })
}
