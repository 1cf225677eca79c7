//! The sessions a server holds. Each is a task that drives the core's session with the
//! model and a person who answers over HTTP; its log on disk is the source of truth
//! (events are written there first, then broadcast to whoever watches), so that a
//! restarted server lists every session and resumes those that were not over.

use crate::view::{State, View, state_name, under_way};
use rap_core::reply::question_index;
use rap_core::{Event, Outcome, Plan, Review, ReviewError, diff_plans};
use rap_log::SessionLog;
use rap_memory::Keeper;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::task::AbortHandle;

/// What a session's watchers get: its logged events (numbered as the lines of its log)
/// and the pieces of the model's reply as it is written.
#[derive(Debug, Clone)]
pub enum Msg {
    /// An event, exactly as its log line.
    Event {
        /// Its number: its line in the log, from 1.
        seq: u64,
        /// Its `type`.
        kind: &'static str,
        /// The log line.
        line: Arc<str>,
    },
    /// A piece of the reply being written.
    Delta {
        /// The text.
        text: Arc<str>,
    },
    /// The session's task ended: no more events until it is resumed.
    Closed,
}

/// What a new watcher of a session gets.
pub struct Subscription {
    /// The log's event lines with their types, as on disk.
    pub lines: Vec<(String, String)>,
    /// What comes after them.
    pub rx: broadcast::Receiver<Msg>,
    /// Whether more can come (the session has a task).
    pub alive: bool,
}

/// The answers handed to a waiting session, and where its task waits for them.
#[derive(Default)]
pub(crate) struct Control {
    pub(crate) answer: Option<oneshot::Sender<Vec<Option<String>>>>,
    /// Answers that came before the task asked for them (between the `asked` event and
    /// the person being called).
    pub(crate) early: Option<Vec<Option<String>>>,
    pub(crate) review: Option<mpsc::Sender<ReviewMsg>>,
    pub(crate) stop: Option<oneshot::Sender<()>>,
    pub(crate) task: Option<AbortHandle>,
}

pub(crate) type ReviewMsg = (Review, oneshot::Sender<Result<(), ReviewError>>);

pub(crate) struct Inner {
    pub(crate) log: SessionLog,
    pub(crate) seq: u64,
    pub(crate) view: View,
    pub(crate) control: Control,
}

/// One session of the server.
pub struct Live {
    /// The session's id (its log's name).
    pub id: String,
    pub(crate) path: PathBuf,
    inner: Mutex<Inner>,
    tx: broadcast::Sender<Msg>,
    /// The server's count of sessions the model works on (running), kept by `record`
    /// and `answer`: a session that waits for answers costs no model time.
    active: Arc<AtomicUsize>,
    /// Where what the person says is kept, when the memory is on.
    memory: Option<(MemoryOptions, Mutex<Keeper>)>,
}

/// Why an API call on a session was refused, with the status it maps to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// 404.
    NotFound(String),
    /// 409: not in the state the call needs.
    Conflict(String),
    /// 422: the request names what is not there or says what cannot be.
    Invalid(String),
    /// 429: too many sessions at once.
    Busy(String),
    /// 500: the disk failed.
    Internal(String),
}

impl Live {
    pub(crate) fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic elsewhere while holding the lock leaves a view that is still whole.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn new(
        log: SessionLog,
        seq: u64,
        view: View,
        active: Arc<AtomicUsize>,
        memory: Option<(MemoryOptions, Keeper)>,
    ) -> Arc<Live> {
        let (tx, _) = broadcast::channel(1024);
        if under_way(view.state) {
            active.fetch_add(1, Ordering::Relaxed);
        }
        Arc::new(Live {
            active,
            memory: memory.map(|(o, k)| (o, Mutex::new(k))),
            id: log.id(),
            path: log.path().to_path_buf(),
            inner: Mutex::new(Inner {
                log,
                seq,
                view,
                control: Control::default(),
            }),
            tx,
        })
    }

    /// Writes an event to the log, updates the view and tells the watchers.
    pub(crate) fn record(&self, event: &Event) {
        let mut inner = self.lock();
        let line = inner.log.write(event);
        if let Some(e) = inner.log.error() {
            inner.view.log_error = Some(e.to_string());
        }
        inner.seq += 1;
        let before = under_way(inner.view.state);
        inner.view.apply(event);
        match (before, under_way(inner.view.state)) {
            (true, false) => {
                self.active.fetch_sub(1, Ordering::Relaxed);
            }
            (false, true) => {
                self.active.fetch_add(1, Ordering::Relaxed);
            }
            _ => {}
        }
        let _ = self.tx.send(Msg::Event {
            seq: inner.seq,
            kind: event.kind(),
            line: line.into(),
        });
        drop(inner);
        // Kept after the log: the log is the truth, the memory learns from it.
        if let Some((options, keeper)) = &self.memory {
            let mut keeper = keeper.lock().unwrap_or_else(|e| e.into_inner());
            if let Err(e) = options.observe(&mut keeper, event) {
                self.lock().view.log_error = Some(format!("the household memory was not written: {e}"));
            }
        }
    }

    pub(crate) fn delta(&self, text: &str) {
        let _ = self.tx.send(Msg::Delta { text: text.into() });
    }

    /// The log's lines as they are on disk and a receiver of what comes after them, taken
    /// together so that nothing falls between.
    pub fn subscribe(&self) -> Result<Subscription, Refusal> {
        let inner = self.lock();
        let lines = rap_log::read_lines(&self.path).map_err(Refusal::Internal)?;
        Ok(Subscription {
            lines,
            rx: self.tx.subscribe(),
            alive: inner.control.task.is_some(),
        })
    }

    /// Whether the final plan was approved or edited by the person.
    pub fn approved(&self) -> bool {
        self.lock().view.outcome.as_ref().is_some_and(Outcome::approved)
    }

    /// The session log as it is on disk.
    pub fn log_text(&self) -> Result<String, String> {
        rap_log::read_text(&self.path)
    }

    /// The session as the API shows it.
    pub fn view(&self) -> Value {
        let inner = self.lock();
        let v = &inner.view;
        let plan = v.plans.last();
        let marks = |before: Option<&Plan>, after: Option<&Plan>| -> Value {
            match (before, after) {
                (Some(b), Some(a)) => json!(diff_plans(b, a).after),
                _ => Value::Null,
            }
        };
        // Which values of each changed step changed, so that the cell is marked too.
        let cells = |before: Option<&Plan>, after: Option<&Plan>| -> Value {
            match (before, after) {
                (Some(b), Some(a)) => json!(rap_core::plan::changed_keys(b, a)),
                _ => Value::Null,
            }
        };
        let n = v.plans.len();
        json!({
            "id": self.id,
            "command": v.command,
            "profile": v.profile,
            "state": v.state,
            "round": n,
            "plan": plan,
            // Against the previous round's plan: what the last answers changed.
            "plan_marks": marks(n.checked_sub(2).and_then(|i| v.plans.get(i)), plan),
            "plan_cells": cells(n.checked_sub(2).and_then(|i| v.plans.get(i)), plan),
            "initial_plan": v.plans.first(),
            // The final plan against the first, or against the plan the person rejected
            // when there was one: what the rejection changed.
            "final_marks": v.outcome.as_ref().and_then(|o| o.final_plan.as_ref())
                .map(|f| marks(v.rejected.as_ref().or(v.plans.first()), Some(f))).unwrap_or(Value::Null),
            "final_cells": v.outcome.as_ref().and_then(|o| o.final_plan.as_ref())
                .map(|f| cells(v.rejected.as_ref().or(v.plans.first()), Some(f))).unwrap_or(Value::Null),
            "compared_with": if v.rejected.is_some() { "rejected" } else { "first" },
            "rejected_plan": v.rejected,
            "analysis": v.analysis,
            "questions": v.waiting.iter().zip(v.given.iter().chain(std::iter::repeat(&None))).map(|(q, given)| {
                let mut item = json!({
                    "id": q.id, "text": q.text, "importance": q.importance, "reason": q.reason,
                    "answered": given.is_some(),
                });
                // The model's default, and the glance's choices, when there are.
                if let Some(o) = &q.otherwise {
                    item["otherwise"] = json!(o);
                }
                if !q.chosen.is_empty() {
                    item["chosen"] = json!(q.chosen);
                }
                if !q.options.is_empty() {
                    item["options"] = json!(q.options);
                }
                if let Some(answer) = given {
                    item["answer"] = json!(answer);
                }
                item
            }).collect::<Vec<_>>(),
            "answered": v.answered,
            "parked": v.parked,
            "household": self.memory.as_ref().map(|_| self.household()),
            "outcome": v.outcome,
            "events": inner.seq,
            "log_error": v.log_error,
        })
    }

    /// Takes the person's answers to waiting questions: `(question_id, answer)`, `None`
    /// (or a blank answer) to leave one to the robot. The session goes on once every
    /// question has an answer; until then the answers are kept and the session waits for
    /// the rest, unless `decline_rest` leaves them to the robot.
    pub fn answer(&self, answers: &[(String, Option<String>)], decline_rest: bool) -> Result<(), Refusal> {
        let mut inner = self.lock();
        if inner.view.state != State::Waiting || (inner.control.task.is_none() && !inner.view.parked) {
            return Err(Refusal::Conflict(format!(
                "The session is not waiting for answers (it is {}).",
                state_name(inner.view.state)
            )));
        }
        if answers.is_empty() && !decline_rest {
            return Err(Refusal::Invalid(
                "No answers: give some (question_id, answer), or send \"decline_rest\": true to leave every question to the robot.".into(),
            ));
        }
        let mut given = inner.view.given.clone();
        given.resize(inner.view.waiting.len(), None);
        let mut seen = Vec::new();
        for (id, answer) in answers {
            let i = question_index(&inner.view.waiting, id).map_err(Refusal::Invalid)?;
            if seen.contains(&i) {
                return Err(Refusal::Invalid(format!(
                    "The question {id:?} is answered twice."
                )));
            }
            seen.push(i);
            given[i] = Some(answer.clone().filter(|a| !a.trim().is_empty()));
        }
        if !decline_rest && given.iter().any(Option::is_none) {
            // Kept: the rest may come in a later request.
            inner.view.given = given;
            return Ok(());
        }
        let ordered: Vec<Option<String>> = given.into_iter().map(Option::flatten).collect();
        match inner.control.answer.take() {
            Some(tx) => {
                let _ = tx.send(ordered);
            }
            None => inner.control.early = Some(ordered),
        }
        // Shown at once; the `answered` event follows. The model works on it again: it
        // counts against the limit (an answered session is never refused).
        inner.view.state = State::Running;
        inner.view.waiting_since = None;
        self.active.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// Passes the person's review to the session and waits for it to be taken.
    pub async fn review(&self, review: Review) -> Result<(), Refusal> {
        let sender = {
            let inner = self.lock();
            if inner.view.state != State::Finished {
                return Err(Refusal::Conflict(format!(
                    "There is no final plan to review (the session is {}).",
                    state_name(inner.view.state)
                )));
            }
            inner.control.review.clone()
        };
        let Some(sender) = sender else {
            return Err(Refusal::Conflict("The plan was already reviewed.".into()));
        };
        let (tx, rx) = oneshot::channel();
        sender
            .send((review, tx))
            .await
            .map_err(|_| Refusal::Conflict("The plan was already reviewed.".into()))?;
        match rx.await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e @ (ReviewError::NoReason | ReviewError::EmptyPlan))) => {
                Err(Refusal::Invalid(capital(&e)))
            }
            Ok(Err(e)) => Err(Refusal::Conflict(capital(&e))),
            Err(_) => Err(Refusal::Conflict(
                "The session stopped before the review was taken.".into(),
            )),
        }
    }

    /// Stops a session that is running or waiting; returns once it has stopped.
    pub async fn stop(&self) -> Result<(), Refusal> {
        let mut rx = self.tx.subscribe();
        {
            let mut inner = self.lock();
            let over = matches!(inner.view.state, State::Finished | State::Failed | State::Stopped);
            match inner.control.stop.take() {
                Some(stop) if !over => {
                    let _ = stop.send(());
                }
                other => {
                    inner.control.stop = other;
                    return Err(Refusal::Conflict(format!(
                        "The session is already over (it is {}).",
                        state_name(inner.view.state)
                    )));
                }
            }
        }
        loop {
            match rx.recv().await {
                Ok(Msg::Closed) | Err(broadcast::error::RecvError::Closed) => return Ok(()),
                _ => {}
            }
        }
    }

    /// The household the session keeps what it learns in.
    pub fn household(&self) -> String {
        self.memory
            .as_ref()
            .map(|(_, k)| {
                k.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .household()
                    .to_string()
            })
            .unwrap_or_default()
    }

    /// Whether it waits for answers longer than `limit` with a task: then it is parked.
    pub(crate) fn idle_for(&self, limit: Duration) -> bool {
        let inner = self.lock();
        inner.view.state == State::Waiting
            && inner.control.task.is_some()
            && inner.view.waiting_since.is_some_and(|t| t.elapsed() >= limit)
    }

    /// Ends the task of a session that waits (its log stays; answering resumes it).
    pub(crate) fn park(&self) {
        let task = {
            let mut inner = self.lock();
            inner.view.parked = true;
            inner.control.task.take()
        };
        if let Some(task) = task {
            task.abort();
            self.closed();
        }
    }

    /// Whether it is parked.
    pub fn parked(&self) -> bool {
        self.lock().view.parked
    }

    pub(crate) fn closed(&self) {
        let mut inner = self.lock();
        inner.control = Control::default();
        let _ = self.tx.send(Msg::Closed);
    }
}

fn capital(e: &ReviewError) -> String {
    let s = e.to_string();
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect::<String>() + ".")
        .unwrap_or_default()
}

/// The household memory a server's sessions share (the same as `rap ros`'s).
pub use rap_memory::Shared as MemoryOptions;
