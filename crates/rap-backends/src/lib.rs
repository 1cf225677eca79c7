//! Model backends for rap: thin adapters from [`rap_core::Model`] to LLM servers.
//! Wire formats are pure functions (`openai`, `anthropic`); HTTP and retries live in `http`.

#![warn(missing_docs)]

pub mod anthropic;
pub mod http;
pub mod openai;
pub mod pool;
pub mod wire;

pub use anthropic::{AnthropicBackend, AnthropicConfig};
pub use pool::Pool;

use http::{Failure, RetryPolicy, Secret, Target, with_retries};
use rap_core::{BoxFuture, ChatRequest, ChatResponse, Model, ModelError, TextSink};
use std::time::Duration;

/// Settings for an OpenAI-compatible server.
#[derive(Debug, Clone)]
pub struct OpenAiConfig {
    /// The API root, e.g. `https://api.openai.com/v1` or `http://localhost:11434/v1`.
    pub base_url: String,
    /// The model name.
    pub model: String,
    /// The key, if any (local servers need none).
    pub api_key: Option<Secret>,
    /// The environment variable the key came from, for error messages.
    pub api_key_env: String,
    /// Whether to stream the reply (server-sent events).
    pub stream: bool,
    /// Longest wait for a connection or for the next bytes of a reply.
    pub timeout: Duration,
    /// When to try again.
    pub retry: RetryPolicy,
}

impl OpenAiConfig {
    /// Settings for a server at `base_url` with defaults: streaming, 120 s timeout, 3
    /// retries, no key.
    pub fn new(base_url: impl Into<String>, model: impl Into<String>) -> Self {
        OpenAiConfig {
            base_url: base_url.into(),
            model: model.into(),
            api_key: None,
            api_key_env: "OPENAI_API_KEY".into(),
            stream: true,
            timeout: Duration::from_secs(120),
            retry: RetryPolicy::default(),
        }
    }
}

/// A model behind an OpenAI-compatible `/chat/completions` endpoint.
#[derive(Debug, Clone)]
pub struct OpenAiBackend {
    cfg: OpenAiConfig,
    client: reqwest::Client,
    target: Target,
}

impl OpenAiBackend {
    /// A backend for these settings.
    pub fn new(cfg: OpenAiConfig) -> Result<Self, ModelError> {
        let client = http::client(cfg.timeout)?;
        let target = Target {
            what: "OpenAI-compatible server",
            base_url: cfg.base_url.trim_end_matches('/').to_string(),
            model: cfg.model.clone(),
            key_env: cfg.api_key_env.clone(),
            key: cfg.api_key.clone(),
        };
        Ok(OpenAiBackend { cfg, client, target })
    }

    /// The model name requests use.
    pub fn model(&self) -> &str {
        &self.cfg.model
    }

    /// Sets the model name, e.g. after picking one from [`Self::list_models`].
    pub fn set_model(&mut self, model: impl Into<String>) {
        self.cfg.model = model.into();
        self.target.model = self.cfg.model.clone();
    }

    fn authorised(&self, req: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
        match &self.cfg.api_key {
            Some(k) => req.bearer_auth(k.expose()),
            None => req,
        }
    }

    /// The models the server offers (`GET /models`).
    pub async fn list_models(&self) -> Result<Vec<String>, ModelError> {
        let url = http::endpoint(&self.target.base_url, "models");
        with_retries(self.cfg.retry, || async {
            let request = self.authorised(self.client.get(&url));
            match http::send(request, &self.target, self.cfg.timeout, &mut |_| {}).await? {
                http::Body::Whole(text) => Ok(openai::parse_model_list(&text)),
                http::Body::Streamed => Ok(Vec::new()),
            }
        })
        .await
    }

    async fn once(
        &self,
        body: &serde_json::Value,
        prompt_text: &str,
        on_text: TextSink<'_>,
    ) -> Result<ChatResponse, Failure> {
        let url = http::endpoint(&self.target.base_url, "chat/completions");
        let request = self
            .authorised(self.client.post(&url))
            .header(reqwest::header::CONTENT_TYPE, "application/json")
            .body(body.to_string());
        let mut sse = openai::SseCollector::new();
        let mut on_event = |d: &str| {
            let before = sse.text().len();
            sse.event(d);
            if let Some(piece) = sse.text().get(before..).filter(|p| !p.is_empty()) {
                on_text(piece);
            }
        };
        match http::send(request, &self.target, self.cfg.timeout, &mut on_event).await? {
            // Some servers stream without saying so in the content type.
            http::Body::Whole(text) if text.trim_start().starts_with("data:") => {
                sse.push(text.as_bytes());
                on_text(sse.text());
            }
            http::Body::Whole(text) => {
                let reply = openai::parse_completion(&text, prompt_text)
                    .map_err(|m| self.target.garbage(&m, false))?;
                on_text(&reply.text);
                return Ok(reply);
            }
            http::Body::Streamed => {}
        }
        if !sse.has_error() && !sse.complete() {
            return Err(http::broke_off(&self.target));
        }
        // An error event that says the server is busy or failed is retried like a 5xx.
        let transient = sse.error_is_transient();
        sse.finish(prompt_text)
            .map_err(|m| self.target.garbage(&m, transient))
    }
}

impl Model for OpenAiBackend {
    fn describe(&self) -> String {
        format!(
            "openai-compatible '{}' at {}",
            self.cfg.model,
            self.target.shown_url()
        )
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
            let body = openai::request_body(request, &self.cfg.model, self.cfg.stream);
            let prompt_text: String = request.messages.iter().map(|m| m.content.as_str()).collect();
            with_retries(self.cfg.retry, || self.once(&body, &prompt_text, on_text)).await
        })
    }
}
