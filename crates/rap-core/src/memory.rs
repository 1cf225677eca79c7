//! What a household has told the robot before: facts from earlier sessions (a question,
//! MASTER's answer in their words, and what it is about, read as a question's fact), the
//! part of them a session is given, and what a session teaches the memory.
//!
//! The memory itself (SQLite, per household) lives outside the core; here are the rules:
//! which facts concern a command or a plan ([`Memory::relevant`], bounded in tokens),
//! which remembered fact answers a question ([`Memory::recall`]), when a later answer
//! replaces an earlier one ([`replaces`]), how a confirmation is read ([`confirmation`]),
//! and what a session's events change ([`Learner`]).

use crate::check::Aspect;
use crate::facts::{Fact, fact_of};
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
    /// The fact as the model reads it ("question -> answer", marked when it is to be
    /// confirmed).
    pub fn told_line(&self) -> String {
        let confirm = if self.trusted() { "" } else { " (to confirm)" };
        format!("{} -> {}{confirm}", self.question.trim(), self.answer.trim())
    }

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
}
