//! The person at the console: questions on standard error, answers from standard input.
//! At a terminal each question gets a prompt; piped, one line answers one question.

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

/// One line from standard input, read off the async runtime so that Ctrl-C still
/// reaches the session while the person types. `None` at end of input.
async fn read_line() -> Option<String> {
    tokio::task::spawn_blocking(|| {
        let mut line = String::new();
        match std::io::stdin().read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(line.trim_end_matches(['\r', '\n']).to_string()),
        }
    })
    .await
    .ok()
    .flatten()
}

impl Person for ConsolePerson {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        Box::pin(async move {
            let mut err = std::io::stderr();
            if self.interactive {
                let _ = writeln!(
                    err,
                    "\nPlan after round {}:\n{}",
                    ask.round,
                    plan_table(&ask.plan, None, self.width)
                );
                let _ = writeln!(err, "\nWhat is still missing:\n{}\n", ask.analysis);
                let _ = writeln!(
                    err,
                    "Answer each question (press Enter alone to leave it to the robot):"
                );
            }
            if let Ok(mut t) = self.typed.lock() {
                t.clear();
            }
            let mut answers = Vec::with_capacity(ask.questions.len());
            for (i, q) in ask.questions.iter().enumerate() {
                let _ = write!(err, "Q{}: {}\n> ", i + 1, q.text);
                let _ = err.flush();
                let line = if self.eof { None } else { read_line().await };
                if line.is_none() {
                    self.eof = true;
                }
                if !self.interactive {
                    let _ = writeln!(
                        err,
                        "{}",
                        line.as_deref()
                            .filter(|l| !l.trim().is_empty())
                            .unwrap_or("(declined)")
                    );
                }
                if let Ok(mut t) = self.typed.lock() {
                    t.push(QA {
                        question: q.text.clone(),
                        answer: line.clone().filter(|l| !l.trim().is_empty()),
                    });
                }
                answers.push(line);
            }
            answers
        })
    }
}
