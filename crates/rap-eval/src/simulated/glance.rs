//! The simulated person's glance at the model's own choices before the plan is final:
//! it corrects the choices its facts contradict, and nothing else.
//!
//! A choice concerns a fact when it is the model's default for a question that asks
//! about the fact (as the person would answer it), or, for a value the plan marks
//! `ASSUMED`, when its words match one of the fact's `about` entries and one of its
//! `cues`. It contradicts the fact when the fact's evidence (what the final plan must
//! say for the fact to count as used) does not all match the choice: "I will cook them
//! for 5 minutes" against "3 ?min". A choice that concerns no fact is left alone.

use super::SimulatedPerson;
use super::known::{has_amount, has_duration};
use super::words::tokenize;
use rap_core::reply::Chosen;

impl SimulatedPerson {
    /// The person's answer to the model's choices: each contradicted one's number with
    /// the fact's answer ("2: The frying pan is in the drawer under the oven."), or
    /// `None` when it keeps them all.
    pub fn glance(&self, chosen: &[Chosen]) -> Option<String> {
        let mut parts = Vec::new();
        for (i, c) in chosen.iter().enumerate() {
            let facts = match &c.question {
                Some(q) => self.analyse(q).facts,
                None => self.concerned(&c.value),
            };
            let wrong: Vec<&str> = facts
                .into_iter()
                .filter(|&f| !self.agrees(f, &c.value))
                .map(|f| self.known.facts[f].answer.as_str())
                .collect();
            if !wrong.is_empty() {
                parts.push(format!("{}: {}", i + 1, wrong.join(" ")));
            }
        }
        (!parts.is_empty()).then(|| parts.join(" "))
    }

    /// The facts whose `about` and `cues` both match a choice's words, and whose answer
    /// is of the choice's kind: a duration for a duration, an amount for an amount, a
    /// place for a place.
    fn concerned(&self, text: &str) -> Vec<usize> {
        let lower = text.to_lowercase();
        let tokens = tokenize(&lower);
        let words: Vec<&str> = tokens.iter().map(|t| t.word.as_str()).collect();
        self.known
            .facts
            .iter()
            .enumerate()
            .filter(|(_, f)| !f.catch_all())
            .filter(|(_, f)| {
                f.about.iter().any(|m| !m.find(&lower, &tokens).is_empty())
                    && f.cues.iter().any(|m| !m.find(&lower, &tokens).is_empty())
            })
            .filter(|(_, f)| {
                if f.duration {
                    has_duration(&words)
                } else if f.only_amount {
                    has_amount(&words)
                } else {
                    true
                }
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// Whether a choice says what the fact says: all its evidence matches (a fact
    /// without evidence cannot be checked, and is not contradicted).
    fn agrees(&self, fact: usize, text: &str) -> bool {
        let evidence = &self.evidence()[fact];
        evidence.is_empty()
            || evidence
                .iter()
                .all(|r| r.as_ref().is_some_and(|r| r.is_match(text)))
    }
}
