//! The studio under load, per preset: `clients` scripts submitting jobs over the API as fast as
//! the server takes them (a 429 waits its Retry-After), until `jobs` are done. Prints jobs per
//! minute, the latency from submission to done (p50, p95) and the process's peak RSS (the
//! server runs in this process), as rows for BENCHMARKS.md.
//!
//! `cargo run -p maskcontrol-studio --example load -- [--clients 8] [--jobs 24] [--workers N] [PRESET ...]`

use std::io::Read;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use burn::prelude::Device;
use maskcontrol_pipeline::{home, Generator};
use maskcontrol_studio::{Engine, Limits, Server};

/// A 120-frame walk along a curve with the right wrist pinned: the browser test's request.
fn request(preset: &str, seed: usize) -> String {
    let path: Vec<serde_json::Value> = (0..8)
        .map(|k| {
            let t = k as f64 / 7.0;
            serde_json::json!({"joint": "pelvis", "frame": (119.0 * t).round() as usize, "position": [0.5 * t * t, 0.95, 2.0 * t]})
        })
        .collect();
    let mut targets = path;
    targets.push(serde_json::json!({"joint": "right_wrist", "frame": 60, "position": [-0.4, 1.5, 1.2]}));
    serde_json::json!({
        "control": {"version": 1, "text": "a person walks forward and turns left", "length": 120, "targets": targets},
        "preset": preset, "seed": seed
    })
    .to_string()
}

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0.0);
    kb / 1024.0
}

fn json(r: ureq::http::Response<ureq::Body>) -> (u16, Option<u64>, serde_json::Value) {
    let status = r.status().as_u16();
    let retry = r.headers().get("retry-after").and_then(|v| v.to_str().ok()?.parse().ok());
    let mut body = String::new();
    r.into_body().into_reader().read_to_string(&mut body).unwrap();
    (status, retry, serde_json::from_str(&body).unwrap_or_default())
}

/// One client: submit, wait for done, repeat while jobs are left; each job's latency in seconds.
fn client(base: &str, preset: &str, left: &AtomicUsize, first_seed: usize) -> (Vec<f64>, usize) {
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let (mut latencies, mut turned_away) = (vec![], 0);
    while left.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1)).is_ok() {
        let start = Instant::now();
        let id = loop {
            let body = request(preset, first_seed + latencies.len());
            let (status, retry, answer) = json(agent.post(&format!("{base}/api/jobs")).send(body.as_bytes()).unwrap());
            match status {
                202 => break answer["id"].as_str().unwrap().to_string(),
                429 => {
                    turned_away += 1;
                    std::thread::sleep(Duration::from_secs(retry.unwrap_or(1)).min(Duration::from_secs(2)));
                }
                _ => panic!("{status}: {answer}"),
            }
        };
        loop {
            let (_, _, job) = json(agent.get(&format!("{base}/api/jobs/{id}")).call().unwrap());
            match job["state"].as_str() {
                Some("done") => break,
                Some("queued" | "running") => std::thread::sleep(Duration::from_millis(50)),
                other => panic!("job {id} ended {other:?}: {job}"),
            }
        }
        latencies.push(start.elapsed().as_secs_f64());
    }
    (latencies, turned_away)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut clients, mut jobs, mut workers, mut presets) = (8usize, 24usize, Limits::default().workers, vec![]);
    while let Some(a) = args.next() {
        let mut value = || args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{a} takes a number"));
        match a.as_str() {
            "--clients" => clients = value(),
            "--jobs" => jobs = value(),
            "--workers" => workers = value(),
            preset => presets.push(preset.to_string()),
        }
    }
    if presets.is_empty() {
        presets = vec!["off".into(), "fast".into(), "accurate".into()];
    }
    let generator = Generator::load(&home::default_model(), &home::default_text_encoder(), &Device::flex()).expect("models/cpu loads");
    let limits = Limits { workers, queue: 16, ..Limits::default() };
    let server = Server::start(Engine::new(generator), "cpu".into(), limits, "127.0.0.1:0".parse().unwrap()).unwrap();
    let base = format!("http://{}", server.addr);
    println!("| Preset | Clients | Workers | Jobs | Jobs per minute | Latency p50 / p95 (s) | 429s | Peak RSS |");
    println!("|---|---|---|---|---|---|---|---|");
    for preset in &presets {
        let left = AtomicUsize::new(jobs);
        let start = Instant::now();
        let results: Vec<(Vec<f64>, usize)> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..clients)
                .map(|c| {
                    s.spawn({
                        let (base, left) = (&base, &left);
                        move || client(base, preset, left, c * 1000)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let minutes = start.elapsed().as_secs_f64() / 60.0;
        let mut latencies: Vec<f64> = results.iter().flat_map(|r| r.0.clone()).collect();
        latencies.sort_by(f64::total_cmp);
        let turned_away: usize = results.iter().map(|r| r.1).sum();
        println!(
            "| {preset} | {clients} | {workers} | {} | {:.1} | {:.1} / {:.1} | {turned_away} | {:.0} MB |",
            latencies.len(),
            latencies.len() as f64 / minutes,
            quantile(&latencies, 0.5),
            quantile(&latencies, 0.95),
            peak_rss_mb()
        );
    }
    server.stop().unwrap();
}
