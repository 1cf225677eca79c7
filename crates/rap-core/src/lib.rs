//! The pure core of rap: the Robot Action Plan, prompts, reply parsing and the
//! plan-analyse-ask loop. Nothing here does I/O; the model and the person are reached
//! through the [`Model`] and [`Person`] traits.

#![warn(missing_docs)]

pub mod check;
pub mod clarify;
pub mod execution;
pub mod facts;
pub mod json_repair;
pub mod learn;
pub mod memory;
pub mod model;
pub mod person;
pub mod plan;
pub mod profile;
pub mod prompt;
pub mod reply;
pub mod safety;
pub mod session;
mod text;

pub use execution::{Execution, Setting, Simulator, SimulatorError};
pub use model::{
    BoxFuture, ChatMessage, ChatRequest, ChatResponse, Model, ModelError, ReplyFormat, Role, TextSink, Usage,
};
pub use person::{Person, Refuser, drive};
pub use plan::{Mark, Plan, PlanDiff, Step, align_plans, diff_plans, step_line};
pub use profile::RobotProfile;
pub use prompt::{QA, Strategy};
pub use reply::{Importance, ParsedReply, Question, parse_reply};
pub use session::{
    Action, Ask, AskLevel, AskedQuestion, Budget, DEFAULT_QUESTION_BUDGET, Event, FinishReason, Outcome,
    Review, ReviewDecision, ReviewError, ReviewRecord, Session, SessionConfig,
};
