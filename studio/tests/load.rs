//! Load and bad input on the loopback interface: 50 clients submitting at once (every answer
//! 202 or 429, every accepted job done, the queue drained, the memory bounded), then 10,000
//! malformed bodies (only 4xx, and the server still serves a job after them).

mod common;

use std::time::{Duration, Instant};

use common::*;

#[test]
fn fifty_clients_at_once_then_ten_thousand_malformed_bodies() {
    let server = server(limits(2, 8, 120));
    let base = format!("http://{}", server.addr);
    let before = peak_rss_kb();

    // 50 clients, each one submission at the same moment.
    let start = Instant::now();
    let barrier = std::sync::Arc::new(std::sync::Barrier::new(50));
    let answers: Vec<(u16, Option<String>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..50)
            .map(|k| {
                let (base, barrier) = (base.clone(), barrier.clone());
                s.spawn(move || {
                    let agent = agent();
                    barrier.wait();
                    let a = post(&agent, &format!("{base}/api/jobs"), walk("off", k).as_bytes());
                    (a.status, (a.status == 202).then(|| a.json()["id"].as_str().unwrap().to_string()))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(answers.iter().all(|(s, _)| *s == 202 || *s == 429), "{:?}", answers.iter().map(|a| a.0).collect::<Vec<_>>());
    let accepted: Vec<&String> = answers.iter().filter_map(|(_, id)| id.as_ref()).collect();
    // At least the queue's places and the workers' are taken; the rest are turned away, not lost.
    assert!(accepted.len() >= 8 && accepted.len() < 50, "{} accepted", accepted.len());
    let agent = agent();
    for id in &accepted {
        let job = wait(&agent, &base, id, Duration::from_secs(300));
        assert_eq!(job["state"], "done", "{job}");
    }
    let info = get(&agent, &format!("{base}/api/info")).json();
    assert_eq!((info["jobs"]["queued"].as_u64(), info["jobs"]["running"].as_u64()), (Some(0), Some(0)), "the queue drains");
    let drained = start.elapsed().as_secs_f64();
    let after_jobs = peak_rss_kb();

    // 10,000 malformed bodies over 4 keep-alive connections.
    let valid = walk("off", 0);
    let bodies: Vec<Vec<u8>> = (0..10_000usize)
        .map(|k| match k % 10 {
            0 => valid.as_bytes()[..(k * 7919) % valid.len()].to_vec(),
            1 => valid.replace("0.93", "\"0.93\"").into_bytes(),
            2 => valid.replace("80", &format!("1{}", "0".repeat(k % 40 + 20))).into_bytes(),
            3 => valid.replace("1.5]", "\"NaN\"]").into_bytes(),
            4 => format!("{}1{}", "[".repeat(200 + k % 3000), "]".repeat(200 + k % 3000)).into_bytes(),
            5 => valid
                .replace("\"version\": 1", &format!("\"version\": {}", k))
                .replace("\"version\":1", &format!("\"version\":{}", k))
                .into_bytes(),
            6 => (0..(k % 500)).map(|i| ((i * 31 + k) % 256) as u8).collect(),
            7 => valid.replace("right_wrist", "right_tentacle").into_bytes(),
            8 => valid.replace("1.5", "1e999").into_bytes(),
            _ => format!("{{\"control\": {{\"version\": 1, \"text\": \"x\", \"length\": {}}}}}", (k as u64).wrapping_mul(1 << 40))
                .into_bytes(),
        })
        .collect();
    let statuses: Vec<u16> = std::thread::scope(|s| {
        let handles: Vec<_> = bodies
            .chunks(2500)
            .map(|chunk| {
                let base = base.clone();
                s.spawn(move || {
                    let agent = common::agent();
                    chunk.iter().map(|b| post(&agent, &format!("{base}/api/jobs"), b).status).collect::<Vec<u16>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let mut counts = std::collections::BTreeMap::new();
    for s in &statuses {
        *counts.entry(*s).or_insert(0) += 1;
    }
    assert_eq!(statuses.len(), 10_000);
    assert!(statuses.iter().all(|s| (400..500).contains(s) && *s != 429), "{counts:?}");
    let job = post(&agent, &format!("{base}/api/jobs"), valid.as_bytes());
    assert_eq!(job.status, 202);
    assert_eq!(wait(&agent, &base, job.json()["id"].as_str().unwrap(), Duration::from_secs(60))["state"], "done");
    let peak = peak_rss_kb();
    eprintln!(
        "load: {} of 50 accepted, the rest 429; drained in {drained:.1} s; malformed answers {counts:?}; peak RSS {} MB before, {} MB after the jobs, {} MB at the end",
        accepted.len(),
        before / 1024,
        after_jobs / 1024,
        peak / 1024
    );
    // Bounded: the kept jobs' files are a few hundred kB each; the models and the test's own
    // 10,000 bodies are the rest.
    assert!(peak < before + 1024 * 1024, "peak RSS {} MB from {} MB", peak / 1024, before / 1024);
    server.stop().unwrap();
}
