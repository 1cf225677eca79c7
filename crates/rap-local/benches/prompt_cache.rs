//! The prompt cache of the embedded model: the README's first session (scrambled-egg,
//! paper strategy, the scenario's simulated person, at most two rounds) with
//! `--prompt-cache off`, then on from cold, then on again in the same process (warm: the
//! kept context holds the first session), then on in a new backend that starts from the
//! system prompt's state file the cold one saved (as a second `rap plan` does), in one run. Per model request it prints the
//! prompt tokens, the prompt tokens decoded, the time to the first generated token and the
//! wall time; the replies must be the same in every mode.
//!
//! `cargo bench -p rap-local --bench prompt_cache [-- --gguf FILE --threads N]`

use rap_core::{Action, Scenario, Session, SessionConfig};
use rap_local::{GenerationStats, LocalBackend, LocalConfig, default_model_path};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// One session to the end: the stats and the text of every model request.
fn session(model: &LocalBackend, scenario: &Scenario) -> Vec<(GenerationStats, String)> {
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
                    out.push((stats, reply.text.clone()));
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
        LocalBackend::load(cfg).unwrap_or_else(|e| {
            eprintln!("error: {}", e.message);
            std::process::exit(1);
        })
    };
    let off = session(&load(false), &scenario);
    let on_model = load(true);
    let cold = session(&on_model, &scenario);
    let warm = session(&on_model, &scenario);
    let fresh = session(&load(true), &scenario);
    let _ = std::fs::remove_dir_all(&state_dir);
    println!("model: {}", path.display());
    println!("| mode | request | prompt tokens | decoded | first token s | wall s |");
    println!("|---|---|---|---|---|---|");
    for (mode, runs) in [
        ("off", &off),
        ("on, cold", &cold),
        ("on, warm", &warm),
        ("on, new process", &fresh),
    ] {
        for (i, (st, _)) in runs.iter().enumerate() {
            println!(
                "| {mode} | {} | {} | {} | {:.2} | {:.2} |",
                i + 1,
                st.prompt_tokens,
                st.decoded_tokens,
                st.time_to_first_token.as_secs_f64(),
                st.total.as_secs_f64()
            );
        }
    }
    let total =
        |runs: &[(GenerationStats, String)]| runs.iter().map(|(s, _)| s.total.as_secs_f64()).sum::<f64>();
    let per = |runs: &[(GenerationStats, String)]| total(runs) / runs.len().max(1) as f64;
    println!(
        "\nwall per request: off {:.2} s, on cold {:.2} s ({:.2} ×), on warm {:.2} s ({:.2} ×), new process {:.2} s ({:.2} ×)",
        per(&off),
        per(&cold),
        per(&cold) / per(&off),
        per(&warm),
        per(&warm) / per(&off),
        per(&fresh),
        per(&fresh) / per(&off)
    );
    let same = |a: &[(GenerationStats, String)], b: &[(GenerationStats, String)]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.1 == y.1)
    };
    for (i, (a, b)) in off.iter().zip(&cold).enumerate() {
        if a.1 != b.1 {
            println!("request {}: the replies differ (off / on cold)", i + 1);
        }
    }
    println!(
        "replies the same with the cache off and on: {}",
        if same(&off, &cold) && same(&off, &warm) {
            "yes"
        } else {
            "NO"
        }
    );
}
