//! What a question asks, as a fact: which things, and which aspect of them (where they
//! are, how much, how long, how small, where they go, or something else). Two questions
//! about the same fact are one question, however they are worded: "How many eggs should
//! I use?" after "How many eggs?", "Where is the frying pan kept?" after "Where are the
//! eggs and the frying pan?", "egg (2nd of 2)" after "egg (1st of 2)".

use crate::check::{Aspect, Finding, names, question_aspects, singular};

/// A fact a question asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fact {
    /// The aspects it asks about.
    pub aspects: Vec<Aspect>,
    /// The things it names, singular, without articles, question words or numbering.
    pub things: Vec<String>,
}

/// Words of a question that name no thing.
const NOT_THINGS: &[&str] = &[
    "what",
    "where",
    "which",
    "who",
    "whom",
    "how",
    "when",
    "why",
    "whether",
    "much",
    "many",
    "long",
    "should",
    "shall",
    "would",
    "could",
    "can",
    "will",
    "do",
    "does",
    "did",
    "is",
    "are",
    "was",
    "were",
    "be",
    "been",
    "i",
    "we",
    "you",
    "me",
    "us",
    "it",
    "them",
    "they",
    "their",
    "there",
    "robot",
    "please",
    "tell",
    "like",
    "want",
    "prefer",
    "use",
    "used",
    "using",
    "need",
    "needed",
    "find",
    "found",
    "kept",
    "keep",
    "stored",
    "store",
    "located",
    "location",
    "put",
    "place",
    "go",
    "goes",
    "have",
    "has",
    "get",
    "take",
    "make",
    "any",
    "some",
    "the",
    "a",
    "an",
    "of",
    "to",
    "in",
    "on",
    "at",
    "for",
    "from",
    "with",
    "and",
    "or",
    "into",
    "onto",
    "by",
    "this",
    "that",
    "these",
    "those",
    "your",
    "my",
    "our",
    "its",
    "one",
    "ones",
    "kind",
    "type",
    "size",
    "amount",
    "number",
    "quantity",
    "time",
    "way",
    "else",
    "also",
    "so",
    "if",
    "not",
    "usually",
    "normally",
    "exactly",
    "about",
    "roughly",
    "approximately",
    "after",
    "before",
    "then",
    "other",
    "first",
    "second",
    "st",
    "nd",
    "rd",
    "th",
    "each",
    "every",
    "both",
    "left",
    "right",
    "s",
    "otherwise",
    "default",
    "okay",
    "ok",
    "fine",
    "yes",
    "no",
    "shall",
    "let",
    "know",
    "mean",
    "much",
];

/// The fact a question asks for.
pub fn fact_of(question: &str) -> Fact {
    // What is in parentheses is an aside (a confirmation's "Last time you said ..."),
    // not what is asked.
    let base = strip_parens(question).to_lowercase();
    let aspects = question_aspects(&base);
    let mut things: Vec<String> = Vec::new();
    for w in base.split(|c: char| !c.is_alphabetic()).filter(|w| !w.is_empty()) {
        if NOT_THINGS.contains(&w) {
            continue;
        }
        let w = singular(w);
        if !things.contains(&w) {
            things.push(w);
        }
    }
    Fact { aspects, things }
}

/// The fact a missing-fact finding is about: its aspect of its object.
pub fn fact_of_finding(f: &Finding) -> Fact {
    Fact {
        aspects: vec![f.rule.aspect()],
        things: names(f.object.as_deref().unwrap_or_default()),
    }
}

fn strip_parens(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut depth = 0usize;
    for c in text.chars() {
        match c {
            '(' => depth += 1,
            ')' => depth = depth.saturating_sub(1),
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out
}

impl Fact {
    /// Whether asking `self` already asked for `other`: every aspect `other` asks (other
    /// than [`Aspect::Other`]) is one `self` asks, about things all of which `self`
    /// names. A question that asks only something else ("Should I peel them?") is the
    /// same only when it names the very same things.
    pub fn covers(&self, other: &Fact) -> bool {
        if other.things.is_empty() {
            return false;
        }
        let specific: Vec<&Aspect> = other.aspects.iter().filter(|a| **a != Aspect::Other).collect();
        if specific.is_empty() {
            let mut a = self.things.clone();
            let mut b = other.things.clone();
            a.sort();
            b.sort();
            return self.aspects.contains(&Aspect::Other) && a == b;
        }
        specific.iter().all(|a| self.aspects.contains(a))
            && other.things.iter().all(|t| self.things.contains(t))
    }

    /// Whether a question is about this fact's aspect of at least one of its things (the
    /// model's "Where do you keep the salt?" is the check's "where is the salt").
    pub fn asked_by(&self, question: &Fact) -> bool {
        self.aspects
            .iter()
            .all(|a| *a == Aspect::Other || question.aspects.contains(a))
            && self.things.iter().any(|t| question.things.contains(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rewordings_and_parts_of_a_question_are_the_same_fact() {
        let asked = fact_of("Where are the eggs, a mixing bowl, the frying pan and the plates?");
        assert!(asked.covers(&fact_of("Where is the frying pan kept?")));
        assert!(asked.covers(&fact_of("Where can I find the egg (2nd of 2)?")));
        assert!(
            !asked.covers(&fact_of("How many eggs should I use?")),
            "another aspect"
        );
        assert!(!asked.covers(&fact_of("Where is the salt?")), "another thing");
        assert!(fact_of("How many eggs?").covers(&fact_of("How many eggs should I use?")));
        // Where a thing goes is not where it is kept.
        assert!(!fact_of("Where is the plate kept?").covers(&fact_of("Where should I put the plate?")));
        // Something else: only the very same things.
        assert!(fact_of("Do you want salt?").covers(&fact_of("Any salt?")));
        assert!(!fact_of("Do you want salt?").covers(&fact_of("Do you want salt and pepper?")));
    }
}
