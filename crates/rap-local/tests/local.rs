//! The embedded backend on the real default model (SmolLM2-135M, fetched by
//! `scripts/setup.sh`): a constrained reply always parses. Without the file these tests
//! fail with a message that says how to get it.

use rap_core::reply::{ReplyBounds, reply_schema};
use rap_core::{ChatMessage, ChatRequest, Model, ReplyFormat, Role, Session, SessionConfig, parse_reply};
use rap_local::{LocalBackend, LocalConfig, check_gguf, default_model_path};

fn model() -> LocalBackend {
    let path = default_model_path();
    if let Err(e) = check_gguf(&path) {
        panic!("the embedded-model tests need the default model: {}", e.message);
    }
    let mut cfg = LocalConfig::new(path);
    cfg.bounds = ReplyBounds {
        max_steps: 6,
        max_questions: 3,
        max_len: 60,
    };
    LocalBackend::load(cfg).expect("the default model loads")
}

#[tokio::test]
async fn a_constrained_reply_always_parses() {
    let m = model();
    // The paper strategy asks for free text; the embedded model still answers in the
    // reply shape, which the parser reads.
    let (session, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    let rap_core::Action::CallModel(mut req) = session.next_action() else {
        panic!()
    };
    req.max_tokens = None;
    let reply = m.chat(&req).await.expect("a reply");
    assert!(
        reply.usage.prompt_tokens > 1000,
        "the paper prompt is long: {:?}",
        reply.usage
    );
    assert!(reply.usage.completion_tokens > 0 && !reply.usage_estimated);
    let parsed = parse_reply(&reply.text);
    let plan = parsed
        .plan
        .unwrap_or_else(|| panic!("no plan in {:?}: {:?}", reply.text, parsed.diagnostics));
    assert!(!plan.steps.is_empty() && plan.steps.len() <= 6, "{}", reply.text);
    assert!(
        serde_json::from_str::<serde_json::Value>(&reply.text).is_ok(),
        "the reply is exact JSON ({:?}): {}",
        reply.finish_reason,
        reply.text
    );

    // An explicit schema is honoured too, and the same request gives the same reply at
    // temperature 0.
    let req = ChatRequest {
        messages: vec![
            ChatMessage::new(Role::System, "You plan robot actions as JSON."),
            ChatMessage::new(Role::User, "Command: Bring me a cup."),
        ],
        temperature: 0.0,
        max_tokens: Some(300),
        format: ReplyFormat::JsonSchema {
            name: "r".into(),
            schema: reply_schema(ReplyBounds {
                max_steps: 3,
                max_questions: 2,
                max_len: 40,
            }),
        },
    };
    let a = m.chat(&req).await.unwrap();
    let b = m.chat(&req).await.unwrap();
    assert_eq!(a.text, b.text, "greedy decoding is deterministic");
    let p = parse_reply(&a.text);
    assert!(p.plan.is_some_and(|p| p.steps.len() <= 3), "{}", a.text);
}

#[test]
fn bad_files_get_one_clear_sentence() {
    let dir = std::env::temp_dir().join(format!("rap-local-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("SmolLM2-135M-Instruct.Q4_1.gguf");
    let e = check_gguf(&missing).unwrap_err();
    assert!(
        e.message.contains("does not exist: run `bash scripts/setup.sh`"),
        "{}",
        e.message
    );
    let junk = dir.join("junk.gguf");
    std::fs::write(&junk, b"GGUF but then nothing useful").unwrap();
    let e = LocalBackend::load(LocalConfig::new(&junk)).unwrap_err();
    assert!(
        e.message.contains("could not be loaded") && e.message.contains("damaged"),
        "{}",
        e.message
    );
    let text = dir.join("notes.gguf");
    std::fs::write(&text, b"hello").unwrap();
    let e = check_gguf(&text).unwrap_err();
    assert!(
        e.message.contains("is not a GGUF file") && e.message.contains("--gguf"),
        "{}",
        e.message
    );
}

#[test]
fn the_setup_script_checks_the_same_hash() {
    let script =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/setup.sh")).unwrap();
    assert!(
        script.contains(rap_local::DEFAULT_MODEL_SHA256),
        "scripts/setup.sh and DEFAULT_MODEL_SHA256 disagree"
    );
    assert!(script.contains(rap_local::DEFAULT_MODEL_FILE));
}
