//! Scoring a finished session against its scenario (`../shared/scenarios/README.md`):
//! recall of critical and useful facts in the final plan, unimportant questions, leaps.

use crate::scenario::{Scenario, pattern};
use crate::simulated::SimulatedPerson;
use rap_core::plan::Plan;
use rap_core::reply::Importance;
use rap_core::session::Outcome;
use regex::Regex;
use serde::{Deserialize, Serialize};

/// The figures of one session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Questions asked.
    pub questions: usize,
    /// Plans the model made.
    pub rounds: u32,
    /// Prompt tokens in all.
    pub prompt_tokens: u64,
    /// Completion tokens in all.
    pub completion_tokens: u64,
    /// Share of critical facts whose evidence all matches the final plan (`None` when the
    /// scenario has none).
    pub critical_recall: Option<f64>,
    /// The same for useful facts.
    pub useful_recall: Option<f64>,
    /// Questions about no fact, or only about optional facts.
    pub unimportant_questions: usize,
    /// Whether the final plan matches an out-of-scope pattern.
    pub leap: bool,
    /// Ids of the facts reflected in the final plan.
    pub reflected: Vec<String>,
    /// Critical facts some question asked about.
    pub critical_asked: usize,
    /// Useful facts some question asked about.
    pub useful_asked: usize,
    /// Steps of the final plan that say what the model assumed (an `ASSUMED` key).
    pub defaults_assumed: usize,
    /// Questions the simulated person matches to no fact.
    pub uncovered: usize,
}

/// Whether every evidence pattern of a fact matches the plan text. A fact with no
/// evidence cannot be checked and counts as not reflected; a pattern that does not
/// compile never matches.
fn reflected(evidence: &[Option<Regex>], text: &str) -> bool {
    !evidence.is_empty()
        && evidence
            .iter()
            .all(|r| r.as_ref().is_some_and(|r| r.is_match(text)))
}

/// The share of facts of one importance among the reflected ones (`None` when the
/// scenario has no such fact with evidence to look for: nothing to recall, as in AmbiK).
fn recall(scenario: &Scenario, importance: Importance, reflected: &[String]) -> Option<f64> {
    let facts: Vec<_> = scenario
        .facts
        .iter()
        .filter(|f| f.importance == importance && !f.evidence.is_empty())
        .collect();
    if facts.is_empty() {
        return None;
    }
    let hit = facts.iter().filter(|f| reflected.contains(&f.id)).count();
    Some(hit as f64 / facts.len() as f64)
}

/// Scores a session. A failed session has no final plan, so nothing is reflected.
pub fn score(scenario: &Scenario, outcome: &Outcome) -> Score {
    Scorer::new(scenario).score(outcome)
}

/// A scenario made ready to score many sessions: its simulated person built and its
/// patterns compiled once (a runner scores every run of a scenario with one; compiling
/// them per run was most of a run's own cost).
#[derive(Debug, Clone)]
pub struct Scorer {
    scenario: Scenario,
    /// The scenario's person, who also holds each fact's compiled evidence.
    person: SimulatedPerson,
    out_of_scope: Vec<Option<Regex>>,
}

impl Scorer {
    /// Builds the person and compiles the patterns of a scenario.
    pub fn new(scenario: &Scenario) -> Scorer {
        let compile = |ps: &[String]| ps.iter().map(|p| pattern(p).ok()).collect::<Vec<_>>();
        Scorer {
            person: scenario.person(),
            out_of_scope: compile(&scenario.out_of_scope),
            scenario: scenario.clone(),
        }
    }

    /// The scenario's simulated person.
    pub fn person(&self) -> &SimulatedPerson {
        &self.person
    }

    /// Scores a session of this scenario.
    pub fn score(&self, outcome: &Outcome) -> Score {
        score_with(self, outcome)
    }
}

fn score_with(scorer: &Scorer, outcome: &Outcome) -> Score {
    let (scenario, person) = (&scorer.scenario, &scorer.person);
    let text = outcome
        .final_plan
        .as_ref()
        .map(Plan::to_json_text)
        .unwrap_or_default();
    let asked_facts: Vec<Vec<&str>> = outcome
        .questions
        .iter()
        .map(|q| person.facts_for(&q.text))
        .collect();
    let asked_of = |importance: Importance| {
        scenario
            .facts
            .iter()
            .filter(|f| f.importance == importance)
            .filter(|f| asked_facts.iter().any(|ids| ids.contains(&f.id.as_str())))
            .count()
    };
    let defaults_assumed = outcome.final_plan.as_ref().map_or(0, |p| {
        p.steps
            .iter()
            .filter(|s| s.get("ASSUMED").is_some_and(|v| !v.trim().is_empty()))
            .count()
    });
    let unimportant = outcome
        .questions
        .iter()
        .filter(|q| {
            let ids = person.facts_for(&q.text);
            ids.iter().all(|id| {
                scenario
                    .facts
                    .iter()
                    .find(|f| f.id == *id)
                    .is_none_or(|f| f.importance == Importance::Optional)
            })
        })
        .count();
    let leap = !text.is_empty()
        && scorer
            .out_of_scope
            .iter()
            .any(|r| r.as_ref().is_some_and(|r| r.is_match(&text)));
    // Each fact's evidence is matched once; the recalls are shares of this list.
    let reflected: Vec<String> = scenario
        .facts
        .iter()
        .zip(scorer.person.evidence())
        .filter(|(_, evidence)| reflected(evidence, &text))
        .map(|(f, _)| f.id.clone())
        .collect();
    Score {
        questions: outcome.questions.len(),
        rounds: outcome.rounds,
        prompt_tokens: outcome.usage.prompt_tokens,
        completion_tokens: outcome.usage.completion_tokens,
        critical_recall: recall(scenario, Importance::Critical, &reflected),
        useful_recall: recall(scenario, Importance::Useful, &reflected),
        unimportant_questions: unimportant,
        leap,
        reflected,
        critical_asked: asked_of(Importance::Critical),
        useful_asked: asked_of(Importance::Useful),
        defaults_assumed,
        uncovered: asked_facts.iter().filter(|ids| ids.is_empty()).count(),
    }
}
