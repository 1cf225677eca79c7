//! The embedded model backend: a GGUF file run in this process by llama.cpp, with every
//! reply held to the structured reply's JSON Schema by llguidance, so that even a tiny
//! model's reply always parses. No server, no network.

#![warn(missing_docs)]

mod cache;
mod sampling;
mod scoring;
mod thread;

use cache::*;
use sampling::*;
use thread::*;

use llama_cpp_2::context::LlamaContext;
use llama_cpp_2::context::params::LlamaContextParams;
use llama_cpp_2::llama_backend::LlamaBackend;
use llama_cpp_2::llama_batch::LlamaBatch;
use llama_cpp_2::model::params::LlamaModelParams;
use llama_cpp_2::model::{LlamaChatMessage, LlamaChatTemplate, LlamaModel};
use llama_cpp_2::sampling::LlamaSampler;
use llama_cpp_2::token::LlamaToken;
use llguidance::api::TopLevelGrammar;
use llguidance::{Matcher, ParserFactory};
use rap_core::reply::{ReplyBounds, reply_schema};
use rap_core::session::REPLY_SCHEMA_NAME;
use rap_core::{
    BoxFuture, ChatMessage, ChatRequest, ChatResponse, Model, ModelError, ReplyFormat, Role, TextSink, Usage,
};
use std::num::NonZeroU32;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The default model's file name inside the cache folder.
pub const DEFAULT_MODEL_FILE: &str = "SmolLM2-135M-Instruct.Q4_1.gguf";

/// SHA-256 of the default model file, as the set-up checks it.
pub const DEFAULT_MODEL_SHA256: &str = "b179c9523d0e6a0f98a330c7562b682750a6f8c8c15e5bc70ea373728110db53";

/// The line printed when the tool starts on the default model.
pub const DEFAULT_MODEL_NOTE: &str = "Using the bundled SmolLM2-135M model: it runs anywhere but plans poorly. \
For real plans connect an LLM: --base-url URL (OpenAI-compatible), OPENAI_API_KEY, ANTHROPIC_API_KEY, or --gguf FILE.";

/// rap's cache folder: `$RAP_CACHE_DIR`, else `$XDG_CACHE_HOME/rap`, else `~/.cache/rap`.
pub fn cache_root() -> PathBuf {
    std::env::var_os("RAP_CACHE_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("rap")))
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/rap")))
        .unwrap_or_else(|| PathBuf::from(".cache/rap"))
}

/// Where the set-up keeps the default model: `models/<file>` in [`cache_root`].
pub fn default_model_path() -> PathBuf {
    cache_root().join("models").join(DEFAULT_MODEL_FILE)
}

/// Where the prompt cache keeps system prompts' states: `prompt-state` in [`cache_root`].
pub fn default_state_dir() -> PathBuf {
    cache_root().join("prompt-state")
}

/// Settings for the embedded model.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalConfig {
    /// The GGUF file.
    pub path: PathBuf,
    /// CPU threads; default: all cores.
    pub threads: u32,
    /// Context size in tokens.
    pub ctx_size: u32,
    /// Most tokens per reply when the request sets none.
    pub max_tokens: u32,
    /// Bounds for the reply schema when the request carries none.
    pub bounds: ReplyBounds,
    /// Keep the context between requests and decode only what follows the longest
    /// prefix it already holds (`--prompt-cache`).
    pub prompt_cache: bool,
    /// With the prompt cache, a folder for the state of each system prompt read (a
    /// llama.cpp state file), so that a new process starts where an earlier one was.
    pub state_dir: Option<PathBuf>,
    /// llama.cpp's flash attention (`--flash-attn`). Off by default: on this project's
    /// CPU it writes a reply 1.5 × faster at 2,560 tokens of context (77 against 51
    /// tokens/s), at the cost of a larger attention buffer (about 150 MiB more there for
    /// SmolLM2); on keeps memory down for long contexts and large models. The replies
    /// differ slightly between the two.
    pub flash_attention: bool,
}

impl LocalConfig {
    /// Defaults for a file: all cores, 8192 tokens of context, 1536 per reply, and reply
    /// bounds that a small model can fill within that.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        LocalConfig {
            path: path.into(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get() as u32),
            ctx_size: 8192,
            max_tokens: 1536,
            bounds: ReplyBounds {
                max_steps: 12,
                max_questions: 3,
                max_len: 80,
                open_steps: false,
            },
            prompt_cache: true,
            state_dir: None,
            flash_attention: false,
        }
    }
}

/// llama.cpp's backend may be initialised once per process.
fn llama_backend() -> Result<&'static LlamaBackend, ModelError> {
    static BACKEND: OnceLock<Result<LlamaBackend, String>> = OnceLock::new();
    BACKEND
        .get_or_init(|| {
            let mut b = LlamaBackend::init().map_err(|e| e.to_string())?;
            b.void_logs();
            Ok(b)
        })
        .as_ref()
        .map_err(|e| fatal(format!("llama.cpp could not start: {e}.")))
}

fn fatal(message: String) -> ModelError {
    ModelError {
        message,
        status: None,
        body: None,
        retryable: false,
    }
}

/// Checks that `path` is a readable GGUF file, with a sentence that says how to get one.
pub fn check_gguf(path: &Path) -> Result<(), ModelError> {
    let how = if path.file_name().is_some_and(|f| f == DEFAULT_MODEL_FILE) {
        "run `bash scripts/setup.sh` to fetch the default model, or pass --gguf FILE".to_string()
    } else {
        "pass --gguf with a GGUF model file (llama.cpp format)".to_string()
    };
    let mut magic = [0u8; 4];
    let read = std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic));
    match read {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(fatal(format!(
            "The model file {} does not exist: {how}.",
            path.display()
        ))),
        Err(e) => Err(fatal(format!(
            "The model file {} cannot be read ({e}): {how}.",
            path.display()
        ))),
        Ok(()) if &magic != b"GGUF" => Err(fatal(format!(
            "The model file {} is not a GGUF file (damaged or wrong format): {how}.",
            path.display()
        ))),
        Ok(()) => Ok(()),
    }
}

struct Loaded {
    model: LlamaModel,
    template: Option<LlamaChatTemplate>,
    tok_env: llguidance::toktrie::TokEnv,
    /// The tokens that are one capital letter alone, found once (scoring).
    letters: OnceLock<Vec<LlamaToken>>,
}

/// What one generation cost, beyond the usage a server would report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerationStats {
    /// Tokens in the prompt.
    pub prompt_tokens: usize,
    /// Prompt tokens decoded: all of them without the prompt cache, else those after the
    /// prefix the kept context already held, and at least a batch of 32 (64 with flash
    /// attention).
    pub decoded_tokens: usize,
    /// Prompt tokens the kept context did not hold: the least a request could decode.
    pub new_tokens: usize,
    /// From the request to the first generated token (prompt decoding included).
    pub time_to_first_token: Duration,
    /// From the request to the end of the reply.
    pub total: Duration,
    /// A hash of the bits of the logits the first token was chosen from: equal where two
    /// runs computed the same numbers for the prompt (what the prompt cache must keep),
    /// which the same reply alone does not show.
    pub logits_fingerprint: u64,
}

/// What the settle after the last reply took: decoding the chat's next prompt as far as
/// it is known (see [`LocalBackend::settled`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Settle {
    /// Tokens decoded: the reply as the next prompt holds it, and the prompt's tail that
    /// the next prompt does not share or a short reply needs to fill a batch.
    pub tokens: usize,
    /// The time it took, from the end of the reply (the wait before it included).
    pub time: Duration,
}

/// A GGUF model loaded in this process. The model and its kept context live on one
/// thread of their own (llama.cpp contexts are not `Send`), which serves one request at
/// a time; clones share it.
#[derive(Clone)]
pub struct LocalBackend {
    cfg: LocalConfig,
    name: String,
    jobs: mpsc::Sender<Job>,
}

impl std::fmt::Debug for LocalBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalBackend")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

fn stopped() -> ModelError {
    fatal("The embedded model stopped.".into())
}

/// Runs one job, turning a panic inside llama.cpp's glue into an error, so that one bad
/// request does not end the model's thread (the kept context is dropped with it).
fn guarded<T>(f: impl FnOnce() -> Result<T, ModelError>) -> Result<T, ModelError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
        Err(fatal(
            "The embedded model failed on this request (it panicked); it starts afresh on the next.".into(),
        ))
    })
}

impl LocalBackend {
    /// Loads the model file (blocking; seconds for small models).
    pub fn load(cfg: LocalConfig) -> Result<Self, ModelError> {
        check_gguf(&cfg.path)?;
        let backend = llama_backend()?;
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (ready_tx, ready) = mpsc::channel::<Result<(), ModelError>>();
        let worker_cfg = cfg.clone();
        std::thread::Builder::new()
            .name("rap-embedded-model".into())
            .spawn(move || {
                let model = match LlamaModel::load_from_file(backend, &worker_cfg.path, &LlamaModelParams::default()) {
                    Ok(m) => m,
                    Err(e) => {
                        let _ = ready_tx.send(Err(fatal(format!(
                            "The model file {} could not be loaded ({e}): it may be damaged; fetch it again or pass another --gguf.",
                            worker_cfg.path.display()
                        ))));
                        return;
                    }
                };
                let loaded = Loaded {
                    template: model.chat_template(None).ok(),
                    tok_env: LlamaSampler::llguidance_tok_env(&model),
                    model,
                    letters: OnceLock::new(),
                };
                let _ = ready_tx.send(Ok(()));
                serve(&worker_cfg, &loaded, inbox);
            })
            .map_err(|e| fatal(format!("The embedded model's thread could not start: {e}.")))?;
        ready.recv().map_err(|_| stopped())??;
        let name = cfg
            .path
            .file_name()
            .map_or_else(|| "model".into(), |f| f.to_string_lossy().to_string());
        Ok(LocalBackend { cfg, name, jobs })
    }

    /// Runs one request to the end (blocking).
    pub fn generate(&self, request: &ChatRequest) -> Result<ChatResponse, ModelError> {
        self.generate_with_stats(request).map(|(r, _)| r)
    }

    /// Runs one request to the end (blocking), with what it cost.
    pub fn generate_with_stats(
        &self,
        request: &ChatRequest,
    ) -> Result<(ChatResponse, GenerationStats), ModelError> {
        self.generate_piped(request, None)
    }

    fn generate_piped(
        &self,
        request: &ChatRequest,
        pieces: Option<tokio::sync::mpsc::UnboundedSender<String>>,
    ) -> Result<(ChatResponse, GenerationStats), ModelError> {
        let (tx, rx) = mpsc::channel();
        self.jobs
            .send(Job::Generate(Box::new(request.clone()), tx, pieces))
            .map_err(|_| stopped())?;
        rx.recv().map_err(|_| stopped())?
    }

    /// Waits until the model has settled its last reply, and says what that took. After
    /// a reply the model's thread, while no request comes, decodes the reply as the next
    /// prompt will hold it (while a person reads the questions), so that the next round, whose
    /// prompt holds that reply, decodes only what is new; a request that comes first
    /// stops it, and decodes the rest itself. Benchmarks call this to stand for a person
    /// slower than the settle.
    pub fn settled(&self) -> Result<Settle, ModelError> {
        let (tx, rx) = mpsc::channel();
        self.jobs.send(Job::Settled(tx)).map_err(|_| stopped())?;
        rx.recv().map_err(|_| stopped())
    }

    /// Measures prompt and generation speed on `n_prompt` and `n_gen` tokens.
    pub fn speed(&self, n_prompt: usize, n_gen: usize) -> Result<Speed, ModelError> {
        let (tx, rx) = mpsc::channel();
        self.jobs
            .send(Job::Speed(n_prompt, n_gen, tx))
            .map_err(|_| stopped())?;
        rx.recv().map_err(|_| stopped())?
    }
}

/// Throughput figures of the embedded model, measured as llama.cpp's `llama-bench` does:
/// `pp` decodes a prompt of that many tokens, `tg` generates that many tokens one by one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speed {
    /// Prompt tokens per second.
    pub prompt_tps: f64,
    /// Generated tokens per second (greedy, unconstrained), after the prompt: what a
    /// reply costs, and `llama-bench -pg` measures.
    pub gen_tps: f64,
    /// The same from an empty context (one token of prompt), as `llama-bench`'s `tg`
    /// test runs: attention over few positions, so faster than after a prompt.
    pub empty_gen_tps: f64,
    /// Generated tokens per second with the reply schema enforced by llguidance.
    pub constrained_gen_tps: f64,
}

impl Model for LocalBackend {
    fn describe(&self) -> String {
        let flash = if self.cfg.flash_attention {
            ", flash attention"
        } else {
            ""
        };
        format!("embedded '{}' ({} threads{flash})", self.name, self.cfg.threads)
    }

    fn results_key(&self) -> String {
        // Threads change the speed, not the (greedy) reply; the context size and the
        // reply bounds do change what fits, so they count.
        // Flash attention changes the numbers, and with them the replies.
        format!(
            "embedded '{}' (ctx {}, bounds {:?}, flash attention {})",
            self.name,
            self.cfg.ctx_size,
            self.cfg.bounds,
            if self.cfg.flash_attention { "on" } else { "off" }
        )
    }

    fn supports_json_schema(&self) -> bool {
        true
    }

    fn chat<'a>(&'a self, request: &'a ChatRequest) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        let this = self.clone();
        let request = request.clone();
        Box::pin(async move {
            // Off the async threads, so that the runtime (and Ctrl-C) stay responsive.
            tokio::task::spawn_blocking(move || this.generate(&request))
                .await
                .map_err(|e| fatal(format!("The embedded model stopped: {e}.")))?
        })
    }

    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        let this = self.clone();
        let request = request.clone();
        Box::pin(async move {
            let (tx, mut pieces) = tokio::sync::mpsc::unbounded_channel();
            let job =
                tokio::task::spawn_blocking(move || this.generate_piped(&request, Some(tx)).map(|(r, _)| r));
            // The channel closes when the model's thread is done with the request.
            while let Some(p) = pieces.recv().await {
                on_text(&p);
            }
            job.await
                .map_err(|e| fatal(format!("The embedded model stopped: {e}.")))?
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{
        BATCH, SETTLE_BATCH, common_prefix, decode_start, guarded, min_batch, next_batch, prune_states,
        thread_count,
    };
    use llama_cpp_2::token::LlamaToken;

    /// The batches a run of `n` tokens is cut into.
    fn batches(n: usize, max: usize, min: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut left = n;
        while left > 0 {
            let b = next_batch(left, max, min);
            out.push(b);
            left -= b;
        }
        out
    }

    #[test]
    fn every_batch_holds_at_least_the_minimum() {
        assert_eq!(batches(1030, BATCH, 64), [512, 454, 64]);
        assert_eq!(batches(1030, BATCH, 32), [512, 486, 32]);
        assert_eq!(batches(1024, BATCH, 64), [512, 512]);
        assert_eq!(batches(600, BATCH, 64), [512, 88]);
        assert_eq!(batches(40, BATCH, 64), [40], "a short prompt is one batch");
        assert_eq!(batches(257, SETTLE_BATCH, 64), [193, 64]);
        for min in [min_batch(false), min_batch(true)] {
            for max in [BATCH, SETTLE_BATCH] {
                for n in min..3000 {
                    let b = batches(n, max, min);
                    assert_eq!(b.iter().sum::<usize>(), n);
                    assert!(b.iter().all(|&x| (min..=max).contains(&x)), "{n}: {b:?}");
                }
            }
        }
    }

    #[test]
    fn a_cached_prompt_still_decodes_a_whole_batch() {
        assert_eq!(decode_start(1000, 3000, 64), 1000);
        assert_eq!(decode_start(2990, 3000, 64), 3000 - 64);
        assert_eq!(decode_start(2990, 3000, 32), 3000 - 32);
        assert_eq!(decode_start(3000, 3000, 64), 3000 - 64, "the same prompt again");
        assert_eq!(decode_start(30, 40, 64), 0, "all of a short prompt");
    }

    #[test]
    fn a_panic_while_generating_becomes_an_error() {
        let r: Result<u8, _> = guarded(|| panic!("a generation panicked"));
        assert!(r.unwrap_err().message.contains("starts afresh"));
        assert_eq!(guarded(|| Ok(7)).unwrap(), 7);
    }

    #[test]
    fn thread_counts_fit_llama_cpp() {
        assert_eq!(thread_count(0), 1);
        assert_eq!(thread_count(4), 4);
        assert_eq!(thread_count(u32::MAX), 1024);
    }

    #[test]
    fn only_the_newest_state_files_are_kept() {
        let dir = std::env::temp_dir().join(format!("rap-prune-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let now = std::time::SystemTime::now();
        for i in 0..5u64 {
            let p = dir.join(format!("m-{i}.state"));
            std::fs::write(&p, b"s").unwrap();
            let f = std::fs::File::options().write(true).open(&p).unwrap();
            f.set_modified(now - std::time::Duration::from_secs(100 - i))
                .unwrap();
        }
        std::fs::write(dir.join("notes.txt"), b"kept").unwrap();
        prune_states(&dir, 2);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["m-3.state", "m-4.state", "notes.txt"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn common_prefixes() {
        let t = |v: &[i32]| v.iter().map(|&x| LlamaToken(x)).collect::<Vec<_>>();
        assert_eq!(common_prefix(&t(&[1, 2, 3]), &t(&[1, 2, 4, 5])), 2);
        assert_eq!(common_prefix(&t(&[]), &t(&[1])), 0);
        assert_eq!(common_prefix(&t(&[1, 2]), &t(&[1, 2])), 2);
    }
}
