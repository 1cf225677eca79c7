//! `rap run` throughput against a fake OpenAI-compatible server on 127.0.0.1 that answers
//! every request after a fixed delay: requests per second against `--concurrency`, next to
//! the ideal concurrency / delay, over the whole command (process start and loading
//! included) and from the first request to the last reply (what the runner sustains).
//!
//! `cargo bench -p rap-cli --bench concurrency [-- --delay-ms 200 --trials 4 | --runs 1000] [--levels 16,32,64]`
//! (`--runs N`: enough trials for at least N runs; the shared scenarios make 12 runs a
//! trial).

use axum::extract::State;
use serde_json::{Value, json};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const ASK: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nThe place is unknown.\nc) Questions\n1. Where is it kept?\n";
const DONE: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nnone\nc) Questions\nnone\n";

/// The fake server's state: the delay, the requests counted, when the first came and
/// the last was answered, and each request's start and end.
struct Fake {
    delay: Duration,
    count: AtomicUsize,
    first: Mutex<Option<Instant>>,
    last: Mutex<Option<Instant>>,
    spans: Mutex<Vec<(Instant, Instant)>>,
}

impl Fake {
    /// How many requests were in flight on average from the first request until the
    /// last one started: what the runner kept going while it still had work to hand
    /// out. After the last start only the drain of the final wave is left, which any
    /// finite experiment has.
    fn mean_in_flight(&self) -> f64 {
        let spans = self.spans.lock().unwrap();
        let (Some(first), Some(last_start)) =
            (spans.iter().map(|s| s.0).min(), spans.iter().map(|s| s.0).max())
        else {
            return 0.0;
        };
        let window = last_start.duration_since(first).as_secs_f64();
        if window <= 0.0 {
            return 0.0;
        }
        let busy: f64 = spans
            .iter()
            .map(|(a, b)| b.min(&last_start).saturating_duration_since(*a).as_secs_f64())
            .sum();
        busy / window
    }
}

/// Answers after the delay. A plain axum route rather than a mock server: the fake
/// shares the two cores with `rap`, and what it costs is not the runner's.
async fn complete(State(fake): State<Arc<Fake>>, body: String) -> axum::Json<Value> {
    fake.count.fetch_add(1, Ordering::Relaxed);
    let start = Instant::now();
    fake.first.lock().unwrap().get_or_insert(start);
    tokio::time::sleep(fake.delay).await;
    let text = if body.contains("MASTER answers") {
        DONE
    } else {
        ASK
    };
    let end = Instant::now();
    *fake.last.lock().unwrap() = Some(end);
    fake.spans.lock().unwrap().push((start, end));
    axum::Json(json!({
        "choices": [{"message": {"content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 1, "completion_tokens": 1}
    }))
}

async fn fake_server(delay: Duration) -> (String, Arc<Fake>) {
    let fake = Arc::new(Fake {
        delay,
        count: AtomicUsize::new(0),
        first: Mutex::new(None),
        last: Mutex::new(None),
        spans: Mutex::new(Vec::new()),
    });
    let app = axum::Router::new()
        .route("/v1/chat/completions", axum::routing::post(complete))
        .with_state(fake.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    tokio::spawn(async move { axum::serve(listener, app).await });
    (url, fake)
}

fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[tokio::main]
async fn main() {
    let delay = Duration::from_millis(arg("--delay-ms", 200));
    let runs_wanted = arg("--runs", 0);
    let trials = if runs_wanted > 0 {
        runs_wanted.div_ceil(12)
    } else {
        arg("--trials", 4)
    };
    let scenarios = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/scenarios");
    println!(
        "delay {} ms per request; {} trials of each scenario in ../shared/scenarios",
        delay.as_millis(),
        trials
    );
    println!(
        "{:>11} {:>9} {:>6} {:>8} {:>9} {:>4} {:>9} {:>8} {:>10}",
        "concurrency", "requests", "runs", "ideal/s", "whole/s", "%", "steady/s", "steady %", "in flight"
    );
    let list = std::env::args()
        .skip_while(|a| a != "--levels")
        .nth(1)
        .unwrap_or_else(|| "1,2,4,8,16,32,64".into());
    for k in list.split(',').filter_map(|k| k.trim().parse::<u32>().ok()) {
        let (url, fake) = fake_server(delay).await;
        let dir = std::env::temp_dir().join(format!("rap-bench-{}-{k}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let t = Instant::now();
        let out = tokio::task::spawn_blocking({
            let (scenarios, dir, url) = (scenarios.clone(), dir.clone(), url.clone());
            move || {
                Command::new(env!("CARGO_BIN_EXE_rap"))
                    .args([
                        "run",
                        scenarios.to_str().unwrap(),
                        "--trials",
                        &trials.to_string(),
                        "--concurrency",
                        &k.to_string(),
                    ])
                    .args([
                        "--db",
                        dir.join("r.sqlite").to_str().unwrap(),
                        "--sessions",
                        dir.join("s").to_str().unwrap(),
                    ])
                    .args(["--base-url", &url, "--model", "m"])
                    .env_remove("RAP_BASE_URL")
                    .output()
                    .unwrap()
            }
        })
        .await
        .unwrap();
        let secs = t.elapsed().as_secs_f64();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let requests = fake.count.load(Ordering::Relaxed);
        let runs = 6 * trials * 2;
        let whole = requests as f64 / secs;
        let span = match (*fake.first.lock().unwrap(), *fake.last.lock().unwrap()) {
            (Some(a), Some(b)) => b.duration_since(a).as_secs_f64(),
            _ => secs,
        };
        let steady = requests as f64 / span;
        let ideal = f64::from(k) / delay.as_secs_f64();
        println!(
            "{k:>11} {requests:>9} {runs:>6} {ideal:>8.2} {whole:>9.2} {:>3.0}% {steady:>9.2} {:>7.0}% {:>9.0}%",
            100.0 * whole / ideal,
            100.0 * steady / ideal,
            100.0 * fake.mean_in_flight() / f64::from(k)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
