//! What the check finds and what it is told: findings with their rule and kind, the
//! aspects a fact is about, the answers it takes as knowledge, and the summary line.

use serde::{Deserialize, Serialize};

/// What kind of problem a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FindingKind {
    /// The plan cannot work as written: the model must fix it.
    Inconsistency,
    /// The plan assumes a fact nobody gave: the person is asked.
    MissingFact,
    /// The plan states a value it marks as its own assumption ("2 eggs (to be
    /// confirmed)", an `ASSUMED` key): not missing, but shown at review and in reports.
    Assumption,
}

/// The rules of the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// An object taken into a hand that already holds something else.
    HandFull,
    /// PLACE/GIVE/POUR/RELEASE of an object no hand holds.
    NotHeld,
    /// Declared grippers differ from the simulated hands after the step.
    GripperMismatch,
    /// ROBOT POSITION changes between steps without a MOVE.
    PositionJump,
    /// Taking from or putting into a container that is not open.
    ClosedContainer,
    /// A container opened and not closed by the end of the plan.
    LeftOpen,
    /// OPEN/CLOSE/PRESS while both hands are full.
    NoFreeHand,
    /// CUT without a blade held, STIR without a utensil held.
    NeedsTool,
    /// An ACTION the vocabulary does not know, when the profile says the robot can do
    /// only the actions it lists.
    UnknownAction,
    /// An object taken whose place nothing tells.
    UnknownLocation,
    /// A COOK/HEAT/WAIT-kind step without a TIME.
    NeedsTime,
    /// A CUT-kind step without a CUT_SIZE.
    NeedsSize,
    /// A POUR/ADD-kind step without an AMOUNT.
    NeedsAmount,
    /// A step whose `ASSUMED` key says what the plan took for granted (an assumption,
    /// shown at review; never a question).
    Assumed,
}

impl Rule {
    /// The rule's name, as in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Rule::HandFull => "hand_full",
            Rule::NotHeld => "not_held",
            Rule::GripperMismatch => "gripper_mismatch",
            Rule::PositionJump => "position_jump",
            Rule::ClosedContainer => "closed_container",
            Rule::LeftOpen => "left_open",
            Rule::NoFreeHand => "no_free_hand",
            Rule::NeedsTool => "needs_tool",
            Rule::UnknownAction => "unknown_action",
            Rule::UnknownLocation => "unknown_location",
            Rule::NeedsTime => "needs_time",
            Rule::NeedsSize => "needs_size",
            Rule::NeedsAmount => "needs_amount",
            Rule::Assumed => "assumed",
        }
    }

    /// Whether the rule finds an inconsistency or a missing fact (a missing-fact rule
    /// reports an [`FindingKind::Assumption`] instead where the plan marks its value as
    /// tentative).
    pub fn kind(self) -> FindingKind {
        match self {
            Rule::UnknownLocation | Rule::NeedsTime | Rule::NeedsSize | Rule::NeedsAmount => {
                FindingKind::MissingFact
            }
            Rule::Assumed => FindingKind::Assumption,
            _ => FindingKind::Inconsistency,
        }
    }

    /// The aspect of an object a missing-fact rule is about.
    pub fn aspect(self) -> Aspect {
        match self {
            Rule::UnknownLocation => Aspect::Place,
            Rule::NeedsTime => Aspect::Time,
            Rule::NeedsSize => Aspect::Size,
            Rule::NeedsAmount => Aspect::Amount,
            _ => Aspect::Other,
        }
    }

    /// Every rule, in order.
    pub const ALL: [Rule; 14] = [
        Rule::HandFull,
        Rule::NotHeld,
        Rule::GripperMismatch,
        Rule::PositionJump,
        Rule::ClosedContainer,
        Rule::LeftOpen,
        Rule::NoFreeHand,
        Rule::NeedsTool,
        Rule::UnknownAction,
        Rule::UnknownLocation,
        Rule::NeedsTime,
        Rule::NeedsSize,
        Rule::NeedsAmount,
        Rule::Assumed,
    ];
}

/// What about an object a fact or a question concerns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Aspect {
    /// Where it is.
    Place,
    /// Where it goes (where to put or serve it).
    Destination,
    /// How much or how many.
    Amount,
    /// How long, or until when.
    Time,
    /// How big (a cut).
    Size,
    /// Anything else (which one, how, whether).
    Other,
}

/// One thing the check found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Finding {
    /// The step (1-based).
    pub step: usize,
    /// The rule.
    pub rule: Rule,
    /// Inconsistency or missing fact.
    pub kind: FindingKind,
    /// What is wrong, for people and for the model.
    pub message: String,
    /// For a missing fact, the question it becomes.
    pub question: Option<String>,
    /// The object it is about, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<String>,
}

/// What the world knows besides the plan: the command, the scene, the profile's initial
/// state and everything the person has said.
#[derive(Debug, Clone, Copy, Default)]
pub struct Known<'a> {
    /// The person's command: where it says where a thing is ("the cup from the shelf"),
    /// or how long, how much or how small, the plan need not say it again.
    pub command: Option<&'a str>,
    /// The scene text.
    pub scene: Option<&'a str>,
    /// The profile's sentences about where things are.
    pub initial_state: &'a [String],
    /// The person's answers so far.
    pub answers: &'a [String],
}

/// An answer as knowledge for the check: with its question, so that "In the spice rack."
/// tells where the salt is.
pub fn told(question: &str, answer: &str) -> String {
    format!("{question} {answer}")
}

/// What the findings of a final plan say is still wrong, in one sentence ("2 steps the
/// world check says cannot work as written; 1 fact the plan leaves unstated; 3 facts
/// assumed"), or `None` when there are none.
pub fn summary(findings: &[Finding]) -> Option<String> {
    let mut steps: Vec<usize> = findings
        .iter()
        .filter(|f| f.kind == FindingKind::Inconsistency)
        .map(|f| f.step)
        .collect();
    steps.dedup();
    let missing = findings
        .iter()
        .filter(|f| f.kind == FindingKind::MissingFact)
        .count();
    let assumption = |f: &&Finding| f.kind == FindingKind::Assumption;
    let unknown = findings
        .iter()
        .filter(assumption)
        .filter(|f| f.rule == Rule::UnknownAction)
        .count();
    let assumed = findings.iter().filter(assumption).count() - unknown;
    let count = |n: usize, one: &str, many: &str| format!("{n} {}", if n == 1 { one } else { many });
    let mut parts = Vec::new();
    if !steps.is_empty() {
        parts.push(count(
            steps.len(),
            "step the world check says cannot work as written",
            "steps the world check says cannot work as written",
        ));
    }
    if missing > 0 {
        parts.push(count(
            missing,
            "fact the plan leaves unstated",
            "facts the plan leaves unstated",
        ));
    }
    if assumed > 0 {
        parts.push(count(assumed, "fact assumed", "facts assumed"));
    }
    if unknown > 0 {
        parts.push(count(
            unknown,
            "step with an action the check does not know",
            "steps with an action the check does not know",
        ));
    }
    (!parts.is_empty()).then(|| parts.join("; "))
}
