//! The narrow interface to a language model. Backends implement [`Model`]; the core only
//! builds [`ChatRequest`]s and reads [`ChatResponse`]s.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::future::Future;
use std::pin::Pin;

/// A boxed, sendable future, so that traits stay object-safe without extra crates.
pub type BoxFuture<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

/// Who said a chat message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Instructions for the model.
    System,
    /// What we (or the person) tell the model.
    User,
    /// What the model said.
    Assistant,
}

/// One chat message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatMessage {
    /// Who said it.
    pub role: Role,
    /// The text.
    pub content: String,
}

impl ChatMessage {
    /// A message with the given role and text.
    pub fn new(role: Role, content: impl Into<String>) -> Self {
        ChatMessage {
            role,
            content: content.into(),
        }
    }
}

/// What the reply should look like, where the backend can enforce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum ReplyFormat {
    /// Free text.
    Text,
    /// Any JSON object (the server's plain JSON mode).
    JsonObject,
    /// A JSON value matching this schema.
    JsonSchema {
        /// A short name for the schema.
        name: String,
        /// The JSON Schema.
        schema: Value,
    },
}

/// One request to the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatRequest {
    /// The conversation so far, system message first.
    pub messages: Vec<ChatMessage>,
    /// Sampling temperature; 0 by default, as in the paper.
    pub temperature: f32,
    /// Most tokens the reply may have, when limited.
    pub max_tokens: Option<u32>,
    /// The reply's required shape.
    pub format: ReplyFormat,
    /// Ask for the first token's N most likely tokens with their log-probabilities
    /// (calibrated clarification scores options by them); `None` for plain replies.
    pub top_logprobs: Option<u8>,
}

/// Tokens a request used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Usage {
    /// Tokens in the prompt.
    pub prompt_tokens: u64,
    /// Tokens in the reply.
    pub completion_tokens: u64,
}

impl std::ops::AddAssign for Usage {
    /// Saturates: a server may report any count, and a sum must never overflow.
    fn add_assign(&mut self, rhs: Usage) {
        self.prompt_tokens = self.prompt_tokens.saturating_add(rhs.prompt_tokens);
        self.completion_tokens = self.completion_tokens.saturating_add(rhs.completion_tokens);
    }
}

/// The model's answer to one request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatResponse {
    /// The reply text.
    pub text: String,
    /// Tokens used, as the server counted them (estimated where it did not say).
    pub usage: Usage,
    /// Whether `usage` is our estimate rather than the server's count.
    #[serde(default)]
    pub usage_estimated: bool,
    /// Why the model stopped (`stop`, `length`, ...), when the server said.
    pub finish_reason: Option<String>,
    /// The first token's most likely tokens with their log-probabilities, when asked for
    /// and the backend gives them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub top_logprobs: Vec<(String, f64)>,
}

/// A model call that failed, with what the user needs to act on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("{message}")]
pub struct ModelError {
    /// One clear sentence for the user; never contains a secret.
    pub message: String,
    /// The HTTP status, when there was one.
    pub status: Option<u16>,
    /// The start of the server's reply body, when there was one.
    pub body: Option<String>,
    /// Whether trying again later may help.
    pub retryable: bool,
}

/// A language model the planner can talk to.
pub trait Model: Send + Sync {
    /// A short description for logs, e.g. `openai gpt-4o at https://api.openai.com/v1`.
    fn describe(&self) -> String;

    /// What identifies the results this model gives: [`Self::describe`] less settings that
    /// do not change a reply (threads, say). Stored runs are compared on it, so that a
    /// resumed `rap run` is not refused for such a setting.
    fn results_key(&self) -> String {
        self.describe()
    }

    /// Whether the backend can force a reply to match a JSON schema.
    fn supports_json_schema(&self) -> bool;

    /// Sends one request and returns the whole reply, calling `on_text` with each piece
    /// of it as the model writes it, so that a front-end can show it forming (after a
    /// retry the pieces start again). Backends that cannot stream give the whole text
    /// once, at the end.
    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>>;

    /// Sends one request and returns the whole reply: [`Self::chat_streaming`] with no one
    /// watching the pieces.
    fn chat<'a>(&'a self, request: &'a ChatRequest) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        self.chat_streaming(request, &|_| {})
    }
}

/// Where [`Model::chat_streaming`] sends the pieces of a reply.
pub type TextSink<'a> = &'a (dyn Fn(&str) + Send + Sync);

/// A rough token count for text (about four characters a token), for servers that do not
/// report usage.
pub fn estimate_tokens(text: &str) -> u64 {
    (text.chars().count() as u64).div_ceil(4)
}
