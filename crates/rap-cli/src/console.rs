//! The person at the console: questions on standard error, answers from standard input.
//! At a terminal each question gets a prompt; piped, one line answers one question. Also
//! the line that counts a reply as the model writes it ([`ShowWriting`]).

use crate::render::plan_table;
use rap_core::{Ask, BoxFuture, Person, QA};
use std::io::Write;
use std::sync::{Arc, Mutex};

/// The answers typed so far in the current round, readable from outside, so that an
/// interrupted round's answers still reach the session log.
pub type Typed = Arc<Mutex<Vec<QA>>>;

/// Reads answers from standard input.
#[derive(Debug)]
pub struct ConsolePerson {
    interactive: bool,
    width: Option<u16>,
    eof: bool,
    typed: Typed,
}

impl ConsolePerson {
    /// `interactive` when standard input is a terminal; `width` for the plan table.
    pub fn new(interactive: bool, width: Option<u16>, typed: Typed) -> Self {
        ConsolePerson {
            interactive,
            width,
            eof: false,
            typed,
        }
    }
}

/// The longest answer passed on, in characters: a pasted page would crowd the model's
/// context out; what is cut is said.
pub const MAX_ANSWER_CHARS: usize = 2000;

/// One line from standard input, read off the async runtime so that Ctrl-C still
/// reaches the session while the person types. `None` at end of input. Bytes that are
/// not UTF-8 become U+FFFD rather than ending the input.
pub(crate) async fn read_line() -> Option<String> {
    tokio::task::spawn_blocking(|| {
        use std::io::BufRead;
        let mut bytes = Vec::new();
        match std::io::stdin().lock().read_until(b'\n', &mut bytes) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(
                String::from_utf8_lossy(&bytes)
                    .trim_end_matches(['\r', '\n'])
                    .to_string(),
            ),
        }
    })
    .await
    .ok()
    .flatten()
}

/// An answer within [`MAX_ANSWER_CHARS`], and whether it had to be cut.
fn bounded(line: String) -> (String, bool) {
    match line.char_indices().nth(MAX_ANSWER_CHARS) {
        Some((cut, _)) => (line[..cut].to_string(), true),
        None => (line, false),
    }
}

impl ConsolePerson {
    /// The next line typed or piped, within [`MAX_ANSWER_CHARS`] (saying so when it was
    /// cut); `None` once input has ended. Piped, it is echoed, or `blank` when empty.
    async fn next_answer(&mut self, blank: &str) -> Option<String> {
        let mut err = std::io::stderr();
        let _ = err.flush();
        let line = if self.eof { None } else { read_line().await };
        if line.is_none() {
            self.eof = true;
        }
        let line = line.map(|l| {
            let (l, cut) = bounded(l);
            if cut {
                let _ = writeln!(
                    err,
                    "(the answer was cut to its first {MAX_ANSWER_CHARS} characters)"
                );
            }
            l
        });
        if !self.interactive {
            let shown = line.as_deref().filter(|l| !l.trim().is_empty()).unwrap_or(blank);
            let _ = writeln!(err, "{shown}");
        }
        line
    }
}

impl Person for ConsolePerson {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        Box::pin(async move {
            let mut err = std::io::stderr();
            let glance = ask.questions.first().filter(|q| !q.chosen.is_empty());
            if self.interactive {
                let _ = writeln!(
                    err,
                    "\nPlan after round {}:\n{}",
                    ask.round,
                    plan_table(&ask.plan, None, self.width)
                );
                if glance.is_none() {
                    let _ = writeln!(err, "\nWhat is still missing:\n{}\n", ask.analysis);
                    let _ = writeln!(
                        err,
                        "Answer each question (press Enter alone to leave it to the robot):"
                    );
                }
            }
            if let Some(q) = glance {
                // One glance at the model's own choices, one per line, one answer.
                let _ = writeln!(err, "\nBefore the plan is final, what the robot chose itself:");
                for (i, c) in q.chosen.iter().enumerate() {
                    let _ = writeln!(err, "  {}. {}", i + 1, c.text);
                }
                let _ = write!(
                    err,
                    "Say what to change (by number), or press Enter to keep them.\n> "
                );
                return vec![self.next_answer("(kept)").await];
            }
            if let Ok(mut t) = self.typed.lock() {
                t.clear();
            }
            let mut answers = Vec::with_capacity(ask.questions.len());
            for (i, q) in ask.questions.iter().enumerate() {
                let from = if q.from_check {
                    " (from the world check)"
                } else {
                    ""
                };
                if q.options.is_empty() {
                    let shown = rap_core::reply::with_otherwise(&q.text, q.otherwise.as_deref());
                    let _ = write!(err, "Q{}{from}: {shown}\n> ", i + 1);
                } else {
                    // A multiple choice: one choice a line; a letter stands for its choice.
                    let _ = writeln!(err, "Q{}{from}: {}", i + 1, rap_core::clarify::QUESTION_PREFIX);
                    for (k, o) in q.options.iter().enumerate() {
                        let _ = writeln!(err, "  {}) {o}", rap_core::clarify::label(k));
                    }
                    let _ = write!(err, "Type a letter, or say it in your own words.\n> ");
                }
                let line = self.next_answer("(declined)").await;
                if let Ok(mut t) = self.typed.lock() {
                    t.push(QA {
                        question: q.text.clone(),
                        answer: line.clone().filter(|l| !l.trim().is_empty()),
                        from_check: q.from_check,
                        confirms: q.confirms,
                        remembered: false,
                    });
                }
                answers.push(line);
            }
            answers
        })
    }
}

/// A model whose reply is counted on one terminal line as it is written ("the model is
/// writing: 1,234 characters"), so that a slow model does not look stuck. The line is
/// cleared when the reply is complete. Only for a terminal: piped, nothing is shown.
pub struct ShowWriting<M> {
    /// The model that writes.
    pub inner: M,
}

/// The progress line for `chars` characters written.
pub fn writing_line(chars: usize) -> String {
    format!("\r  the model is writing: {chars} characters\x1b[K")
}

impl<M: std::ops::Deref<Target = dyn rap_core::Model> + Send + Sync> rap_core::Model for ShowWriting<M> {
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn results_key(&self) -> String {
        self.inner.results_key()
    }

    fn supports_json_schema(&self) -> bool {
        self.inner.supports_json_schema()
    }

    /// The pieces are counted on the line; the caller's sink gets the whole text at the end.
    fn chat_streaming<'a>(
        &'a self,
        request: &'a rap_core::ChatRequest,
        whole: rap_core::TextSink<'a>,
    ) -> rap_core::BoxFuture<'a, Result<rap_core::ChatResponse, rap_core::ModelError>> {
        Box::pin(async move {
            use std::sync::atomic::{AtomicUsize, Ordering};
            let chars = AtomicUsize::new(0);
            let on_text = |piece: &str| {
                let added = piece.chars().count();
                let before = chars.fetch_add(added, Ordering::Relaxed);
                // Redrawn each time the count passes a multiple of 40, not every token.
                if (before + added) / 40 != before / 40 {
                    eprint!("{}", writing_line(before + added));
                }
            };
            let reply = self.inner.chat_streaming(request, &on_text).await;
            if chars.load(Ordering::Relaxed) >= 40 {
                eprint!("\r\x1b[K");
            }
            if let Ok(r) = &reply {
                whole(&r.text);
            }
            reply
        })
    }
}
