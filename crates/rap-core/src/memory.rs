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

    /// The facts about the things a task uses (`things`: the words of the command and its
    /// scene, then the things its plan's steps act on, [`task_things`]), most relevant
    /// first (more of their subjects named, then newer), leaving out `skip`, within
    /// `tokens` (what `skip` already used counts against it too). A fact concerns the task
    /// when what it is about, its [`subjects`], is among them; a word it only mentions
    /// does not make it so ("How much salt should I add to the pasta water?" is about the
    /// salt, not about watering the plants). The memory is used, not dumped.
    pub fn relevant(&self, things: &[String], skip: &[i64]) -> Vec<&Remembered> {
        let mut scored: Vec<(usize, usize, &Remembered)> = self
            .facts
            .iter()
            .enumerate()
            .filter(|(_, m)| !skip.contains(&m.id))
            .filter_map(|(i, m)| {
                let hits = subjects(&m.question)
                    .iter()
                    .filter(|t| things.contains(t))
                    .count();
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

/// What a remembered question is about: the things it names before its first
/// preposition, without the verbs ("How much salt should I add to the pasta water?" is
/// about the salt; "Where are the eggs and the frying pan?" about the eggs and the pan),
/// else every thing it names.
pub fn subjects(question: &str) -> Vec<String> {
    const BOUNDS: [&str; 14] = [
        "to", "for", "in", "on", "into", "onto", "with", "from", "at", "after", "before", "if", "so", "when",
    ];
    const VERBS: [&str; 32] = [
        "add", "use", "make", "cook", "put", "take", "bring", "cut", "boil", "heat", "pour", "serve", "wash",
        "clean", "peel", "mix", "stir", "fry", "bake", "go", "keep", "store", "get", "place", "leave",
        "open", "close", "fill", "start", "need", "want", "prefer",
    ];
    let lower = question.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect();
    let end = words
        .iter()
        .position(|w| BOUNDS.contains(w))
        .unwrap_or(words.len());
    let nouns = |text: &str| -> Vec<String> {
        fact_of(text)
            .things
            .into_iter()
            .filter(|t| !VERBS.contains(&t.as_str()))
            .collect()
    };
    let before = nouns(&words[..end].join(" "));
    if before.is_empty() {
        nouns(question)
    } else {
        before
    }
}

/// The things a task uses, for [`Memory::relevant`]: the words of its command and scene,
/// and what each step of its plan acts on (each OBJECT's names: "pot of water" is the
/// pot and the water).
pub fn task_things(command: &str, plan: Option<&crate::plan::Plan>) -> Vec<String> {
    let mut out = fact_of(command).things;
    for step in plan.map(|p| p.steps.as_slice()).unwrap_or_default() {
        for name in step
            .object
            .as_deref()
            .map(crate::check::names)
            .unwrap_or_default()
        {
            if !out.contains(&name) {
                out.push(name);
            }
        }
    }
    out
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
        let eggs = task_things("Make scrambled eggs.", None);
        let got: Vec<i64> = memory.relevant(&eggs, &[]).iter().map(|m| m.id).collect();
        assert_eq!(
            got,
            [3, 1],
            "newer first among equals; the watering can is not dumped"
        );
        assert_eq!(memory.relevant(&eggs, &[3]).len(), 1);
        memory.tokens = 16;
        assert_eq!(memory.relevant(&eggs, &[]).len(), 1, "bounded");
        assert!(memory.relevant(&eggs, &[1, 3]).is_empty());
    }

    /// A fact concerns a task when what it is about is a thing the task uses: the plan's
    /// objects count, a word the fact only mentions does not.
    #[test]
    fn the_memory_tells_the_facts_about_the_things_the_task_uses() {
        let memory = Memory {
            facts: vec![
                fact(1, "How much salt should I add to the pasta water?", "A teaspoon."),
                fact(2, "Where is the bread kept?", "In the bread bin."),
                fact(3, "Where is the toaster?", "On the counter by the window."),
                fact(4, "Where is the watering can?", "On the balcony."),
            ],
            tokens: DEFAULT_TOKENS,
            household: None,
        };
        let ids = |things: &[String]| -> Vec<i64> {
            let mut v: Vec<i64> = memory.relevant(things, &[]).iter().map(|m| m.id).collect();
            v.sort();
            v
        };
        // Watering the plants shares "water" with the pasta water: not its fact.
        assert_eq!(ids(&task_things("Water the plants.", None)), Vec::<i64>::new());
        let watering: crate::plan::Plan = serde_json::from_str(
            r#"[{"ACTION": "GRASP", "OBJECT": "watering can", "ROBOT POSITION": "balcony", "GRIPPER_L": null, "GRIPPER_R": "watering can"},
                {"ACTION": "POUR", "OBJECT": "plants", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": "watering can"}]"#,
        )
        .unwrap();
        assert_eq!(ids(&task_things("Water the plants.", Some(&watering))), [4]);
        // Toast is made of bread in a toaster: once the plan uses them, their facts.
        let toast: crate::plan::Plan = serde_json::from_str(
            r#"[{"ACTION": "GRASP", "OBJECT": "slice of bread", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "slice of bread"},
                {"ACTION": "PUT_IN", "OBJECT": "toaster", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}]"#,
        )
        .unwrap();
        assert_eq!(ids(&task_things("Make toast.", Some(&toast))), [2, 3]);
        // Cooking pasta is the salt's task.
        assert_eq!(ids(&task_things("Cook pasta with a little salt.", None)), [1]);
        assert_eq!(
            subjects("How much salt should I add to the pasta water?"),
            ["salt"]
        );
        assert_eq!(
            subjects("Where are the eggs and the frying pan?"),
            ["egg", "frying", "pan"]
        );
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
