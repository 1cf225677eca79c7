//! Fake model servers on 127.0.0.1 (wiremock): an OpenAI-compatible one that replies from
//! a script, whole or streamed, and the wire bodies of both formats for tests that build
//! their own.

use serde_json::{Value, json};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use wiremock::matchers::{method, path};
use wiremock::{Mock, MockServer, Request, Respond, ResponseTemplate};

/// A whole chat-completions reply with this text and usage.
pub fn openai_json(text: &str, prompt_tokens: u64, completion_tokens: u64) -> Value {
    json!({
        "choices": [{"message": {"content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens}
    })
}

/// A streamed chat-completions reply: one SSE chunk a line of the text, then the finish
/// with its usage and `[DONE]`.
pub fn openai_sse(text: &str, prompt_tokens: u64, completion_tokens: u64) -> String {
    let mut body = String::new();
    for piece in text.split_inclusive('\n') {
        body.push_str(&format!(
            "data: {}\n\n",
            json!({"choices": [{"delta": {"content": piece}}]})
        ));
    }
    body.push_str(&format!(
        "data: {}\n\ndata: [DONE]\n\n",
        json!({"choices": [{"delta": {}, "finish_reason": "stop"}], "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens}})
    ));
    body
}

/// A streamed Anthropic Messages reply: `message_start` with the input tokens, one text
/// delta a piece, `message_delta` with the stop reason and output tokens, `message_stop`.
pub fn anthropic_sse(pieces: &[&str], input_tokens: u64, output_tokens: u64) -> String {
    let mut body = String::new();
    let mut ev = |name: &str, data: Value| body.push_str(&format!("event: {name}\ndata: {data}\n\n"));
    ev(
        "message_start",
        json!({"type": "message_start", "message": {"id": "m", "usage": {"input_tokens": input_tokens, "output_tokens": 1}}}),
    );
    for p in pieces {
        ev(
            "content_block_delta",
            json!({"type": "content_block_delta", "index": 0, "delta": {"type": "text_delta", "text": p}}),
        );
    }
    ev(
        "message_delta",
        json!({"type": "message_delta", "delta": {"stop_reason": "end_turn"}, "usage": {"output_tokens": output_tokens}}),
    );
    ev("message_stop", json!({"type": "message_stop"}));
    body
}

/// Replies with the scripted texts in turn (streamed as SSE or whole, 1,000 prompt and
/// 100 completion tokens each; a 500 once they are used up) and keeps the request bodies.
struct Script {
    replies: Vec<String>,
    n: AtomicUsize,
    stream: bool,
    bodies: Arc<Mutex<Vec<Value>>>,
}

impl Respond for Script {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        self.bodies
            .lock()
            .expect("not poisoned")
            .push(serde_json::from_slice(&req.body).unwrap_or(Value::Null));
        let i = self.n.fetch_add(1, Ordering::SeqCst);
        let Some(text) = self.replies.get(i) else {
            return ResponseTemplate::new(500).set_body_string("script ended");
        };
        if self.stream {
            ResponseTemplate::new(200)
                .insert_header("content-type", "text/event-stream")
                .set_body_raw(openai_sse(text, 1000, 100), "text/event-stream")
        } else {
            ResponseTemplate::new(200).set_body_json(openai_json(text, 1000, 100))
        }
    }
}

/// Replies with what a function of the request body says (a model whose reply depends
/// on what it is asked: the task in the prompt, the feedback in the last message).
struct ByRequest<F> {
    reply: F,
    bodies: Arc<Mutex<Vec<Value>>>,
}

impl<F: Fn(&Value) -> String + Send + Sync + 'static> Respond for ByRequest<F> {
    fn respond(&self, req: &Request) -> ResponseTemplate {
        let body = serde_json::from_slice(&req.body).unwrap_or(Value::Null);
        let text = (self.reply)(&body);
        self.bodies.lock().expect("not poisoned").push(body);
        ResponseTemplate::new(200).set_body_json(openai_json(&text, 1000, 100))
    }
}

/// An OpenAI-compatible server on 127.0.0.1 that replies from a script
/// (`POST /v1/chat/completions`) and lists one model, `fake-llm` (`GET /v1/models`).
pub struct FakeOpenAi {
    /// The server; `uri()` is its address.
    pub server: MockServer,
    /// Every chat request's body, in order.
    pub bodies: Arc<Mutex<Vec<Value>>>,
}

impl FakeOpenAi {
    /// Starts one with these replies, streamed or whole.
    pub async fn start(replies: &[&str], stream: bool) -> FakeOpenAi {
        let server = MockServer::start().await;
        let bodies = Arc::new(Mutex::new(Vec::new()));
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
        FakeOpenAi { server, bodies }
    }

    /// Starts one whose every reply is `reply(request body)`, whole.
    pub async fn responding(reply: impl Fn(&Value) -> String + Send + Sync + 'static) -> FakeOpenAi {
        let server = MockServer::start().await;
        let bodies = Arc::new(Mutex::new(Vec::new()));
        Mock::given(method("POST"))
            .and(path("/v1/chat/completions"))
            .respond_with(ByRequest {
                reply,
                bodies: bodies.clone(),
            })
            .mount(&server)
            .await;
        FakeOpenAi { server, bodies }
    }

    /// Its base URL as `--base-url` takes it (`http://127.0.0.1:PORT/v1`).
    pub fn base_url(&self) -> String {
        format!("{}/v1", self.server.uri())
    }
}
