//! `rap serve` end to end: the API with a fake model (every endpoint and error status,
//! reconnects with Last-Event-ID, a restart mid-session, two sessions at once, the
//! token), and the page in a real headless Chromium.

use rap_core::{Budget, Model, RobotProfile, SessionConfig};
use rap_serve::live::MemoryOptions;
use rap_serve::{ServeOptions, Server};
use rap_testkit::{Calibrated, Scripted};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// The real replies of a capable model to the scrambled-egg command (paper strategy),
/// round by round: `../shared/data/replies/`.
fn egg_replies() -> Vec<String> {
    rap_testkit::replies::rounds("capable-model-replies.jsonl", "scrambled-egg", 1, "paper")
}

/// A model that answers the n-th request of a session (by the replies it holds so far)
/// with the n-th scripted reply, written in pieces; a command with "slow" in it waits
/// at the gate, so that a test holds it at work.
fn scripted(replies: Vec<String>) -> Arc<Scripted> {
    Arc::new(
        Scripted::by_round(replies)
            .in_pieces()
            .usage(100, 50)
            .describing("scripted test model")
            .gated("slow"),
    )
}

fn temp_dir(name: &str) -> PathBuf {
    rap_testkit::files::temp_dir("serve", name)
}

fn settings() -> SessionConfig {
    SessionConfig {
        budget: Budget {
            questions_per_round: Some(3),
            ..Budget::default()
        },
        ..SessionConfig::new("")
    }
}

/// The options of a test server: these sessions, the rest as `rap serve` sets them
/// (no memory, no calibration, no simulator).
fn options(
    dir: &Path,
    listen: &str,
    token: Option<&str>,
    max: usize,
    template: SessionConfig,
) -> ServeOptions {
    ServeOptions {
        listen: listen.parse().unwrap(),
        token: token.map(str::to_string),
        sessions_dir: dir.to_path_buf(),
        max_sessions: max,
        template,
        call_limit: rap_serve::CALL_LIMIT,
        memory: None,
        idle_timeout: rap_serve::IDLE_TIMEOUT,
        calibration: None,
        simulator: None,
    }
}

async fn start(model: Arc<dyn Model>, dir: &Path, listen: &str, token: Option<&str>, max: usize) -> Server {
    start_with(model, dir, listen, token, max, settings()).await
}

/// [`start`] with sessions of these settings.
async fn start_with(
    model: Arc<dyn Model>,
    dir: &Path,
    listen: &str,
    token: Option<&str>,
    max: usize,
    template: SessionConfig,
) -> Server {
    Server::start(model, options(dir, listen, token, max, template))
        .await
        .expect("the server starts")
}

/// A server with a household memory (when given) and an idle timeout.
async fn start_remembering(
    model: Arc<dyn Model>,
    dir: &Path,
    max: usize,
    memory: Option<MemoryOptions>,
    idle_timeout: Duration,
) -> Server {
    Server::start(
        model,
        ServeOptions {
            memory,
            idle_timeout,
            ..options(dir, "127.0.0.1:0", None, max, settings())
        },
    )
    .await
    .expect("the server starts")
}

/// An API client for one server.
struct Api {
    base: String,
    http: reqwest::Client,
    token: Option<String>,
}

impl Api {
    fn new(addr: SocketAddr, token: Option<&str>) -> Api {
        Api {
            base: format!("http://{addr}"),
            http: reqwest::Client::new(),
            token: token.map(str::to_string),
        }
    }

    fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.request(method, format!("{}{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    async fn get(&self, path: &str) -> (StatusCode, Value) {
        let r = self.req(reqwest::Method::GET, path).send().await.unwrap();
        (r.status(), json_of(r).await)
    }

    async fn post(&self, path: &str, body: Value) -> (StatusCode, Value) {
        let r = self
            .req(reqwest::Method::POST, path)
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .await
            .unwrap();
        (r.status(), json_of(r).await)
    }

    async fn delete(&self, path: &str) -> (StatusCode, Value) {
        let r = self.req(reqwest::Method::DELETE, path).send().await.unwrap();
        (r.status(), json_of(r).await)
    }

    async fn new_session(&self, command: &str) -> String {
        let (status, body) = self.post("/api/sessions", json!({ "command": command })).await;
        assert_eq!(status, StatusCode::CREATED, "{body}");
        body["id"].as_str().unwrap().to_string()
    }

    /// Polls a session until its state is one of `states`.
    async fn until(&self, id: &str, states: &[&str]) -> Value {
        for _ in 0..400 {
            let (_, v) = self.get(&format!("/api/sessions/{id}")).await;
            if states.contains(&v["state"].as_str().unwrap_or_default()) {
                return v;
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        panic!("session {id} never reached {states:?}");
    }
}

async fn json_of(r: reqwest::Response) -> Value {
    serde_json::from_slice(&r.bytes().await.unwrap()).unwrap_or(Value::Null)
}

/// One server-sent event.
#[derive(Debug, Clone)]
struct Sse {
    event: String,
    id: Option<u64>,
    data: String,
}

/// Reads an event stream until `stop` says so (or it ends), within 20 s.
async fn read_events(
    api: &Api,
    id: &str,
    last: Option<u64>,
    stop: impl Fn(&Sse) -> bool,
) -> (Vec<Sse>, Option<reqwest::header::HeaderMap>) {
    let mut r = api.req(reqwest::Method::GET, &format!("/api/sessions/{id}/events"));
    if let Some(last) = last {
        r = r.header("Last-Event-ID", last.to_string());
    }
    let mut response = r.send().await.unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    let headers = response.headers().clone();
    let mut buffer = String::new();
    let mut events = Vec::new();
    let read = async {
        while let Some(chunk) = response.chunk().await.unwrap() {
            buffer.push_str(&String::from_utf8_lossy(&chunk));
            while let Some(end) = buffer.find("\n\n") {
                let block: String = buffer.drain(..end + 2).collect();
                let mut e = Sse {
                    event: "message".into(),
                    id: None,
                    data: String::new(),
                };
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("event: ") {
                        e.event = v.into();
                    } else if let Some(v) = line.strip_prefix("id: ") {
                        e.id = v.parse().ok();
                    } else if let Some(v) = line.strip_prefix("data: ") {
                        e.data.push_str(v);
                    }
                }
                if e.data.is_empty() {
                    continue; // a keep-alive comment
                }
                let done = stop(&e);
                events.push(e);
                if done {
                    return;
                }
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(20), read)
        .await
        .expect("the events came in time");
    (events, Some(headers))
}

fn log_lines(dir: &Path, id: &str) -> Vec<String> {
    std::fs::read_to_string(dir.join(format!("{id}.jsonl")))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_through_the_api_from_command_to_reviewed_plan() {
    let dir = temp_dir("api");
    let replies = egg_replies();
    let model = scripted(vec![replies[0].clone(), replies[2].clone()]);
    let server = start(model.clone(), &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);

    // The model waits ("slow") until the stream is open: the pieces of its reply are
    // not logged, so only a watcher at the time sees them.
    let id = api.new_session("Make scrambled egg slowly.").await;
    // The stream: every logged event with its line as id, and the reply in pieces.
    let (events, headers) = read_events(&api, &id, None, |e| {
        if e.event == "request" {
            model.open_gate(1);
        }
        e.event == "asked"
    })
    .await;
    let headers = headers.unwrap();
    assert_eq!(headers["content-type"], "text/event-stream");
    let ids: Vec<u64> = events.iter().filter_map(|e| e.id).collect();
    assert_eq!(
        ids,
        (1..=ids.len() as u64).collect::<Vec<_>>(),
        "ids are the log's lines"
    );
    let deltas: String = events
        .iter()
        .filter(|e| e.event == "delta")
        .map(|e| {
            serde_json::from_str::<Value>(&e.data).unwrap()["text"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(
        deltas, replies[0],
        "the reply reaches the stream as it is written"
    );
    assert!(
        events
            .iter()
            .filter(|e| e.event == "delta")
            .all(|e| e.id.is_none())
    );
    let lines = log_lines(&dir, &id);
    for e in events.iter().filter(|e| e.id.is_some()) {
        assert_eq!(
            e.data,
            lines[e.id.unwrap() as usize - 1],
            "the same JSON as the log"
        );
        assert_eq!(
            serde_json::from_str::<Value>(&e.data).unwrap()["type"],
            e.event.as_str()
        );
    }

    let v = api.until(&id, &["waiting"]).await;
    assert_eq!(v["command"], "Make scrambled egg slowly.");
    assert_eq!(v["profile"], RobotProfile::paper().name);
    let qids: Vec<&str> = v["questions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| q["id"].as_str().unwrap())
        .collect();
    assert_eq!(qids, ["r1q1", "r1q2", "r1q3"]);
    // The paper strategy's questions carry no importance of their own: they count as
    // useful, and say so.
    assert!(
        v["questions"]
            .as_array()
            .unwrap()
            .iter()
            .all(|q| q["importance"] == "useful"),
        "{}",
        v["questions"]
    );
    let asked: Value =
        serde_json::from_str(&events.iter().rfind(|e| e.event == "asked").unwrap().data).unwrap();
    assert_eq!(asked["questions"][1]["id"], "r1q2", "the ids of the asked event");
    assert!(v["plan"].as_array().unwrap().len() > 3);

    // Wrong answers are refused and change nothing.
    let url = format!("/api/sessions/{id}/answers");
    let (s, body) = api
        .post(&url, json!({"answers": [{"question_id": "r9q9", "answer": "x"}]}))
        .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(body["error"].as_str().unwrap().contains("r9q9"), "{body}");
    let (s, _) = api
        .post(&url, json!({"answers": [{"question_id": "r1q1", "answer": "2"}, {"question_id": "r1q1", "answer": "3"}]}))
        .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    let (s, _) = api.post(&url, json!({"answer": []})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "an unknown field");

    // No answers at all is refused unless the client says to leave them to the robot.
    let (s, body) = api.post(&url, json!({"answers": []})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert!(body["error"].as_str().unwrap().contains("decline_rest"), "{body}");
    // Some answers now, the rest later: the session waits for them.
    let (s, v) = api
        .post(
            &url,
            json!({"answers": [{"question_id": "r1q1", "answer": "Two eggs."}]}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["state"], "waiting", "two questions still wait: {v}");
    assert_eq!(v["questions"][0]["answered"], true);
    assert_eq!(v["questions"][0]["answer"], "Two eggs.");
    assert_eq!(v["questions"][1]["answered"], false);
    let (s, v) = api
        .post(
            &url,
            json!({"answers": [
                {"question_id": "r1q2", "answer": "In the refrigerator."},
                {"question_id": "r1q3", "answer": null},
            ]}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["state"], "running", "every question has its answer: {v}");
    model.open_gate(1);
    let v = api.until(&id, &["finished"]).await;
    assert_eq!(v["answered"][0]["answer"], "Two eggs.");
    assert_eq!(v["answered"][2]["answer"], Value::Null, "left to the robot");
    let outcome = &v["outcome"];
    assert_eq!(outcome["finished"], "nothing_missing");
    assert!(outcome["final_plan"].is_array());
    let marks = v["final_marks"].as_array().unwrap();
    assert_eq!(marks.len(), outcome["final_plan"].as_array().unwrap().len());
    assert!(
        marks.iter().any(|m| m == "added"),
        "the final plan adds steps: {marks:?}"
    );
    assert_eq!(v["questions"], json!([]));

    let (s, _) = api.post(&url, json!({"answers": []})).await;
    assert_eq!(s, StatusCode::CONFLICT, "not waiting any more");
    let (s, _) = api.delete(&format!("/api/sessions/{id}")).await;
    assert_eq!(s, StatusCode::CONFLICT, "a finished session cannot be stopped");

    // The review gate: no export before it.
    let (s, body) = api.get(&format!("/api/sessions/{id}/export/bt")).await;
    assert_eq!(s, StatusCode::CONFLICT, "{body}");
    assert!(body["error"].as_str().unwrap().contains("not approved"));
    let review = format!("/api/sessions/{id}/review");
    let (s, _) = api.post(&review, json!({"decision": "maybe"})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    let (s, _) = api
        .post(&review, json!({"decision": "reject", "reason": "  "}))
        .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "a rejection says why");
    let (s, _) = api.post(&review, json!({"decision": "edit", "plan": []})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "an empty edited plan");
    let (s, v) = api.post(&review, json!({"decision": "approve"})).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["outcome"]["review"]["decision"], "approved");
    let (s, _) = api.post(&review, json!({"decision": "approve"})).await;
    assert_eq!(s, StatusCode::CONFLICT, "reviewed once");
    let lines = log_lines(&dir, &id);
    let types: Vec<String> = lines
        .iter()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["type"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(types[types.len() - 2..], ["reviewed", "finished"]);

    // Exports of the final plan, from the log.
    let r = api
        .req(reqwest::Method::GET, &format!("/api/sessions/{id}/export/bt"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(
        r.headers()["content-disposition"]
            .to_str()
            .unwrap()
            .contains("plan.xml")
    );
    assert!(r.text().await.unwrap().contains(r#"BTCPP_format="4""#));
    let (s, env) = api.get(&format!("/api/sessions/{id}/export/json")).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(env["command"], "Make scrambled egg slowly.");
    assert_eq!(env["answers"][1]["answer"], "In the refrigerator.");
    let (s, _) = api.get(&format!("/api/sessions/{id}/export/pdf")).await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    let (s, list) = api.get("/api/sessions").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(list[0]["id"], id.as_str());
    assert_eq!(list[0]["state"], "finished");
    let (_, one) = api.get(&format!("/api/sessions/{id}")).await;
    assert_eq!(list[0], one, "each listed as it is shown alone");
    let (s, body) = api.get("/api/sessions/nope").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert!(body["error"].is_string());
    let (s, _) = api.get("/api/nothing").await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    // The stream of a session that is over: everything, then the end.
    let (events, _) = read_events(&api, &id, None, |_| false).await;
    assert_eq!(events.len(), lines.len());
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_names_every_route() {
    let dir = temp_dir("openapi");
    let server = start(scripted(egg_replies()), &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let (s, doc) = api.get("/api/openapi.json").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(doc["openapi"], "3.1.0");
    let paths = doc["paths"].as_object().unwrap();
    for (path, methods) in [
        ("/api/sessions", &["get", "post"][..]),
        ("/api/sessions/{id}", &["get", "delete"]),
        ("/api/sessions/{id}/events", &["get"]),
        ("/api/sessions/{id}/answers", &["post"]),
        ("/api/sessions/{id}/review", &["post"]),
        ("/api/sessions/{id}/export/{format}", &["get"]),
        ("/api/info", &["get"]),
        ("/api/households/{household}/memory", &["get"]),
        ("/api/households/{household}/memory/{id}", &["patch", "delete"]),
    ] {
        for m in methods {
            assert!(paths[path][m].is_object(), "{m} {path} is documented");
        }
    }
    let source = include_str!("../src/api.rs");
    let routes = source.matches(".route(\"").count();
    assert_eq!(
        routes,
        3 + paths.len(),
        "the page's three routes, plus one per documented path"
    );
    let (s, info) = api.get("/api/info").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(info["model"], "scripted test model");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reconnect_with_last_event_id_gets_what_it_missed() {
    let dir = temp_dir("reconnect");
    let server = start(scripted(egg_replies()), &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let id = api.new_session("Make scrambled egg.").await;
    // The client saw the first three events and lost its connection.
    let (first, _) = read_events(&api, &id, None, |e| e.id == Some(3)).await;
    assert_eq!(first.iter().filter_map(|e| e.id).next_back(), Some(3));
    api.until(&id, &["waiting"]).await;
    let (rest, _) = read_events(&api, &id, Some(3), |e| e.event == "asked").await;
    let lines = log_lines(&dir, &id);
    let ids: Vec<u64> = rest.iter().filter_map(|e| e.id).collect();
    assert_eq!(
        ids,
        (4..=lines.len() as u64).collect::<Vec<_>>(),
        "from 4 on, nothing twice"
    );
    for e in &rest {
        assert_eq!(e.data, lines[e.id.unwrap() as usize - 1]);
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_server_lists_its_sessions_and_resumes_the_waiting_one() {
    let dir = temp_dir("restart");
    let replies = egg_replies();
    let model = scripted(vec![replies[0].clone(), replies[2].clone()]);
    let server = start(model.clone(), &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let done = api.new_session("Make scrambled egg.").await;
    api.until(&done, &["waiting"]).await;
    let (_, d) = api
        .post(
            &format!("/api/sessions/{done}/answers"),
            json!({"answers": [], "decline_rest": true}),
        )
        .await;
    assert_eq!(d["state"], "running");
    api.until(&done, &["finished"]).await;
    let waiting = api.new_session("Make scrambled egg, please.").await;
    let before = api.until(&waiting, &["waiting"]).await;
    server.shutdown().await;
    assert!(
        reqwest::get(format!(
            "http://{}/api/sessions",
            api.base.trim_start_matches("http://")
        ))
        .await
        .is_err(),
        "the first server is gone"
    );

    let server = start(model, &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let (_, list) = api.get("/api/sessions").await;
    let states: Vec<(String, String)> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["id"].as_str().unwrap().into(),
                s["state"].as_str().unwrap().into(),
            )
        })
        .collect();
    assert!(states.contains(&(done.clone(), "finished".into())), "{states:?}");
    assert!(
        states.contains(&(waiting.clone(), "waiting".into())),
        "{states:?}"
    );
    let after = api.until(&waiting, &["waiting"]).await;
    assert_eq!(
        after["questions"], before["questions"],
        "the same questions, the same ids"
    );
    assert_eq!(after["plan"], before["plan"]);
    let (s, v) = api
        .post(
            &format!("/api/sessions/{waiting}/answers"),
            json!({"answers": [{"question_id": "r1q1", "answer": "Three."}], "decline_rest": true}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let v = api.until(&waiting, &["finished"]).await;
    assert_eq!(v["outcome"]["questions"][0]["answer"], "Three.");
    let lines = log_lines(&dir, &waiting);
    assert_eq!(
        lines.iter().filter(|l| l.contains(r#""type":"started""#)).count(),
        1,
        "one session, resumed"
    );
    // A finished session reviewed after the restart.
    let (s, v) = api
        .post(
            &format!("/api/sessions/{done}/review"),
            json!({"decision": "approve"}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["outcome"]["review"]["decision"], "approved");
    server.shutdown().await;

    // A server whose settings no longer fit a session's log marks it failed, saying why.
    let replay_dir = temp_dir("restart-changed");
    let server = start(scripted(egg_replies()), &replay_dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let id = api.new_session("Make scrambled egg.").await;
    api.until(&id, &["waiting"]).await;
    server.shutdown().await;
    let mut other = settings();
    other.profile.name = "another robot".into();
    other.profile.capabilities.push("It can fly.".into());
    let server = Server::start(
        scripted(egg_replies()),
        options(&replay_dir, "127.0.0.1:0", None, 4, other),
    )
    .await
    .unwrap();
    let api = Api::new(server.addr, None);
    let (_, v) = api.get(&format!("/api/sessions/{id}")).await;
    assert_eq!(v["state"], "failed");
    assert!(
        v["outcome"]["failure"]
            .as_str()
            .unwrap()
            .contains("cannot be resumed"),
        "{}",
        v["outcome"]
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_sessions_at_once_and_a_slow_model_blocks_neither_the_other_nor_a_stop() {
    let dir = temp_dir("two");
    let model = scripted(egg_replies());
    let server = start(model.clone(), &dir, "127.0.0.1:0", None, 2).await;
    let api = Api::new(server.addr, None);
    let slow = api.new_session("Make scrambled egg slowly.").await;
    let quick = api.new_session("Make scrambled egg.").await;
    // The slow one's model is held; the other goes on to its questions.
    let v = api.until(&quick, &["waiting"]).await;
    assert_eq!(v["round"], 1);
    let (_, s) = api.get(&format!("/api/sessions/{slow}")).await;
    assert_eq!(s["state"], "running");
    // A session waiting for answers costs no model time and does not count: another
    // slow one is taken; with two the model works on, a fourth is refused.
    let (status, body) = api
        .post("/api/sessions", json!({"command": "Make tea slowly."}))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let (status, body) = api.post("/api/sessions", json!({"command": "Make tea."})).await;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS, "{body}");
    // Stopping the held one.
    let (status, v) = api.delete(&format!("/api/sessions/{slow}")).await;
    assert_eq!(status, StatusCode::OK, "{v}");
    assert_eq!(v["state"], "stopped", "a stopped session is stopped, not failed");
    assert_eq!(v["outcome"]["finished"], "interrupted");
    let last = log_lines(&dir, &slow).pop().unwrap();
    assert!(
        last.contains(r#""type":"finished""#) && last.contains("interrupted"),
        "{last}"
    );
    let (status, _) = api.delete(&format!("/api/sessions/{slow}")).await;
    assert_eq!(status, StatusCode::CONFLICT);
    // With one stopped, a new session is taken again.
    let (status, _) = api.post("/api/sessions", json!({"command": "Make tea."})).await;
    assert_eq!(status, StatusCode::CREATED);
    model.open_gate(10);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rejected_plan_goes_back_to_the_model_and_an_edit_replaces_it() {
    let dir = temp_dir("review");
    let replies = egg_replies();
    let model = scripted(vec![replies[2].clone()]);
    let server = start(model, &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let id = api.new_session("Make scrambled egg.").await;
    let v = api.until(&id, &["finished"]).await;
    assert_eq!(v["round"], 1);
    let review = format!("/api/sessions/{id}/review");
    let (s, v) = api
        .post(
            &review,
            json!({"decision": "reject", "reason": "Use the small pan."}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let v = api.until(&id, &["finished"]).await;
    assert_eq!(v["outcome"]["rounds"], 2, "one more round");
    let said = v["answered"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(
        (
            said["review"].as_str(),
            said["answer"].as_str(),
            said["round"].as_u64()
        ),
        (Some("rejected"), Some("Use the small pan."), Some(1)),
        "the rejection is in the conversation: {v}"
    );
    assert!(
        v["outcome"]["review"].is_null(),
        "the new plan waits for its own review"
    );
    // Its changes are shown against the plan rejected, which is there to compare.
    assert_eq!(v["compared_with"], "rejected", "{v}");
    assert_eq!(
        v["rejected_plan"], v["outcome"]["final_plan"],
        "the same reply made both"
    );
    assert!(
        v["final_marks"].as_array().unwrap().iter().all(|m| m == "same"),
        "{v}"
    );
    let lines = log_lines(&dir, &id);
    let request: Value = lines
        .iter()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .rfind(|e| e["type"] == "request")
        .unwrap();
    assert!(
        request["message"]["content"]
            .as_str()
            .unwrap()
            .contains("Use the small pan.")
    );
    let mut plan = v["outcome"]["final_plan"].clone();
    plan[0]["OBJECT"] = json!("kitchen door");
    let (s, v) = api
        .post(
            &review,
            json!({"decision": "edit", "plan": plan, "edits": ["step 1: OBJECT=kitchen door"]}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["outcome"]["review"]["decision"], "edited");
    assert_eq!(v["outcome"]["final_plan"][0]["OBJECT"], "kitchen door");
    let (s, env) = api.get(&format!("/api/sessions/{id}/export/json")).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(
        env["plan"][0]["OBJECT"], "kitchen door",
        "the export is the edited plan"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_token_guards_every_api_call_and_bad_requests_get_one_sentence() {
    assert!(rap_serve::check_options(&"0.0.0.0:8620".parse().unwrap(), None).is_err());
    assert!(rap_serve::check_options(&"0.0.0.0:8620".parse().unwrap(), Some("short")).is_err());
    assert!(rap_serve::check_options(&"0.0.0.0:8620".parse().unwrap(), Some("0123456789abcdef0123")).is_ok());
    assert!(rap_serve::check_options(&"127.0.0.1:8620".parse().unwrap(), None).is_ok());

    let dir = temp_dir("token");
    let token = "s3cret-token-0123456789";
    let server = start(scripted(egg_replies()), &dir, "127.0.0.1:0", Some(token), 4).await;
    let anonymous = Api::new(server.addr, None);
    let wrong = Api::new(server.addr, Some("s3cret-token-0123456780"));
    let api = Api::new(server.addr, Some(token));
    for who in [&anonymous, &wrong] {
        let r = who
            .req(reqwest::Method::GET, "/api/sessions")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
        assert_eq!(r.headers()["www-authenticate"], "Bearer");
        let (s, _) = who.post("/api/sessions", json!({"command": "Make tea."})).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED);
    }
    let id = api.new_session("Make scrambled egg.").await;
    let r = anonymous
        .req(reqwest::Method::GET, &format!("/api/sessions/{id}/events"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "the event stream too");
    let (events, _) = read_events(&api, &id, None, |e| e.event == "started").await;
    assert_eq!(events[0].event, "started");
    // The page itself loads (it asks for the token), and never holds it.
    let page = reqwest::get(format!("http://{}/", server.addr)).await.unwrap();
    assert_eq!(page.status(), StatusCode::OK);
    assert!(
        page.headers()["content-security-policy"]
            .to_str()
            .unwrap()
            .contains("script-src 'self'")
    );
    let html = page.text().await.unwrap();
    assert!(!html.contains(token));
    for line in log_lines(&dir, &id) {
        assert!(!line.contains(token), "no token in the log");
    }

    // With a token, any Host is fine (the token is the guard).
    let r = api
        .req(reqwest::Method::GET, "/api/sessions")
        .header("host", "robot.lab.example")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);

    // Bad bodies: one sentence each, the right status.
    let send = |body: &'static str, content_type: &'static str| {
        api.req(reqwest::Method::POST, "/api/sessions")
            .header("content-type", content_type)
            .body(body)
            .send()
    };
    for (body, ct, status) in [
        (
            "{\"command\": \"\"}",
            "application/json",
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            "{\"command\": \"   \"}",
            "application/json",
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        ("{\"command\": ", "application/json", StatusCode::BAD_REQUEST),
        (
            "command=tea",
            "application/x-www-form-urlencoded",
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ),
        (
            "{\"command\": \"Tea.\", \"robot\": 1}",
            "application/json",
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            "{\"command\": \"Tea.\", \"strategy\": \"magic\"}",
            "application/json",
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (
            "{\"command\": \"Tea.\", \"max_rounds\": 0}",
            "application/json",
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
    ] {
        let r = send(body, ct).await.unwrap();
        assert_eq!(r.status(), status, "{body}");
        let v = json_of(r).await;
        let msg = v["error"].as_str().unwrap();
        assert!(msg.ends_with('.') && !msg.contains('\n'), "one sentence: {msg}");
    }
    let huge = format!("{{\"command\": \"{}\"}}", "a".repeat(300 * 1024));
    let r = api
        .req(reqwest::Method::POST, "/api/sessions")
        .header("content-type", "application/json")
        .body(huge)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::PAYLOAD_TOO_LARGE);
    let long = json!({"command": "a".repeat(2_001)});
    let (s, _) = api.post("/api/sessions", long).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    server.shutdown().await;

    // Without a token, a request for another host name (DNS rebinding) is refused.
    let dir = temp_dir("host");
    let server = start(scripted(egg_replies()), &dir, "127.0.0.1:0", None, 4).await;
    let api = Api::new(server.addr, None);
    let r = api
        .req(reqwest::Method::GET, "/api/sessions")
        .header("host", "attacker.example:8620")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::MISDIRECTED_REQUEST);
    let (s, _) = api.get("/api/sessions").await;
    assert_eq!(s, StatusCode::OK, "127.0.0.1 itself is fine");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_sends_its_body_or_headers_slowly_is_cut_off() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let dir = temp_dir("slow-body");
    let server = Server::start(
        scripted(egg_replies()),
        ServeOptions {
            call_limit: Duration::from_millis(300),
            ..options(&dir, "127.0.0.1:0", None, 4, settings())
        },
    )
    .await
    .unwrap();
    let mut tcp = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let head = "POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"command\"";
    tcp.write_all(head.as_bytes()).await.unwrap();
    let mut reply = Vec::new();
    let read = tokio::time::timeout(Duration::from_secs(10), tcp.read_to_end(&mut reply)).await;
    assert!(read.is_ok(), "the server answers instead of waiting for the rest");
    let reply = String::from_utf8_lossy(&reply);
    assert!(reply.starts_with("HTTP/1.1 408"), "{reply}");
    assert!(reply.contains("longer than 0.3 s"), "{reply}");
    // Nothing was started.
    let (_, list) = Api::new(server.addr, None).get("/api/sessions").await;
    assert_eq!(list, json!([]));
    // Headers sent slowly (slow-loris): the connection is closed, not held.
    let mut tcp = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    tcp.write_all(b"GET /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        .await
        .unwrap();
    let mut rest = Vec::new();
    let closed = tokio::time::timeout(Duration::from_secs(10), tcp.read_to_end(&mut rest)).await;
    assert!(
        closed.is_ok(),
        "the server closes a connection whose headers do not come"
    );
    assert!(!String::from_utf8_lossy(&rest).contains("200 OK"));
    server.shutdown().await;
}

#[path = "serve/browser.rs"]
mod browser;

/// Answers every question of a session (with `answer(i)`) until it is over; how many
/// questions it put to the person.
async fn answer_all(api: &Api, id: &str, answer: impl Fn(usize) -> String) -> (usize, Value) {
    let mut asked = 0;
    loop {
        let v = api.until(id, &["waiting", "finished", "failed"]).await;
        if v["state"] != "waiting" {
            return (asked, v);
        }
        let qs = v["questions"].as_array().unwrap().clone();
        let answers: Vec<Value> = qs
            .iter()
            .enumerate()
            .map(|(i, q)| json!({"question_id": q["id"], "answer": answer(asked + i)}))
            .collect();
        asked += qs.len();
        let (status, body) = api
            .post(
                &format!("/api/sessions/{id}/answers"),
                json!({ "answers": answers }),
            )
            .await;
        // The state is `running` from here until the next questions or the end.
        assert_eq!(status, StatusCode::OK, "{body}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sessions_of_a_household_share_one_memory_that_the_page_can_correct() {
    let dir = temp_dir("memory");
    let store = rap_memory::Store::open(&dir.join("data").join("memory.sqlite")).unwrap();
    let memory = MemoryOptions {
        store: Arc::new(std::sync::Mutex::new(store)),
        household: "home".into(),
        max_age: None,
        tokens: 400,
    };
    // The real replies of a capable model to the scrambled-egg task.
    let model = scripted(egg_replies());
    let server = start_remembering(
        model,
        &dir.join("sessions"),
        4,
        Some(memory),
        rap_serve::IDLE_TIMEOUT,
    )
    .await;
    let api = Api::new(server.addr, None);
    let (_, info) = api.get("/api/info").await;
    assert_eq!(
        (info["memory"].clone(), info["household"].clone()),
        (json!(true), json!("home"))
    );

    let first = api.new_session("Make scrambled egg.").await;
    let (asked_first, v) = answer_all(&api, &first, |i| format!("Answer number {i}.")).await;
    assert!(asked_first >= 3, "the first session asks: {asked_first}");
    assert_eq!(v["state"], "finished", "{v}");
    assert_eq!(v["household"], "home");

    let (status, listed) = api.get("/api/households/home/memory").await;
    assert_eq!(status, StatusCode::OK, "{listed}");
    let facts = listed["facts"].as_array().unwrap().clone();
    assert!(!facts.is_empty() && facts.len() <= asked_first, "{listed}");
    assert!(facts.iter().all(|f| f["session"] == first.as_str()), "{listed}");

    // The second session of the household is answered from memory.
    let second = api.new_session("Make scrambled egg.").await;
    let (asked_second, v) = answer_all(&api, &second, |i| format!("Second answer {i}.")).await;
    assert!(
        asked_second <= 1,
        "asked {asked_second} where the first asked {asked_first}: {v}"
    );
    let remembered = v["answered"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["remembered"] == true)
        .count();
    assert!(remembered >= asked_first - 1, "{v}");

    // Another household starts cold.
    let (status, body) = api
        .post(
            "/api/sessions",
            json!({"command": "Make scrambled egg.", "household": "cabin"}),
        )
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let cabin = body["id"].as_str().unwrap().to_string();
    let (asked_cabin, _) = answer_all(&api, &cabin, |i| format!("Cabin answer {i}.")).await;
    assert_eq!(asked_cabin, asked_first);

    // The page corrects and forgets facts.
    let id = facts[0]["id"].as_i64().unwrap();
    let r = api
        .req(
            reqwest::Method::PATCH,
            &format!("/api/households/home/memory/{id}"),
        )
        .header("content-type", "application/json")
        .body(json!({"answer": "On the counter."}).to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let new = json_of(r).await["id"].as_i64().unwrap();
    let (_, listed) = api.get("/api/households/home/memory").await;
    assert!(
        listed["facts"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["id"] == new && f["answer"] == "On the counter.")
    );
    let (status, _) = api.delete(&format!("/api/households/home/memory/{new}")).await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, body) = api.delete(&format!("/api/households/home/memory/{new}")).await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
    server.shutdown().await;

    // A server without memory says so.
    let server = start(
        scripted(egg_replies()),
        &temp_dir("memory-off"),
        "127.0.0.1:0",
        None,
        4,
    )
    .await;
    let api = Api::new(server.addr, None);
    let (status, body) = api.get("/api/households/home/memory").await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    let (status, body) = api
        .post(
            "/api/sessions",
            json!({"command": "Make tea.", "household": "home"}),
        )
        .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    server.shutdown().await;
}

/// A request's question budget: a number is the session's, `null` no limit, none the
/// server's; the server says its own in /api/info.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_takes_the_question_budget_it_asks_for_or_the_servers() {
    let dir = temp_dir("budget");
    let mut template = settings();
    template.budget.max_questions = Some(rap_core::DEFAULT_QUESTION_BUDGET);
    let server = start_with(scripted(egg_replies()), &dir, "127.0.0.1:0", None, 8, template).await;
    let api = Api::new(server.addr, None);
    let (_, info) = api.get("/api/info").await;
    assert_eq!(info["max_questions"], 2, "{info}");
    for (body, budget) in [
        (json!({"command": "Make tea.", "max_questions": 1}), json!(1)),
        (
            json!({"command": "Make tea.", "max_questions": null}),
            Value::Null,
        ),
        (json!({"command": "Make tea."}), json!(2)),
        (json!({"command": "Make tea.", "max_questions": 0}), json!(0)),
    ] {
        let (status, v) = api.post("/api/sessions", body.clone()).await;
        assert_eq!(status, StatusCode::CREATED, "{v}");
        let id = v["id"].as_str().unwrap();
        // The log is written beside the session: wait for its first line.
        let mut first = None;
        for _ in 0..400 {
            let path = dir.join(format!("{id}.jsonl"));
            if let Some(line) = std::fs::read_to_string(path)
                .ok()
                .and_then(|t| t.lines().next().map(str::to_string))
            {
                first = Some(line);
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let started: Value = serde_json::from_str(&first.expect("a log line")).unwrap();
        assert_eq!(started["type"], "started", "{started}");
        assert_eq!(started["budget"]["max_questions"], budget, "{body}");
    }
    let (status, v) = api
        .post(
            "/api/sessions",
            json!({"command": "Make tea.", "max_questions": "two"}),
        )
        .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_left_waiting_is_parked_and_answering_it_resumes_it() {
    let dir = temp_dir("idle");
    let server = start_remembering(scripted(egg_replies()), &dir, 1, None, Duration::from_millis(150)).await;
    let api = Api::new(server.addr, None);
    let a = api.new_session("Make scrambled egg.").await;
    api.until(&a, &["waiting"]).await;
    // Waiting takes no place: a second session starts although the limit is one.
    let b = api.new_session("Make scrambled egg.").await;
    api.until(&b, &["waiting"]).await;
    let mut parked = Value::Null;
    for _ in 0..100 {
        let (_, v) = api.get(&format!("/api/sessions/{a}")).await;
        if v["parked"] == true {
            parked = v;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(parked["parked"], true, "parked after the idle timeout");
    assert_eq!(parked["state"], "waiting", "still waiting for its answers");
    let lines = log_lines(&dir, &a).len();
    // Answering resumes it from its log.
    let qs = parked["questions"].as_array().unwrap();
    let answers: Vec<Value> = qs
        .iter()
        .map(|q| json!({"question_id": q["id"], "answer": "In the fridge."}))
        .collect();
    let (status, body) = api
        .post(
            &format!("/api/sessions/{a}/answers"),
            json!({ "answers": answers }),
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    for _ in 0..400 {
        if log_lines(&dir, &a).len() > lines + 2 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let log = log_lines(&dir, &a);
    assert!(log.len() > lines + 2, "the resumed session went on");
    assert!(
        log[lines..].iter().any(|l| l.contains(r#""type":"answered""#)),
        "{log:?}"
    );
    // A parked session can be stopped too.
    let (status, v) = api.delete(&format!("/api/sessions/{b}")).await;
    assert!(status == StatusCode::OK, "{status} {v}");
    server.shutdown().await;
}

/// A server with a calibration whose options leave the Coke or the Sprite for "Bring me
/// a soda.", sessions made from `template`.
async fn start_calibrated(dir: &Path, template: SessionConfig) -> Server {
    // Scores "the Coke or the Sprite" for the object, the pick-up for the place.
    let model = Arc::new(Calibrated::new(
        scripted(egg_replies()),
        &[("A", 0.48), ("B", 0.48), ("D", 0.04)],
        &[("A", 0.99), ("L", 0.01)],
    ));
    let calibration = rap_core::clarify::Calibration {
        format: rap_core::clarify::FORMAT.into(),
        model: "fake-llm".into(),
        backend: "openai".into(),
        prompt_hash: rap_core::clarify::prompt_hash(),
        method: "logprobs".into(),
        temperature: 0.0,
        epsilon: 0.15,
        qhat: 0.6,
        n: 200,
        tasks: "test".into(),
        made: "now".into(),
        options: "scene".into(),
    };
    Server::start(
        model,
        ServeOptions {
            calibration: Some(calibration),
            ..options(dir, "127.0.0.1:0", None, 4, template)
        },
    )
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibrated_server_asks_its_one_question_before_the_first_plan() {
    let dir = temp_dir("calibrated");
    let server = start_calibrated(&dir, settings()).await;
    let api = Api::new(server.addr, None);
    let (status, body) = api
        .post(
            "/api/sessions",
            json!({"command": "Bring me a soda.", "scene": "a Coke, a Sprite, and an apple"}),
        )
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().unwrap().to_string();
    let v = api.until(&id, &["waiting"]).await;
    assert_eq!(v["round"], 0, "before any plan: {v}");
    let qs = v["questions"].as_array().unwrap();
    assert_eq!(qs.len(), 1);
    assert_eq!(qs[0]["id"], "r0q1");
    assert!(
        qs[0]["text"]
            .as_str()
            .unwrap()
            .starts_with("Which do you mean: A) the Coke: bring it to MASTER; B) the Sprite"),
        "{v}"
    );
    // The choices, one by one; a letter answered stands for its choice.
    assert_eq!(qs[0]["options"][0], "the Coke: bring it to MASTER", "{v}");
    assert_eq!(qs[0]["options"][1], "the Sprite: bring it to MASTER", "{v}");
    let (status, _) = api
        .post(
            &format!("/api/sessions/{id}/answers"),
            json!({"answers": [{"question_id": "r0q1", "answer": "b"}]}),
        )
        .await;
    assert_eq!(status, StatusCode::OK);
    let v = api.until(&id, &["waiting", "finished"]).await;
    assert!(v["round"].as_u64().unwrap() >= 1, "the loop runs on: {v}");
    let answered = log_lines(&dir, &id)
        .into_iter()
        .map(|l| serde_json::from_str::<Value>(&l).unwrap())
        .find(|e| e["type"] == "answered")
        .unwrap();
    assert_eq!(answered["answers"][0]["answer"], "the Sprite: bring it to MASTER");
    // Without a scene the options cannot be made: the session ends saying so.
    let id = api.new_session("Bring me a soda.").await;
    let v = api.until(&id, &["failed"]).await;
    assert!(
        v["outcome"]["failure"]
            .as_str()
            .unwrap()
            .contains("needs a scene that lists the objects"),
        "{v}"
    );
    server.shutdown().await;
}

/// A server planning in VirtualHome (the real executor) with a model whose plan for
/// Turn on light (432_1) lacks a WALK the lamp needs, until the executor's words tell it;
/// and the model.
async fn start_simulated(dir: &Path) -> (Server, Arc<dyn Model>) {
    use rap_eval::virtualhome::script_plan;
    let mut sim = rap_sim::VirtualHome::start().expect("the tests use the real executor: run rap sim setup");
    let task = sim.task("432_1").unwrap().clone();
    let missing = (0..task.reference.len())
        .filter(|&i| task.reference[i].starts_with("[WALK]"))
        .map(|i| {
            let mut lines = task.reference.clone();
            lines.remove(i);
            lines
        })
        .find(|lines| !sim.run_script("432_1", lines).unwrap().goal_success)
        .expect("a WALK the lamp needs");
    let compact = |plan: &rap_core::Plan| {
        json!({"plan": plan.steps, "analysis": "Nothing is missing.", "missing": [], "questions": []})
            .to_string()
    };
    let (first, repair) = (compact(&script_plan(&missing)), compact(&task.reference_plan()));
    let model: Arc<dyn Model> = Arc::new(rap_testkit::Responding::new(
        move |req: &rap_core::ChatRequest| {
            let told = req
                .messages
                .iter()
                .any(|m| m.content.contains("The robot ran your final RAP"));
            if told { repair.clone() } else { first.clone() }
        },
    ));
    let server = Server::start(
        model.clone(),
        ServeOptions {
            simulator: Some(rap_serve::world::SharedSimulator::new(Box::new(sim))),
            ..options(
                dir,
                "127.0.0.1:0",
                None,
                4,
                SessionConfig {
                    strategy: rap_core::Strategy::Compact,
                    ..settings()
                },
            )
        },
    )
    .await
    .unwrap();
    (server, model)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_virtualhome_session_runs_its_approved_plan_and_a_failure_goes_back() {
    let dir = temp_dir("virtualhome");
    let (server, model) = start_simulated(&dir).await;
    let api = Api::new(server.addr, None);
    let (_, info) = api.get("/api/info").await;
    assert_eq!(info["virtualhome"], true);
    let (s, v) = api.post("/api/sessions", json!({"virtualhome": "432_1"})).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let v = api.until(&id, &["finished"]).await;
    assert_eq!(v["command"], "Turn on light.", "the task's name is the command");
    let review = format!("/api/sessions/{id}/review");
    let (s, v) = api.post(&review, json!({"decision": "approve"})).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    // The run fails, goes back, and the repaired plan waits for its own review.
    let v = loop {
        let v = api.until(&id, &["finished"]).await;
        if v["outcome"]["review"].is_null() {
            break v;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(v["outcome"]["rounds"], 2, "{v}");
    let (s, v) = api.post(&review, json!({"decision": "approve"})).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let v = loop {
        let v = api.until(&id, &["finished"]).await;
        if !v["outcome"]["execution"].is_null() {
            break v;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let execution = &v["outcome"]["execution"];
    assert_eq!(
        (
            execution["goal_success"].as_bool(),
            execution["attempts"].as_u64()
        ),
        (Some(true), Some(2)),
        "{v}"
    );
    let kinds: Vec<String> = log_lines(&dir, &id)
        .iter()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["type"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(kinds.iter().filter(|k| *k == "executed").count(), 2, "{kinds:?}");
    assert_eq!(kinds.last().map(String::as_str), Some("finished"));
    // An unknown task, and a task on a server without a simulator: 422, one sentence.
    let (s, v) = api
        .post("/api/sessions", json!({"virtualhome": "no_such_task"}))
        .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("There is no VirtualHome task 'no_such_task'"),
        "{v}"
    );
    server.shutdown().await;
    let plain = start(model, &temp_dir("virtualhome-none"), "127.0.0.1:0", None, 4).await;
    let api = Api::new(plain.addr, None);
    let (s, v) = api
        .post(
            "/api/sessions",
            json!({"command": "Turn on light.", "virtualhome": "432_1"}),
        )
        .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert!(v["error"].as_str().unwrap().contains("runs no simulator"), "{v}");
    plain.shutdown().await;
}
