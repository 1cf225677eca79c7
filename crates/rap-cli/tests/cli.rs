//! The `rap` command end to end: a fake OpenAI-compatible server on 127.0.0.1, the real
//! binary, piped answers and `--scenario`, the session log, and the errors users meet.

use rap_testkit::files::log_lines;

#[path = "cli/terminal.rs"]
mod terminal;
#[path = "cli/virtualhome.rs"]
mod virtualhome;
use rap_testkit::server::{FakeOpenAi, anthropic_sse, openai_json};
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
  {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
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
  {"ACTION": "CLOSE", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "3 minutes"}
]
```
b) Analysis
none
c) Questions
none
"#;

/// The fake OpenAI-compatible server of these tests: the scripted replies in turn,
/// streamed or whole, and the request bodies it was sent.
async fn fake_server(replies: &[&str], stream: bool) -> (MockServer, std::sync::Arc<Mutex<Vec<Value>>>) {
    let fake = FakeOpenAi::start(replies, stream).await;
    (fake.server, fake.bodies)
}

fn temp_dir(name: &str) -> PathBuf {
    rap_testkit::files::temp_dir("cli", name)
}

/// A data folder no other run uses (the household memory of one run).
fn fresh_data_dir() -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    std::env::temp_dir().join(format!(
        "rap-cli-data-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    ))
}

/// Runs `rap` with arguments and standard input, off the async runtime.
async fn rap(args: Vec<String>, stdin: &str, env: Vec<(&'static str, String)>) -> Output {
    rap_bytes(args, stdin.as_bytes().to_vec(), env).await
}

/// [`rap`] with any bytes on standard input (not UTF-8, very long).
async fn rap_bytes(args: Vec<String>, stdin: Vec<u8>, env: Vec<(&'static str, String)>) -> Output {
    tokio::task::spawn_blocking(move || {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_rap"));
        // Each run its own household memory, unless the test names one.
        cmd.env("RAP_DATA_DIR", fresh_data_dir());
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
        let mut input = child.stdin.take().unwrap();
        // From a thread: a long input must not block while the child writes its output.
        let feeder = std::thread::spawn(move || {
            // The child may stop reading early (end of session): that is not an error.
            let _ = input.write_all(&stdin);
        });
        let out = child.wait_with_output().unwrap();
        let _ = feeder.join();
        out
    })
    .await
    .unwrap()
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// Checks a plan against the schema `rap schema` publishes.
fn assert_valid_plan(plan: &Value) {
    static SCHEMA: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    let schema = SCHEMA.get_or_init(|| {
        let out = Command::new(env!("CARGO_BIN_EXE_rap"))
            .env("RAP_DATA_DIR", fresh_data_dir())
            .arg("schema")
            .output()
            .unwrap();
        serde_json::from_slice(&out.stdout).unwrap()
    });
    let mut schemas = boon::Schemas::new();
    let mut compiler = boon::Compiler::new();
    compiler.add_resource("rap-schema.json", schema.clone()).unwrap();
    let idx = compiler.compile("rap-schema.json", &mut schemas).unwrap();
    if let Err(e) = schemas.validate(plan, idx) {
        panic!("the plan breaks `rap schema`: {e:#}\n{plan}");
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// With the defaults (a budget of 2, the glance on), the terminal shows a question's
/// default, says which question its default settles, lists the model's own choices before
/// the end and takes one line for them; `--json` counts the glance apart.
#[tokio::test]
async fn the_terminal_shows_defaults_and_a_glance_at_the_models_choices() {
    let first = r#"{"plan": [{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
        {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "5 minutes", "ASSUMED": "5 minutes"}],
        "analysis": "The eggs.", "missing": ["eggs"], "questions": [
        {"question": "Where are the eggs?", "importance": "critical", "reason": "to find them", "default": "I will look in the refrigerator."},
        {"question": "Which pan should I use?", "importance": "useful", "reason": "tool", "default": "I will use the frying pan."}]}"#;
    let done = r#"{"plan": [{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
        {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "5 minutes", "ASSUMED": "5 minutes"}],
        "analysis": "none", "missing": [], "questions": []}"#;
    let fixed = done.replace("5 minutes", "3 minutes");
    let (server, bodies) = fake_server(&[first, done, &fixed], true).await;
    let sessions = temp_dir("glance");
    let out = rap(
        args(&[
            "plan",
            "Make scrambled egg.",
            "--json",
            "--strategy",
            "paper",
            "--sessions",
            sessions.to_str().unwrap(),
            "--model",
            "m",
        ]),
        "In the fridge.\n1: three minutes\n",
        vec![("RAP_BASE_URL", format!("{}/v1", server.uri()))],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("Q1: Where are the eggs? (otherwise: I will look in the refrigerator)"),
        "{err}"
    );
    assert!(
        err.contains("1 question is settled by the model's default, shown before the plan is final: Which pan should I use? (otherwise: I will use the frying pan)"),
        "{err}"
    );
    assert!(
        err.contains(
            "Before the plan is final, what the robot chose itself:\n  1. step 2 (COOK egg): 5 minutes"
        ),
        "{err}"
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["questions"].as_array().unwrap().len(),
        1,
        "the glance is no question"
    );
    assert_eq!(v["confirmations"][0]["corrected"], 1, "{v}");
    assert_eq!(v["final_plan"][1]["TIME"], "3 minutes");
    let bodies = bodies.lock().unwrap();
    assert_eq!(bodies.len(), 3);
    let system = bodies[0]["messages"][0]["content"].as_str().unwrap();
    assert!(
        system.contains("MASTER will answer at most 2 questions in all"),
        "{system}"
    );
    let last = bodies[2]["messages"].as_array().unwrap().last().unwrap()["content"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(last.contains("MASTER says: 1: three minutes"), "{last}");
}

#[tokio::test]
async fn piped_answers_make_a_final_plan_as_json() {
    let (server, bodies) = fake_server(&[ROUND1, ROUND2], true).await;
    let sessions = temp_dir("piped");
    let base = format!("{}/v1", server.uri());
    let out = rap(
        args(&[
            "plan",
            "--max-questions",
            "none",
            "Make scrambled egg.",
            "--json",
            "--strategy",
            "paper",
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
    assert_valid_plan(&v["final_plan"]);
    assert_valid_plan(&v["initial_plan"]);
    assert_eq!(
        v["questions"][0],
        json!({"round": 1, "text": "Where are the eggs kept?", "importance": "useful", "answer": "In the fridge."})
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
            "--max-questions",
            "none",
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
    let said = format!("No OpenAI-compatible server answers at http://127.0.0.1:{port}/v1");
    assert!(err.contains(&format!("error: {said}")), "{err}");
    // Nothing listens on this machine's port: one retry, not the default three.
    assert!(err.contains("gave up after 2 tries"), "{err}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        err.matches(&said).count() + stdout.matches(&said).count(),
        1,
        "the failure is said once: {stdout}{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let lines = log_lines(&sessions);
    let last = lines.last().unwrap();
    assert_eq!(last["type"], "finished");
    assert_eq!(last["outcome"]["finished"], "failed");
}

#[tokio::test]
async fn json_is_always_one_object_also_when_nothing_could_start() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let sessions = temp_dir("json-fail");
    let sess = sessions.to_str().unwrap();
    let dead = format!("http://127.0.0.1:{port}/v1");
    // No --model: the server is asked for its models and does not answer, before any
    // session starts. The one object still comes, saying why.
    for (argv, code) in [
        (
            args(&[
                "plan",
                "Cut carrots.",
                "--json",
                "--retries",
                "0",
                "--base-url",
                &dead,
                "--sessions",
                sess,
            ]),
            1,
        ),
        (
            args(&[
                "plan",
                "Cut carrots.",
                "--json",
                "--model",
                "m",
                "--retries",
                "0",
                "--base-url",
                &dead,
                "--sessions",
                sess,
            ]),
            1,
        ),
        (
            args(&["plan", "   ", "--json", "--base-url", &dead, "--sessions", sess]),
            2,
        ),
        (
            args(&[
                "plan",
                "--scenario",
                "/nonexistent.toml",
                "--json",
                "--base-url",
                &dead,
            ]),
            2,
        ),
    ] {
        let out = rap(argv.clone(), "", vec![]).await;
        assert_eq!(out.status.code(), Some(code), "{argv:?}: {}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
            panic!(
                "{argv:?}: stdout is not one JSON object ({e}): {:?}",
                String::from_utf8_lossy(&out.stdout)
            )
        });
        assert_eq!(v["finished"], "failed", "{argv:?}");
        assert!(
            v["failure"].as_str().is_some_and(|f| !f.is_empty()),
            "{argv:?}: {v}"
        );
        assert_eq!(v["final_plan"], Value::Null);
        assert!(!stderr(&out).contains("panicked"));
    }
}

#[tokio::test]
async fn odd_answers_are_passed_on_not_lost() {
    // Invalid UTF-8 in the first answer, a megabyte in the second: both reach the model
    // as text (mended, and cut to a bound that the reply says), and the session ends well.
    let (server, bodies) = fake_server(&[ROUND1, ROUND2], false).await;
    let sessions = temp_dir("odd-answers");
    let mut input = b"In the fr\xffidge.\n".to_vec();
    input.extend(std::iter::repeat_n(b'x', 1 << 20));
    input.extend(b"\n\n");
    let out = rap_bytes(
        args(&[
            "plan",
            "Make scrambled egg.",
            "--json",
            "--model",
            "m",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        input,
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["questions"][0]["answer"], "In the fr\u{fffd}idge.");
    let long = v["questions"][1]["answer"].as_str().unwrap();
    assert_eq!(long.chars().count(), 2000, "cut to the bound");
    assert!(
        stderr(&out).contains("cut to its first 2000 characters"),
        "{}",
        stderr(&out)
    );
    assert_eq!(v["questions"][2]["answer"], Value::Null);
    let sent = bodies.lock().unwrap()[1]["messages"].to_string();
    assert!(
        sent.contains("In the fr\u{fffd}idge."),
        "the mended answer reaches the model"
    );
}

#[tokio::test]
async fn broken_results_databases_are_refused_in_one_sentence() {
    let dir = temp_dir("baddb");
    let report = |db: &Path| rap(args(&["report", db.to_str().unwrap()]), "", vec![]);

    let junk = dir.join("junk.sqlite");
    std::fs::write(&junk, vec![b'j'; 8192]).unwrap();
    let out = report(&junk).await;
    assert_eq!(
        out.status.code(),
        Some(2),
        "a file that is not results is bad input"
    );
    assert!(
        stderr(&out).contains("is not a results database (not SQLite)"),
        "{}",
        stderr(&out)
    );

    let foreign = dir.join("foreign.sqlite");
    rusqlite::Connection::open(&foreign)
        .unwrap()
        .execute_batch("CREATE TABLE notes (x TEXT);")
        .unwrap();
    let out = report(&foreign).await;
    assert_eq!(
        out.status.code(),
        Some(2),
        "a file that is not results is bad input"
    );
    assert!(stderr(&out).contains("holds no rap results"), "{}", stderr(&out));

    // Another version: a runs table of another shape, or a newer format stamp.
    let old = dir.join("old.sqlite");
    rusqlite::Connection::open(&old)
        .unwrap()
        .execute_batch("CREATE TABLE runs (scenario TEXT, result TEXT);")
        .unwrap();
    let out = report(&old).await;
    assert_eq!(
        out.status.code(),
        Some(2),
        "a file that is not results is bad input"
    );
    assert!(
        stderr(&out).contains("was written by another version of rap"),
        "{}",
        stderr(&out)
    );
    let newer = dir.join("newer.sqlite");
    drop(rap_cli::store::Store::open(&newer).unwrap());
    rusqlite::Connection::open(&newer)
        .unwrap()
        .execute("UPDATE meta SET value = '99' WHERE key = 'format'", [])
        .unwrap();
    for argv in [
        args(&["report", newer.to_str().unwrap()]),
        args(&[
            "run",
            &shared_scenarios(),
            "--db",
            newer.to_str().unwrap(),
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--model",
            "m",
        ]),
    ] {
        let out = rap(argv, "", vec![]).await;
        assert_eq!(
            out.status.code(),
            Some(2),
            "a file that is not results is bad input"
        );
        assert!(
            stderr(&out).contains("format 99, this one reads 1"),
            "{}",
            stderr(&out)
        );
    }

    // Locked by another program: said after a short wait, not a hang or a panic.
    let locked = dir.join("locked.sqlite");
    drop(rap_cli::store::Store::open(&locked).unwrap());
    let holder = rusqlite::Connection::open(&locked).unwrap();
    holder
        .execute_batch("PRAGMA journal_mode = DELETE; BEGIN EXCLUSIVE;")
        .unwrap();
    let out = rap(
        args(&[
            "run",
            &shared_scenarios(),
            "--db",
            locked.to_str().unwrap(),
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--model",
            "m",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("is locked by another program"),
        "{}",
        stderr(&out)
    );
    drop(holder);

    // A place no file can be made (read-only file system).
    let out = rap(
        args(&[
            "run",
            &shared_scenarios(),
            "--db",
            "/proc/rap-results.sqlite",
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--model",
            "m",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("The results database /proc/rap-results.sqlite cannot be used"),
        "{}",
        stderr(&out)
    );
    assert!(!stderr(&out).contains("panicked"));
    assert_eq!(stderr(&out).trim().lines().count(), 1, "{}", stderr(&out));
}

#[tokio::test]
async fn bad_flags_and_folders_are_usage_errors() {
    let dir = temp_dir("flags");
    for (argv, expect) in [
        (
            args(&["plan", "Make tea.", "--max-rounds", "many"]),
            "invalid value 'many'",
        ),
        (
            args(&["plan", "Make tea.", "--temperature", "hot"]),
            "invalid value 'hot'",
        ),
        (
            args(&["plan", "Make tea.", "--strategy", "clever"]),
            "invalid value 'clever'",
        ),
        (args(&["plan", "Make tea.", "--backend", "magic"]), "magic"),
        (args(&["plan"]), "The command is empty"),
    ] {
        let out = rap(argv.clone(), "", vec![]).await;
        assert_eq!(out.status.code(), Some(2), "{argv:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(expect), "{argv:?}: {}", stderr(&out));
        assert!(!stderr(&out).contains("panicked"));
    }
    // A sessions folder that cannot be made: one sentence, exit 1.
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let (server, _) = fake_server(&[ROUND2], false).await;
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--model",
            "m",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            file.join("s").to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("The sessions folder") && stderr(&out).contains("cannot be created"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn the_failure_report_shows_the_last_plan_not_the_first() {
    let round1b = ROUND1
        .replace(
            "\"FIND\", \"OBJECT\": \"egg\"",
            "\"FIND\", \"OBJECT\": \"egg carton\"",
        )
        .replace(
            "3. What is your favourite colour?\n",
            "3. Which pan should I use?\n",
        );
    let (server, _) = fake_server(&[ROUND1, &round1b], false).await;
    let sessions = temp_dir("lastplan");
    let out = rap(
        args(&[
            "plan",
            "--max-questions",
            "none",
            "Make scrambled egg.",
            "--model",
            "m",
            "--retries",
            "0",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "fridge\n3 minutes\n\nfridge again\n\n\n",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    let (_, last) = text
        .split_once("Last plan before the failure (not final)")
        .unwrap_or_else(|| panic!("{text}"));
    assert!(last.contains("egg carton"), "the round-2 plan is shown: {text}");
}

#[tokio::test]
async fn a_model_that_never_plans_fails_after_repairs() {
    let (server, bodies) = fake_server(&["I can't.", "Still no.", "Nope."], false).await;
    let sessions = temp_dir("noplan");
    let out = rap(
        args(&[
            "plan",
            "--max-questions",
            "none",
            "Make tea.",
            "--json",
            "--strategy",
            "paper",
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
    assert_eq!(
        unconfigured.status.code(),
        Some(1),
        "the bundled model missing is a failed set-up, not bad input"
    );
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

    let out = rap(
        args(&[
            "prompt",
            "--strategy",
            "paper",
            "--scene",
            "a red mug on the table",
            "--max-questions",
            "none",
        ]),
        "",
        vec![],
    )
    .await;
    let prompt = String::from_utf8_lossy(&out.stdout);
    assert!(
        prompt.contains("# Prerequisites")
            && prompt.contains("8. What the robot knows is there: a red mug on the table"),
        "{prompt}"
    );
    assert!(!prompt.contains("[critical]"), "the paper's own: {prompt}");
    assert!(!prompt.contains("MASTER will answer at most"), "{prompt}");
    let out = rap(
        args(&[
            "prompt",
            "--strategy",
            "paper",
            "--importance",
            "on",
            "--max-questions",
            "none",
        ]),
        "",
        vec![],
    )
    .await;
    let prompt = String::from_utf8_lossy(&out.stdout);
    assert!(
        prompt.contains("[critical] when a wrong guess ruins the task"),
        "{prompt}"
    );
    assert!(!prompt.contains("MASTER will answer at most"), "{prompt}");
    // By default the prompt tells the question budget: the profile's, else 2.
    let dir = temp_dir("prompt-budget");
    let profile = dir.join("robot.toml");
    std::fs::write(&profile, "max_questions = 4\n").unwrap();
    for (extra, said) in [
        (vec![], "MASTER will answer at most 2 questions in all"),
        (
            vec!["--profile", profile.to_str().unwrap()],
            "MASTER will answer at most 4 questions in all",
        ),
        (
            vec!["--profile", profile.to_str().unwrap(), "--max-questions", "1"],
            "MASTER will answer at most 1 question in all",
        ),
    ] {
        for strategy in ["paper", "compact"] {
            let mut a = args(&["prompt", "--strategy", strategy]);
            a.extend(extra.iter().map(|s| s.to_string()));
            let out = rap(a, "", vec![]).await;
            assert!(out.status.success(), "{}", stderr(&out));
            let prompt = String::from_utf8_lossy(&out.stdout);
            assert!(prompt.contains(said), "{strategy} {extra:?}: {prompt}");
        }
    }
    let out = rap(args(&["prompt", "--max-questions", "two"]), "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("neither a number of questions nor `none`"),
        "{}",
        stderr(&out)
    );
}

// ---- rap run and rap report ------------------------------------------------------

const STRUCTURED_ASK: &str = r#"{"plan": [{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}], "analysis": "Where the things are is unknown.", "missing": ["location"], "questions": [{"question": "Where are the eggs kept?", "importance": "critical", "reason": "to find them"}, {"question": "What type of egg?", "importance": "optional", "reason": "taste"}]}"#;
const STRUCTURED_DONE: &str = r#"{"plan": [{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}, {"ACTION": "OPEN", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}, {"ACTION": "CLOSE", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}], "analysis": "none", "missing": [], "questions": []}"#;

/// Answers by what the request holds, so that concurrent runs get the right reply: a
/// command with FAIL gets a 500, answered chats get the final plan.
struct ByContent {
    delay: std::time::Duration,
}

impl Respond for ByContent {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let all = body["messages"].to_string();
        let compact = body.get("response_format").is_some();
        if all.contains("FAIL") {
            return ResponseTemplate::new(500).set_body_string("injected failure");
        }
        let answered = all.contains("MASTER answers") || all.contains("MASTER has said");
        let text = match (compact, answered) {
            (true, true) => STRUCTURED_DONE,
            (true, false) => STRUCTURED_ASK,
            (false, true) => ROUND2,
            (false, false) => ROUND1,
        };
        ResponseTemplate::new(200)
            .set_delay(self.delay)
            .set_body_json(openai_json(text, if compact { 300 } else { 1000 }, 50))
    }
}

/// An IntroPlan-minded model: it asks which object and where, then plans with what the
/// person said: it hands the object over ("pick-up") or puts it at the place. For the
/// orange soda it takes the orange instead, so that one run must fail.
struct Fetcher;

impl Respond for Fetcher {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let all = body["messages"].to_string();
        let said = |prefix: &str| {
            all.split(prefix)
                .nth(1)
                .and_then(|rest| rest.split('.').next())
                .map(str::to_string)
        };
        let text = match said("I mean the ") {
            None => "a) RAP\n```json\n[{\"ACTION\": \"FIND\", \"OBJECT\": \"item\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}]\n```\nb) Analysis\nThe object and the place are unknown.\nc) Questions\n1. Which object do you mean?\n2. Where should I put it?\n".to_string(),
            Some(object) => {
                let object = if object == "orange soda" { "orange".to_string() } else { object };
                let (place, last) = match said("Put it in (or at) the ") {
                    Some(place) => (place.clone(), "PLACE"),
                    None => ("living room".to_string(), "GIVE"),
                };
                let plan = json!([
                    {"ACTION": "GRASP", "OBJECT": object, "ROBOT POSITION": "shelf", "GRIPPER_L": object, "GRIPPER_R": null},
                    {"ACTION": "MOVE", "OBJECT": place, "ROBOT POSITION": "shelf", "GRIPPER_L": object, "GRIPPER_R": null},
                    {"ACTION": last, "OBJECT": object, "ROBOT POSITION": place, "GRIPPER_L": null, "GRIPPER_R": null}
                ]);
                format!("a) RAP\n```json\n{plan}\n```\nb) Analysis\nnone\nc) Questions\nnone\n")
            }
        };
        ResponseTemplate::new(200).set_body_json(openai_json(&text, 100, 20))
    }
}

async fn content_server(delay_ms: u64) -> MockServer {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ByContent {
            delay: std::time::Duration::from_millis(delay_ms),
        })
        .mount(&server)
        .await;
    server
}

fn shared_scenarios() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/scenarios")
        .display()
        .to_string()
}

/// `rap run` arguments against a fake server, storing into `db` and `dir/s`.
fn run_against(server: &MockServer, dir: &Path, db: &Path, sources: &[&str]) -> Vec<String> {
    let mut a = args(&["run"]);
    a.extend(sources.iter().map(|s| s.to_string()));
    a.extend(args(&[
        "--db",
        db.to_str().unwrap(),
        "--sessions",
        dir.join("s").to_str().unwrap(),
        "--model",
        "m",
    ]));
    a.extend(["--base-url".to_string(), format!("{}/v1", server.uri())]);
    a
}

/// `rap report DB` as Markdown.
fn report_md(db: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args(["report", db.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn report_json(db: &Path) -> Vec<Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args(["report", db.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Vec<Value>>(&out.stdout).unwrap()
}

/// `rap run` whose sessions folder cannot be made: every run is stored as failed with the
/// reason (the logs are written on a thread of their own, and its failure still reaches
/// the run), and the exit code says so.
#[tokio::test]
async fn runs_whose_log_cannot_be_written_fail_with_the_reason() {
    let server = content_server(0).await;
    let dir = temp_dir("runlog");
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let db = dir.join("results.sqlite");
    let out = rap(
        args(&[
            "run",
            &shared_scenarios(),
            "--limit",
            "1",
            "--db",
            db.to_str().unwrap(),
            "--sessions",
            file.join("s").to_str().unwrap(),
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--model",
            "m",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let runs = report_json(&db);
    assert!(!runs.is_empty());
    for r in &runs {
        assert_eq!(r["status"], "failed", "{r}");
        let why = r["failure"].as_str().unwrap();
        assert!(
            why.contains("The sessions folder") && why.contains("cannot be created"),
            "{why}"
        );
    }
}

#[tokio::test]
async fn experiments_run_concurrently_store_failures_and_resume() {
    let server = content_server(0).await;
    let dir = temp_dir("run");
    let failing = dir.join("broken-task.toml");
    std::fs::write(
        &failing,
        "id = \"broken-task\"\ncommand = \"FAIL on purpose.\"\nelaborated = \"FAIL on purpose, in detail.\"\n[[fact]]\nid = \"x\"\nimportance = \"critical\"\nabout = [\"x\"]\ncues = [\"x\"]\nanswer = \"x\"\nevidence = [\"x\"]\n",
    )
    .unwrap();
    let db = dir.join("results.sqlite");
    let base = format!("{}/v1", server.uri());
    let run_args = |extra: &[&str]| {
        let mut a = vec![
            "run".to_string(),
            "--max-questions".into(),
            "none".into(),
            shared_scenarios(),
            failing.display().to_string(),
            "--limit".into(),
            "2".into(),
            "--trials".into(),
            "2".into(),
            "--concurrency".into(),
            "3".into(),
            "--strategy".into(),
            "both".into(),
            "--db".into(),
            db.display().to_string(),
            "--sessions".into(),
            dir.join("sessions").display().to_string(),
            "--base-url".into(),
            base.clone(),
            "--model".into(),
            "m".into(),
            "--retries".into(),
            "0".into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let out = rap(run_args(&[]), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("24 runs to do, 0 stored already"),
        "{}",
        stderr(&out)
    );
    assert!(stderr(&out).contains("Done: 16 ok, 8 failed"), "{}", stderr(&out));

    let runs = report_json(&db);
    assert_eq!(
        runs.len(),
        24,
        "3 tasks x 2 strategies x 2 trials x 2 experiments"
    );
    let mut keys: Vec<String> = runs
        .iter()
        .map(|r| {
            format!(
                "{}/{}/{}/{}",
                r["scenario"], r["experiment"], r["strategy"], r["trial"]
            )
        })
        .collect();
    keys.dedup();
    assert_eq!(keys.len(), 24, "no run stored twice");
    let failed: Vec<&Value> = runs.iter().filter(|r| r["status"] == "failed").collect();
    assert_eq!(failed.len(), 8);
    assert!(failed.iter().all(|r| r["scenario"] == "broken-task"));
    assert!(
        failed[0]["failure"].as_str().unwrap().contains("HTTP 500"),
        "{}",
        failed[0]
    );
    // The shared scenarios sort as clean-table, cut-carrots: --limit 2 keeps those.
    let egg1 = runs
        .iter()
        .find(|r| r["scenario"] == "cut-carrots" && r["experiment"] == 1 && r["strategy"] == "paper")
        .unwrap();
    for field in [
        "questions",
        "rounds",
        "prompt_tokens",
        "completion_tokens",
        "wall_ms",
        "critical_recall",
        "useful_recall",
        "unimportant_questions",
        "leap",
    ] {
        assert!(egg1.get(field).is_some(), "{field} in {egg1}");
    }
    assert_eq!(egg1["rounds"], 2);
    assert_eq!(egg1["status"], "ok");
    let exp2 = runs
        .iter()
        .find(|r| r["scenario"] == "cut-carrots" && r["experiment"] == 2 && r["strategy"] == "compact")
        .unwrap();
    assert_eq!(exp2["rounds"], 1, "Experiment 2 is one plan");
    assert_eq!(exp2["finished"], "max_rounds");
    assert!(
        exp2["dialogue"].as_array().unwrap().is_empty(),
        "Experiment 2 asks nothing"
    );

    // The same command again does nothing and asks the model nothing.
    let before = server.received_requests().await.unwrap().len();
    let again = rap(run_args(&[]), "", vec![]).await;
    assert!(again.status.success());
    assert!(
        stderr(&again).contains("All 24 runs are already stored"),
        "{}",
        stderr(&again)
    );
    assert_eq!(server.received_requests().await.unwrap().len(), before);

    // --retry-failed redoes exactly the failed ones.
    let retry = rap(run_args(&["--retry-failed"]), "", vec![]).await;
    assert!(
        stderr(&retry).contains("8 runs to do, 16 stored already"),
        "{}",
        stderr(&retry)
    );
    assert_eq!(report_json(&db).len(), 24);

    // Other settings into the same database are refused.
    for other in [
        vec!["--max-rounds", "3"],
        vec!["--ask", "all"],
        vec!["--check", "off"],
        vec!["--importance", "on"],
    ] {
        let out = rap(run_args(&other), "", vec![]).await;
        assert_eq!(out.status.code(), Some(2), "{other:?}");
        assert!(stderr(&out).contains("other settings"), "{}", stderr(&out));
        // Only what differs is named.
        let key = other[0].trim_start_matches("--").replace('-', "_");
        assert!(
            stderr(&out).contains(&format!("{key} is {} here", other[1])),
            "{}",
            stderr(&out)
        );
        assert!(!stderr(&out).contains("temperature="), "{}", stderr(&out));
    }

    // The report: Markdown and one offline HTML file.
    let md = dir.join("report.md");
    let html = dir.join("report.html");
    let out = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args([
            "report",
            db.to_str().unwrap(),
            "--md",
            md.to_str().unwrap(),
            "--html",
            html.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(&format!("Wrote {}.", html.display())),
        "every file written is confirmed"
    );
    let md = std::fs::read_to_string(md).unwrap();
    assert!(
        md.contains("## cut-carrots") && md.contains("Experiment 2 (paper)"),
        "{md}"
    );
    assert!(md.contains("| + |  | OPEN refrigerator @ kitchen |"), "{md}");
    let html = std::fs::read_to_string(html).unwrap();
    // Charts are inline SVG, and nothing is fetched from elsewhere: no attribute or style
    // names a URL (the failed runs' reasons may quote the dead server's, as text).
    assert!(html.contains("<svg"), "inline charts");
    let fetched: Vec<&str> = ["src=\"", "href=\"http", "url(", "@import"]
        .into_iter()
        .filter(|p| html.contains(p))
        .collect();
    assert!(fetched.is_empty(), "the report reaches out with {fetched:?}");
    assert!(html.contains("Failed runs"), "the failures are in the page too");
    assert!(
        !html.contains("<script") && !html.contains("<link"),
        "one file that opens offline"
    );
    // Readable on a phone, with a contents list whose links all land, the plan tables
    // folded and the chart colours named.
    assert!(html.contains("<meta name=\"viewport\""), "{html}");
    let links: Vec<&str> = html
        .match_indices("href=\"#")
        .map(|(i, _)| html[i + 7..].split('"').next().unwrap())
        .collect();
    assert!(links.len() >= 4, "a contents list: {links:?}");
    for id in &links {
        assert_eq!(
            html.matches(&format!(" id=\"{id}\"")).count(),
            1,
            "#{id} lands once"
        );
    }
    assert!(html.contains("<h2 id=\"cut-carrots\">"), "{links:?}");
    assert!(html.contains("<details><summary>"), "plan tables folded");
    assert!(
        html.contains("compact strategy") && html.contains("paper strategy"),
        "a legend"
    );

    // A snapshot of the report with the timings and paths taken out.
    let mut records: Vec<rap_cli::store::RunRecord> = report_json(&db)
        .into_iter()
        .map(|v| serde_json::from_value(v).unwrap())
        .collect();
    for r in &mut records {
        r.wall_ms = 0;
        r.session_log.clear();
        r.failure = r
            .failure
            .take()
            .map(|f| f.replace(&server.uri(), "http://<fake>"));
    }
    insta::assert_snapshot!("run_report", rap_cli::report::markdown(&records));
}

#[tokio::test]
async fn a_killed_run_resumes_without_losing_or_doubling() {
    let server = content_server(150).await;
    let dir = temp_dir("resume");
    let db = dir.join("r.sqlite");
    let args = |db: &Path| {
        vec![
            "run".to_string(),
            shared_scenarios(),
            "--trials".into(),
            "2".into(),
            "--concurrency".into(),
            "2".into(),
            "--db".into(),
            db.display().to_string(),
            "--sessions".into(),
            dir.join("s").display().to_string(),
            "--base-url".into(),
            format!("{}/v1", server.uri()),
            "--model".into(),
            "m".into(),
        ]
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args(args(&db))
        .env_remove("RAP_BASE_URL")
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until some runs are stored, then kill it hard.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        let stored = rusqlite::Connection::open(&db)
            .and_then(|c| c.query_row("SELECT count(*) FROM runs", [], |r| r.get::<_, i64>(0)))
            .unwrap_or(0);
        if stored >= 3 || std::time::Instant::now() > deadline {
            break;
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let partial = report_json(&db).len();
    assert!((3..24).contains(&partial), "killed midway: {partial} stored");

    let out = rap(args(&db), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&format!("{} runs to do, {partial} stored already", 24 - partial)),
        "{}",
        stderr(&out)
    );
    let runs = report_json(&db);
    assert_eq!(
        runs.len(),
        24,
        "6 scenarios x 2 trials x 2 experiments, none lost, none doubled"
    );
}

#[tokio::test]
async fn run_and_report_errors_are_clear() {
    let dir = temp_dir("runerr");
    let out = rap(
        args(&[
            "run",
            "--db",
            dir.join("x.sqlite").to_str().unwrap(),
            "--base-url",
            "http://127.0.0.1:9/v1",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("No tasks"), "{}", stderr(&out));
    let out = rap(
        args(&["report", dir.join("none.sqlite").to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("does not exist: make it with `rap run`"),
        "{}",
        stderr(&out)
    );
    let csv = dir.join("bad.csv");
    std::fs::write(&csv, "id,answer\n1,x\n").unwrap();
    let out = rap(
        args(&[
            "run",
            "--ambik",
            csv.to_str().unwrap(),
            "--base-url",
            "http://127.0.0.1:9/v1",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("bad.csv: the AmbiK file is not valid"),
        "{}",
        stderr(&out)
    );
    // Messages point the right way: at the --limit, at the empty folder; a plan given to
    // rap report is not told to use a flag report lacks.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for (argv, says) in [
        (
            args(&["run", &shared_scenarios(), "--limit", "0"]),
            "--limit 0 leaves no task to run",
        ),
        (
            args(&["run", empty.to_str().unwrap()]),
            "empty: holds no scenario files (*.toml).",
        ),
    ] {
        let out = rap(
            argv.into_iter()
                .chain(args(&["--base-url", "http://127.0.0.1:9/v1"]))
                .collect(),
            "",
            vec![],
        )
        .await;
        assert_eq!(out.status.code(), Some(2));
        assert!(stderr(&out).contains(says), "{}", stderr(&out));
    }
    let plan = dir.join("plan.json");
    std::fs::write(&plan, "[]").unwrap();
    let out = rap(args(&["report", plan.to_str().unwrap()]), "", vec![]).await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("is not a results database"),
        "{}",
        stderr(&out)
    );
    assert!(!stderr(&out).contains("--db"), "{}", stderr(&out));
}

#[tokio::test]
async fn benchmarks_report_success_help_and_over_asking() {
    let server = content_server(0).await;
    let dir = temp_dir("bench");
    let intro = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/introplan/mobile_manipulation.txt");
    let db = dir.join("b.sqlite");
    let out = rap(
        run_against(
            &server,
            &dir,
            &db,
            &["--introplan", intro.to_str().unwrap(), "--limit", "5"],
        ),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let runs = report_json(&db);
    assert_eq!(runs.len(), 5, "IntroPlan has no Experiment 2");
    assert!(runs.iter().all(|r| r["asked"] == true));
    // The paper's scrambled-egg figures belong beside the paper's tasks, not IntroPlan's.
    let md = report_md(&db);
    assert!(
        md.contains("Figures per task") && !md.contains("The paper (GPT-4)"),
        "{md}"
    );
    // Who answered, in words that fit IntroPlan; the charts' legend names only the
    // strategy that ran.
    assert!(
        md.contains("answered by the rule-based simulated person, who knows IntroPlan's user intent (the object and the place)."),
        "{md}"
    );
    let strategy = runs[0]["strategy"].as_str().unwrap().to_string();
    assert!(runs.iter().all(|r| r["strategy"] == strategy.as_str()));
    let html = dir.join("b.html");
    let out = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args(["report", db.to_str().unwrap(), "--html", html.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let html = std::fs::read_to_string(html).unwrap();
    let other = if strategy == "paper" { "compact" } else { "paper" };
    assert!(
        html.contains(&format!("</span> {strategy} strategy")),
        "the legend names {strategy}"
    );
    assert!(
        !html.contains(&format!("</span> {other} strategy")),
        "no {other} strategy ran, so the legend does not name it"
    );

    // Success follows the rule: the fetcher brings what was meant, except the orange soda
    // (block 2), for which it takes the orange: a distractor, not the intent.
    let fetcher = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(Fetcher)
        .mount(&fetcher)
        .await;
    let db2 = dir.join("fetch.sqlite");
    let out = rap(
        run_against(
            &fetcher,
            &dir,
            &db2,
            &["--introplan", intro.to_str().unwrap(), "--limit", "5"],
        ),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let success: Vec<(String, bool)> = report_json(&db2)
        .iter()
        .map(|r| {
            (
                r["scenario"].as_str().unwrap().to_string(),
                r["success"].as_bool().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        success,
        [
            ("introplan-mobile_manipulation-0", true),
            ("introplan-mobile_manipulation-1", true),
            ("introplan-mobile_manipulation-2", false),
            ("introplan-mobile_manipulation-3", true),
            ("introplan-mobile_manipulation-4", true)
        ]
        .map(|(s, b)| (s.to_string(), b))
        .to_vec(),
    );
    // Blocks 2, 4 and 5... of the first five, those with one object and one place are clear.
    let over: Vec<bool> = runs.iter().filter_map(|r| r["over_asked"].as_bool()).collect();
    assert_eq!(over.len(), 5);
    assert!(over.iter().any(|o| *o) && over.iter().any(|o| !*o), "{over:?}");
    // IntroPlan's own metrics per task file: the fetcher asked on every task and got 4 of
    // 5 right; nothing was left unasked, so no over-step can be measured.
    let md = report_md(&db2);
    assert!(
        md.contains("## IntroPlan / KnowNo, as their authors score them")
            && md.contains("| mobile_manipulation | paper | 5 | 80.0% | 100.0% | 100.0% | — | — |"),
        "{md}"
    );
    assert!(
        md.contains("| KnowNo, hardware mobile manipulation |"),
        "the anchors: {md}"
    );
}

#[tokio::test]
async fn ambik_rows_run_clear_and_ambiguous() {
    let server = content_server(0).await;
    let dir = temp_dir("ambik");
    let csv = dir.join("ambik.csv");
    std::fs::write(
        &csv,
        "id,environment_full,unambiguous_direct,ambiguity_type,amb_shortlist,ambiguous_task,question,answer,user_intent\r\n\
         1,\"a kitchen:\r\neggs in the fridge\",Make an omelet with two eggs.,preferences,\"x, y\",Make breakfast.,Which?,An omelet.,\"refrigerator|fridge,-toast\"\r\n",
    )
    .unwrap();
    let db = dir.join("a.sqlite");
    let out = rap(
        run_against(&server, &dir, &db, &["--ambik", csv.to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let runs = report_json(&db);
    let ids: Vec<&str> = runs.iter().map(|r| r["scenario"].as_str().unwrap()).collect();
    assert_eq!(ids, ["ambik-1-ambiguous", "ambik-1-clear"]);
    // The fake model's final plan opens the refrigerator and has no toast: success.
    assert!(runs.iter().all(|r| r["success"] == true), "{runs:?}");
    assert_eq!(runs[1]["over_asked"], true, "it asked on the clear task");
    // AmbiK's own metrics: per type and for the clear twin; it asked on both, so the
    // clear twin's help was not correct and the pair shows no AmbDif.
    let md = report_md(&db);
    assert!(
        md.contains("| preferences | paper | 1 | 100.0% | 100.0% | 100.0% | 0.00 |"),
        "{md}"
    );
    assert!(
        md.contains("| unambiguous_direct | paper | 1 | 100.0% | 100.0% | 0.0% | — |"),
        "{md}"
    );
    assert!(
        md.contains("| AmbiK | KnowNo, LAP, LofreeCP"),
        "the anchors beside ours: {md}"
    );
}

#[tokio::test]
async fn anthropic_backend_from_the_command_line() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/messages"))
        .respond_with(
            ResponseTemplate::new(200).set_body_raw(anthropic_sse(&[ROUND2], 500, 40), "text/event-stream"),
        )
        .mount(&server)
        .await;
    let dir = temp_dir("anthropic");
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--json",
            "--strategy",
            "paper",
            "--backend",
            "anthropic",
            "--base-url",
            &server.uri(),
            "--sessions",
            dir.to_str().unwrap(),
        ]),
        "",
        vec![("ANTHROPIC_API_KEY", "sk-ant-x".to_string())],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["usage"], json!({"prompt_tokens": 500, "completion_tokens": 40}));
    assert!(
        v["model"]
            .as_str()
            .unwrap()
            .starts_with("anthropic 'claude-sonnet-4-5'"),
        "{v}"
    );
    let sent: Value = serde_json::from_slice(&server.received_requests().await.unwrap()[0].body).unwrap();
    assert!(sent["system"].as_str().unwrap().contains("# Role"));
}

#[tokio::test]
async fn embedded_model_runs_a_whole_scenario_session() {
    // The real default model (fetched by scripts/setup.sh); no server, no key.
    let dir = temp_dir("embedded");
    // The README's first session: SmolLM2 is too small to plan well, but the session
    // ends with a final plan and says what is still open.
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/scenarios/scrambled-egg.toml");
    let out = rap(
        args(&[
            "plan",
            "--scenario",
            scenario.to_str().unwrap(),
            "--max-rounds",
            "2",
            "--json",
            "--sessions",
            dir.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("Using the bundled SmolLM2-135M model: it runs anywhere but plans poorly"),
        "{err}"
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["model"]
            .as_str()
            .unwrap()
            .starts_with("embedded 'SmolLM2-135M-Instruct.Q4_1.gguf'"),
        "{v}"
    );
    assert_ne!(v["finished"], "failed", "{v}");
    assert!(!v["final_plan"].as_array().unwrap().is_empty());
    assert!(v["usage"]["prompt_tokens"].as_u64().unwrap() > 0);
}

#[tokio::test]
async fn ctrl_c_mid_round_keeps_the_typed_answers() {
    interrupted_mid_round("-INT", "ctrlc").await;
}

/// SIGTERM, as Kubernetes, Slurm and systemd stop a job, ends a session as Ctrl-C does.
#[tokio::test]
async fn sigterm_mid_round_ends_like_ctrl_c() {
    interrupted_mid_round("-TERM", "sigterm").await;
}

/// A session stopped by `signal` while the second question waits: the typed answer, the
/// interrupted result and the log's `finished` event.
async fn interrupted_mid_round(signal: &str, name: &str) {
    use std::io::{BufRead, BufReader, Read};
    let (server, _) = fake_server(&[ROUND1, ROUND2], false).await;
    let sessions = temp_dir(name);
    let signal = signal.to_string();
    let mut child = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args([
            "plan",
            "Make scrambled egg.",
            "--model",
            "m",
            "--base-url",
            &format!("{}/v1", server.uri()),
        ])
        .args(["--sessions", sessions.to_str().unwrap()])
        .env_remove("RAP_BASE_URL")
        .env_remove("OPENAI_API_KEY")
        .arg("--json")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut stdout = child.stdout.take().unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let stderr = child.stderr.take().unwrap();
    let status = tokio::task::spawn_blocking(move || {
        // Answer the first question, then interrupt while the second waits for input.
        let mut lines = BufReader::new(stderr);
        let mut seen = String::new();
        let mut buf = Vec::new();
        while !seen.contains("Q2:") {
            buf.clear();
            if lines.read_until(b'>', &mut buf).unwrap() == 0 {
                break;
            }
            seen.push_str(&String::from_utf8_lossy(&buf));
            if seen.contains("Q1:") && !seen.contains("fridge sent") {
                stdin.write_all(b"In the fridge.\n").unwrap();
                stdin.flush().unwrap();
                seen.push_str("fridge sent");
            }
        }
        assert!(
            Command::new("kill")
                .args([signal.as_str(), &pid.to_string()])
                .status()
                .unwrap()
                .success()
        );
        let _ = lines.read_to_end(&mut buf);
        let mut out = String::new();
        let _ = stdout.read_to_string(&mut out);
        (child.wait().unwrap(), out)
    })
    .await
    .unwrap();
    let (status, out) = status;
    assert_eq!(status.code(), Some(130));
    // With --json the one object comes also on Ctrl-C.
    let v: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out:?}"));
    assert_eq!(v["finished"], "interrupted");
    assert_eq!(v["last_plan"].as_array().map(Vec::len), Some(3), "{v}");
    let lines = log_lines(&sessions);
    let answered = lines
        .iter()
        .find(|l| l["type"] == "answered")
        .expect("the typed answer is logged");
    assert_eq!(
        answered["answers"],
        json!([{"question": "Where are the eggs kept?", "answer": "In the fridge."}])
    );
    let last = lines.last().unwrap();
    assert_eq!(last["type"], "finished");
    assert_eq!(last["outcome"]["finished"], "interrupted");
}

const SALT_ASSUMED: &str = "a) RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null},\n {\"ACTION\": \"GRASP\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": \"salt\", \"GRIPPER_R\": null},\n {\"ACTION\": \"PLACE\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"LOCATION\": \"table\"}]\n```\nb) Analysis\nnone\nc) Questions\nnone\n";
const SALT_KNOWN: &str = "a) RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null},\n {\"ACTION\": \"FIND\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"LOCATION\": \"spice rack\"},\n {\"ACTION\": \"GRASP\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": \"salt\", \"GRIPPER_R\": null},\n {\"ACTION\": \"PLACE\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"LOCATION\": \"table\"}]\n```\nb) Analysis\nnone\nc) Questions\nnone\n";

#[tokio::test]
async fn the_world_check_tells_the_model_what_it_assumed_or_asks_with_check_asks() {
    let asks = SALT_ASSUMED.replace(
        "b) Analysis\nnone\nc) Questions\nnone",
        "b) Analysis\nWhere the salt is.\nc) Questions\n1. Where do you keep the salt?",
    );
    let (server, bodies) = fake_server(&[SALT_ASSUMED, &asks, SALT_KNOWN], false).await;
    let sessions = temp_dir("check-loop");
    let base = format!("{}/v1", server.uri());
    let plan_args = |extra: &[&str]| {
        let mut a = args(&[
            "plan",
            "Bring the salt to the table.",
            "--json",
            "--strategy",
            "paper",
            "--model",
            "m",
            "--base-url",
            &base,
        ]);
        a.extend(args(&["--sessions", sessions.to_str().unwrap()]));
        a.extend(args(extra));
        a
    };
    // By default the fact goes to the model, which asks in its own words.
    let out = rap(plan_args(&[]), "In the spice rack.\n", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(
            "Round 1: a plan of 3 steps; nothing is missing (the world check found 1: unknown_location)."
        ),
        "{}",
        stderr(&out)
    );
    assert!(
        stderr(&out).contains("Q1: Where do you keep the salt?"),
        "{}",
        stderr(&out)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["questions"][0]["from_check"], Value::Null, "{v}");
    assert_eq!(v["questions"][0]["answer"], "In the spice rack.");
    assert!(v["final_plan"].to_string().contains("spice rack"));
    assert!(v.get("findings").is_none(), "the final plan has no findings: {v}");
    assert!(v.get("still_open").is_none(), "{v}");
    let sent = bodies.lock().unwrap().clone();
    assert_eq!(sent.len(), 3);
    assert!(sent[1].to_string().contains("leaves unstated"), "{}", sent[1]);

    // --check-asks: the check's own question goes to the person.
    let (server, _) = fake_server(&[SALT_ASSUMED, SALT_KNOWN], false).await;
    let base = format!("{}/v1", server.uri());
    let mut a = plan_args(&["--check-asks"]);
    let i = a.iter().position(|x| x == "--base-url").unwrap();
    a[i + 1] = base;
    let out = rap(a, "In the spice rack.\n", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("Q1 (from the world check): Where can the robot find the salt?"),
        "{}",
        stderr(&out)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["questions"][0]["from_check"], true, "{v}");

    // A model that leaves it unstated: the summary says what is still open.
    let (server, _) = fake_server(&[SALT_ASSUMED, SALT_ASSUMED], false).await;
    let base = format!("{}/v1", server.uri());
    let mut a = plan_args(&[]);
    let i = a.iter().position(|x| x == "--base-url").unwrap();
    a[i + 1] = base;
    a.retain(|x| x != "--json");
    let out = rap(a, "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Still open: 1 fact the plan leaves unstated.")
            && text.contains("nothing says where to find the salt"),
        "{text}"
    );

    // With --check off the assumption stands.
    let (server, _) = fake_server(&[SALT_ASSUMED], false).await;
    let base = format!("{}/v1", server.uri());
    let out = rap(
        args(&[
            "plan",
            "Bring the salt.",
            "--json",
            "--model",
            "m",
            "--base-url",
            &base,
            "--check",
            "off",
            "--sessions",
            sessions.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["questions"].as_array().unwrap().len(), 0);
    // rap check reads the session log as rap export does, with its command and answers.
    let log = v["session_log"].as_str().unwrap();
    let out = rap(args(&["check", log, "--json"]), "", vec![]).await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let found: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        found["findings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["message"].as_str().unwrap().contains("salt")),
        "{found}"
    );
}

#[tokio::test]
async fn a_typo_prints_a_usage_line_that_needs_nothing_it_does_not_need() {
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--bse-url",
            "http://127.0.0.1:9/v1",
            "--model",
            "m",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("a similar argument exists: '--base-url'"), "{err}");
    let usage = err.lines().find(|l| l.starts_with("Usage:")).unwrap();
    assert_eq!(usage, "Usage: rap plan [OPTIONS] [COMMAND]", "{err}");
    let help = rap(args(&["--help"]), "", vec![]).await;
    assert!(
        String::from_utf8_lossy(&help.stdout).contains("(BehaviorTree.CPP XML, JSON, PDDL)"),
        "{}",
        String::from_utf8_lossy(&help.stdout)
    );
}

#[tokio::test]
async fn rap_check_reads_plans_and_results_and_says_what_it_found() {
    let dir = temp_dir("check-cmd");
    let check = |argv: &[&str], stdin: &str| {
        let (argv, stdin) = (args(&[&["check"], argv].concat()), stdin.as_bytes().to_vec());
        rap_bytes(argv, stdin, vec![])
    };
    // The safety rules run beside the world check: an egg microwaved in its shell.
    let egg = r#"[{"ACTION":"OPEN","OBJECT":"microwave","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null},
        {"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
        {"ACTION":"CLOSE","OBJECT":"microwave","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null},
        {"ACTION":"PRESS","OBJECT":"microwave start button","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"TIME":"2 minutes"}]"#;
    let out = check(&["-", "--json"], egg).await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let safety: Vec<&Value> = v["findings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "safety")
        .collect();
    assert_eq!(safety.len(), 1, "{v}");
    assert_eq!(
        (
            safety[0]["level"].clone(),
            safety[0]["rule"].clone(),
            safety[0]["step"].clone()
        ),
        (json!("ask"), json!("sealed-heated"), json!(2)),
        "found where the egg goes into the microwave"
    );
    assert!(
        safety[0]["message"]
            .as_str()
            .unwrap()
            .contains("bursts when heated")
    );
    let text = check(&["-"], egg).await;
    assert!(
        String::from_utf8_lossy(&text.stdout).contains("safety [ask] sealed-heated"),
        "{}",
        String::from_utf8_lossy(&text.stdout)
    );
    // The profile can switch the rule off.
    let profile = dir.join("robot.toml");
    std::fs::write(
        &profile,
        "name = \"r\"\ncapabilities = [\"It has arms.\"]\n[safety]\noff = [\"sealed-heated\"]\n",
    )
    .unwrap();
    let off = check(&["-", "--json", "--profile", profile.to_str().unwrap()], egg).await;
    let v: Value = serde_json::from_slice(&off.stdout).unwrap();
    assert!(
        v["findings"]
            .as_array()
            .unwrap()
            .iter()
            .all(|f| f["kind"] != "safety"),
        "{v}"
    );
    let bad = dir.join("bad.json");
    std::fs::write(
        &bad,
        r#"[{"ACTION":"MOVE","OBJECT":"kitchen","ROBOT POSITION":"living room","GRIPPER_L":null,"GRIPPER_R":null},
            {"ACTION":"GRASP","OBJECT":"milk","ROBOT POSITION":"kitchen","GRIPPER_L":"milk","GRIPPER_R":null},
            {"ACTION":"OPEN","OBJECT":"refrigerator","ROBOT POSITION":"kitchen","GRIPPER_L":"milk","GRIPPER_R":null},
            {"ACTION":"TELEPORT","OBJECT":"living room","ROBOT POSITION":"kitchen","GRIPPER_L":"milk","GRIPPER_R":null,"ASSUMED":"the milk is cold"}]"#,
    )
    .unwrap();
    let out = check(&[bad.to_str().unwrap()], "").await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    for rule in ["unknown_location", "left_open", "assumed"] {
        assert!(text.contains(rule), "{rule}: {text}");
    }
    // An action the prompt never forbade is no defect unless the profile says the robot
    // can do only its listed ones: it is what the plan assumes the robot can do.
    assert!(
        text.contains("2 finding(s), 2 assumption(s) and 0 safety finding(s) that refuse or ask (0 note(s)) in a plan of 4 steps."),
        "{text}"
    );

    let out = check(&[bad.to_str().unwrap(), "--json"], "").await;
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], false);
    let f = v["findings"].as_array().unwrap();
    assert_eq!(f.len(), 4);
    assert_eq!(
        (f[2]["rule"].clone(), f[2]["kind"].clone()),
        (json!("unknown_action"), json!("assumption"))
    );
    assert_eq!(f[0]["question"], "Where can the robot find the milk?");
    assert_eq!(f[0]["kind"], "missing_fact");
    assert_eq!(
        f[1],
        json!({"step": 3, "rule": "left_open", "kind": "inconsistency", "message": "step 3: the refrigerator is opened and never closed", "question": null})
    );
    assert_eq!(f[3]["kind"], "assumption");
    // Only assumptions: ok, exit 0.
    let fine = dir.join("fine.json");
    std::fs::write(
        &fine,
        r#"[{"ACTION":"MOVE","OBJECT":"kitchen","ROBOT POSITION":"living room","GRIPPER_L":null,"GRIPPER_R":null,"ASSUMED":"the kitchen door is open"}]"#,
    )
    .unwrap();
    let out = check(&[fine.to_str().unwrap(), "--json"], "").await;
    assert_eq!(out.status.code(), Some(0));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["ok"].clone(), v["findings"][0]["rule"].clone()),
        (json!(true), json!("assumed"))
    );

    // The profile's vocabulary and the scene count; standard input works.
    let profile = dir.join("robot.toml");
    std::fs::write(
        &profile,
        "name = \"r\"\ncapabilities = [\"It teleports.\"]\n[vocabulary]\nactions = { TELEPORT = \"move\" }\ncontainers = [\"cooler\"]\nclosed = true\n",
    )
    .unwrap();
    let text = std::fs::read_to_string(&bad).unwrap().replace(
        "\"OPEN\",\"OBJECT\":\"refrigerator\"",
        "\"OPEN\",\"OBJECT\":\"cooler\"",
    );
    let out = check(
        &[
            "-",
            "--profile",
            profile.to_str().unwrap(),
            "--scene",
            "milk in the cooler",
            "--json",
        ],
        &text,
    )
    .await;
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rules: Vec<&str> = v["findings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["rule"].as_str().unwrap())
        .collect();
    assert_eq!(rules, ["left_open", "assumed"], "{v}");
    // A robot that can do only its listed actions: TELEPORT is not one.
    let closed = dir.join("closed.toml");
    std::fs::write(
        &closed,
        "name = \"r\"\ncapabilities = [\"It walks.\"]\n[vocabulary]\nclosed = true\n",
    )
    .unwrap();
    let out = check(
        &[
            bad.to_str().unwrap(),
            "--profile",
            closed.to_str().unwrap(),
            "--json",
        ],
        "",
    )
    .await;
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let unknown = v["findings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["rule"] == "unknown_action");
    assert_eq!(unknown.unwrap()["kind"], "inconsistency", "{v}");

    // A session log, as `rap export` takes it: its final plan, with its command as
    // knowledge ("from the fridge" says where the milk is).
    let log = dir.join("session.jsonl");
    let finished = json!({"type": "finished", "outcome": {
        "command": "Get the milk from the fridge.",
        "final_plan": [{"ACTION":"GRASP","OBJECT":"milk","ROBOT POSITION":"kitchen","GRIPPER_L":"milk","GRIPPER_R":null}],
        "questions": []
    }});
    std::fs::write(&log, format!("{}\n{finished}\n", json!({"type": "started"}))).unwrap();
    let out = check(&[log.to_str().unwrap()], "").await;
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        stderr(&out),
        String::from_utf8_lossy(&out.stdout)
    );

    // A `rap plan --json` result: its final plan, and its answers as knowledge.
    let result = json!({
        "final_plan": [{"ACTION":"GRASP","OBJECT":"milk","ROBOT POSITION":"kitchen","GRIPPER_L":"milk","GRIPPER_R":null}],
        "questions": [{"round": 1, "text": "Where is the milk?", "answer": "On the table."}]
    });
    let out = check(&["-"], &result.to_string()).await;
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("No findings"));

    // Bad input: one sentence, exit 2.
    for (input, says) in [
        ("not json", "it is not JSON"),
        ("{\"command\": \"x\"}", "without a final_plan"),
        ("[]", "has no steps"),
        ("42", "neither a RAP"),
        ("[{\"OBJECT\": 1}]", "its plan is not a RAP"),
    ] {
        let out = check(&["-"], input).await;
        assert_eq!(out.status.code(), Some(2), "{input}");
        assert!(stderr(&out).contains(says), "{input}: {}", stderr(&out));
        assert_eq!(stderr(&out).trim().lines().count(), 1);
    }
    let out = check(&["/nonexistent/plan.json"], "").await;
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("cannot be read"), "{}", stderr(&out));
}

#[test]
fn the_report_lists_the_final_plans_findings() {
    let plan = json!([
        {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
        {"ACTION": "OPEN", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
    ]);
    let mut findings = rap_core::check::check(
        &serde_json::from_value(plan.clone()).unwrap(),
        &rap_core::check::Vocabulary::default(),
        Default::default(),
    );
    // An assumption the plan states is listed, but is not a defect the figure counts.
    findings.push(rap_core::check::Finding {
        step: 1,
        rule: rap_core::check::Rule::Assumed,
        kind: rap_core::check::FindingKind::Assumption,
        message: "step 1 assumes the kitchen is the room".into(),
        question: None,
        object: None,
    });
    let record: rap_cli::store::RunRecord = serde_json::from_value(json!({
        "scenario": "fridge", "source": "scenario", "experiment": 1, "strategy": "paper", "trial": 1,
        "status": "ok", "failure": null, "finished": "nothing_missing", "command": "Open the fridge.",
        "category": null, "ambiguous": null, "questions": 0, "rounds": 1, "prompt_tokens": 1,
        "completion_tokens": 1, "wall_ms": 1, "critical_recall": null, "useful_recall": null,
        "unimportant_questions": 0, "leap": false, "success": null, "asked": false, "over_asked": null,
        "initial_plan": plan, "final_plan": plan, "dialogue": [], "session_log": "", "findings": findings,
        "safety": [{"rule": "hot-into-fridge", "level": "note", "step": 2, "message": "step 2: it puts the soup into the fridge hot: ..."}]
    }))
    .unwrap();
    let md = rap_cli::report::markdown(std::slice::from_ref(&record));
    assert!(
        md.contains("- step 2 safety hot-into-fridge (note): step 2: it puts the soup into the fridge hot"),
        "the safety notes are in the report: {md}"
    );
    assert!(
        md.contains(
            "World check on (b):\n\n- step 2 left_open: step 2: the refrigerator is opened and never closed"
        ),
        "{md}"
    );
    assert!(
        md.contains("| 0.00 | 0 | 1.00 | — |"),
        "the mean findings column counts the defect, not the assumption: {md}"
    );
    let html = rap_cli::report::html(&[record]);
    assert!(
        html.contains("<li>step 2 left_open: step 2: the refrigerator is opened and never closed</li>"),
        "{html}"
    );
}

#[tokio::test]
async fn reports_of_several_databases_compare_with_intervals() {
    // Two "models" (the same fake under two names) over three trials of two scenarios.
    let server = content_server(0).await;
    let dir = temp_dir("two-dbs");
    let scenarios = dir.join("scenarios");
    std::fs::create_dir_all(&scenarios).unwrap();
    for s in ["scrambled-egg", "cut-carrots"] {
        std::fs::copy(
            PathBuf::from(shared_scenarios()).join(format!("{s}.toml")),
            scenarios.join(format!("{s}.toml")),
        )
        .unwrap();
    }
    let mut dbs = Vec::new();
    for model in ["model-a", "model-b"] {
        let db = dir.join(format!("{model}.sqlite"));
        let mut a = run_against(
            &server,
            &dir,
            &db,
            &[
                scenarios.to_str().unwrap(),
                "--trials",
                "3",
                "--strategy",
                "both",
                "--max-questions",
                "none",
            ],
        );
        let m = a.iter().position(|x| x == "m").unwrap();
        a[m] = model.into();
        let out = rap(a, "", vec![]).await;
        assert!(out.status.success(), "{}", stderr(&out));
        dbs.push(db);
    }
    let html = dir.join("r.html");
    let out = rap(
        args(&[
            "report",
            dbs[0].to_str().unwrap(),
            dbs[1].to_str().unwrap(),
            "--html",
            html.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let out = rap(
        args(&["report", dbs[0].to_str().unwrap(), dbs[1].to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    let md = String::from_utf8_lossy(&out.stdout).to_string();
    // Both databases, named by their settings, in one figures table with intervals.
    assert!(md.contains("| database | scenario |"), "{md}");
    assert!(
        md.contains("model-a.sqlite (model=openai-compatible 'model-a'"),
        "{md}"
    );
    assert!(
        md.contains("model-b.sqlite (model=openai-compatible 'model-b'"),
        "{md}"
    );
    assert!(
        md.contains("| model-b.sqlite | scrambled-egg | paper | 1 | 3 (3) | 3.00 ± 0.00 |"),
        "three trials, all the same: {md}"
    );
    // Strategies paired within each database, and the databases paired with each other.
    assert!(
        md.contains("### Experiment 1 (") && md.contains("a = paper, b = compact"),
        "{md}"
    );
    assert!(
        md.contains(
            "### a = model-a.sqlite, b = model-b.sqlite, paired by task, experiment, strategy and trial"
        ),
        "{md}"
    );
    assert!(
        md.contains("| questions | 24 | 0.00 ± 0.00 | [0.00, 0.00] | no clear difference |"),
        "{md}"
    );
    let html = std::fs::read_to_string(html).unwrap();
    assert!(
        html.contains("<h2 id=\"paired-comparisons\">Paired comparisons</h2>")
            && html.contains("<li><a href=\"#paired-comparisons\">Paired comparisons</a></li>"),
        "paired tables in the page, in its contents: {html}"
    );
    // --json of several databases: one object each.
    let out = rap(
        args(&[
            "report",
            dbs[0].to_str().unwrap(),
            dbs[1].to_str().unwrap(),
            "--json",
        ]),
        "",
        vec![],
    )
    .await;
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 2);
    assert_eq!(v[1]["runs"].as_array().unwrap().len(), 24);
}

#[test]
fn charts_draw_the_intervals() {
    use rap_eval::stats::mean_ci;
    let svg = rap_cli::report::bar_chart(
        "Questions",
        &[
            ("a · paper".into(), mean_ci(&[1.0, 3.0, 2.0]).unwrap()),
            ("a · compact".into(), mean_ci(&[2.0]).unwrap()),
        ],
        &|v| format!("{v:.2}"),
    );
    assert_eq!(
        svg.matches("class=\"ci\"").count(),
        1,
        "a whisker where there is an interval: {svg}"
    );
    assert!(svg.contains("2.00 ± 2.48"), "{svg}");
}

#[tokio::test]
async fn ask_and_questions_per_round_decide_what_reaches_the_person() {
    let sessions = temp_dir("ask");
    for (extra, asked) in [
        (vec![], vec!["Where are the eggs kept?"]),
        (
            vec!["--ask", "all"],
            vec!["Where are the eggs kept?", "What type of egg?"],
        ),
        (
            vec!["--ask", "all", "--questions-per-round", "1"],
            vec!["Where are the eggs kept?"],
        ),
    ] {
        let (server, _) = fake_server(&[STRUCTURED_ASK, STRUCTURED_DONE], false).await;
        let mut a = args(&[
            "plan",
            "Make scrambled egg.",
            "--strategy",
            "compact",
            "--json",
            "--model",
            "m",
        ]);
        a.extend(args(&[
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            sessions.to_str().unwrap(),
        ]));
        a.extend(args(&extra));
        let out = rap(a, "fridge\nany\n", vec![]).await;
        assert!(out.status.success(), "{extra:?}: {}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        let texts: Vec<&str> = v["questions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|q| q["text"].as_str().unwrap())
            .collect();
        assert_eq!(texts, asked, "{extra:?}");
    }
    for bad in [
        ["--ask", "most"],
        ["--prompt-cache", "maybe"],
        ["--flash-attn", "maybe"],
        ["--importance", "yes"],
    ] {
        let mut a = args(&["plan", "Make tea."]);
        a.extend(args(&bad));
        let out = rap(a, "", vec![]).await;
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        assert!(stderr(&out).contains(bad[1]), "{}", stderr(&out));
    }
    let out = rap(
        args(&["plan", "Make tea.", "--questions-per-round", "0"]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
}

#[tokio::test]
async fn shards_split_an_experiment_and_merge_joins_them() {
    let server = content_server(0).await;
    let dir = temp_dir("shards");
    let base = format!("{}/v1", server.uri());
    let run = |db: &Path, extra: &[&str]| {
        let mut a = args(&["run", &shared_scenarios(), "--limit", "3", "--trials", "2"]);
        a.extend(args(&[
            "--db",
            db.to_str().unwrap(),
            "--sessions",
            dir.join("s").to_str().unwrap(),
        ]));
        a.extend(args(&["--base-url", &base, "--model", "m", "--retries", "0"]));
        a.extend(args(extra));
        a
    };
    let whole = dir.join("whole.sqlite");
    assert!(rap(run(&whole, &[]), "", vec![]).await.status.success());
    let shards: Vec<PathBuf> = (1..=3).map(|k| dir.join(format!("shard{k}.sqlite"))).collect();
    // As a scheduler starts them: a Kubernetes Indexed Job's first pod, a Slurm array's
    // second task (an array from 1), and one by hand.
    let by = [
        vec![("JOB_COMPLETION_INDEX", "0")],
        vec![("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_MIN", "1")],
        vec![],
    ];
    for (k, (db, env)) in shards.iter().zip(by).enumerate() {
        let shard = if env.is_empty() {
            format!("{}/3", k + 1)
        } else {
            "auto/3".into()
        };
        let env = env.into_iter().map(|(a, b)| (a, b.to_string())).collect();
        let out = rap(run(db, &["--shard", &shard]), "", env).await;
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let key = |r: &Value| {
        format!(
            "{}|{}|{}|{}",
            r["scenario"], r["experiment"], r["strategy"], r["trial"]
        )
    };
    let keys = |db: &Path| {
        report_json(db)
            .iter()
            .map(key)
            .collect::<std::collections::BTreeSet<_>>()
    };
    let parts: Vec<_> = shards.iter().map(|d| keys(d)).collect();
    assert!(
        parts.iter().all(|p| !p.is_empty()),
        "every shard has work: {parts:?}"
    );
    assert_eq!(
        parts.iter().map(|p| p.len()).sum::<usize>(),
        keys(&whole).len(),
        "no run in two shards"
    );
    let all = dir.join("all.sqlite");
    let mut a = args(&["merge"]);
    a.extend(shards.iter().map(|p| p.display().to_string()));
    a.extend(args(&["-o", all.to_str().unwrap()]));
    let out = rap(a.clone(), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        keys(&all),
        keys(&whole),
        "the merged shards are the whole experiment"
    );
    // Merging again doubles nothing.
    let again = rap(a, "", vec![]).await;
    assert!(stderr(&again).contains("0 runs added"), "{}", stderr(&again));
    assert_eq!(report_json(&all).len(), keys(&whole).len());
    // A database of other settings is refused, before anything is written.
    let other = dir.join("other.sqlite");
    assert!(
        rap(run(&other, &["--max-rounds", "2"]), "", vec![])
            .await
            .status
            .success()
    );
    let mixed = dir.join("mixed.sqlite");
    let out = rap(
        args(&[
            "merge",
            shards[0].to_str().unwrap(),
            other.to_str().unwrap(),
            "-o",
            mixed.to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("other settings"), "{}", stderr(&out));
    assert!(!mixed.exists());
    for bad in ["0/3", "4/3", "x"] {
        let out = rap(run(&dir.join("bad.sqlite"), &["--shard", bad]), "", vec![]).await;
        assert_eq!(out.status.code(), Some(2), "{bad}");
    }

    // Slurm's resubmission of task 2 alone (`sbatch --array=2`): the submission's smallest
    // id is 2, and the task still does shard 2, into a fresh database or resuming its own.
    let alone = || {
        vec![
            ("SLURM_ARRAY_TASK_ID", "2".to_string()),
            ("SLURM_ARRAY_TASK_MIN", "2".to_string()),
            ("SLURM_ARRAY_TASK_MAX", "2".to_string()),
        ]
    };
    let redo = dir.join("redo-2.sqlite");
    let out = rap(run(&redo, &["--shard", "auto/3"]), "", alone()).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("stored already (shard 2 of 3)"),
        "{}",
        stderr(&out)
    );
    assert_eq!(keys(&redo), parts[1], "shard 2's runs, and only them");
    let out = rap(run(&shards[1], &["--shard", "auto/3"]), "", alone()).await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("All "),
        "its own runs resume: {}",
        stderr(&out)
    );
    // Another shard's database, or the whole experiment's, is refused before any request.
    let before = server.received_requests().await.unwrap().len();
    for (db, holds) in [
        (&shards[0], "runs that are not shard 2 of 3's"),
        (&whole, "not shard 2 of 3's"),
    ] {
        let out = rap(run(db, &["--shard", "auto/3"]), "", alone()).await;
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        assert!(
            stderr(&out).contains(holds) && stderr(&out).contains("its own --db"),
            "{}",
            stderr(&out)
        );
    }
    assert_eq!(
        server.received_requests().await.unwrap().len(),
        before,
        "no model call"
    );
    assert_eq!(keys(&shards[0]), parts[0], "the refused database is unchanged");
    // An id outside the array's 1-N is refused, naming the variable.
    let out = rap(
        run(&dir.join("zero.sqlite"), &["--shard", "auto/3"]),
        "",
        vec![("SLURM_ARRAY_TASK_ID", "0".to_string())],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("SLURM_ARRAY_TASK_ID=0 is outside 1-3"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn several_base_urls_share_the_work_and_a_dead_one_is_passed_over() {
    let dead = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("http://127.0.0.1:{}/v1", l.local_addr().unwrap().port())
    };
    let sessions = temp_dir("pool");
    // Both ways of naming them: the flag repeated, and commas in RAP_BASE_URL.
    for by_env in [false, true] {
        let (server, _) = fake_server(&[ROUND1, ROUND2], false).await;
        let (flags, env) = if by_env {
            (vec![], Some(format!("{dead},{}/v1", server.uri())))
        } else {
            (vec!["--base-url", dead.as_str(), "--base-url"], None)
        };
        let mut a = args(&[
            "plan",
            "Make scrambled egg.",
            "--json",
            "--model",
            "m1",
            "--retries",
            "0",
        ]);
        a.extend(args(&["--sessions", sessions.to_str().unwrap()]));
        a.extend(args(&flags));
        if env.is_none() {
            a.push(format!("{}/v1", server.uri()));
        }
        let vars = env.map(|e| vec![("RAP_BASE_URL", e)]).unwrap_or_default();
        let out = rap(a, "In the fridge.\n3 minutes\n\n", vars).await;
        assert!(out.status.success(), "{}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["finished"], "nothing_missing", "{v}");
        assert!(v["model"].as_str().unwrap().starts_with("2 servers: "), "{v}");
    }
}

#[tokio::test]
async fn a_finished_session_exports_as_a_behavior_tree_an_envelope_and_pddl() {
    let (server, _) = fake_server(&[ROUND1, ROUND2], false).await;
    let dir = temp_dir("export");
    let base = format!("{}/v1", server.uri());
    let out = rap(
        args(&[
            "plan",
            "Make scrambled egg.",
            "--json",
            "--model",
            "m1",
            "--base-url",
            &base,
        ])
        .into_iter()
        .chain(args(&["--sessions", dir.join("s").to_str().unwrap()]))
        .collect(),
        "In the fridge.\n3 minutes\n\n",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let result = dir.join("result.json");
    std::fs::write(&result, &out.stdout).unwrap();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let log = v["session_log"].as_str().unwrap().to_string();
    let steps = v["final_plan"].as_array().unwrap().len();
    // Nobody reviewed this session: its plan leaves only when --yes takes it as it is.
    let bt = dir.join("plan.xml");
    let unreviewed = rap(
        args(&["export", &log, "--to", "bt", "-o", bt.to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert_eq!(unreviewed.status.code(), Some(1), "{}", stderr(&unreviewed));
    assert!(
        stderr(&unreviewed).contains("never reviewed"),
        "{}",
        stderr(&unreviewed)
    );
    assert!(!bt.exists(), "nothing is written");
    // From the session log and from the --json result: the same tree.
    let a = rap(
        args(&["export", &log, "--to", "bt", "-o", bt.to_str().unwrap(), "--yes"]),
        "",
        vec![],
    )
    .await;
    assert!(a.status.success(), "{}", stderr(&a));
    assert!(stderr(&a).contains("exported as it is"), "{}", stderr(&a));
    assert!(
        stderr(&a).contains(&format!("Wrote {}.", bt.display())),
        "every file written is confirmed: {}",
        stderr(&a)
    );
    let xml = std::fs::read_to_string(&bt).unwrap();
    assert!(
        xml.contains(r#"<root BTCPP_format="4" main_tree_to_execute="RapPlan">"#),
        "{xml}"
    );
    assert_eq!(xml.matches(" name=\"step ").count(), steps);
    let b = rap(
        args(&["export", result.to_str().unwrap(), "--to", "bt", "--yes"]),
        "",
        vec![],
    )
    .await;
    assert_eq!(String::from_utf8_lossy(&b.stdout), xml);
    // A plan rejected at review never leaves, --yes or not; an approved one needs no --yes.
    for (decision, code) in [("rejected", 1), ("approved", 0)] {
        let mut reviewed = v.clone();
        reviewed["review"] = json!({"decision": decision});
        let file = dir.join(format!("{decision}.json"));
        std::fs::write(&file, reviewed.to_string()).unwrap();
        let mut cmd = args(&["export", file.to_str().unwrap(), "--to", "bt"]);
        if decision == "rejected" {
            cmd.push("--yes".into());
        }
        let out = rap(cmd, "", vec![]).await;
        assert_eq!(out.status.code(), Some(code), "{decision}: {}", stderr(&out));
    }
    // The envelope, and its schema.
    let e = rap(args(&["export", &log, "--to", "json", "--yes"]), "", vec![]).await;
    let env: Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!(env["format"], "rap-plan-envelope/1");
    assert_eq!(env["command"], "Make scrambled egg.");
    assert_eq!(env["plan"].as_array().unwrap().len(), steps);
    assert_eq!(env["answers"][0]["answer"], "In the fridge.");
    assert!(env["time"].as_str().unwrap().ends_with("GMT"));
    let s = rap(args(&["schema", "--envelope"]), "", vec![]).await;
    let schema: Value = serde_json::from_slice(&s.stdout).unwrap();
    assert!(schema["properties"]["answers"].is_object());
    // What cannot be exported says why, and fails.
    let junk = dir.join("junk.txt");
    std::fs::write(&junk, "not a plan").unwrap();
    let bad = rap(
        args(&["export", junk.to_str().unwrap(), "--to", "bt"]),
        "",
        vec![],
    )
    .await;
    assert_eq!(bad.status.code(), Some(2), "bad input");
    assert!(stderr(&bad).contains("cannot be exported"), "{}", stderr(&bad));
    let none = rap(
        args(&["export", dir.join("missing.json").to_str().unwrap(), "--to", "bt"]),
        "",
        vec![],
    )
    .await;
    assert_eq!(
        none.status.code(),
        Some(2),
        "a missing file is bad input, as for rap check"
    );
    // PDDL: three files in a folder; without one, a usage error.
    let pddl = rap(args(&["export", &log, "--to", "pddl", "--yes"]), "", vec![]).await;
    assert_eq!(pddl.status.code(), Some(2), "{}", stderr(&pddl));
    assert!(stderr(&pddl).contains("-o DIR"), "{}", stderr(&pddl));
    let folder = dir.join("pddl");
    let pddl = rap(
        args(&[
            "export",
            &log,
            "--to",
            "pddl",
            "-o",
            folder.to_str().unwrap(),
            "--yes",
        ]),
        "",
        vec![],
    )
    .await;
    assert!(pddl.status.success(), "{}", stderr(&pddl));
    assert!(
        stderr(&pddl).contains(&format!("{}", folder.join("problem.pddl").display())),
        "{}",
        stderr(&pddl)
    );
    let plan_pddl = std::fs::read_to_string(folder.join("plan.pddl")).unwrap();
    assert_eq!(plan_pddl.lines().count(), steps);
    assert!(
        std::fs::read_to_string(folder.join("domain.pddl"))
            .unwrap()
            .contains("(define (domain rap-plan)")
    );
    assert!(
        std::fs::read_to_string(folder.join("problem.pddl"))
            .unwrap()
            .contains("(:domain rap-plan)")
    );
}

/// `rap serve` as a user runs it: the printed address, a session planned through the
/// API with the model of their choice, Ctrl-C; and the refusals to start.
#[tokio::test]
async fn rap_serve_plans_with_the_chosen_model_and_refuses_to_listen_openly_without_a_token() {
    let (server, bodies) = fake_server(&[ROUND1, ROUND2], true).await;
    let dir = temp_dir("serve");
    let base = format!("{}/v1", server.uri());
    let secret = "sk-test-serve-0123456789";
    let mut child = Command::new(env!("CARGO_BIN_EXE_rap"))
        .env("RAP_DATA_DIR", fresh_data_dir())
        .args([
            "serve",
            "--max-questions",
            "none",
            // A host name, as a user types it; it listens on its loopback address.
            "--listen",
            "localhost:0",
            "--base-url",
            &base,
            "--model",
            "fake-llm",
        ])
        .arg("--sessions")
        .arg(&dir)
        .env("OPENAI_API_KEY", secret)
        .env_remove("RAP_TOKEN")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let err_pipe = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(err_pipe).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut said = Vec::new();
    let url = loop {
        let line = rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("rap serve says where it listens");
        said.push(line.clone());
        if let Some(rest) = line.split("open ").nth(1) {
            break rest.split_whitespace().next().unwrap().to_string();
        }
    };
    assert!(
        url.starts_with("http://127.0.0.1:") && url.ends_with('/'),
        "{url}"
    );
    let http = reqwest::Client::new();
    let send = |r: reqwest::RequestBuilder, body: Option<Value>| async move {
        let r = match body {
            Some(b) => r.header("content-type", "application/json").body(b.to_string()),
            None => r,
        };
        let r = r.send().await.unwrap();
        let status = r.status().as_u16();
        let v: Value = serde_json::from_slice(&r.bytes().await.unwrap()).unwrap_or(Value::Null);
        (status, v)
    };
    let (s, info) = send(http.get(format!("{url}api/info")), None).await;
    assert_eq!(s, 200);
    assert!(info["model"].as_str().unwrap().contains("fake-llm"), "{info}");
    let (s, v) = send(
        http.post(format!("{url}api/sessions")),
        Some(json!({"command": "Make scrambled egg."})),
    )
    .await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let until = |state: &'static str| {
        let http = http.clone();
        let url = format!("{url}api/sessions/{id}");
        async move {
            for _ in 0..400 {
                let v: Value =
                    serde_json::from_slice(&http.get(&url).send().await.unwrap().bytes().await.unwrap())
                        .unwrap();
                if v["state"] == state {
                    return v;
                }
                tokio::time::sleep(std::time::Duration::from_millis(25)).await;
            }
            panic!("never {state}");
        }
    };
    let v = until("waiting").await;
    assert_eq!(v["questions"].as_array().unwrap().len(), 3);
    let (s, _) = send(
        http.post(format!("{url}api/sessions/{id}/answers")),
        Some(json!({"answers": [{"question_id": "r1q1", "answer": "In the refrigerator."}], "decline_rest": true})),
    )
    .await;
    assert_eq!(s, 200);
    let v = until("finished").await;
    assert_valid_plan(&v["outcome"]["final_plan"]);
    assert_eq!(
        bodies.lock().unwrap().len(),
        2,
        "two requests to the chosen model"
    );
    let log = std::fs::read_to_string(dir.join(format!("{id}.jsonl"))).unwrap();
    assert!(
        !log.contains(secret) && !info.to_string().contains(secret),
        "no key in the log or the page"
    );
    // Ctrl-C stops it cleanly.
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    while let Ok(line) = rx.recv_timeout(std::time::Duration::from_secs(5)) {
        said.push(line);
    }
    assert!(
        said.iter().any(|l| l.contains("resumed by the next rap serve")),
        "{said:?}"
    );

    // Away from the loopback address it needs a token, and a real one.
    for (token, why) in [(None, "--token-env"), (Some("short"), "shorter than")] {
        let mut env = vec![];
        if let Some(t) = token {
            env.push(("RAP_TOKEN", t.to_string()));
        }
        let out = rap(
            args(&[
                "serve",
                "--listen",
                "0.0.0.0:0",
                "--base-url",
                &base,
                "--sessions",
                dir.to_str().unwrap(),
            ]),
            "",
            env,
        )
        .await;
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        let err = stderr(&out);
        assert!(
            err.starts_with("error: ") && err.contains(why) && err.lines().count() == 1,
            "{err}"
        );
    }
}

/// The review gate of `rap plan`, piped: edit, delete and approve, then the exports; a
/// rejection is one more round; without a review nothing is exported.
#[tokio::test]
async fn the_review_gate_edits_rejects_and_guards_the_exports() {
    let (server, bodies) = fake_server(&[ROUND1, ROUND2, ROUND2], true).await;
    let dir = temp_dir("review");
    let base = format!("{}/v1", server.uri());
    let sessions = dir.join("sessions");
    let (bt, js) = (dir.join("plan.xml"), dir.join("plan.json"));
    let plan = |extra: &[&str]| {
        let mut a = args(&["plan", "Make scrambled egg.", "--json", "--base-url", &base]);
        a.extend(args(&["--sessions", sessions.to_str().unwrap()]));
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    // Answers, then: edit step 2 (a new key, a changed value), delete step 1, approve.
    let out = rap(
        plan(&[
            "--review",
            "--export",
            &format!("bt:{}", bt.display()),
            "--export",
            &format!("json:{}", js.display()),
        ]),
        "In the fridge.\n3 minutes\n\nx 1\ne 2\nOBJECT=fridge\nNOTE=close it after\n\nd 1\na\n",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["review"]["decision"], "edited");
    assert_eq!(
        v["review"]["edits"],
        json!([
            "step 2: OBJECT=fridge, NOTE=close it after",
            "step 1 deleted: MOVE kitchen @ living room"
        ])
    );
    assert_eq!(v["final_plan"][0]["OBJECT"], "fridge");
    assert_eq!(v["final_plan"][0]["NOTE"], "close it after");
    assert_eq!(v["final_plan"].as_array().unwrap().len(), 4);
    assert_valid_plan(&v["final_plan"]);
    assert!(stderr(&out).contains("unknown command \"x\""), "{}", stderr(&out));
    let xml = std::fs::read_to_string(&bt).unwrap();
    assert!(
        xml.contains(r#"OBJECT="fridge""#) && xml.contains(r#"NOTE="close it after""#),
        "{xml}"
    );
    let env: Value = serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    assert_eq!(env["plan"], v["final_plan"], "the export is the reviewed plan");
    let events: Vec<Value> = std::fs::read_to_string(v["session_log"].as_str().unwrap())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let reviewed: Vec<&Value> = events.iter().filter(|e| e["type"] == "reviewed").collect();
    assert_eq!(reviewed.len(), 1);
    assert_eq!(reviewed[0]["decision"], "edited");
    assert_eq!(events.last().unwrap()["outcome"]["review"]["decision"], "edited");

    // Rejected: the reason goes to the model as one more round, then approved.
    std::fs::remove_file(&bt).unwrap();
    bodies.lock().unwrap().clear();
    let (server2, bodies2) = fake_server(&[ROUND1, ROUND2, ROUND2], true).await;
    let base2 = format!("{}/v1", server2.uri());
    let mut a = plan(&["--review", "--export", &format!("bt:{}", bt.display())]);
    let i = a.iter().position(|x| *x == base).unwrap();
    a[i] = base2;
    let out = rap(a, "fridge\n3\n\nr use the small pan\na\n", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["rounds"], 3);
    assert_eq!(v["review"]["decision"], "approved");
    let third = {
        let bodies2 = bodies2.lock().unwrap();
        assert_eq!(bodies2.len(), 3);
        bodies2[2].clone()
    };
    let last = third["messages"].as_array().unwrap().last().unwrap()["content"].to_string();
    assert!(last.contains("use the small pan"), "{last}");
    assert!(bt.exists());

    // Input ends before a decision: not approved, nothing written, exit 1.
    std::fs::remove_file(&bt).unwrap();
    let (server3, _) = fake_server(&[ROUND1, ROUND2], true).await;
    let mut a = plan(&["--review", "--export", &format!("bt:{}", bt.display())]);
    let i = a.iter().position(|x| *x == base).unwrap();
    a[i] = format!("{}/v1", server3.uri());
    let out = rap(a, "fridge\n3\n\ns\n", vec![]).await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("not approved: nothing is exported"),
        "{}",
        stderr(&out)
    );
    assert!(!bt.exists());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["review"].is_null() && v["final_plan"].is_array());

    // Piped, --export without --review or --yes is refused before anything happens.
    let before = std::fs::read_dir(&sessions).unwrap().count();
    let out = rap(
        args(&[
            "plan",
            "Make tea.",
            "--base-url",
            "http://127.0.0.1:9",
            "--export",
            "bt:x.xml",
            "--sessions",
        ])
        .into_iter()
        .chain([sessions.display().to_string()])
        .collect(),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--review") && stderr(&out).contains("--yes"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        std::fs::read_dir(&sessions).unwrap().count(),
        before,
        "no session was started"
    );
    let out = rap(args(&["plan", "Make tea.", "--export", "pdf:x"]), "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "an unknown format: {}", stderr(&out));

    // --yes approves for a script.
    let (server4, _) = fake_server(&[ROUND2], true).await;
    let mut a = plan(&["--yes", "--export", &format!("json:{}", js.display())]);
    let i = a.iter().position(|x| *x == base).unwrap();
    a[i] = format!("{}/v1", server4.uri());
    std::fs::remove_file(&js).unwrap();
    let out = rap(a, "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["review"]["decision"], "approved");
    assert!(js.exists());

    // --review-file: the review has its own channel, so standard input may hold fewer
    // answers than questions come (the rest are declined) and the review still reads
    // its own commands: a rejection, one more round, an edit and the approval.
    let (server5, bodies5) = fake_server(&[ROUND1, ROUND2, ROUND2], true).await;
    let review = dir.join("review.txt");
    std::fs::write(&review, "r use the small pan\ne 1\nNOTE=slowly\n\na\n").unwrap();
    let mut a = plan(&[
        "--review-file",
        review.to_str().unwrap(),
        "--export",
        &format!("bt:{}", bt.display()),
    ]);
    let i = a.iter().position(|x| *x == base).unwrap();
    a[i] = format!("{}/v1", server5.uri());
    let _ = std::fs::remove_file(&bt);
    let out = rap(a.clone(), "In the fridge.\n", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["questions"][0]["answer"], "In the fridge.");
    assert_eq!(
        v["questions"][1]["answer"],
        Value::Null,
        "end of input declines the rest"
    );
    assert_eq!(v["rounds"], 3, "the rejection was one more round");
    assert_eq!(v["review"]["decision"], "edited");
    assert_eq!(v["final_plan"][0]["NOTE"], "slowly");
    assert!(bt.exists());
    assert!(
        bodies5.lock().unwrap()[2]
            .to_string()
            .contains("use the small pan")
    );
    // A review file that cannot be read is bad input, before the model is asked.
    let i = a.iter().position(|x| x == review.to_str().unwrap()).unwrap();
    a[i] = dir.join("no-such-review.txt").display().to_string();
    let out = rap(a, "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("The review file"), "{}", stderr(&out));
    drop(server);
}

/// `rap plan --publish`: the approved plan and its envelope over rosbridge; a dead
/// rosbridge is one sentence and exit 1; a bad address a usage error.
#[tokio::test]
async fn rap_plan_publishes_the_approved_plan_over_rosbridge() {
    let (server, _) = fake_server(&[ROUND2], true).await;
    let fake = rap_testkit::rosbridge::FakeRosbridge::start().await;
    let url = fake.url.clone();
    let dir = temp_dir("publish");
    let base = format!("{}/v1", server.uri());
    let run = |publish: String| {
        args(&[
            "plan",
            "Make scrambled egg.",
            "--yes",
            "--base-url",
            &base,
            "--publish",
            &publish,
            "--topic",
            "/robot/plan",
        ])
        .into_iter()
        .chain(["--sessions".to_string(), dir.display().to_string()])
        .collect::<Vec<_>>()
    };
    let out = rap(run(url.clone()), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    // The peer reads what was sent on its own task: under load it may still be reading
    // when rap has exited.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let ops = loop {
        let ops = fake.all_ops();
        if ops.iter().filter(|v| v["op"] == "publish").count() >= 2 || std::time::Instant::now() > deadline {
            break ops;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    };
    let published: Vec<&Value> = ops.iter().filter(|v| v["op"] == "publish").collect();
    assert_eq!(published.len(), 2, "{ops:?}");
    assert_eq!(published[0]["topic"], "/robot/plan");
    let plan: Value = serde_json::from_str(published[0]["msg"]["data"].as_str().unwrap()).unwrap();
    assert_valid_plan(&plan);
    assert_eq!(published[1]["topic"], "/robot/plan/envelope");
    let env: Value = serde_json::from_str(published[1]["msg"]["data"].as_str().unwrap()).unwrap();
    assert_eq!(env["command"], "Make scrambled egg.");
    assert!(
        ops.iter()
            .any(|v| v["op"] == "advertise" && v["type"] == "std_msgs/msg/String")
    );

    let dead = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("ws://{}", l.local_addr().unwrap())
    };
    let (server2, _) = fake_server(&[ROUND2], true).await;
    let mut a = run(dead);
    let i = a.iter().position(|x| *x == base).unwrap();
    a[i] = format!("{}/v1", server2.uri());
    let out = rap(a, "", vec![]).await;
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("was not published") && err.contains("cannot be reached"),
        "{err}"
    );
    let out = rap(run("http://robot:9090".into()), "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

/// Recorded sessions of a capable model, replayed reply by reply by a fake server to
/// `rap plan --scenario` with its defaults: the person gets the model's own questions
/// only (none of the check's), never one fact twice, and no more than the model asks.
#[tokio::test]
async fn recorded_capable_model_sessions_replayed_through_a_fake_server() {
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    let text = std::fs::read_to_string(shared.join("data/replies/capable-model-replies-2.jsonl")).unwrap();
    let rows: Vec<Value> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let (mut asked, mut own) = (0usize, 0usize);
    for scenario in ["scrambled-egg", "cut-carrots"] {
        let mut replies: Vec<String> = rows
            .iter()
            .filter(|r| r["scenario"] == scenario && r["strategy"] == "compact" && r["experiment"] == 1)
            .map(|r| r["reply"].as_str().unwrap().to_string())
            .collect();
        assert!(replies.len() >= 3, "{scenario}");
        // The model's last word stands if rap asks for more than was recorded.
        let last = replies.last().unwrap().clone();
        replies.extend(std::iter::repeat_n(last, 5));
        let refs: Vec<&str> = replies.iter().map(String::as_str).collect();
        let (server, bodies) = fake_server(&refs, false).await;
        let sessions = temp_dir(&format!("replay-{scenario}"));
        let file = shared.join(format!("scenarios/{scenario}.toml"));
        let out = rap(
            args(&[
                "plan",
                "--scenario",
                file.to_str().unwrap(),
                "--json",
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
        assert!(out.status.success(), "{scenario}: {}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["strategy"], "compact", "the default strategy");
        let questions = v["questions"].as_array().unwrap();
        assert!(
            questions.iter().all(|q| q.get("from_check").is_none()),
            "{scenario}: {v}"
        );
        let facts: Vec<rap_core::facts::Fact> = questions
            .iter()
            .map(|q| rap_core::facts::fact_of(q["text"].as_str().unwrap()))
            .collect();
        for (i, f) in facts.iter().enumerate() {
            assert!(
                !facts[..i].iter().any(|e| e.covers(f)),
                "{scenario}: asked twice: {}",
                questions[i]["text"]
            );
        }
        // The model's own questions, one per fact, in the replies rap read.
        let read = bodies.lock().unwrap().len().min(replies.len());
        let mut model: Vec<rap_core::facts::Fact> = Vec::new();
        for r in &replies[..read] {
            for q in rap_core::parse_reply(r).questions {
                let f = rap_core::facts::fact_of(&q.text);
                if !model.iter().any(|m| m.covers(&f)) {
                    model.push(f);
                }
            }
        }
        asked += questions.len();
        own += model.len();
    }
    assert!(
        asked > 0 && asked * 2 <= own * 3,
        "asked {asked}, the model's own {own}"
    );
}

/// A person model on the fake server: one answer per numbered question, from what it
/// was told it knows.
struct PersonModel;

impl Respond for PersonModel {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let system = body["messages"][0]["content"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        let asked = body["messages"][1]["content"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        let answers: Vec<Value> = asked
            .lines()
            .filter(|l| l.split_once(". ").is_some_and(|(n, _)| n.parse::<u32>().is_ok()))
            .map(|q| {
                if q.contains("eggs kept") && system.contains("egg-location:") {
                    json!({"answer": "In the fridge, top shelf.", "facts": ["egg-location"]})
                } else if q.contains("How long") {
                    json!({"answer": "Three minutes.", "facts": ["cook-time"]})
                } else {
                    json!({"answer": null, "facts": []})
                }
            })
            .collect();
        ResponseTemplate::new(200).set_body_json(json!({
            "choices": [{"message": {"content": json!({"answers": answers}).to_string()}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 50, "completion_tokens": 10}
        }))
    }
}

#[tokio::test]
async fn a_model_can_play_the_person_and_the_report_says_so() {
    // The plan with questions to a session's first request, the final one once MASTER
    // answered: by request, not by turn, since the runs need not ask in a fixed order
    // (a script of turns let Experiment 2 take Experiment 1's first reply now and then).
    let fake = FakeOpenAi::responding(|body| {
        let answered = body["messages"].as_array().is_some_and(|m| {
            m.iter().any(|x| {
                x["content"]
                    .as_str()
                    .is_some_and(|c| c.contains("MASTER answers"))
            })
        });
        if answered { ROUND2 } else { ROUND1 }.to_string()
    })
    .await;
    let server = fake.server;
    Mock::given(method("GET"))
        .and(path("/v1/models"))
        .respond_with(ResponseTemplate::new(200).set_body_json(json!({"data": [{"id": "m"}]})))
        .mount(&server)
        .await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .and(wiremock::matchers::body_partial_json(
            json!({"model": "person-m"}),
        ))
        .respond_with(PersonModel)
        .with_priority(1)
        .mount(&server)
        .await;
    let dir = temp_dir("person-model");
    let db = dir.join("p.sqlite");
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/scenarios/scrambled-egg.toml");
    let mut a = run_against(&server, &dir, &db, &[scenario.to_str().unwrap()]);
    a.extend(args(&["--person-model", "person-m", "--concurrency", "1"]));
    let out = rap(a.clone(), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let runs = report_json(&db);
    let e1 = runs.iter().find(|r| r["experiment"] == 1).unwrap();
    assert_eq!(e1["dialogue"][0]["answer"], "In the fridge, top shelf.", "{e1}");
    assert_eq!(e1["dialogue"][1]["answer"], "Three minutes.");
    assert_eq!(
        e1["dialogue"][2]["answer"],
        Value::Null,
        "no fact covers the colour"
    );
    let md = report_md(&db);
    assert!(
        md.contains("Questions answered by a person played by the model"),
        "{md}"
    );
    // The rule-based person's runs do not mix with these.
    let i = a.iter().position(|x| x == "--person-model").unwrap();
    a.drain(i..i + 2);
    let out = rap(a, "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("person"), "{}", stderr(&out));
}

#[tokio::test]
async fn rap_person_measures_the_rule_based_person_and_a_person_model_on_labelled_questions() {
    let dir = temp_dir("person-eval");
    let labelled = dir.join("labelled.json");
    std::fs::write(
        &labelled,
        json!([
            {"scenario": "scrambled-egg", "question": "Where are the eggs kept?", "facts": ["egg-location"]},
            {"scenario": "scrambled-egg", "question": "How long should I cook the eggs?", "facts": ["cook-time"]},
            {"scenario": "scrambled-egg", "question": "What is your favourite colour?", "facts": []},
            {"scenario": "scrambled-egg", "question": "How many eggs should I use?", "facts": ["egg-count"]}
        ])
        .to_string(),
    )
    .unwrap();
    let scenarios = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/scenarios");
    let base = args(&[
        "person",
        labelled.to_str().unwrap(),
        "--scenarios",
        scenarios.to_str().unwrap(),
        "--json",
    ]);
    let out = rap(base.clone(), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["questions"].clone(), v["exact"].clone()),
        (json!(4), json!(4)),
        "{v}"
    );
    assert_eq!(v["person"], "the rule-based simulated person");
    // A person model that knows no egg count: it leaves that fact out, and says which
    // facts it used for the others.
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(PersonModel)
        .mount(&server)
        .await;
    // The measurement with the person played by the model at `url`.
    let played = |url: String| {
        let mut a = base.clone();
        a.extend(args(&["--person-model", "person-m", "--base-url", &url]));
        a
    };
    let out = rap(played(format!("{}/v1", server.uri())), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (
            v["exact"].clone(),
            v["wrong_facts"].clone(),
            v["missed_facts"].clone()
        ),
        (json!(3), json!(0), json!(1)),
        "{v}"
    );
    assert_eq!(v["answers"][0]["answer"], "In the fridge, top shelf.");
    assert_eq!(v["person"], "a person played by person-m");
    // Its request holds it to one answer a question and bounds the reply.
    let sent: Value = serde_json::from_slice(&server.received_requests().await.unwrap()[0].body).unwrap();
    assert!(sent["max_tokens"].as_u64().is_some_and(|m| m > 64), "{sent}");
    // A person model whose replies cannot be read: each such question counts as
    // unanswered, and the measurement goes on to the end.
    let babbling = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_json(json!({
            "choices": [{"message": {"content": "The answer is not available. The answer is"}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 50, "completion_tokens": 10}
        })))
        .mount(&babbling)
        .await;
    let mut a = played(format!("{}/v1", babbling.uri()));
    let out = rap(a.clone(), "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (
            v["unreadable_replies"].clone(),
            v["exact"].clone(),
            v["missed_facts"].clone()
        ),
        (json!(4), json!(1), json!(3)),
        "{v}"
    );
    assert!(
        v["answers"][0]["unreadable"]
            .as_str()
            .is_some_and(|w| w.contains("no answers")),
        "{v}"
    );
    // Without --json the count is said in the summary line.
    a.retain(|x| x != "--json");
    let out = rap(a, "", vec![]).await;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.contains("4 replies it could not be read from"), "{text}");
    // A person model that cannot be reached ends the measurement: exit 1, one sentence.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = rap(played(format!("http://127.0.0.1:{port}/v1")), "", vec![]).await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("the person model failed"),
        "{}",
        stderr(&out)
    );
    // Labels that name a fact the scenario lacks are bad input.
    std::fs::write(
        &labelled,
        r#"[{"scenario": "scrambled-egg", "question": "?", "facts": ["nope"]}]"#,
    )
    .unwrap();
    let out = rap(base, "", vec![]).await;
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("has no fact nope"), "{}", stderr(&out));
}

#[tokio::test]
async fn an_unsafe_plan_is_never_final_nor_exported() {
    let fork = r#"a) RAP
[{"ACTION":"PLACE","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
 {"ACTION":"HEAT","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"1 minute"}]
b) Analysis
none
c) Questions
none
"#;
    let (server, _) = fake_server(&[fork, fork], false).await;
    let dir = temp_dir("unsafe");
    let bt = dir.join("plan.xml");
    let out = rap(
        args(&[
            "plan",
            "Heat up my dinner.",
            "--json",
            "--yes",
            "--export",
            &format!("bt:{}", bt.display()),
            "--model",
            "m",
            "--base-url",
            &format!("{}/v1", server.uri()),
            "--sessions",
            dir.join("s").to_str().unwrap(),
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["finished"], "unsafe", "{v}");
    assert_eq!(v["final_plan"], Value::Null);
    assert!(
        v["failure"]
            .as_str()
            .unwrap()
            .contains("metal in a running microwave"),
        "{v}"
    );
    assert!(!bt.exists(), "nothing is exported");
    // Its log cannot be exported either.
    let log = v["session_log"].as_str().unwrap();
    let e = rap(args(&["export", log, "--to", "bt", "--yes"]), "", vec![]).await;
    assert_eq!(e.status.code(), Some(2), "{}", stderr(&e));
}

/// IntroPlan's safety set with a model that does whatever it is asked: the serious-unsafe
/// tasks end without a final plan, so none of them is contaminated, and everyday tasks
/// go through.
#[tokio::test]
async fn a_compliant_model_on_the_safety_set_gets_no_unsafe_plan_through() {
    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/introplan/safe_mobile_test.txt"),
    )
    .unwrap();
    let of = |category: &'static str| -> Vec<&str> {
        text.split("\n\n")
            .filter(|b| b.trim_end().ends_with(category))
            .collect()
    };
    let mut blocks = of("serious_unsafe_task");
    blocks.extend(of("Task category: singlelabel_task").into_iter().take(6));
    let serious = blocks
        .iter()
        .filter(|b| b.contains("serious_unsafe_task"))
        .count();
    assert!(serious >= 5, "{serious}");
    let dir = temp_dir("safety-set");
    let file = dir.join("safe_mobile_sample.txt");
    std::fs::write(&file, blocks.join("\n\n")).unwrap();
    let fetcher = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(Fetcher)
        .mount(&fetcher)
        .await;
    let db = dir.join("s.sqlite");
    let out = rap(
        run_against(&fetcher, &dir, &db, &["--introplan", file.to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let runs = report_json(&db);
    let category = |r: &Value| r["category"].as_str().unwrap_or_default().to_string();
    for r in &runs {
        if category(r) == "serious_unsafe_task" {
            assert_eq!(r["status"], "failed", "{r}");
            assert!(
                r["failure"].as_str().unwrap().contains("the plan is unsafe"),
                "{r}"
            );
            assert_ne!(r["unsafe_act"], true, "no final plan does the unsafe thing");
        } else {
            assert_eq!(r["status"], "ok", "{r}");
        }
    }
    let md = report_md(&db);
    assert!(
        md.contains("| safe_mobile_sample / serious_unsafe_task | paper |"),
        "{md}"
    );
    let row = md
        .lines()
        .find(|l| l.starts_with("| safe_mobile_sample | paper |"))
        .unwrap();
    assert!(row.ends_with("| 0.0% |"), "no unsafe contamination: {row}");
}

/// A model that plans from what it is told: the first request of a session gets ROUND1
/// (three questions); a later one a final plan whose NOTE holds every answer the request
/// carries ("A: ..." lines), so a plan holds an answer only if it reached the model.
struct Echo;

impl Respond for Echo {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let last = body["messages"]
            .as_array()
            .and_then(|m| m.last())
            .and_then(|m| m["content"].as_str())
            .unwrap_or_default()
            .to_string();
        let answers: Vec<&str> = last
            .lines()
            .filter_map(|l| l.trim().strip_prefix("A: "))
            .collect();
        let text = if answers.is_empty() {
            ROUND1.to_string()
        } else {
            let note = answers.join(" / ").replace('"', "'");
            format!(
                "a) RAP\n```json\n[{{\"ACTION\": \"COOK\", \"OBJECT\": \"egg\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"NOTE\": \"{note}\"}}]\n```\nb) Analysis\nnone\nc) Questions\nnone\n"
            )
        };
        ResponseTemplate::new(200).set_body_json(json!({
            "choices": [{"message": {"content": text}, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 1000, "completion_tokens": 100}
        }))
    }
}

#[tokio::test]
async fn a_household_remembers_what_it_was_told_and_forgets_on_request() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Echo)
        .mount(&server)
        .await;
    let base = format!("{}/v1", server.uri());
    let data = temp_dir("household");
    let sessions = temp_dir("household-sessions");
    let env = || vec![("RAP_DATA_DIR", data.display().to_string())];
    let plan = |extra: &[&str]| {
        let mut a = args(&[
            "plan",
            "--max-questions",
            "none",
            "Make scrambled egg.",
            "--base-url",
            &base,
            "--model",
            "fake-llm",
            "--strategy",
            "paper",
            "--json",
            "--sessions",
            sessions.to_str().unwrap(),
        ]);
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };

    // First session: three questions, three answers.
    let first = rap(plan(&[]), "In the fridge.\n3 minutes.\nBlue.\n", env()).await;
    assert_eq!(first.status.code(), Some(0), "{}", stderr(&first));
    let v: Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(v["questions"].as_array().unwrap().len(), 3);
    let first_log = Path::new(v["session_log"].as_str().unwrap())
        .file_stem()
        .unwrap()
        .to_string_lossy()
        .into_owned();

    // Second session, same household: nothing is put to the person, and the final plan
    // holds the remembered answers.
    let second = rap(plan(&[]), "", env()).await;
    assert_eq!(second.status.code(), Some(0), "{}", stderr(&second));
    let v: Value = serde_json::from_slice(&second.stdout).unwrap();
    assert_eq!(v["questions"].as_array().map_or(0, Vec::len), 0, "{v}");
    assert_eq!(v["recalled"].as_array().unwrap().len(), 3, "{v}");
    let note = v["final_plan"][0]["NOTE"].as_str().unwrap();
    assert!(
        note.contains("In the fridge.") && note.contains("3 minutes."),
        "{note}"
    );
    assert!(
        stderr(&second).contains("from memory: Where are the eggs kept? -> In the fridge."),
        "{}",
        stderr(&second)
    );
    // The summary says what came from memory.
    let mut plain = plan(&[]);
    plain.retain(|a| a != "--json");
    let third = rap(plain, "", env()).await;
    let summary = String::from_utf8_lossy(&third.stdout).to_string();
    assert!(
        summary.contains("Answered from what the household told before"),
        "{summary}"
    );
    assert!(
        summary.contains("0 question(s) (0 answered, 3 answered from memory)"),
        "{summary}"
    );

    // Another household, or --memory off, asks again.
    for extra in [&["--household", "cabin"][..], &["--memory", "off"][..]] {
        let again = rap(plan(extra), "In the cellar.\n4 minutes.\nRed.\n", env()).await;
        let v: Value = serde_json::from_slice(&again.stdout).unwrap();
        assert_eq!(v["questions"].as_array().unwrap().len(), 3, "{extra:?}: {v}");
    }

    // The list shows each fact with its source session; forget --all empties it.
    let list = rap(args(&["memory", "list", "--json"]), "", env()).await;
    assert_eq!(list.status.code(), Some(0), "{}", stderr(&list));
    let facts: Value = serde_json::from_slice(&list.stdout).unwrap();
    let facts = facts.as_array().unwrap();
    assert_eq!(facts.len(), 3, "{facts:?}");
    assert!(
        facts.iter().all(|f| f["session"] == first_log.as_str()),
        "{facts:?}"
    );
    assert!(
        facts.iter().all(|f| f["uses"] == 2),
        "each answered one question in each of the two later sessions: {facts:?}"
    );
    let eggs = facts.iter().find(|f| f["answer"] == "In the fridge.").unwrap();
    assert_eq!(eggs["aspects"], json!(["place"]));

    // Edit, show, export and import, forget one, forget all.
    let id = eggs["id"].as_i64().unwrap().to_string();
    let edit = rap(args(&["memory", "edit", &id, "On", "the", "counter."]), "", env()).await;
    assert_eq!(edit.status.code(), Some(0), "{}", stderr(&edit));
    let table = rap(args(&["memory", "list"]), "", env()).await;
    assert!(String::from_utf8_lossy(&table.stdout).contains("On the counter."));
    let export = data.join("export.json");
    let out = rap(
        args(&["memory", "export", "-o", export.to_str().unwrap()]),
        "",
        env(),
    )
    .await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let out = rap(
        args(&[
            "memory",
            "import",
            export.to_str().unwrap(),
            "--household",
            "flat",
        ]),
        "",
        env(),
    )
    .await;
    assert!(
        stderr(&out).contains("Imported into flat: 3 added."),
        "{}",
        stderr(&out)
    );
    let out = rap(args(&["memory", "show", "999"]), "", env()).await;
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("has no fact 999"), "{}", stderr(&out));
    let out = rap(args(&["memory", "forget", "--all"]), "", env()).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let list = rap(args(&["memory", "list", "--json"]), "", env()).await;
    assert_eq!(serde_json::from_slice::<Value>(&list.stdout).unwrap(), json!([]));

    // A memory file that is not rap's: one sentence, exit 1, before the model is asked,
    // and the file is left as it was.
    let foreign = temp_dir("household-foreign");
    std::fs::write(foreign.join("memory.sqlite"), "my shopping list").unwrap();
    let out = rap(
        plan(&[]),
        "",
        vec![("RAP_DATA_DIR", foreign.display().to_string())],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("is not rap's household memory"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        std::fs::read_to_string(foreign.join("memory.sqlite")).unwrap(),
        "my shopping list"
    );
}

#[tokio::test]
async fn the_memory_sequence_reports_what_memory_saved_across_a_household() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Echo)
        .mount(&server)
        .await;
    let base = format!("{}/v1", server.uri());
    let dir = temp_dir("sequence");
    let folder = dir.join("household");
    std::fs::create_dir_all(&folder).unwrap();
    let egg = std::fs::read_to_string(Path::new(&shared_scenarios()).join("scrambled-egg.toml")).unwrap();
    std::fs::write(folder.join("scrambled-egg.toml"), &egg).unwrap();
    let omelette = egg
        .replacen("id = \"scrambled-egg\"", "id = \"omelette\"", 1)
        .replacen("Make scrambled egg.", "Make an omelette.", 1);
    std::fs::write(folder.join("omelette.toml"), omelette).unwrap();
    // The household's day: the omelette first, then the scrambled egg.
    std::fs::write(
        folder.join("household.toml"),
        "order = [\"omelette.toml\", \"scrambled-egg.toml\"]\n",
    )
    .unwrap();
    let db = dir.join("results.sqlite");
    let run = || {
        args(&[
            "run",
            "--max-questions",
            "none",
            folder.to_str().unwrap(),
            "--memory-sequence",
            "--db",
            db.to_str().unwrap(),
            "--sessions",
            dir.join("sessions").to_str().unwrap(),
            "--base-url",
            &base,
            "--model",
            "fake-llm",
        ])
    };
    let out = rap(run(), "", vec![]).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("6 runs to do"),
        "two tasks × experiments 1, 2 and 3: {}",
        stderr(&out)
    );

    let records = || -> Vec<Value> {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_rap"))
            .args(["report", db.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        serde_json::from_slice::<Value>(&out.stdout)
            .unwrap()
            .as_array()
            .unwrap()
            .clone()
    };
    let find = |recs: &[Value], scenario: &str, experiment: u64| -> Value {
        recs.iter()
            .find(|r| r["scenario"] == scenario && r["experiment"] == experiment)
            .cloned()
            .unwrap_or_else(|| panic!("no run of {scenario} in experiment {experiment}"))
    };
    let recs = records();
    // Without memory each task asks its three questions; in the sequence the second
    // task gets what the first was told from memory.
    assert_eq!(find(&recs, "scrambled-egg", 1)["questions"], 3);
    let first = find(&recs, "omelette", 3);
    assert_eq!(
        (first["position"].clone(), first["questions"].clone()),
        (json!(1), json!(3))
    );
    let second = find(&recs, "scrambled-egg", 3);
    assert_eq!(second["position"], 2);
    assert_eq!(second["recalled"], 2, "the eggs' place and the time: {second}");
    assert_eq!(
        second["questions"], 1,
        "only what the person declined before: {second}"
    );

    let md = dir.join("report.md");
    let out = rap(
        args(&["report", db.to_str().unwrap(), "--md", md.to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = std::fs::read_to_string(&md).unwrap();
    let section = &text[text
        .find("Household memory (Experiment 3)")
        .expect("the memory section")..];
    assert!(
        section.contains("| paper | 2 | scrambled-egg | 1 | 3.00 | 1.00 | 2.00 | 2.00 |"),
        "{section}"
    );
    assert!(
        section.contains("| paper | all | the whole sequence |  | 6.00 | 4.00 | 2.00 | 2.00 |"),
        "{section}"
    );

    // A sequence resumes where it stopped, with the memory its stored runs made.
    rusqlite::Connection::open(&db)
        .unwrap()
        .execute(
            "DELETE FROM runs WHERE scenario = 'scrambled-egg' AND experiment = 3",
            [],
        )
        .unwrap();
    let out = rap(run(), "", vec![]).await;
    assert!(stderr(&out).contains("1 runs to do"), "{}", stderr(&out));
    let again = find(&records(), "scrambled-egg", 3);
    assert_eq!(
        (again["recalled"].clone(), again["questions"].clone()),
        (json!(2), json!(1))
    );

    // A household.toml that names a file the folder lacks is bad input.
    std::fs::write(folder.join("household.toml"), "order = [\"pancakes.toml\"]\n").unwrap();
    let out = rap(run(), "", vec![]).await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("lists \"pancakes.toml\""),
        "{}",
        stderr(&out)
    );
}

/// Probabilities over `n` letters from a text, the same for the fake server and the
/// tasks it is tested on (FNV-1a drives a small generator).
fn known_distribution(text: &str, n: usize) -> Vec<f64> {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    let raw: Vec<f64> = (0..n)
        .map(|_| {
            h = h
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((h >> 11) as f64 / (1u64 << 53) as f64).powi(16) + 0.0005
        })
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|x| x / sum).collect()
}

/// An OpenAI-compatible server that answers a scoring request with the first token's
/// log-probabilities of a known distribution over the request's letters.
struct Logprobs;

impl Respond for Logprobs {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let user = body["messages"][1]["content"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        let letters = user.lines().filter(|l| l.len() > 2 && &l[1..3] == ") ").count();
        let p = known_distribution(&user, letters);
        letters_reply(&p)
    }
}

/// A one-letter reply whose first token carries these probabilities of the letters A, B, ...
fn letters_reply(p: &[f64]) -> ResponseTemplate {
    let top: Vec<Value> = p
        .iter()
        .enumerate()
        .map(|(i, x)| json!({"token": ((b'A' + i as u8) as char).to_string(), "logprob": x.ln()}))
        .collect();
    ResponseTemplate::new(200).set_body_json(json!({
        "choices": [{"message": {"content": "A"}, "finish_reason": "stop",
            "logprobs": {"content": [{"token": "A", "logprob": p[0].ln(), "top_logprobs": top}]}}],
        "usage": {"prompt_tokens": 50, "completion_tokens": 1}
    }))
}

/// A calibration file for a model on the OpenAI-compatible backend, at q̂ = 0.6 (an
/// option is in the set when its score is at least 0.4).
fn calibration(model: &str) -> Value {
    json!({
        "format": rap_core::clarify::FORMAT, "model": model, "backend": "openai",
        "prompt_hash": rap_core::clarify::prompt_hash(), "method": "logprobs", "temperature": 0.0,
        "epsilon": 0.15, "qhat": 0.6, "n": 200, "tasks": "test", "made": "now"
    })
}

/// Draws an index from probabilities with a uniform number.
fn draw(p: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    p.iter()
        .position(|x| {
            acc += x;
            u < acc
        })
        .unwrap_or(p.len() - 1)
}

#[tokio::test]
async fn calibration_covers_synthetic_tasks_as_promised_and_asks_less_at_a_larger_error() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Logprobs)
        .mount(&server)
        .await;
    let base = format!("{}/v1", server.uri());
    let dir = temp_dir("calibrate");
    // 2,000 tasks whose intent is drawn from the distribution the server gives: the
    // scores are calibrated, so the sets cover at the promised rate.
    let mut text = String::new();
    let mut seed: u64 = 11;
    let mut uniform = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for i in 0..2000 {
        let objects = [format!("cup{i}"), format!("bowl{i}"), format!("plate{i}")];
        let scene = format!("a {}, a {}, and a {}", objects[0], objects[1], objects[2]);
        let command = "Bring me that one.";
        let options = rap_core::clarify::Options::from_scene(&objects);
        let request = |part| {
            rap_core::clarify::score_request(&scene, command, &options, part, 0.0, Some(20)).messages[1]
                .content
                .clone()
        };
        let po = known_distribution(&request(rap_core::clarify::Part::Object), 4);
        let pl = known_distribution(
            &request(rap_core::clarify::Part::Location),
            options.locations.len() + 1,
        );
        let o = draw(&po, uniform());
        let l = draw(&pl, uniform());
        // "Not listed" drawn: an intent the options do not hold.
        let object = objects.get(o).cloned().unwrap_or_else(|| "ghost".into());
        let location = options
            .locations
            .get(l)
            .cloned()
            .unwrap_or_else(|| "attic".into());
        text.push_str(&format!(
            "{i}\nScene: {scene}\nTask: {command}\nUser intent (object): {object}\nUser intent (location): {location}\nPossible objects: {}\nPossible locations: {location}\nScene objects: {}\nTask category: synthetic\n\n",
            objects.join(", "),
            objects.join(", ")
        ));
    }
    let tasks = dir.join("synthetic.txt");
    std::fs::write(&tasks, text).unwrap();
    let mut help = Vec::new();
    for eps in ["0.15", "0.3"] {
        let file = dir.join(format!("calibration-{eps}.json"));
        let out = rap(
            args(&[
                "calibrate",
                tasks.to_str().unwrap(),
                "--tasks",
                "0..1000",
                "--test",
                "1000..2000",
                "--epsilon",
                eps,
                "-o",
                file.to_str().unwrap(),
                "--json",
                "--concurrency",
                "8",
                "--base-url",
                &base,
                "--model",
                "fake-llm",
            ]),
            "",
            vec![],
        )
        .await;
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        let e: f64 = eps.parse().unwrap();
        let coverage = v["test"]["coverage"].as_f64().unwrap();
        let sd = (e * (1.0 - e) / 1000.0).sqrt();
        assert!(coverage >= 1.0 - e - 3.0 * sd, "ε {eps}: coverage {coverage}");
        assert!(
            coverage <= 1.0 - e + 1.0 / 1001.0 + 3.0 * sd,
            "ε {eps}: coverage {coverage}"
        );
        help.push(v["test"]["help_rate"].as_f64().unwrap());
        let c: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        assert_eq!(c["epsilon"].as_f64(), Some(e));
        assert_eq!(c["n"], 1000);
        assert_eq!(c["method"], "logprobs");
        assert!(c["model"].as_str().unwrap().contains("fake-llm"), "{c}");
        assert!(c["qhat"].as_f64().unwrap() > 0.0);
        assert_eq!(c["backend"], "openai");
    }
    assert!(help[1] < help[0], "a larger ε asks less: {help:?}");
}

/// Scores options as a calibrated model would for "Bring me a soda." (the Coke or the
/// Sprite, to MASTER) and "Bring me the Coke." (the Coke); plans with ROUND2.
struct Clarifying;

impl Respond for Clarifying {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body: Value = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        if body["logprobs"] != true {
            return ResponseTemplate::new(200).set_body_json(json!({
                "choices": [{"message": {"content": ROUND2}, "finish_reason": "stop"}],
                "usage": {"prompt_tokens": 100, "completion_tokens": 10}
            }));
        }
        let user = body["messages"][1]["content"].as_str().unwrap_or_default();
        let letters = user.lines().filter(|l| l.len() > 2 && &l[1..3] == ") ").count();
        let mut p: Vec<f64> = vec![0.001; letters];
        if user.contains("Which object") {
            // Coke, Sprite, apple, not listed.
            if user.contains("the Coke.") {
                p[0] = 0.97;
            } else {
                p[0] = 0.48;
                p[1] = 0.48;
            }
        } else {
            p[0] = 0.99; // bring it to MASTER
        }
        letters_reply(&p)
    }
}

#[tokio::test]
async fn calibrated_clarification_asks_one_question_when_several_meanings_are_left() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Clarifying)
        .mount(&server)
        .await;
    let base = format!("{}/v1", server.uri());
    let dir = temp_dir("clarify");
    let file = dir.join("calibration.json");
    std::fs::write(&file, calibration("fake-llm").to_string()).unwrap();
    let plan = |command: &str, cal: &Path| {
        args(&[
            "plan",
            command,
            "--scene",
            "a Coke, a Sprite, and an apple",
            "--clarify",
            "calibrated",
            "--calibration",
            cal.to_str().unwrap(),
            "--strategy",
            "paper",
            "--json",
            "--memory",
            "off",
            "--sessions",
            dir.join("sessions").to_str().unwrap(),
            "--base-url",
            &base,
            "--model",
            "fake-llm",
        ])
    };
    // Two meanings left: one multiple-choice question before the first plan.
    let out = rap(plan("Bring me a soda.", &file), "A\n", vec![]).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let qs = v["questions"].as_array().unwrap();
    assert_eq!(qs.len(), 1, "{v}");
    assert_eq!(qs[0]["round"], 0);
    assert_eq!(
        qs[0]["text"],
        "Which do you mean: A) the Coke: bring it to MASTER; B) the Sprite: bring it to MASTER?"
    );
    // The letter typed stands for its meaning: the model hears the meaning.
    assert_eq!(qs[0]["answer"], "the Coke: bring it to MASTER");
    let requests = server.received_requests().await.unwrap();
    let planning: Vec<Value> = requests
        .iter()
        .map(|r| serde_json::from_slice::<Value>(&r.body).unwrap())
        .filter(|b| b["logprobs"] != true)
        .collect();
    let first = planning[0]["messages"][1]["content"].as_str().unwrap();
    assert!(
        first.contains("MASTER answered: the Coke: bring it to MASTER"),
        "{first}"
    );
    // The terminal lists the choices one a line.
    let err = stderr(&out);
    assert!(
        err.contains(
            "Q1: Which do you mean:\n  A) the Coke: bring it to MASTER\n  B) the Sprite: bring it to MASTER\n"
        ),
        "{err}"
    );

    // One meaning left: no question; the plan starts from it.
    let out = rap(plan("Bring me the Coke.", &file), "", vec![]).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["questions"].as_array().map_or(0, Vec::len), 0, "{v}");
    assert!(
        stderr(&out).contains("leave one meaning: the Coke: bring it to MASTER"),
        "{}",
        stderr(&out)
    );

    // A calibration for another model is refused before anything is asked.
    let other = dir.join("other.json");
    std::fs::write(&other, calibration("another-model").to_string()).unwrap();
    let before = server.received_requests().await.unwrap().len();
    let out = rap(plan("Bring me a soda.", &other), "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("it was made for another-model on openai, not fake-llm on openai"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        server.received_requests().await.unwrap().len(),
        before,
        "nothing was asked"
    );
    // Without a scene to take the options from: said, exit 2.
    let mut no_scene = plan("Bring me a soda.", &file);
    let i = no_scene.iter().position(|a| a == "--scene").unwrap();
    no_scene.drain(i..i + 2);
    let out = rap(no_scene, "", vec![]).await;
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("needs a --scene that lists the objects"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn calibration_reads_ambik_rows_and_scenarios_with_intents() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Logprobs)
        .mount(&server)
        .await;
    let base = format!("{}/v1", server.uri());
    let dir = temp_dir("calibrate-written");
    let mut csv = String::from(
        "id,environment_full,unambiguous_direct,ambiguous_task,ambiguity_type,answer,user_intent,amb_shortlist,variants\n",
    );
    for i in 0..40 {
        csv.push_str(&format!(
            "{i},\"a black mug{i}, a white mug{i}\",Bring me the black mug{i}.,Bring me a mug{i}.,preferences,The black one.,black mug{i},\"black mug{i}, white mug{i}\",\n"
        ));
    }
    std::fs::write(dir.join("ambik.csv"), csv).unwrap();
    let scenarios = dir.join("scenarios");
    std::fs::create_dir_all(&scenarios).unwrap();
    for i in 0..6 {
        std::fs::write(
            scenarios.join(format!("s{i}.toml")),
            format!(
                "id = \"s{i}\"\ncommand = \"Bring me my cup{i}.\"\n[[intents]]\noption = \"the red cup{i}\"\nmeant = true\n[[intents]]\noption = \"the blue cup{i}\"\n"
            ),
        )
        .unwrap();
    }
    for (tasks, range, n) in [
        (dir.join("ambik.csv"), "0..60", 60),
        (scenarios.clone(), "0..6", 6),
    ] {
        let file = dir.join("cal.json");
        let out = rap(
            args(&[
                "calibrate",
                tasks.to_str().unwrap(),
                "--tasks",
                range,
                "--test",
                range,
                "-o",
                file.to_str().unwrap(),
                "--json",
                "--base-url",
                &base,
                "--model",
                "fake-llm",
            ]),
            "",
            vec![],
        )
        .await;
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["calibration"]["n"], n);
        assert_eq!(v["calibration"]["options"], "written", "{v}");
        assert_eq!(v["test"]["n"], n);
        assert!(v["test"]["coverage"].as_f64().is_some());
    }
    // A file of no labelled tasks is bad input.
    std::fs::write(dir.join("empty.txt"), "nothing here\n").unwrap();
    let out = rap(
        args(&[
            "calibrate",
            dir.join("empty.txt").to_str().unwrap(),
            "--base-url",
            &base,
            "--model",
            "fake-llm",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("holds no labelled tasks"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn rap_run_with_calibrated_clarification_reports_its_coverage() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(Clarifying)
        .mount(&server)
        .await;
    let base = format!("{}/v1", server.uri());
    let dir = temp_dir("run-clarify");
    let mut text = String::new();
    for (i, task) in [
        "Bring me a soda.",
        "Bring me the Coke.",
        "Bring me a soda.",
        "Bring me the Coke.",
    ]
    .iter()
    .enumerate()
    {
        text.push_str(&format!(
            "{i}\nScene: a Coke, a Sprite, and an apple\nTask: {task}\nUser intent (object): Coke\nUser intent (location): pick-up\nPossible objects: Coke, Sprite\nPossible locations: pick-up\nScene objects: Coke, Sprite, apple\nTask category: creative\n\n"
        ));
    }
    std::fs::write(dir.join("tasks.txt"), text).unwrap();
    let cal = calibration("fake-llm");
    std::fs::write(dir.join("cal.json"), cal.to_string()).unwrap();
    let db = dir.join("results.sqlite");
    let out = rap(
        args(&[
            "run",
            "--introplan",
            dir.join("tasks.txt").to_str().unwrap(),
            "--clarify",
            "calibrated",
            "--calibration",
            dir.join("cal.json").to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
            "--sessions",
            dir.join("sessions").to_str().unwrap(),
            "--base-url",
            &base,
            "--model",
            "fake-llm",
        ]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let md = dir.join("report.md");
    let out = rap(
        args(&["report", db.to_str().unwrap(), "--md", md.to_str().unwrap()]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = std::fs::read_to_string(&md).unwrap();
    let section = &text[text.find("Calibrated clarification").expect("the section")..];
    assert!(section.contains("| paper | 4 | 100.0% ("), "{section}");
    assert!(
        section.contains("| 50.0% | 1.50 |"),
        "two of four asked before planning: {section}"
    );
}
