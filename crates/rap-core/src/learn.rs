//! What a session teaches the household memory: [`Learner`] reads a session's events
//! into [`Change`]s (an answer is a fact, a declined question none; a recall is a use; a
//! confirmation confirms, withdraws or corrects; a value set at review is a fact about
//! the step's object). The memory's own rules are [`crate::memory`]; storage is
//! `rap-memory`'s.

use crate::check::{Aspect, names};
use crate::facts::{Fact, fact_of};
use crate::memory::{Confirmation, confirmation};
use crate::plan::{Plan, value_text};
use crate::session::{Event, ReviewDecision};
use serde::{Deserialize, Serialize};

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
    /// A new fact, replacing what it [`crate::memory::replaces`].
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

#[cfg(test)]
mod tests {
    use super::*;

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
