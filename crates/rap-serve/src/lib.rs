//! `rap serve`: the planning dialogue as an HTTP API (JSON, server-sent events) and one
//! web page compiled into the binary, as another front-end of the core's session.
//!
//! - [`live`]: the sessions: a task each, the log on disk as the source of truth,
//!   resumed after a restart.
//! - [`api`]: routes, the token, errors, the event stream.

#![warn(missing_docs)]

pub mod api;
pub mod live;
pub mod sessions;
mod view;
pub mod world;

pub use sessions::{NewSession, Sessions};
pub use view::State;

use rap_core::Model;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

/// How a server is set up.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Where to listen.
    pub listen: SocketAddr,
    /// The token API calls must carry; required unless `listen` is a loopback address.
    pub token: Option<String>,
    /// The folder of session logs.
    pub sessions_dir: PathBuf,
    /// Most sessions under way at once.
    pub max_sessions: usize,
    /// What every session starts from (robot, strategy, scene, limits, sampling, check):
    /// a request gives the command and may change strategy, scene and limits.
    pub template: rap_core::SessionConfig,
    /// How long an API call other than the event stream may take, body included.
    pub call_limit: std::time::Duration,
    /// The household memory the sessions share, when it is on.
    pub memory: Option<live::MemoryOptions>,
    /// Calibrated clarification (`--clarify calibrated`): each session's options are
    /// scored before its first plan.
    pub calibration: Option<rap_core::clarify::Calibration>,
    /// How long a session may wait for answers before it is parked (its task ended, its
    /// log kept; answering resumes it).
    pub idle_timeout: std::time::Duration,
    /// The simulator sessions may name a task of (`rap serve --virtualhome`).
    pub simulator: Option<world::SharedSimulator>,
}

/// The default of [`ServeOptions::idle_timeout`]: an hour.
pub const IDLE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3_600);

/// The default of [`ServeOptions::call_limit`].
pub const CALL_LIMIT: std::time::Duration = std::time::Duration::from_secs(30);

/// The shortest token taken: anything shorter is guessed.
pub const MIN_TOKEN: usize = 16;

/// Whether a server may start with these options: away from the loopback address it
/// needs a token, and a token must not be trivially short.
pub fn check_options(listen: &SocketAddr, token: Option<&str>) -> Result<(), String> {
    match token {
        Some(t) if t.chars().count() < MIN_TOKEN => Err(format!(
            "The token is shorter than {MIN_TOKEN} characters; use a long random one (e.g. openssl rand -hex 24)."
        )),
        None if !listen.ip().is_loopback() => Err(format!(
            "Listening on {listen} lets anyone who can reach this machine plan with your model: \
             set a token in the environment and name it with --token-env (e.g. RAP_TOKEN=$(openssl rand -hex 24))."
        )),
        _ => Ok(()),
    }
}

/// A server that is listening.
pub struct Server {
    /// The address it listens on (with the port the system gave, for port 0).
    pub addr: SocketAddr,
    /// Its sessions.
    pub sessions: Arc<Sessions>,
    task: tokio::task::JoinHandle<()>,
    parker: tokio::task::JoinHandle<()>,
    stop: Arc<tokio::sync::Notify>,
}

impl Server {
    /// Loads the sessions folder (resuming what was not over), binds and starts serving.
    pub async fn start(model: Arc<dyn Model>, options: ServeOptions) -> Result<Server, String> {
        check_options(&options.listen, options.token.as_deref())?;
        let sessions = Sessions::load(
            model,
            options.template,
            &options.sessions_dir,
            options.max_sessions,
            options.memory,
            options.calibration,
            options.simulator,
        )?;
        let listener = tokio::net::TcpListener::bind(options.listen)
            .await
            .map_err(|e| format!("Cannot listen on {}: {e}.", options.listen))?;
        let addr = listener
            .local_addr()
            .map_err(|e| format!("Cannot listen on {}: {e}.", options.listen))?;
        let app = api::router(api::AppState {
            sessions: sessions.clone(),
            token: options.token.map(Into::into),
            call_limit: options.call_limit,
        });
        let stop = Arc::new(tokio::sync::Notify::new());
        let task = tokio::spawn(accept(listener, app, stop.clone(), options.call_limit));
        let parker = tokio::spawn(park_idle(sessions.clone(), options.idle_timeout));
        Ok(Server {
            addr,
            sessions,
            task,
            parker,
            stop,
        })
    }

    /// Stops listening and ends every session's task, leaving the logs as they are, as a
    /// server that goes down does: a new server on the same folder resumes them. Every
    /// connection closes, so that clients reconnect to whatever listens next; returns
    /// once the address is free.
    pub async fn shutdown(mut self) {
        self.parker.abort();
        self.sessions.shutdown();
        self.stop.notify_one();
        let task = &mut self.task;
        if tokio::time::timeout(std::time::Duration::from_secs(5), &mut *task)
            .await
            .is_err()
        {
            task.abort();
            let _ = task.await;
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.task.abort();
        self.parker.abort();
        self.sessions.shutdown();
    }
}

/// Parks the sessions that have waited for answers longer than `limit`, looking a few
/// times per `limit` (at most every 30 seconds).
async fn park_idle(sessions: Arc<Sessions>, limit: std::time::Duration) {
    let every = (limit / 4).clamp(
        std::time::Duration::from_millis(10),
        std::time::Duration::from_secs(30),
    );
    loop {
        tokio::time::sleep(every).await;
        sessions.park_idle(limit);
    }
}

/// Accepts connections until told to stop, then closes them all. Each connection gets
/// TCP_NODELAY (without it a streamed piece waits for the client's delayed ACK of the
/// previous write, 40 ms on Linux) and a limit on reading a request's headers, which
/// `axum::serve` does not set: a client that sends them byte by byte is cut off.
async fn accept(
    listener: tokio::net::TcpListener,
    app: axum::Router,
    stop: Arc<tokio::sync::Notify>,
    header_limit: std::time::Duration,
) {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    let mut connections = tokio::task::JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                // A failed accept (out of descriptors, a reset) is the client's or passes.
                let Ok((tcp, _)) = accepted else { continue };
                let _ = tcp.set_nodelay(true);
                let service = hyper_util::service::TowerToHyperService::new(app.clone());
                connections.spawn(async move {
                    let mut builder = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
                    builder.http1().timer(TokioTimer::new()).header_read_timeout(header_limit);
                    let _ = builder.serve_connection_with_upgrades(TokioIo::new(tcp), service).await;
                });
            }
            _ = stop.notified() => break,
        }
        while connections.try_join_next().is_some() {}
    }
    drop(listener);
    connections.shutdown().await;
}
