//! The test doubles every test binary and benchmark of rap uses, written once: models
//! that reply from a script ([`model`]), fake OpenAI-compatible and Anthropic servers on
//! 127.0.0.1 ([`server`]), a rosbridge peer ([`rosbridge`]), the recorded replies of a capable model replayed
//! ([`replies`]), the steps of a session as a test drives it ([`session`]) and the
//! folders a test works in ([`files`]). A dev-dependency only: nothing here ships.

#![warn(missing_docs)]

pub mod files;
pub mod model;
pub mod replies;
pub mod rosbridge;
pub mod server;
pub mod session;

pub use model::{Calibrated, Responding, Scripted, reply};
