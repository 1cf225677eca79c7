//! Throughput and memory of the embedded model, comparable with llama.cpp's
//! `llama-bench -p 512 -n 128` on the same file and thread count.
//!
//! `cargo bench -p rap-local --bench embedded [-- --gguf FILE --threads N --flash-attn on]`

use rap_local::{LocalBackend, LocalConfig, default_model_path};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// Peak resident memory of this process, from /proc (Linux).
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

fn main() {
    let path = arg("--gguf").map(Into::into).unwrap_or_else(default_model_path);
    let mut cfg = LocalConfig::new(&path);
    if let Some(t) = arg("--threads").and_then(|t| t.parse().ok()) {
        cfg.threads = t;
    }
    let threads = cfg.threads;
    let flash = arg("--flash-attn").as_deref() == Some("on");
    cfg.flash_attention = flash;
    let t = std::time::Instant::now();
    let model = match LocalBackend::load(cfg) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {}", e.message);
            std::process::exit(1);
        }
    };
    let load_s = t.elapsed().as_secs_f64();
    let reps = 3;
    let mut best = None::<rap_local::Speed>;
    for _ in 0..reps {
        let s = model.speed(512, 128).unwrap_or_else(|e| panic!("{}", e.message));
        best = Some(match best {
            None => s,
            Some(b) => rap_local::Speed {
                prompt_tps: b.prompt_tps.max(s.prompt_tps),
                gen_tps: b.gen_tps.max(s.gen_tps),
                empty_gen_tps: b.empty_gen_tps.max(s.empty_gen_tps),
                constrained_gen_tps: b.constrained_gen_tps.max(s.constrained_gen_tps),
            },
        });
    }
    let b = best.expect("at least one repetition");
    println!("model: {}", path.display());
    println!(
        "threads: {threads}; flash attention {}; load {load_s:.2} s; best of {reps}",
        if flash { "on" } else { "off" }
    );
    println!("pp512: {:.1} tokens/s", b.prompt_tps);
    println!(
        "tg128: {:.1} tokens/s from an empty context (as llama-bench's tg128), greedy",
        b.empty_gen_tps
    );
    println!(
        "pg512,128 generation: {:.1} tokens/s after the 512-token prompt, greedy",
        b.gen_tps
    );
    println!(
        "pg512,128 generation with the reply schema (llguidance): {:.1} tokens/s",
        b.constrained_gen_tps
    );
    if let Some(m) = peak_rss_mib() {
        println!("peak memory (VmHWM): {m:.0} MiB");
    }
}
