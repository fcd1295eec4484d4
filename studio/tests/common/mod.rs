//! A studio server on a free loopback port with the committed model, and a small HTTP client.
#![allow(dead_code)]

use std::io::Read;
use std::time::{Duration, Instant};

use burn::prelude::Device;
use maskcontrol_pipeline::{home, Generator};
use maskcontrol_studio::{Engine, Limits, Server};

pub fn server(limits: Limits) -> Server {
    let generator = Generator::load(&home::default_model(), &home::default_text_encoder(), &Device::flex())
        .expect("models/cpu and the text encoder (scripts/setup.sh) load");
    Server::start(Engine::new(generator), "cpu".into(), limits, "127.0.0.1:0".parse().unwrap()).expect("the server starts")
}

pub fn limits(workers: usize, queue: usize, job_seconds: u64) -> Limits {
    Limits { workers, queue, job_time: Duration::from_secs(job_seconds), ..Limits::default() }
}

/// A client that hands back every status (4xx and 5xx are answers here, not errors).
pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder().http_status_as_error(false).timeout_global(Some(Duration::from_secs(120))).build().into()
}

pub struct Answer {
    pub status: u16,
    pub body: Vec<u8>,
    pub retry_after: Option<String>,
    pub location: Option<String>,
}

impl Answer {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
}

fn answer(r: Result<ureq::http::Response<ureq::Body>, ureq::Error>) -> Answer {
    let mut r = r.expect("the server answers");
    let header = |name: &str| r.headers().get(name).map(|v| v.to_str().unwrap().to_string());
    let (retry_after, location) = (header("retry-after"), header("location"));
    let status = r.status().as_u16();
    let mut body = Vec::new();
    r.body_mut().as_reader().read_to_end(&mut body).unwrap();
    Answer { status, body, retry_after, location }
}

pub fn post(agent: &ureq::Agent, url: &str, body: &[u8]) -> Answer {
    answer(agent.post(url).header("content-type", "application/json").send(body))
}

pub fn get(agent: &ureq::Agent, url: &str) -> Answer {
    answer(agent.get(url).call())
}

pub fn delete(agent: &ureq::Agent, url: &str) -> Answer {
    answer(agent.delete(url).call())
}

/// A request: a walk with the pelvis 1.5 m ahead at the last frame and the right wrist up.
pub fn walk(preset: &str, seed: u64) -> String {
    serde_json::json!({
        "control": {
            "version": 1, "text": "a person walks forward", "length": 80,
            "targets": [
                {"joint": "pelvis", "frame": 79, "position": [0.0, 0.93, 1.5]},
                {"joint": "right_wrist", "frame": 40, "position": [-0.3, 1.5, 0.9]}
            ]
        },
        "preset": preset, "seed": seed
    })
    .to_string()
}

/// Poll a job until it has finished (or `limit` passes).
pub fn wait(agent: &ureq::Agent, base: &str, id: &str, limit: Duration) -> serde_json::Value {
    let start = Instant::now();
    loop {
        let job = get(agent, &format!("{base}/api/jobs/{id}")).json();
        if !matches!(job["state"].as_str(), Some("queued" | "running")) {
            return job;
        }
        assert!(start.elapsed() < limit, "job {id} did not finish in {limit:?}: {job}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// This process's peak resident memory (kB), the server's included (it runs in-process).
pub fn peak_rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status.lines().find_map(|l| l.strip_prefix("VmHWM:")).and_then(|v| v.trim().trim_end_matches(" kB").trim().parse().ok()).unwrap_or(0)
}
