//! The HTTP surface: the page, and the JSON API it uses (scripts can use it too).
//!
//! | Route | Answer |
//! |---|---|
//! | `GET /` | the studio page (everything embedded) |
//! | `GET /api/info` | joints, presets, lengths, limits |
//! | `POST /api/jobs` | `{"control": <control file v1>, "preset", "seed", "regularizer"}` -> 202 and the job |
//! | `GET /api/jobs/{id}` | the job: state, progress, the summary when done |
//! | `GET /api/jobs/{id}/events` | server-sent events: `progress` snapshots, then `end` |
//! | `GET /api/jobs/{id}/{file}` | `report.json`, `joints.npy`, `features.npy`, `motion.bvh`, `control.json`, `motion.html` |
//! | `DELETE /api/jobs/{id}` | cancel |
//! | `POST /api/bvh?preset=P` | a BVH file's joints at 20 fps in the control files' frame |
//!
//! Errors are `{"error": "..."}`: 400 for a request the CLI would refuse (same messages), 404,
//! 409 for a job's file before it is done, 413 for a body over the limit, 429 with a
//! `Retry-After` when the queue is full. No path ever comes from a client: files are looked up
//! by a fixed name in the job's memory.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures_util::Stream;
use maskcontrol_control::Preset;
use maskcontrol_motion::JOINT_NAMES;
use serde::Deserialize;

use crate::engine::{joints_of_bvh, Engine, JobRequest};
use crate::jobs::{Full, Jobs};

/// The largest job request (a control file of 196 frames x 22 joints is about 150 kB).
pub const MAX_JOB_BODY: usize = 1 << 20;
/// The largest BVH upload (a minute of 120 fps mocap is 5-8 MB).
pub const MAX_BVH_BODY: usize = 16 << 20;

const PAGE: &str = include_str!("../assets/studio.html");

#[derive(Clone)]
pub struct App {
    pub jobs: Arc<Jobs>,
    pub engine: Arc<Engine>,
    /// What `/api/info` says the model is (its folder's name).
    pub model: String,
}

pub fn router(app: App) -> Router {
    let api = Router::new()
        .route("/api/info", get(info))
        .route("/api/jobs", post(submit).layer(DefaultBodyLimit::max(MAX_JOB_BODY)))
        .route("/api/jobs/{id}", get(job).delete(cancel))
        .route("/api/jobs/{id}/events", get(events))
        .route("/api/jobs/{id}/{file}", get(file))
        .route("/api/bvh", post(bvh).layer(DefaultBodyLimit::max(MAX_BVH_BODY)));
    Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .merge(api)
        .fallback(|| async { error(StatusCode::NOT_FOUND, "no such page or API route".into()) })
        .with_state(app)
}

fn error(status: StatusCode, message: String) -> Response {
    (status, Json(serde_json::json!({ "error": message }))).into_response()
}

fn no_job(id: &str) -> Response {
    error(StatusCode::NOT_FOUND, format!("no job {id:?} (finished jobs are kept for a while, then dropped)"))
}

async fn info(State(app): State<App>) -> Json<serde_json::Value> {
    let lengths = app.engine.lengths();
    let limits = app.jobs.limits();
    let (queued, running, kept) = app.jobs.counts();
    let presets: Vec<&str> = Preset::OPTIMIZING.iter().chain(&[Preset::Off]).map(|p| p.name()).collect();
    Json(serde_json::json!({
        "model": app.model,
        "joints": JOINT_NAMES,
        "regularizer_joints": app.engine.regularizer_joints(),
        "presets": presets,
        "default_preset": Preset::Accurate.name(),
        "lengths": { "min": lengths.min_frames, "max": lengths.max_frames, "multiple": lengths.multiple },
        "fps": maskcontrol_data::humanml3d::FPS,
        "limits": {
            "workers": limits.workers, "queue": limits.queue, "job_seconds": limits.job_time.as_secs_f64(),
            "keep_jobs": limits.keep_jobs, "max_body_bytes": MAX_JOB_BODY,
        },
        "jobs": { "queued": queued, "running": running, "kept": kept },
    }))
}

async fn submit(State(app): State<App>, body: Bytes) -> Response {
    let request = match JobRequest::parse(&body, &app.engine.lengths()) {
        Ok(r) => r,
        Err(refused) => return error(StatusCode::BAD_REQUEST, refused.0),
    };
    let plan = app.engine.plan(&request);
    match app.jobs.submit(request, plan) {
        Ok(job) => {
            let location = HeaderValue::from_str(&format!("/api/jobs/{}", job.id)).expect("an id is hex");
            (StatusCode::ACCEPTED, [(header::LOCATION, location)], Json(job.snapshot())).into_response()
        }
        Err(Full::Queue { retry_after_s }) => {
            let mut r =
                error(StatusCode::TOO_MANY_REQUESTS, format!("the queue is full ({} jobs); try again later", app.jobs.limits().queue));
            r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(retry_after_s));
            r
        }
        Err(Full::ShuttingDown) => error(StatusCode::SERVICE_UNAVAILABLE, "the server is shutting down".into()),
    }
}

async fn job(State(app): State<App>, Path(id): Path<String>) -> Response {
    let Some(job) = app.jobs.get(&id) else { return no_job(&id) };
    let mut value = serde_json::to_value(job.snapshot()).expect("a snapshot serialises");
    value["queue_position"] = serde_json::json!(app.jobs.position(&id));
    Json(value).into_response()
}

async fn cancel(State(app): State<App>, Path(id): Path<String>) -> Response {
    match app.jobs.cancel(&id) {
        Some(snapshot) => Json(snapshot).into_response(),
        None => no_job(&id),
    }
}

async fn events(State(app): State<App>, Path(id): Path<String>) -> Response {
    let Some(job) = app.jobs.get(&id) else { return no_job(&id) };
    Sse::new(snapshots(job.subscribe())).keep_alive(KeepAlive::new().interval(Duration::from_secs(10))).into_response()
}

/// The job's snapshot now and on every change (changes in between coalesce), as `progress`
/// events, ending with one `end` event once the job has finished.
fn snapshots(rx: tokio::sync::watch::Receiver<crate::jobs::Snapshot>) -> impl Stream<Item = Result<Event, Infallible>> {
    futures_util::stream::unfold((rx, true, false), |(mut rx, first, ended)| async move {
        if ended || (!first && rx.changed().await.is_err()) {
            return None;
        }
        let snapshot = rx.borrow_and_update().clone();
        let end = snapshot.state.finished();
        let event = Event::default().event(if end { "end" } else { "progress" }).json_data(&snapshot).expect("a snapshot serialises");
        Some((Ok(event), (rx, false, end)))
    })
}

async fn file(State(app): State<App>, Path((id, name)): Path<(String, String)>) -> Response {
    let Some(job) = app.jobs.get(&id) else { return no_job(&id) };
    let known = ["report.json", "joints.npy", "features.npy", "motion.bvh", "control.json", "motion.html"];
    if !known.contains(&name.as_str()) {
        return error(StatusCode::NOT_FOUND, format!("a job has no file {name:?} (files: {})", known.join(", ")));
    }
    let Some(a) = job.artifacts() else {
        let state = job.snapshot().state;
        return error(StatusCode::CONFLICT, format!("job {id} is {state:?}, not done: its files come when it is"));
    };
    let (bytes, kind): (Vec<u8>, &str) = match name.as_str() {
        "report.json" => (a.report_json.clone().into_bytes(), "application/json"),
        "control.json" => (a.control_json.clone().into_bytes(), "application/json"),
        "joints.npy" => (a.joints_npy.clone(), "application/octet-stream"),
        "features.npy" => (a.features_npy.clone(), "application/octet-stream"),
        "motion.bvh" => (a.bvh.clone().into_bytes(), "text/plain; charset=utf-8"),
        _ => (a.motion_html.clone().into_bytes(), "text/html; charset=utf-8"),
    };
    let disposition = if name == "motion.html" { "inline".to_string() } else { format!("attachment; filename=\"{id}-{name}\"") };
    ([(header::CONTENT_TYPE, kind.to_string()), (header::CONTENT_DISPOSITION, disposition)], bytes).into_response()
}

#[derive(Deserialize)]
struct BvhQuery {
    #[serde(default = "bandai")]
    preset: String,
}

fn bandai() -> String {
    "bandai-namco".into()
}

async fn bvh(Query(q): Query<BvhQuery>, body: Bytes) -> Response {
    let Ok(text) = std::str::from_utf8(&body) else {
        return error(StatusCode::BAD_REQUEST, "the BVH file is not UTF-8 text".into());
    };
    let text = text.to_string();
    // Parsing a long take is milliseconds to a second: off the async threads.
    let joints = tokio::task::spawn_blocking(move || joints_of_bvh(&text, &q.preset)).await;
    match joints {
        Ok(Ok(j)) => {
            let frames: Vec<Vec<[f64; 3]>> =
                j.frames.iter().map(|f| f.iter().map(|p| p.map(|v| (v * 1e4).round() / 1e4)).collect()).collect();
            Json(serde_json::json!({ "fps": maskcontrol_data::humanml3d::FPS, "frames": frames.len(), "joints": frames })).into_response()
        }
        Ok(Err(refused)) => error(StatusCode::BAD_REQUEST, refused.0),
        Err(_) => error(StatusCode::INTERNAL_SERVER_ERROR, "the BVH conversion failed".into()),
    }
}
