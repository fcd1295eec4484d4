//! The job API against a running server with the committed model: a job end to end (events,
//! report, every file), cancel, time limits, a full queue, and every 4xx class.

mod common;

use std::io::{BufRead, BufReader};
use std::time::Duration;

use common::*;

#[test]
fn a_job_end_to_end_with_events_report_and_files() {
    let server = server(limits(1, 4, 300));
    let base = format!("http://{}", server.addr);
    let agent = agent();
    let submitted = post(&agent, &format!("{base}/api/jobs"), walk("accurate", 7).as_bytes());
    assert_eq!(submitted.status, 202, "{}", String::from_utf8_lossy(&submitted.body));
    let id = submitted.json()["id"].as_str().unwrap().to_string();
    assert_eq!(submitted.location.as_deref(), Some(format!("/api/jobs/{id}").as_str()));

    // The events: progress snapshots with rising iteration counts, then one `end`.
    let events = agent.get(&format!("{base}/api/jobs/{id}/events")).call().unwrap();
    let (mut kinds, mut iterations, mut worst, mut steps, mut end) = (vec![], vec![], vec![], vec![], None);
    let mut current = String::new();
    for line in BufReader::new(events.into_body().into_reader()).lines() {
        let line = line.unwrap();
        if let Some(kind) = line.strip_prefix("event: ") {
            current = kind.to_string();
        } else if let Some(data) = line.strip_prefix("data: ") {
            let snapshot: serde_json::Value = serde_json::from_str(data).unwrap();
            iterations.push(snapshot["iterations"].as_u64().unwrap());
            worst.extend(snapshot["worst_error_m"].as_f64());
            steps.push(snapshot["step"].as_u64().unwrap());
            kinds.push(current.clone());
            if current == "end" {
                end = Some(snapshot);
                break;
            }
        }
    }
    let end = end.expect("an end event");
    assert_eq!(end["state"], "done", "{end}");
    assert!(kinds.iter().filter(|k| *k == "progress").count() >= 2, "progress events: {kinds:?}");
    assert!(iterations.windows(2).all(|w| w[0] <= w[1]) && iterations.last() > iterations.first(), "{iterations:?}");
    // The unmasking steps count up to the sampler's 10 (events in between may coalesce).
    assert!(steps.windows(2).all(|w| w[0] <= w[1]) && steps.last() == Some(&10), "{steps:?}");
    // The errors so far fall as the optimisation runs, to the report's.
    assert!(worst.len() >= 2 && worst[0] > 2.0 * worst[worst.len() - 1], "worst target error along the events: {worst:?}");

    // The summary matches the joints file: the pelvis where the report says it is.
    let job = get(&agent, &format!("{base}/api/jobs/{id}")).json();
    let summary = &job["summary"];
    assert_eq!(summary["targets"], 2);
    let worst = summary["worst_error_m"].as_f64().unwrap();
    assert!(worst < 0.01, "accurate puts both targets within 1 cm: {summary}");
    let joints = get(&agent, &format!("{base}/api/jobs/{id}/joints.npy"));
    assert_eq!(joints.status, 200);
    let npy = npyz::NpyFile::new(&joints.body[..]).unwrap();
    assert_eq!(npy.shape(), &[80, 22, 3]);
    let values: Vec<f32> = npy.into_vec().unwrap();
    let pelvis = &values[79 * 66..79 * 66 + 3];
    let off = ((pelvis[0] - 0.0).powi(2) + (pelvis[1] - 0.93).powi(2) + (pelvis[2] - 1.5).powi(2)).sqrt() as f64;
    assert!(off <= worst + 1e-4, "the pelvis is {off} m off, the report's worst {worst}");
    let report = get(&agent, &format!("{base}/api/jobs/{id}/report.json")).json();
    assert_eq!(report["targets"].as_array().unwrap().len(), 2);
    let control = get(&agent, &format!("{base}/api/jobs/{id}/control.json")).json();
    assert_eq!(control["text"], "a person walks forward");
    let bvh = get(&agent, &format!("{base}/api/jobs/{id}/motion.bvh"));
    assert!(bvh.body.starts_with(b"HIERARCHY") && String::from_utf8_lossy(&bvh.body).contains("Frames: 80"));
    let html = get(&agent, &format!("{base}/api/jobs/{id}/motion.html"));
    assert!(String::from_utf8_lossy(&html.body).contains("a person walks forward"));
    let features = get(&agent, &format!("{base}/api/jobs/{id}/features.npy"));
    assert_eq!(npyz::NpyFile::new(&features.body[..]).unwrap().shape(), &[80, 263]);
    // A BVH upload: the CMU take's joints in the control files' frame, for the page's targets.
    let cmu = std::fs::read(maskcontrol_pipeline::home::home().join("tests/data/cmu/01_01-6s.bvh")).unwrap();
    let joints = post(&agent, &format!("{base}/api/bvh?preset=cmu"), &cmu).json();
    assert_eq!((joints["fps"].as_f64(), joints["frames"].as_u64()), (Some(20.0), Some(119)), "{}", joints["error"]);
    let start = &joints["joints"][0][0];
    assert!(start[0].as_f64().unwrap().abs() < 1e-3 && start[2].as_f64().unwrap().abs() < 1e-3, "{start}");
    let wrong = post(&agent, &format!("{base}/api/bvh?preset=bandai-namco"), &cmu);
    assert!(wrong.status == 400 && wrong.json()["error"].as_str().unwrap().contains("lacks"));
    // A page for the studio itself.
    let page = get(&agent, &format!("{base}/"));
    assert!(page.status == 200 && String::from_utf8_lossy(&page.body).contains("MaskControl studio"));
    server.stop().unwrap();
}

#[test]
fn cancel_time_limit_and_a_full_queue() {
    // One worker, two places in the queue, 3 s per job: `paper-accurate` (AdamW after every
    // unmasking step, 1,600 iterations) takes longer.
    let server = server(limits(1, 2, 3));
    let base = format!("http://{}", server.addr);
    let agent = agent();
    let submit = |preset: &str, seed| post(&agent, &format!("{base}/api/jobs"), walk(preset, seed).as_bytes());
    let id = |a: &Answer| a.json()["id"].as_str().unwrap().to_string();
    let slow = submit("paper-accurate", 1);
    assert_eq!(slow.status, 202);
    // Wait until it runs, so that the next two wait in the queue.
    while get(&agent, &format!("{base}/api/jobs/{}", id(&slow))).json()["state"] == "queued" {
        std::thread::sleep(Duration::from_millis(50));
    }
    let (second, third) = (submit("paper-accurate", 2), submit("fast", 3));
    assert_eq!((second.status, third.status), (202, 202));
    let full = submit("fast", 4);
    assert_eq!(full.status, 429, "{}", String::from_utf8_lossy(&full.body));
    assert!(full.retry_after.as_deref().and_then(|s| s.parse::<u64>().ok()).is_some_and(|s| s >= 1), "{:?}", full.retry_after);
    assert!(full.json()["error"].as_str().unwrap().contains("queue is full"));

    // A queued job cancelled leaves the queue at once.
    let third_id = id(&third);
    let cancelled = delete(&agent, &format!("{base}/api/jobs/{third_id}"));
    assert_eq!((cancelled.status, cancelled.json()["state"].as_str()), (200, Some("cancelled")));
    // Its files never come.
    assert_eq!(get(&agent, &format!("{base}/api/jobs/{third_id}/joints.npy")).status, 409);

    // The slow job is stopped by the time limit.
    let timed_out = wait(&agent, &base, &id(&slow), Duration::from_secs(60));
    assert_eq!(timed_out["state"], "timed_out", "{timed_out}");
    assert!(timed_out["error"].as_str().unwrap().contains("limit"));
    assert!(timed_out["seconds"].as_f64().unwrap() < 10.0, "{timed_out}");

    // The second one runs next; cancelled while running, it stops within a few seconds.
    let second_id = id(&second);
    while get(&agent, &format!("{base}/api/jobs/{second_id}")).json()["state"] != "running" {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(delete(&agent, &format!("{base}/api/jobs/{second_id}")).status, 200);
    let stopped = wait(&agent, &base, &second_id, Duration::from_secs(20));
    assert_eq!(stopped["state"], "cancelled", "{stopped}");
    assert!(stopped["seconds"].as_f64().unwrap() < 3.0, "{stopped}");

    // The server still serves.
    let after = submit("off", 5);
    assert_eq!(after.status, 202);
    assert_eq!(wait(&agent, &base, &id(&after), Duration::from_secs(60))["state"], "done");
    server.stop().unwrap();
}

#[test]
fn every_client_error_is_a_4xx_that_says_what_is_wrong() {
    let server = server(limits(1, 4, 60));
    let base = format!("http://{}", server.addr);
    let agent = agent();
    let jobs = format!("{base}/api/jobs");
    let refused = |body: &str, says: &str| {
        let a = post(&agent, &jobs, body.as_bytes());
        assert_eq!(a.status, 400, "{body}: {}", String::from_utf8_lossy(&a.body));
        let error = a.json()["error"].as_str().unwrap().to_string();
        assert!(error.contains(says), "{body}: {error:?} does not say {says:?}");
    };
    refused("", "EOF");
    refused("{\"control\": ", "EOF");
    refused("[1, 2]", "the request");
    refused(r#"{"control": {"version": 2, "text": "x"}}"#, "version 2");
    refused(r#"{"control": {"version": 1, "text": "x", "targets": [{"joint": "tail", "frame": 0, "position": [0, 1, 0]}]}}"#, "tail");
    refused(r#"{"control": {"version": 1, "text": "x", "length": 3000}}"#, "length 3000");
    refused(
        r#"{"control": {"version": 1, "text": "x", "length": 80, "targets": [{"joint": 0, "frame": 80, "position": [0, 1, 0]}]}}"#,
        "frame 80",
    );
    refused(
        r#"{"control": {"version": 1, "text": "x", "targets": [{"joint": 0, "frame": 0, "position": ["NaN", 1, 0]}]}}"#,
        "string \"NaN\"",
    );
    refused(
        r#"{"control": {"version": 1, "text": "x", "targets": [{"joint": 0, "frame": 0, "position": [1e999, 1, 0]}]}}"#,
        "number out of range",
    );
    refused(r#"{"control": {"version": 1, "text": "x"}, "preset": 3}"#, "preset");
    refused(r#"{"control": {"version": 1, "text": "x"}, "out": "/tmp/x"}"#, "unknown field `out`");
    refused(r#"{"control": {"version": 1, "text": "  "}}"#, "\"text\"");
    refused(&format!("{}{}", "[".repeat(5000), "]".repeat(5000)), "recursion limit");

    let big = format!("{{\"control\": {{\"version\": 1, \"text\": \"{}\"}}}}", "a".repeat(1 << 20));
    assert_eq!(post(&agent, &jobs, big.as_bytes()).status, 413);
    assert_eq!(get(&agent, &format!("{base}/api/jobs/0123456789abcdef")).status, 404);
    assert_eq!(get(&agent, &format!("{base}/api/jobs/../../etc/passwd")).status, 404);
    assert_eq!(get(&agent, &format!("{base}/api/nothing")).status, 404);
    assert_eq!(delete(&agent, &format!("{base}/api/jobs/nope")).status, 404);
    assert_eq!(get(&agent, &jobs).status, 405);
    let bvh = post(&agent, &format!("{base}/api/bvh"), b"HIERARCHY\nROOT Hips\n{");
    assert_eq!(bvh.status, 400);
    assert!(bvh.json()["error"].as_str().unwrap().contains("BVH"));
    let job = post(&agent, &jobs, walk("off", 1).as_bytes());
    let id = job.json()["id"].as_str().unwrap().to_string();
    assert_eq!(get(&agent, &format!("{base}/api/jobs/{id}/secret.txt")).status, 404);
    assert_eq!(wait(&agent, &base, &id, Duration::from_secs(60))["state"], "done");
    server.stop().unwrap();
}
