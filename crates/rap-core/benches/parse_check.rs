//! The reply parser on hostile replies of growing length (100 000 `{` and more), to show
//! that its time grows linearly; then the world check's and the safety rules' cost per
//! plan on the real plans of a capable model.
//!
//! `cargo bench -p rap-core --bench parse_check`

use std::time::Instant;

fn main() {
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
