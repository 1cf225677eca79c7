//! Models that reply from a script: in order, by round, or a recorded session replayed;
//! and one that scores calibrated options with fixed probabilities.

use rap_core::{BoxFuture, ChatRequest, ChatResponse, Model, ModelError, Role, TextSink, Usage};
use std::sync::{Arc, Mutex};
use tokio::sync::Semaphore;

/// A whole reply with this text: finished ("stop"), 100 prompt and 20 completion tokens.
pub fn reply(text: &str) -> ChatResponse {
    ChatResponse {
        text: text.to_string(),
        usage: Usage {
            prompt_tokens: 100,
            completion_tokens: 20,
        },
        usage_estimated: false,
        finish_reason: Some("stop".into()),
        top_logprobs: Vec::new(),
    }
}

/// How a repair request begins (the core's repair messages).
pub const REPAIR_REQUEST: &str = "Your last reply could not be used";

/// Which scripted reply answers a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Order {
    /// The next one; an error ("script ended") once they are used up.
    Queue,
    /// The next one; the last one again once they are used up (the model's last word
    /// stands), as a recorded session replayed.
    Replay,
    /// The n-th for a request that holds n replies of the model already (so that
    /// concurrent sessions each get their own round); the last one beyond.
    ByRound,
    /// A recorded session whose replies say which answered a repair request: a repair
    /// request gets the next reply that answered one, any other request the next that
    /// did not (so that a session which makes fewer repairs than the recording still
    /// gets the replies its requests are like); the last one again once they run out.
    ReplayByKind,
}

/// A model that replies from a script and records every request it was sent.
pub struct Scripted {
    replies: Vec<String>,
    /// For [`Order::ReplayByKind`]: whether each reply answered a repair request.
    repairs: Vec<bool>,
    /// For [`Order::ReplayByKind`]: the replies already given.
    used: Mutex<Vec<bool>>,
    order: Order,
    next: Mutex<usize>,
    /// The requests, in the order they came.
    pub seen: Mutex<Vec<ChatRequest>>,
    usage: Usage,
    pieces: bool,
    schema: bool,
    name: String,
    gate: Option<(String, Arc<Semaphore>)>,
}

impl Scripted {
    fn with(replies: Vec<String>, order: Order) -> Scripted {
        Scripted {
            used: Mutex::new(vec![false; replies.len()]),
            repairs: vec![false; replies.len()],
            replies,
            order,
            next: Mutex::new(0),
            seen: Mutex::new(Vec::new()),
            usage: reply("").usage,
            pieces: false,
            schema: false,
            name: "scripted".into(),
            gate: None,
        }
    }

    /// Replies in turn; an error once the script ends.
    pub fn queue(replies: &[&str]) -> Scripted {
        Scripted::with(replies.iter().map(|s| s.to_string()).collect(), Order::Queue)
    }

    /// A recorded session's replies in turn, whatever it is sent; the last one again once
    /// they run out. It says it can follow a JSON schema, as the recording model did.
    pub fn replay(replies: Vec<String>) -> Scripted {
        Scripted {
            schema: true,
            name: "replay".into(),
            ..Scripted::with(replies, Order::Replay)
        }
    }

    /// A recorded session's replies, each with whether it answered a repair request (the
    /// request's last message began with [`REPAIR_REQUEST`]): each request gets the next
    /// unused reply of its own kind.
    pub fn replay_by_kind(replies: Vec<(bool, String)>) -> Scripted {
        let (repairs, replies): (Vec<bool>, Vec<String>) = replies.into_iter().unzip();
        Scripted {
            repairs,
            schema: true,
            name: "replay".into(),
            ..Scripted::with(replies, Order::ReplayByKind)
        }
    }

    /// The n-th reply for a request holding n replies of the model; the last one beyond.
    pub fn by_round(replies: Vec<String>) -> Scripted {
        Scripted::with(replies, Order::ByRound)
    }

    /// Every reply counts these tokens (100 and 20 unless set).
    pub fn usage(mut self, prompt_tokens: u64, completion_tokens: u64) -> Scripted {
        self.usage = Usage {
            prompt_tokens,
            completion_tokens,
        };
        self
    }

    /// Hands each reply to the watcher line by line, as a streaming server would (whole,
    /// unless set).
    pub fn in_pieces(mut self) -> Scripted {
        self.pieces = true;
        self
    }

    /// How it describes itself (the name a calibration file is checked against).
    pub fn describing(mut self, name: &str) -> Scripted {
        self.name = name.to_string();
        self
    }

    /// A request whose command (its second message) holds `word` waits at a gate until
    /// [`Scripted::open_gate`] lets it through, so that a test holds that session at work.
    pub fn gated(mut self, word: &str) -> Scripted {
        self.gate = Some((word.to_string(), Arc::new(Semaphore::new(0))));
        self
    }

    /// Lets `n` more gated requests through.
    pub fn open_gate(&self, n: usize) {
        if let Some((_, gate)) = &self.gate {
            gate.add_permits(n);
        }
    }

    /// How many requests it was sent.
    pub fn calls(&self) -> usize {
        self.seen.lock().expect("not poisoned").len()
    }

    fn pick(&self, request: &ChatRequest) -> Option<String> {
        let mut next = self.next.lock().expect("not poisoned");
        let last = self.replies.len().checked_sub(1)?;
        let i = match self.order {
            Order::Queue => *next,
            Order::Replay => (*next).min(last),
            Order::ByRound => request
                .messages
                .iter()
                .filter(|m| m.role == Role::Assistant)
                .count()
                .min(last),
            Order::ReplayByKind => {
                let repair = request
                    .messages
                    .last()
                    .is_some_and(|m| m.role == Role::User && m.content.starts_with(REPAIR_REQUEST));
                let mut used = self.used.lock().expect("not poisoned");
                let free = |want: bool| (0..=last).find(|&i| !used[i] && self.repairs[i] == want);
                let i = free(repair).or_else(|| free(!repair)).unwrap_or(last);
                used[i] = true;
                i
            }
        };
        *next += 1;
        self.replies.get(i).cloned()
    }
}

impl Model for Scripted {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn supports_json_schema(&self) -> bool {
        self.schema
    }

    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        self.seen.lock().expect("not poisoned").push(request.clone());
        let text = self.pick(request);
        Box::pin(async move {
            if let Some((word, gate)) = &self.gate {
                let command = request
                    .messages
                    .get(1)
                    .map(|m| m.content.as_str())
                    .unwrap_or_default();
                if command.contains(word.as_str()) {
                    gate.acquire().await.expect("the gate stays open").forget();
                }
            }
            let text = text.ok_or(ModelError {
                message: "script ended".into(),
                status: None,
                body: None,
                retryable: false,
            })?;
            if self.pieces {
                for piece in text.split_inclusive('\n') {
                    on_text(piece);
                }
            } else {
                on_text(&text);
            }
            Ok(ChatResponse {
                usage: self.usage,
                ..reply(&text)
            })
        })
    }
}

/// A model for calibrated clarification: a scoring request (one that asks for
/// log-probabilities) gets these first-token probabilities, for the object question or
/// the place question; any other request goes to the planning model.
pub struct Calibrated {
    plans: Arc<dyn Model>,
    objects: Vec<(String, f64)>,
    places: Vec<(String, f64)>,
    name: String,
}

impl Calibrated {
    /// Scores objects and places with these letter probabilities and plans with `plans`.
    /// It describes itself as an OpenAI-compatible 'fake-llm' (the name calibrations in
    /// tests are made for).
    pub fn new(plans: Arc<dyn Model>, objects: &[(&str, f64)], places: &[(&str, f64)]) -> Calibrated {
        let own = |v: &[(&str, f64)]| v.iter().map(|(l, p)| (l.to_string(), *p)).collect();
        Calibrated {
            plans,
            objects: own(objects),
            places: own(places),
            name: "openai-compatible 'fake-llm' at http://127.0.0.1:9/v1".into(),
        }
    }
}

impl Model for Calibrated {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn supports_json_schema(&self) -> bool {
        false
    }

    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        if request.top_logprobs.is_none() {
            return self.plans.chat_streaming(request, on_text);
        }
        let object = request
            .messages
            .get(1)
            .is_some_and(|m| m.content.contains("Which object"));
        let top = if object { &self.objects } else { &self.places };
        let top = top.iter().map(|(l, p)| (l.clone(), p.ln())).collect();
        Box::pin(async move {
            Ok(ChatResponse {
                text: "A".into(),
                usage: Usage::default(),
                usage_estimated: false,
                finish_reason: Some("stop".into()),
                top_logprobs: top,
            })
        })
    }
}

/// A model whose reply is a function of the request (a model that reads what it is told:
/// the task in the prompt, the feedback in the last message).
pub struct Responding<F> {
    reply: F,
}

impl<F: Fn(&ChatRequest) -> String + Send + Sync> Responding<F> {
    /// One that replies `reply(request)`.
    pub fn new(reply: F) -> Self {
        Responding { reply }
    }
}

impl<F: Fn(&ChatRequest) -> String + Send + Sync> Model for Responding<F> {
    fn describe(&self) -> String {
        "responding test model".into()
    }

    fn supports_json_schema(&self) -> bool {
        false
    }

    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        let text = (self.reply)(request);
        Box::pin(async move {
            on_text(&text);
            Ok(reply(&text))
        })
    }
}
