//! Scoring: the first token's exact distribution for calibrated clarification. After the
//! prompt is decoded, the logits at its last position are turned into log-probabilities
//! (a log-softmax over the whole vocabulary, in f64); the request gets the `n` likeliest
//! tokens and every token that is one capital letter alone (A to Z, with or without a
//! leading space), so that each option's letter has its exact score, not only those in a
//! top list.

use super::Loaded;
use llama_cpp_2::model::LlamaModel;
use llama_cpp_2::token::LlamaToken;

/// The tokens that are one capital letter alone ("A", " B"): every option letter.
fn letter_tokens(model: &LlamaModel) -> Vec<LlamaToken> {
    (0..model.n_vocab().max(0))
        .map(LlamaToken)
        .filter(|t| {
            let p = model.vocab().token_to_piece(*t, false, None);
            let bare = p.trim_ascii();
            p.len() <= 2 && bare.len() == 1 && bare[0].is_ascii_uppercase()
        })
        .collect()
}

/// The first token's log-probabilities from its logits: the `n` likeliest tokens and the
/// single-letter ones, likeliest first, each once.
pub(crate) fn first_token(loaded: &Loaded, logits: &[f32], n: usize) -> Vec<(String, f64)> {
    let model = &loaded.model;
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let log_sum = max + logits.iter().map(|x| (*x as f64 - max).exp()).sum::<f64>().ln();
    let piece =
        |t: LlamaToken| String::from_utf8_lossy(&model.vocab().token_to_piece(t, false, None)).into_owned();
    let mut order: Vec<usize> = (0..logits.len()).collect();
    let n = n.min(order.len());
    if n > 0 && n < order.len() {
        order.select_nth_unstable_by(n - 1, |a, b| logits[*b].total_cmp(&logits[*a]));
    }
    let mut chosen: Vec<LlamaToken> = order[..n].iter().map(|i| LlamaToken(*i as i32)).collect();
    for t in loaded.letters.get_or_init(|| letter_tokens(model)) {
        if !chosen.contains(t) {
            chosen.push(*t);
        }
    }
    let mut out: Vec<(String, f64)> = chosen
        .into_iter()
        .filter(|t| (t.0 as usize) < logits.len())
        .map(|t| (piece(t), logits[t.0 as usize] as f64 - log_sum))
        .collect();
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out
}
