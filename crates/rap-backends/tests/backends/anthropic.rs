//! Anthropic's Messages API against a fake server: request shape, streamed events with
//! usage, structured output, errors and retries.

use rap_backends::anthropic::{EventCollector, parse_message, request_body, strict_schema};
use rap_backends::http::{RetryPolicy, Secret};
use rap_backends::{AnthropicBackend, AnthropicConfig};
use rap_core::{ChatMessage, ChatRequest, Model, ReplyFormat, Role};
use serde_json::{Value, json};
use std::time::Duration;
use wiremock::matchers::{header, method, path};
use wiremock::{Mock, MockServer, ResponseTemplate};

fn request() -> ChatRequest {
    ChatRequest {
        messages: vec![
            ChatMessage::new(Role::System, "You plan."),
            ChatMessage::new(Role::User, "Command: Make tea."),
            ChatMessage::new(Role::Assistant, "a) RAP ..."),
            ChatMessage::new(Role::User, "MASTER answers: green tea."),
            ChatMessage::new(Role::User, "Please revise."),
        ],
        temperature: 0.0,
        max_tokens: None,
        format: ReplyFormat::Text,
        top_logprobs: None,
    }
}

fn config(base: &str, stream: bool) -> AnthropicConfig {
    let mut cfg = AnthropicConfig::new("claude-test");
    cfg.base_url = base.to_string();
    cfg.stream = stream;
    cfg.api_key = Some(Secret::new("sk-ant-test"));
    cfg.timeout = Duration::from_secs(5);
    cfg.retry = RetryPolicy {
        max_retries: 2,
        base_delay: Duration::from_millis(10),
        max_delay: Duration::from_millis(50),
    };
    cfg
}

fn events(text_parts: &[&str]) -> String {
    let mut body = String::new();
    let mut ev = |name: &str, data: Value| body.push_str(&format!("event: {name}\ndata: {data}\n\n"));
    ev(
        "message_start",
        json!({"type": "message_start", "message": {"id": "m", "usage": {"input_tokens": 321, "output_tokens": 1}}}),
    );
    ev(
        "content_block_start",
        json!({"type": "content_block_start", "index": 0, "content_block": {"type": "text", "text": ""}}),
    );
    ev("ping", json!({"type": "ping"}));
    for p in text_parts {
        ev(
            "content_block_delta",
            json!({"type": "content_block_delta", "index": 0, "delta": {"type": "text_delta", "text": p}}),
        );
    }
    ev(
        "content_block_stop",
        json!({"type": "content_block_stop", "index": 0}),
    );
    ev(
        "message_delta",
        json!({"type": "message_delta", "delta": {"stop_reason": "end_turn"}, "usage": {"output_tokens": 17}}),
    );
    ev("message_stop", json!({"type": "message_stop"}));
    body
}

#[tokio::test]
async fn streamed_messages_are_assembled_with_usage() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .and(path("/v1/messages"))
        .and(header("x-api-key", "sk-ant-test"))
        .and(header("anthropic-version", "2023-06-01"))
        .respond_with(
            ResponseTemplate::new(200).set_body_raw(events(&["a) RAP", "\n[]"]), "text/event-stream"),
        )
        .expect(1)
        .mount(&server)
        .await;
    let pieces = std::sync::Mutex::new(Vec::<String>::new());
    let reply = AnthropicBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat_streaming(&request(), &|p| pieces.lock().unwrap().push(p.to_string()))
        .await
        .unwrap();
    assert_eq!(reply.text, "a) RAP\n[]");
    assert_eq!(
        pieces.into_inner().unwrap(),
        ["a) RAP", "\n[]"],
        "one piece a text delta"
    );
    assert_eq!(
        (reply.usage.prompt_tokens, reply.usage.completion_tokens),
        (321, 17)
    );
    assert_eq!(reply.finish_reason.as_deref(), Some("end_turn"));
    let sent: Value = serde_json::from_slice(&server.received_requests().await.unwrap()[0].body).unwrap();
    assert_eq!(sent["system"], "You plan.");
    assert_eq!(sent["max_tokens"], 4096);
    assert_eq!(sent["stream"], true);
    // Turns alternate: the two user messages at the end are merged.
    let msgs = sent["messages"].as_array().unwrap();
    assert_eq!(msgs.len(), 3);
    assert_eq!(msgs[2]["content"], "MASTER answers: green tea.\n\nPlease revise.");
}

#[tokio::test]
async fn whole_messages_and_overload_retries() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(529).set_body_json(
            json!({"type": "error", "error": {"type": "overloaded_error", "message": "Overloaded"}}),
        ))
        .up_to_n_times(1)
        .with_priority(1)
        .mount(&server)
        .await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_json(json!({
            "content": [{"type": "text", "text": "hello"}],
            "usage": {"input_tokens": 10, "output_tokens": 2},
            "stop_reason": "end_turn"
        })))
        .with_priority(2)
        .mount(&server)
        .await;
    let reply = AnthropicBackend::new(config(&format!("{}/v1", server.uri()), false))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert_eq!(reply.text, "hello");
    assert_eq!(reply.usage.prompt_tokens, 10);
    assert_eq!(
        server.received_requests().await.unwrap().len(),
        2,
        "the 529 was retried"
    );
}

#[tokio::test]
async fn an_overload_inside_the_stream_is_retried() {
    let overloaded = "event: error\ndata: {\"type\": \"error\", \"error\": {\"type\": \"overloaded_error\", \"message\": \"Overloaded\"}}\n\n";
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_raw(overloaded, "text/event-stream"))
        .up_to_n_times(1)
        .with_priority(1)
        .mount(&server)
        .await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_raw(events(&["fine"]), "text/event-stream"))
        .with_priority(2)
        .mount(&server)
        .await;
    let reply = AnthropicBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert_eq!(reply.text, "fine");
    assert_eq!(server.received_requests().await.unwrap().len(), 2);

    // Overloaded every time: one clear, retryable error after the retries.
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_raw(overloaded, "text/event-stream"))
        .expect(3)
        .mount(&server)
        .await;
    let err = AnthropicBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(err.retryable);
    assert!(
        err.message.contains("Overloaded") && err.message.contains("gave up after 3 tries"),
        "{}",
        err.message
    );
}

#[tokio::test]
async fn a_stream_that_drops_before_its_first_event_is_retried() {
    let headers_only =
        "HTTP/1.1 200 OK\r\ncontent-type: text/event-stream\r\nconnection: close\r\n\r\n".to_string();
    let whole = crate::openai::http_ok("text/event-stream", &events(&["after the drop"]));
    let (url, count) = crate::openai::raw_server(vec![Some(headers_only), Some(whole)]).await;
    let reply = AnthropicBackend::new(config(url.trim_end_matches("/v1"), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap();
    assert_eq!(reply.text, "after the drop");
    assert_eq!(count.load(std::sync::atomic::Ordering::SeqCst), 2);
}

#[tokio::test]
async fn errors_are_clear_and_keep_the_key_out() {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(
            ResponseTemplate::new(401)
                .set_body_json(json!({"type": "error", "error": {"type": "authentication_error", "message": "invalid x-api-key sk-ant-test"}})),
        )
        .mount(&server)
        .await;
    let err = AnthropicBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(err.message.starts_with("The Anthropic API at"), "{}", err.message);
    assert!(err.message.contains("$ANTHROPIC_API_KEY"), "{}", err.message);
    assert!(!format!("{err:?}").contains("sk-ant-test"), "{err:?}");

    let server = MockServer::start().await;
    let mut stream = events(&["partial"]);
    stream.truncate(stream.find("event: message_delta").unwrap());
    Mock::given(method("POST"))
        .respond_with(ResponseTemplate::new(200).set_body_raw(stream, "text/event-stream"))
        .mount(&server)
        .await;
    let err = AnthropicBackend::new(config(&server.uri(), true))
        .unwrap()
        .chat(&request())
        .await
        .unwrap_err();
    assert!(err.message.contains("broke off"), "{}", err.message);
    assert_eq!(
        server.received_requests().await.unwrap().len(),
        3,
        "a cut stream is retried"
    );
}

#[test]
fn structured_output_is_requested_with_a_strict_schema() {
    let mut req = request();
    req.format = ReplyFormat::JsonSchema {
        name: "reply".into(),
        schema: rap_core::reply::reply_schema(Default::default()),
    };
    let body = request_body(&req, "m", false);
    let schema = &body["output_config"]["format"]["schema"];
    assert_eq!(body["output_config"]["format"]["type"], "json_schema");
    assert_eq!(schema["additionalProperties"], false);
    let text = schema.to_string();
    assert!(
        !text.contains("maxLength") && !text.contains("maxItems") && !text.contains("minItems"),
        "{text}"
    );
    assert_eq!(
        strict_schema(&json!({"type": "object", "properties": {}})),
        json!({"type": "object", "properties": {}, "additionalProperties": false})
    );
    assert!(
        request_body(&request(), "m", false)
            .get("output_config")
            .is_none()
    );
}

#[test]
fn event_parsing_is_lenient_and_reports_errors() {
    let body = events(&["ä", "ö"]);
    let mut c = EventCollector::new();
    for d in rap_backends::wire::sse_data_of(&body.as_bytes().chunks(1).collect::<Vec<_>>()).unwrap() {
        c.event(&d);
    }
    assert_eq!(c.finish().unwrap().text, "äö");
    let mut c = EventCollector::new();
    c.push(b"event: error\ndata: {\"type\": \"error\", \"error\": {\"type\": \"overloaded_error\", \"message\": \"Overloaded\"}}\n\n");
    assert!(c.error_is_transient());
    assert_eq!(c.finish().unwrap_err(), "Overloaded");
    let mut c = EventCollector::new();
    c.push(b"event: error\ndata: {\"type\": \"error\", \"error\": {\"type\": \"invalid_request_error\", \"message\": \"bad\"}}\n\n");
    assert!(!c.error_is_transient());
    assert!(parse_message("{}").is_err());
    assert!(parse_message("nonsense").is_err());
    assert_eq!(
        parse_message(r#"{"type":"error","error":{"type":"invalid_request_error","message":"bad"}}"#)
            .unwrap_err(),
        "bad"
    );
}
