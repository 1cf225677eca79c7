//! The prompt cache and its state files: the context kept between requests, what it
//! holds and how much of a new prompt it saves, the batches every position is decoded in
//! (see `min_batch`: the cache must change no reply), and the state file of each system
//! prompt.

use super::*;

pub(crate) const BATCH: usize = 512;

/// The fewest tokens a prompt batch holds wherever the prompt allows. llama.cpp computes
/// a batch of one token (as when writing a reply) along other kernel paths than a larger
/// batch, with slightly different numbers; so does flash attention a batch of fewer than
/// 64, and some matrix kernels one of fewer than 2, 4, 8 or 16 (llamafile's sgemm, the
/// K-quant tiles). Above that a position gets the same bits whatever else its batch
/// holds and wherever it starts (measured on the default model). So every prompt, with
/// the cache or without, is decoded in batches of at least this many tokens, and a
/// reply's own entries are made again in such batches before they are reused: the cache
/// then changes no reply.
pub(crate) fn min_batch(flash_attention: bool) -> usize {
    if flash_attention { 64 } else { 32 }
}

/// The batches of a settle: smaller than a prompt's, so that a request that comes
/// meanwhile waits less (about a second on this project's machine), large enough to
/// decode near a prompt's speed.
pub(crate) const SETTLE_BATCH: usize = 256;

/// The next batch of `left` tokens still to decode, at most `max` (at least `2 * min`):
/// the whole rest if it fits, else `max`, less what the last batch would lack of `min`.
pub(crate) fn next_batch(left: usize, max: usize, min: usize) -> usize {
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
pub(crate) fn decode_start(held: usize, len: usize, min: usize) -> usize {
    held.min(len.saturating_sub(min))
}

/// Feeds `tokens[from..]` to the context in batches of `min..=BATCH` tokens at their
/// positions (the context already holds `tokens[..from]`, and `from` came from
/// [`decode_start`]); logits only for the last token.
pub(crate) fn decode_prompt(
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
pub(crate) fn decode_batch(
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
pub(crate) fn decode_one(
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

/// The context kept between requests: its KV cache holds `tokens` at positions
/// `0..tokens.len()`, each made in a batch of at least `min` (see [`min_batch`]), or with
/// all of a shorter prompt. A reply's entries, made one at a time as it was written, are never
/// kept. After a reply `tokens` is the start of `next`, the next prompt of the chat as far
/// as it is known (this prompt and the reply, as the next request renders them), which
/// the settle goes on decoding.
pub(crate) struct Cached<'m> {
    pub(crate) ctx: LlamaContext<'m>,
    pub(crate) tokens: Vec<LlamaToken>,
    pub(crate) next: Vec<LlamaToken>,
    pub(crate) min: usize,
}

impl Cached<'_> {
    /// Decodes the next batch of `next` that the context lacks, and says how many tokens
    /// that was (0: nothing left).
    pub(crate) fn settle_step(&mut self, batch: &mut LlamaBatch) -> Result<usize, ModelError> {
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
    pub(crate) fn unsettled(&self) -> bool {
        self.tokens.len() < self.next.len()
    }
}

/// Drops what the context holds from position `keep` on; false (and the context
/// emptied) where its memory cannot drop a tail.
pub(crate) fn cut(ctx: &mut LlamaContext<'_>, keep: usize) -> bool {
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

/// The length of the common prefix of two token lists.
pub(crate) fn common_prefix(a: &[LlamaToken], b: &[LlamaToken]) -> usize {
    a.iter().zip(b).take_while(|(x, y)| x == y).count()
}

pub(crate) fn new_context<'m>(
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

/// State files kept: one per system prompt (profile, scene, strategy) and model, each as
/// large as the model's KV cache for that prompt (60 MB for SmolLM2, hundreds for 7B).
pub(crate) const KEEP_STATES: usize = 8;

/// Removes all but the `keep` most recently written state files of a folder.
pub(crate) fn prune_states(dir: &Path, keep: usize) {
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
pub(crate) fn system_state(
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
