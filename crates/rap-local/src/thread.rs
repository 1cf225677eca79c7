//! The model's thread: llama.cpp contexts are not `Send`, so the model and one kept
//! context live on a thread of their own, fed requests over a channel one at a time, and
//! settle the last reply while no request comes; generation, and the speed measures.

use super::*;

/// How long the model waits after a reply before it settles it: a program that answers
/// (a simulated person, the world check's repair) sends its next request sooner, and
/// that request decodes the reply itself; a person takes longer.
pub(crate) const SETTLE_AFTER: Duration = Duration::from_millis(50);

/// A request to the thread that owns the model.
pub(crate) enum Job {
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

/// The model's thread: one job at a time until every handle is dropped, settling the
/// last reply between them.
pub(crate) fn serve(cfg: &LocalConfig, loaded: &Loaded, inbox: mpsc::Receiver<Job>) {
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
pub(crate) fn next_job(
    inbox: &mpsc::Receiver<Job>,
    cache: &mut Option<Cached<'_>>,
    last: &mut Settle,
) -> Option<Job> {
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

/// A context that holds the prompt, decoded: how much of it was shared with the kept
/// context (`shared`) and reused without decoding (`reused`), and the smallest batch.
struct Prefilled<'m> {
    ctx: LlamaContext<'m>,
    batch: LlamaBatch<'static>,
    shared: usize,
    reused: usize,
    min: usize,
}

/// Decodes the prompt into a context: the kept one where it holds a prefix of it, else a
/// new one, perhaps from the state file of the request's system prompt (saved here when
/// there is none yet).
fn prefill<'m>(
    cfg: &LocalConfig,
    loaded: &'m Loaded,
    cache: &mut Option<Cached<'m>>,
    request: &ChatRequest,
    tokens: &[LlamaToken],
) -> Result<Prefilled<'m>, ModelError> {
    let (model, n_ctx) = (&loaded.model, cfg.ctx_size);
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
        .and_then(|dir| system_state(cfg, loaded, request, tokens, dir));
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
    let mut shared = common_prefix(&held, tokens);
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
    decode_prompt(&mut ctx, &mut batch, tokens, keep, min)?;
    Ok(Prefilled {
        ctx,
        batch,
        shared,
        reused,
        min,
    })
}

/// A scoring request's answer: the first token's distribution, its best as the text.
fn scored(top: Vec<(String, f64)>, stats: GenerationStats) -> (ChatResponse, GenerationStats) {
    let text = top.first().map(|t| t.0.clone()).unwrap_or_default();
    (
        ChatResponse {
            text,
            usage: Usage {
                prompt_tokens: stats.prompt_tokens as u64,
                completion_tokens: 1,
            },
            usage_estimated: false,
            finish_reason: Some("stop".into()),
            top_logprobs: top,
        },
        stats,
    )
}

pub(crate) fn generate_in<'m>(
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
    let Prefilled {
        mut ctx,
        mut batch,
        shared,
        reused,
        min,
    } = prefill(cfg, loaded, cache, request, &tokens)?;
    let logits_fingerprint = {
        use std::hash::{Hash, Hasher};
        let mut h = std::hash::DefaultHasher::new();
        for x in ctx.get_logits_ith(batch.n_tokens() - 1) {
            x.to_bits().hash(&mut h);
        }
        h.finish()
    };

    // Scoring (calibrated clarification): the first token's exact distribution, no reply.
    if let Some(n) = request.top_logprobs {
        let top = scoring::first_token(loaded, ctx.get_logits_ith(batch.n_tokens() - 1), n as usize);
        let stats = GenerationStats {
            prompt_tokens: tokens.len(),
            decoded_tokens: tokens.len() - reused,
            new_tokens: tokens.len() - shared,
            time_to_first_token: started.elapsed(),
            total: started.elapsed(),
            logits_fingerprint,
        };
        if cfg.prompt_cache {
            // The whole prompt stays: the next option's prompt shares its start.
            *cache = Some(Cached {
                ctx,
                tokens,
                next: Vec::new(),
                min,
            });
        }
        return Ok(scored(top, stats));
    }

    let schema = match &request.format {
        // The reply schema with this model's bounds, sized so that a reply fits in
        // `max_tokens`: a reply cut off at the limit is never taken as final.
        // The actions the session holds plans to, when it holds them to some.
        ReplyFormat::JsonSchema { name, schema } if name == REPLY_SCHEMA_NAME => {
            rap_core::reply::with_actions(reply_schema(cfg.bounds), &rap_core::reply::schema_actions(schema))
        }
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

/// llama.cpp's thread count: at least one, and within its `int`.
pub(crate) fn thread_count(threads: u32) -> i32 {
    i32::try_from(threads.clamp(1, 1024)).unwrap_or(1)
}

pub(crate) fn speed_in(
    cfg: &LocalConfig,
    loaded: &Loaded,
    n_prompt: usize,
    n_gen: usize,
) -> Result<Speed, ModelError> {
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
pub(crate) fn timed_generation(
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
