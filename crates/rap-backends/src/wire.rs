//! What the wire formats and the HTTP layer share: error text from error bodies, and
//! server-sent-event framing. Below both `http` and the format modules, so that neither
//! imports the other.

use bytes::Bytes;
use eventsource_stream::{EventStreamError, Eventsource};
use futures_util::{Stream, StreamExt};
use serde_json::Value;

/// The error message in an error body: `{"error": {"message": ...}}`, `{"error": "..."}`,
/// `{"message": ...}` or `{"detail": ...}`, else the start of the body.
pub fn error_message(body: &str) -> String {
    let from_json = serde_json::from_str::<Value>(body).ok().and_then(|v| {
        let e = v.get("error").unwrap_or(&v);
        e.get("message")
            .or_else(|| e.get("detail"))
            .and_then(Value::as_str)
            .map(str::to_string)
            .or_else(|| e.as_str().map(str::to_string))
    });
    let text = from_json.unwrap_or_else(|| body.trim().to_string());
    truncate(&text, 200)
}

/// Whether an error object sent inside a reply or a stream (`{"type": "overloaded_error"}`,
/// `{"error": {"code": "server_error"}}`) says the server is busy or failed, so that a
/// retry may help.
pub fn error_is_transient(error: &Value) -> bool {
    let e = error.get("error").unwrap_or(error);
    let words = ["type", "code", "status"]
        .iter()
        .filter_map(|k| e.get(*k))
        .map(|v| {
            v.as_str()
                .map_or_else(|| v.to_string(), str::to_string)
                .to_lowercase()
        })
        .collect::<Vec<_>>()
        .join(" ");
    let message = e
        .get("message")
        .and_then(Value::as_str)
        .unwrap_or_default()
        .to_lowercase();
    [
        "overloaded",
        "server_error",
        "api_error",
        "rate_limit",
        "timeout",
        "unavailable",
        "529",
        "503",
        "500",
        "502",
    ]
    .iter()
    .any(|w| words.contains(w))
        || message.contains("overloaded")
}

/// The first `n` characters of `s`, with an ellipsis when cut.
pub fn truncate(s: &str, n: usize) -> String {
    let s = s.trim();
    if s.chars().count() > n {
        format!("{}…", s.chars().take(n).collect::<String>())
    } else {
        s.to_string()
    }
}

/// One item of a server-sent-event stream: an event's data (its `data:` lines joined with
/// line breaks, as the SSE spec says), or why the stream could not be read.
pub type SseItem<E> = Result<String, SseError<E>>;

/// Why an event stream could not be read.
#[derive(Debug)]
pub enum SseError<E> {
    /// The connection failed.
    Transport(E),
    /// The bytes are not an event stream (bad UTF-8, bad framing).
    Format(String),
}

/// Frames a byte stream into events with `eventsource-stream` (any chunking; comments,
/// `event:`, `id:` and `retry:` lines handled), keeping each event's data. A last event
/// without its closing blank line still counts, as the spec's end of stream says
/// (`eventsource-stream` dispatches an event only at its blank line, so one is added).
pub fn sse_data<S, E>(bytes: S) -> impl Stream<Item = SseItem<E>>
where
    S: Stream<Item = Result<Bytes, E>> + Unpin,
    E: std::error::Error,
{
    let closed = bytes.chain(futures_util::stream::iter([Ok(Bytes::from_static(b"\n\n"))]));
    closed.eventsource().map(|item| match item {
        Ok(event) => Ok(event.data),
        Err(EventStreamError::Transport(e)) => Err(SseError::Transport(e)),
        Err(EventStreamError::Utf8(e)) => Err(SseError::Format(format!("the stream is not UTF-8: {e}"))),
        Err(EventStreamError::Parser(e)) => Err(SseError::Format(format!(
            "the stream is not server-sent events: {e}"
        ))),
    })
}

/// The event data in a whole body or in chunks already received (a server that streams
/// without saying so, or a test): the same framing as [`sse_data`], run to its end.
pub fn sse_data_of(chunks: &[&[u8]]) -> Result<Vec<String>, String> {
    let owned: Vec<Bytes> = chunks.iter().map(|c| Bytes::copy_from_slice(c)).collect();
    let stream = futures_util::stream::iter(owned.into_iter().map(Ok::<_, std::io::Error>));
    pollster::block_on(sse_data(stream).collect::<Vec<_>>())
        .into_iter()
        .map(|item| match item {
            Ok(data) => Ok(data),
            Err(SseError::Transport(e)) => Err(e.to_string()),
            Err(SseError::Format(m)) => Err(m),
        })
        .collect()
}
