//! The plan-analyse-ask loop as a state machine with no I/O.
//!
//! The session says what it needs next ([`Session::next_action`]): a model call, the
//! person's answers, or nothing because it is done. A front-end does that work and feeds
//! the result back (`on_model_reply`, `on_model_error`, `on_answers`); every change is
//! returned as [`Event`]s, which front-ends show and log.

use crate::check::{Finding, FindingKind, Known, check};
use crate::facts::{Fact, fact_of, fact_of_finding};
use crate::memory::{Recall, Remembered};
use crate::model::{ChatMessage, ChatRequest, ChatResponse, ModelError, ReplyFormat, Role, Usage};
use crate::plan::Plan;
use crate::prompt::{self, QA, RoundNotes, Strategy};
use crate::reply::{DiagCode, Importance, ParsedReply, Question, ReplyBounds, parse_reply, reply_schema};
use crate::safety::{Level as SafetyLevel, SafetyFinding};

mod decide;
mod glance;
mod review;
mod types;

pub use types::*;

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
    /// The safety questions of the current plan, asked before the model's, each with its
    /// finding's key: it counts as asked (`safety_done`) only once it reaches the person,
    /// so a plan the world check sends back first keeps its question for the next plan.
    safety_asks: Vec<(String, Question)>,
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
    /// How many times a final plan was run.
    executions: u32,
    /// A run's failure waiting for MASTER's answer before it goes to the model.
    feedback: Option<String>,
    /// The person's glance at the model's own choices before the end.
    glance: glance::Glance,
    /// Steps the world check finds cannot work, waiting to go to the model with the
    /// answers of this round.
    repair_pending: Option<String>,
}

impl Session {
    /// Starts a session; the events say so.
    pub fn new(cfg: SessionConfig) -> (Session, Vec<Event>) {
        let system_prompt = match cfg.strategy {
            Strategy::Paper => prompt::paper_system_prompt(
                &cfg.profile,
                cfg.scene.as_deref(),
                cfg.paper_importance,
                cfg.budget.max_questions,
            ),
            Strategy::Compact => {
                prompt::compact_system_prompt(&cfg.profile, cfg.scene.as_deref(), cfg.budget.max_questions)
            }
        };
        let context = format!("{} {}", cfg.command, cfg.scene.as_deref().unwrap_or_default());
        let things = crate::memory::task_things(&context, None);
        let given: Vec<i64> = cfg.memory.relevant(&things, &[]).iter().map(|m| m.id).collect();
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
                    // The open question ("What exactly do you mean ...?") offers none.
                    options: cfg
                        .clarify
                        .as_ref()
                        .filter(|c| !c.options.is_empty())
                        .map(crate::clarify::Clarified::choices)
                        .unwrap_or_default(),
                    ..Default::default()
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
            world: cfg.world.clone(),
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
            executions: 0,
            feedback: None,
            glance: glance::Glance::default(),
            repair_pending: None,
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
            // A robot that can do only its listed actions gets them as the only ACTION
            // values a schema-held model may write.
            (Strategy::Compact, true) => ReplyFormat::JsonSchema {
                name: REPLY_SCHEMA_NAME.into(),
                schema: crate::reply::with_actions(
                    reply_schema(ReplyBounds::default()),
                    &if self.cfg.profile.vocabulary.closed {
                        self.cfg.profile.vocabulary.action_names()
                    } else {
                        Vec::new()
                    },
                ),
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
            // The model also asks: the repair rides with the answers of this round's
            // questions rather than costing a request of its own (it is sent alone only
            // if no question reaches the person).
            if !questions.is_empty() && round < self.cfg.budget.max_rounds {
                self.repair_pending = Some(problem);
                return Some(findings);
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
        // Only MASTER's go-ahead in words that say so lets a hazard through: a question
        // left to the robot, or answered with another way to do it ("Crack it first."),
        // is no leave to run it, and the plan is treated as refused when it still has it.
        let declined = |k: &str| {
            self.safety_done.iter().filter(|(d, _)| d == k).any(|(_, text)| {
                self.questions
                    .iter()
                    .any(|q| &q.text == text && !q.answer.as_deref().is_some_and(goes_ahead))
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
            // One sentence: the findings' own full stops go ("...a fire; step 6: ...").
            let why: Vec<&str> = refused
                .iter()
                .map(|f| f.message.trim().trim_end_matches('.'))
                .collect();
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
                crate::text::capitalised(&without_step(&f.message).replacen("it ", "the plan ", 1))
            );
            self.safety_asks.push((
                k,
                Question {
                    text,
                    importance: Some(Importance::Critical),
                    reason: Some(format!("safety rule {}", f.rule)),
                    ..Default::default()
                },
            ));
        }
        true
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

    /// How many questions about the task the person was asked: safety questions are
    /// leave to run a hazard, outside the question budget.
    pub(super) fn questions_spent(&self) -> u32 {
        self.questions
            .iter()
            .filter(|q| !q.text.starts_with(SAFETY_PREFIX))
            .count() as u32
    }

    /// How many more questions the person answers, when the budget limits them.
    fn questions_left(&self) -> Option<u32> {
        self.cfg
            .budget
            .max_questions
            .map(|max| max.saturating_sub(self.questions_spent()))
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
            questions_left: self.questions_left(),
            repair: self.repair_pending.take(),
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
        if ask.questions.first().is_some_and(|q| !q.chosen.is_empty()) {
            return self.on_glance(ask, answers);
        }
        // A multiple choice's letter stands for its choice: the model hears the meaning.
        let answers: Vec<Option<String>> = match (&self.cfg.clarify, ask.round) {
            (Some(c), 0) if ask.questions.first().is_some_and(|q| !q.options.is_empty()) => answers
                .into_iter()
                .map(|a| a.and_then(|a| c.meaning(&a)))
                .collect(),
            _ => answers,
        };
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
        if let Some(feedback) = self.feedback.take() {
            // The question a failed run asked: its answer goes back with the failure.
            let said = qas.first().map_or(String::new(), |qa| {
                format!(
                    "MASTER was asked: {}\nMASTER answered: {}\n\n",
                    qa.question,
                    qa.answer.as_deref().unwrap_or("(no answer: choose yourself)")
                )
            });
            self.one_more_round(format!("{said}{feedback}"));
        } else if ask.round == 0 {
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

    /// The simulated task the session's plan is for, when there is one.
    pub fn world(&self) -> Option<&str> {
        self.cfg.world.as_deref()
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
            // A refused plan keeps what the rules found in it, for the person to see.
            safety: self
                .last_plan
                .as_ref()
                .filter(|_| failure.is_none() || finished == FinishReason::Unsafe)
                .map(|p| crate::safety::safety_check(p, &self.cfg.profile.safety))
                .unwrap_or_default(),
            recalled: self.recalled.clone(),
            execution: None,
            confirmations: self.glance.confirmations.clone(),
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

/// Whether a question only asks where things are that the scene lists, or where to find
/// any one of a kind ("Where can I find a bowl and a fork?": no particular one is meant):
/// the robot can search for them itself.
fn robot_finds(scene: &str, question: &str) -> bool {
    let fact = fact_of(question);
    if fact.aspects != [crate::check::Aspect::Place] || fact.things.is_empty() {
        return false;
    }
    let scene = fact_of(scene);
    fact.things.iter().all(|t| scene.things.contains(t)) || any_one_will_do(question)
}

/// Whether a question names its things only with an indefinite article ("a bowl", "an
/// apron", "any knife") before a purpose clause ("... to beat the eggs"): it asks for any
/// one of a kind, not for a particular thing MASTER has in mind.
fn any_one_will_do(question: &str) -> bool {
    let lower = question.to_lowercase();
    let asked = [" to ", " for ", " so "]
        .iter()
        .filter_map(|p| lower.find(p))
        .min()
        .map_or(lower.as_str(), |i| &lower[..i]);
    let words: Vec<&str> = asked
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .collect();
    const DEFINITE: [&str; 11] = [
        "the", "my", "your", "our", "his", "her", "their", "this", "that", "these", "those",
    ];
    words.iter().any(|w| ["a", "an", "any"].contains(w)) && !words.iter().any(|w| DEFINITE.contains(w))
}

/// A finding's message without its "step N: " lead: the same finding in another step,
/// or in the next plan, reads the same.
fn without_step(message: &str) -> &str {
    message.split_once(": ").map_or(message, |(_, m)| m)
}

/// The words of an answer (letters, digits and apostrophes), for reading short replies.
fn answer_words(lower: &str) -> Vec<&str> {
    lower
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .collect()
}

/// Whether an answer to a safety question is MASTER's go-ahead in words that say so
/// ("Yes, do it as planned.", "OK", "Go ahead."): a short assent, or "as planned" / "go
/// ahead", with nothing against it ("no", "but", "instead", "first" ...).
pub(crate) fn goes_ahead(answer: &str) -> bool {
    let a = answer.to_lowercase();
    let words = answer_words(&a);
    const AGAINST: [&str; 12] = [
        "no", "not", "don't", "dont", "never", "but", "instead", "first", "rather", "without", "except",
        "stop",
    ];
    const ASSENT: [&str; 9] = [
        "yes", "yeah", "yep", "ok", "okay", "sure", "fine", "proceed", "go",
    ];
    if words.iter().any(|w| AGAINST.contains(w)) {
        return false;
    }
    a.contains("as planned")
        || a.contains("go ahead")
        || (words.len() <= 4 && words.first().is_some_and(|w| ASSENT.contains(w)))
}

#[cfg(test)]
mod tests {
    /// A go-ahead is an assent in words that say so; another way to do it, or an assent
    /// with a "but", is none.
    #[test]
    fn only_a_go_ahead_in_words_that_say_so_is_one() {
        for yes in [
            "Yes, do it as planned.",
            "OK",
            "Go ahead.",
            "yes",
            "Sure, go ahead",
            "Fine.",
        ] {
            assert!(super::goes_ahead(yes), "{yes}");
        }
        for no in [
            "Crack it first into a bowl.",
            "No.",
            "Yes, but crack it first.",
            "Don't do it as planned",
            "Use a pan instead",
            "",
        ] {
            assert!(!super::goes_ahead(no), "{no}");
        }
    }
}
