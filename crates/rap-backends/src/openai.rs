//! The OpenAI chat-completions wire format: request bodies, replies (whole and streamed)
//! and error bodies, as pure functions. Types are lenient: servers bend the spec.

use crate::wire::{error_message, truncate};
use rap_core::{ChatRequest, ChatResponse, ReplyFormat, Usage, model::estimate_tokens};
use serde::Deserialize;
use serde_json::{Value, json};

/// The JSON body of a `/chat/completions` request.
pub fn request_body(req: &ChatRequest, model: &str, stream: bool) -> Value {
    let mut body = json!({
        "model": model,
        "messages": req.messages,
        "temperature": req.temperature,
        "stream": stream,
    });
    if stream {
        // Without this the final chunk carries no token counts.
        body["stream_options"] = json!({"include_usage": true});
    }
    if let Some(max) = req.max_tokens {
        body["max_tokens"] = json!(max);
    }
    if let Some(n) = req.top_logprobs {
        // The first token's alternatives (vLLM, llama.cpp's server and OpenAI take these).
        body["logprobs"] = json!(true);
        body["top_logprobs"] = json!(n.min(20));
    }
    match &req.format {
        ReplyFormat::Text => {}
        ReplyFormat::JsonObject => body["response_format"] = json!({"type": "json_object"}),
        ReplyFormat::JsonSchema { name, schema } => {
            body["response_format"] = json!({
                "type": "json_schema",
                "json_schema": {"name": name, "schema": schema, "strict": false},
            });
        }
    }
    body
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireUsage {
    prompt_tokens: Option<u64>,
    completion_tokens: Option<u64>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireMessage {
    content: Option<Value>,
    /// Some reasoning servers put the text here when `content` is empty.
    reasoning_content: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireChoice {
    message: Option<WireMessage>,
    delta: Option<WireMessage>,
    text: Option<String>,
    finish_reason: Option<String>,
    logprobs: Option<WireLogprobs>,
}

/// `logprobs: {content: [{token, logprob, top_logprobs: [{token, logprob}]}]}`.
#[derive(Deserialize, Default)]
#[serde(default)]
struct WireLogprobs {
    content: Option<Vec<WireTokenLogprob>>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireTokenLogprob {
    token: String,
    logprob: Option<f64>,
    top_logprobs: Vec<WireTop>,
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireTop {
    token: String,
    logprob: Option<f64>,
}

/// The first token's alternatives (its own token when the server lists none).
fn first_token_top(l: &WireLogprobs) -> Vec<(String, f64)> {
    let Some(first) = l.content.as_ref().and_then(|c| c.first()) else {
        return Vec::new();
    };
    let top: Vec<(String, f64)> = first
        .top_logprobs
        .iter()
        .filter_map(|t| Some((t.token.clone(), t.logprob.filter(|x| x.is_finite())?)))
        .collect();
    if top.is_empty() {
        first
            .logprob
            .filter(|x| x.is_finite())
            .map(|x| vec![(first.token.clone(), x)])
            .unwrap_or_default()
    } else {
        top
    }
}

#[derive(Deserialize, Default)]
#[serde(default)]
struct WireCompletion {
    choices: Vec<WireChoice>,
    usage: Option<WireUsage>,
    error: Option<Value>,
}

/// Content may be a string or a list of `{type: "text", text}` parts.
fn content_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Array(parts) => parts
            .iter()
            .filter_map(|p| p.get("text").and_then(Value::as_str).or_else(|| p.as_str()))
            .collect(),
        _ => String::new(),
    }
}

/// Reads a whole (non-streamed) chat completion. `prompt_chars` estimates the prompt's
/// tokens when the server reports none.
pub fn parse_completion(body: &str, prompt_text: &str) -> Result<ChatResponse, String> {
    let wire: WireCompletion = serde_json::from_str(body).map_err(|_| truncate(body, 80))?;
    if let Some(err) = wire.error {
        return Err(error_message(&err.to_string()));
    }
    let choice = wire
        .choices
        .into_iter()
        .next()
        .ok_or_else(|| truncate(body, 80))?;
    let top = choice.logprobs.as_ref().map(first_token_top).unwrap_or_default();
    let text = choice
        .message
        .map(|m| {
            let t = m.content.as_ref().map(content_text).unwrap_or_default();
            if t.is_empty() {
                m.reasoning_content.unwrap_or_default()
            } else {
                t
            }
        })
        .or(choice.text)
        .unwrap_or_default();
    let mut reply = finish(text, wire.usage, choice.finish_reason, prompt_text);
    reply.top_logprobs = top;
    Ok(reply)
}

fn finish(
    text: String,
    usage: Option<WireUsage>,
    finish_reason: Option<String>,
    prompt_text: &str,
) -> ChatResponse {
    let counted = usage
        .as_ref()
        .and_then(|u| Some((u.prompt_tokens?, u.completion_tokens?)));
    let (usage, usage_estimated) = match counted {
        Some((p, c)) => (
            Usage {
                prompt_tokens: p,
                completion_tokens: c,
            },
            false,
        ),
        None => (
            Usage {
                prompt_tokens: estimate_tokens(prompt_text),
                completion_tokens: estimate_tokens(&text),
            },
            true,
        ),
    };
    ChatResponse {
        text,
        usage,
        usage_estimated,
        finish_reason,
        top_logprobs: Vec::new(),
    }
}

/// Collects a streamed (server-sent events) chat completion, one event's data at a time.
#[derive(Default)]
pub struct SseCollector {
    text: String,
    top_logprobs: Vec<(String, f64)>,
    usage: Option<WireUsage>,
    finish_reason: Option<String>,
    error: Option<String>,
    error_transient: bool,
    done: bool,
    events: usize,
}

impl SseCollector {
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

    /// Feeds one event's data (its `data:` lines joined).
    pub fn event(&mut self, data: &str) {
        let data = data.trim();
        if data.is_empty() {
            return;
        }
        if data == "[DONE]" {
            self.done = true;
            return;
        }
        let Ok(chunk) = serde_json::from_str::<WireCompletion>(data) else {
            self.error
                .get_or_insert_with(|| format!("a stream event is not JSON: {}", truncate(data, 80)));
            return;
        };
        self.events += 1;
        if let Some(err) = chunk.error {
            self.error_transient = crate::wire::error_is_transient(&err);
            self.error = Some(error_message(&serde_json::json!({ "error": err }).to_string()));
        }
        if let Some(u) = chunk.usage {
            self.usage = Some(u);
        }
        for choice in chunk.choices {
            if let Some(delta) = choice.delta.or(choice.message) {
                let t = delta.content.as_ref().map(content_text).unwrap_or_default();
                self.text.push_str(&t);
            }
            if let Some(t) = choice.text {
                self.text.push_str(&t);
            }
            if self.top_logprobs.is_empty()
                && let Some(l) = &choice.logprobs
            {
                self.top_logprobs = first_token_top(l);
            }
            if choice.finish_reason.is_some() {
                self.finish_reason = choice.finish_reason;
            }
        }
    }

    /// The reply's text received so far.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Whether the stream said `[DONE]` or gave a finish reason.
    pub fn complete(&self) -> bool {
        self.done || self.finish_reason.is_some()
    }

    /// Whether the stream carried an error event.
    pub fn has_error(&self) -> bool {
        self.error.is_some()
    }

    /// Whether the stream carried an error that a retry may cure (server busy or failed).
    pub fn error_is_transient(&self) -> bool {
        self.error.is_some() && self.error_transient
    }

    /// The reply, once the stream has ended. A stream that broke off before its end, or
    /// that carried an error, is an error.
    pub fn finish(self, prompt_text: &str) -> Result<ChatResponse, String> {
        if let Some(e) = self.error {
            return Err(e);
        }
        if self.events == 0 {
            return Err("the stream held no events".into());
        }
        if !self.complete() {
            return Err("the stream ended before the reply was complete".into());
        }
        let mut reply = finish(self.text, self.usage, self.finish_reason, prompt_text);
        reply.top_logprobs = self.top_logprobs;
        Ok(reply)
    }
}

/// The ids in a `/models` listing (`{"data": [{"id": ...}]}`; Ollama's `{"models": [{"name"}]}`).
pub fn parse_model_list(body: &str) -> Vec<String> {
    let Ok(v) = serde_json::from_str::<Value>(body) else {
        return Vec::new();
    };
    let list = v
        .get("data")
        .or_else(|| v.get("models"))
        .and_then(Value::as_array);
    list.map(|items| {
        items
            .iter()
            .filter_map(|m| m.get("id").or_else(|| m.get("name")).and_then(Value::as_str))
            .map(str::to_string)
            .collect()
    })
    .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logprobs_are_asked_for_and_read_whole_and_streamed() {
        let req = rap_core::clarify::score_request(
            "a Coke and a Sprite",
            "Bring me a soda.",
            &rap_core::clarify::Options::from_scene(&["Coke".into(), "Sprite".into()]),
            rap_core::clarify::Part::Object,
            0.0,
            Some(10),
        );
        let body = request_body(&req, "m", false);
        assert_eq!(
            (body["logprobs"].clone(), body["top_logprobs"].clone()),
            (json!(true), json!(10))
        );
        let plain = ChatRequest {
            top_logprobs: None,
            ..req.clone()
        };
        assert!(request_body(&plain, "m", false).get("logprobs").is_none());
        let whole = json!({"choices": [{"message": {"content": "B"}, "finish_reason": "stop",
            "logprobs": {"content": [{"token": "B", "logprob": -0.2, "top_logprobs": [
                {"token": "B", "logprob": -0.2}, {"token": "A", "logprob": -1.8}]}]}}]});
        let r = parse_completion(&whole.to_string(), "").unwrap();
        assert_eq!(
            r.top_logprobs,
            vec![("B".to_string(), -0.2), ("A".to_string(), -1.8)]
        );
        let mut sse = SseCollector::new();
        sse.event(
            &json!({"choices": [{"delta": {"content": "A"}, "logprobs": {"content": [{"token": "A", "logprob": -0.1, "top_logprobs": []}]}}]})
                .to_string(),
        );
        sse.event(&json!({"choices": [{"delta": {}, "finish_reason": "stop"}]}).to_string());
        let r = sse.finish("").unwrap();
        assert_eq!(
            r.top_logprobs,
            vec![("A".to_string(), -0.1)],
            "its own token when no alternatives"
        );
    }
}
