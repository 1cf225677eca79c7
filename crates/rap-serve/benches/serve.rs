//! `rap serve` speed, in one run:
//! 1. sessions per second the server sustains with an instant model (each session: a
//!    POST, its event stream read to the `finished` event), next to the same sessions
//!    driven in-process with their logs written and no HTTP (the baseline);
//! 2. the time from a model's token to the client that reads the event stream.
//!
//! `cargo bench -p rap-serve --bench serve [-- --sessions 1000 --concurrency 16 --tokens 300]`

use rap_core::{
    BoxFuture, ChatRequest, ChatResponse, Model, ModelError, Refuser, Session, SessionConfig, TextSink,
    Usage, drive,
};
use rap_serve::{ServeOptions, Server};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::Semaphore;

const DONE: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nnone\nc) Questions\nnone\n";

/// Answers at once with a plan that lacks nothing; with `tokens`, writes that many
/// numbered pieces 2 ms apart first and notes when each left.
struct Fake {
    tokens: usize,
    sent: Mutex<Vec<Instant>>,
}

impl Model for Fake {
    fn describe(&self) -> String {
        "instant fake".into()
    }
    fn supports_json_schema(&self) -> bool {
        false
    }
    fn chat_streaming<'a>(
        &'a self,
        _request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        Box::pin(async move {
            for n in 0..self.tokens {
                tokio::time::sleep(Duration::from_millis(2)).await;
                self.sent.lock().unwrap().push(Instant::now());
                on_text(&format!("<{n}>"));
            }
            on_text(DONE);
            Ok(ChatResponse {
                text: DONE.into(),
                usage: Usage::default(),
                usage_estimated: false,
                finish_reason: Some("stop".into()),
                top_logprobs: Vec::new(),
            })
        })
    }
}

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn settings() -> SessionConfig {
    SessionConfig::new("")
}

async fn server(model: Arc<Fake>, dir: &std::path::Path) -> Server {
    Server::start(
        model,
        ServeOptions {
            listen: "127.0.0.1:0".parse().unwrap(),
            token: None,
            sessions_dir: dir.to_path_buf(),
            max_sessions: 100_000,
            template: settings(),
            call_limit: rap_serve::CALL_LIMIT,
            memory: None,
            idle_timeout: rap_serve::IDLE_TIMEOUT,
            calibration: None,
            simulator: None,
        },
    )
    .await
    .unwrap()
}

/// Reads an event stream and calls `each` with every data line until `finished`.
async fn follow(http: &reqwest::Client, url: &str, mut each: impl FnMut(&str, Instant)) {
    let mut r = http.get(url).send().await.unwrap();
    let mut buffer = String::new();
    while let Some(chunk) = r.chunk().await.unwrap() {
        let now = Instant::now();
        buffer.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buffer.find("\n\n") {
            let block: String = buffer.drain(..end + 2).collect();
            for line in block.lines() {
                if let Some(d) = line.strip_prefix("data: ") {
                    each(d, now);
                }
            }
            if block.contains("event: finished") {
                return;
            }
        }
    }
}

/// Starts a session; its id.
async fn start_session(http: &reqwest::Client, base: &str) -> String {
    let r = http
        .post(format!("{base}/api/sessions"))
        .header("content-type", "application/json")
        .body(r#"{"command": "Make scrambled egg."}"#)
        .send()
        .await
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&r.bytes().await.unwrap()).unwrap();
    v["id"].as_str().expect("a session id").to_string()
}

async fn one_session(http: &reqwest::Client, base: &str) {
    let id = start_session(http, base).await;
    follow(http, &format!("{base}/api/sessions/{id}/events"), |_, _| {}).await;
}

#[tokio::main]
async fn main() {
    let sessions = arg("--sessions", 1000);
    let concurrency = arg("--concurrency", 16);
    let tokens = arg("--tokens", 300);
    let root = std::env::temp_dir().join(format!("rap-serve-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    println!("{sessions} sessions, {concurrency} at a time; one instant model call each");

    // The baseline: the same sessions in-process, each with its log written.
    let model = Arc::new(Fake {
        tokens: 0,
        sent: Mutex::new(Vec::new()),
    });
    let gate = Arc::new(Semaphore::new(concurrency));
    let start = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..sessions {
        let permit = gate.clone().acquire_owned().await.unwrap();
        let model = model.clone();
        let dir = root.join("direct");
        tasks.push(tokio::spawn(async move {
            let mut log = rap_log::SessionLog::create(&dir).unwrap();
            let (mut session, started) = Session::new(SessionConfig::new("Make scrambled egg."));
            for e in &started {
                log.write(e);
            }
            let outcome = drive(&mut session, model.as_ref(), &mut Refuser, &mut |e| {
                log.write(e);
            })
            .await;
            assert!(outcome.final_plan.is_some());
            drop(permit);
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let direct = sessions as f64 / start.elapsed().as_secs_f64();

    // Through the server: POST, then the event stream to `finished`.
    let srv = server(model.clone(), &root.join("served")).await;
    let base = format!("http://{}", srv.addr);
    let http = reqwest::Client::new();
    let start = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..sessions {
        let permit = gate.clone().acquire_owned().await.unwrap();
        let (http, base) = (http.clone(), base.clone());
        tasks.push(tokio::spawn(async move {
            one_session(&http, &base).await;
            drop(permit);
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let served = sessions as f64 / start.elapsed().as_secs_f64();
    srv.shutdown().await;
    println!("in-process (baseline)  {direct:8.0} sessions/s");
    println!(
        "rap serve              {served:8.0} sessions/s  ({:.2} x the baseline)",
        served / direct
    );

    // A model token's way to the reader of the event stream.
    let model = Arc::new(Fake {
        tokens,
        sent: Mutex::new(Vec::new()),
    });
    let srv = server(model.clone(), &root.join("latency")).await;
    let base = format!("http://{}", srv.addr);
    let id = start_session(&http, &base).await;
    let mut got: Vec<(usize, Instant)> = Vec::new();
    follow(&http, &format!("{base}/api/sessions/{id}/events"), |data, at| {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(data)
            && let Some(t) = v["text"].as_str()
            && let Some(n) = t.strip_prefix('<').and_then(|t| t.strip_suffix('>'))
            && let Ok(n) = n.parse::<usize>()
        {
            got.push((n, at));
        }
    })
    .await;
    srv.shutdown().await;
    let sent = model.sent.lock().unwrap().clone();
    let series: Vec<f64> = got
        .iter()
        .filter_map(|(n, at)| sent.get(*n).map(|s| at.duration_since(*s).as_secs_f64() * 1e3))
        .collect();
    if std::env::var_os("RAP_BENCH_SERIES").is_some() {
        eprintln!("{series:?}");
    }
    let mut lat: Vec<f64> = got
        .iter()
        .filter_map(|(n, at)| sent.get(*n).map(|s| at.duration_since(*s).as_secs_f64() * 1e3))
        .collect();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() - 1) as f64 * p).round() as usize];
    println!(
        "token to reader        median {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} of {} tokens seen)",
        q(0.5),
        q(0.99),
        lat.last().copied().unwrap_or(0.0),
        lat.len(),
        sent.len()
    );
    let _ = std::fs::remove_dir_all(&root);
}
