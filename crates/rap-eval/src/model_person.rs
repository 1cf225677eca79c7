//! The person played by a model (`--person-model`): MASTER, who knows only a scenario's
//! facts, answers the planner's questions as a language model reads them. For runs with a
//! real planner, where the rule-based person's reading of free-form questions is the
//! weak link. The prompt and the reply's reading are pure functions; the call goes
//! through the [`Model`] trait like the planner's.

use crate::scenario::{Fact, Scenario};
use rap_core::model::{BoxFuture, ChatMessage, ChatRequest, Model, ReplyFormat, Role};
use rap_core::person::Person;
use rap_core::session::Ask;
use serde_json::{Value, json};
use std::sync::{Arc, Mutex};

/// One answer of the model-played person: what it says (`None`: it declines) and the
/// facts it used, by id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelAnswer {
    /// The answer as said to the robot; `None` when nothing the person knows answers it.
    pub text: Option<String>,
    /// The ids of the facts the answer gives.
    pub facts: Vec<String>,
}

/// The system prompt: who the person is, the only facts they know, and how to answer.
pub fn person_prompt(command: &str, facts: &[Fact]) -> String {
    let mut p = format!(
        "You are MASTER, the person who told a household robot: \"{command}\". The robot asks you \
         questions before it acts. You know only these facts (id: what you would say):\n"
    );
    for f in facts {
        p.push_str(&format!("- {}: {}\n", f.id, f.answer));
    }
    p.push_str(
        "\nAnswer each question exactly as asked, briefly, from these facts only. Give only the \
         facts the question asks about, never others, even where they would help. Where a \
         question, or a part of it, asks something no fact covers, say for that part that you \
         do not know and the robot should decide; never invent an answer. Where no fact covers \
         any of it, the answer is null.\n\
         Reply with JSON only: {\"answers\": [{\"answer\": \"...\" or null, \"facts\": [\"the \
         ids of the facts you used\"]}]}, one entry per question, in the order asked.",
    );
    p
}

/// The longest answer the person may give, in characters.
const MAX_ANSWER: usize = 600;

/// The JSON Schema of the reply to `n` questions, for backends that hold the model to
/// one: exactly one answer a question, so that a small model cannot run on.
fn reply_schema(n: usize) -> Value {
    json!({
        "type": "object",
        "required": ["answers"],
        "additionalProperties": false,
        "properties": {"answers": {"type": "array", "minItems": n, "maxItems": n, "items": {
            "type": "object",
            "required": ["answer", "facts"],
            "additionalProperties": false,
            "properties": {
                "answer": {"type": ["string", "null"], "maxLength": MAX_ANSWER},
                "facts": {"type": "array", "items": {"type": "string"}, "maxItems": 20}
            }
        }}}
    })
}

/// The request that asks the person model these questions.
pub fn person_request(command: &str, facts: &[Fact], questions: &[String], json_schema: bool) -> ChatRequest {
    let listed: String = questions
        .iter()
        .enumerate()
        .map(|(i, q)| format!("{}. {q}\n", i + 1))
        .collect();
    ChatRequest {
        messages: vec![
            ChatMessage::new(Role::System, person_prompt(command, facts)),
            ChatMessage::new(Role::User, format!("The robot asks:\n{listed}")),
        ],
        temperature: 0.0,
        // Room for every answer at its longest (about four characters a token) and its
        // fact ids; a reply cut off at this bound is refused, not read.
        max_tokens: Some(u32::try_from(64 + questions.len() * (MAX_ANSWER / 4 + 64)).unwrap_or(u32::MAX)),
        format: if json_schema {
            ReplyFormat::JsonSchema {
                name: "person_answers".into(),
                schema: reply_schema(questions.len()),
            }
        } else {
            ReplyFormat::JsonObject
        },
        top_logprobs: None,
    }
}

/// Reads the person model's reply: one [`ModelAnswer`] per question. Fact ids the person
/// does not know are dropped (a model may invent one); an empty answer is a decline. A
/// reply without the answers, or with
/// another number of them, is an error that says so.
pub fn parse_person_reply(text: &str, facts: &[Fact], n: usize) -> Result<Vec<ModelAnswer>, String> {
    let found = rap_core::json_repair::find_json(text);
    let answers = found
        .iter()
        .find_map(|f| f.value.get("answers").and_then(Value::as_array).cloned())
        .or_else(|| found.iter().find_map(|f| f.value.as_array().cloned()))
        .ok_or("the person model's reply holds no answers")?;
    if answers.len() != n {
        return Err(format!(
            "the person model gave {} answers to {n} questions",
            answers.len()
        ));
    }
    Ok(answers
        .iter()
        .map(|a| {
            let text = a
                .get("answer")
                .and_then(Value::as_str)
                .or_else(|| a.as_str())
                .map(str::trim)
                .filter(|t| !t.is_empty() && !t.eq_ignore_ascii_case("null"))
                .map(str::to_string);
            let facts = a
                .get("facts")
                .and_then(Value::as_array)
                .map(|ids| {
                    ids.iter()
                        .filter_map(Value::as_str)
                        .filter(|id| facts.iter().any(|f| f.id == *id))
                        .map(str::to_string)
                        .collect()
                })
                .unwrap_or_default();
            ModelAnswer {
                facts: if text.is_some() { facts } else { Vec::new() },
                text,
            }
        })
        .collect())
}

/// Why the person model gave no answers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PersonError {
    /// The model could not be reached or refused the request.
    #[error("{0}")]
    Model(String),
    /// It replied, but not with one readable answer a question (or was cut off).
    #[error("{0}")]
    Reply(String),
}

/// MASTER played by a model, from a scenario's command and facts.
pub struct ModelPerson {
    model: Arc<dyn Model>,
    command: String,
    facts: Vec<Fact>,
    failure: Arc<Mutex<Option<String>>>,
}

impl ModelPerson {
    /// The person of this scenario, played by `model`.
    pub fn new(model: Arc<dyn Model>, scenario: &Scenario) -> Self {
        ModelPerson {
            model,
            command: scenario.command.clone(),
            facts: scenario.facts.clone(),
            failure: Arc::default(),
        }
    }

    /// Where the person model failed (its server, or a reply without answers), once it
    /// has: the run that used it is not a fair run and is stored as failed.
    pub fn failure(&self) -> Arc<Mutex<Option<String>>> {
        self.failure.clone()
    }

    /// Asks the person model these questions.
    pub async fn ask(&self, questions: &[String]) -> Result<Vec<ModelAnswer>, PersonError> {
        if questions.is_empty() {
            return Ok(Vec::new());
        }
        let request = person_request(
            &self.command,
            &self.facts,
            questions,
            self.model.supports_json_schema(),
        );
        let reply = self
            .model
            .chat(&request)
            .await
            .map_err(|e| PersonError::Model(format!("the person model failed: {}", e.message)))?;
        if reply.finish_reason.as_deref() == Some("length") {
            return Err(PersonError::Reply(
                "the person model's reply was cut off at its length limit".into(),
            ));
        }
        parse_person_reply(&reply.text, &self.facts, questions.len()).map_err(PersonError::Reply)
    }
}

impl Person for ModelPerson {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        Box::pin(async move {
            let questions: Vec<String> = ask.questions.iter().map(|q| q.text.clone()).collect();
            match self.ask(&questions).await {
                Ok(answers) => answers.into_iter().map(|a| a.text).collect(),
                Err(why) => {
                    if let Ok(mut f) = self.failure.lock() {
                        f.get_or_insert(why.to_string());
                    }
                    vec![None; questions.len()]
                }
            }
        })
    }
}
