//! The HTTP side: routes, the token check, JSON errors and the event stream. Every
//! handler is a thin layer over [`crate::live`].

use crate::live::{Live, Msg, Refusal};
use crate::sessions::{NewSession, Sessions};
use axum::extract::rejection::JsonRejection;
use axum::extract::{DefaultBodyLimit, Path, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::stream::{self, Stream};
use rap_core::{Plan, Review};
use serde::Deserialize;
use serde_json::{Value, json};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use subtle::ConstantTimeEq;
use tokio::sync::broadcast;

/// What the handlers share.
#[derive(Clone)]
pub struct AppState {
    /// The sessions.
    pub sessions: Arc<Sessions>,
    /// The token every API call must carry, when one is set.
    pub token: Option<Arc<str>>,
    /// How long a call other than the event stream may take.
    pub call_limit: Duration,
}

/// The largest request body taken: answers and edited plans are a few kilobytes.
const MAX_BODY: usize = 256 * 1024;

/// The router: the page, its script and style, and the API under `/api`.
pub fn router(state: AppState) -> Router {
    let fact = axum::routing::patch(memory_edit).delete(memory_forget);
    let api = Router::new()
        .route("/openapi.json", get(openapi))
        .route("/info", get(info))
        .route("/sessions", get(list).post(create))
        .route("/sessions/{id}", get(show).delete(stop))
        .route("/sessions/{id}/events", get(events))
        .route("/sessions/{id}/answers", axum::routing::post(answers))
        .route("/sessions/{id}/review", axum::routing::post(review))
        .route("/sessions/{id}/export/{format}", get(export))
        .route("/households/{household}/memory", get(memory_list))
        .route("/households/{household}/memory/{id}", fact)
        .fallback(|| async { refuse(StatusCode::NOT_FOUND, "There is no such API path.") })
        .layer(middleware::from_fn_with_state(state.clone(), time_limit))
        .layer(middleware::from_fn_with_state(state.clone(), authorize));
    Router::new()
        .route("/", get(page))
        .route("/app.js", get(script))
        .route("/app.css", get(style))
        .nest("/api", api)
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .layer(middleware::from_fn_with_state(state.clone(), loopback_host))
        .with_state(state)
}

fn refuse(status: StatusCode, message: impl Into<String>) -> Response {
    (status, Json(json!({ "error": message.into() }))).into_response()
}

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        match self {
            Refusal::NotFound(m) => refuse(StatusCode::NOT_FOUND, m),
            Refusal::Conflict(m) => refuse(StatusCode::CONFLICT, m),
            Refusal::Invalid(m) => refuse(StatusCode::UNPROCESSABLE_ENTITY, m),
            Refusal::Busy(m) => refuse(StatusCode::TOO_MANY_REQUESTS, m),
            Refusal::Internal(m) => refuse(StatusCode::INTERNAL_SERVER_ERROR, m),
        }
    }
}

/// A JSON body that could not be read, as one sentence in the API's error shape.
fn bad_body(e: JsonRejection) -> Response {
    let status = match e {
        JsonRejection::MissingJsonContentType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        JsonRejection::BytesRejection(_) => StatusCode::PAYLOAD_TOO_LARGE,
        JsonRejection::JsonSyntaxError(_) => StatusCode::BAD_REQUEST,
        _ => StatusCode::UNPROCESSABLE_ENTITY,
    };
    refuse(
        status,
        format!("The request body cannot be read: {}.", e.body_text()),
    )
}

/// How long a call may take, its body included (a client that sends a body byte by
/// byte holds a task no longer than this); the event stream is exempt, it is meant to
/// last.
async fn time_limit(State(state): State<AppState>, request: Request, next: Next) -> Response {
    if request.uri().path().ends_with("/events") {
        return next.run(request).await;
    }
    match tokio::time::timeout(state.call_limit, next.run(request)).await {
        Ok(r) => r,
        Err(_) => refuse(
            StatusCode::REQUEST_TIMEOUT,
            format!(
                "The request took longer than {:.1} s.",
                state.call_limit.as_secs_f64()
            ),
        ),
    }
}

/// Every API call carries the token, when one is set (compared in constant time).
async fn authorize(State(state): State<AppState>, request: Request, next: Next) -> Response {
    if let Some(token) = &state.token {
        let given = request
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .unwrap_or("");
        if !bool::from(given.as_bytes().ct_eq(token.as_bytes())) {
            let mut r = refuse(
                StatusCode::UNAUTHORIZED,
                "This server needs its token: send Authorization: Bearer <token>.",
            );
            r.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            return r;
        }
    }
    next.run(request).await
}

/// Without a token the server listens on a loopback address only; a request that names
/// another host there comes from a page that rebound its own name to 127.0.0.1 (DNS
/// rebinding) and is refused.
async fn loopback_host(State(state): State<AppState>, request: Request, next: Next) -> Response {
    if state.token.is_none() {
        let host = request
            .headers()
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .unwrap_or("");
        let name = match host.rsplit_once(':') {
            Some((name, port)) if port.chars().all(|c| c.is_ascii_digit()) => name,
            _ => host,
        };
        if !matches!(name, "127.0.0.1" | "localhost" | "[::1]" | "") {
            return refuse(
                StatusCode::MISDIRECTED_REQUEST,
                "This server answers on its loopback address only (start it with a token to reach it from elsewhere).",
            );
        }
    }
    next.run(request).await
}

const PAGE: &str = include_str!("../page/index.html");
const SCRIPT: &str = include_str!("../page/app.js");
const STYLE: &str = include_str!("../page/app.css");
const OPENAPI: &str = include_str!("../openapi.json");

/// The page's security headers: its own script and style only, nothing framed.
fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; \
                 img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'",
            ),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (header::REFERRER_POLICY, "no-referrer"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

async fn page() -> Response {
    asset("text/html; charset=utf-8", PAGE)
}

async fn script() -> Response {
    asset("text/javascript; charset=utf-8", SCRIPT)
}

async fn style() -> Response {
    asset("text/css; charset=utf-8", STYLE)
}

async fn openapi() -> Response {
    ([(header::CONTENT_TYPE, "application/json")], OPENAPI).into_response()
}

async fn info(State(state): State<AppState>) -> Json<Value> {
    let s = state.sessions.template();
    Json(json!({
        "version": env!("CARGO_PKG_VERSION"),
        "profile": s.profile.name,
        "robot": s.profile.title(),
        "model": state.sessions.model_name(),
        "strategy": s.strategy,
        "max_rounds": s.budget.max_rounds,
        "max_questions": s.budget.max_questions,
        "memory": state.sessions.memory().is_some(),
        "household": state.sessions.memory().map(|m| m.household.clone()),
        "virtualhome": state.sessions.simulated(),
    }))
}

fn find(state: &AppState, id: &str) -> Result<Arc<Live>, Refusal> {
    state
        .sessions
        .get(id)
        .ok_or_else(|| Refusal::NotFound(format!("There is no session {id:?}.")))
}

/// The session a call names and its body, or the response that says what is wrong
/// (the session first: an unknown session is 404 whatever the body).
fn session_and_body<T>(
    state: &AppState,
    id: &str,
    body: Result<Json<T>, JsonRejection>,
) -> Result<(Arc<Live>, T), Response> {
    let live = find(state, id).map_err(IntoResponse::into_response)?;
    let Json(body) = body.map_err(bad_body)?;
    Ok((live, body))
}

async fn list(State(state): State<AppState>) -> Json<Value> {
    Json(Value::Array(
        state.sessions.list().iter().map(|l| l.view()).collect(),
    ))
}

async fn create(State(state): State<AppState>, body: Result<Json<NewSession>, JsonRejection>) -> Response {
    let Json(req) = match body {
        Ok(b) => b,
        Err(e) => return bad_body(e),
    };
    match state.sessions.start(req) {
        Ok(live) => (StatusCode::CREATED, Json(json!({ "id": live.id }))).into_response(),
        Err(r) => r.into_response(),
    }
}

async fn show(State(state): State<AppState>, Path(id): Path<String>) -> Response {
    match find(&state, &id) {
        Ok(live) => Json(live.view()).into_response(),
        Err(r) => r.into_response(),
    }
}

async fn stop(State(state): State<AppState>, Path(id): Path<String>) -> Response {
    let live = match find(&state, &id) {
        Ok(l) => l,
        Err(r) => return r.into_response(),
    };
    if let Err(r) = state.sessions.wake(&live) {
        return r.into_response();
    }
    match live.stop().await {
        Ok(()) => Json(live.view()).into_response(),
        Err(r) => r.into_response(),
    }
}

/// One answer: the question's id and the answer, `null` to leave it to the robot.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AnswerItem {
    question_id: String,
    #[serde(default)]
    answer: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Answers {
    answers: Vec<AnswerItem>,
    /// Leave the questions not answered (now or before) to the robot; without it, the
    /// session waits for them.
    #[serde(default)]
    decline_rest: bool,
}

async fn answers(
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: Result<Json<Answers>, JsonRejection>,
) -> Response {
    let (live, body) = match session_and_body(&state, &id, body) {
        Ok(x) => x,
        Err(r) => return r,
    };
    let items: Vec<(String, Option<String>)> = body
        .answers
        .into_iter()
        .map(|a| (a.question_id, a.answer))
        .collect();
    if let Err(r) = state.sessions.wake(&live) {
        return r.into_response();
    }
    match live.answer(&items, body.decline_rest) {
        Ok(()) => Json(live.view()).into_response(),
        Err(r) => r.into_response(),
    }
}

/// The memory, or the refusal when the server keeps none.
fn memory_of(state: &AppState) -> Result<crate::live::MemoryOptions, Refusal> {
    state.sessions.memory().cloned().ok_or_else(|| {
        Refusal::Conflict("This server keeps no household memory (it runs with --memory off).".into())
    })
}

async fn memory_list(State(state): State<AppState>, Path(household): Path<String>) -> Response {
    let m = match memory_of(&state) {
        Ok(x) => x,
        Err(r) => return r.into_response(),
    };
    let store = m.store.lock().unwrap_or_else(|e| e.into_inner());
    match store.facts(&household) {
        Ok(facts) => Json(json!({"household": household, "facts": facts})).into_response(),
        Err(e) => Refusal::Internal(format!("{e}.")).into_response(),
    }
}

/// A correction of a remembered fact.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MemoryEdit {
    answer: String,
}

async fn memory_edit(
    State(state): State<AppState>,
    Path((household, id)): Path<(String, i64)>,
    body: Result<Json<MemoryEdit>, JsonRejection>,
) -> Response {
    let m = match memory_of(&state) {
        Ok(x) => x,
        Err(r) => return r.into_response(),
    };
    let Json(body) = match body {
        Ok(b) => b,
        Err(e) => return bad_body(e),
    };
    if body.answer.trim().is_empty() {
        return Refusal::Invalid("An empty answer is no fact: forget the fact instead.".into())
            .into_response();
    }
    let mut store = m.store.lock().unwrap_or_else(|e| e.into_inner());
    match store.edit(&household, id, &body.answer, "the page") {
        Ok(Some(id)) => Json(json!({"id": id})).into_response(),
        Ok(None) => Refusal::NotFound(format!("The household {household} has no fact {id}.")).into_response(),
        Err(e) => Refusal::Internal(format!("{e}.")).into_response(),
    }
}

async fn memory_forget(
    State(state): State<AppState>,
    Path((household, id)): Path<(String, i64)>,
) -> Response {
    let m = match memory_of(&state) {
        Ok(x) => x,
        Err(r) => return r.into_response(),
    };
    let mut store = m.store.lock().unwrap_or_else(|e| e.into_inner());
    match store.forget(&household, id) {
        Ok(true) => StatusCode::NO_CONTENT.into_response(),
        Ok(false) => {
            Refusal::NotFound(format!("The household {household} has no fact {id}.")).into_response()
        }
        Err(e) => Refusal::Internal(format!("{e}.")).into_response(),
    }
}

/// The person's review: `approve`, `edit` (with the whole edited plan and, optionally,
/// what changed) or `reject` (with a reason).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReviewBody {
    decision: String,
    #[serde(default)]
    plan: Option<Plan>,
    #[serde(default)]
    edits: Vec<String>,
    #[serde(default)]
    reason: Option<String>,
}

async fn review(
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: Result<Json<ReviewBody>, JsonRejection>,
) -> Response {
    let (live, body) = match session_and_body(&state, &id, body) {
        Ok(x) => x,
        Err(r) => return r,
    };
    let review = match (body.decision.as_str(), body.plan) {
        ("approve", None) => Review::Approve,
        ("edit", Some(plan)) => Review::Edit {
            edits: if body.edits.is_empty() {
                vec!["the plan was edited as a whole".into()]
            } else {
                body.edits
            },
            plan,
        },
        ("edit", None) => {
            return Refusal::Invalid("An edit needs the edited plan (plan).".into()).into_response();
        }
        ("reject", None) => Review::Reject {
            reason: body.reason.unwrap_or_default(),
        },
        ("approve" | "reject", Some(_)) => {
            return Refusal::Invalid("Only an edit carries a plan.".into()).into_response();
        }
        (other, _) => {
            return Refusal::Invalid(format!(
                "Unknown decision {other:?}: use approve, edit or reject."
            ))
            .into_response();
        }
    };
    if let Err(r) = state.sessions.ready_for_review(&live) {
        return r.into_response();
    }
    match live.review(review).await {
        Ok(()) => Json(live.view()).into_response(),
        Err(r) => r.into_response(),
    }
}

/// The final plan as a download (`bt` or `json`), made from the session log on disk as
/// `rap export` makes it, once the person approved (or edited) it.
async fn export(State(state): State<AppState>, Path((id, format)): Path<(String, String)>) -> Response {
    let live = match find(&state, &id) {
        Ok(l) => l,
        Err(r) => return r.into_response(),
    };
    let format: rap_export::Format = match format.parse() {
        Ok(f) => f,
        Err(why) => return refuse(StatusCode::NOT_FOUND, format!("There is no such export: {why}.")),
    };
    // The review gate: nothing leaves for a robot unapproved.
    if !live.approved() {
        return Refusal::Conflict("The plan is not approved: review it first (POST .../review).".into())
            .into_response();
    }
    let source = match live.log_text().map_err(Refusal::Internal).and_then(|text| {
        rap_export::plan_from_text(&text)
            .map_err(|why| Refusal::Conflict(format!("The session cannot be exported: {why}.")))
    }) {
        Ok(s) => s,
        Err(r) => return r.into_response(),
    };
    if format.is_folder() {
        return refuse(
            StatusCode::NOT_FOUND,
            "PDDL is three files: use rap export --to pddl on the session log.",
        );
    }
    let vocab = &state.sessions.template().profile.vocabulary;
    let (name, text) = rap_export::export(source, format, vocab).remove(0);
    let disposition = format!("attachment; filename=\"{name}\"");
    (
        [
            (header::CONTENT_TYPE, format.content_type().to_string()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        text,
    )
        .into_response()
}

/// The session's events as server-sent events: what the log holds after `Last-Event-ID`
/// (read from disk), then each new event as it is logged, each with its line number as
/// its id, and the reply's pieces as `delta` events without one. Ends when the session's
/// task does; a client that falls behind is cut off and comes back with its last id.
async fn events(State(state): State<AppState>, Path(id): Path<String>, headers: HeaderMap) -> Response {
    let live = match find(&state, &id) {
        Ok(l) => l,
        Err(r) => return r.into_response(),
    };
    let after: u64 = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    let crate::live::Subscription { lines, rx, alive } = match live.subscribe() {
        Ok(s) => s,
        Err(r) => return r.into_response(),
    };
    let logged = lines.len() as u64;
    let replay: Vec<Result<SseEvent, Infallible>> = lines
        .into_iter()
        .enumerate()
        .skip(after.min(logged) as usize)
        .map(|(i, (kind, line))| Ok(logged_event(i as u64 + 1, &kind, &line)))
        .collect();
    let live_part = follow(rx, logged, alive);
    let stream = stream::iter(replay).chain(live_part);
    let mut response = Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response();
    // Proxies such as nginx hold back a stream unless told not to.
    response
        .headers_mut()
        .insert("x-accel-buffering", HeaderValue::from_static("no"));
    response
}

use futures_util::StreamExt;

fn logged_event(seq: u64, kind: &str, line: &str) -> SseEvent {
    SseEvent::default().id(seq.to_string()).event(kind).data(line)
}

fn follow(
    rx: broadcast::Receiver<Msg>,
    logged: u64,
    alive: bool,
) -> impl Stream<Item = Result<SseEvent, Infallible>> {
    stream::unfold((rx, alive), move |(mut rx, alive)| async move {
        if !alive {
            return None;
        }
        loop {
            match rx.recv().await {
                // Already sent from the log.
                Ok(Msg::Event { seq, .. }) if seq <= logged => continue,
                Ok(Msg::Event { seq, kind, line }) => {
                    return Some((Ok(logged_event(seq, kind, &line)), (rx, true)));
                }
                Ok(Msg::Delta { text }) => {
                    let data = json!({ "text": &*text }).to_string();
                    return Some((Ok(SseEvent::default().event("delta").data(data)), (rx, true)));
                }
                Ok(Msg::Closed) | Err(_) => return None,
            }
        }
    })
}
