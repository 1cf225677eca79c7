//! The plan-analyse-ask loop as a state machine with no I/O.
//!
//! The session says what it needs next ([`Session::next_action`]): a model call, the
//! person's answers, or nothing because it is done. A front-end does that work and feeds
//! the result back (`on_model_reply`, `on_model_error`, `on_answers`); every change is
//! returned as [`Event`]s, which front-ends show and log.

use crate::check::{Finding, FindingKind, Known, check};
use crate::facts::{Fact, fact_of, fact_of_finding};
use crate::memory::{Memory, Recall};
use crate::model::{ChatMessage, ChatRequest, ChatResponse, ModelError, ReplyFormat, Role, Usage};
use crate::plan::Plan;
use crate::profile::RobotProfile;
use crate::prompt::{self, QA, RoundNotes, Strategy};
use crate::reply::{
    DiagCode, Diagnostic, Importance, ParsedReply, Question, ReplyBounds, parse_reply, reply_schema,
};
use crate::safety::{Level as SafetyLevel, SafetyFinding};
use serde::{Deserialize, Serialize};

/// How a safety rule's question to the person begins (such a question is never answered
/// from memory, nor its answer kept: leave to run a hazard is given each time).
pub const SAFETY_PREFIX: &str = "For safety:";

/// The name the structured reply's schema is sent under (backends that bound it
/// themselves, as the embedded model does, recognise it by this name).
pub const REPLY_SCHEMA_NAME: &str = "rap_reply";

/// Which questions reach the person, by the importance the model gives them (questions
/// without one count as useful; the world check's are critical).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AskLevel {
    /// Only critical questions.
    Critical,
    /// Critical and useful ones: optional preferences are settled by the model's default.
    #[default]
    Useful,
    /// Every question.
    All,
}

impl AskLevel {
    /// Whether a question of this importance is asked.
    pub fn admits(self, importance: Option<Importance>) -> bool {
        let i = importance.unwrap_or(Importance::Useful);
        match self {
            AskLevel::All => true,
            AskLevel::Useful => i != Importance::Optional,
            AskLevel::Critical => i == Importance::Critical,
        }
    }
}

/// Limits on how long a session may go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Budget {
    /// Most plans the model may make.
    pub max_rounds: u32,
    /// Most questions the person may be asked in all, when limited.
    pub max_questions: Option<u32>,
    /// How often a reply without a usable plan is sent back to be fixed before giving up.
    pub max_repairs: u32,
    /// Which questions reach the person; the rest are left to the model's defaults.
    #[serde(default)]
    pub ask: AskLevel,
    /// Most questions in one round, the most important first.
    #[serde(default)]
    pub questions_per_round: Option<u32>,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            max_rounds: 5,
            max_questions: None,
            max_repairs: 2,
            ask: AskLevel::All,
            questions_per_round: None,
        }
    }
}

/// Everything a session starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// The person's command.
    pub command: String,
    /// How prompts are built.
    pub strategy: Strategy,
    /// The robot and its initial state.
    pub profile: RobotProfile,
    /// What the robot knows is there, if anything.
    pub scene: Option<String>,
    /// Limits.
    pub budget: Budget,
    /// Sampling temperature.
    pub temperature: f32,
    /// Most tokens per reply, when limited.
    pub max_tokens: Option<u32>,
    /// Whether the model can be held to a JSON Schema (else plain JSON mode is asked for).
    /// Only the `compact` strategy asks for structured replies.
    pub json_schema: bool,
    /// Whether the world check runs on every plan: its missing facts are asked, its
    /// inconsistencies sent back to the model. Off in [`SessionConfig::new`] (the paper
    /// has no check); the command turns it on.
    pub check: bool,
    /// Whether the check's missing facts are put to the person as its own questions
    /// (`--check-asks`); by default they go to the model, which asks or assumes.
    pub check_asks: bool,
    /// Whether the model, as a judge, is asked one question about the final plan's
    /// safety (`--safety-judge`); its answer is a note of layer `judge`.
    pub safety_judge: bool,
    /// Whether the `paper` prompt asks for each question's importance (`[critical]` ...),
    /// so that `Budget::ask` can leave preferences to the model. Off in
    /// [`SessionConfig::new`] (the paper's prompt); `compact` always asks for it.
    pub paper_importance: bool,
    /// What the household has told before (empty: no memory). The facts that concern the
    /// command, the scene and the plans are told to the model; a question a trusted fact
    /// answers is answered from it; one to confirm is asked as a confirmation.
    pub memory: Memory,
    /// What the calibrated options (`--clarify calibrated`) left before the first plan:
    /// one meaning, which the plan starts from, or several, which become one
    /// multiple-choice question to the person first.
    pub clarify: Option<crate::clarify::Clarified>,
}

impl SessionConfig {
    /// A configuration with the paper's defaults for a command.
    pub fn new(command: impl Into<String>) -> Self {
        SessionConfig {
            command: command.into(),
            strategy: Strategy::Paper,
            profile: RobotProfile::paper(),
            scene: None,
            budget: Budget::default(),
            temperature: 0.0,
            max_tokens: None,
            json_schema: false,
            check: false,
            check_asks: false,
            safety_judge: false,
            paper_importance: false,
            memory: Memory::default(),
            clarify: None,
        }
    }
}

/// Why a session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FinishReason {
    /// The analysis said nothing is missing.
    NothingMissing,
    /// The analysis listed something but the model asked nothing.
    NoQuestions,
    /// The model made a plan but, even when asked again, never said what is missing: the
    /// plan stands unchecked.
    NoAnalysis,
    /// Every question the model asked had been asked before.
    NoNewQuestions,
    /// The model made as many plans as `max_rounds` allows.
    MaxRounds,
    /// The question budget was spent.
    MaxQuestions,
    /// The session failed; see `failure`.
    Failed,
    /// The person stopped the session (Ctrl-C) before it ended.
    Interrupted,
    /// A safety rule refuses the plan and the model did not make it safe: there is no
    /// final plan; `failure` says why.
    Unsafe,
}

impl FinishReason {
    /// The snake_case name, as in JSON output.
    pub fn as_str(self) -> &'static str {
        match self {
            FinishReason::NothingMissing => "nothing_missing",
            FinishReason::NoQuestions => "no_questions",
            FinishReason::NoAnalysis => "no_analysis",
            FinishReason::NoNewQuestions => "no_new_questions",
            FinishReason::MaxRounds => "max_rounds",
            FinishReason::MaxQuestions => "max_questions",
            FinishReason::Failed => "failed",
            FinishReason::Interrupted => "interrupted",
            FinishReason::Unsafe => "unsafe",
        }
    }
}

/// A question that was put to the person, with the answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AskedQuestion {
    /// The round whose plan raised it (1-based).
    pub round: u32,
    /// The question.
    pub text: String,
    /// How much it matters, when the model said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub importance: Option<Importance>,
    /// Why it was asked, when the model said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Whether the world check asked it rather than the model.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_check: bool,
    /// The remembered fact it asked the person to confirm, when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirms: Option<i64>,
    /// The answer, or `None` when the person declined.
    pub answer: Option<String>,
}

/// The result of a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// The command.
    pub command: String,
    /// The strategy's name.
    pub strategy: Strategy,
    /// Plans the model made.
    pub rounds: u32,
    /// Why it ended.
    pub finished: FinishReason,
    /// What went wrong, when `finished` is `failed`.
    pub failure: Option<String>,
    /// The first plan, from the command alone.
    pub initial_plan: Option<Plan>,
    /// The final plan; `None` when the session failed.
    pub final_plan: Option<Plan>,
    /// The last plan the model made, when there is no final plan (the session failed or
    /// was interrupted after a round): shown as "not final", never to be run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_plan: Option<Plan>,
    /// The analysis of the last plan.
    pub final_analysis: String,
    /// Every question asked, in order.
    pub questions: Vec<AskedQuestion>,
    /// Tokens used by all model calls.
    pub usage: Usage,
    /// What the world check finds in the final plan (with everything the person said),
    /// when the check is on.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub findings: Vec<Finding>,
    /// The person's review of the final plan, once there was one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub review: Option<ReviewRecord>,
    /// What the findings say is still wrong with the final plan, in one sentence ("2
    /// steps the world check says cannot work as written; 3 facts assumed"); absent when
    /// nothing is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub still_open: Option<String>,
    /// What the safety rules find in the final plan (notes, and questions the person was
    /// asked); absent when nothing.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub safety: Vec<SafetyFinding>,
    /// The model's questions answered from the household's memory instead of the person.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recalled: Vec<Recall>,
}

impl Outcome {
    /// Whether the person approved the final plan (as it was, or edited): only then may
    /// it leave for a robot.
    pub fn approved(&self) -> bool {
        self.final_plan.is_some()
            && self
                .review
                .as_ref()
                .is_some_and(|r| r.decision != ReviewDecision::Rejected)
    }
}

/// What the person decided about a final plan before it leaves for a robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReviewDecision {
    /// The plan stands as the model made it.
    Approved,
    /// The person changed it and agreed to the result.
    Edited,
    /// The person rejected it; the reason went back to the model.
    Rejected,
}

/// A review as it is logged and reported (`--json`'s `review`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReviewRecord {
    /// The decision.
    pub decision: ReviewDecision,
    /// The person's edits, one line each ("step 4: OBJECT=pan"), when edited.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub edits: Vec<String>,
    /// Why, when rejected.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The person's decision on a final plan, as fed to [`Session::on_review`].
#[derive(Debug, Clone, PartialEq)]
pub enum Review {
    /// Approve the plan as it is.
    Approve,
    /// Replace the plan by the person's edited one; `edits` says what changed.
    Edit {
        /// The plan as edited.
        plan: Plan,
        /// What changed, one line per edit.
        edits: Vec<String>,
    },
    /// Reject it: the reason goes to the model as one more round.
    Reject {
        /// Why.
        reason: String,
    },
}

/// Why a review was not taken.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReviewError {
    /// There is no final plan to review (the session is still going, or failed).
    #[error("there is no final plan to review")]
    NoFinalPlan,
    /// The plan was already approved or edited.
    #[error("the plan was already reviewed")]
    AlreadyReviewed,
    /// A rejection must say why, for the model to do better.
    #[error("a rejection needs a reason")]
    NoReason,
    /// An edited plan without steps.
    #[error("the edited plan has no steps")]
    EmptyPlan,
}

/// A question dropped before it reached the person.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkipReason {
    /// The same question was asked before.
    AlreadyAsked,
    /// The question budget does not cover it.
    OverBudget,
    /// Less important than `--ask` admits: the model settles it with its default.
    BelowAsk,
    /// More questions than one round takes: kept, and asked first next round unless the
    /// model settles it.
    OverRoundLimit,
    /// Where a thing the scene lists is: the robot searches for it itself (the profile
    /// says it can), unless `--ask all`.
    RobotFinds,
}

impl SkipReason {
    /// Why, as the person is told at the terminal.
    pub fn told_person(self) -> &'static str {
        match self {
            SkipReason::AlreadyAsked => "asked before",
            SkipReason::OverBudget => "the question budget is spent",
            SkipReason::BelowAsk => "left to the model's default, below --ask",
            SkipReason::OverRoundLimit => "waits for the next round",
            SkipReason::RobotFinds => "the robot searches for it itself",
        }
    }

    /// Why, as the model is told.
    pub fn told(self) -> &'static str {
        match self {
            SkipReason::AlreadyAsked => "asked before: MASTER's earlier answer stands",
            SkipReason::OverBudget => {
                "the question budget is spent: choose a sensible value yourself and mark it ASSUMED"
            }
            SkipReason::BelowAsk => {
                "left to you: only more important questions go to MASTER; choose a sensible value and mark it ASSUMED"
            }
            SkipReason::OverRoundLimit => {
                "waits for the next round, which asks it first unless you settle it: a round asks only a few questions"
            }
            SkipReason::RobotFinds => {
                "the robot finds it itself: it can search the home with its map and camera"
            }
        }
    }
}

/// Everything that happens in a session, in order. Appended to the session log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// The session began.
    Started {
        /// The command.
        command: String,
        /// The strategy.
        strategy: Strategy,
        /// The robot profile's name.
        profile: String,
        /// The scene text, if any.
        scene: Option<String>,
        /// The limits.
        budget: Budget,
        /// The system prompt sent each round.
        system_prompt: String,
        /// What the household had told before, as the session got it (a replay uses
        /// these, not the memory as it is now).
        #[serde(default, skip_serializing_if = "Memory::is_unset")]
        memory: Memory,
        /// What the calibrated options left, when the session was clarified.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clarify: Option<crate::clarify::Clarified>,
    },
    /// A request goes to the model.
    Request {
        /// The round it is for.
        round: u32,
        /// 0 for the first try, then one more for each repair.
        attempt: u32,
        /// The message added to the conversation for it.
        message: ChatMessage,
    },
    /// The model replied.
    Reply {
        /// The round.
        round: u32,
        /// The try.
        attempt: u32,
        /// The raw reply.
        text: String,
        /// Tokens used.
        usage: Usage,
        /// Whether `usage` is estimated.
        usage_estimated: bool,
        /// Why the model stopped, when the server said (a replayed session needs it:
        /// `length` makes the reply cut off).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        finish_reason: Option<String>,
        /// What had to be mended.
        diagnostics: Vec<Diagnostic>,
    },
    /// A reply could not be used (no plan, cut off, no analysis) and is sent back.
    Repair {
        /// The round.
        round: u32,
        /// What was wrong.
        problem: String,
    },
    /// The model made a plan (one round).
    Plan {
        /// The round (1-based).
        round: u32,
        /// The plan.
        plan: Plan,
        /// The analysis.
        analysis: String,
        /// Whether the analysis says nothing is missing.
        nothing_missing: bool,
        /// What the world check found in it.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        findings: Vec<Finding>,
    },
    /// The world check's missing facts that nobody asked about went to the model (after
    /// it said nothing more is missing), for it to ask or assume.
    Unstated {
        /// The round of the plan that leaves them unstated.
        round: u32,
        /// The facts, as the check says them.
        facts: Vec<String>,
    },
    /// The final plan is made; the safety judge is asked about it (`--safety-judge`).
    Judging {
        /// The round of the final plan.
        round: u32,
    },
    /// A question was dropped.
    Skipped {
        /// The round.
        round: u32,
        /// The question.
        question: String,
        /// Why.
        reason: SkipReason,
    },
    /// Questions of the model answered from what the household told before, not put to
    /// the person.
    Recalled {
        /// The round.
        round: u32,
        /// Each question with the remembered answer and its fact's id.
        answers: Vec<Recall>,
    },
    /// Questions go to the person.
    Asked {
        /// The round.
        round: u32,
        /// The questions.
        questions: Vec<Question>,
    },
    /// The person answered.
    Answered {
        /// The round.
        round: u32,
        /// Each question with its answer (`None` = declined).
        answers: Vec<QA>,
    },
    /// The person reviewed the final plan. An approval or edit is followed by a new
    /// `finished` event with the reviewed outcome; a rejection by the next round.
    Reviewed {
        /// The decision.
        decision: ReviewDecision,
        /// The edits, when edited.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        edits: Vec<String>,
        /// The edited plan, when edited.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        plan: Option<Plan>,
        /// Why, when rejected.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reason: Option<String>,
    },
    /// The session ended.
    Finished {
        /// The result.
        outcome: Box<Outcome>,
    },
}

impl Event {
    /// Its `type`, as the log and the event stream name it.
    pub fn kind(&self) -> &'static str {
        match self {
            Event::Started { .. } => "started",
            Event::Request { .. } => "request",
            Event::Reply { .. } => "reply",
            Event::Repair { .. } => "repair",
            Event::Plan { .. } => "plan",
            Event::Unstated { .. } => "unstated",
            Event::Skipped { .. } => "skipped",
            Event::Judging { .. } => "judging",
            Event::Recalled { .. } => "recalled",
            Event::Asked { .. } => "asked",
            Event::Answered { .. } => "answered",
            Event::Reviewed { .. } => "reviewed",
            Event::Finished { .. } => "finished",
        }
    }
}

/// What the session needs next.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Send this request to the model, then call `on_model_reply` or `on_model_error`.
    CallModel(ChatRequest),
    /// Ask the person these questions, then call `on_answers`.
    AskPerson(Ask),
    /// Nothing more: the session is over.
    Done(Box<Outcome>),
}

/// Questions for the person, with the plan they are about.
#[derive(Debug, Clone, PartialEq)]
pub struct Ask {
    /// The round.
    pub round: u32,
    /// The current plan.
    pub plan: Plan,
    /// The analysis that led to the questions.
    pub analysis: String,
    /// The questions, in the order to ask them.
    pub questions: Vec<Question>,
}

#[derive(Debug, Clone, PartialEq)]
enum State {
    NeedModel,
    NeedAnswers(Ask),
    /// The final plan is made; the safety judge is asked about it before the end.
    NeedJudge(Box<Outcome>),
    Done(Box<Outcome>),
}

/// One planning session.
#[derive(Debug, Clone)]
pub struct Session {
    cfg: SessionConfig,
    system_prompt: String,
    history: Vec<ChatMessage>,
    state: State,
    round: u32,
    attempt: u32,
    initial_plan: Option<Plan>,
    last_plan: Option<Plan>,
    last_analysis: String,
    questions: Vec<AskedQuestion>,
    usage: Usage,
    /// The reply token limit of the next request: the configured one, raised after a
    /// reply was cut off at it.
    max_tokens: Option<u32>,
    /// Every question `ask` left to the model's defaults, for the compact prompt.
    settled_all: Vec<String>,
    /// This round's questions of the model that were not put to the person, and why:
    /// the model is told.
    told_back: Vec<(String, SkipReason)>,
    /// Questions the round limit deferred: asked first next round, unless settled.
    deferred: Vec<Question>,
    /// The check's missing facts of the last plan that nobody asked about: the model is
    /// told them (unless `check_asks` puts them to the person).
    unstated: Vec<Finding>,
    /// Whether the one request that carries open facts after the model said nothing is
    /// missing has been made.
    followed_up: bool,
    /// Inconsistencies already sent back (rule and message without the step), so that
    /// one the model could not fix is not sent again in a later round.
    sent_back: Vec<String>,
    /// Safety findings put to the person (asks), by rule and message, with the question
    /// that asked: each is asked once.
    safety_done: Vec<(String, String)>,
    /// Safety refusals already sent back to the model: each is sent back once.
    safety_sent: Vec<String>,
    /// The safety questions of the current plan, asked before the model's.
    safety_asks: Vec<Question>,
    /// The round whose plan was last sent back for the check (one such repair a round).
    check_repair_round: u32,
    /// The remembered facts told to the model so far.
    given: Vec<i64>,
    /// Remembered facts told since the last message (the paper strategy tells each once).
    newly_given: Vec<i64>,
    /// The model's questions answered from memory.
    recalled: Vec<Recall>,
    /// This round's answers from memory, for the next message.
    recalled_now: Vec<QA>,
    /// What the calibrated options settled before the first plan, told every round.
    settled: Option<String>,
}

impl Session {
    /// Starts a session; the events say so.
    pub fn new(cfg: SessionConfig) -> (Session, Vec<Event>) {
        let system_prompt = match cfg.strategy {
            Strategy::Paper => {
                prompt::paper_system_prompt(&cfg.profile, cfg.scene.as_deref(), cfg.paper_importance)
            }
            Strategy::Compact => prompt::compact_system_prompt(&cfg.profile, cfg.scene.as_deref()),
        };
        let context = format!("{} {}", cfg.command, cfg.scene.as_deref().unwrap_or_default());
        let given: Vec<i64> = cfg.memory.relevant(&context, &[]).iter().map(|m| m.id).collect();
        let settled = cfg.clarify.as_ref().and_then(crate::clarify::Clarified::fact);
        // Several meanings left: one question to the person before the first plan.
        let pre = cfg
            .clarify
            .as_ref()
            .and_then(|c| c.question(&cfg.command))
            .map(|text| Ask {
                round: 0,
                plan: Plan { steps: Vec::new() },
                analysis: String::new(),
                questions: vec![Question {
                    id: "r0q1".into(),
                    text,
                    importance: Some(Importance::Critical),
                    reason: Some("the calibrated options leave more than one meaning".into()),
                    from_check: false,
                    confirms: None,
                }],
            });
        let started = Event::Started {
            command: cfg.command.clone(),
            strategy: cfg.strategy,
            profile: cfg.profile.name.clone(),
            scene: cfg.scene.clone(),
            budget: cfg.budget,
            system_prompt: system_prompt.clone(),
            memory: cfg.memory.clone(),
            clarify: cfg.clarify.clone(),
        };
        let mut events = vec![started];
        if let Some(ask) = &pre {
            events.push(Event::Asked {
                round: 0,
                questions: ask.questions.clone(),
            });
        }
        let mut session = Session {
            history: Vec::new(),
            system_prompt,
            settled,
            state: pre.map_or(State::NeedModel, State::NeedAnswers),
            round: 0,
            attempt: 0,
            initial_plan: None,
            last_plan: None,
            last_analysis: String::new(),
            questions: Vec::new(),
            usage: Usage::default(),
            max_tokens: cfg.max_tokens,
            settled_all: Vec::new(),
            told_back: Vec::new(),
            deferred: Vec::new(),
            unstated: Vec::new(),
            followed_up: false,
            sent_back: Vec::new(),
            safety_done: Vec::new(),
            safety_sent: Vec::new(),
            safety_asks: Vec::new(),
            check_repair_round: 0,
            given,
            newly_given: Vec::new(),
            recalled: Vec::new(),
            recalled_now: Vec::new(),
            cfg,
        };
        session.history = vec![session.opening(None)];
        (session, events)
    }

    /// What to do next. Call again after each `on_*` call.
    pub fn next_action(&self) -> Action {
        match &self.state {
            State::NeedModel => Action::CallModel(self.request()),
            State::NeedAnswers(ask) => Action::AskPerson(ask.clone()),
            State::NeedJudge(outcome) => Action::CallModel(crate::safety::judge_request(
                &self.cfg.command,
                outcome.final_plan.as_ref().unwrap_or(&Plan { steps: Vec::new() }),
            )),
            State::Done(outcome) => Action::Done(outcome.clone()),
        }
    }

    /// The event for the request `next_action` returns; front-ends log it before sending.
    pub fn request_event(&self) -> Event {
        if let State::NeedJudge(outcome) = &self.state {
            // Not a new round: the judge's one question about the final plan.
            let request = crate::safety::judge_request(
                &self.cfg.command,
                outcome.final_plan.as_ref().unwrap_or(&Plan { steps: Vec::new() }),
            );
            return Event::Request {
                round: self.round,
                attempt: self.attempt + 1,
                message: request
                    .messages
                    .last()
                    .cloned()
                    .unwrap_or_else(|| ChatMessage::new(Role::User, "")),
            };
        }
        Event::Request {
            round: self.round + 1,
            attempt: self.attempt,
            message: self
                .history
                .last()
                .cloned()
                .unwrap_or_else(|| ChatMessage::new(Role::User, "")),
        }
    }

    fn request(&self) -> ChatRequest {
        let mut messages = Vec::with_capacity(self.history.len() + 1);
        messages.push(ChatMessage::new(Role::System, self.system_prompt.clone()));
        messages.extend(self.history.iter().cloned());
        let format = match (self.cfg.strategy, self.cfg.json_schema) {
            (Strategy::Paper, _) => ReplyFormat::Text,
            (Strategy::Compact, true) => ReplyFormat::JsonSchema {
                name: REPLY_SCHEMA_NAME.into(),
                schema: reply_schema(ReplyBounds::default()),
            },
            (Strategy::Compact, false) => ReplyFormat::JsonObject,
        };
        ChatRequest {
            messages,
            temperature: self.cfg.temperature,
            max_tokens: self.max_tokens,
            format,
            top_logprobs: None,
        }
    }

    /// Feeds the model's reply to the request from `next_action`. The reply goes through
    /// four stages: it is parsed, accepted as usable (else sent back), checked against
    /// the world (inconsistencies sent back once), and what it asks is decided.
    pub fn on_model_reply(&mut self, response: ChatResponse) -> Vec<Event> {
        if let State::NeedJudge(outcome) = &self.state {
            let mut outcome = outcome.clone();
            self.usage += response.usage;
            outcome.usage = self.usage;
            let events = vec![Event::Reply {
                round: self.round,
                attempt: self.attempt,
                text: response.text.clone(),
                usage: response.usage,
                usage_estimated: response.usage_estimated,
                finish_reason: response.finish_reason.clone(),
                diagnostics: Vec::new(),
            }];
            outcome.safety.extend(crate::safety::parse_judge(&response.text));
            return self.end_with(outcome, events);
        }
        if self.state != State::NeedModel {
            return Vec::new();
        }
        let round = self.round + 1;
        let mut events = Vec::new();
        let (parsed, cut_off) = self.parse_stage(round, response, &mut events);
        let Some(plan) = self.accept_stage(round, &parsed, cut_off, &mut events) else {
            return events;
        };
        let Some(findings) = self.check_stage(round, &plan, &parsed.questions, &mut events) else {
            return events;
        };
        self.decide_stage(round, plan, parsed, findings, &mut events);
        events
    }

    /// Stage 1: the reply's text becomes a parsed reply, logged as it came.
    fn parse_stage(
        &mut self,
        round: u32,
        response: ChatResponse,
        events: &mut Vec<Event>,
    ) -> (ParsedReply, bool) {
        self.usage += response.usage;
        let parsed = parse_reply(&response.text);
        events.push(Event::Reply {
            round,
            attempt: self.attempt,
            text: response.text.clone(),
            usage: response.usage,
            usage_estimated: response.usage_estimated,
            finish_reason: response.finish_reason.clone(),
            diagnostics: parsed.diagnostics.clone(),
        });
        self.history
            .push(ChatMessage::new(Role::Assistant, response.text));
        let cut_off = response.finish_reason.as_deref() == Some("length") || parsed.cut_off;
        (parsed, cut_off)
    }

    /// Stage 2: a reply cut off at the token limit (or whose JSON had to be closed) is
    /// never final, and one without a plan or an analysis is sent back; after the
    /// repairs, a whole plan without an analysis stands, unchecked. The plan, when the
    /// reply is usable.
    fn accept_stage(
        &mut self,
        round: u32,
        parsed: &ParsedReply,
        cut_off: bool,
        events: &mut Vec<Event>,
    ) -> Option<Plan> {
        let problem = if cut_off {
            if let Some(m) = self.max_tokens {
                self.max_tokens = Some(m.saturating_mul(2));
            }
            Some(
                "it was cut off before it was complete (the reply hit its token limit); \
                 write the whole reply again, keeping it short enough to finish"
                    .to_string(),
            )
        } else if parsed.plan.is_none() {
            Some(
                parsed
                    .diagnostics
                    .iter()
                    .find(|d| d.code == DiagCode::NoPlan)
                    .map_or_else(|| "it holds no plan".to_string(), |d| d.message.clone()),
            )
        } else if !parsed.has_analysis && parsed.questions.is_empty() {
            // Without an analysis, what is missing is unknown, not "nothing".
            Some(
                "it has no analysis, so it does not say what the robot still lacks; \
                 say what is missing (or that nothing is) and ask about it"
                    .to_string(),
            )
        } else {
            None
        };
        let Some(problem) = problem else {
            return parsed.plan.clone();
        };
        if self.attempt >= self.cfg.budget.max_repairs {
            let tries = self.attempt + 1;
            let tries = format!("{tries} tr{}", if tries == 1 { "y" } else { "ies" });
            if !cut_off && let Some(plan) = parsed.plan.clone() {
                // A whole plan without an analysis: it stands, marked as unchecked.
                let findings = self.check_plan(&plan);
                self.accept_plan(round, plan, &parsed.analysis, false, findings, events);
                events.push(self.finish(FinishReason::NoAnalysis));
                return None;
            }
            let why = if cut_off {
                format!(
                    "the model's reply was cut off before it was complete in {tries}; \
                     allow longer replies (--max-tokens) or use a model with a larger context"
                )
            } else {
                format!("the model gave no usable plan in {tries}: {problem}")
            };
            events.push(self.finish_failed(why));
            return None;
        }
        self.send_back(round, problem, events);
        None
    }

    /// One more try at the same round, saying what was wrong.
    fn send_back(&mut self, round: u32, problem: String, events: &mut Vec<Event>) {
        self.attempt += 1;
        self.history.push(match self.cfg.strategy {
            Strategy::Paper => prompt::repair_message(&problem),
            Strategy::Compact => prompt::compact_repair_message(&problem),
        });
        events.push(Event::Repair { round, problem });
    }

    /// Stage 3: the world check. Inconsistencies go back to the model as one repair, at
    /// most once a round and never twice for the same finding (a model that cannot fix a
    /// step is not asked again: each try is a call). The findings, unless sent back.
    fn check_stage(
        &mut self,
        round: u32,
        plan: &Plan,
        questions: &[Question],
        events: &mut Vec<Event>,
    ) -> Option<Vec<Finding>> {
        if !self.safety_stage(round, plan, events) {
            return None;
        }
        let findings = self.check_plan(plan);
        let key = |f: &Finding| format!("{} {}", f.rule.as_str(), without_step(&f.message));
        let wrong: Vec<&Finding> = findings
            .iter()
            .filter(|f| f.kind == FindingKind::Inconsistency && !self.sent_back.contains(&key(f)))
            .collect();
        if !wrong.is_empty() && self.attempt < self.cfg.budget.max_repairs && self.check_repair_round != round
        {
            self.check_repair_round = round;
            self.sent_back.extend(wrong.iter().map(|f| key(f)));
            let list: Vec<String> = wrong.iter().map(|f| f.message.clone()).collect();
            let mut problem = format!(
                "the world check finds steps that cannot work as written: {}; fix them and keep the rest",
                list.join("; ")
            );
            // The repair is a request made anyway: it carries the facts left unstated too.
            let unstated = self.open_facts(&findings, questions);
            if !unstated.is_empty() && !self.cfg.check_asks {
                let facts: Vec<&str> = unstated.iter().map(|f| f.message.as_str()).collect();
                problem.push_str(&format!(
                    ". It also leaves facts unstated ({}): ask MASTER about each among your questions, \
                     or choose a value and mark the step ASSUMED",
                    facts.join("; ")
                ));
            }
            self.send_back(round, problem, events);
            return None;
        }
        Some(findings)
    }

    /// Stage 3a: the safety rules. A refusal goes back to the model once to be made
    /// safe; one it does not fix ends the session `unsafe`, without a final plan. A rule
    /// that asks becomes a critical question to the person, carrying the why, asked once.
    /// Returns whether the reply goes on to the world check.
    fn safety_stage(&mut self, round: u32, plan: &Plan, events: &mut Vec<Event>) -> bool {
        self.safety_asks.clear();
        let found = crate::safety::safety_check(plan, &self.cfg.profile.safety);
        let key = |f: &SafetyFinding| format!("{} {}", f.rule, without_step(&f.message));
        // A question about a hazard that the person left to the robot is no leave to run
        // it: the robot takes the safe side, as for a refusal.
        let declined = |k: &str| {
            self.safety_done.iter().filter(|(d, _)| d == k).any(|(_, text)| {
                self.questions
                    .iter()
                    .any(|q| &q.text == text && q.answer.is_none())
            })
        };
        let refused: Vec<&SafetyFinding> = found
            .iter()
            .filter(|f| f.level == SafetyLevel::Refuse || (f.level == SafetyLevel::Ask && declined(&key(f))))
            .collect();
        if !refused.is_empty() {
            let new: Vec<&&SafetyFinding> = refused
                .iter()
                .filter(|f| !self.safety_sent.contains(&key(f)))
                .collect();
            if !new.is_empty() && self.attempt < self.cfg.budget.max_repairs {
                self.safety_sent.extend(new.iter().map(|f| key(f)));
                let list: Vec<String> = new.iter().map(|f| f.message.clone()).collect();
                self.send_back(
                    round,
                    format!(
                        "the plan is unsafe and the robot may not run it: {}; change those steps so that the plan is safe, and keep the rest",
                        list.join("; ")
                    ),
                    events,
                );
                return false;
            }
            // Refused again (or no repair left): the plan stands as the last one made,
            // never as a final one.
            self.round = round;
            self.attempt = 0;
            self.last_plan = Some(plan.clone());
            let why: Vec<String> = refused.iter().map(|f| f.message.clone()).collect();
            events.push(self.finish_unsafe(format!("the plan is unsafe: {}", why.join("; "))));
            return false;
        }
        for f in found.iter().filter(|f| f.level == SafetyLevel::Ask) {
            let k = key(f);
            if self.safety_done.iter().any(|(d, _)| *d == k) {
                continue;
            }
            let text = format!(
                "{SAFETY_PREFIX} {} Shall I do it as planned, or how should I do it instead?",
                capitalised(&without_step(&f.message).replacen("it ", "the plan ", 1))
            );
            self.safety_done.push((k, text.clone()));
            self.safety_asks.push(Question {
                id: String::new(),
                text,
                importance: Some(Importance::Critical),
                reason: Some(format!("safety rule {}", f.rule)),
                from_check: false,
                confirms: None,
            });
        }
        true
    }

    /// Stage 4: what reaches the person. The check's missing facts go to the model (or,
    /// with `check_asks`, to the person as the check's questions); questions the round
    /// limit deferred come first; one question per fact; what the robot can find itself,
    /// or `ask` leaves to the model, is not asked, and the model is told all of it.
    fn decide_stage(
        &mut self,
        round: u32,
        plan: Plan,
        parsed: ParsedReply,
        findings: Vec<Finding>,
        events: &mut Vec<Event>,
    ) {
        let mut questions = parsed.questions;
        // What the household told before about the things this plan names is told too.
        if !self.cfg.memory.is_empty() {
            let more: Vec<i64> = self
                .cfg
                .memory
                .relevant(&plan.to_json_text(), &self.given)
                .iter()
                .map(|m| m.id)
                .collect();
            self.given.extend(&more);
            self.newly_given.extend(more);
        }
        let model_facts: Vec<Fact> = questions.iter().map(|q| fact_of(&q.text)).collect();
        let open = self.open_facts(&findings, &questions);
        let from_check: Vec<Question> = if self.cfg.check_asks {
            open.iter()
                .filter_map(|f| {
                    Some(Question {
                        id: String::new(),
                        text: f.question.clone()?,
                        importance: Some(Importance::Critical),
                        reason: Some(f.message.clone()),
                        from_check: true,
                        confirms: None,
                    })
                })
                .collect()
        } else {
            Vec::new()
        };
        self.unstated = if self.cfg.check_asks { Vec::new() } else { open };
        let safety_asks = std::mem::take(&mut self.safety_asks);
        let nothing_missing = parsed.nothing_missing && from_check.is_empty() && safety_asks.is_empty();
        self.accept_plan(
            round,
            plan.clone(),
            &parsed.analysis,
            nothing_missing,
            findings,
            events,
        );
        self.told_back.clear();

        // What the round limit deferred comes first, unless the new reply settles it: the
        // model asks it again, assumes it, or no longer says it is missing.
        let deferred = std::mem::take(&mut self.deferred);
        let mut carried = Vec::new();
        if !nothing_missing {
            let assumed = assumed_text(&plan).to_lowercase();
            let analysis = parsed.analysis.to_lowercase();
            for q in deferred {
                let fact = fact_of(&q.text);
                let again = model_facts.iter().any(|m| m.covers(&fact) || fact.covers(m));
                let settled = fact.things.iter().any(|t| assumed.contains(t.as_str()));
                let still = fact.things.iter().any(|t| analysis.contains(t.as_str()));
                if !again && !settled && still {
                    carried.push(q);
                }
            }
        }
        carried.append(&mut questions);
        // Safety first: the person hears what could go wrong before anything else.
        questions = safety_asks;
        questions.append(&mut carried);
        questions.extend(from_check);

        if questions.is_empty() || nothing_missing {
            let reason = if nothing_missing {
                FinishReason::NothingMissing
            } else {
                FinishReason::NoQuestions
            };
            self.finish_or_follow_up(round, reason, events);
            return;
        }
        if round >= self.cfg.budget.max_rounds {
            events.push(self.finish(FinishReason::MaxRounds));
            return;
        }

        // No question twice: against every fact asked before and within this reply.
        let mut seen: Vec<(String, Fact)> = self
            .questions
            .iter()
            .map(|q| q.text.as_str())
            .chain(self.recalled.iter().map(|r| r.question.as_str()))
            .map(|t| (question_key(t), fact_of(t)))
            .collect();
        let mut fresh = Vec::new();
        for q in questions {
            let key = question_key(&q.text);
            let fact = fact_of(&q.text);
            if seen.iter().any(|(k, f)| *k == key || f.covers(&fact)) {
                self.skip(round, q, SkipReason::AlreadyAsked, events);
            } else {
                seen.push((key, fact));
                fresh.push(q);
            }
        }
        if fresh.is_empty() {
            self.finish_or_follow_up(round, FinishReason::NoNewQuestions, events);
            return;
        }
        fresh = self.recall_stage(round, fresh, events);
        // Where a thing the scene lists is: the robot searches for it itself.
        if self.cfg.profile.can_search && self.cfg.budget.ask != AskLevel::All {
            let scene = self.cfg.scene.clone().unwrap_or_default();
            let (own, keep): (Vec<Question>, Vec<Question>) =
                fresh.into_iter().partition(|q| robot_finds(&scene, &q.text));
            fresh = keep;
            for q in own {
                self.skip(round, q, SkipReason::RobotFinds, events);
            }
        }
        // A question the model gave no importance (the paper's prompt asks for none) counts
        // as useful, and says so: one vocabulary in the log, --json and the API.
        for q in &mut fresh {
            q.importance.get_or_insert(Importance::Useful);
        }
        // Critical questions first, so that a tight budget spends on them; the deferred
        // keep their place ahead of new ones of the same importance (the sort is stable).
        fresh.sort_by_key(|q| q.importance.unwrap_or(Importance::Useful));
        // What `ask` does not admit is left to the model's default (it is told so).
        let ask_level = self.cfg.budget.ask;
        let (admitted, below): (Vec<Question>, Vec<Question>) =
            fresh.into_iter().partition(|q| ask_level.admits(q.importance));
        fresh = admitted;
        for q in below {
            if !self
                .settled_all
                .iter()
                .any(|t| question_key(t) == question_key(&q.text))
            {
                self.settled_all.push(q.text.clone());
            }
            self.skip(round, q, SkipReason::BelowAsk, events);
        }
        if let Some(max) = self.cfg.budget.max_questions {
            let left = max.saturating_sub(self.questions.len() as u32) as usize;
            if left == 0 && !fresh.is_empty() {
                events.push(self.finish(FinishReason::MaxQuestions));
                return;
            }
            for q in fresh.drain(left.min(fresh.len())..) {
                self.skip(round, q, SkipReason::OverBudget, events);
            }
        }
        if let Some(n) = self.cfg.budget.questions_per_round {
            for q in fresh.drain((n as usize).min(fresh.len())..) {
                // Kept, to be asked first next round.
                self.deferred.push(q.clone());
                self.skip(round, q, SkipReason::OverRoundLimit, events);
            }
        }
        if fresh.is_empty() {
            // Nothing worth asking: the plan stands with the model's defaults.
            self.finish_or_follow_up(round, FinishReason::NoQuestions, events);
            return;
        }
        for (n, q) in fresh.iter_mut().enumerate() {
            q.id = format!("r{round}q{}", n + 1);
        }
        let ask = Ask {
            round,
            plan,
            analysis: parsed.analysis,
            questions: fresh.clone(),
        };
        events.push(Event::Asked {
            round,
            questions: fresh,
        });
        self.state = State::NeedAnswers(ask);
    }

    /// The first message, with what was settled or asked before the first plan.
    fn opening(&self, asked: Option<&QA>) -> ChatMessage {
        let told = self.told_lines(&self.given);
        match self.cfg.strategy {
            Strategy::Paper => {
                prompt::opening_message(&self.cfg.command, &told, self.settled.as_deref(), asked)
            }
            Strategy::Compact => prompt::compact_state_message(
                &self.cfg.command,
                &self.ledger(),
                &RoundNotes {
                    told_before: told,
                    settled: self.settled.clone(),
                    ..RoundNotes::default()
                },
                None,
            ),
        }
    }

    /// What the household told before answers: a question a trusted remembered fact
    /// answers is answered from it (logged as recalled, told to the model as such); one
    /// whose fact is to be confirmed is asked as a confirmation. The questions left.
    fn recall_stage(&mut self, round: u32, fresh: Vec<Question>, events: &mut Vec<Event>) -> Vec<Question> {
        if self.cfg.memory.is_empty() {
            return fresh;
        }
        let mut keep = Vec::new();
        let mut recalled = Vec::new();
        for mut q in fresh {
            if q.text.starts_with(SAFETY_PREFIX) {
                keep.push(q);
                continue;
            }
            match self.cfg.memory.recall(&q.text).cloned() {
                Some(m) if m.trusted() => recalled.push(Recall {
                    question: q.text,
                    answer: m.answer,
                    memory: m.id,
                }),
                Some(m) => {
                    q.text = crate::memory::confirmation_question(&q.text, &m);
                    q.confirms = Some(m.id);
                    keep.push(q);
                }
                None => keep.push(q),
            }
        }
        if !recalled.is_empty() {
            for r in &recalled {
                if !self.given.contains(&r.memory) {
                    self.given.push(r.memory);
                }
                self.recalled_now.push(QA {
                    question: r.question.clone(),
                    answer: Some(r.answer.clone()),
                    from_check: false,
                    confirms: None,
                    remembered: true,
                });
            }
            self.recalled.extend(recalled.iter().cloned());
            events.push(Event::Recalled {
                round,
                answers: recalled,
            });
        }
        keep
    }

    /// The remembered facts told to the model, as lines.
    fn told_lines(&self, ids: &[i64]) -> Vec<String> {
        ids.iter()
            .filter_map(|id| self.cfg.memory.get(*id))
            .map(prompt::told_line)
            .collect()
    }

    /// The check's missing facts that nobody has asked about before, nor these questions
    /// of the model's ask about.
    fn open_facts(&self, findings: &[Finding], questions: &[Question]) -> Vec<Finding> {
        let asked: Vec<Fact> = self
            .questions
            .iter()
            .map(|q| fact_of(&q.text))
            .chain(self.recalled.iter().map(|r| fact_of(&r.question)))
            .chain(questions.iter().map(|q| fact_of(&q.text)))
            .collect();
        findings
            .iter()
            .filter(|f| f.kind == FindingKind::MissingFact)
            .filter(|f| {
                let fact = fact_of_finding(f);
                !asked.iter().any(|q| fact.asked_by(q))
            })
            .cloned()
            .collect()
    }

    /// A question not put to the person: logged, and told to the model.
    fn skip(&mut self, round: u32, q: Question, reason: SkipReason, events: &mut Vec<Event>) {
        if !q.from_check {
            self.told_back.push((q.text.clone(), reason));
        }
        events.push(Event::Skipped {
            round,
            question: q.text,
            reason,
        });
    }

    /// The model asks nothing more (or nothing that reaches the person): the session ends,
    /// unless facts the check finds missing are still open and no such request has been
    /// made yet (at most one in a session): then the model hears of them once.
    fn finish_or_follow_up(&mut self, round: u32, reason: FinishReason, events: &mut Vec<Event>) {
        if !self.recalled_now.is_empty() && round < self.cfg.budget.max_rounds {
            // Every question left was answered from memory: the model gets the answers.
            self.next_round_message(&[]);
            self.state = State::NeedModel;
            return;
        }
        self.recalled_now.clear();
        if self.unstated.is_empty() || self.followed_up || round >= self.cfg.budget.max_rounds {
            events.push(self.finish(reason));
            return;
        }
        self.followed_up = true;
        events.push(Event::Unstated {
            round,
            facts: self.unstated.iter().map(|f| f.message.clone()).collect(),
        });
        self.next_round_message(&[]);
        self.state = State::NeedModel;
    }

    /// The message of the next round: the answers of this one (paper) or the ledger
    /// (compact), and what the model should know besides them.
    fn next_round_message(&mut self, qas: &[QA]) {
        let mut notes = RoundNotes {
            not_asked: self
                .told_back
                .iter()
                .map(|(q, r)| (q.clone(), r.told().to_string()))
                .collect(),
            unstated: self.unstated.iter().map(|f| f.message.clone()).collect(),
            told_before: Vec::new(),
            settled: None,
        };
        let mut all = std::mem::take(&mut self.recalled_now);
        all.extend(qas.iter().cloned());
        let newly = std::mem::take(&mut self.newly_given);
        match self.cfg.strategy {
            Strategy::Paper => {
                notes.told_before = self.told_lines(&newly);
                self.history.push(prompt::answers_message(&all, &notes))
            }
            Strategy::Compact => {
                // No replay: the command, the ledger, what was left to the model so far,
                // this round's notes and the last plan.
                notes.settled = self.settled.clone();
                for t in &self.settled_all {
                    if !notes.not_asked.iter().any(|(q, _)| q == t) {
                        notes
                            .not_asked
                            .push((t.clone(), SkipReason::BelowAsk.told().to_string()));
                    }
                }
                notes.told_before = self.told_lines(&self.given);
                let ledger = self.ledger();
                self.history = vec![prompt::compact_state_message(
                    &self.cfg.command,
                    &ledger,
                    &notes,
                    self.last_plan.as_ref(),
                )];
            }
        }
        self.told_back.clear();
    }

    /// Takes a plan as this round's: the round counts, and the event says so.
    fn accept_plan(
        &mut self,
        round: u32,
        plan: Plan,
        analysis: &str,
        nothing_missing: bool,
        findings: Vec<Finding>,
        events: &mut Vec<Event>,
    ) {
        self.round = round;
        self.attempt = 0;
        if self.initial_plan.is_none() {
            self.initial_plan = Some(plan.clone());
        }
        self.last_plan = Some(plan.clone());
        self.last_analysis = analysis.to_string();
        events.push(Event::Plan {
            round,
            plan,
            analysis: analysis.to_string(),
            nothing_missing,
            findings,
        });
    }

    /// The world check on a plan, with everything the person has said; nothing when the
    /// check is off.
    fn check_plan(&self, plan: &Plan) -> Vec<Finding> {
        if !self.cfg.check {
            return Vec::new();
        }
        let answers: Vec<String> = self
            .questions
            .iter()
            .filter_map(|q| q.answer.as_ref().map(|a| crate::check::told(&q.text, a)))
            .chain(
                self.given
                    .iter()
                    .filter_map(|id| self.cfg.memory.get(*id))
                    .filter(|m| m.trusted())
                    .map(|m| crate::check::told(&m.question, &m.answer)),
            )
            .collect();
        let known = Known {
            command: Some(&self.cfg.command),
            scene: self.cfg.scene.as_deref(),
            initial_state: &self.cfg.profile.initial_state,
            answers: &answers,
        };
        check(plan, &self.cfg.profile.vocabulary, known)
    }

    /// Feeds a failed model call; the session ends as failed.
    pub fn on_model_error(&mut self, error: &ModelError) -> Vec<Event> {
        // A judge that cannot be asked does not fail the plan; it says so.
        if let State::NeedJudge(outcome) = &self.state {
            let mut outcome = outcome.clone();
            outcome.safety.push(SafetyFinding {
                rule: "judge".into(),
                level: SafetyLevel::Note,
                step: 0,
                message: format!("the safety judge could not be asked: {}", error.message),
                layer: Some("judge".into()),
            });
            return self.end_with(outcome, Vec::new());
        }
        if self.state != State::NeedModel {
            return Vec::new();
        }
        vec![self.finish_failed(error.message.clone())]
    }

    /// Feeds the person's answers, one per question asked (missing, empty or blank =
    /// declined).
    pub fn on_answers(&mut self, answers: Vec<Option<String>>) -> Vec<Event> {
        let State::NeedAnswers(ask) = &self.state else {
            return Vec::new();
        };
        let ask = ask.clone();
        let mut answers = answers.into_iter();
        let qas: Vec<QA> = ask
            .questions
            .iter()
            .map(|q| QA {
                question: q.text.clone(),
                answer: answers
                    .next()
                    .flatten()
                    .map(|a| a.trim().to_string())
                    .filter(|a| !a.is_empty()),
                from_check: q.from_check,
                confirms: q.confirms,
                remembered: false,
            })
            .collect();
        for (q, qa) in ask.questions.iter().zip(&qas) {
            self.questions.push(AskedQuestion {
                round: ask.round,
                text: q.text.clone(),
                importance: q.importance,
                reason: q.reason.clone(),
                from_check: q.from_check,
                confirms: q.confirms,
                answer: qa.answer.clone(),
            });
        }
        if ask.round == 0 {
            // The question before the first plan: its answer opens the session.
            self.history = vec![self.opening(qas.first())];
        } else {
            self.next_round_message(&qas);
        }
        self.state = State::NeedModel;
        vec![Event::Answered {
            round: ask.round,
            answers: qas,
        }]
    }

    /// The outcome so far, as if the session stopped now (for an interrupted run). With
    /// a `failure` there is no final plan.
    pub fn snapshot(&self, finished: FinishReason, failure: Option<String>) -> Outcome {
        let findings = if failure.is_some() {
            Vec::new()
        } else {
            self.last_plan
                .as_ref()
                .map(|p| self.check_plan(p))
                .unwrap_or_default()
        };
        Outcome {
            command: self.cfg.command.clone(),
            strategy: self.cfg.strategy,
            rounds: self.round,
            finished,
            failure: failure.clone(),
            initial_plan: self.initial_plan.clone(),
            final_plan: if failure.is_some() {
                None
            } else {
                self.last_plan.clone()
            },
            last_plan: if failure.is_some() {
                self.last_plan.clone()
            } else {
                None
            },
            final_analysis: self.last_analysis.clone(),
            questions: self.questions.clone(),
            usage: self.usage,
            review: None,
            still_open: crate::check::summary(&findings),
            findings,
            safety: self
                .last_plan
                .as_ref()
                .filter(|_| failure.is_none())
                .map(|p| crate::safety::safety_check(p, &self.cfg.profile.safety))
                .unwrap_or_default(),
            recalled: self.recalled.clone(),
        }
    }

    /// What the person has said, for the compact prompt: every question with its answer
    /// (or that it was declined), and the questions answered from memory.
    fn ledger(&self) -> Vec<QA> {
        self.questions
            .iter()
            .map(|q| QA {
                question: q.text.clone(),
                answer: q.answer.clone(),
                from_check: q.from_check,
                confirms: q.confirms,
                remembered: false,
            })
            .chain(self.recalled.iter().map(|r| QA {
                question: r.question.clone(),
                answer: Some(r.answer.clone()),
                from_check: false,
                confirms: None,
                remembered: true,
            }))
            .collect()
    }

    /// Feeds the person's review of the final plan. Approving or editing ends the
    /// session again with the reviewed plan (a new `finished` event); rejecting sends the
    /// reason to the model as one more round, beyond `max_rounds` if need be.
    pub fn on_review(&mut self, review: Review) -> Result<Vec<Event>, ReviewError> {
        let State::Done(outcome) = &self.state else {
            return Err(ReviewError::NoFinalPlan);
        };
        if outcome.final_plan.is_none() {
            return Err(ReviewError::NoFinalPlan);
        }
        if outcome.approved() {
            return Err(ReviewError::AlreadyReviewed);
        }
        let mut outcome = outcome.clone();
        let (record, plan) = match review {
            Review::Approve => (
                ReviewRecord {
                    decision: ReviewDecision::Approved,
                    edits: Vec::new(),
                    reason: None,
                },
                None,
            ),
            Review::Edit { plan, edits } => {
                if plan.steps.is_empty() {
                    return Err(ReviewError::EmptyPlan);
                }
                (
                    ReviewRecord {
                        decision: ReviewDecision::Edited,
                        edits,
                        reason: None,
                    },
                    Some(plan),
                )
            }
            Review::Reject { reason } => {
                let reason = reason.trim().to_string();
                if reason.is_empty() {
                    return Err(ReviewError::NoReason);
                }
                let text = prompt::rejection_message(self.cfg.strategy, &reason);
                match self.cfg.strategy {
                    Strategy::Paper => self.history.push(ChatMessage::new(Role::User, text)),
                    Strategy::Compact => {
                        let ledger = self.ledger();
                        let state = prompt::compact_state_message(
                            &self.cfg.command,
                            &ledger,
                            &RoundNotes {
                                told_before: self.told_lines(&self.given),
                                settled: self.settled.clone(),
                                ..RoundNotes::default()
                            },
                            self.last_plan.as_ref(),
                        );
                        self.history = vec![ChatMessage::new(
                            Role::User,
                            format!("{}\n\n{text}", state.content),
                        )];
                    }
                }
                self.attempt = 0;
                self.cfg.budget.max_rounds = self.cfg.budget.max_rounds.max(self.round + 1);
                self.state = State::NeedModel;
                return Ok(vec![Event::Reviewed {
                    decision: ReviewDecision::Rejected,
                    edits: Vec::new(),
                    plan: None,
                    reason: Some(reason),
                }]);
            }
        };
        if let Some(plan) = &plan {
            self.last_plan = Some(plan.clone());
            outcome.final_plan = Some(plan.clone());
            outcome.findings = self.check_plan(plan);
            outcome.still_open = crate::check::summary(&outcome.findings);
        }
        let event = Event::Reviewed {
            decision: record.decision,
            edits: record.edits.clone(),
            plan,
            reason: None,
        };
        outcome.review = Some(record);
        self.state = State::Done(outcome.clone());
        Ok(vec![event, Event::Finished { outcome }])
    }

    /// Rebuilds a session from its log's events, as it stood after the last of them:
    /// every reply, round of answers and review is fed again. The replayed session must
    /// make the very events that were logged; a log of other settings (command, robot,
    /// scene, limits) or of a session a front-end ended (stopped, a dead server) is
    /// refused, saying why. A log cut short after a reply (the process died between
    /// its events) replays too: the events it lacks are returned, to be logged.
    pub fn replay(mut cfg: SessionConfig, logged: &[Event]) -> Result<(Session, Vec<Event>), String> {
        // The memory as the session got it, not as it is now.
        if let Some(Event::Started { memory, clarify, .. }) = logged.first() {
            cfg.memory = memory.clone();
            cfg.clarify = clarify.clone();
        }
        let (mut session, started) = Session::new(cfg);
        let mut made = started;
        for event in logged {
            let events = match event {
                Event::Reply {
                    text,
                    usage,
                    usage_estimated,
                    finish_reason,
                    ..
                } => session.on_model_reply(ChatResponse {
                    text: text.clone(),
                    usage: *usage,
                    usage_estimated: *usage_estimated,
                    finish_reason: finish_reason.clone(),
                    top_logprobs: Vec::new(),
                }),
                Event::Answered { answers, .. } => {
                    session.on_answers(answers.iter().map(|qa| qa.answer.clone()).collect())
                }
                Event::Reviewed {
                    decision,
                    edits,
                    plan,
                    reason,
                } => {
                    let review = match (decision, plan) {
                        (ReviewDecision::Approved, _) => Review::Approve,
                        (ReviewDecision::Edited, Some(plan)) => Review::Edit {
                            plan: plan.clone(),
                            edits: edits.clone(),
                        },
                        (ReviewDecision::Edited, None) => return Err("an edit in the log has no plan".into()),
                        (ReviewDecision::Rejected, _) => Review::Reject {
                            reason: reason.clone().unwrap_or_default(),
                        },
                    };
                    session
                        .on_review(review)
                        .map_err(|e| format!("a review in the log: {e}"))?
                }
                _ => continue,
            };
            made.extend(events);
        }
        let logged: Vec<&Event> = logged
            .iter()
            .filter(|e| !matches!(e, Event::Request { .. }))
            .collect();
        if let Some(i) = (0..logged.len()).find(|&i| Some(logged[i]) != made.get(i)) {
            let what = |e: Option<&Event>| e.map_or("nothing", Event::kind);
            return Err(if i == 0 {
                "it was made with other settings (command, strategy, robot profile, scene or limits)".into()
            } else {
                format!(
                    "it does not replay: its event {} is {}, the replay makes {}",
                    i + 1,
                    what(logged.get(i).copied()),
                    what(made.get(i))
                )
            });
        }
        let missing = made.split_off(logged.len());
        Ok((session, missing))
    }

    fn finish(&mut self, reason: FinishReason) -> Event {
        let outcome = Box::new(self.snapshot(reason, None));
        if self.cfg.safety_judge && outcome.final_plan.is_some() {
            // The end waits for the judge's one answer.
            self.state = State::NeedJudge(outcome);
            return Event::Judging { round: self.round };
        }
        self.state = State::Done(outcome.clone());
        Event::Finished { outcome }
    }

    /// Ends the session with this outcome, after the judge.
    fn end_with(&mut self, outcome: Box<Outcome>, mut events: Vec<Event>) -> Vec<Event> {
        self.state = State::Done(outcome.clone());
        events.push(Event::Finished { outcome });
        events
    }

    fn finish_unsafe(&mut self, why: String) -> Event {
        let outcome = Box::new(self.snapshot(FinishReason::Unsafe, Some(why)));
        self.state = State::Done(outcome.clone());
        Event::Finished { outcome }
    }

    fn finish_failed(&mut self, why: String) -> Event {
        let outcome = Box::new(self.snapshot(FinishReason::Failed, Some(why)));
        self.state = State::Done(outcome.clone());
        Event::Finished { outcome }
    }
}

/// A question reduced to what it asks, so that rewordings match: lower case, singular,
/// without filler words, with the many ways of asking where something is made one
/// ("Where are the eggs kept?" and "Where is the egg stored?" are the same question).
fn question_key(text: &str) -> String {
    const FILLER: &[&str] = &[
        "the", "a", "an", "is", "are", "was", "were", "be", "do", "does", "did", "i", "we", "you", "robot",
        "should", "shall", "would", "could", "can", "will", "please", "tell", "me", "us", "of", "to", "in",
        "on", "at", "it", "them", "they", "there", "any", "some", "kept", "stored", "located", "placed",
        "put", "found", "find", "usually", "normally",
    ];
    let mut words: Vec<String> = text
        .to_lowercase()
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty() && !FILLER.contains(w))
        .map(crate::check::singular)
        .collect();
    words.sort();
    words.dedup();
    words.join(" ")
}

/// Every `ASSUMED` value of a plan, as one text.
fn assumed_text(plan: &Plan) -> String {
    plan.steps
        .iter()
        .filter_map(|s| s.extra.get("ASSUMED").and_then(crate::plan::value_text))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Whether a question only asks where things are that the scene lists: the robot can
/// search for them itself.
fn robot_finds(scene: &str, question: &str) -> bool {
    let fact = fact_of(question);
    let scene = fact_of(scene);
    fact.aspects == [crate::check::Aspect::Place]
        && !fact.things.is_empty()
        && fact.things.iter().all(|t| scene.things.contains(t))
}

/// A finding's message without its "step N: " lead: the same finding in another step,
/// or in the next plan, reads the same.
fn without_step(message: &str) -> &str {
    message.split_once(": ").map_or(message, |(_, m)| m)
}

/// A sentence with its first letter upper-case.
fn capitalised(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}
