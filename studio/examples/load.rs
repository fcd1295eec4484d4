//! The studio under load, per preset: `clients` scripts submitting jobs over the API as fast as
//! the server takes them (a 429 waits its Retry-After), until `jobs` are done. Prints jobs per
//! minute, the latency from submission to done (p50, p95) and the process's peak RSS (the
//! server runs in this process), as rows for BENCHMARKS.md.
//!
//! `cargo run -p maskcontrol-studio --example load -- [--clients 8] [--jobs 24] [--workers N] [PRESET ...]`

// The tests' server and client: the committed model on a free loopback port.
#[path = "../tests/common/mod.rs"]
mod common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::{agent, get, limits, peak_rss_kb, post, server};
use maskcontrol_studio::Limits;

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

/// One client: submit, wait for done, repeat while jobs are left; each job's latency in seconds.
fn client(base: &str, preset: &str, left: &AtomicUsize, first_seed: usize) -> (Vec<f64>, usize) {
    let agent = agent();
    let (mut latencies, mut turned_away) = (vec![], 0);
    while left.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1)).is_ok() {
        let start = Instant::now();
        let id = loop {
            let body = request(preset, first_seed + latencies.len());
            let answer = post(&agent, &format!("{base}/api/jobs"), body.as_bytes());
            match answer.status {
                202 => break answer.json()["id"].as_str().unwrap().to_string(),
                429 => {
                    turned_away += 1;
                    let retry = answer.retry_after.and_then(|s| s.parse().ok()).unwrap_or(1);
                    std::thread::sleep(Duration::from_secs(retry).min(Duration::from_secs(2)));
                }
                status => panic!("{status}: {}", String::from_utf8_lossy(&answer.body)),
            }
        };
        loop {
            let job = get(&agent, &format!("{base}/api/jobs/{id}")).json();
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
    let server = server(limits(workers, 16, Limits::default().job_time.as_secs()));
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
            peak_rss_kb() as f64 / 1024.0
        );
    }
    server.stop().unwrap();
}
