//! The core's own cost per session: a two-round session (plan, three questions answered
//! by the scenario person, final plan) with an instant fake model, so that only prompt
//! building, reply parsing, the loop and the simulated person are timed. (The parser's
//! scaling and the check's cost per plan: `cargo bench -p rap-core --bench parse_check`.)
//!
//! `cargo bench -p rap-eval --bench session`

use rap_core::{
    BoxFuture, ChatRequest, ChatResponse, Event, Model, ModelError, Session, SessionConfig, TextSink, Usage,
    drive,
};
use rap_eval::Scenario;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

struct Instant2 {
    replies: [String; 2],
    n: AtomicUsize,
}

impl Model for Instant2 {
    fn describe(&self) -> String {
        "instant".into()
    }
    fn supports_json_schema(&self) -> bool {
        false
    }
    fn chat_streaming<'a>(
        &'a self,
        _: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        let i = self.n.fetch_add(1, Ordering::Relaxed) % 2;
        let text = self.replies[i].clone();
        Box::pin(async move {
            on_text(&text);
            Ok(ChatResponse {
                text,
                usage: Usage::default(),
                usage_estimated: false,
                finish_reason: None,
                top_logprobs: Vec::new(),
            })
        })
    }
}

use pollster::block_on;

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |p: &str| std::fs::read_to_string(dir.join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    let scenario = Scenario::from_toml(&read("../../../shared/scenarios/scrambled-egg.toml")).unwrap();
    let model = Instant2 {
        replies: [
            read("../rap-core/tests/corpus/paper_round1.txt"),
            read("../rap-core/tests/corpus/paper_final.txt"),
        ],
        n: AtomicUsize::new(0),
    };
    // `fresh`: the simulated person is built (its patterns compiled) per session, as
    // `rap run` does; otherwise it is built once and cloned.
    let built = scenario.person();
    let one = |fresh: bool| {
        let (mut session, _) = Session::new(SessionConfig::new(scenario.command.clone()));
        let mut person = if fresh { scenario.person() } else { built.clone() };
        let mut events = 0usize;
        let out = block_on(drive(&mut session, &model, &mut person, &mut |_: &Event| {
            events += 1
        }));
        assert_eq!(out.rounds, 2);
        events
    };
    for fresh in [false, true] {
        for _ in 0..200 {
            one(fresh);
        }
        let n = 2000;
        let mut best = f64::MAX;
        for _ in 0..5 {
            let t = Instant::now();
            for _ in 0..n {
                one(fresh);
            }
            best = best.min(t.elapsed().as_secs_f64() / n as f64);
        }
        let what = if fresh {
            "person built per session"
        } else {
            "person built once"
        };
        println!(
            "core: {:.1} µs per two-round session, {what} (best of 5 x {n})",
            best * 1e6
        );
    }
}
