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
