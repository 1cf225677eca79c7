//! The narrow interface to the person who answers questions, and the loop that connects a
//! session to a model and a person.

use crate::model::{BoxFuture, Model};
use crate::session::{Action, Ask, Event, Outcome, Session};

/// Someone who answers the model's questions: a person at a terminal, a script, or a
/// simulated person.
pub trait Person: Send {
    /// Answers the questions in `ask`, one entry per question, `None` (or empty) to decline.
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>>;
}

/// A person who declines every question, as in Experiment 2's baseline.
#[derive(Debug, Clone, Copy, Default)]
pub struct Refuser;

impl Person for Refuser {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        let n = ask.questions.len();
        Box::pin(async move { vec![None; n] })
    }
}

/// Runs a session to its end: each model call and each round of answers, with every event
/// passed to `on_event` as it happens. The session stays usable afterwards (and if this
/// future is dropped midway, [`Session::snapshot`] tells what was done).
pub async fn drive(
    session: &mut Session,
    model: &dyn Model,
    person: &mut dyn Person,
    on_event: &mut (dyn FnMut(&Event) + Send),
) -> Outcome {
    loop {
        let events = match session.next_action() {
            Action::Done(outcome) => return *outcome,
            Action::CallModel(request) => {
                on_event(&session.request_event());
                match model.chat(&request).await {
                    Ok(reply) => session.on_model_reply(reply),
                    Err(err) => session.on_model_error(&err),
                }
            }
            Action::AskPerson(ask) => {
                let answers = person.answer(&ask).await;
                session.on_answers(answers)
            }
        };
        for e in &events {
            on_event(e);
        }
    }
}
