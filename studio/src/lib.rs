//! The MaskControl studio: a web server on the loopback interface with one embedded page
//! (type a prompt, draw a pelvis path on the floor, pin a joint at a frame, add obstacles,
//! watch the motion) and the JSON job API behind it.
//!
//! - [`engine`]: a request checked as the CLI checks a control file, and one job's generation
//!   into every file the API hands out (in memory);
//! - [`jobs`]: the bounded queue, the worker threads, cancel and time limits, retention;
//! - [`api`]: the routes (axum on tokio) and their errors.
//!
//! The models are loaded once ([`maskcontrol_pipeline::Generator`]); nothing here reads a path
//! a client sent.

pub mod api;
pub mod engine;
pub mod jobs;

use std::net::SocketAddr;
use std::sync::Arc;

pub use engine::{Engine, JobRequest};
pub use jobs::{Jobs, Limits};

/// A server that is running: its address, and how to stop it.
pub struct Server {
    pub addr: SocketAddr,
    pub jobs: Arc<Jobs>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    workers: Vec<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Bind `addr` (port 0: any free port) and serve on a thread of its own, `limits.workers`
    /// worker threads generating.
    pub fn start(engine: Engine, model: String, limits: Limits, addr: SocketAddr) -> std::io::Result<Self> {
        let engine = Arc::new(engine);
        let jobs = Jobs::new(limits);
        let workers = jobs.start(engine.clone());
        let app = api::router(api::App { jobs: jobs.clone(), engine, model });
        let listener = std::net::TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new().name("studio-http".into()).spawn(move || {
            // The async side only parses, queues and streams: two threads are plenty.
            let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
            runtime.block_on(async move {
                let listener = tokio::net::TcpListener::from_std(listener)?;
                axum::serve(listener, app)
                    .with_graceful_shutdown(async move {
                        let _ = rx.await;
                    })
                    .await
            })
        })?;
        Ok(Self { addr, jobs, shutdown: Some(tx), thread: Some(thread), workers })
    }

    /// Serve until Ctrl-C, then stop.
    pub fn run_until_interrupted(mut self) -> std::io::Result<()> {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        runtime.block_on(async {
            let _ = tokio::signal::ctrl_c().await;
        });
        self.stop_inner()
    }

    /// Stop accepting, cancel what is queued or running, and wait for the threads.
    pub fn stop(mut self) -> std::io::Result<()> {
        self.stop_inner()
    }

    fn stop_inner(&mut self) -> std::io::Result<()> {
        self.jobs.stop();
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(std::io::Error::other("the HTTP thread panicked")),
            None => Ok(()),
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.stop_inner();
    }
}
