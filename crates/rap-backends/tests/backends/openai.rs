//! The OpenAI-compatible backend against fake servers on 127.0.0.1: whole and streamed
//! replies, and faults (429, 500, dropped connections, garbage, auth, a dead port).

use rap_backends::http::{RetryPolicy, Secret, parse_retry_after, retry_after_at};
use rap_backends::openai::{SseCollector, parse_completion, parse_model_list, request_body};
use rap_backends::wire::{error_message, sse_data_of};
use rap_backends::{OpenAiBackend, OpenAiConfig};
use rap_core::{ChatMessage, ChatRequest, Model, ReplyFormat, Role};
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;
use wiremock::matchers::{header, method, path, query_param};
use wiremock::{Mock, MockServer, Request, Respond, ResponseTemplate};

fn request() -> ChatRequest {
    ChatRequest {
        messages: vec![
            ChatMessage::new(Role::System, "You plan."),
            ChatMessage::new(Role::User, "Command: Make tea."),
        ],
        temperature: 0.0,
        max_tokens: Some(512),
        format: ReplyFormat::Text,
        top_logprobs: None,
    }
}

fn config(base: &str, stream: bool) -> OpenAiConfig {
    let mut cfg = OpenAiConfig::new(base, "test-model");
    cfg.stream = stream;
    cfg.timeout = Duration::from_secs(5);
    cfg.retry = RetryPolicy {
        max_retries: 2,
        base_delay: Duration::from_millis(10),
        max_delay: Duration::from_millis(50),
    };
    cfg
}

fn completion(text: &str) -> Value {
    json!({
        "id": "x", "object": "chat.completion",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 42, "completion_tokens": 7, "total_tokens": 49}
    })
}

fn sse(parts: &[&str], usage: bool) -> String {
    let mut body = String::new();
    for p in parts {
        body.push_str(&format!(
            "data: {}\n\n",
            json!({"choices": [{"index": 0, "delta": {"content": p}, "finish_reason": null}]})
        ));
    }
    body.push_str(&format!(
        "data: {}\n\n",
        json!({"choices": [{"index": 0, "delta": {}, "finish_reason": "stop"}]})
    ));
    if usage {
        body.push_str(&format!(
            "data: {}\n\n",
            json!({"choices": [], "usage": {"prompt_tokens": 30, "completion_tokens": 3}})
        ));
    }
    body.push_str("data: [DONE]\n\n");
    body
}

#[tokio::test]
async fn whole_reply_sends_the_request_and_reads_usage() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/chat/completions"))
        .respond_with(ResponseTemplate::new(200).set_body_json(completion("a) RAP ...")))
        .expect(1)
        .mount(&server)
        .await;
    let backend = OpenAiBackend::new(config(&format!("{}/v1/", server.uri()), false)).unwrap();
    let reply = backend.chat(&request()).await.unwrap();
    assert_eq!(reply.text, "a) RAP ...");
    assert_eq!(
        (reply.usage.prompt_tokens, reply.usage.completion_tokens),
        (42, 7)
    );
    assert!(!reply.usage_estimated);
    let sent: Value = serde_json::from_slice(&server.received_requests().await.unwrap()[0].body).unwrap();
    assert_eq!(sent["model"], "test-model");
    assert_eq!(sent["temperature"], 0.0);
    assert_eq!(sent["stream"], false);
    assert_eq!(sent["max_tokens"], 512);
    assert_eq!(
        sent["messages"][1],
        json!({"role": "user", "content": "Command: Make tea."})
    );
}

/// A base URL with a query (Azure OpenAI's `?api-version=`): the path goes before it, and
/// the query reaches the server; a secret in it stays out of the error sentences.
#[tokio::test]
async fn a_base_url_query_is_kept_and_kept_out_of_errors() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/openai/deployments/d/chat/completions"))
        .and(query_param("api-version", "2024-10-21"))
        .respond_with(ResponseTemplate::new(200).set_body_json(completion("a) RAP ...")))
        .expect(1)
        .mount(&server)
        .await;
    let base = format!("{}/openai/deployments/d?api-version=2024-10-21", server.uri());
    let backend = OpenAiBackend::new(config(&base, false)).unwrap();
    assert_eq!(backend.chat(&request()).await.unwrap().text, "a) RAP ...");
    // A dead server at a base URL with a key in its query.
    let dead = OpenAiBackend::new(config("http://127.0.0.1:9/v1?api-key=s3cret", false)).unwrap();
    let e = dead.chat(&request()).await.unwrap_err();
    assert!(!e.message.contains("s3cret"), "{}", e.message);
}

#[tokio::test]
async fn streamed_reply_is_assembled_with_usage() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(
            ResponseTemplate::new(200)
                .insert_header("content-type", "text/event-stream")
                .set_body_string(sse(&["a) RAP", "\n[", "]"], true)),
        )
        .mount(&server)
        .await;
    let backend = OpenAiBackend::new(config(&server.uri(), true)).unwrap();
    let reply = backend.chat(&request()).await.unwrap();
    assert_eq!(reply.text, "a) RAP\n[]");
    assert_eq!(
        (reply.usage.prompt_tokens, reply.usage.completion_tokens),
        (30, 3)
    );
    assert_eq!(reply.finish_reason.as_deref(), Some("stop"));
    let sent: Value = serde_json::from_slice(&server.received_requests().await.unwrap()[0].body).unwrap();
    assert_eq!(sent["stream"], true);
    assert_eq!(sent["stream_options"]["include_usage"], true);
}

#[tokio::test]
async fn a_stream_without_usage_is_estimated_and_says_so() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(
            ResponseTemplate::new(200)
                .insert_header("content-type", "text/event-stream")
                .set_body_string(sse(&["twelve chars"], false)),
        )
        .mount(&server)
        .await;
    let reply = OpenAiBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert!(reply.usage_estimated);
    assert_eq!(reply.usage.completion_tokens, 3);
    assert!(reply.usage.prompt_tokens > 0);
}

/// Answers with the given responses in turn, then repeats the last.
struct Sequence {
    n: AtomicUsize,
    responses: Vec<ResponseTemplate>,
}

impl Respond for Sequence {
    fn respond(&self, _: &Request) -> ResponseTemplate {
        let i = self.n.fetch_add(1, Ordering::SeqCst);
        self.responses[i.min(self.responses.len() - 1)].clone()
    }
}

#[tokio::test]
async fn rate_limits_and_server_errors_are_retried() {
    let server = MockServer::start().await;
    let responder = Sequence {
        n: AtomicUsize::new(0),
        responses: vec![
            ResponseTemplate::new(429)
                .insert_header("retry-after", "0")
                .set_body_string("slow down"),
            ResponseTemplate::new(503).set_body_json(json!({"error": {"message": "overloaded"}})),
            ResponseTemplate::new(200).set_body_json(completion("ok")),
        ],
    };
    Mock::given(method("POST"))
        .respond_with(responder)
        .expect(3)
        .mount(&server)
        .await;
    let reply = OpenAiBackend::new(config(&server.uri(), false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert_eq!(reply.text, "ok");
}

#[tokio::test]
async fn retry_after_is_waited_for() {
    let server = MockServer::start().await;
    let responder = Sequence {
        n: AtomicUsize::new(0),
        responses: vec![
            ResponseTemplate::new(429).insert_header("retry-after", "1"),
            ResponseTemplate::new(200).set_body_json(completion("ok")),
        ],
    };
    Mock::given(method("POST"))
        .respond_with(responder)
        .expect(2)
        .mount(&server)
        .await;
    let mut cfg = config(&server.uri(), false);
    cfg.retry.max_delay = Duration::from_secs(5);
    let started = std::time::Instant::now();
    let reply = OpenAiBackend::new(cfg).unwrap().chat(&request()).await.unwrap();
    assert_eq!(reply.text, "ok");
    // Backoff alone would wait 10 ms; the server asked for a second.
    assert!(
        started.elapsed() >= Duration::from_millis(950),
        "{:?}",
        started.elapsed()
    );
}

#[tokio::test]
async fn a_retry_after_beyond_the_cap_fails_at_once_and_says_so() {
    for value in ["1e20", "3600", "Fri, 31 Dec 9999 23:59:59 GMT"] {
        let server = MockServer::start().await;
        Mock::given(method("POST"))
            .respond_with(ResponseTemplate::new(429).insert_header("retry-after", value))
            .expect(1)
            .mount(&server)
            .await;
        let err = OpenAiBackend::new(config(&server.uri(), false))
            .unwrap()
            .chat(&request())
            .await
            .unwrap_err();
        assert!(
            err.message.contains("the server asks to wait") && err.message.contains("try again later"),
            "{value}: {}",
            err.message
        );
    }
}

#[tokio::test]
async fn a_server_that_keeps_failing_gives_one_clear_error() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(500).set_body_json(json!({"error": {"message": "boom"}})))
        .expect(3)
        .mount(&server)
        .await;
    let err = OpenAiBackend::new(config(&server.uri(), false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert_eq!(err.status, Some(500));
    assert!(err.retryable);
    assert!(err.message.contains("failed (HTTP 500: boom)"), "{}", err.message);
    assert!(err.message.ends_with("gave up after 3 tries."), "{}", err.message);
    assert_eq!(err.message.lines().count(), 1);
}

#[tokio::test]
async fn auth_errors_name_the_variable_and_never_the_key() {
    let server = MockServer::start().await;
    let key = "sk-test-SECRET-123";
    Mock::given(method("POST"))
        .and(header("authorization", format!("Bearer {key}").as_str()))
        .respond_with(
            ResponseTemplate::new(401)
                .set_body_json(json!({"error": {"message": format!("Incorrect API key provided: {key}")}})),
        )
        .with_priority(1)
        .expect(1)
        .mount(&server)
        .await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(401).set_body_json(json!({"error": {"message": "missing key"}})))
        .with_priority(5)
        .mount(&server)
        .await;
    let mut cfg = config(&server.uri(), false);
    cfg.api_key = Some(Secret::new(key));
    cfg.api_key_env = "MY_KEY".into();
    let backend = OpenAiBackend::new(cfg).unwrap();
    let err = backend.chat(&request()).await.unwrap_err();
    assert!(!err.retryable);
    assert!(
        err.message.contains("$MY_KEY") && err.message.contains("HTTP 401"),
        "{}",
        err.message
    );
    assert!(!format!("{err:?}").contains(key), "key leaked: {err:?}");
    assert!(!format!("{backend:?}").contains(key), "key leaked in Debug");

    // Without a key the message says to set one.
    let err = OpenAiBackend::new(config(&server.uri(), false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(
        err.message.contains("no key was sent: set $OPENAI_API_KEY"),
        "{}",
        err.message
    );
}

#[tokio::test]
async fn not_found_points_at_the_model_and_url() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(
            ResponseTemplate::new(404).set_body_json(json!({"error": "model 'test-model' not found"})),
        )
        .mount(&server)
        .await;
    let err = OpenAiBackend::new(config(&server.uri(), false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(err.message.contains("no model 'test-model'"), "{}", err.message);
    assert!(err.message.contains("--model"), "{}", err.message);
    assert!(err.message.contains("not found"), "{}", err.message);
}

#[tokio::test]
async fn garbage_is_an_error_not_a_panic() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_string("<html>502 Bad Gateway</html>"))
        .expect(1)
        .mount(&server)
        .await;
    let err = OpenAiBackend::new(config(&server.uri(), false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(
        err.message.contains("not a chat completion: <html>502"),
        "{}",
        err.message
    );

    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(
            ResponseTemplate::new(200)
                .insert_header("content-type", "text/event-stream")
                .set_body_string("data: {not json\n\n"),
        )
        .mount(&server)
        .await;
    let err = OpenAiBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(err.message.contains("not JSON"), "{}", err.message);
}

#[tokio::test]
async fn a_dead_port_says_no_server_answers() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    // A refused connection on this machine is worth one retry, not the policy's three.
    let cfg = config(&format!("http://127.0.0.1:{port}/v1"), true);
    assert!(cfg.retry.max_retries > 1);
    let err = OpenAiBackend::new(cfg)
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(
        err.message.starts_with(&format!(
            "No OpenAI-compatible server answers at http://127.0.0.1:{port}/v1"
        )),
        "{}",
        err.message
    );
    assert!(err.message.contains("gave up after 2 tries"), "{}", err.message);
}

#[tokio::test]
async fn a_slow_server_times_out() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(
            ResponseTemplate::new(200)
                .set_body_json(completion("late"))
                .set_delay(Duration::from_secs(3)),
        )
        .mount(&server)
        .await;
    let mut cfg = config(&server.uri(), false);
    cfg.timeout = Duration::from_secs(1);
    cfg.retry.max_retries = 0;
    let err = OpenAiBackend::new(cfg)
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(
        err.message.contains("did not answer within 1 s"),
        "{}",
        err.message
    );
}

/// A raw HTTP server: each connection gets the next script entry; `None` drops it at once.
pub(crate) async fn raw_server(script: Vec<Option<String>>) -> (String, Arc<AtomicUsize>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let count = Arc::new(AtomicUsize::new(0));
    let seen = count.clone();
    tokio::spawn(async move {
        for entry in script {
            let Ok((mut sock, _)) = listener.accept().await else {
                return;
            };
            seen.fetch_add(1, Ordering::SeqCst);
            let mut buf = vec![0u8; 65536];
            let _ = sock.read(&mut buf).await;
            if let Some(resp) = entry {
                let _ = sock.write_all(resp.as_bytes()).await;
            }
            drop(sock);
        }
    });
    (format!("http://{addr}/v1"), count)
}

pub(crate) fn http_ok(content_type: &str, body: &str) -> String {
    format!(
        "HTTP/1.1 200 OK\r\ncontent-type: {content_type}\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    )
}

#[tokio::test]
async fn a_dropped_connection_is_retried() {
    let body = completion("after the drop").to_string();
    let (url, count) = raw_server(vec![None, Some(http_ok("application/json", &body))]).await;
    let reply = OpenAiBackend::new(config(&url, false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert_eq!(reply.text, "after the drop");
    assert_eq!(count.load(Ordering::SeqCst), 2);
}

#[tokio::test]
async fn a_stream_cut_midway_is_retried_then_reported() {
    // Headers and one event, then the connection closes without the end of the stream.
    let cut = format!(
        "HTTP/1.1 200 OK\r\ncontent-type: text/event-stream\r\nconnection: close\r\n\r\ndata: {}\n\n",
        json!({"choices": [{"delta": {"content": "a) RAP"}}]})
    );
    let whole = http_ok("text/event-stream", &sse(&["done"], true));
    let (url, count) = raw_server(vec![Some(cut.clone()), Some(whole)]).await;
    let reply = OpenAiBackend::new(config(&url, true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert_eq!(reply.text, "done");
    assert_eq!(count.load(Ordering::SeqCst), 2);

    let (url, _) = raw_server(vec![Some(cut.clone()), Some(cut.clone()), Some(cut)]).await;
    let err = OpenAiBackend::new(config(&url, true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(
        err.message.contains("broke off before the reply was complete"),
        "{}",
        err.message
    );
    assert!(err.retryable);
}

#[tokio::test]
async fn models_are_listed() {
    let server = MockServer::start().await;
    Mock::given(method("GET"))
        .and(path("/v1/models"))
        .respond_with(
            ResponseTemplate::new(200).set_body_json(json!({"data": [{"id": "llama3"}, {"id": "qwen"}]})),
        )
        .mount(&server)
        .await;
    let backend = OpenAiBackend::new(config(&format!("{}/v1", server.uri()), false)).unwrap();
    assert_eq!(backend.list_models().await.unwrap(), vec!["llama3", "qwen"]);
}

// ---- the pure wire functions ---------------------------------------------------

#[test]
fn json_schema_format_becomes_response_format() {
    let mut req = request();
    req.format = ReplyFormat::JsonSchema {
        name: "reply".into(),
        schema: json!({"type": "object"}),
    };
    let body = request_body(&req, "m", false);
    assert_eq!(body["response_format"]["type"], "json_schema");
    assert_eq!(
        body["response_format"]["json_schema"]["schema"],
        json!({"type": "object"})
    );
    assert!(body.get("stream_options").is_none());
    assert!(
        request_body(&request(), "m", false)
            .get("response_format")
            .is_none()
    );
}

/// Frames bytes into events as the live stream does, then feeds them to a collector.
fn collect(chunks: &[&[u8]]) -> SseCollector {
    let mut c = SseCollector::new();
    for d in sse_data_of(chunks).unwrap() {
        c.event(&d);
    }
    c
}

#[test]
fn sse_lines_split_anywhere_are_joined() {
    let body = sse(&["héllo", " wörld"], true);
    // One byte a chunk, splitting multi-byte characters too.
    let chunks: Vec<&[u8]> = body.as_bytes().chunks(1).collect();
    let r = collect(&chunks).finish("prompt").unwrap();
    assert_eq!(r.text, "héllo wörld");
    assert_eq!(r.usage.completion_tokens, 3);

    let c = collect(&[
        b": keep-alive\n\nevent: message\ndata: {\"error\": {\"message\": \"context too long\"}}\n\n",
    ]);
    assert!(!c.error_is_transient(), "a request error is not retried");
    assert_eq!(c.finish("p").unwrap_err(), "context too long");
    assert_eq!(
        SseCollector::new().finish("p").unwrap_err(),
        "the stream held no events"
    );
    let c = collect(&[b"data: {\"error\": {\"message\": \"busy\", \"type\": \"server_error\"}}\n\n"]);
    assert!(
        c.error_is_transient(),
        "a server error inside the stream is retried"
    );
}

#[test]
fn an_event_with_several_data_lines_is_joined() {
    // The SSE spec joins the data lines of one event with line breaks; a JSON chunk
    // pretty-printed over several lines is one event, and CRLF line ends are accepted.
    let body = "data: {\"choices\": [{\"delta\":\r\ndata:   {\"content\": \"a\"}}]}\r\n\r\n\
                id: 7\nevent: chunk\ndata: {\"choices\": [{\"delta\": {\"content\": \"b\"},\ndata: \"finish_reason\": \"stop\"}]}\n\n\
                data: [DONE]\n\n";
    let r = collect(&[body.as_bytes()]).finish("p").unwrap();
    assert_eq!(r.text, "ab");
    assert_eq!(r.finish_reason.as_deref(), Some("stop"));
    // A last event without its blank line still counts, as at the end of a stream.
    let r =
        collect(&[b"data: {\"choices\": [{\"delta\": {\"content\": \"c\"}, \"finish_reason\": \"stop\"}]}"])
            .finish("p")
            .unwrap();
    assert_eq!(r.text, "c");
}

#[test]
fn lenient_completions_and_errors() {
    // Content as a list of parts; no usage.
    let body = json!({"choices": [{"message": {"content": [{"type": "text", "text": "a"}, {"type": "text", "text": "b"}]}}]});
    let r = parse_completion(&body.to_string(), "abcdabcd").unwrap();
    assert_eq!(r.text, "ab");
    assert!(r.usage_estimated);
    assert_eq!(r.usage.prompt_tokens, 2);
    assert!(parse_completion("{}", "").is_err());
    assert!(parse_completion("[1]", "").is_err());
    assert_eq!(error_message(r#"{"error":{"message":"bad"}}"#), "bad");
    assert_eq!(error_message(r#"{"error":"plain"}"#), "plain");
    assert_eq!(error_message(r#"{"detail":"fastapi style"}"#), "fastapi style");
    assert_eq!(error_message("  not json  "), "not json");
    assert_eq!(
        parse_model_list(r#"{"models":[{"name":"llama3:8b"}]}"#),
        vec!["llama3:8b"]
    );
    assert!(parse_model_list("nope").is_empty());
}

#[test]
fn retry_after_and_backoff() {
    assert_eq!(parse_retry_after("3"), Some(Duration::from_secs(3)));
    assert_eq!(parse_retry_after("0.5"), Some(Duration::from_millis(500)));
    // Values too large for a Duration wait "forever", never panic.
    assert_eq!(parse_retry_after("1e20"), Some(Duration::MAX));
    assert_eq!(parse_retry_after("18446744073709551616"), Some(Duration::MAX));
    assert_eq!(parse_retry_after("inf"), Some(Duration::MAX));
    assert_eq!(parse_retry_after("NaN"), None);
    assert_eq!(parse_retry_after("-3"), None);
    assert_eq!(parse_retry_after("soon"), None);
    // The HTTP-date form: the wait until then, none for a date gone by.
    let at = httpdate::parse_http_date("Wed, 21 Oct 2015 07:28:00 GMT").unwrap();
    assert_eq!(
        retry_after_at("Wed, 21 Oct 2015 07:28:00 GMT", at - Duration::from_secs(5)),
        Some(Duration::from_secs(5))
    );
    assert_eq!(
        parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT"),
        Some(Duration::ZERO)
    );
    let p = RetryPolicy {
        max_retries: 5,
        base_delay: Duration::from_millis(100),
        max_delay: Duration::from_secs(1),
    };
    assert_eq!(p.delay(0, None), Duration::from_millis(100));
    assert_eq!(p.delay(2, None), Duration::from_millis(400));
    assert_eq!(p.delay(9, None), Duration::from_secs(1));
    assert_eq!(
        p.delay(0, Some(Duration::from_secs(60))),
        Duration::from_secs(1),
        "Retry-After is capped"
    );
}

/// Answers after a delay and counts what it was sent.
struct Counted(Arc<AtomicUsize>, u16, Duration);

impl Respond for Counted {
    fn respond(&self, _: &Request) -> ResponseTemplate {
        self.0.fetch_add(1, Ordering::SeqCst);
        let r = ResponseTemplate::new(self.1).set_delay(self.2);
        if self.1 == 200 {
            r.set_body_json(completion("ok"))
        } else {
            r.set_body_string("{\"error\": {\"message\": \"down\"}}")
        }
    }
}

async fn counted_server(status: u16, delay_ms: u64) -> (MockServer, Arc<AtomicUsize>) {
    let server = MockServer::start().await;
    let n = Arc::new(AtomicUsize::new(0));
    Mock::given(method("POST"))
        .respond_with(Counted(n.clone(), status, Duration::from_millis(delay_ms)))
        .mount(&server)
        .await;
    (server, n)
}

fn pool_of(servers: &[&MockServer]) -> rap_backends::Pool {
    rap_backends::Pool::new(
        servers
            .iter()
            .map(|s| {
                Box::new(OpenAiBackend::new(config(&format!("{}/v1", s.uri()), false)).unwrap())
                    as Box<dyn Model>
            })
            .collect(),
    )
}

#[tokio::test]
async fn a_pool_spreads_requests_and_fails_over() {
    // Two live servers: concurrent requests go to both.
    let (a, na) = counted_server(200, 100).await;
    let (b, nb) = counted_server(200, 100).await;
    let pool = Arc::new(pool_of(&[&a, &b]));
    let req = request();
    let replies = futures_join(&pool, &req, 8).await;
    assert!(replies.iter().all(|r| r.as_ref().is_ok_and(|r| r.text == "ok")));
    let (ca, cb) = (na.load(Ordering::SeqCst), nb.load(Ordering::SeqCst));
    assert_eq!(ca + cb, 8);
    assert!(ca >= 3 && cb >= 3, "least loaded first: {ca} and {cb}");
    assert_eq!(
        pool.results_key(),
        pool_of(&[&b, &a]).results_key(),
        "the order does not matter"
    );

    // One server down (503): the request moves on, and the next ones skip it.
    let (down, ndown) = counted_server(503, 0).await;
    let (up, nup) = counted_server(200, 0).await;
    let pool = pool_of(&[&down, &up]);
    assert_eq!(pool.chat(&req).await.unwrap().text, "ok");
    let tried = ndown.load(Ordering::SeqCst);
    assert_eq!(tried, 3, "the down server had its own retries first");
    for _ in 0..3 {
        assert_eq!(pool.chat(&req).await.unwrap().text, "ok");
    }
    assert_eq!(ndown.load(Ordering::SeqCst), tried, "a failed server rests");
    assert_eq!(nup.load(Ordering::SeqCst), 4);

    // A fault of the request itself (401) is not tried elsewhere.
    let (denied, _) = counted_server(401, 0).await;
    let (spare, nspare) = counted_server(200, 0).await;
    let e = pool_of(&[&denied, &spare]).chat(&req).await.unwrap_err();
    assert_eq!(e.status, Some(401), "{}", e.message);
    assert_eq!(nspare.load(Ordering::SeqCst), 0);

    // All down: one error that says so.
    let (d2, _) = counted_server(503, 0).await;
    let e = pool_of(&[&down, &d2]).chat(&req).await.unwrap_err();
    assert!(
        e.message.starts_with("Every one of the 2 servers failed"),
        "{}",
        e.message
    );
    assert!(e.retryable);
}

/// `n` requests at once, each its own task.
async fn futures_join(
    pool: &Arc<rap_backends::Pool>,
    req: &ChatRequest,
    n: usize,
) -> Vec<Result<rap_core::ChatResponse, rap_core::ModelError>> {
    let mut set = tokio::task::JoinSet::new();
    for _ in 0..n {
        let (pool, req) = (pool.clone(), req.clone());
        set.spawn(async move { pool.chat(&req).await });
    }
    set.join_all().await
}

#[tokio::test]
async fn streamed_pieces_reach_the_caller_as_they_come() {
    for stream in [true, false] {
        let server = MockServer::start().await;
        let body = if stream {
            ResponseTemplate::new(200)
                .set_body_raw(sse(&["Hel", "lo, ", "wor", "ld"], true), "text/event-stream")
        } else {
            ResponseTemplate::new(200).set_body_json(completion("Hello, world"))
        };
        Mock::given(method("POST"))
            .respond_with(body)
            .mount(&server)
            .await;
        let backend = OpenAiBackend::new(config(&format!("{}/v1", server.uri()), stream)).unwrap();
        let pieces = std::sync::Mutex::new(Vec::<String>::new());
        let reply = backend
            .chat_streaming(&request(), &|p| pieces.lock().unwrap().push(p.to_string()))
            .await
            .unwrap();
        let pieces = pieces.into_inner().unwrap();
        assert_eq!(reply.text, "Hello, world");
        assert_eq!(pieces.concat(), reply.text, "{pieces:?}");
        if stream {
            assert_eq!(pieces, ["Hel", "lo, ", "wor", "ld"], "one piece an event");
        } else {
            assert_eq!(pieces.len(), 1, "a whole reply comes once");
        }
    }
}

#[tokio::test]
async fn credentials_in_the_base_url_never_show() {
    // A dead server at a URL with a user, a password and a key in its query.
    let dead = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap()
    };
    let base = format!("http://alice:pa55word@{dead}/v1");
    let backend = OpenAiBackend::new(config(&base, false)).unwrap();
    let described = backend.describe();
    assert!(
        !described.contains("pa55word") && described.contains("***@"),
        "{described}"
    );
    let err = backend.chat(&request()).await.unwrap_err();
    assert!(!err.message.contains("pa55word"), "{}", err.message);
    assert!(
        err.message.contains(&dead.to_string()),
        "it still says where: {}",
        err.message
    );
}
