//! rap and ROS over rosbridge's v2 WebSocket protocol, with no ROS install: publish an
//! approved plan (`rap plan --publish`), or run a bridge that takes commands and answers
//! from topics (`rap ros`).
//!
//! - [`protocol`]: the JSON `op` messages, as pure functions.
//! - [`link`]: the WebSocket, reconnecting with backoff and losing nothing.
//! - [`bridge`]: `rap ros`.

#![warn(missing_docs)]

pub mod bridge;
pub mod link;
pub mod protocol;

pub use bridge::{BridgeConfig, Topics};
pub use link::{Link, publish_once};

/// Checks a rosbridge address: `ws://` or `wss://` with a host; the error is one sentence
/// that says what to write instead.
pub fn check_url(url: &str) -> Result<(), String> {
    let rest = url
        .strip_prefix("ws://")
        .or_else(|| url.strip_prefix("wss://"))
        .ok_or_else(|| format!("{url:?} is not a rosbridge address: use ws://HOST:9090."))?;
    if rest.trim_matches('/').is_empty() {
        return Err(format!("{url:?} names no host: use ws://HOST:9090."));
    }
    Ok(())
}
