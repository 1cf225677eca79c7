//! What the API shows of a session, rebuilt from its events: the view a restarted
//! server replays from a log is the one a live session kept.

use rap_core::{Event, Outcome, Plan, Question};
use serde::Serialize;
use serde_json::{Value, json};
use std::time::Instant;

/// Where a session stands, as the API reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum State {
    /// The model is at work.
    Running,
    /// Waiting for the person's answers.
    Waiting,
    /// Over, with a final plan.
    Finished,
    /// Over without one: it failed.
    Failed,
    /// Over without one: stopped (`DELETE`, or the server's Ctrl-C before a restart
    /// could resume it).
    Stopped,
}

/// What the API shows of a session, kept up to date from its events.
#[derive(Debug, Clone)]
pub(crate) struct View {
    pub(crate) command: String,
    pub(crate) profile: String,
    pub(crate) state: State,
    pub(crate) plans: Vec<Plan>,
    pub(crate) analysis: String,
    pub(crate) waiting: Vec<Question>,
    /// The answers given so far to the waiting questions (`Some(None)`: left to the
    /// robot), kept until every one has one.
    pub(crate) given: Vec<Option<Option<String>>>,
    pub(crate) answered: Vec<Value>,
    pub(crate) outcome: Option<Outcome>,
    pub(crate) log_error: Option<String>,
    /// When the session began to wait for answers.
    pub(crate) waiting_since: Option<Instant>,
    /// Whether it waited so long that its task was ended (`--idle-timeout`); answering
    /// it resumes it from its log.
    pub(crate) parked: bool,
    /// The plan the person last rejected, which the next final plan is compared with.
    pub(crate) rejected: Option<Plan>,
}

impl View {
    pub(crate) fn new() -> View {
        View {
            command: String::new(),
            profile: String::new(),
            state: State::Running,
            plans: Vec::new(),
            analysis: String::new(),
            waiting: Vec::new(),
            given: Vec::new(),
            answered: Vec::new(),
            outcome: None,
            log_error: None,
            rejected: None,
            waiting_since: None,
            parked: false,
        }
    }

    pub(crate) fn apply(&mut self, event: &Event) {
        match event {
            Event::Started { command, profile, .. } => {
                self.command = command.clone();
                self.profile = profile.clone();
            }
            Event::Request { .. } | Event::Judging { .. } => self.state = State::Running,
            Event::Plan { plan, analysis, .. } => {
                self.plans.push(plan.clone());
                self.analysis = analysis.clone();
            }
            Event::Asked { questions, .. } => {
                self.waiting = questions.clone();
                self.given = vec![None; questions.len()];
                self.state = State::Waiting;
                self.waiting_since = Some(Instant::now());
            }
            Event::Recalled { round, answers } => {
                for r in answers {
                    self.answered.push(json!({
                        "round": round, "question": r.question, "answer": r.answer,
                        "remembered": true, "memory": r.memory,
                    }));
                }
            }
            Event::Answered { round, answers } => {
                for (q, qa) in self.waiting.iter().zip(answers) {
                    self.answered.push(json!({
                        "round": round, "id": q.id, "question": qa.question, "answer": qa.answer,
                    }));
                }
                self.waiting.clear();
                self.given.clear();
                self.state = State::Running;
            }
            Event::Reviewed { decision, reason, .. } => {
                if *decision == rap_core::ReviewDecision::Rejected {
                    self.rejected = self.outcome.as_ref().and_then(|o| o.final_plan.clone());
                    // The rejection is part of the conversation: why the plan changes.
                    self.answered.push(json!({
                        "round": self.plans.len(), "review": "rejected",
                        "question": "Your review of the plan", "answer": reason,
                    }));
                    self.outcome = None;
                    self.state = State::Running;
                }
            }
            // A run that failed goes back to the model (a `finished` follows otherwise).
            Event::Executed { .. } => {
                self.outcome = None;
                self.state = State::Running;
            }
            Event::Finished { outcome } => {
                self.waiting.clear();
                self.given.clear();
                self.state = if outcome.final_plan.is_some() {
                    State::Finished
                } else if outcome.finished == rap_core::FinishReason::Interrupted {
                    State::Stopped
                } else {
                    State::Failed
                };
                if let Some(plan) = &outcome.final_plan
                    && self.plans.last() != Some(plan)
                {
                    self.plans.push(plan.clone());
                }
                self.outcome = Some((**outcome).clone());
            }
            // A question of the model's the person was not asked, and why: part of the
            // conversation (one a later round asks, or one asked before, is not).
            Event::Skipped {
                round,
                question,
                reason,
                otherwise,
            } if !matches!(
                reason,
                rap_core::session::SkipReason::AlreadyAsked | rap_core::session::SkipReason::OverRoundLimit
            ) =>
            {
                self.answered.push(json!({
                    "round": round, "question": question, "skipped": reason.told_person(),
                    "otherwise": otherwise,
                }));
            }
            Event::Reply { .. }
            | Event::Repair { .. }
            | Event::Skipped { .. }
            | Event::Unstated { .. }
            | Event::Confirmed { .. } => {}
        }
    }
}

/// Whether a session in this state counts against `--max-sessions`: only one the model
/// works on; one that waits for answers or a review does not.
pub(crate) fn under_way(s: State) -> bool {
    matches!(s, State::Running)
}

/// The state's name, as in JSON.
pub(crate) fn state_name(s: State) -> &'static str {
    match s {
        State::Running => "running",
        State::Waiting => "waiting",
        State::Finished => "finished",
        State::Failed => "failed",
        State::Stopped => "stopped",
    }
}
