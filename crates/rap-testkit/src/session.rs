//! A session driven step by step: what a test expects it to want next.

use rap_core::{Action, Ask, ChatRequest, Outcome, Session};

/// The model call the session wants next; panics with what it wants instead.
pub fn expect_call(s: &Session) -> ChatRequest {
    match s.next_action() {
        Action::CallModel(r) => r,
        other => panic!("expected a model call, got {other:?}"),
    }
}

/// The questions the session wants answered next; panics with what it wants instead.
pub fn expect_ask(s: &Session) -> Ask {
    match s.next_action() {
        Action::AskPerson(a) => a,
        other => panic!("expected questions, got {other:?}"),
    }
}

/// How the session ended; panics with what it wants instead.
pub fn expect_done(s: &Session) -> Outcome {
    match s.next_action() {
        Action::Done(o) => *o,
        other => panic!("expected the end, got {other:?}"),
    }
}
