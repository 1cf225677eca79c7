//! The prompt cache of the embedded model: the README's first session (scrambled-egg,
//! paper strategy, the scenario's simulated person, at most two rounds) with
//! `--prompt-cache off`, then on from cold, then on again in the same process (warm: the
//! kept context holds the first session), then on in a new backend that starts from the
//! system prompt's state file the cold one saved (as a second `rap plan` does), and once
//! more so with a person who reads the questions for longer than the model takes to
//! settle its reply (a second `rap plan` at a terminal), in one run. Per model request it
//! prints the prompt tokens, those the kept context lacked (new), those decoded, the time to the first generated
//! token, the wall time, and (last mode) what the settle after it decoded while the
//! person read; the replies, and the logits each began from, must be the same in every
//! mode.
//!
//! `cargo bench -p rap-local --bench prompt_cache [-- --gguf FILE --threads N --flash-attn on]`

use rap_core::{Action, Session, SessionConfig};
use rap_eval::Scenario;
use rap_local::{GenerationStats, LocalBackend, LocalConfig, Settle, default_model_path};

/// One model request of a session: its stats, its reply, and the settle after it (when
/// the person waited for it).
type Request = (GenerationStats, String, Option<Settle>);

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// One session to the end: every model request. A person who `reads` answers once the
/// model has settled its reply.
fn session(model: &LocalBackend, scenario: &Scenario, reads: bool) -> Vec<Request> {
    let person = scenario.person();
    let cfg = SessionConfig {
        budget: rap_core::Budget {
            max_rounds: 2,
            ..rap_core::Budget::default()
        },
        check: true,
        ..SessionConfig::new(scenario.command.clone())
    };
    let (mut s, _) = Session::new(cfg);
    let mut out = Vec::new();
    loop {
        match s.next_action() {
            Action::CallModel(req) => match model.generate_with_stats(&req) {
                Ok((reply, stats)) => {
                    let settle = reads.then(|| model.settled().expect("the model runs"));
                    out.push((stats, reply.text.clone(), settle));
                    s.on_model_reply(reply);
                }
                Err(e) => {
                    eprintln!("error: {}", e.message);
                    std::process::exit(1);
                }
            },
            Action::AskPerson(ask) => {
                let answers = ask.questions.iter().map(|q| person.answer_one(&q.text)).collect();
                s.on_answers(answers);
            }
            Action::Done(_) => return out,
        }
    }
}

fn main() {
    let path = arg("--gguf").map(Into::into).unwrap_or_else(default_model_path);
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/scenarios/scrambled-egg.toml"
    ))
    .expect("the shared scenarios");
    let scenario = Scenario::from_toml(&text).expect("a valid scenario");
    let state_dir = std::env::temp_dir().join(format!("rap-bench-state-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&state_dir);
    let load = |cache: bool| {
        let mut cfg = LocalConfig::new(&path);
        cfg.state_dir = Some(state_dir.clone());
        if let Some(t) = arg("--threads").and_then(|t| t.parse().ok()) {
            cfg.threads = t;
        }
        cfg.prompt_cache = cache;
        cfg.flash_attention = arg("--flash-attn").as_deref() == Some("on");
        LocalBackend::load(cfg).unwrap_or_else(|e| {
            eprintln!("error: {}", e.message);
            std::process::exit(1);
        })
    };
    let off = session(&load(false), &scenario, false);
    let on_model = load(true);
    let cold = session(&on_model, &scenario, false);
    let warm = session(&on_model, &scenario, false);
    // Gone, as the first `rap plan` would be, before the next starts: else its thread
    // settles its last reply while the next one works.
    drop(on_model);
    let fresh = session(&load(true), &scenario, false);
    let reading = session(&load(true), &scenario, true);
    let _ = std::fs::remove_dir_all(&state_dir);
    println!("model: {}", path.display());
    println!(
        "| mode | request | prompt tokens | new | decoded | first token s | wall s | settled after, tokens in s |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let modes = [
        ("off", &off),
        ("on, cold", &cold),
        ("on, warm", &warm),
        ("on, new process", &fresh),
        ("on, new process, the person reads", &reading),
    ];
    for (mode, runs) in modes {
        for (i, (st, _, settle)) in runs.iter().enumerate() {
            println!(
                "| {mode} | {} | {} | {} | {} | {:.2} | {:.2} | {} |",
                i + 1,
                st.prompt_tokens,
                st.new_tokens,
                st.decoded_tokens,
                st.time_to_first_token.as_secs_f64(),
                st.total.as_secs_f64(),
                settle.map_or("".into(), |s| format!(
                    "{} in {:.2}",
                    s.tokens,
                    s.time.as_secs_f64()
                ))
            );
        }
    }
    let per = |runs: &[Request]| {
        runs.iter().map(|r| r.0.total.as_secs_f64()).sum::<f64>() / runs.len().max(1) as f64
    };
    print!("\nwall per request: off {:.2} s", per(&off));
    for (mode, runs) in &modes[1..] {
        print!(", {mode} {:.2} s ({:.2} ×)", per(runs), per(runs) / per(&off));
    }
    println!();
    let mut same = true;
    for (mode, runs) in &modes[1..] {
        for (i, (a, b)) in off.iter().zip(runs.iter()).enumerate() {
            if a.1 != b.1 || a.0.logits_fingerprint != b.0.logits_fingerprint {
                println!(
                    "request {}: the replies or their logits differ (off / {mode})",
                    i + 1
                );
                same = false;
            }
        }
        same &= off.len() == runs.len();
    }
    println!(
        "replies and logits the same with the cache off and on: {}",
        if same { "yes" } else { "NO" }
    );
}
