//! The core's own cost per session: a two-round session (plan, three questions answered
//! by the scenario person, final plan) with an instant fake model, so that only prompt
//! building, reply parsing and the loop are timed.
//!
//! Then the reply parser on hostile replies of growing length (100 000 `{` and more), to
//! show that its time grows linearly.
//!
//! `cargo bench -p rap-core --bench session`

use rap_core::{
    BoxFuture, ChatRequest, ChatResponse, Event, Model, ModelError, Scenario, Session, SessionConfig,
    TextSink, Usage, drive,
};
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
            read("tests/corpus/paper_round1.txt"),
            read("tests/corpus/paper_final.txt"),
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
    parse_scaling();
    check_cost();
}

/// The world check's time per plan, on the real replies of a capable model (22-56 steps):
/// it runs on every plan of every session.
fn check_cost() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(dir.join("../../../shared/data/replies/capable-model-replies.jsonl"))
        .unwrap_or_default();
    let plans: Vec<rap_core::Plan> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| rap_core::parse_reply(v["reply"].as_str()?).plan)
        .collect();
    let steps: usize = plans.iter().map(|p| p.steps.len()).sum();
    let vocab = rap_core::check::Vocabulary::default();
    let n = 2000;
    let mut best = f64::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..n {
            for p in &plans {
                std::hint::black_box(rap_core::check::check(p, &vocab, Default::default()));
            }
        }
        best = best.min(t.elapsed().as_secs_f64() / (n * plans.len()) as f64);
    }
    println!(
        "check: {:.1} µs per plan ({} real plans, {:.0} steps on average; best of 5 x {n})",
        best * 1e6,
        plans.len(),
        steps as f64 / plans.len().max(1) as f64
    );
    // The safety rules run beside the check on every plan: their cost in the same run.
    let cfg = rap_core::safety::SafetyConfig::default();
    let mut best_safety = f64::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..n {
            for p in &plans {
                std::hint::black_box(rap_core::safety::safety_check(p, &cfg));
            }
        }
        best_safety = best_safety.min(t.elapsed().as_secs_f64() / (n * plans.len()) as f64);
    }
    println!(
        "safety: {:.1} µs per plan (the same plans; {:.2} x the check's time)",
        best_safety * 1e6,
        best_safety / best
    );
}

/// Makes a hostile reply of about n bytes.
type Maker = fn(usize) -> String;

/// Time to parse hostile replies of n and 2n bytes; a ratio near 2 is linear.
fn parse_scaling() {
    let shapes: [(&str, Maker); 4] = [
        ("{ x n", |n| "{".repeat(n)),
        ("[ x n", |n| "[".repeat(n)),
        ("\"{ x n", |n| "\"{".repeat(n / 2)),
        ("[{\"ACTION\": x n", |n| "[{\"ACTION\": ".repeat(n / 12)),
    ];
    for (name, make) in shapes {
        let time = |n: usize| {
            let text = make(n);
            let mut best = f64::MAX;
            for _ in 0..3 {
                let t = Instant::now();
                std::hint::black_box(rap_core::parse_reply(&text));
                best = best.min(t.elapsed().as_secs_f64());
            }
            best
        };
        let (a, b) = (time(100_000), time(200_000));
        println!(
            "parse: {name:<18} 100 kB {:>7.1} ms, 200 kB {:>7.1} ms, ratio {:.2}",
            a * 1e3,
            b * 1e3,
            b / a
        );
    }
}
