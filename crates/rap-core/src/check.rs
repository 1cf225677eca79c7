//! The world check: a RAP run step by step on a simulated world (what each hand holds,
//! where the robot is, which containers are open, which places are known), finding steps
//! that cannot work as written and facts the plan silently assumes. It does not ask the
//! model anything; it is pure and takes microseconds per plan.
//!
//! Conventions, as the paper's and our prompts' examples write RAPs: after `MOVE X` the
//! robot is at X, and the MOVE step's own ROBOT POSITION may be where it starts or X;
//! `GRIPPER_L`/`GRIPPER_R` say what each hand holds *after* the step; PLACE, GIVE and
//! RELEASE empty the hand, POUR keeps the container in it.

use crate::plan::{Plan, Step};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What an action does to the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionKind {
    /// Go somewhere: the OBJECT is the destination.
    Move,
    /// Look for something.
    Find,
    /// Take something into a hand.
    Grasp,
    /// Put down what a hand holds.
    Place,
    /// Hand over what a hand holds.
    Give,
    /// Open a container or a door.
    Open,
    /// Close it.
    Close,
    /// Pour from a held container; the container stays in the hand.
    Pour,
    /// Add an ingredient (salt, sugar): needs an amount.
    Add,
    /// Cut with a knife: needs a size.
    Cut,
    /// Cook, heat, bake: needs a time.
    Cook,
    /// Wait: needs a time.
    Wait,
    /// Stir, mix, beat with a utensil.
    Stir,
    /// Wash or wipe.
    Wash,
    /// Press a button, turn a device on or off.
    Press,
    /// Anything else the vocabulary names but the check does not model (it is known).
    Other,
}

/// The action names the check knows and the containers it tracks, from the robot profile
/// (`[vocabulary]` in its TOML; what a profile lists is added to the defaults).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vocabulary {
    /// Action name (upper case, `_` for spaces) to its kind.
    #[serde(default)]
    pub actions: BTreeMap<String, ActionKind>,
    /// Words that name containers, which start closed.
    #[serde(default)]
    pub containers: Vec<String>,
}

const DEFAULT_ACTIONS: &[(&str, ActionKind)] = &[
    ("MOVE", ActionKind::Move),
    ("GO", ActionKind::Move),
    ("GO_TO", ActionKind::Move),
    ("MOVE_TO", ActionKind::Move),
    ("NAVIGATE", ActionKind::Move),
    ("WALK", ActionKind::Move),
    ("FIND", ActionKind::Find),
    ("LOOK_FOR", ActionKind::Find),
    ("SEARCH", ActionKind::Find),
    ("LOCATE", ActionKind::Find),
    ("CHECK", ActionKind::Find),
    ("GRASP", ActionKind::Grasp),
    ("PICK", ActionKind::Grasp),
    ("PICK_UP", ActionKind::Grasp),
    ("TAKE", ActionKind::Grasp),
    ("GRAB", ActionKind::Grasp),
    ("HOLD", ActionKind::Grasp),
    ("PLACE", ActionKind::Place),
    ("PUT", ActionKind::Place),
    ("PUT_IN", ActionKind::Place),
    ("PUT_ON", ActionKind::Place),
    ("PUT_DOWN", ActionKind::Place),
    ("RELEASE", ActionKind::Place),
    ("DROP", ActionKind::Place),
    ("DISCARD", ActionKind::Place),
    ("THROW_AWAY", ActionKind::Place),
    ("GIVE", ActionKind::Give),
    ("HAND", ActionKind::Give),
    ("HAND_OVER", ActionKind::Give),
    ("DELIVER", ActionKind::Give),
    ("SERVE", ActionKind::Give),
    ("OPEN", ActionKind::Open),
    ("CLOSE", ActionKind::Close),
    ("SHUT", ActionKind::Close),
    ("POUR", ActionKind::Pour),
    ("TRANSFER", ActionKind::Pour),
    ("FILL", ActionKind::Pour),
    ("ADD", ActionKind::Add),
    ("SPRINKLE", ActionKind::Add),
    ("SEASON", ActionKind::Add),
    ("CUT", ActionKind::Cut),
    ("SLICE", ActionKind::Cut),
    ("CHOP", ActionKind::Cut),
    ("DICE", ActionKind::Cut),
    ("MINCE", ActionKind::Cut),
    ("PEEL", ActionKind::Other),
    ("CRACK", ActionKind::Other),
    ("BREAK", ActionKind::Other),
    ("COOK", ActionKind::Cook),
    ("HEAT", ActionKind::Cook),
    ("BOIL", ActionKind::Cook),
    ("FRY", ActionKind::Cook),
    ("BAKE", ActionKind::Cook),
    ("TOAST", ActionKind::Cook),
    ("MICROWAVE", ActionKind::Cook),
    ("GRILL", ActionKind::Cook),
    ("ROAST", ActionKind::Cook),
    ("SIMMER", ActionKind::Cook),
    ("BREW", ActionKind::Cook),
    ("STEEP", ActionKind::Cook),
    ("WAIT", ActionKind::Wait),
    ("STIR", ActionKind::Stir),
    ("MIX", ActionKind::Stir),
    ("BEAT", ActionKind::Stir),
    ("BLEND", ActionKind::Stir),
    ("WHISK", ActionKind::Stir),
    ("WASH", ActionKind::Wash),
    ("WIPE", ActionKind::Wash),
    ("RINSE", ActionKind::Wash),
    ("CLEAN", ActionKind::Wash),
    ("DRY", ActionKind::Wash),
    ("PRESS", ActionKind::Press),
    ("PUSH", ActionKind::Press),
    ("TURN_ON", ActionKind::Press),
    ("TURN_OFF", ActionKind::Press),
    ("SWITCH_ON", ActionKind::Press),
    ("SWITCH_OFF", ActionKind::Press),
];

const DEFAULT_CONTAINERS: &[&str] = &[
    "refrigerator",
    "fridge",
    "freezer",
    "drawer",
    "cupboard",
    "cabinet",
    "microwave",
    "oven",
    "dishwasher",
    "box",
    "closet",
    "wardrobe",
    "pantry",
    "jar",
    "bin lid",
];

/// Utensils STIR-kind steps need one of in a hand.
const STIRRERS: &[&str] = &[
    "spoon",
    "spatula",
    "whisk",
    "fork",
    "ladle",
    "chopstick",
    "stirrer",
    "mixer",
    "beater",
    "turner",
];
/// Machines that stir or blend by themselves: no utensil in hand needed.
const APPLIANCES: &[&str] = &["blender", "mixer", "food processor", "machine"];
/// Blades CUT-kind steps need one of in a hand.
const BLADES: &[&str] = &["knife", "blade", "cleaver", "scissors", "peeler", "slicer"];

impl Vocabulary {
    /// The kind of an action name, the profile's entries first, then the defaults.
    pub fn kind(&self, action: &str) -> Option<ActionKind> {
        let name = action_name(action);
        if let Some(k) = self.actions.get(&name) {
            return Some(*k);
        }
        DEFAULT_ACTIONS.iter().find(|(n, _)| *n == name).map(|(_, k)| *k)
    }

    /// The container an object names, if it names one ("refrigerator door" names the
    /// refrigerator).
    pub fn container(&self, object: &str) -> Option<String> {
        let words = tokens(object);
        self.containers
            .iter()
            .map(String::as_str)
            .chain(DEFAULT_CONTAINERS.iter().copied())
            .find(|c| {
                let c = tokens(c);
                !c.is_empty() && c.iter().all(|w| words.contains(w))
            })
            .map(str::to_string)
    }
}

/// An action name as the vocabulary keys it: upper case, `_` between words.
fn action_name(action: &str) -> String {
    action
        .trim()
        .to_uppercase()
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

/// What kind of problem a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FindingKind {
    /// The plan cannot work as written: the model must fix it.
    Inconsistency,
    /// The plan assumes a fact nobody gave: the person is asked.
    MissingFact,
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
    /// An ACTION the vocabulary does not know.
    UnknownAction,
    /// An object taken whose place nothing tells.
    UnknownLocation,
    /// A COOK/HEAT/WAIT-kind step without a TIME.
    NeedsTime,
    /// A CUT-kind step without a CUT_SIZE.
    NeedsSize,
    /// A POUR/ADD-kind step without an AMOUNT.
    NeedsAmount,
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
        }
    }

    /// Whether the rule finds an inconsistency or a missing fact.
    pub fn kind(self) -> FindingKind {
        match self {
            Rule::UnknownLocation | Rule::NeedsTime | Rule::NeedsSize | Rule::NeedsAmount => {
                FindingKind::MissingFact
            }
            _ => FindingKind::Inconsistency,
        }
    }

    /// Every rule, in order.
    pub const ALL: [Rule; 13] = [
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
    ];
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

/// What the world knows besides the plan: the scene, the profile's initial state and
/// everything the person has said.
#[derive(Debug, Clone, Copy, Default)]
pub struct Known<'a> {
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

/// Keys that give a step's place, time, size and amount (upper case).
const LOCATION_KEYS: &[&str] = &["LOCATION", "FROM", "PLACE", "SOURCE", "WHERE"];
const TIME_KEYS: &[&str] = &["TIME", "DURATION", "UNTIL"];
const SIZE_KEYS: &[&str] = &["CUT_SIZE", "SIZE"];
const AMOUNT_KEYS: &[&str] = &["AMOUNT", "QUANTITY", "VOLUME"];

/// A step's value for one of the keys, ignoring values that say it is not known.
fn extra(step: &Step, keys: &[&str]) -> Option<String> {
    step.extra.iter().find_map(|(k, v)| {
        let k = action_name(k);
        if !keys.contains(&k.as_str()) {
            return None;
        }
        let t = crate::plan::value_text(v)?;
        let l = t.to_lowercase();
        let unknown = [
            "unknown",
            "not known",
            "to be confirmed",
            "tbd",
            "?",
            "not given",
            "not specified",
        ]
        .iter()
        .any(|u| l.contains(u));
        (!t.trim().is_empty() && !unknown).then_some(t)
    })
}

const STOP: &[&str] = &[
    "the", "a", "an", "of", "with", "some", "one", "two", "three", "any", "its", "his", "her", "their", "my",
    "your", "this", "that", "these", "those", "and", "or", "to", "in", "on", "at", "from", "into", "onto",
    "for", "by", "left", "right", "edge", "handle", "piece", "pieces", "side", "s",
];

/// The content words of a name, singular and lower case.
fn tokens(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !c.is_alphabetic())
        .filter(|w| !w.is_empty() && !STOP.contains(w))
        .map(singular)
        .collect()
}

/// Whether a question is about the same thing a finding is: it names the object, and asks
/// for the missing aspect (where, how much, how long, what size).
pub fn same_subject(question: &str, object: &str, rule: Rule) -> bool {
    let q = question.to_lowercase();
    let has = |ws: &[&str]| ws.iter().any(|w| q.contains(w));
    let aspect = match rule {
        Rule::UnknownLocation => has(&["where", "location", "kept", "stored", "find"]),
        Rule::NeedsAmount => has(&["how much", "how many", "amount", "quantity"]),
        Rule::NeedsTime => has(&["how long", "time", "minute", "second", "until"]),
        Rule::NeedsSize => has(&[
            "size",
            "thick",
            "small",
            "big",
            "large",
            "how should i cut",
            "cut them",
        ]),
        _ => true,
    };
    let q_words = tokens(question);
    aspect && tokens(object).iter().any(|w| q_words.contains(w))
}

/// A word in its singular form (eggs → egg, dishes → dish, berries → berry).
pub fn singular(w: &str) -> String {
    if w.len() > 4 && w.ends_with("ies") {
        format!("{}y", &w[..w.len() - 3])
    } else if w.len() > 3 && (w.ends_with("ches") || w.ends_with("shes") || w.ends_with("xes")) {
        w[..w.len() - 2].to_string()
    } else if w.len() > 3 && w.ends_with('s') && !w.ends_with("ss") {
        w[..w.len() - 1].to_string()
    } else {
        w.to_string()
    }
}

/// Whether two names mean the same thing: the words of one are all among the other's
/// ("energy drink can" and "blue Monster energy drink can", "eggs" and "2 eggs").
pub fn same_thing(a: &str, b: &str) -> bool {
    same_tokens(&tokens(a), &tokens(b))
}

/// [`same_thing`] on names already split into words.
fn same_tokens(a: &[String], b: &[String]) -> bool {
    !a.is_empty() && !b.is_empty() && (a.iter().all(|w| b.contains(w)) || b.iter().all(|w| a.contains(w)))
}

/// Whether `text` mentions the thing `name` names (all its words appear): "blue Monster
/// energy drink can" mentions the "energy drink can".
fn mentions(text: &str, name: &str) -> bool {
    let t = tokens(text);
    let n = tokens(name);
    !n.is_empty() && n.iter().all(|w| t.contains(w))
}

/// Runs the check over a plan.
pub fn check(plan: &Plan, vocab: &Vocabulary, known: Known<'_>) -> Vec<Finding> {
    let mut out = Vec::new();
    let mut hands: [Option<String>; 2] = [None, None];
    let mut position: Option<String> = None;
    // After an action the check does not know, the robot may be anywhere.
    let mut lost = false;
    // Open containers, with the step that opened each.
    let mut open: Vec<(String, usize)> = Vec::new();
    // Objects whose place the plan itself tells (a LOCATION, or put there by a step).
    let mut placed: Vec<String> = Vec::new();
    let mut located_by_find: Vec<String> = Vec::new();
    // Where a FIND said an object is, for the GRASP that takes it.
    let mut found_at: Vec<(String, String)> = Vec::new();
    let known_text: Vec<&str> = known
        .scene
        .into_iter()
        .chain(known.initial_state.iter().map(String::as_str))
        .chain(known.answers.iter().map(String::as_str))
        .collect();
    let mut push =
        |step: usize, rule: Rule, message: String, question: Option<String>, object: Option<String>| {
            out.push(Finding {
                step,
                rule,
                kind: rule.kind(),
                message,
                question,
                object,
            });
        };

    for (i, step) in plan.steps.iter().enumerate() {
        let n = i + 1;
        let object = step.object.clone().unwrap_or_default();
        let kind = vocab.kind(&step.action);
        let declared = [step.gripper_l.clone(), step.gripper_r.clone()];
        let declared_pos = step.robot_position.clone();
        if kind.is_none() {
            push(
                n,
                Rule::UnknownAction,
                format!(
                    "step {n}: the action '{}' is not one the robot knows",
                    step.action
                ),
                None,
                None,
            );
        }

        // Where the robot is: only a MOVE changes it.
        if let (Some(at), Some(p)) = (&position, &declared_pos)
            && kind != Some(ActionKind::Move)
            && !lost
            && !same_place(at, p)
        {
            push(
                n,
                Rule::PositionJump,
                format!("step {n}: the robot is at '{p}' but was at '{at}' and did not MOVE"),
                None,
                None,
            );
        }
        if kind == Some(ActionKind::Move) {
            if let (Some(at), Some(p)) = (&position, &declared_pos)
                && !lost
                && !same_place(at, p)
                && !same_place(&object, p)
            {
                push(
                    n,
                    Rule::PositionJump,
                    format!("step {n}: the MOVE starts at '{p}' but the robot was at '{at}'"),
                    None,
                    None,
                );
            }
            position = Some(if object.is_empty() {
                declared_pos.clone().unwrap_or_default()
            } else {
                object.clone()
            });
        } else if let Some(p) = &declared_pos {
            position = Some(p.clone());
        }

        lost = kind.is_none();
        let held_index = |hands: &[Option<String>; 2], what: &str| {
            hands
                .iter()
                .position(|h| h.as_deref().is_some_and(|h| same_thing(h, what)))
        };
        let location = extra(step, LOCATION_KEYS);
        let container_of = |text: &str| vocab.container(text);
        let mut sim = hands.clone();
        match kind {
            Some(ActionKind::Grasp) => {
                // Which hand: the one that declares the object after the step, else a free one.
                let target = declared
                    .iter()
                    .position(|d| d.as_deref().is_some_and(|d| same_thing(d, &object)))
                    .or_else(|| sim.iter().position(Option::is_none));
                if let Some(h) = target {
                    if let Some(before) = &hands[h]
                        && !same_thing(before, &object)
                    {
                        push(
                            n,
                            Rule::HandFull,
                            format!(
                                "step {n}: the {} hand takes '{object}' but already holds '{before}'",
                                hand_name(h)
                            ),
                            None,
                            Some(object.clone()),
                        );
                    }
                    sim[h] = declared[h].clone().or(Some(object.clone()));
                    // Taken with both hands: the other hand declares it too.
                    let other = 1 - h;
                    if declared[other].as_deref().is_some_and(|d| same_thing(d, &object))
                        && hands[other].is_none()
                    {
                        sim[other] = declared[other].clone();
                    }
                } else {
                    push(
                        n,
                        Rule::HandFull,
                        format!("step {n}: both hands are full, so '{object}' cannot be taken"),
                        None,
                        Some(object.clone()),
                    );
                }
                // Taking out of a closed container (the place this step or its FIND gives).
                let from = location.clone().or_else(|| {
                    // The FIND of this very thing: "mixing bowl with eggs" is not the eggs.
                    found_at
                        .iter()
                        .rev()
                        .find(|(o, _)| mentions(o, &object))
                        .map(|(_, l)| l.clone())
                });
                if let Some(c) = from.as_deref().and_then(container_of)
                    && !open.iter().any(|(o, _)| same_thing(o, &c))
                {
                    push(
                        n,
                        Rule::ClosedContainer,
                        format!("step {n}: '{object}' is taken from the {c}, which is not open"),
                        None,
                        Some(object.clone()),
                    );
                }
                // Where it is: a LOCATION here or on its FIND, a place the plan put it,
                // or something the scene, the profile or the person said.
                let told = location.is_some()
                    || located_by_find.iter().any(|o| same_thing(o, &object))
                    || placed.iter().any(|o| same_thing(o, &object))
                    || known_text.iter().any(|t| mentions(t, &object))
                    || hands.iter().flatten().any(|h| same_thing(h, &object));
                if !told && !object.is_empty() {
                    push(
                        n,
                        Rule::UnknownLocation,
                        format!("step {n}: nothing says where to find the {}", object.trim()),
                        Some(format!("Where can the robot find the {}?", object.trim())),
                        Some(object.clone()),
                    );
                }
            }
            Some(ActionKind::Find) => {
                if let Some(l) = &location {
                    found_at.push((object.clone(), l.clone()));
                }
                if location.is_some() || open.iter().any(|(o, _)| mentions(&object, o)) {
                    located_by_find.push(object.clone());
                }
            }
            Some(kind @ (ActionKind::Place | ActionKind::Give)) => {
                // The paper's "PUT_IN blender" names where the held thing goes.
                let into_object = kind == ActionKind::Place
                    && matches!(
                        action_name(&step.action).as_str(),
                        "PUT_IN" | "PUT_INTO" | "PUT_ON" | "INSERT" | "PUT_DOWN_IN"
                    );
                match held_index(&hands, &object) {
                    None if into_object && hands.iter().any(Option::is_some) => {
                        for (h, d) in sim.iter_mut().zip(&declared) {
                            if d.is_none() {
                                *h = None;
                            }
                        }
                    }
                    Some(_) => {
                        for h in sim.iter_mut() {
                            if h.as_deref().is_some_and(|x| same_thing(x, &object)) {
                                *h = None;
                            }
                        }
                    }
                    None => push(
                        n,
                        Rule::NotHeld,
                        format!("step {n}: '{object}' is put down but no hand holds it"),
                        None,
                        Some(object.clone()),
                    ),
                }
                if kind == ActionKind::Place {
                    let into = location.as_deref().unwrap_or(&object);
                    if let Some(c) = container_of(into)
                        && !open.iter().any(|(o, _)| same_thing(o, &c))
                    {
                        push(
                            n,
                            Rule::ClosedContainer,
                            format!("step {n}: '{object}' is put into the {c}, which is not open"),
                            None,
                            Some(object.clone()),
                        );
                    }
                    placed.push(object.clone());
                    // Where it is now: the old place no longer counts.
                    found_at.retain(|(o, _)| !same_thing(o, &object));
                    if let Some(l) = &location {
                        found_at.push((object.clone(), l.clone()));
                    }
                }
            }
            Some(ActionKind::Pour) => {
                if hands.iter().all(Option::is_none) {
                    push(
                        n,
                        Rule::NotHeld,
                        format!("step {n}: POUR, but no hand holds anything to pour from"),
                        None,
                        Some(object.clone()),
                    );
                }
                if extra(step, AMOUNT_KEYS).is_none() {
                    push(
                        n,
                        Rule::NeedsAmount,
                        format!("step {n}: how much to pour is not given"),
                        Some(format!(
                            "How much should the robot pour ({} {})?",
                            step.action,
                            object.trim()
                        )),
                        Some(object.clone()),
                    );
                }
            }
            Some(ActionKind::Add) if extra(step, AMOUNT_KEYS).is_none() => {
                let what = extra(step, &["CONTENT", "INGREDIENT"]).unwrap_or_else(|| object.clone());
                push(
                    n,
                    Rule::NeedsAmount,
                    format!("step {n}: how much {what} to add is not given"),
                    Some(format!("How much {} should the robot add?", what.trim())),
                    Some(what),
                );
            }
            Some(kind @ (ActionKind::Open | ActionKind::Close | ActionKind::Press)) => {
                if hands.iter().all(Option::is_some) && declared.iter().all(Option::is_some) {
                    push(
                        n,
                        Rule::NoFreeHand,
                        format!(
                            "step {n}: both hands are full, so nothing is free to {}",
                            step.action.to_lowercase()
                        ),
                        None,
                        None,
                    );
                }
                if let Some(c) = container_of(&object) {
                    if kind == ActionKind::Open {
                        open.push((c, n));
                    } else if kind == ActionKind::Close {
                        open.retain(|(o, _)| !same_thing(o, &c));
                    }
                }
            }
            Some(ActionKind::Cut) => {
                if !hands
                    .iter()
                    .chain(&declared)
                    .flatten()
                    .any(|h| BLADES.iter().any(|b| mentions(h, b)))
                {
                    push(
                        n,
                        Rule::NeedsTool,
                        format!("step {n}: CUT, but no hand holds a knife"),
                        None,
                        None,
                    );
                }
                if extra(step, SIZE_KEYS).is_none() {
                    push(
                        n,
                        Rule::NeedsSize,
                        format!("step {n}: how small to cut the {object} is not given"),
                        Some(format!("What size should the {} be cut into?", object.trim())),
                        Some(object.clone()),
                    );
                }
            }
            Some(ActionKind::Stir)
                if !APPLIANCES.iter().any(|a| mentions(&object, a))
                    && !hands
                        .iter()
                        .chain(&declared)
                        .flatten()
                        .any(|h| STIRRERS.iter().any(|s| mentions(h, s))) =>
            {
                push(
                    n,
                    Rule::NeedsTool,
                    format!("step {n}: {}, but no hand holds a utensil", step.action),
                    None,
                    None,
                );
            }
            Some(ActionKind::Cook | ActionKind::Wait) if extra(step, TIME_KEYS).is_none() => {
                push(
                    n,
                    Rule::NeedsTime,
                    format!(
                        "step {n}: how long to {} is not given",
                        step.action.to_lowercase()
                    ),
                    Some(if object.is_empty() {
                        format!("How long should the robot {}?", step.action.to_lowercase())
                    } else {
                        format!(
                            "How long should the robot {} the {}?",
                            step.action.to_lowercase(),
                            object.trim()
                        )
                    }),
                    Some(object.clone()),
                );
            }
            _ => {}
        }

        // The declared hands after the step against the simulation.
        for h in 0..2 {
            let ok = match (&sim[h], &declared[h]) {
                (None, None) => true,
                (Some(a), Some(b)) => same_thing(a, b),
                _ => false,
            };
            // Unknown or unmodelled actions may change a hand in ways we cannot tell.
            let modelled = !matches!(kind, None | Some(ActionKind::Other));
            if !ok && modelled {
                let said = declared[h].as_deref().unwrap_or("nothing");
                let sim_said = sim[h].as_deref().unwrap_or("nothing");
                push(
                    n,
                    Rule::GripperMismatch,
                    format!(
                        "step {n}: the {} hand is said to hold {said} but should hold {sim_said}",
                        hand_name(h)
                    ),
                    None,
                    None,
                );
            }
        }
        // Go on from what the plan says, so that one slip is reported once.
        hands = declared;
    }
    for (c, n) in open {
        push(
            n,
            Rule::LeftOpen,
            format!("step {n}: the {c} is opened and never closed"),
            None,
            None,
        );
    }
    // A missing fact is one question however many steps need it: keep the first.
    let mut seen: Vec<(Rule, Vec<String>)> = Vec::new();
    out.retain(|f| {
        if f.kind != FindingKind::MissingFact {
            return true;
        }
        let key = (f.rule, tokens(f.object.as_deref().unwrap_or_default()));
        let dup = seen
            .iter()
            .any(|(r, o)| *r == key.0 && (o == &key.1 || same_tokens(o, &key.1)));
        if !dup {
            seen.push(key);
        }
        !dup
    });
    out.sort_by_key(|f| f.step);
    out
}

fn hand_name(h: usize) -> &'static str {
    if h == 0 { "left" } else { "right" }
}

/// Rooms: a position given as a room holds every place in it (the stove is in the
/// kitchen), since the check has no map.
const ROOMS: &[&str] = &[
    "kitchen",
    "living room",
    "dining room",
    "bathroom",
    "bedroom",
    "hall",
    "hallway",
    "garage",
    "office",
    "laundry",
    "home",
    "house",
];

/// Whether two positions can be the same place: a word in common ("kitchen" and "kitchen
/// counter next to the stove"), or one of them only a room.
fn same_place(a: &str, b: &str) -> bool {
    let (x, y) = (tokens(a), tokens(b));
    let room = |t: &[String]| ROOMS.iter().any(|r| tokens(r) == t);
    match (room(&x), room(&y)) {
        (true, true) => x == y,
        (true, false) | (false, true) => true,
        (false, false) => x.iter().any(|w| y.contains(w)),
    }
}
