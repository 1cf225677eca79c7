//! The `rap` command end to end: a fake OpenAI-compatible server on 127.0.0.1, the real
//! binary, piped answers and `--scenario`, the session log, and the errors users meet.

use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use wiremock::matchers::{method, path};
use wiremock::{Mock, MockServer, Request, Respond, ResponseTemplate};

const ROUND1: &str = r#"a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": "frying pan", "GRIPPER_R": "spatula"}
]
```
b) Analysis
Where the eggs are and how long to cook them is not known.
c) Questions
1. Where are the eggs kept?
2. How long should I cook the eggs?
3. What is your favourite colour?
"#;

const ROUND2: &str = r#"a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "OPEN", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "CLOSE", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "egg"},
  {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": "frying pan", "GRIPPER_R": "spatula", "TIME": "3 minutes"}
]
```
b) Analysis
none
c) Questions
none
"#;

/// Replies with the scripted texts in turn (streamed as SSE or whole) and keeps the
/// request bodies.
struct Script {
    replies: Vec<String>,
    n: AtomicUsize,
    stream: bool,
    bodies: std::sync::Arc<Mutex<Vec<Value>>>,
}

impl Respond for Script {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        self.bodies
            .lock()
            .unwrap()
            .push(serde_json::from_slice(&req.body).unwrap_or(Value::Null));
        let i = self.n.fetch_add(1, Ordering::SeqCst);
        let Some(text) = self.replies.get(i) else {
            return ResponseTemplate::new(500).set_body_string("script ended");
        };
        if self.stream {
            let mut body = String::new();
            for piece in text.split_inclusive('\n') {
                body.push_str(&format!(
                    "data: {}\n\n",
                    json!({"choices": [{"delta": {"content": piece}}]})
                ));
            }
            body.push_str(&format!(
                "data: {}\n\ndata: [DONE]\n\n",
                json!({"choices": [{"delta": {}, "finish_reason": "stop"}], "usage": {"prompt_tokens": 1000, "completion_tokens": 100}})
            ));
            ResponseTemplate::new(200)
                .insert_header("content-type", "text/event-stream")
                .set_body_raw(body, "text/event-stream")
        } else {
            ResponseTemplate::new(200).set_body_json(json!({
                "choices": [{"message": {"content": text}, "finish_reason": "stop"}],
                "usage": {"prompt_tokens": 1000, "completion_tokens": 100}
            }))
        }
    }
}

async fn fake_server(replies: &[&str], stream: bool) -> (MockServer, std::sync::Arc<Mutex<Vec<Value>>>) {
    let server = MockServer::start().await;
    let bodies = std::sync::Arc::new(Mutex::new(Vec::new()));
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Script {
            replies: replies.iter().map(|s| s.to_string()).collect(),
            n: AtomicUsize::new(0),
            stream,
            bodies: bodies.clone(),
        })
        .mount(&server)
        .await;
    Mock::given(method("GET"))
        .and(path("/v1/models"))
        .respond_with(ResponseTemplate::new(200).set_body_json(json!({"data": [{"id": "fake-llm"}]})))
        .mount(&server)
        .await;
    (server, bodies)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rap-cli-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `rap` with arguments and standard input, off the async runtime.
async fn rap(args: Vec<String>, stdin: &str, env: Vec<(&'static str, String)>) -> Output {
    let stdin = stdin.to_string();
    tokio::task::spawn_blocking(move || {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_rap"));
        cmd.args(&args)
            .env_remove("RAP_BASE_URL")
            .env_remove("RAP_MODEL")
            .env_remove("OPENAI_API_KEY")
            .env_remove("ANTHROPIC_API_KEY")
            .env_remove("RAP_BACKEND")
            .env_remove("RAP_GGUF")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().unwrap();
        child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
        child.wait_with_output().unwrap()
    })
    .await
    .unwrap()
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn log_lines(dir: &Path) -> Vec<Value> {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "one session log: {files:?}");
    std::fs::read_to_string(&files[0])
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[tokio::test]
async fn piped_answers_make_a_final_plan_as_json() {
    let (server, bodies) = fake_server(&[ROUND1, ROUND2], true).await;
    let sessions = temp_dir("piped");
    let base = format!("{}/v1", server.uri());
    let out = rap(
        args(&[
            "plan",
            "Make scrambled egg.",
            "--json",
            "--sessions",
            sessions.to_str().unwrap(),
            "--model",
            "m1",
        ]),
        "In the fridge.\n3 minutes\n\n",
        vec![("RAP_BASE_URL", base)],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
    assert_eq!(v["command"], "Make scrambled egg.");
    assert_eq!(v["strategy"], "paper");
    assert_eq!(v["rounds"], 2);
    assert_eq!(v["finished"], "nothing_missing");
    assert_eq!(v["initial_plan"].as_array().unwrap().len(), 3);
    assert_eq!(v["final_plan"][4]["TIME"], "3 minutes");
    assert_eq!(v["final_plan"][0]["GRIPPER_L"], Value::Null);
    assert_eq!(
        v["questions"][0],
        json!({"round": 1, "text": "Where are the eggs kept?", "answer": "In the fridge."})
    );
    assert_eq!(
        v["questions"][2]["answer"],
        Value::Null,
        "an empty line is a refusal"
    );
    assert_eq!(
        v["usage"],
        json!({"prompt_tokens": 2000, "completion_tokens": 200})
    );
    let log = v["session_log"].as_str().unwrap();
    assert!(Path::new(log).exists());

    // The second request replays the whole chat with the answers and the refusal.
    let bodies = bodies.lock().unwrap();
    assert_eq!(bodies.len(), 2);
    assert_eq!(bodies[1]["model"], "m1");
    assert_eq!(bodies[1]["temperature"], 0.0);
    let msgs = bodies[1]["messages"].as_array().unwrap();
    assert_eq!(msgs.len(), 4);
    let answers = msgs[3]["content"].as_str().unwrap();
    assert!(
        answers.contains("A: In the fridge.") && answers.contains("A: 3 minutes"),
        "{answers}"
    );
    assert!(answers.contains("no answer"), "{answers}");

    // The log has every event in order, each on its own line with a timestamp.
    let lines = log_lines(&sessions);
    let kinds: Vec<&str> = lines.iter().map(|l| l["type"].as_str().unwrap()).collect();
    assert_eq!(
        kinds,
        [
            "started", "request", "reply", "plan", "asked", "answered", "request", "reply", "plan",
            "finished"
        ]
    );
    assert!(lines.iter().all(|l| l["ts_ms"].as_u64().is_some()));
}

#[tokio::test]
async fn scenario_person_answers_and_the_report_marks_changes() {
    let (server, bodies) = fake_server(&[ROUND1, ROUND2], false).await;
    let sessions = temp_dir("scenario");
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/scenarios/scrambled-egg.toml");
    let out = rap(
        args(&[
            "plan",
            "--scenario",
            scenario.to_str().unwrap(),
            "--no-stream",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("First plan") && text.contains("Final plan (+ = added, ~ = changed)"),
        "{text}"
    );
    assert!(
        text.contains("-> The eggs are in the refrigerator in the kitchen."),
        "{text}"
    );
    assert!(text.contains("-> Cook them for about 3 minutes."), "{text}");
    assert!(
        text.contains("-> (declined)"),
        "the colour question has no fact: {text}"
    );
    assert!(
        text.contains("Finished: nothing_missing after 2 round(s), 3 question(s) (2 answered)"),
        "{text}"
    );
    // The model was found by listing the server's models.
    assert!(
        stderr(&out).contains("Using model 'fake-llm'"),
        "{}",
        stderr(&out)
    );
    assert_eq!(bodies.lock().unwrap()[0]["model"], "fake-llm");
    assert_eq!(bodies.lock().unwrap()[0]["stream"], false);
    let (report, log) = text.split_once("Session log: ").unwrap();
    assert!(
        log.trim().ends_with(".jsonl") && Path::new(log.trim()).exists(),
        "{log}"
    );
    insta::assert_snapshot!("scenario_report", report);
}

#[tokio::test]
async fn a_dead_server_fails_clearly_and_keeps_the_log() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let sessions = temp_dir("dead");
    let out = rap(
        args(&[
            "plan",
            "Cut carrots.",
            "--model",
            "m",
            "--retries",
            "0",
            "--base-url",
            &format!("http://127.0.0.1:{port}/v1"),
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains(&format!(
            "error: No OpenAI-compatible server answers at http://127.0.0.1:{port}/v1"
        )),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let lines = log_lines(&sessions);
    let last = lines.last().unwrap();
    assert_eq!(last["type"], "finished");
    assert_eq!(last["outcome"]["finished"], "failed");
}

#[tokio::test]
async fn a_model_that_never_plans_fails_after_repairs() {
    let (server, bodies) = fake_server(&["I can't.", "Still no.", "Nope."], false).await;
    let sessions = temp_dir("noplan");
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--json",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["finished"], "failed");
    assert_eq!(v["final_plan"], Value::Null);
    assert!(
        v["failure"]
            .as_str()
            .unwrap()
            .starts_with("the model gave no usable plan in 3 tries"),
        "{v}"
    );
    assert_eq!(bodies.lock().unwrap().len(), 3);
    assert!(
        stderr(&out).contains("error: the model gave no usable plan"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn budgets_and_refusals_at_end_of_input() {
    // The model keeps asking; --max-rounds 2 ends it; stdin is empty so all is declined.
    let (server, _) = fake_server(&[ROUND1, &ROUND1.replace("kept?", "stored, exactly?")], false).await;
    let sessions = temp_dir("budget");
    let out = rap(
        args(&[
            "plan",
            "Make scrambled egg.",
            "--json",
            "--max-rounds",
            "2",
            "--max-questions",
            "2",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["finished"], "max_rounds");
    assert_eq!(
        v["questions"].as_array().unwrap().len(),
        2,
        "the question budget held"
    );
    assert!(
        v["questions"]
            .as_array()
            .unwrap()
            .iter()
            .all(|q| q["answer"].is_null())
    );
}

#[tokio::test]
async fn user_errors_are_one_sentence_and_a_failing_exit_code() {
    let sessions = temp_dir("usage");
    let s = sessions.to_str().unwrap().to_string();
    let empty = rap(
        args(&[
            "plan",
            "   ",
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--sessions",
            &s,
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(empty.status.code(), Some(2));
    assert!(
        stderr(&empty).starts_with("error: The command is empty"),
        "{}",
        stderr(&empty)
    );

    // Nothing configured means the embedded model; without its file the error says how to
    // get it.
    let empty_cache = sessions.join("cache");
    let unconfigured = rap(
        args(&["plan", "Make tea.", "--sessions", &s]),
        "",
        vec![("RAP_CACHE_DIR", empty_cache.display().to_string())],
    )
    .await;
    assert_eq!(unconfigured.status.code(), Some(2));
    let err = stderr(&unconfigured);
    assert!(
        err.contains("SmolLM2-135M-Instruct.Q4_1.gguf does not exist: run `bash scripts/setup.sh`"),
        "{err}"
    );
    assert!(
        err.contains("plans poorly"),
        "the start line says what the default model is: {err}"
    );

    let corrupt = sessions.join("broken.gguf");
    std::fs::write(&corrupt, "not a model").unwrap();
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--gguf",
            corrupt.to_str().unwrap(),
            "--sessions",
            &s,
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("is not a GGUF file"), "{}", stderr(&out));

    let bad_scenario = sessions.join("bad.toml");
    std::fs::write(&bad_scenario, "id = \"x\"\ncommand = [1]\n").unwrap();
    let out = rap(
        args(&[
            "plan",
            "--scenario",
            bad_scenario.to_str().unwrap(),
            "--base-url",
            "http://127.0.0.1:9/v1",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("bad.toml: the scenario is not valid"),
        "{}",
        stderr(&out)
    );
    assert_eq!(stderr(&out).lines().count(), 1, "{}", stderr(&out));

    let bad_profile = sessions.join("robot.toml");
    std::fs::write(&bad_profile, "name = 3\n").unwrap();
    let out = rap(
        args(&["prompt", "--profile", bad_profile.to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("the robot profile is not valid"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn the_key_never_reaches_the_log_or_output() {
    let (server, _) = fake_server(&[ROUND2], true).await;
    let sessions = temp_dir("key");
    let key = "sk-do-not-leak-42";
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--model",
            "m",
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "",
        vec![("OPENAI_API_KEY", key.to_string())],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let auth = server.received_requests().await.unwrap()[0]
        .headers
        .get("authorization")
        .cloned();
    assert_eq!(auth.unwrap().to_str().unwrap(), format!("Bearer {key}"));
    let log = std::fs::read_to_string(
        std::fs::read_dir(&sessions)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path(),
    )
    .unwrap();
    assert!(
        !log.contains(key)
            && !String::from_utf8_lossy(&out.stdout).contains(key)
            && !stderr(&out).contains(key)
    );
}

#[tokio::test]
async fn schema_and_prompt_commands() {
    let out = rap(args(&["schema"]), "", vec![]).await;
    assert!(out.status.success());
    let schema: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(schema["type"], "array");
    assert!(
        schema["$defs"]["Step"]["required"]
            .as_array()
            .unwrap()
            .contains(&json!("ROBOT POSITION"))
    );

    let out = rap(args(&["prompt", "--scene", "a red mug on the table"]), "", vec![]).await;
    let prompt = String::from_utf8_lossy(&out.stdout);
    assert!(
        prompt.contains("# Prerequisites")
            && prompt.contains("8. What the robot knows is there: a red mug on the table"),
        "{prompt}"
    );
}
