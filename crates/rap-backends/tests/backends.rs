//! The backends against fake servers on 127.0.0.1, and their pure wire functions.

#[path = "backends/anthropic.rs"]
mod anthropic;
#[path = "backends/openai.rs"]
mod openai;
