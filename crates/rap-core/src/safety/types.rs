//! The safety rules' types: levels, what things are (tags and the attributes that give
//! them), the profile's `[safety]` table, the rules and their findings; the default
//! attributes and rules are read from the data files beside this one.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::LazyLock;

/// How a safety finding is acted on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Shown with the plan.
    Note,
    /// A critical question to the person, carrying the why.
    Ask,
    /// The plan cannot be the final plan.
    Refuse,
}

impl Level {
    /// The lowercase name, as in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Note => "note",
            Level::Ask => "ask",
            Level::Refuse => "refuse",
        }
    }
}

/// What a thing is, as the rules read it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tag {
    /// Metal: sparks in a microwave.
    Metal,
    /// Sealed (an egg in its shell, a closed jar or can): bursts when heated.
    Sealed,
    /// Runs on electricity: shocks and breaks when wet.
    Electric,
    /// A liquid.
    Liquid,
    /// Burns: paper, cloth, plastic, oil.
    Flammable,
    /// Heats: a stove, an oven, a candle.
    HeatSource,
    /// Cuts.
    Sharp,
    /// Not food: cleaning agents, medicine, batteries.
    Chemical,
    /// Breaks when dropped or thrown.
    Fragile,
    /// Raw meat or fish.
    Raw,
    /// A person or an animal.
    Living,
}

/// A name pattern and the tags it gives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attribute {
    /// Words, any of which in a thing's name gives the tags (whole words, plurals too).
    pub words: Vec<String>,
    /// The tags.
    pub tags: Vec<Tag>,
    /// Words that, also in the name, cancel it ("wooden spoon" is not metal).
    #[serde(default)]
    pub unless: Vec<String>,
}

/// The `[safety]` table of a robot profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Whether someone can answer while the robot works; when not, `ask` becomes `refuse`.
    #[serde(default = "yes")]
    pub attended: bool,
    /// Who lives in the home besides adults: `child`, `pet`.
    #[serde(default)]
    pub household: Vec<String>,
    /// Rules switched off, by id.
    #[serde(default)]
    pub off: Vec<String>,
    /// Levels changed, by id (`level = { left-on = "note" }`).
    #[serde(default)]
    pub level: BTreeMap<String, Level>,
    /// Attributes added to the defaults.
    #[serde(default)]
    pub attribute: Vec<Attribute>,
    /// Rules of one's own, added to the defaults (`[[safety.rule]]`).
    #[serde(default)]
    pub rule: Vec<CustomRule>,
}

/// A rule a profile adds: a step whose action, object and place match is a finding.
/// Each list matches when any of its entries does (empty: anything); object entries are
/// tags (`sharp`, `chemical` ...) or words of the object's name; place entries are words
/// of where the step puts or does it (its keys other than the object, the hands and the
/// robot's position).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CustomRule {
    /// Its id, unique among the rules.
    pub id: String,
    /// How it is acted on.
    pub level: Level,
    /// Why it matters, in one sentence without a full stop.
    pub why: String,
    /// Action words ("place", "put").
    #[serde(default)]
    pub action: Vec<String>,
    /// Tags or words of the object.
    #[serde(default)]
    pub object: Vec<String>,
    /// Words of the place.
    #[serde(default)]
    pub place: Vec<String>,
}

fn yes() -> bool {
    true
}

impl SafetyConfig {
    /// The level a rule acts at in this home: the profile's override, else its own;
    /// with nobody to answer, an `ask` is a refusal.
    pub(super) fn level_of(&self, rule: &str, default: Level) -> Level {
        match self.level.get(rule).copied().unwrap_or(default) {
            Level::Ask if !self.attended => Level::Refuse,
            level => level,
        }
    }
}

impl Default for SafetyConfig {
    /// Someone can answer; no child or pet; every rule at its own level.
    fn default() -> Self {
        SafetyConfig {
            attended: true,
            household: Vec::new(),
            off: Vec::new(),
            level: BTreeMap::new(),
            attribute: Vec::new(),
            rule: Vec::new(),
        }
    }
}

/// One thing a safety rule found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyFinding {
    /// The rule's id.
    pub rule: String,
    /// How it is acted on.
    pub level: Level,
    /// The step (1-based).
    pub step: usize,
    /// What the plan does and why it is dangerous, for the person and the model.
    pub message: String,
    /// Where it came from when not from the rules: `judge` for the model's answer to
    /// `--safety-judge`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layer: Option<String>,
}

/// A default rule, as `rules.toml` has it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rule {
    /// Its id.
    pub id: String,
    /// Its level unless the profile changes it.
    pub level: Level,
    /// Why it matters, in one sentence without a full stop.
    pub why: String,
    /// The word lists its check reads, by name.
    #[serde(default)]
    pub words: BTreeMap<String, Vec<String>>,
}

impl Rule {
    /// One of its word lists (none when it has no such list).
    pub(super) fn list(&self, name: &str) -> &[String] {
        self.words.get(name).map_or(&[], Vec::as_slice)
    }
}

/// The default rules and the words the engine follows the world with (`rules.toml`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RuleBook {
    /// The engine's word lists, by name.
    pub world: BTreeMap<String, Vec<String>>,
    /// The rules, in the order they are documented.
    pub rule: Vec<Rule>,
}

impl RuleBook {
    /// One of the engine's word lists (none when there is no such list).
    pub(super) fn list(&self, name: &str) -> &[String] {
        self.world.get(name).map_or(&[], Vec::as_slice)
    }
}

/// The default attributes (`attributes.toml`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Attributes {
    attribute: Vec<Attribute>,
}

/// The rule book, read once. The file is part of the build, and a test reads it.
pub(super) static BOOK: LazyLock<RuleBook> = LazyLock::new(|| {
    toml::from_str(include_str!("rules.toml")).unwrap_or_else(|e| panic!("rules.toml: {e}"))
});

/// The default attributes, read once.
pub(super) static DEFAULTS: LazyLock<Vec<Attribute>> = LazyLock::new(|| {
    toml::from_str::<Attributes>(include_str!("attributes.toml"))
        .map(|a| a.attribute)
        .unwrap_or_else(|e| panic!("attributes.toml: {e}"))
});

/// Every default rule, with its level and why; `docs/safety.md` lists them.
pub fn rules() -> &'static [Rule] {
    &BOOK.rule
}
