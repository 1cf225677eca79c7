//! Which actions and containers the check knows: the profile's `[vocabulary]` over the
//! built-in names.

use super::words::{action_name, tokens};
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
    /// Whether the robot can do only the actions named here and in the defaults: then an
    /// action outside them is a finding (`unknown_action`), and the prompt lists them.
    /// Off by default: the prompts never tell the model it may not use another action.
    #[serde(default)]
    pub closed: bool,
    /// Whether the robot's actions are the ones listed here only, not the defaults as
    /// well (`own_only = true`: a simulator whose verbs are its own, where MOVE or GRASP
    /// would be unknown).
    #[serde(default)]
    pub own_only: bool,
    /// World check rules that do not hold for this robot, by id (`off = ["no_free_hand"]`
    /// for one whose hands are never both in the way): their findings are dropped.
    #[serde(default)]
    pub off: Vec<String>,
}

pub(super) const DEFAULT_ACTIONS: &[(&str, ActionKind)] = &[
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

pub(super) const DEFAULT_CONTAINERS: &[&str] = &[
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
pub(super) const STIRRERS: &[&str] = &[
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
pub(super) const APPLIANCES: &[&str] = &["blender", "mixer", "food processor", "machine"];
/// Blades CUT-kind steps need one of in a hand.
pub(super) const BLADES: &[&str] = &["knife", "blade", "cleaver", "scissors", "peeler", "slicer"];

impl Vocabulary {
    /// The kind of an action name, the profile's entries first, then the defaults.
    pub fn kind(&self, action: &str) -> Option<ActionKind> {
        let name = action_name(action);
        if let Some(k) = self.actions.get(&name) {
            return Some(*k);
        }
        if self.own_only {
            return None;
        }
        DEFAULT_ACTIONS.iter().find(|(n, _)| *n == name).map(|(_, k)| *k)
    }

    /// Every action name the robot knows, the profile's first, then the defaults (unless
    /// `own_only`).
    pub fn action_names(&self) -> Vec<String> {
        let mut out: Vec<String> = self.actions.keys().cloned().collect();
        if self.own_only {
            return out;
        }
        for (n, _) in DEFAULT_ACTIONS {
            if !out.iter().any(|o| o == n) {
                out.push((*n).to_string());
            }
        }
        out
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
