//! Anthropic's Messages API: the wire format as pure functions, and the backend.

use crate::http::{self, Failure, RetryPolicy, Secret, Target, with_retries};
use crate::wire::{error_message, truncate};
use rap_core::{BoxFuture, ChatRequest, ChatResponse, Model, ModelError, ReplyFormat, Role, TextSink, Usage};
use serde::Deserialize;
use serde_json::{Value, json};
use std::time::Duration;

/// The API version header value this adapter speaks.
pub const ANTHROPIC_VERSION: &str = "2023-06-01";

/// The Messages API requires `max_tokens`; this is used when the request sets none.
pub const DEFAULT_MAX_TOKENS: u32 = 4096;

/// The JSON body of a `/v1/messages` request. System messages go to the top-level
/// `system` field; consecutive messages of one role are merged, as the API wants turns to
/// alternate.
pub fn request_body(req: &ChatRequest, model: &str, stream: bool) -> Value {
    let system: Vec<&str> = req
        .messages
        .iter()
        .filter(|m| m.role == Role::System)
        .map(|m| m.content.as_str())
        .collect();
    let mut turns: Vec<(Role, String)> = Vec::new();
    for m in req.messages.iter().filter(|m| m.role != Role::System) {
        match turns.last_mut() {
            Some((role, text)) if *role == m.role => {
                text.push_str("\n\n");
                text.push_str(&m.content);
            }
            _ => turns.push((m.role, m.content.clone())),
        }
    }
    let messages: Vec<Value> = turns
        .into_iter()
        .map(|(role, content)| {
            json!({"role": if role == Role::Assistant { "assistant" } else { "user" }, "content": content})
        })
        .collect();
    let mut body = json!({
        "model": model,
        "max_tokens": req.max_tokens.unwrap_or(DEFAULT_MAX_TOKENS),
        "temperature": req.temperature,
        "messages": messages,
        "stream": stream,
    });
    if !system.is_empty() {
        body["system"] = json!(system.join("\n\n"));
    }
    if let ReplyFormat::JsonSchema { schema, .. } = &req.format {
        body["output_config"] = json!({"format": {"type": "json_schema", "schema": strict_schema(schema)}});
    }
    body
}

/// The schema as Anthropic's structured outputs accept it: without length and count
/// bounds (the service rejects them), every object closed.
pub fn strict_schema(schema: &Value) -> Value {
    match schema {
        Value::Object(map) => {
            let mut out = serde_json::Map::new();
            for (k, v) in map {
                if matches!(
                    k.as_str(),
                    "maxLength" | "minLength" | "maxItems" | "minItems" | "minimum" | "maximum"
                ) {
                    continue;
                }
                out.insert(k.clone(), strict_schema(v));
            }
            if out.get("type") == Some(&json!("object")) {
                out.insert("additionalProperties".into(), json!(false));
            }
            Value::Object(out)
        }
        Value::Array(items) => Value::Array(items.iter().map(strict_schema).collect()),
        other => other.clone(),
    }
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireUsage {
    input_tokens: Option<u64>,
    output_tokens: Option<u64>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireBlock {
    #[serde(rename = "type")]
    kind: String,
    text: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireMessage {
    content: Vec<WireBlock>,
    usage: Option<WireUsage>,
    stop_reason: Option<String>,
    error: Option<Value>,
}

/// Reads a whole (non-streamed) Messages API reply.
pub fn parse_message(body: &str) -> Result<ChatResponse, String> {
    let msg: WireMessage = serde_json::from_str(body).map_err(|_| truncate(body, 80))?;
    if let Some(err) = msg.error {
        return Err(error_message(&json!({"error": err}).to_string()));
    }
    if msg.content.is_empty() && msg.usage.is_none() {
        return Err(truncate(body, 80));
    }
    let text: String = msg
        .content
        .iter()
        .filter(|b| b.kind == "text")
        .filter_map(|b| b.text.as_deref())
        .collect();
    let usage = msg.usage.unwrap_or_default();
    Ok(ChatResponse {
        text,
        usage: Usage {
            prompt_tokens: usage.input_tokens.unwrap_or(0),
            completion_tokens: usage.output_tokens.unwrap_or(0),
        },
        usage_estimated: usage.input_tokens.is_none(),
        finish_reason: msg.stop_reason,
        top_logprobs: Vec::new(),
    })
}

/// Collects a streamed Messages API reply: text from `content_block_delta`, input tokens
/// from `message_start`, output tokens and stop reason from `message_delta`.
#[derive(Default)]
pub struct EventCollector {
    text: String,
    input_tokens: Option<u64>,
    output_tokens: Option<u64>,
    stop_reason: Option<String>,
    stopped: bool,
    error: Option<String>,
    error_transient: bool,
    events: usize,
}

impl EventCollector {
    /// A collector with nothing received yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds raw bytes already received (a whole body, or chunks in a test), framed as
    /// the live stream is.
    pub fn push(&mut self, bytes: &[u8]) {
        match crate::wire::sse_data_of(&[bytes]) {
            Ok(events) => events.iter().for_each(|d| self.event(d)),
            Err(m) => {
                self.error.get_or_insert(m);
            }
        }
    }

    /// Feeds one event's data. The `event:` line repeats the data's `type`, so the data
    /// alone is enough.
    pub fn event(&mut self, data: &str) {
        if data.trim().is_empty() {
            return;
        }
        let Ok(v) = serde_json::from_str::<Value>(data.trim()) else {
            self.error
                .get_or_insert_with(|| format!("a stream event is not JSON: {}", truncate(data, 80)));
            return;
        };
        self.events += 1;
        match v.get("type").and_then(Value::as_str).unwrap_or_default() {
            "message_start" => {
                let usage = &v["message"]["usage"];
                self.input_tokens = usage["input_tokens"].as_u64().or(self.input_tokens);
                self.output_tokens = usage["output_tokens"].as_u64().or(self.output_tokens);
            }
            "content_block_delta" => {
                if let Some(t) = v["delta"]["text"].as_str() {
                    self.text.push_str(t);
                }
            }
            "message_delta" => {
                if let Some(r) = v["delta"]["stop_reason"].as_str() {
                    self.stop_reason = Some(r.to_string());
                }
                self.output_tokens = v["usage"]["output_tokens"].as_u64().or(self.output_tokens);
                if let Some(i) = v["usage"]["input_tokens"].as_u64() {
                    self.input_tokens = Some(i);
                }
            }
            "message_stop" => self.stopped = true,
            "error" => {
                self.error_transient = crate::wire::error_is_transient(&v);
                self.error = Some(error_message(&v.to_string()));
            }
            _ => {} // ping, content_block_start/stop
        }
    }

    /// Whether the stream reached `message_stop`.
    pub fn complete(&self) -> bool {
        self.stopped
    }

    /// Whether the stream carried an error a retry may cure (`overloaded_error`,
    /// `api_error`, `rate_limit_error`).
    pub fn error_is_transient(&self) -> bool {
        self.error.is_some() && self.error_transient
    }

    /// The reply once the stream has ended; an error event or no events is an error.
    pub fn finish(self) -> Result<ChatResponse, String> {
        if let Some(e) = self.error {
            return Err(e);
        }
        if self.events == 0 {
            return Err("the stream held no events".into());
        }
        Ok(ChatResponse {
            text: self.text,
            usage: Usage {
                prompt_tokens: self.input_tokens.unwrap_or(0),
                completion_tokens: self.output_tokens.unwrap_or(0),
            },
            usage_estimated: self.input_tokens.is_none(),
            finish_reason: self.stop_reason,
            top_logprobs: Vec::new(),
        })
    }
}

/// Settings for Anthropic's API (or a server that speaks it).
#[derive(Debug, Clone)]
pub struct AnthropicConfig {
    /// The API root, `https://api.anthropic.com` by default.
    pub base_url: String,
    /// The model name.
    pub model: String,
    /// The key (`x-api-key`).
    pub api_key: Option<Secret>,
    /// The environment variable the key came from, for error messages.
    pub api_key_env: String,
    /// Whether to stream.
    pub stream: bool,
    /// Longest wait for a connection or the next bytes.
    pub timeout: Duration,
    /// When to try again.
    pub retry: RetryPolicy,
}

impl AnthropicConfig {
    /// Defaults: Anthropic's URL, streaming, 120 s, 3 retries, key from `ANTHROPIC_API_KEY`.
    pub fn new(model: impl Into<String>) -> Self {
        AnthropicConfig {
            base_url: "https://api.anthropic.com".into(),
            model: model.into(),
            api_key: None,
            api_key_env: "ANTHROPIC_API_KEY".into(),
            stream: true,
            timeout: Duration::from_secs(120),
            retry: RetryPolicy::default(),
        }
    }
}

/// A model behind Anthropic's Messages API.
#[derive(Debug, Clone)]
pub struct AnthropicBackend {
    cfg: AnthropicConfig,
    client: reqwest::Client,
    target: Target,
}

impl AnthropicBackend {
    /// A backend for these settings.
    pub fn new(cfg: AnthropicConfig) -> Result<Self, ModelError> {
        let client = http::client(cfg.timeout)?;
        let target = Target {
            what: "Anthropic API",
            base_url: cfg.base_url.trim_end_matches('/').to_string(),
            model: cfg.model.clone(),
            key_env: cfg.api_key_env.clone(),
            key: cfg.api_key.clone(),
        };
        Ok(AnthropicBackend { cfg, client, target })
    }

    fn url(&self) -> String {
        // Accept a base with or without the `/v1` part.
        let base = &self.target.base_url;
        let at = base.split('?').next().unwrap_or(base).trim_end_matches('/');
        if at.ends_with("/v1") {
            crate::http::endpoint(base, "messages")
        } else {
            crate::http::endpoint(base, "v1/messages")
        }
    }

    async fn once(&self, body: &Value, on_text: TextSink<'_>) -> Result<ChatResponse, Failure> {
        let mut request = self
            .client
            .post(self.url())
            .header("anthropic-version", ANTHROPIC_VERSION)
            .header(reqwest::header::CONTENT_TYPE, "application/json")
            .body(body.to_string());
        if let Some(k) = &self.cfg.api_key {
            request = request.header("x-api-key", k.expose());
        }
        let mut events = EventCollector::new();
        let mut on_event = |d: &str| {
            let before = events.text.len();
            events.event(d);
            if let Some(piece) = events.text.get(before..).filter(|p| !p.is_empty()) {
                on_text(piece);
            }
        };
        let body = http::send(request, &self.target, self.cfg.timeout, &mut on_event).await?;
        match body {
            http::Body::Whole(text)
                if text.trim_start().starts_with("event:") || text.trim_start().starts_with("data:") =>
            {
                events.push(text.as_bytes());
                on_text(&events.text);
            }
            http::Body::Whole(text) => {
                let reply =
                    parse_message(&text).map_err(|m| self.target.garbage(&m, transient_body(&text)))?;
                on_text(&reply.text);
                return Ok(reply);
            }
            http::Body::Streamed => {}
        }
        if events.error.is_none() && !events.complete() {
            // Dropped before `message_stop`, even before the first event: retry as a drop.
            return Err(http::broke_off(&self.target));
        }
        // An overloaded or failed service that says so inside the stream is retried as a 529.
        let transient = events.error_is_transient();
        events.finish().map_err(|m| self.target.garbage(&m, transient))
    }
}

/// Whether a whole reply is an error object that says the service is busy or failed.
fn transient_body(text: &str) -> bool {
    serde_json::from_str::<Value>(text)
        .is_ok_and(|v| v.get("error").is_some() && crate::wire::error_is_transient(&v))
}

impl Model for AnthropicBackend {
    fn describe(&self) -> String {
        format!("anthropic '{}' at {}", self.cfg.model, self.target.shown_url())
    }

    fn supports_json_schema(&self) -> bool {
        true
    }

    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        Box::pin(async move {
            let body = request_body(request, &self.cfg.model, self.cfg.stream);
            with_retries(self.cfg.retry, || self.once(&body, on_text)).await
        })
    }
}
