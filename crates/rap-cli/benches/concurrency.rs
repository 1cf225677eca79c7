//! `rap run` throughput against a fake OpenAI-compatible server on 127.0.0.1 that answers
//! every request after a fixed delay: requests per second against `--concurrency`, next to
//! the ideal concurrency / delay.
//!
//! `cargo bench -p rap-cli --bench concurrency [-- --delay-ms 200 --trials 4 | --runs 1000]`
//! (`--runs N`: enough trials for at least N runs; the shared scenarios make 12 runs a
//! trial).

use serde_json::{Value, json};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use wiremock::matchers::method;
use wiremock::{Mock, MockServer, Request, Respond, ResponseTemplate};

const ASK: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nThe place is unknown.\nc) Questions\n1. Where is it kept?\n";
const DONE: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nnone\nc) Questions\nnone\n";

/// Answers after the delay and counts requests (the server's own recording would cost
/// time and memory at a thousand runs).
struct Delayed(Duration, Arc<AtomicUsize>);

impl Respond for Delayed {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        self.1.fetch_add(1, Ordering::Relaxed);
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let text = if body["messages"].to_string().contains("MASTER answers") {
            DONE
        } else {
            ASK
        };
        ResponseTemplate::new(200).set_delay(self.0).set_body_json(json!({
            "choices": [{"message": {"content": text}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 1, "completion_tokens": 1}
        }))
    }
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
        "{:>11} {:>9} {:>8} {:>10} {:>10} {:>8}",
        "concurrency", "requests", "runs", "requests/s", "ideal/s", "of ideal"
    );
    for k in [1u32, 2, 4, 8, 16, 32, 64] {
        let server = MockServer::builder().disable_request_recording().start().await;
        let count = Arc::new(AtomicUsize::new(0));
        Mock::given(method("POST"))
            .respond_with(Delayed(delay, count.clone()))
            .mount(&server)
            .await;
        let dir = std::env::temp_dir().join(format!("rap-bench-{}-{k}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let t = Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_rap"))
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
            .args(["--base-url", &format!("{}/v1", server.uri()), "--model", "m"])
            .env_remove("RAP_BASE_URL")
            .output()
            .unwrap();
        let secs = t.elapsed().as_secs_f64();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let requests = count.load(Ordering::Relaxed);
        let runs = 6 * trials * 2;
        let rate = requests as f64 / secs;
        let ideal = f64::from(k) / delay.as_secs_f64();
        println!(
            "{k:>11} {requests:>9} {runs:>8} {rate:>10.2} {ideal:>10.2} {:>7.0}%",
            100.0 * rate / ideal
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
