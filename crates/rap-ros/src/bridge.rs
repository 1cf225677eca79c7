//! `rap ros`: a long-running bridge between rosbridge topics and the planner. Commands
//! come on one topic and are planned one at a time, in order; each question goes out as
//! a message of its own and answers come back on another topic; status events and, once
//! approved, the final plan go out on theirs. The person is whatever the robot uses to
//! talk (a speech node, a tablet). The link reconnects by itself; a session goes on
//! across a rosbridge restart.

use crate::link::{Link, LinkSender};
use crate::protocol::{AnswerMsg, answer_msg, review_msg};
use rap_core::reply::question_index;
use rap_core::{Ask, BoxFuture, Event, Model, Outcome, Person, Review, Session, SessionConfig, drive};
use rap_log::SessionLog;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::sync::Arc;
use tokio::sync::mpsc;

/// The topics of the bridge.
#[derive(Debug, Clone)]
pub struct Topics {
    /// Commands in (`/rap/command`).
    pub command: String,
    /// Questions out, one message each (`/rap/question`).
    pub question: String,
    /// Answers in (`/rap/answer`).
    pub answer: String,
    /// Status events out (`/rap/status`).
    pub status: String,
    /// The approved plan out (`/rap/plan`; its envelope on `<plan>/envelope`).
    pub plan: String,
    /// Reviews in (`/rap/review`).
    pub review: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            command: "/rap/command".into(),
            question: "/rap/question".into(),
            answer: "/rap/answer".into(),
            status: "/rap/status".into(),
            plan: "/rap/plan".into(),
            review: "/rap/review".into(),
        }
    }
}

/// How the bridge runs.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// rosbridge's WebSocket, e.g. `ws://robot:9090`.
    pub url: String,
    /// The topics.
    pub topics: Topics,
    /// Where session logs go.
    pub sessions_dir: PathBuf,
    /// What every session starts from; the command is the one received.
    pub session: SessionConfig,
    /// Approve final plans without a review message.
    pub yes: bool,
    /// The household memory every session uses and adds to, when it is on.
    pub memory: Option<rap_memory::Shared>,
    /// Calibrated clarification: each command's options are scored before its first plan.
    pub calibration: Option<rap_core::clarify::Calibration>,
}

/// The messages of the bridge, split by topic.
struct Inbox {
    commands: mpsc::UnboundedReceiver<String>,
    answers: mpsc::UnboundedReceiver<String>,
    reviews: mpsc::UnboundedReceiver<String>,
}

/// Runs the bridge until the future is dropped. Each finished session's outcome is
/// handed to `on_done` (for tests and logs).
pub async fn run(model: Arc<dyn Model>, cfg: BridgeConfig, mut on_done: impl FnMut(&Outcome)) {
    let t = cfg.topics.clone();
    let Link {
        sender,
        mut incoming,
        guard: _guard,
        ..
    } = Link::spawn(
        &cfg.url,
        vec![
            t.question.clone(),
            t.status.clone(),
            t.plan.clone(),
            format!("{}/envelope", t.plan),
        ],
        vec![t.command.clone(), t.answer.clone(), t.review.clone()],
    );
    let out = Publisher {
        sender,
        status: t.status.clone(),
    };
    let (cmd_tx, commands) = mpsc::unbounded_channel();
    let (ans_tx, answers) = mpsc::unbounded_channel();
    let (rev_tx, reviews) = mpsc::unbounded_channel();
    // The dispatcher: each message to the queue of its topic; commands are queued (one
    // session at a time) and told so.
    let dispatch = {
        let (out, t) = (out.clone(), t.clone());
        tokio::spawn(async move {
            let mut queued = 0u64;
            while let Some((topic, data)) = incoming.recv().await {
                if topic == t.command {
                    if data.trim().is_empty() {
                        out.status(json!({"state": "error", "message": "An empty command was ignored."}));
                        continue;
                    }
                    queued += 1;
                    out.status(json!({"state": "queued", "command": data.trim(), "number": queued}));
                    let _ = cmd_tx.send(data.trim().to_string());
                } else if topic == t.answer {
                    let _ = ans_tx.send(data);
                } else if topic == t.review {
                    let _ = rev_tx.send(data);
                }
            }
        })
    };
    let mut inbox = Inbox {
        commands,
        answers,
        reviews,
    };
    while let Some(command) = inbox.commands.recv().await {
        let outcome = session(model.as_ref(), &cfg, &out, &mut inbox, command).await;
        on_done(&outcome);
    }
    dispatch.abort();
}

/// Publishes on the bridge's topics.
#[derive(Clone)]
struct Publisher {
    sender: LinkSender,
    status: String,
}

impl Publisher {
    fn send(&self, topic: &str, data: &str) {
        self.sender.publish(topic, data);
    }

    fn status(&self, v: Value) {
        self.send(&self.status, &v.to_string());
    }
}

/// The person on the robot's side: questions out, answers in.
struct RosPerson<'a> {
    out: &'a Publisher,
    answers: &'a mut mpsc::UnboundedReceiver<String>,
    question_topic: String,
    session: String,
}

impl Person for RosPerson<'_> {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        Box::pin(async move {
            for q in &ask.questions {
                let msg = json!({
                    "session": self.session, "round": ask.round, "id": q.id, "text": q.text,
                    "importance": q.importance, "reason": q.reason,
                });
                self.out.send(&self.question_topic, &msg.to_string());
            }
            let mut answers: Vec<Option<Option<String>>> = vec![None; ask.questions.len()];
            while answers.iter().any(Option::is_none) {
                let Some(data) = self.answers.recv().await else {
                    break;
                };
                match answer_msg(&data) {
                    AnswerMsg::Next(a) => {
                        if let Some(slot) = answers.iter_mut().find(|s| s.is_none()) {
                            *slot = Some(a);
                        }
                    }
                    AnswerMsg::ById(items) => {
                        for (id, a) in items {
                            match question_index(&ask.questions, &id) {
                                Ok(i) => answers[i] = Some(a),
                                Err(message) => self.out.status(json!({
                                    "session": self.session, "state": "error", "message": message,
                                })),
                            }
                        }
                    }
                }
            }
            answers.into_iter().map(Option::flatten).collect()
        })
    }
}

/// A short status message for an event.
fn status_of(session: &str, e: &Event) -> Value {
    let v = serde_json::to_value(e).unwrap_or(Value::Null);
    let mut s = json!({"session": session, "event": e.kind(), "round": v.get("round")});
    match e {
        Event::Plan {
            plan,
            nothing_missing,
            ..
        } => {
            s["steps"] = json!(plan.steps.len());
            s["nothing_missing"] = json!(nothing_missing);
        }
        Event::Asked { questions, .. } => {
            s["state"] = json!("waiting");
            s["questions"] = json!(questions.len());
        }
        Event::Request { .. } => s["state"] = json!("running"),
        Event::Finished { outcome } => {
            s["finished"] = json!(outcome.finished);
            s["failure"] = json!(outcome.failure);
            s["state"] = json!(if outcome.final_plan.is_some() {
                "finished"
            } else {
                "failed"
            });
        }
        Event::Reviewed { decision, .. } => s["decision"] = json!(decision),
        _ => {}
    }
    s
}

/// One session from a command to its end (and, with a final plan, its review).
async fn session(
    model: &dyn Model,
    cfg: &BridgeConfig,
    out: &Publisher,
    inbox: &mut Inbox,
    command: String,
) -> Outcome {
    let mut log = match SessionLog::create(&cfg.sessions_dir) {
        Ok(l) => Some(l),
        Err(e) => {
            out.status(json!({"state": "error", "message": e}));
            None
        }
    };
    let id = log.as_ref().map(SessionLog::id).unwrap_or_default();
    // What the household told before; a memory that cannot be read is said, and the
    // session goes on without it.
    let mut keeper = None;
    let memory = match &cfg.memory {
        Some(m) => {
            match m.memory(&m.household) {
                Ok(mem) => {
                    keeper = Some(rap_memory::Keeper::new(&m.household, &id));
                    mem
                }
                Err(e) => {
                    out.status(json!({"session": id, "state": "error", "message": format!("the household memory: {e}")}));
                    Default::default()
                }
            }
        }
        None => Default::default(),
    };
    let clarify = match &cfg.calibration {
        Some(cal) => {
            match rap_core::clarify::clarify_for(cal, model, cfg.session.scene.as_deref(), &command).await {
                Ok(c) => Some(c),
                Err(why) => {
                    out.status(json!({"session": id, "state": "error", "message": why.to_string()}));
                    None
                }
            }
        }
        None => None,
    };
    let (mut s, started) = Session::new(SessionConfig {
        command,
        memory,
        clarify,
        ..cfg.session.clone()
    });
    // Every event is logged, then told on the status topic, then taught to the memory.
    let mut record = |e: &Event| {
        if let Some(l) = log.as_mut() {
            l.write(e);
        }
        out.status(status_of(&id, e));
        if let (Some(m), Some(k)) = (&cfg.memory, keeper.as_mut())
            && let Err(why) = m.observe(k, e)
        {
            out.status(json!({"session": id, "state": "error", "message": why.to_string()}));
        }
    };
    started.iter().for_each(&mut record);
    let mut person = RosPerson {
        out,
        answers: &mut inbox.answers,
        question_topic: cfg.topics.question.clone(),
        session: id.clone(),
    };
    let outcome = loop {
        let outcome = drive(&mut s, model, &mut person, &mut record).await;
        if outcome.final_plan.is_none() || outcome.review.is_some() {
            break outcome;
        }
        // The review: --yes, or a message on the review topic.
        let review = if cfg.yes {
            Review::Approve
        } else {
            out.status(json!({"session": id, "state": "review", "plan": outcome.final_plan}));
            loop {
                let Some(data) = inbox.reviews.recv().await else {
                    return outcome;
                };
                match review_msg(&data) {
                    Ok(r) => break r,
                    Err(why) => out.status(json!({"session": id, "state": "error", "message": why})),
                }
            }
        };
        match s.on_review(review) {
            Ok(events) => events.iter().for_each(&mut record),
            Err(e) => {
                out.status(json!({"session": id, "state": "error", "message": e.to_string()}));
                break outcome;
            }
        }
        if let rap_core::Action::Done(o) = s.next_action() {
            break *o;
        }
    };
    if let Some(plan) = outcome.final_plan.as_ref().filter(|_| outcome.approved()) {
        out.send(&cfg.topics.plan, &plan.to_json_text());
        out.send(
            &format!("{}/envelope", cfg.topics.plan),
            &envelope(&outcome, &model.describe()),
        );
    }
    outcome
}

/// The envelope of an approved outcome, as `rap export --to json` writes it.
pub fn envelope(outcome: &Outcome, model: &str) -> String {
    let mut result = serde_json::to_value(outcome).unwrap_or(Value::Null);
    result["model"] = json!(model);
    match rap_export::plan_from_text(&result.to_string()) {
        Ok(source) => {
            rap_export::export(source, rap_export::Format::Json, &Default::default())
                .remove(0)
                .1
        }
        Err(_) => String::new(),
    }
}
