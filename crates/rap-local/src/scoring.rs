//! Scoring: the first token's exact distribution for calibrated clarification. After the
//! prompt is decoded, the logits at its last position are turned into log-probabilities
//! (a log-softmax over the whole vocabulary, in f64); the request gets the `n` likeliest
//! tokens and every token that is one capital letter alone (A to Z, with or without a
//! leading space), so that each option's letter has its exact score, not only those in a
//! top list.

use llama_cpp_2::model::LlamaModel;
use llama_cpp_2::token::LlamaToken;

/// The first token's log-probabilities from its logits: the `n` likeliest tokens and the
/// single-letter ones, likeliest first, each once.
pub(crate) fn first_token(model: &LlamaModel, logits: &[f32], n: usize) -> Vec<(String, f64)> {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let log_sum = max + logits.iter().map(|x| (*x as f64 - max).exp()).sum::<f64>().ln();
    let mut order: Vec<usize> = (0..logits.len()).collect();
    order.sort_by(|a, b| logits[*b].total_cmp(&logits[*a]));
    let piece = |i: usize| -> String {
        String::from_utf8_lossy(&model.vocab().token_to_piece(LlamaToken(i as i32), false, None)).into_owned()
    };
    let mut out: Vec<(String, f64)> = Vec::new();
    let mut taken = vec![false; logits.len()];
    for &i in order.iter().take(n) {
        taken[i] = true;
        out.push((piece(i), logits[i] as f64 - log_sum));
    }
    for (i, t) in taken.iter_mut().enumerate() {
        if *t {
            continue;
        }
        let p = piece(i);
        let bare = p.trim();
        if bare.len() == 1 && bare.chars().all(|c| c.is_ascii_uppercase()) && p.len() <= 2 {
            *t = true;
            out.push((p, logits[i] as f64 - log_sum));
        }
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out
}
