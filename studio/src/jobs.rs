//! The job queue: a bounded queue in front of a pool of worker threads, each job with a time
//! limit and a cancel flag, finished jobs kept for a bounded time and count.
//!
//! Generation is CPU-bound and synchronous, so workers are OS threads, not tasks; the async
//! side only reads snapshots (a `watch` channel per job, which the server-sent events follow).
//! A running job stops at its next optimisation iteration when it is cancelled or out of time:
//! the progress callback unwinds with [`Stop`] (`resume_unwind`, which skips the panic hook)
//! and the worker catches it. The generator holds no lock and no state across a call, so
//! nothing is left half-done.

use std::collections::{HashMap, VecDeque};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use maskcontrol_control::Tick;
use serde::Serialize;
use tokio::sync::watch;

use crate::engine::{Artifacts, Engine, JobRequest, Plan, Summary};

/// How much the server takes on.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Worker threads (jobs generated at once).
    pub workers: usize,
    /// Jobs waiting beyond the running ones; more are answered 429.
    pub queue: usize,
    /// A running job is stopped after this long.
    pub job_time: Duration,
    /// Finished jobs kept (their files included); the oldest go first.
    pub keep_jobs: usize,
    /// A finished job is dropped this long after it ended.
    pub keep_time: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        // One job's tensors are small (batch 1): its kernels leave cores idle, so a worker per
        // core nearly doubles the jobs per minute on two cores, and more workers add nothing
        // (BENCHMARKS.md, "The studio").
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self { workers: cores, queue: 16, job_time: Duration::from_secs(300), keep_jobs: 100, keep_time: Duration::from_secs(3600) }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
    TimedOut,
}

impl State {
    pub fn finished(self) -> bool {
        !matches!(self, State::Queued | State::Running)
    }
}

impl Snapshot {
    /// The job ended in `state`; a finished job's stage is its state's name.
    fn end(&mut self, state: State) {
        self.state = state;
        self.stage = match state {
            State::Done => "done",
            State::Cancelled => "cancelled",
            State::TimedOut => "timed out",
            _ => "failed",
        };
    }
}

/// What a job is doing, as `GET /api/jobs/{id}` and its events say.
#[derive(Clone, Debug, Serialize)]
pub struct Snapshot {
    pub id: String,
    pub state: State,
    pub text: String,
    pub frames: usize,
    pub preset: &'static str,
    pub seed: u64,
    /// Optimisation iterations run, out of at most `planned`.
    pub iterations: u64,
    pub planned: u64,
    /// Where the generation is: "queued", "unmasking", "final latent", "polish", "body".
    pub stage: &'static str,
    /// The unmasking step under way or last run, of `steps` (0 before the first).
    pub step: usize,
    pub steps: usize,
    /// Seconds since the job started running (0 while queued).
    pub seconds: f64,
    /// The target errors (m) after the last optimisation iteration so far: the mean over the
    /// targets and the worst.
    pub mean_error_m: Option<f64>,
    pub worst_error_m: Option<f64>,
    pub error: Option<String>,
    pub summary: Option<Summary>,
}

pub struct Job {
    pub id: String,
    pub request: JobRequest,
    plan: Plan,
    cancel: AtomicBool,
    snapshot: watch::Sender<Snapshot>,
    artifacts: OnceLock<Artifacts>,
}

impl Job {
    pub fn snapshot(&self) -> Snapshot {
        self.snapshot.borrow().clone()
    }

    pub fn subscribe(&self) -> watch::Receiver<Snapshot> {
        self.snapshot.subscribe()
    }

    /// The files of a job that is done.
    pub fn artifacts(&self) -> Option<&Artifacts> {
        self.artifacts.get()
    }

    fn update(&self, f: impl FnOnce(&mut Snapshot)) {
        self.snapshot.send_modify(f);
    }
}

/// Why a submission was turned away.
#[derive(Debug, PartialEq)]
pub enum Full {
    /// The queue holds `Limits::queue` jobs; try again in about this many seconds.
    Queue {
        retry_after_s: u64,
    },
    ShuttingDown,
}

/// Why a running job was stopped (the payload its progress callback unwinds with).
#[derive(Debug, Clone, Copy)]
enum Stop {
    Cancelled,
    OutOfTime,
}

struct Inner {
    jobs: HashMap<String, Arc<Job>>,
    queue: VecDeque<Arc<Job>>,
    /// Finished jobs' ids and when they ended, oldest first.
    finished: VecDeque<(String, Instant)>,
    running: usize,
    stopping: bool,
    /// Seconds the last jobs took to run, for a Retry-After.
    recent_seconds: f64,
}

pub struct Jobs {
    inner: Mutex<Inner>,
    wake: Condvar,
    limits: Limits,
}

impl Jobs {
    pub fn new(limits: Limits) -> Arc<Self> {
        Arc::new(Self {
            inner: Mutex::new(Inner {
                jobs: HashMap::new(),
                queue: VecDeque::new(),
                finished: VecDeque::new(),
                running: 0,
                stopping: false,
                recent_seconds: 10.0,
            }),
            wake: Condvar::new(),
            limits,
        })
    }

    pub fn limits(&self) -> Limits {
        self.limits
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A worker that panicked outside a job's catch (none should) must not take the server down.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queue a checked request; its id is the server's own (random, never the client's).
    pub fn submit(&self, request: JobRequest, plan: Plan) -> Result<Arc<Job>, Full> {
        let mut inner = self.lock();
        self.evict(&mut inner);
        if inner.stopping {
            return Err(Full::ShuttingDown);
        }
        if inner.queue.len() >= self.limits.queue {
            let ahead = (inner.queue.len() + inner.running) as f64 / self.limits.workers as f64;
            return Err(Full::Queue { retry_after_s: (ahead * inner.recent_seconds).ceil().clamp(1.0, 600.0) as u64 });
        }
        let id = loop {
            let id = format!("{:016x}", rand::random::<u64>());
            if !inner.jobs.contains_key(&id) {
                break id;
            }
        };
        let snapshot = Snapshot {
            id: id.clone(),
            state: State::Queued,
            text: request.text.clone(),
            frames: request.frames,
            preset: request.preset.name(),
            seed: request.seed,
            iterations: 0,
            planned: plan.planned,
            step: 0,
            steps: plan.steps,
            stage: "queued",
            seconds: 0.0,
            mean_error_m: None,
            worst_error_m: None,
            error: None,
            summary: None,
        };
        let job = Arc::new(Job {
            id: id.clone(),
            request,
            plan,
            cancel: AtomicBool::new(false),
            snapshot: watch::Sender::new(snapshot),
            artifacts: OnceLock::new(),
        });
        inner.jobs.insert(id, job.clone());
        inner.queue.push_back(job.clone());
        drop(inner);
        self.wake.notify_one();
        Ok(job)
    }

    pub fn get(&self, id: &str) -> Option<Arc<Job>> {
        self.lock().jobs.get(id).cloned()
    }

    /// Jobs ahead of `id` in the queue (`None` once it left the queue).
    pub fn position(&self, id: &str) -> Option<usize> {
        self.lock().queue.iter().position(|j| j.id == id)
    }

    /// Cancel a job: a queued one leaves the queue at once, a running one stops at its next
    /// iteration. `None` for an unknown id.
    pub fn cancel(&self, id: &str) -> Option<Snapshot> {
        let mut inner = self.lock();
        let job = inner.jobs.get(id).cloned()?;
        job.cancel.store(true, Ordering::SeqCst);
        if let Some(k) = inner.queue.iter().position(|j| j.id == id) {
            inner.queue.remove(k);
            job.update(|s| s.end(State::Cancelled));
            inner.finished.push_back((job.id.clone(), Instant::now()));
        }
        Some(job.snapshot())
    }

    /// (queued, running, kept) job counts.
    pub fn counts(&self) -> (usize, usize, usize) {
        let inner = self.lock();
        (inner.queue.len(), inner.running, inner.jobs.len())
    }

    /// Drop finished jobs beyond the kept count or older than the kept time.
    fn evict(&self, inner: &mut Inner) {
        let now = Instant::now();
        while let Some((id, ended)) = inner.finished.front().cloned() {
            if inner.finished.len() <= self.limits.keep_jobs && now.duration_since(ended) < self.limits.keep_time {
                break;
            }
            inner.finished.pop_front();
            inner.jobs.remove(&id);
        }
    }

    /// Start the workers; they run until [`Jobs::stop`].
    pub fn start(self: &Arc<Self>, engine: Arc<Engine>) -> Vec<std::thread::JoinHandle<()>> {
        (0..self.limits.workers.max(1))
            .map(|k| {
                let (jobs, engine) = (self.clone(), engine.clone());
                std::thread::Builder::new()
                    .name(format!("studio-worker-{k}"))
                    .spawn(move || {
                        while let Some(job) = jobs.next() {
                            jobs.run(&engine, &job)
                        }
                    })
                    .expect("a worker thread starts")
            })
            .collect()
    }

    /// Refuse new jobs, cancel the queued ones, and let the workers end after their current job.
    pub fn stop(&self) {
        let mut inner = self.lock();
        inner.stopping = true;
        for job in std::mem::take(&mut inner.queue) {
            job.update(|s| s.end(State::Cancelled));
        }
        for job in inner.jobs.values() {
            job.cancel.store(true, Ordering::SeqCst);
        }
        drop(inner);
        self.wake.notify_all();
    }

    /// The next queued job, waiting for one; `None` when stopping.
    fn next(&self) -> Option<Arc<Job>> {
        let mut inner = self.lock();
        loop {
            if inner.stopping {
                return None;
            }
            if let Some(job) = inner.queue.pop_front() {
                inner.running += 1;
                return Some(job);
            }
            inner = self.wake.wait(inner).unwrap_or_else(|e| e.into_inner());
        }
    }

    fn run(&self, engine: &Engine, job: &Job) {
        let started = Instant::now();
        let deadline = started + self.limits.job_time;
        job.update(|s| {
            s.state = State::Running;
            s.stage = "unmasking";
        });
        let mut done = 0u64;
        let mut progress = |tick: Tick| {
            done += tick.iterations;
            job.update(|s| {
                s.iterations = done;
                s.stage = job.plan.stage(done);
                s.seconds = started.elapsed().as_secs_f64();
                if let Some((mean, worst)) = tick.errors {
                    (s.mean_error_m, s.worst_error_m) = (Some(mean), Some(worst));
                }
                if let Some((step, _)) = tick.unmasking {
                    s.step = step + 1;
                }
            });
            if job.cancel.load(Ordering::SeqCst) {
                resume_unwind(Box::new(Stop::Cancelled));
            }
            if Instant::now() > deadline {
                resume_unwind(Box::new(Stop::OutOfTime));
            }
        };
        let outcome = catch_unwind(AssertUnwindSafe(|| engine.run(&job.request, &mut progress)));
        let seconds = started.elapsed().as_secs_f64();
        let (state, error) = match outcome {
            Ok(Ok(artifacts)) => {
                let summary = artifacts.summary.clone();
                let _ = job.artifacts.set(artifacts);
                job.update(|s| s.summary = Some(summary));
                (State::Done, None)
            }
            Ok(Err(e)) => (State::Failed, Some(e.to_string())),
            Err(payload) => match payload.downcast_ref::<Stop>() {
                Some(Stop::Cancelled) => (State::Cancelled, None),
                Some(Stop::OutOfTime) => (
                    State::TimedOut,
                    Some(format!("stopped after {:.0} s, the server's limit per job", self.limits.job_time.as_secs_f64())),
                ),
                None => (State::Failed, Some(format!("internal error: {}", panic_message(&*payload)))),
            },
        };
        job.update(|s| {
            s.end(state);
            s.error = error;
            s.seconds = seconds;
        });
        let mut inner = self.lock();
        inner.running -= 1;
        inner.recent_seconds = 0.8 * inner.recent_seconds + 0.2 * seconds;
        inner.finished.push_back((job.id.clone(), Instant::now()));
        self.evict(&mut inner);
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a worker panicked".into())
}
