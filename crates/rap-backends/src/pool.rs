//! Several servers of one model as one [`Model`]: each request goes to the least-loaded
//! server that is not resting after a failure, and a request a server fails in a way a
//! retry may help (no answer, 5xx, a dropped stream) moves on to the next one. For users
//! whose LLM runs behind several vLLM (or other) servers on a cluster.

use rap_core::{BoxFuture, ChatRequest, ChatResponse, Model, ModelError, TextSink};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// How long a server that failed is passed over while others are up.
const REST: Duration = Duration::from_secs(10);

struct Member {
    model: Box<dyn Model>,
    in_flight: AtomicUsize,
    failed_at: Mutex<Option<Instant>>,
}

impl Member {
    fn resting(&self, now: Instant) -> bool {
        self.failed_at
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .is_some_and(|t| now.duration_since(t) < REST)
    }

    fn mark(&self, failed: bool) {
        *self
            .failed_at
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = failed.then(Instant::now);
    }
}

/// Counts a request in flight on a member for as long as it lives.
struct InFlight<'a>(&'a AtomicUsize);

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Servers of one model, used as one.
pub struct Pool {
    members: Vec<Member>,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("servers", &self.members.len())
            .finish()
    }
}

impl Pool {
    /// A pool of these backends (at least one).
    pub fn new(models: Vec<Box<dyn Model>>) -> Self {
        Pool {
            members: models
                .into_iter()
                .map(|model| Member {
                    model,
                    in_flight: AtomicUsize::new(0),
                    failed_at: Mutex::new(None),
                })
                .collect(),
        }
    }

    /// The order to try the servers in: those not resting first, the least loaded of
    /// them first, ties in the order given.
    fn order(&self) -> Vec<usize> {
        let now = Instant::now();
        let mut order: Vec<usize> = (0..self.members.len()).collect();
        order.sort_by_key(|&i| {
            let m = &self.members[i];
            (m.resting(now), m.in_flight.load(Ordering::Relaxed))
        });
        order
    }
}

impl Model for Pool {
    fn describe(&self) -> String {
        let all: Vec<String> = self.members.iter().map(|m| m.model.describe()).collect();
        format!("{} servers: {}", all.len(), all.join("; "))
    }

    fn results_key(&self) -> String {
        // The same servers in any order give the same results.
        let mut keys: Vec<String> = self.members.iter().map(|m| m.model.results_key()).collect();
        keys.sort();
        keys.dedup();
        keys.join("; ")
    }

    fn supports_json_schema(&self) -> bool {
        self.members.iter().all(|m| m.model.supports_json_schema())
    }

    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        Box::pin(async move {
            let mut last: Option<ModelError> = None;
            for i in self.order() {
                let m = &self.members[i];
                m.in_flight.fetch_add(1, Ordering::Relaxed);
                let _counted = InFlight(&m.in_flight);
                match m.model.chat_streaming(request, on_text).await {
                    Ok(r) => {
                        m.mark(false);
                        return Ok(r);
                    }
                    // A fault of this request (a bad key, a 400) fails on every server.
                    Err(e) if !e.retryable => return Err(e),
                    Err(e) => {
                        m.mark(true);
                        last = Some(e);
                    }
                }
            }
            let e = last.unwrap_or_else(|| ModelError {
                message: "No server is configured.".into(),
                status: None,
                body: None,
                retryable: false,
            });
            Err(ModelError {
                message: format!(
                    "Every one of the {} servers failed; the last: {}",
                    self.members.len(),
                    e.message
                ),
                ..e
            })
        })
    }
}
