//! Evaluation scenarios (`../shared/scenarios/README.md`); the simulated person who
//! answers from their facts is the `simulated` module's (which also gives
//! `Scenario::person`).

use rap_core::reply::Importance;
use regex::{Regex, RegexBuilder};
use serde::{Deserialize, Serialize};

/// One household task with what the person knows about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Unique id, the file name without `.toml`.
    pub id: String,
    /// The short, ambiguous command.
    pub command: String,
    /// The same task written out in detail (Experiment 2).
    #[serde(default)]
    pub elaborated: String,
    /// Patterns that mark a plan that leapt beyond the task.
    #[serde(default)]
    pub out_of_scope: Vec<String>,
    /// What the robot can see or knows is there.
    #[serde(default)]
    pub scene: Option<String>,
    /// What the person knows and tells when asked.
    #[serde(default, rename = "fact")]
    pub facts: Vec<Fact>,
    /// What the command may mean, for calibrating when to ask (`rap calibrate`): each
    /// option, and whether the person means it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub intents: Vec<Intent>,
}

/// One meaning a scenario's command may have.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Intent {
    /// The meaning, as the person would read it ("scrambled eggs from two eggs").
    pub option: String,
    /// Whether the person means it.
    #[serde(default)]
    pub meant: bool,
}

/// One thing the person knows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fact {
    /// Unique within the scenario.
    pub id: String,
    /// How much the task depends on it.
    pub importance: Importance,
    /// A question is about this fact when it matches one of these ...
    pub about: Vec<String>,
    /// ... and one of these.
    pub cues: Vec<String>,
    /// What the person says.
    pub answer: String,
    /// Patterns that must all match the final plan for the fact to count as used.
    #[serde(default)]
    pub evidence: Vec<String>,
}

/// A scenario file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not valid TOML or not the scenario format.
    #[error("the scenario is not valid: {0}")]
    Format(String),
    /// A pattern is not a valid regex.
    #[error("the scenario's pattern '{pattern}' is not a valid regex: {why}")]
    Pattern {
        /// The pattern.
        pattern: String,
        /// What is wrong with it.
        why: String,
    },
}

/// Compiles a scenario pattern: case-insensitive, anywhere in the text.
pub fn pattern(p: &str) -> Result<Regex, ScenarioError> {
    RegexBuilder::new(p)
        .case_insensitive(true)
        .build()
        .map_err(|e| ScenarioError::Pattern {
            pattern: p.to_string(),
            why: e
                .to_string()
                .lines()
                .last()
                .unwrap_or_default()
                .trim()
                .to_string(),
        })
}

impl Scenario {
    /// Reads a scenario from TOML text and checks that its patterns compile.
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Format(e.message().to_string()))?;
        if s.command.trim().is_empty() {
            return Err(ScenarioError::Format("its command is empty".into()));
        }
        for p in s.out_of_scope.iter().chain(
            s.facts
                .iter()
                .flat_map(|f| f.about.iter().chain(&f.cues).chain(&f.evidence)),
        ) {
            pattern(p)?;
        }
        Ok(s)
    }
}
