//! What a household has told the robot before: facts from earlier sessions (a question,
//! MASTER's answer in their words, and what it is about, read as a question's fact), the
//! part of them a session is given, and what a session teaches the memory.
//!
//! The memory itself (SQLite, per household) lives outside the core; here are the rules:
//! which facts concern a command or a plan ([`Memory::relevant`], bounded in tokens),
//! which remembered fact answers a question ([`Memory::recall`]), when a later answer
//! replaces an earlier one ([`replaces`]), how a confirmation is read ([`confirmation`]),
//! and what a session's events change ([`Learner`]).

use crate::check::{Aspect, names};
use crate::facts::{Fact, fact_of};
use crate::plan::{Plan, value_text};
use crate::session::{Event, ReviewDecision};
use serde::{Deserialize, Serialize};

/// The reply tokens a session gives remembered facts by default (about 1,600 characters).
pub const DEFAULT_TOKENS: u32 = 400;

/// One thing MASTER said before.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Remembered {
    /// Its id in the household's memory.
    pub id: i64,
    /// The question it answered (or, from a review, the key it set).
    pub question: String,
    /// The answer, in MASTER's words.
    pub answer: String,
    /// The things it is about, singular.
    pub things: Vec<String>,
    /// What about them.
    pub aspects: Vec<Aspect>,
    /// Why it is confirmed with MASTER before it is trusted, when it is (it is old, or
    /// MASTER changed it last time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm: Option<String>,
}

impl Remembered {
    /// The fact it states, as a question's fact.
    pub fn fact(&self) -> Fact {
        Fact {
            aspects: self.aspects.clone(),
            things: self.things.clone(),
        }
    }

    /// Whether it is trusted as it is (not to be confirmed first).
    pub fn trusted(&self) -> bool {
        self.confirm.is_none()
    }
}

/// The household's facts a session starts with, and how many tokens of them it may put
/// in a prompt.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Memory {
    /// Every current fact, newest last.
    pub facts: Vec<Remembered>,
    /// Most tokens of remembered facts in the prompt (about four characters a token).
    pub tokens: u32,
    /// The household they are of, when the session keeps what it learns (a front-end
    /// that resumes the session from its log learns where to keep it from here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub household: Option<String>,
}

impl Default for Memory {
    fn default() -> Self {
        Memory {
            facts: Vec::new(),
            tokens: DEFAULT_TOKENS,
            household: None,
        }
    }
}

impl Memory {
    /// Whether there is nothing remembered.
    pub fn is_empty(&self) -> bool {
        self.facts.is_empty()
    }

    /// Whether there is no memory at all (none remembered, no household): not logged.
    pub fn is_unset(&self) -> bool {
        self.facts.is_empty() && self.household.is_none()
    }

    /// The facts that concern a text (a command with its scene, or a plan), most relevant
    /// first (more of their things named, then newer), leaving out `skip`, within
    /// `tokens` (what `skip` already used counts against it too). Facts that concern
    /// nothing in the text are not given: the memory is used, not dumped.
    pub fn relevant(&self, text: &str, skip: &[i64]) -> Vec<&Remembered> {
        let words = fact_of(text).things;
        let mut scored: Vec<(usize, usize, &Remembered)> = self
            .facts
            .iter()
            .enumerate()
            .filter(|(_, m)| !skip.contains(&m.id))
            .filter_map(|(i, m)| {
                let hits = m.things.iter().filter(|t| words.contains(t)).count();
                (hits > 0).then_some((hits, i, m))
            })
            .collect();
        scored.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));
        let mut left = (self.tokens as usize).saturating_sub(
            self.facts
                .iter()
                .filter(|m| skip.contains(&m.id))
                .map(cost)
                .sum::<usize>(),
        );
        let mut out = Vec::new();
        for (_, _, m) in scored {
            let c = cost(m);
            if c <= left {
                left -= c;
                out.push(m);
            }
        }
        out
    }

    /// The remembered fact that answers a question: the newest whose fact covers what it
    /// asks (so "Where is the frying pan?" is answered by "Where are the eggs and the
    /// frying pan?").
    pub fn recall(&self, question: &str) -> Option<&Remembered> {
        let asked = fact_of(question);
        self.facts.iter().rev().find(|m| m.fact().covers(&asked))
    }

    /// The fact with this id.
    pub fn get(&self, id: i64) -> Option<&Remembered> {
        self.facts.iter().find(|m| m.id == id)
    }
}

/// The tokens a fact takes in a prompt, estimated.
fn cost(m: &Remembered) -> usize {
    (m.question.len() + m.answer.len()) / 4 + 6
}

/// Whether a later fact replaces an earlier one in the memory (the earlier one goes to
/// the history): the same aspects, of things all of which the later one names.
pub fn replaces(later: &Fact, earlier: &Fact) -> bool {
    let mut a = later.aspects.clone();
    let mut b = earlier.aspects.clone();
    a.sort();
    a.dedup();
    b.sort();
    b.dedup();
    a == b && !earlier.things.is_empty() && earlier.things.iter().all(|t| later.things.contains(t))
}

/// A question about a fact to be confirmed, as the person reads it: the model's question
/// with what was said last time in parentheses (which the question's fact leaves out,
/// so it is still the same question).
pub fn confirmation_question(question: &str, m: &Remembered) -> String {
    format!(
        "{} (Last time you said: \"{}\". Is that still so?)",
        question.trim(),
        m.answer.trim().trim_end_matches('.')
    )
}

/// How the person answered a confirmation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Confirmation {
    /// Still so.
    Yes,
    /// No longer so, and nothing said instead.
    No,
    /// Something else instead: the new answer.
    Instead(String),
}

/// Reads the answer to a confirmation: "yes", "still", "correct" ... confirm; a bare
/// "no" withdraws; anything else ("No, in the pantry now.") is the new answer.
pub fn confirmation(answer: &str) -> Confirmation {
    let a = answer.trim().to_lowercase();
    let words: Vec<&str> = a
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect();
    const YES: &[&str] = &[
        "yes", "yeah", "yep", "yup", "still", "correct", "right", "true", "sure", "indeed", "same", "ok",
        "okay", "y",
    ];
    const NO: &[&str] = &[
        "no", "nope", "not", "n", "anymore", "longer", "any", "more", "wrong", "false",
    ];
    match words.first() {
        Some(w) if YES.contains(w) && words.len() <= 4 && !words.contains(&"but") => Confirmation::Yes,
        Some(_) if words.iter().all(|w| NO.contains(w)) => Confirmation::No,
        _ => Confirmation::Instead(answer.trim().to_string()),
    }
}

/// Where a remembered fact came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// MASTER answered a question.
    Answer,
    /// MASTER set a value when editing a plan at review.
    Review,
    /// Someone edited it in the memory itself.
    Edit,
    /// It was imported.
    Import,
}

impl Source {
    /// Its name, as stored.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Answer => "answer",
            Source::Review => "review",
            Source::Edit => "edit",
            Source::Import => "import",
        }
    }
}

/// A fact a session taught.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Learned {
    /// The question (or the key set at review).
    pub question: String,
    /// The answer.
    pub answer: String,
    /// The fact, as a question's fact.
    pub fact: Fact,
    /// Where it came from.
    pub source: Source,
}

/// What an event changes in the memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Change {
    /// A new fact, replacing what it [`replaces`].
    Learn(Learned),
    /// A remembered fact answered a question.
    Used(i64),
    /// MASTER confirmed a fact.
    Confirmed(i64),
    /// MASTER said a fact is no longer so.
    Withdrawn(i64),
    /// MASTER said something else instead of a remembered fact.
    Corrected {
        /// The fact.
        id: i64,
        /// The new answer.
        answer: String,
    },
}

/// Reads a session's events, in order, into changes of the memory: answers become facts
/// (a declined question is none), recalls are uses, confirmations confirm, withdraw or
/// correct, and the values MASTER set when editing the final plan at review become facts
/// about the steps' objects.
#[derive(Debug, Clone, Default)]
pub struct Learner {
    final_plan: Option<Plan>,
}

impl Learner {
    /// A learner at the start of a session.
    pub fn new() -> Self {
        Learner::default()
    }

    /// What this event changes.
    pub fn observe(&mut self, event: &Event) -> Vec<Change> {
        match event {
            Event::Answered { answers, .. } => answers
                .iter()
                .filter_map(|qa| {
                    let answer = qa.answer.as_deref()?.trim();
                    // Leave to run a hazard, and the choice among calibrated meanings, hold
                    // for that session only.
                    if answer.is_empty()
                        || qa.question.starts_with(crate::session::SAFETY_PREFIX)
                        || qa.question.starts_with(crate::clarify::QUESTION_PREFIX)
                        || qa.question.starts_with(crate::clarify::OPEN_PREFIX)
                    {
                        return None;
                    }
                    if let Some(id) = qa.confirms {
                        return Some(match confirmation(answer) {
                            Confirmation::Yes => Change::Confirmed(id),
                            Confirmation::No => Change::Withdrawn(id),
                            Confirmation::Instead(a) => Change::Corrected { id, answer: a },
                        });
                    }
                    let fact = fact_of(&qa.question);
                    (!fact.things.is_empty()).then(|| {
                        Change::Learn(Learned {
                            question: qa.question.trim().to_string(),
                            answer: answer.to_string(),
                            fact,
                            source: Source::Answer,
                        })
                    })
                })
                .collect(),
            Event::Recalled { answers, .. } => answers.iter().map(|r| Change::Used(r.memory)).collect(),
            Event::Finished { outcome } => {
                self.final_plan = outcome.final_plan.clone();
                Vec::new()
            }
            Event::Reviewed {
                decision: ReviewDecision::Edited,
                plan: Some(after),
                ..
            } => {
                let before = self.final_plan.take().unwrap_or(Plan { steps: Vec::new() });
                review_facts(&before, after)
                    .into_iter()
                    .map(Change::Learn)
                    .collect()
            }
            _ => Vec::new(),
        }
    }
}

/// Keys whose values are no fact about the step's object.
const NOT_FACTS: &[&str] = &["NOTE", "ASSUMED", "REASON", "COMMENT"];

/// The values MASTER set at review (a key added or changed on a step of the same action
/// and object), as facts about the step's object.
fn review_facts(before: &Plan, after: &Plan) -> Vec<Learned> {
    let mut used = vec![false; before.steps.len()];
    let mut out = Vec::new();
    for step in &after.steps {
        let Some(object) = step.object.as_deref().filter(|o| !o.trim().is_empty()) else {
            continue;
        };
        let old = before.steps.iter().enumerate().find(|(i, s)| {
            !used[*i] && s.action.eq_ignore_ascii_case(&step.action) && s.object.as_deref() == Some(object)
        });
        if let Some((i, _)) = old {
            used[i] = true;
        }
        for (key, value) in &step.extra {
            if NOT_FACTS.contains(&key.to_uppercase().as_str()) {
                continue;
            }
            let Some(value) = value_text(value).filter(|v| !v.trim().is_empty()) else {
                continue;
            };
            let was = old.and_then(|(_, s)| s.extra.get(key)).and_then(value_text);
            if was.as_deref() == Some(value.as_str()) {
                continue;
            }
            let things = names(object);
            if things.is_empty() {
                continue;
            }
            out.push(Learned {
                question: format!("{key} for {} {object}?", step.action),
                answer: value,
                fact: Fact {
                    aspects: vec![key_aspect(key)],
                    things,
                },
                source: Source::Review,
            });
        }
    }
    out
}

/// What a step key says about its object.
pub fn key_aspect(key: &str) -> Aspect {
    let k = key.to_uppercase();
    let has = |ws: &[&str]| ws.iter().any(|w| k.contains(w));
    if has(&["TARGET", "DESTINATION", "SERVE", "PUT"]) {
        Aspect::Destination
    } else if has(&["LOCATION", "FROM", "PLACE", "SOURCE", "WHERE"]) {
        Aspect::Place
    } else if has(&["AMOUNT", "QUANTITY", "VOLUME", "COUNT", "NUMBER"]) {
        Aspect::Amount
    } else if has(&["TIME", "DURATION", "UNTIL"]) {
        Aspect::Time
    } else if has(&["SIZE"]) {
        Aspect::Size
    } else {
        Aspect::Other
    }
}

/// A question answered from memory, not put to the person.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Recall {
    /// The model's question.
    pub question: String,
    /// The remembered answer given for it.
    pub answer: String,
    /// The remembered fact's id.
    pub memory: i64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fact(id: i64, question: &str, answer: &str) -> Remembered {
        let f = fact_of(question);
        Remembered {
            id,
            question: question.into(),
            answer: answer.into(),
            things: f.things,
            aspects: f.aspects,
            confirm: None,
        }
    }

    #[test]
    fn relevant_facts_are_the_ones_the_text_names_within_the_budget() {
        let mut memory = Memory {
            facts: vec![
                fact(1, "Where are the eggs?", "In the fridge, second shelf."),
                fact(2, "Where is the watering can?", "On the balcony."),
                fact(3, "How many eggs do you like?", "Two."),
            ],
            tokens: DEFAULT_TOKENS,
            household: None,
        };
        let got: Vec<i64> = memory
            .relevant("Make scrambled eggs.", &[])
            .iter()
            .map(|m| m.id)
            .collect();
        assert_eq!(
            got,
            [3, 1],
            "newer first among equals; the watering can is not dumped"
        );
        assert_eq!(memory.relevant("Make scrambled eggs.", &[3]).len(), 1);
        memory.tokens = 16;
        assert_eq!(memory.relevant("Make scrambled eggs.", &[]).len(), 1, "bounded");
        assert!(memory.relevant("Make scrambled eggs.", &[1, 3]).is_empty());
    }

    #[test]
    fn a_fact_answers_the_questions_it_covers_the_newest_first() {
        let memory = Memory {
            facts: vec![
                fact(1, "Where are the eggs and the frying pan?", "Fridge; cupboard."),
                fact(2, "Where is the frying pan?", "On the stove."),
            ],
            tokens: DEFAULT_TOKENS,
            household: None,
        };
        assert_eq!(
            memory.recall("Where can I find the frying pan?").map(|m| m.id),
            Some(2)
        );
        assert_eq!(memory.recall("Where are the eggs kept?").map(|m| m.id), Some(1));
        assert_eq!(memory.recall("How many eggs?"), None, "another aspect");
        assert_eq!(memory.recall("Where is the salt?"), None);
    }

    #[test]
    fn a_later_answer_replaces_only_what_it_covers() {
        let both = fact_of("Where are the eggs and the pan?");
        let eggs = fact_of("Where are the eggs kept?");
        assert!(replaces(&both, &eggs));
        assert!(!replaces(&eggs, &both), "the pan's place stays");
        assert!(!replaces(&fact_of("How many eggs?"), &eggs));
    }

    #[test]
    fn confirmations_read_yes_no_and_something_else() {
        assert_eq!(confirmation("Yes."), Confirmation::Yes);
        assert_eq!(confirmation("still there"), Confirmation::Yes);
        assert_eq!(confirmation("No."), Confirmation::No);
        assert_eq!(confirmation("not anymore"), Confirmation::No);
        assert_eq!(
            confirmation("No, they are in the pantry now."),
            Confirmation::Instead("No, they are in the pantry now.".into())
        );
        assert_eq!(
            confirmation("Yes, but use the brown ones"),
            Confirmation::Instead("Yes, but use the brown ones".into())
        );
        let m = fact(4, "Where are the eggs?", "In the fridge.");
        let q = confirmation_question("Where are the eggs?", &m);
        assert_eq!(
            q,
            "Where are the eggs? (Last time you said: \"In the fridge\". Is that still so?)"
        );
        assert_eq!(
            fact_of(&q),
            fact_of("Where are the eggs?"),
            "still the same question"
        );
    }

    #[test]
    fn review_edits_become_facts_about_the_steps_object() {
        let plan = |amount: &str| -> Plan {
            serde_json::from_str(&format!(
                r#"[{{"ACTION":"GRASP","OBJECT":"eggs","ROBOT POSITION":"fridge","GRIPPER_L":"eggs","GRIPPER_R":null,"AMOUNT":"{amount}","NOTE":"gently"}}]"#
            ))
            .unwrap()
        };
        let learned = review_facts(&plan("2"), &plan("3"));
        assert_eq!(learned.len(), 1, "{learned:?}");
        assert_eq!(learned[0].answer, "3");
        assert_eq!(learned[0].fact.aspects, [Aspect::Amount]);
        assert_eq!(learned[0].fact.things, ["egg"]);
        assert!(review_facts(&plan("2"), &plan("2")).is_empty(), "nothing changed");

        // Through the events: the final plan, then the person's edit of it at review.
        let (s, _) = crate::session::Session::new(crate::session::SessionConfig::new("Make scrambled egg."));
        let mut outcome = s.snapshot(crate::session::FinishReason::NothingMissing, None);
        outcome.final_plan = Some(plan("2"));
        let mut learner = Learner::new();
        assert!(
            learner
                .observe(&Event::Finished {
                    outcome: Box::new(outcome)
                })
                .is_empty()
        );
        // What the person says to a safety question or the calibrated choice is not kept.
        let qa = |q: &str| crate::prompt::QA {
            question: q.into(),
            answer: Some("Yes, go ahead.".into()),
            from_check: false,
            confirms: None,
            remembered: false,
        };
        assert!(learner
            .observe(&Event::Answered {
                round: 1,
                answers: vec![
                    qa("For safety: The plan leaves the stove on. Shall I do it as planned, or how should I do it instead?"),
                    qa("Which do you mean: A) the Coke: bring it to MASTER; B) the Sprite: bring it to MASTER?"),
                ],
            })
            .is_empty());
        let changes = learner.observe(&Event::Reviewed {
            decision: ReviewDecision::Edited,
            edits: vec!["step 1: AMOUNT 2 -> 3".into()],
            plan: Some(plan("3")),
            reason: None,
        });
        assert!(
            matches!(&changes[..], [Change::Learn(l)] if l.source == Source::Review && l.answer == "3"),
            "{changes:?}"
        );
        let approved = learner.observe(&Event::Reviewed {
            decision: ReviewDecision::Approved,
            edits: Vec::new(),
            plan: None,
            reason: None,
        });
        assert!(approved.is_empty(), "an approval as it is sets nothing");
    }
}
