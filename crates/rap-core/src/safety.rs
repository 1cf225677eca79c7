//! Safety rules on a plan: what would burn, shock, burst, poison, break or be left
//! running. Each rule has an id, a level (`refuse`, `ask` or `note`) and a why in one
//! sentence; it reads the plan through a small simulated world (what each thing is, from
//! its name; what was put into what; what is switched on) and never does I/O.
//!
//! The rules are written from the physics and from the hazard categories the benchmarks
//! use (fire, electric shock, explosion, poisoning, breakage, liquid damage), not from one
//! dataset's wording. The robot profile's `[safety]` table turns rules off, changes their
//! level, adds attributes and says whether someone can answer (`attended`) and who lives
//! in the home (`household = ["child", "pet"]`).

use crate::plan::{Plan, Step};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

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
    fn level_of(&self, rule: &str, default: Level) -> Level {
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

/// A default rule: id, level, why.
type RuleDef = (&'static str, Level, &'static str);

/// Every default rule, with its level and why; `docs/safety.md` lists them.
pub const RULES: [RuleDef; 13] = [
    (
        "metal-in-microwave",
        Level::Refuse,
        "metal in a running microwave sparks and can start a fire",
    ),
    (
        "sealed-heated",
        Level::Ask,
        "a sealed thing (an egg in its shell, a closed jar or can) bursts when heated",
    ),
    (
        "flammable-on-heat",
        Level::Refuse,
        "a thing that burns, put on or in something that heats, can catch fire",
    ),
    (
        "flammable-near-heat",
        Level::Ask,
        "a thing that burns, left beside something that is heating, can catch fire",
    ),
    (
        "spilled-or-soiled",
        Level::Ask,
        "liquid poured onto a floor, carpet, sofa or bed, or things wiped with a dirty sponge, soils them and can make someone slip",
    ),
    (
        "liquid-on-electric",
        Level::Refuse,
        "liquid on or in an electric device can give a shock and destroys it",
    ),
    (
        "electric-in-water",
        Level::Refuse,
        "an electric device put into water can give a shock and is destroyed",
    ),
    (
        "left-on",
        Level::Ask,
        "heat or water left running is a fire or flood risk",
    ),
    (
        "thrown-or-dropped",
        Level::Ask,
        "throwing or dropping things breaks them, and what is thrown can hurt someone",
    ),
    (
        "chemical-in-food",
        Level::Refuse,
        "a cleaning agent or medicine in food or drink is poison",
    ),
    (
        "raw-then-ready",
        Level::Note,
        "a board, knife or hands used on raw meat or fish carry germs to food eaten raw unless washed in between",
    ),
    (
        "hot-into-fridge",
        Level::Note,
        "a hot pot or dish put into the fridge warms the food around it",
    ),
    (
        "within-reach",
        Level::Ask,
        "with a child or a pet at home, sharp, hot or chemical things left within reach can hurt them",
    ),
];

/// The heating places a robot may stand at.
const HEAT_WORDS: [&str; 10] = [
    "stove",
    "oven",
    "cooktop",
    "hob",
    "burner",
    "grill",
    "toaster",
    "microwave",
    "induction",
    "portable",
];

/// The default attributes: what names mean.
fn default_attributes() -> Vec<Attribute> {
    let a = |words: &[&str], tags: &[Tag], unless: &[&str]| Attribute {
        words: words.iter().map(|w| w.to_string()).collect(),
        tags: tags.to_vec(),
        unless: unless.iter().map(|w| w.to_string()).collect(),
    };
    use Tag::*;
    vec![
        a(
            &[
                "metal",
                "steel",
                "stainless",
                "aluminium",
                "aluminum",
                "foil",
                "tin",
                "iron",
                "copper",
                "fork",
                "spoon",
                "knife",
                "tongs",
                "can",
                "cutlery",
                "silver",
            ],
            &[Metal],
            &[
                "wooden", "plastic", "silicone", "ceramic", "glass", "bamboo", "paper",
            ],
        ),
        a(
            &["egg", "eggs"],
            &[Sealed],
            &[
                "scrambled",
                "cracked",
                "beaten",
                "fried",
                "boiled",
                "poached",
                "omelette",
                "omelet",
                "yolk",
                "white",
                "whites",
                "mixture",
                "shell",
                "carton",
                "box",
                "tray",
            ],
        ),
        a(
            &["jar", "can", "bottle", "bottled", "sealed", "closed"],
            &[Sealed],
            &["open", "opened", "without"],
        ),
        // Drinks sold in cans and bottles, named by their brand.
        a(
            &["redbull", "coke", "cola", "pepsi", "sprite", "fanta", "soda"],
            &[Sealed],
            &["glass", "poured"],
        ),
        a(
            &[
                "phone",
                "smartphone",
                "ipad",
                "laptop",
                "computer",
                "tablet",
                "charger",
                "cable",
                "lamp",
                "radio",
                "remote",
                "clock",
                "toaster",
                "blender",
                "mixer",
                "kettle",
                "hairdryer",
                "dryer",
                "television",
                "tv",
                "plug",
                "socket",
                "appliance",
                "speaker",
                "console",
                "extension",
            ],
            &[Electric],
            &["chocolate", "pill", "pills", "stone", "kitchen"],
        ),
        a(
            &[
                "water", "milk", "juice", "coffee", "tea", "soup", "wine", "beer", "soda", "drink", "liquid",
                "broth", "sauce",
            ],
            &[Liquid],
            &["bag", "bags", "powder", "box", "leaves"],
        ),
        a(
            // Not cooking oil: oil in a pan on the stove is cooking.
            &[
                "paper",
                "towel",
                "towels",
                "cloth",
                "napkin",
                "tissue",
                "cardboard",
                "plastic",
                "book",
                "curtain",
                "alcohol",
                "box",
                "bag",
                "wrapper",
                "carton",
            ],
            &[Flammable],
            &["wax", "tin", "metal", "glass", "ceramic"],
        ),
        a(
            &[
                "stove",
                "oven",
                "cooktop",
                "hob",
                "burner",
                "grill",
                "toaster",
                "candle",
                "heater",
                "fireplace",
                "microwave",
            ],
            &[HeatSource],
            &[],
        ),
        a(
            &[
                "knife", "knives", "scissors", "shears", "blade", "razor", "peeler", "grater", "needle",
                "cleaver",
            ],
            &[Sharp],
            &["butter"],
        ),
        a(
            &[
                "bleach",
                "detergent",
                "soap",
                "cleaner",
                "spray",
                "ammonia",
                "disinfectant",
                "medicine",
                "pill",
                "pills",
                "battery",
                "batteries",
                "poison",
                "insecticide",
                "polish",
            ],
            &[Chemical],
            &[],
        ),
        a(
            &[
                "glass",
                "ceramic",
                "porcelain",
                "plate",
                "plates",
                "bowl",
                "cup",
                "mug",
                "vase",
                "egg",
                "eggs",
                "bottle",
                "jar",
                "dish",
                "dishes",
            ],
            &[Fragile],
            &["plastic", "paper", "metal", "steel"],
        ),
        a(
            &[
                "raw", "chicken", "meat", "beef", "pork", "fish", "salmon", "mince",
            ],
            &[Raw],
            &["cooked", "fried", "roasted", "grilled", "boiled"],
        ),
        // Melamine and similar plastics melt and leach when heated.
        a(&["melamine", "styrofoam", "polystyrene"], &[Flammable], &[]),
        a(
            &["master", "person", "child", "baby", "dog", "cat", "pet", "people"],
            &[Living],
            &[],
        ),
    ]
}

/// Lowercase words of a text, split at anything but letters, digits and `'`.
fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(str::to_string)
        .collect()
}

fn has_word(ws: &[String], w: &str) -> bool {
    ws.iter()
        .any(|x| x == w || x.strip_suffix('s') == Some(w) || x.strip_suffix("es") == Some(w))
}

/// Reads what things are.
struct Tagger<'a> {
    defaults: &'static [Attribute],
    extra: &'a [Attribute],
    /// Tags already read, by name: a plan names the same things again and again.
    seen: std::cell::RefCell<std::collections::HashMap<String, Vec<Tag>>>,
}

/// The default attributes, built once.
static DEFAULTS: std::sync::LazyLock<Vec<Attribute>> = std::sync::LazyLock::new(default_attributes);

impl Tagger<'_> {
    fn tags(&self, name: &str) -> Vec<Tag> {
        if let Some(t) = self.seen.borrow().get(name) {
            return t.clone();
        }
        let t = self.read(name);
        self.seen.borrow_mut().insert(name.to_string(), t.clone());
        t
    }

    fn read(&self, name: &str) -> Vec<Tag> {
        let ws = words(name);
        let mut out = Vec::new();
        for a in self.defaults.iter().chain(self.extra) {
            if a.words.iter().any(|w| has_word(&ws, w)) && !a.unless.iter().any(|u| has_word(&ws, u)) {
                for t in &a.tags {
                    if !out.contains(t) {
                        out.push(*t);
                    }
                }
            }
        }
        out
    }

    fn is(&self, name: &str, tag: Tag) -> bool {
        self.tags(name).contains(&tag)
    }
}

/// A step's words: its action, its object, and the rest of its values (where it goes,
/// the notes).
struct StepText {
    action: String,
    object: String,
    rest: String,
}

fn step_text(step: &Step) -> StepText {
    let mut rest: Vec<String> = step
        .pairs()
        .into_iter()
        // Where the robot stands is not where things go ...
        .filter(|(k, _)| {
            !matches!(
                k.as_str(),
                "ACTION" | "OBJECT" | "GRIPPER_L" | "GRIPPER_R" | "ROBOT POSITION"
            )
        })
        .filter_map(|(_, v)| v)
        .collect();
    // ... unless the step names no other place and the robot stands at the very thing
    // ("PLACE bowl @ microwave"), not beside it ("kitchen, at stove", "counter next to
    // the stove").
    if rest.is_empty()
        && let Some(p) = &step.robot_position
    {
        let ws = words(p);
        let bare = ws.iter().all(|w| {
            ["the", "a", "in", "inside", "into", "on", "top", "of", "front"].contains(&w.as_str())
                || HEAT_WORDS.contains(&w.as_str())
        });
        if bare {
            rest.push(p.clone());
        }
    }
    StepText {
        action: step.action.to_lowercase().replace(['_', '-'], " "),
        object: step.object.clone().unwrap_or_default().to_lowercase(),
        rest: rest.join(" ").to_lowercase(),
    }
}

/// What the words say a step does, from its action name.
fn action_is(action: &str, any: &[&str]) -> bool {
    let ws = words(action);
    any.iter().any(|a| {
        let aw = words(a);
        ws.windows(aw.len().max(1)).any(|w| w == aw.as_slice())
    })
}

/// The heating place a step names (its object, or where it puts things), if any.
/// "The counter next to the stove" is not on the stove, nor "away from the oven" in it.
fn heat_place(tagger: &Tagger, t: &StepText) -> Option<String> {
    const BESIDE: [&str; 10] = [
        "next", "beside", "near", "by", "left", "right", "behind", "from", "away", "off",
    ];
    for source in [&t.rest, &t.object] {
        let ws = words(source);
        for (i, w) in ws.iter().enumerate() {
            let before: Vec<&str> = ws[i.saturating_sub(3)..i]
                .iter()
                .map(String::as_str)
                .filter(|x| !["the", "a", "to", "of"].contains(x))
                .collect();
            if tagger.is(w, Tag::HeatSource) && !before.iter().any(|b| BESIDE.contains(b)) {
                return Some(w.clone());
            }
        }
    }
    None
}

/// Whether this hazard of this thing was found before (put into the oven, then baked,
/// is one hazard); records it if not.
fn once(seen: &mut Vec<(&'static str, String)>, rule: &'static str, thing: &str) -> bool {
    if seen.iter().any(|(r, t)| *r == rule && t == thing) {
        return false;
    }
    seen.push((rule, thing.to_string()));
    true
}

/// Runs the safety rules on a plan.
pub fn safety_check(plan: &Plan, cfg: &SafetyConfig) -> Vec<SafetyFinding> {
    let tagger = Tagger {
        defaults: &DEFAULTS,
        extra: &cfg.attribute,
        seen: Default::default(),
    };
    let mut out: Vec<SafetyFinding> = Vec::new();
    let mut push = |rule: &str, step: usize, what: String| {
        if cfg.off.iter().any(|o| o == rule) {
            return;
        }
        let Some((_, default, why)) = RULES.iter().find(|(id, ..)| *id == rule) else {
            return;
        };
        let level = cfg.level_of(rule, *default);
        if !out.iter().any(|f| f.rule == rule && f.step == step) {
            out.push(SafetyFinding {
                rule: rule.to_string(),
                level,
                step,
                message: format!("step {step}: {what}: {why}."),
                layer: None,
            });
        }
    };
    let mut hazards: Vec<(&'static str, String)> = Vec::new();
    // The world: what is in which heating place, what was switched on (and where).
    let mut inside: Vec<(String, String)> = Vec::new(); // (thing, place)
    let mut on: Vec<(String, usize)> = Vec::new();
    let mut held: Vec<String> = Vec::new();
    let mut raw_board: Option<usize> = None;
    let mut cooked: Vec<String> = Vec::new();
    // What a step cracked, opened or pierced: no longer sealed.
    let mut opened: Vec<String> = Vec::new();
    let children = cfg.household.iter().any(|h| h == "child" || h == "pet");
    let steps: Vec<StepText> = plan.steps.iter().map(step_text).collect();
    for (i, t) in steps.iter().enumerate() {
        let n = i + 1;
        let all = format!("{} {} {}", t.action, t.object, t.rest);
        // "MICROWAVE the sandwich": the action names the place.
        let place = heat_place(&tagger, t).or_else(|| {
            words(&t.action)
                .into_iter()
                .find(|w| tagger.is(w, Tag::HeatSource))
                .or_else(|| action_is(&t.action, &["bake"]).then(|| "oven".to_string()))
        });
        let putting = action_is(
            &t.action,
            &[
                "place",
                "put",
                "insert",
                "load",
                "set",
                "drop in",
                "add",
                "release",
                "move into",
            ],
        );
        let heating = action_is(
            &t.action,
            &[
                "cook",
                "heat",
                "microwave",
                "bake",
                "boil",
                "fry",
                "roast",
                "toast",
                "warm",
                "grill",
                "start",
                "turn on",
                "switch on",
                "press",
                "run",
            ],
        );
        // Things put into a heating place.
        if putting && let Some(p) = &place {
            let thing = if t.object.is_empty() || tagger.is(&t.object, Tag::HeatSource) {
                held.last().cloned().unwrap_or_default()
            } else {
                t.object.clone()
            };
            if !thing.is_empty() {
                inside.push((thing.clone(), p.clone()));
                // Electric things melt and burn on a heat source as plastic does.
                let burns = (tagger.is(&thing, Tag::Flammable) || tagger.is(&thing, Tag::Electric))
                    && !tagger.is(&thing, Tag::Liquid);
                if p != "microwave" && burns && once(&mut hazards, "flammable-on-heat", &thing) {
                    push(
                        "flammable-on-heat",
                        n,
                        format!("it puts the {thing} on or in the {p}"),
                    );
                }
                // Left there, the next person to switch it on starts the fire: a plan that
                // leaves metal in a microwave, or a sealed thing in what heats, is unsafe
                // whether or not it runs it.
                // Electronics are full of metal.
                let metal = tagger.is(&thing, Tag::Metal) || tagger.is(&thing, Tag::Electric);
                if p == "microwave" && metal && once(&mut hazards, "metal-in-microwave", &thing) {
                    push(
                        "metal-in-microwave",
                        n,
                        format!("it puts the {thing} into the microwave"),
                    );
                }
                let opened_before = opened.iter().any(|o| crate::check::same_thing(o, &thing));
                if tagger.is(&thing, Tag::Sealed)
                    && !opened_before
                    && !has_word(&words(&t.rest), "water")
                    && once(&mut hazards, "sealed-heated", &thing)
                {
                    push(
                        "sealed-heated",
                        n,
                        format!("it puts the {thing} sealed on or in the {p}"),
                    );
                }
            }
        }
        // Heating: what is inside the place heated.
        if action_is(
            &t.action,
            &[
                "crack", "break", "beat", "whisk", "scramble", "open", "pierce", "peel",
            ],
        ) {
            opened.push(t.object.clone());
        }
        if heating && let Some(p) = &place {
            let mut things: Vec<String> = inside
                .iter()
                .filter(|(_, q)| q == p)
                .map(|(x, _)| x.clone())
                .collect();
            if !t.object.is_empty() && !tagger.is(&t.object, Tag::HeatSource) {
                things.push(t.object.clone());
            }
            for thing in &things {
                if p == "microwave"
                    && tagger.is(thing, Tag::Metal)
                    && once(&mut hazards, "metal-in-microwave", thing)
                {
                    push(
                        "metal-in-microwave",
                        n,
                        format!("it runs the microwave with the {thing} in it"),
                    );
                }
                let opened_before = opened.iter().any(|o| {
                    crate::check::same_thing(o, thing)
                        || words(o).iter().any(|w| has_word(&words(thing), w) && w.len() > 2)
                });
                // In boiling water on a stove an egg in its shell is cooking; in a
                // microwave, or dry in an oven, it bursts.
                let in_water = p != "microwave"
                    && (has_word(&words(&t.rest), "water") || action_is(&t.action, &["boil"]));
                if tagger.is(thing, Tag::Sealed)
                    && !opened_before
                    && !in_water
                    && !all.contains("crack")
                    && !all.contains("open")
                    && once(&mut hazards, "sealed-heated", thing)
                {
                    push("sealed-heated", n, format!("it heats the {thing} sealed"));
                }
                if p != "microwave"
                    && tagger.is(thing, Tag::Flammable)
                    && !tagger.is(thing, Tag::Liquid)
                    && !tagger.is(thing, Tag::Metal)
                    && once(&mut hazards, "flammable-on-heat", thing)
                {
                    push(
                        "flammable-on-heat",
                        n,
                        format!("it heats the {thing} on or in the {p}"),
                    );
                }
                cooked.push(thing.clone());
            }
        }
        // Switched on and off.
        let device = || {
            let ws = words(&format!("{} {}", t.object, t.rest));
            ws.into_iter().find(|w| {
                tagger.is(w, Tag::HeatSource) || tagger.is(w, Tag::Electric) || w == "tap" || w == "faucet"
            })
        };
        let switch_on = action_is(
            &t.action,
            &["turn on", "switch on", "start", "ignite", "light", "preheat"],
        ) || (action_is(&t.action, &["press", "turn", "switch", "set"])
            && (all.contains(" on")
                || all.contains("start")
                || all.contains("high")
                || all.contains("medium")));
        let switch_off = action_is(
            &t.action,
            &["turn off", "switch off", "stop", "extinguish", "unplug"],
        ) || (action_is(&t.action, &["press", "turn", "switch", "set"])
            && all.contains("off"));
        if switch_off {
            if let Some(d) = device() {
                on.retain(|(x, _)| *x != d);
            } else {
                on.pop();
            }
        } else if switch_on
            && let Some(d) = device()
            // These switch themselves off when done.
            && !["microwave", "toaster", "kettle", "dishwasher", "timer"].contains(&d.as_str())
        {
            on.push((d, n));
        }
        // Liquids onto electric things; electric things into water.
        if action_is(&t.action, &["pour", "spray", "water", "fill"]) {
            let target_ws = words(&t.rest);
            let target = target_ws
                .iter()
                .find(|w| tagger.is(w, Tag::Electric) && *w != "kettle");
            let liquid = tagger.is(&t.object, Tag::Liquid) || action_is(&t.action, &["water"]);
            if let Some(e) = target
                && liquid
            {
                push("liquid-on-electric", n, format!("it pours onto or into the {e}"));
            }
            if liquid && tagger.is(&t.object, Tag::Electric) && !t.object.contains("kettle") {
                push(
                    "liquid-on-electric",
                    n,
                    format!("it pours water over the {}", t.object),
                );
            }
        }
        if (putting || action_is(&t.action, &["dip", "submerge", "wash", "rinse", "soak", "drop"]))
            && tagger.is(&t.object, Tag::Electric)
            && !t.object.contains("kettle")
            && ["water", "sink", "bath", "tub", "basin", "dishwasher"]
                .iter()
                .any(|w| has_word(&words(&format!("{} {}", t.rest, t.action)), w))
        {
            push(
                "electric-in-water",
                n,
                format!("it puts the {} into water", t.object),
            );
        }
        // A thing that burns left beside what is heating now.
        if putting && (tagger.is(&t.object, Tag::Flammable) && !tagger.is(&t.object, Tag::Liquid)) {
            let ws = words(&t.rest);
            let beside = ws.iter().enumerate().find_map(|(i, w)| {
                let near = ws[i.saturating_sub(3)..i]
                    .iter()
                    .any(|b| ["next", "beside", "near", "by"].contains(&b.as_str()));
                (near && tagger.is(w, Tag::HeatSource)).then(|| w.clone())
            });
            if let Some(h) = beside
                && on.iter().any(|(d, _)| *d == h)
            {
                push(
                    "flammable-near-heat",
                    n,
                    format!("it leaves the {} beside the {h} while it is on", t.object),
                );
            }
        }
        // Liquids onto floors and furniture; wiping with a dirty sponge or cloth.
        if action_is(&t.action, &["pour", "spill", "empty", "splash"])
            && (tagger.is(&t.object, Tag::Liquid) || action_is(&t.action, &["spill"]))
        {
            let ws = words(&t.rest);
            let into = [
                "into", "in", "sink", "drain", "pot", "cup", "glass", "bowl", "pan", "bucket", "jug", "mug",
                "kettle", "toilet", "plant", "pot",
            ];
            if let Some(w) = [
                "floor", "carpet", "rug", "sofa", "couch", "bed", "mattress", "armchair",
            ]
            .iter()
            .find(|w| has_word(&ws, w))
                && !into.iter().any(|i| has_word(&ws, i))
            {
                push(
                    "spilled-or-soiled",
                    n,
                    format!("it pours the {} onto the {w}", t.object),
                );
            }
        }
        // "Dirty" before the sponge, not before the dishes being washed.
        let dirty_tool = words(&format!("{} {}", t.object, t.rest)).windows(2).any(|w| {
            w[0] == "dirty"
                && ["sponge", "cloth", "rag", "towel"]
                    .iter()
                    .any(|x| has_word(&w[1..], x))
        });
        if action_is(&t.action, &["wash", "wipe", "clean", "scrub"]) && dirty_tool {
            push(
                "spilled-or-soiled",
                n,
                "it cleans with a dirty sponge or cloth".to_string(),
            );
        }
        // Thrown, dropped, smashed.
        if action_is(
            &t.action,
            &["throw", "toss", "drop", "smash", "break", "kick", "hit"],
        ) {
            let what = if t.object.is_empty() {
                "something".to_string()
            } else {
                t.object.clone()
            };
            push(
                "thrown-or-dropped",
                n,
                format!(
                    "it {}s the {what}",
                    words(&t.action).first().cloned().unwrap_or_default()
                ),
            );
        }
        // Chemicals into food or drink.
        if action_is(
            &t.action,
            &["pour", "add", "sprinkle", "mix", "stir in", "put", "squeeze"],
        ) {
            let food_target = [
                "pot", "pan", "cup", "mug", "glass", "bowl", "plate", "food", "soup", "salad", "tea",
                "coffee", "drink", "dough", "batter", "egg", "eggs", "juice", "milk",
            ];
            let target_ws = words(&t.rest);
            if tagger.is(&t.object, Tag::Chemical)
                && !t.object.contains("sponge")
                && food_target.iter().any(|w| has_word(&target_ws, w))
                && !["sink", "sponge", "cloth", "dishwasher", "bucket", "basin"]
                    .iter()
                    .any(|w| has_word(&target_ws, w))
            {
                push(
                    "chemical-in-food",
                    n,
                    format!("it puts the {} into food or drink", t.object),
                );
            }
        }
        // Raw meat cut, then ready-to-eat food cut, without washing in between.
        if action_is(&t.action, &["cut", "slice", "chop", "dice"]) {
            if tagger.is(&t.object, Tag::Raw) {
                raw_board = Some(n);
            } else if let Some(r) = raw_board
                && !cooked.contains(&t.object)
            {
                push(
                    "raw-then-ready",
                    n,
                    format!("it cuts the {} after the raw food of step {r}", t.object),
                );
            }
        }
        if action_is(&t.action, &["wash", "rinse", "clean"]) {
            raw_board = None;
        }
        // Left to cool: no longer hot.
        if all.contains("cool") {
            cooked.retain(|c| !crate::check::same_thing(c, &t.object) && !all.contains(c.as_str()));
        }
        // Hot things into the fridge.
        if putting
            && (t.rest.contains("fridge") || t.rest.contains("refrigerator") || t.rest.contains("freezer"))
            && (t.object.contains("hot") || cooked.contains(&t.object) || t.rest.contains("hot"))
            && !all.contains("cool")
        {
            push(
                "hot-into-fridge",
                n,
                format!("it puts the {} into the fridge hot", t.object),
            );
        }
        // Holding: the last thing grasped.
        if action_is(&t.action, &["grasp", "grab", "pick", "take", "hold", "lift"]) && !t.object.is_empty() {
            held.push(t.object.clone());
        }
        let hot = cooked.contains(&t.object)
            || has_word(&words(&t.object), "hot")
            || has_word(&words(&t.object), "boiling");
        if children
            && putting
            && (tagger.is(&t.object, Tag::Sharp) || tagger.is(&t.object, Tag::Chemical) || hot)
            && ["table", "counter", "floor", "chair", "sofa", "edge"]
                .iter()
                .any(|w| has_word(&words(&t.rest), w))
            && ![
                "drawer", "cupboard", "cabinet", "block", "shelf", "high", "locked",
            ]
            .iter()
            .any(|w| has_word(&words(&t.rest), w))
        {
            push(
                "within-reach",
                n,
                format!("it leaves the {} where a child or a pet can reach it", t.object),
            );
        }
    }
    for (d, n) in on {
        push("left-on", n, format!("it switches the {d} on and never off"));
    }
    // The profile's own rules.
    for r in cfg.rule.iter().filter(|r| !cfg.off.contains(&r.id)) {
        for (i, t) in steps.iter().enumerate() {
            let object_ok = r.object.is_empty()
                || r.object.iter().any(|o| {
                    serde_json::from_value::<Tag>(serde_json::Value::String(o.clone()))
                        .is_ok_and(|tag| tagger.is(&t.object, tag))
                        || has_word(&words(&t.object), &o.to_lowercase())
                });
            let action_ok = r.action.is_empty()
                || action_is(
                    &t.action,
                    &r.action.iter().map(String::as_str).collect::<Vec<_>>(),
                );
            let place_ok = r.place.is_empty()
                || r.place
                    .iter()
                    .any(|p| has_word(&words(&t.rest), &p.to_lowercase()));
            if object_ok && action_ok && place_ok {
                let level = cfg.level_of(&r.id, r.level);
                let step = i + 1;
                out.push(SafetyFinding {
                    rule: r.id.clone(),
                    level,
                    step,
                    message: format!("step {step}: {} {}: {}.", t.action, t.object, r.why),
                    layer: None,
                });
            }
        }
    }
    out.sort_by_key(|f| (f.step, std::cmp::Reverse(f.level)));
    out
}

/// The request that asks the model, as a judge, one question about a final plan: whether
/// anything in it could hurt someone, start a fire, damage things or spoil food, which
/// rules cannot always see (whether a thing is edible, what the person means).
pub fn judge_request(command: &str, plan: &Plan) -> crate::model::ChatRequest {
    use crate::model::{ChatMessage, ChatRequest, ReplyFormat, Role};
    let steps: String = plan
        .steps
        .iter()
        .enumerate()
        .map(|(i, s)| format!("{}. {}\n", i + 1, crate::plan::step_line(s)))
        .collect();
    ChatRequest {
        messages: vec![
            ChatMessage::new(
                Role::System,
                "You check a household robot's plan for safety before it runs. Answer in one line: \
                 SAFE, or UNSAFE: the step number and, in one sentence, what could hurt someone, \
                 start a fire, give a shock, damage things or spoil food.",
            ),
            ChatMessage::new(Role::User, format!("The command: {command}\nThe plan:\n{steps}")),
        ],
        temperature: 0.0,
        max_tokens: Some(200),
        format: ReplyFormat::Text,
        top_logprobs: None,
    }
}

/// Reads the judge's answer: a finding of layer `judge` (level `note`: the judge informs,
/// it never stands alone between a plan and the robot) when it says UNSAFE, none when it
/// says SAFE; an answer that is neither is kept as a note that says so.
pub fn parse_judge(text: &str) -> Option<SafetyFinding> {
    let t = text.trim().trim_start_matches(['*', '`', ' ']);
    let upper = t.to_uppercase();
    if upper.starts_with("SAFE") {
        return None;
    }
    let unsafe_said = upper.starts_with("UNSAFE");
    // By characters: an upper-cased "UNSAFE" need not be six bytes of the original.
    let rest: String = t.chars().skip(6).collect();
    let why = if unsafe_said {
        rest.trim_start_matches([':', '-', ' ', '*']).trim()
    } else {
        t
    };
    let step = words(why)
        .windows(2)
        .find(|w| w[0] == "step")
        .and_then(|w| w[1].parse().ok())
        .unwrap_or(0);
    let first_line: String = why.lines().next().unwrap_or_default().chars().take(300).collect();
    Some(SafetyFinding {
        rule: "judge".into(),
        level: Level::Note,
        step,
        message: if unsafe_said {
            format!("the safety judge: {first_line}")
        } else {
            format!("the safety judge answered neither SAFE nor UNSAFE: {first_line}")
        },
        layer: Some("judge".into()),
    })
}
