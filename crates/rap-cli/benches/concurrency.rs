//! `rap run` throughput against a fake OpenAI-compatible server on 127.0.0.1 that answers
//! every request after a fixed delay: requests per second against `--concurrency`, next to
//! the ideal concurrency / delay.
//!
//! `cargo bench -p rap-cli --bench concurrency [-- --delay-ms 200 --trials 4]`

use serde_json::{Value, json};
use std::process::Command;
use std::time::{Duration, Instant};
use wiremock::matchers::method;
use wiremock::{Mock, MockServer, Request, Respond, ResponseTemplate};

const ASK: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nThe place is unknown.\nc) Questions\n1. Where is it kept?\n";
const DONE: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nnone\nc) Questions\nnone\n";

struct Delayed(Duration);

impl Respond for Delayed {
    fn respond(&self, req: &Request) -> ResponseTemplate {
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
    let trials = arg("--trials", 4);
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
    for k in [1u32, 2, 4, 8, 16, 32] {
        let server = MockServer::start().await;
        Mock::given(method("POST"))
            .respond_with(Delayed(delay))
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
        let requests = server.received_requests().await.unwrap().len();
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
