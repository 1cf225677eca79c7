//! The embedded model backend: a GGUF file run in this process by llama.cpp, with every
//! reply held to the structured reply's JSON Schema by llguidance, so that even a tiny
//! model's reply always parses. No server, no network.

#![warn(missing_docs)]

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

const BATCH: usize = 512;

/// The fewest tokens a prompt batch holds wherever the prompt allows. llama.cpp computes
/// a batch of one token (as when writing a reply) along other kernel paths than a larger
/// batch, with slightly different numbers; so does flash attention a batch of fewer than
/// 64, and some matrix kernels one of fewer than 2, 4, 8 or 16 (llamafile's sgemm, the
/// K-quant tiles). Above that a position gets the same bits whatever else its batch
/// holds and wherever it starts (measured on the default model). So every prompt, with
/// the cache or without, is decoded in batches of at least this many tokens, and a
/// reply's own entries are made again in such batches before they are reused: the cache
/// then changes no reply.
fn min_batch(flash_attention: bool) -> usize {
    if flash_attention { 64 } else { 32 }
}

/// The batches of a settle: smaller than a prompt's, so that a request that comes
/// meanwhile waits less (about a second on this project's machine), large enough to
/// decode near a prompt's speed.
const SETTLE_BATCH: usize = 256;

/// How long the model waits after a reply before it settles it: a program that answers
/// (a simulated person, the world check's repair) sends its next request sooner, and
/// that request decodes the reply itself; a person takes longer.
const SETTLE_AFTER: Duration = Duration::from_millis(50);

/// The next batch of `left` tokens still to decode, at most `max` (at least `2 * min`):
/// the whole rest if it fits, else `max`, less what the last batch would lack of `min`.
fn next_batch(left: usize, max: usize, min: usize) -> usize {
    if left <= max {
        left
    } else if left - max < min {
        left - min
    } else {
        max
    }
}

/// Where decoding a prompt of `len` tokens starts when the context holds the first
/// `held` of them: at least `min` tokens are decoded (all of a shorter prompt).
fn decode_start(held: usize, len: usize, min: usize) -> usize {
    held.min(len.saturating_sub(min))
}

/// Feeds `tokens[from..]` to the context in batches of `min..=BATCH` tokens at their
/// positions (the context already holds `tokens[..from]`, and `from` came from
/// [`decode_start`]); logits only for the last token.
fn decode_prompt(
    ctx: &mut LlamaContext<'_>,
    batch: &mut LlamaBatch,
    tokens: &[LlamaToken],
    from: usize,
    min: usize,
) -> Result<(), ModelError> {
    let mut at = from;
    while at < tokens.len() {
        let n = next_batch(tokens.len() - at, BATCH, min);
        decode_batch(ctx, batch, &tokens[at..at + n], at, at + n == tokens.len())?;
        at += n;
    }
    Ok(())
}

/// Feeds `tokens` at positions `from..` as one batch; logits for the last one if asked.
fn decode_batch(
    ctx: &mut LlamaContext<'_>,
    batch: &mut LlamaBatch,
    tokens: &[LlamaToken],
    from: usize,
    logits: bool,
) -> Result<(), ModelError> {
    batch.clear();
    for (j, tok) in tokens.iter().enumerate() {
        batch
            .add(*tok, (from + j) as i32, &[0], logits && j + 1 == tokens.len())
            .map_err(|e| fatal(format!("The embedded model's batch failed: {e}.")))?;
    }
    ctx.decode(batch)
        .map_err(|e| fatal(format!("The embedded model failed on the prompt: {e}.")))
}

/// Feeds one generated token at position `pos`.
fn decode_one(
    ctx: &mut LlamaContext<'_>,
    batch: &mut LlamaBatch,
    token: LlamaToken,
    pos: usize,
) -> Result<(), ModelError> {
    batch.clear();
    batch
        .add(token, pos as i32, &[0], true)
        .map_err(|e| fatal(format!("The embedded model's batch failed: {e}.")))?;
    ctx.decode(batch)
        .map_err(|e| fatal(format!("The embedded model failed while writing: {e}.")))
}

struct Loaded {
    model: LlamaModel,
    template: Option<LlamaChatTemplate>,
    tok_env: llguidance::toktrie::TokEnv,
}

/// The context kept between requests: its KV cache holds `tokens` at positions
/// `0..tokens.len()`, each made in a batch of at least `min` (see [`min_batch`]), or with
/// all of a shorter prompt. A reply's entries, made one at a time as it was written, are never
/// kept. After a reply `tokens` is the start of `next`, the next prompt of the chat as far
/// as it is known (this prompt and the reply, as the next request renders them), which
/// the settle goes on decoding.
struct Cached<'m> {
    ctx: LlamaContext<'m>,
    tokens: Vec<LlamaToken>,
    next: Vec<LlamaToken>,
    min: usize,
}

impl Cached<'_> {
    /// Decodes the next batch of `next` that the context lacks, and says how many tokens
    /// that was (0: nothing left).
    fn settle_step(&mut self, batch: &mut LlamaBatch) -> Result<usize, ModelError> {
        let at = self.tokens.len();
        if at >= self.next.len() {
            return Ok(0);
        }
        let n = next_batch(self.next.len() - at, SETTLE_BATCH, self.min);
        decode_batch(&mut self.ctx, batch, &self.next[at..at + n], at, false)?;
        self.tokens.extend_from_slice(&self.next[at..at + n]);
        Ok(n)
    }

    /// Whether a settle has work left.
    fn unsettled(&self) -> bool {
        self.tokens.len() < self.next.len()
    }
}

/// Drops what the context holds from position `keep` on; false (and the context
/// emptied) where its memory cannot drop a tail.
fn cut(ctx: &mut LlamaContext<'_>, keep: usize) -> bool {
    if keep > 0 {
        let done = u32::try_from(keep)
            .ok()
            .and_then(|k| ctx.clear_kv_cache_seq(Some(0), Some(k), None).ok());
        if done == Some(true) {
            return true;
        }
    }
    ctx.clear_kv_cache();
    keep == 0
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

/// A request to the thread that owns the model.
enum Job {
    /// A request, where to send its result, and where to send the reply's pieces as
    /// they are written (when someone shows them).
    Generate(
        Box<ChatRequest>,
        mpsc::Sender<Result<(ChatResponse, GenerationStats), ModelError>>,
        Option<tokio::sync::mpsc::UnboundedSender<String>>,
    ),
    Speed(usize, usize, mpsc::Sender<Result<Speed, ModelError>>),
    /// Answered once the last reply is settled, with what settling it took.
    Settled(mpsc::Sender<Settle>),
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

/// The model's thread: one job at a time until every handle is dropped, settling the
/// last reply between them.
fn serve(cfg: &LocalConfig, loaded: &Loaded, inbox: mpsc::Receiver<Job>) {
    let mut cache: Option<Cached<'_>> = None;
    let mut last = Settle::default();
    while let Some(job) = next_job(&inbox, &mut cache, &mut last) {
        match job {
            Job::Generate(request, reply, pieces) => {
                let on_piece = |p: &str| {
                    if let Some(tx) = &pieces {
                        let _ = tx.send(p.to_string());
                    }
                };
                let result = guarded(|| generate_in(cfg, loaded, &mut cache, &request, &on_piece));
                if result.is_err() {
                    cache = None;
                }
                last = Settle::default();
                let _ = reply.send(result);
            }
            Job::Speed(n_prompt, n_gen, reply) => {
                let _ = reply.send(guarded(|| speed_in(cfg, loaded, n_prompt, n_gen)));
            }
            Job::Settled(reply) => {
                let _ = reply.send(last);
            }
        }
    }
}

/// The next job; while none comes (after `SETTLE_AFTER`), the last reply is settled a
/// batch at a time. A `Settled` job waits for the settle's end rather than stopping it.
/// None once every handle is dropped.
fn next_job(inbox: &mpsc::Receiver<Job>, cache: &mut Option<Cached<'_>>, last: &mut Settle) -> Option<Job> {
    use mpsc::{RecvTimeoutError, TryRecvError};
    if !cache.as_ref().is_some_and(Cached::unsettled) {
        return inbox.recv().ok();
    }
    let started = Instant::now();
    let mut waiting = Vec::new();
    match inbox.recv_timeout(SETTLE_AFTER) {
        Ok(Job::Settled(tx)) => waiting.push(tx),
        Ok(job) => return Some(job),
        Err(RecvTimeoutError::Disconnected) => return None,
        Err(RecvTimeoutError::Timeout) => {}
    }
    let mut batch = LlamaBatch::new(SETTLE_BATCH, 1);
    loop {
        match inbox.try_recv() {
            Ok(Job::Settled(tx)) => waiting.push(tx),
            // A request stops the settle; what it settled stays in the cache.
            Ok(job) => {
                for tx in waiting {
                    let _ = tx.send(*last);
                }
                return Some(job);
            }
            Err(TryRecvError::Disconnected) => return None,
            Err(TryRecvError::Empty) => {}
        }
        let Some(c) = cache.as_mut() else { break };
        match guarded(|| c.settle_step(&mut batch)) {
            Ok(0) => break,
            Ok(n) => {
                last.tokens += n;
                last.time = started.elapsed();
            }
            Err(_) => {
                *cache = None;
                break;
            }
        }
    }
    for tx in waiting {
        let _ = tx.send(*last);
    }
    inbox.recv().ok()
}

/// The length of the common prefix of two token lists.
fn common_prefix(a: &[LlamaToken], b: &[LlamaToken]) -> usize {
    a.iter().zip(b).take_while(|(x, y)| x == y).count()
}

fn new_context<'m>(
    cfg: &LocalConfig,
    model: &'m LlamaModel,
    n_ctx: u32,
) -> Result<LlamaContext<'m>, ModelError> {
    let threads = thread_count(cfg.threads);
    let params = LlamaContextParams::default()
        .with_n_ctx(NonZeroU32::new(n_ctx))
        .with_n_batch(BATCH as u32)
        .with_n_threads(threads)
        .with_n_threads_batch(threads)
        // llama.h's LLAMA_FLASH_ATTN_TYPE_ENABLED (1) and _DISABLED (0): llama-cpp-2
        // takes the plain integer and does not re-export the constants.
        .with_flash_attention_policy(i32::from(cfg.flash_attention));
    model.new_context(llama_backend()?, params).map_err(|e| {
        fatal(format!(
            "The embedded model could not make a context of {n_ctx} tokens: {e}."
        ))
    })
}

fn generate_in<'m>(
    cfg: &LocalConfig,
    loaded: &'m Loaded,
    cache: &mut Option<Cached<'m>>,
    request: &ChatRequest,
    on_piece: &dyn Fn(&str),
) -> Result<(ChatResponse, GenerationStats), ModelError> {
    let started = Instant::now();
    let prompt = render_prompt(loaded, request)?;
    let model = &loaded.model;
    let tokens = model.vocab().tokenize(prompt.as_bytes(), true, true);
    let max_new = request.max_tokens.unwrap_or(cfg.max_tokens);
    let n_ctx = cfg.ctx_size;
    // In u64: a token limit near u32::MAX must not overflow.
    if tokens.len() as u64 + u64::from(max_new) > u64::from(n_ctx) {
        return Err(fatal(format!(
            "The prompt has {} tokens and the reply may need {max_new}, more than the embedded model's context of {n_ctx}: raise --ctx-size or use the compact strategy.",
            tokens.len()
        )));
    }
    if tokens.is_empty() {
        return Err(fatal("The prompt is empty.".into()));
    }
    // Reuse the kept context where it holds a prefix of this prompt: drop what follows
    // and decode only the rest, at least `min` tokens of it, so that every position is
    // computed as without the cache (see `min_batch`). The last reply's entries are
    // reused only once settled; where the cache cannot be cut (a model whose memory
    // cannot drop a tail), it starts afresh. A new context may start from the state file
    // of this request's system prompt.
    let state = cfg
        .state_dir
        .as_deref()
        .filter(|_| cfg.prompt_cache)
        .and_then(|dir| system_state(cfg, loaded, request, &tokens, dir));
    let (mut ctx, held) = match cache.take().filter(|_| cfg.prompt_cache) {
        Some(Cached {
            ctx, tokens: held, ..
        }) => (ctx, held),
        None => {
            let mut ctx = new_context(cfg, model, n_ctx)?;
            let held = match &state {
                Some((path, _)) if path.exists() => {
                    ctx.state_load_file(path, n_ctx as usize).unwrap_or_else(|_| {
                        // Damaged or from another llama.cpp: made again below.
                        let _ = std::fs::remove_file(path);
                        ctx.clear_kv_cache();
                        Vec::new()
                    })
                }
                _ => Vec::new(),
            };
            (ctx, held)
        }
    };
    let mut shared = common_prefix(&held, &tokens);
    let min = min_batch(cfg.flash_attention);
    let mut keep = decode_start(shared, tokens.len(), min);
    if !cut(&mut ctx, keep) {
        (keep, shared) = (0, 0);
    }

    // No state file yet for this system prompt: decode up to its end and save it, then
    // go on; its batches too hold at least `min` tokens.
    let save = state.filter(|(path, prefix)| *prefix > keep && !path.exists());
    if let Some((_, prefix)) = &save {
        let from = decode_start(keep, *prefix, min);
        if from < keep {
            if cut(&mut ctx, from) {
                keep = from;
            } else {
                (keep, shared) = (0, 0);
            }
        }
    }
    let reused = keep;
    let mut batch = LlamaBatch::new(BATCH, 1);
    if let Some((path, prefix)) = save {
        decode_prompt(&mut ctx, &mut batch, &tokens[..prefix], keep, min)?;
        keep = prefix;
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        let saved = std::fs::create_dir_all(path.parent().unwrap_or(Path::new("."))).is_ok()
            && ctx.state_save_file(&tmp, &tokens[..prefix]).is_ok()
            && std::fs::rename(&tmp, &path).is_ok();
        if saved {
            prune_states(path.parent().unwrap_or(Path::new(".")), KEEP_STATES);
        } else {
            // A read-only or full cache folder costs the next process time, nothing else.
            let _ = std::fs::remove_file(&tmp);
        }
    }
    decode_prompt(&mut ctx, &mut batch, &tokens, keep, min)?;
    let logits_fingerprint = {
        use std::hash::{Hash, Hasher};
        let mut h = std::hash::DefaultHasher::new();
        for x in ctx.get_logits_ith(batch.n_tokens() - 1) {
            x.to_bits().hash(&mut h);
        }
        h.finish()
    };

    let schema = match &request.format {
        // The reply schema with this model's bounds, sized so that a reply fits in
        // `max_tokens`: a reply cut off at the limit is never taken as final.
        ReplyFormat::JsonSchema { name, .. } if name == REPLY_SCHEMA_NAME => reply_schema(cfg.bounds),
        ReplyFormat::JsonSchema { schema, .. } => schema.clone(),
        // Free text from a tiny model rarely parses: always hold it to the reply shape.
        _ => reply_schema(cfg.bounds),
    };
    let mut sampler = constrained_sampler(&loaded.tok_env, schema, request.temperature)?;

    let mut out = Vec::new();
    let mut generated: Vec<LlamaToken> = Vec::new();
    let mut first_token = None;
    let mut shown = 0usize;
    let mut finish = "length";
    while generated.len() < max_new as usize {
        let token = sampler.sample(&ctx, batch.n_tokens() - 1);
        first_token.get_or_insert_with(|| started.elapsed());
        if model.vocab().is_eog(token) {
            finish = "stop";
            break;
        }
        out.extend(model.vocab().token_to_piece(token, false, None));
        // Shown in whole characters: a token may end inside one (the rest comes next).
        if let Ok(text) = std::str::from_utf8(&out) {
            on_piece(&text[shown..]);
            shown = text.len();
        }
        decode_one(&mut ctx, &mut batch, token, tokens.len() + generated.len())?;
        generated.push(token);
    }
    let stats = GenerationStats {
        prompt_tokens: tokens.len(),
        decoded_tokens: tokens.len() - reused,
        new_tokens: tokens.len() - shared,
        time_to_first_token: first_token.unwrap_or_else(|| started.elapsed()),
        total: started.elapsed(),
        logits_fingerprint,
    };
    let completion_tokens = generated.len() as u64;
    let text = String::from_utf8_lossy(&out).into_owned();
    if cfg.prompt_cache {
        // Drop the reply's entries, and the prompt's tail that the next prompt does not
        // share or needs to fill its first batch; what the chat's next prompt starts
        // with is left for the settle.
        let mut chat = request.clone();
        chat.messages
            .push(ChatMessage::new(Role::Assistant, text.clone()));
        let next = render(loaded, &chat, false)
            .map(|p| model.vocab().tokenize(p.as_bytes(), true, true))
            .unwrap_or_default();
        let mut tokens = tokens;
        let start = if next.is_empty() {
            tokens.len()
        } else {
            decode_start(common_prefix(&tokens, &next), next.len(), min)
        };
        if cut(&mut ctx, start) {
            tokens.truncate(start);
            *cache = Some(Cached {
                ctx,
                tokens,
                next,
                min,
            });
        }
    }
    Ok((
        ChatResponse {
            text,
            usage: Usage {
                prompt_tokens: stats.prompt_tokens as u64,
                completion_tokens,
            },
            usage_estimated: false,
            finish_reason: Some(finish.into()),
            top_logprobs: Vec::new(),
        },
        stats,
    ))
}

/// State files kept: one per system prompt (profile, scene, strategy) and model, each as
/// large as the model's KV cache for that prompt (60 MB for SmolLM2, hundreds for 7B).
const KEEP_STATES: usize = 8;

/// Removes all but the `keep` most recently written state files of a folder.
fn prune_states(dir: &Path, keep: usize) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut states: Vec<(std::time::SystemTime, PathBuf)> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "state"))
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .collect();
    states.sort_by_key(|s| std::cmp::Reverse(s.0));
    for (_, p) in states.into_iter().skip(keep) {
        let _ = std::fs::remove_file(p);
    }
}

/// The state file for a request's system prompt and how many of the prompt's tokens it
/// holds: the part of the prompt the system message alone renders to, less what the rest
/// needs to fill a batch (see [`min_batch`]). Named by the model file (name, size, time), the context size and those
/// tokens, so that a file is only ever loaded for what it holds.
fn system_state(
    cfg: &LocalConfig,
    loaded: &Loaded,
    request: &ChatRequest,
    tokens: &[LlamaToken],
    dir: &Path,
) -> Option<(PathBuf, usize)> {
    use std::hash::{Hash, Hasher};
    let system = request.messages.first().filter(|m| m.role == Role::System)?;
    let alone = ChatRequest {
        messages: vec![system.clone()],
        ..request.clone()
    };
    let rendered = render_prompt(loaded, &alone).ok()?;
    let sys_tokens = loaded.model.vocab().tokenize(rendered.as_bytes(), true, true);
    let prefix = decode_start(
        common_prefix(&sys_tokens, tokens),
        tokens.len(),
        min_batch(cfg.flash_attention),
    );
    if prefix == 0 {
        return None;
    }
    let meta = std::fs::metadata(&cfg.path).ok()?;
    let mtime = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_secs());
    let mut h = std::hash::DefaultHasher::new();
    for t in &tokens[..prefix] {
        t.0.hash(&mut h);
    }
    let name = cfg
        .path
        .file_stem()
        .map_or_else(|| "model".into(), |f| f.to_string_lossy().to_string());
    let file = format!(
        "{name}-{}-{mtime}-ctx{}{}-{:016x}.state",
        meta.len(),
        cfg.ctx_size,
        if cfg.flash_attention { "-fa" } else { "" },
        h.finish()
    );
    Some((dir.join(file), prefix))
}

/// llama.cpp's thread count: at least one, and within its `int`.
fn thread_count(threads: u32) -> i32 {
    i32::try_from(threads.clamp(1, 1024)).unwrap_or(1)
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

fn speed_in(cfg: &LocalConfig, loaded: &Loaded, n_prompt: usize, n_gen: usize) -> Result<Speed, ModelError> {
    let model = &loaded.model;
    let n_ctx = (n_prompt + n_gen + 16) as u32;
    // A prompt of ordinary tokens: a sentence repeated to length.
    let text = "The robot moves to the kitchen, opens the refrigerator and takes two eggs. "
        .repeat(n_prompt / 8 + 1);
    let mut tokens = model.vocab().tokenize(text.as_bytes(), false, false);
    tokens.truncate(n_prompt);
    let mut batch = LlamaBatch::new(BATCH, 1);

    let mut ctx = new_context(cfg, model, n_ctx)?;
    let t = Instant::now();
    let min = min_batch(cfg.flash_attention);
    decode_prompt(&mut ctx, &mut batch, &tokens, 0, min)?;
    let prompt_tps = tokens.len() as f64 / t.elapsed().as_secs_f64();
    let gen_tps = timed_generation(
        &mut ctx,
        &mut batch,
        &mut LlamaSampler::greedy(),
        tokens.len(),
        n_gen,
    )?;

    // From an empty context, as llama-bench's tg test.
    let mut ctx = new_context(cfg, model, n_ctx)?;
    decode_prompt(&mut ctx, &mut batch, &tokens[..1], 0, min)?;
    let empty_gen_tps = timed_generation(&mut ctx, &mut batch, &mut LlamaSampler::greedy(), 1, n_gen)?;

    // Again from the same prompt, with a reply schema loose enough not to end early.
    let mut ctx = new_context(cfg, model, n_ctx)?;
    decode_prompt(&mut ctx, &mut batch, &tokens, 0, min)?;
    let bounds = ReplyBounds {
        max_steps: 64,
        max_questions: 8,
        max_len: 400,
        open_steps: false,
    };
    let mut constrained = constrained_sampler(&loaded.tok_env, reply_schema(bounds), 0.0)?;
    let constrained_gen_tps = timed_generation(&mut ctx, &mut batch, &mut constrained, tokens.len(), n_gen)?;
    Ok(Speed {
        prompt_tps,
        gen_tps,
        empty_gen_tps,
        constrained_gen_tps,
    })
}

/// Generates `n` tokens after position `start` and returns tokens per second.
fn timed_generation(
    ctx: &mut LlamaContext<'_>,
    batch: &mut LlamaBatch,
    sampler: &mut LlamaSampler,
    start: usize,
    n: usize,
) -> Result<f64, ModelError> {
    let t = Instant::now();
    for i in 0..n {
        let token = sampler.sample(ctx, batch.n_tokens() - 1);
        decode_one(ctx, batch, token, start + i)?;
    }
    Ok(n as f64 / t.elapsed().as_secs_f64())
}

/// The chat in the model's own template (read from the GGUF), or a plain layout when it
/// has none.
fn render_prompt(loaded: &Loaded, request: &ChatRequest) -> Result<String, ModelError> {
    render(loaded, request, true)
}

/// The chat as the model reads it: with the assistant's turn begun (`reply_next`), or
/// ending in the last message (to know how a reply will be read in the next prompt).
fn render(loaded: &Loaded, request: &ChatRequest, reply_next: bool) -> Result<String, ModelError> {
    let role = |r: Role| match r {
        Role::System => "system",
        Role::User => "user",
        Role::Assistant => "assistant",
    };
    if let Some(tmpl) = &loaded.template {
        let chat: Result<Vec<_>, _> = request
            .messages
            .iter()
            .map(|m| LlamaChatMessage::new(role(m.role).into(), m.content.replace('\0', "")))
            .collect();
        let chat = chat.map_err(|e| fatal(format!("A message could not be passed to the model: {e}.")))?;
        if let Ok(p) = loaded.model.apply_chat_template(tmpl, &chat, reply_next) {
            return Ok(p);
        }
    }
    let mut p = String::new();
    for m in &request.messages {
        p.push_str(&format!("### {}\n{}\n\n", role(m.role), m.content));
    }
    if reply_next {
        p.push_str("### assistant\n");
    }
    Ok(p)
}

/// llguidance constrains each token to the schema; greedy at temperature 0, else sampled.
fn constrained_sampler(
    tok_env: &llguidance::toktrie::TokEnv,
    schema: serde_json::Value,
    temperature: f32,
) -> Result<LlamaSampler, ModelError> {
    // Compact JSON: no whitespace between tokens, so that the reply budget goes to content.
    let mut schema = schema;
    if let Some(obj) = schema.as_object_mut() {
        obj.insert(
            "x-guidance".into(),
            serde_json::json!({"whitespace_flexible": false, "item_separator": ",", "key_separator": ":"}),
        );
    }
    let factory = ParserFactory::new_simple(tok_env)
        .map_err(|e| fatal(format!("The reply schema could not be set up: {e}.")))?;
    let grammar = TopLevelGrammar::from_json_schema(schema);
    let parser = factory.create_parser(grammar);
    let matcher = Matcher::new(parser);
    if let Some(e) = matcher.get_error() {
        return Err(fatal(format!("The reply schema could not be compiled: {e}.")));
    }
    let pick = if temperature <= 0.0 {
        LlamaSampler::greedy()
    } else {
        LlamaSampler::chain_simple([LlamaSampler::temp(temperature), LlamaSampler::dist(0)])
    };
    Ok(LlamaSampler::chain_simple([LlamaSampler::from(matcher), pick]))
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
