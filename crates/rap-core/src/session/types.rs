//! What a session is configured with, what it says happened and how it ends: the
//! types every front-end reads.

use crate::check::Finding;
use crate::memory::{Memory, Recall};
use crate::model::{ChatMessage, ChatRequest, Usage};
use crate::plan::Plan;
use crate::profile::RobotProfile;
use crate::prompt::{QA, Strategy};
use crate::reply::{Diagnostic, Importance, Question};
use crate::safety::SafetyFinding;
use serde::{Deserialize, Serialize};

/// How a safety rule's question to the person begins (such a question is never answered
/// from memory, nor its answer kept: leave to run a hazard is given each time).
pub const SAFETY_PREFIX: &str = "For safety:";

/// The name the structured reply's schema is sent under (backends that bound it
/// themselves, as the embedded model does, recognise it by this name).
pub const REPLY_SCHEMA_NAME: &str = "rap_reply";

/// How many questions a session asks the person in all unless told otherwise (the
/// command line, the server and a profile's `max_questions`): the paper's GPT-4 asked
/// 2.66 a task, and a person answers two without losing patience. The core's own
/// [`Budget::default`] has no limit, as the paper.
pub const DEFAULT_QUESTION_BUDGET: u32 = 2;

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
    /// How many times a final plan that failed when it was run goes back to the model
    /// for a repair (`--execute-feedback`; 0 is EAI's open loop). Only front-ends that run
    /// plans (`Session::on_execution`) use it.
    pub execute_feedback: u32,
    /// The simulated task the plan is for and will run in (a VirtualHome task id), when
    /// there is one: logged, so that a resumed session runs its plan there too.
    pub world: Option<String>,
    /// Whether the person glances at the model's own choices (its `ASSUMED` values and
    /// its defaults for questions not asked) once, before the plan is final, and may
    /// correct them in one answer. Off in [`SessionConfig::new`] (the paper has no such
    /// step); the front-ends turn it on.
    pub confirm_defaults: bool,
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
            execute_feedback: 2,
            world: None,
            confirm_defaults: false,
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
    /// How the final plan fared when it was run (`--execute`), with the number of runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub execution: Option<Executed>,
    /// The person's glance at the model's own choices, when there was one: counted
    /// apart from the questions.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub confirmations: Vec<Confirmation>,
}

/// How the text of the one question that shows the model's own choices begins (it is no
/// question about the task: its answer is no fact to remember, and it is not counted
/// among the questions).
pub const CHOSEN_PREFIX: &str = "What I chose myself:";

/// The person's glance at the model's own choices before the plan is final.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confirmation {
    /// The round of the plan they were shown with.
    pub round: u32,
    /// The choices shown.
    pub items: Vec<crate::reply::Chosen>,
    /// What the person said (`None`: kept them all).
    pub answer: Option<String>,
    /// How many of the choices the answer corrects.
    pub corrected: u32,
}

/// The last run of the final plan, as `--json`'s `execution` and the `executed` event
/// give it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Executed {
    /// How many times a final plan of this session was run, this one included.
    pub attempts: u32,
    /// What the run gave.
    #[serde(flatten)]
    pub run: crate::execution::Execution,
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
    /// A question that is not critical and says what the model will do otherwise, under
    /// a question budget with the glance on: the default stands, and the person sees it
    /// among the model's own choices before the plan is final.
    HasDefault,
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
            SkipReason::HasDefault => "the model's default stands; you see it before the plan is final",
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
            SkipReason::HasDefault => {
                "your default stands: write it in the step, marked ASSUMED; MASTER sees it before the plan is final and may correct it"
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
        /// The simulated task the plan is for, when there is one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        world: Option<String>,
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
        /// What the model does instead, when it said (its default).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        otherwise: Option<String>,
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
    /// The person glanced at the model's own choices: kept them (the session ends), or
    /// corrected some (the model revises the plan once more).
    Confirmed {
        /// The round.
        round: u32,
        /// What was shown, said and corrected.
        confirmation: Confirmation,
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
    /// The final plan was run (`--execute`); a failure goes back to the model as one
    /// more round while `execute_feedback` allows, else a new `finished` event follows.
    Executed {
        /// The run, with its attempt number.
        execution: Executed,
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
            Event::Confirmed { .. } => "confirmed",
            Event::Reviewed { .. } => "reviewed",
            Event::Executed { .. } => "executed",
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
