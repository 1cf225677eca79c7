//! How the check reads text: the keys and cue words of a step's values and notes, names
//! (the things a name is about), singulars and the places a command names.

use super::types::{Aspect, Rule};
use crate::plan::Step;

/// An action name as the vocabulary keys it: upper case, `_` between words.
pub(super) fn action_name(action: &str) -> String {
    action
        .trim()
        .to_uppercase()
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

/// Keys that give a step's place, time, size and amount (upper case).
pub(super) const LOCATION_KEYS: &[&str] = &["LOCATION", "FROM", "PLACE", "SOURCE", "WHERE"];
pub(super) const TIME_KEYS: &[&str] = &["TIME", "DURATION", "UNTIL"];
pub(super) const SIZE_KEYS: &[&str] = &["CUT_SIZE", "SIZE"];
pub(super) const AMOUNT_KEYS: &[&str] = &["AMOUNT", "QUANTITY", "VOLUME"];

/// What a step says for one of the keys.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Stated {
    /// Nothing, or a value that says it is not known ("not known yet (see question 1)").
    No,
    /// A value the plan marks as its own choice ("2 eggs (default, to be confirmed)").
    Tentative(String),
    /// A value.
    Given(String),
}

/// Words that say a value is not known.
pub(super) const UNKNOWN: &[&str] = &["unknown", "not known", "tbd", "not given", "not specified", "?"];
/// Words that say a value is the plan's own tentative choice.
pub(super) const TENTATIVE: &[&str] = &[
    "to be confirmed",
    "tentative",
    "pending",
    "default",
    "assumed",
    "assume",
    "unless told",
    "unless master",
    "unless you",
    "tbc",
    "if not told",
    "placeholder",
];

/// What a step says for the keys: a default named beside "unknown" is a tentative
/// choice ("unknown (to be confirmed); default: the cupboards").
pub(super) fn stated(step: &Step, keys: &[&str]) -> Stated {
    let value = step.extra.iter().find_map(|(k, v)| {
        let k = action_name(k);
        keys.contains(&k.as_str())
            .then(|| crate::plan::value_text(v))
            .flatten()
            .filter(|t| !t.trim().is_empty())
    });
    let Some(t) = value else {
        return Stated::No;
    };
    let l = t.to_lowercase();
    let has = |ws: &[&str]| ws.iter().any(|w| l.contains(w));
    if l.contains("default") {
        Stated::Tentative(t)
    } else if has(UNKNOWN) {
        Stated::No
    } else if has(TENTATIVE) {
        Stated::Tentative(t)
    } else {
        Stated::Given(t)
    }
}

/// Every value of a step beyond the five RAP keys (NOTE, LOCATION, CONTENT, ASSUMED, the
/// model's own keys), as lower-case text.
pub(super) fn step_notes(step: &Step) -> String {
    step.extra
        .values()
        .filter_map(crate::plan::value_text)
        .collect::<Vec<_>>()
        .join("; ")
        .to_lowercase()
}

/// The clauses of a text that do not only say what would happen in some case ("if it is
/// in a closed cabinet, open it first" tells no place).
pub(super) fn clauses(text: &str) -> impl Iterator<Item = &str> {
    text.split([';', '.', ',', ':', '\n'])
        .map(str::trim)
        .filter(|c| !c.is_empty() && !c.starts_with("if ") && !c.starts_with("when "))
}

/// Whether a text holds any of the words or phrases, as whole words.
pub(super) fn has_cue(text: &str, cues: &[&str]) -> bool {
    let words: Vec<&str> = text
        .split(|c: char| !c.is_alphanumeric() && c != '-')
        .filter(|w| !w.is_empty())
        .collect();
    cues.iter().any(|cue| {
        let cue: Vec<&str> = cue.split(' ').collect();
        words
            .windows(cue.len())
            .any(|w| w.iter().zip(&cue).all(|(a, b)| a == b || singular(a) == *b))
    })
}

/// Places and search words that, in a note, tell where a thing is or where to look.
pub(super) const PLACE_CUES: &[&str] = &[
    "look",
    "search",
    "cupboard",
    "cabinet",
    "drawer",
    "shelf",
    "counter",
    "countertop",
    "rack",
    "holder",
    "block",
    "basket",
    "pantry",
    "fridge",
    "refrigerator",
    "freezer",
    "sink",
    "table",
    "tray",
    "closet",
    "storage",
    "where it was found",
    "found earlier",
    "found before",
];
/// Words that give a time or an end condition.
pub(super) const TIME_CUES: &[&str] = &[
    "until",
    "minute",
    "min",
    "second",
    "sec",
    "hour",
    "briefly",
    "moment",
    "overnight",
];
/// Words that give a cut's size or shape.
pub(super) const SIZE_CUES: &[&str] = &[
    "slice",
    "strip",
    "stick",
    "cube",
    "dice",
    "cm",
    "mm",
    "inch",
    "thin",
    "thick",
    "bite-size",
    "bite",
    "half",
    "halves",
    "quarter",
    "round",
    "wedge",
    "chunk",
    "julienne",
    "fine",
    "finely",
    "coarse",
    "coarsely",
    "large",
    "small",
    "slab",
];
/// Cuts that need no size: trimming the ends, coring, peeling, halving, opening.
pub(super) const NO_SIZE_CUTS: &[&str] = &[
    "trim", "end", "ends", "tip", "stem", "top", "tail", "core", "peel", "halve", "in half", "open", "score",
    "cut off",
];
/// Words that give an amount.
pub(super) const AMOUNT_CUES: &[&str] = &[
    "pinch",
    "splash",
    "dash",
    "drizzle",
    "drop",
    "drops",
    "all",
    "whole",
    "entire",
    "contents",
    "rest",
    "remaining",
    "everything",
    "half",
    "cup of",
    "cups",
    "a cup",
    "glass of",
    "a glass",
    "spoonful",
    "teaspoon",
    "tablespoon",
    "tsp",
    "tbsp",
    "ml",
    "litre",
    "liter",
    "gram",
    "grams",
    "kg",
    "handful",
    "few",
    "little",
    "thin layer",
    "enough",
    "to cover",
    "until",
    "full",
];
/// Words that mark a pour of all there is: no amount needed.
pub(super) const WHOLE_CUES: &[&str] = &[
    "all",
    "whole",
    "entire",
    "contents",
    "everything",
    "rest",
    "remaining",
    "empty",
];
/// Destinations that take all that is poured (draining, throwing away).
pub(super) const DRAINS: &[&str] = &[
    "colander", "strainer", "sieve", "sink", "drain", "trash", "bin", "compost",
];
/// Words that, in a note, say how the hands take part in a step ("take the spatula in the
/// right hand", "push the drawer shut with the forearm"): the step is more than its
/// action, and its declared hands are taken as they are.
pub(super) const HAND_CUES: &[&str] = &[
    "hand", "hands", "grasp", "grip", "hold", "holding", "lift", "pick", "take", "keep", "release", "drop",
    "set", "lay", "put", "forearm", "wrist", "elbow", "steady", "slide", "handful", "by hand", "move the",
];
/// Words a location or a command uses to say where a thing is.
pub(super) const WHERE_CUES: &[&str] = &[
    "from", "in", "on", "under", "inside", "at", "kept", "stored", "is in", "are in",
];
/// Things worn on a hand, which leave it free to grasp.
pub(super) const WORN: &[&str] = &["mitt", "glove", "potholder"];
/// Words after which a place is beside a container, not in it ("the counter next to the
/// microwave").
pub(super) const BESIDE: &[&str] = &[
    " next to ",
    " beside ",
    " near ",
    " by the ",
    " behind ",
    " in front of ",
    " on top of ",
    " above ",
    " below ",
    " under ",
    " left of ",
    " right of ",
    " opposite ",
    " around ",
];

/// Words that name a part or a portion of a thing: "spaghetti bundle" is spaghetti.
pub(super) const PARTS: &[&str] = &[
    "bundle", "slice", "piece", "half", "portion", "bunch", "handful", "sheet", "clove", "leaf", "stalk",
    "lid", "cap", "shell", "eggshell", "wedge", "strip", "segment", "chunk", "stick", "slab", "pinch",
    "spoonful", "end", "tip", "peel", "skin", "crumb",
];
/// Parts that, once taken off, are not the thing they came from: holding the honey jar's
/// lid is not holding the jar, a banana's peel is not the peeled banana, an egg's shell
/// not the egg.
pub(super) const DETACHED: &[&str] = &[
    "lid", "cap", "cork", "shell", "eggshell", "peel", "skin", "rind", "end", "tip", "wrapper", "wrapping",
    "label", "seal",
];

/// Whether a name is a part taken off its thing (a lid, a cap, a peel).
pub(super) fn is_detached_part(name: &str) -> bool {
    detached_head(&names(name))
}

/// Whether a name's main word ([`names`]' first) is a part taken off its thing.
fn detached_head(names: &[String]) -> bool {
    names.first().is_some_and(|h| DETACHED.contains(&h.as_str()))
}

/// Whether a held thing is one of these tools by what it is: "wooden tablespoon" is a
/// spoon, "bread knife" a knife.
pub(super) fn is_tool(held: &str, tools: &[&str]) -> bool {
    tokens(held).iter().any(|t| {
        tools
            .iter()
            .any(|tool| t == tool || (t.len() > tool.len() + 2 && t.ends_with(tool)))
    })
}

/// Words that tell one of several alike things apart: "the first orange", "book 2",
/// "egg (2nd of 2)".
const ORDINALS: &[&str] = &[
    "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth", "1st",
    "2nd", "3rd", "4th", "5th", "6th", "7th", "8th", "9th", "10th",
];

/// Which one of several alike things a name says it is, when it says: an ordinal word
/// ("second", "2nd"), or a number standing alone ("toast slice 1"; in "1st of 3" the 3
/// is a count).
fn ordinal(text: &str) -> Option<usize> {
    let lower = text.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect();
    words.iter().enumerate().find_map(|(i, w)| {
        if let Some(p) = ORDINALS.iter().position(|o| o == w) {
            // first..tenth, then 1st..10th: the same ten.
            return Some(p % 10 + 1);
        }
        let counted = i > 0 && words[i - 1] == "of";
        w.parse().ok().filter(|_| !counted)
    })
}

/// Whether two names are told apart by identity, however many words they share: they
/// say they are different ones of alike things ("first orange", "second orange"), or
/// one is a part taken off the other ("honey jar lid", "honey jar"; "banana peel",
/// "peeled banana").
pub(super) fn distinct(a: &str, b: &str) -> bool {
    if let (Some(x), Some(y)) = (ordinal(a), ordinal(b))
        && x != y
    {
        return true;
    }
    // A part taken off against the whole it came from; a portion ("orange half") may
    // become what is left of it ("squeezed orange peel").
    let (na, nb) = (names(a), names(b));
    let whole = |n: &[String]| n.first().is_some_and(|h| !PARTS.contains(&h.as_str()));
    (detached_head(&na) && whole(&nb)) || (detached_head(&nb) && whole(&na))
}

/// Words that name what holds a thing: "egg carton" holds eggs, "salt shaker" salt.
pub(super) const HOLDERS: &[&str] = &[
    "package",
    "packet",
    "pack",
    "box",
    "carton",
    "bag",
    "bottle",
    "jar",
    "can",
    "container",
    "tin",
    "shaker",
    "block",
    "tub",
    "tube",
    "jug",
    "pot",
    "bowl",
    "plate",
    "cup",
    "glass",
    "mug",
    "pan",
];
/// Words that say a thing was made or changed by the plan.
pub(super) const MADE: &[&str] = &[
    "cooked",
    "beaten",
    "boiled",
    "toasted",
    "cut",
    "sliced",
    "chopped",
    "diced",
    "peeled",
    "mixed",
    "scrambled",
    "fried",
    "washed",
    "drained",
    "filled",
    "whisked",
    "melted",
    "mashed",
    "cracked",
    "brewed",
    "steeped",
    "heated",
    "warm",
    "hot",
    "cooled",
    "rinsed",
    "dried",
    "grated",
    "trimmed",
];

pub(super) const STOP: &[&str] = &[
    "the",
    "a",
    "an",
    "of",
    "with",
    "some",
    "one",
    "two",
    "three",
    "any",
    "its",
    "his",
    "her",
    "their",
    "my",
    "your",
    "this",
    "that",
    "these",
    "those",
    "and",
    "or",
    "to",
    "in",
    "on",
    "at",
    "from",
    "into",
    "onto",
    "for",
    "by",
    "left",
    "right",
    "edge",
    "handle",
    "piece",
    "pieces",
    "side",
    "s",
    "st",
    "nd",
    "rd",
    "th",
    "first",
    "second",
    "third",
    "fourth",
    "other",
    "next",
    "last",
    "each",
    "every",
    "both",
    "remaining",
];

/// A name without what only tells one instance or one hand apart: what is in
/// parentheses ("egg (1st of 2)", "frying pan (left hand)", "whisk (or fork)").
pub(super) fn base_name(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut depth = 0usize;
    for c in text.chars() {
        match c {
            '(' | '[' => depth += 1,
            ')' | ']' => depth = depth.saturating_sub(1),
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out
}

/// The content words of a name, singular and lower case, without what is in parentheses.
pub(super) fn tokens(text: &str) -> Vec<String> {
    base_name(text)
        .to_lowercase()
        .split(|c: char| !c.is_alphabetic())
        .filter(|w| !w.is_empty() && !STOP.contains(w))
        .map(singular)
        .collect()
}

/// The words that name the things a name is about, the main one first: the last word of
/// each part ("frying pan" → pan), and what a part or a holder is of ("egg carton" →
/// carton, egg; "spaghetti bundle" → bundle, spaghetti; "pot of water" → pot, water;
/// "toast slice 1" → slice, toast).
pub fn names(text: &str) -> Vec<String> {
    let base = base_name(text).to_lowercase();
    let mut out: Vec<String> = Vec::new();
    let splitters = [
        " with ",
        " of ",
        " from ",
        " in ",
        " on ",
        " containing ",
        " full of ",
        ",",
        " and ",
        " or ",
        " into ",
        " onto ",
    ];
    let mut parts = vec![base.as_str()];
    for s in splitters {
        parts = parts.iter().flat_map(|p| p.split(s)).collect();
    }
    for part in parts {
        let words = tokens(part);
        let Some(head) = words.last() else { continue };
        if !out.contains(head) {
            out.push(head.clone());
        }
        if (PARTS.contains(&head.as_str()) || HOLDERS.contains(&head.as_str())) && words.len() > 1 {
            let of = &words[words.len() - 2];
            if !out.contains(of) {
                out.push(of.clone());
            }
        }
    }
    out
}

/// The main thing of a name's [`names`]: what a part is of ("carrot" of "carrot 1
/// strips"), else the first.
pub(super) fn main_thing(names: &[String]) -> Option<&String> {
    match names {
        [head, of, ..] if PARTS.contains(&head.as_str()) && !DETACHED.contains(&head.as_str()) => Some(of),
        [head, ..] => Some(head),
        [] => None,
    }
}

/// Whether two names are about the same thing, counting parts, holders and what a step
/// made of it ("carrot strips" of the "peeled carrot", "empty bowl" of the "bowl with
/// beaten eggs"): the main thing of one is among the things the other names.
pub(super) fn related(a: &str, b: &str) -> bool {
    if distinct(a, b) {
        return false;
    }
    if same_thing(a, b) {
        return true;
    }
    let (na, nb) = (names(a), names(b));
    main_thing(&na).is_some_and(|h| nb.contains(h)) || main_thing(&nb).is_some_and(|h| na.contains(h))
}

/// Whether a question is about the same thing a finding is: it names the object, and asks
/// for the missing aspect (where, how much, how long, what size).
pub fn same_subject(question: &str, object: &str, rule: Rule) -> bool {
    let aspect_ok = match rule.aspect() {
        Aspect::Other => true,
        a => question_aspects(question).contains(&a),
    };
    let q_words = tokens(question);
    aspect_ok && names(object).iter().any(|w| q_words.contains(w))
}

/// The aspects a question asks about ("Where are the eggs, and how many?" asks where and
/// how many); a question that asks none of them asks something [`Aspect::Other`].
pub fn question_aspects(question: &str) -> Vec<Aspect> {
    let q = question.to_lowercase();
    let has = |ws: &[&str]| ws.iter().any(|w| q.contains(w));
    let mut out = Vec::new();
    if has(&["where", "location", "kept", "stored", "find "]) {
        let goes = q.split(|c: char| !c.is_alphabetic()).any(|w| {
            [
                "put", "place", "leave", "serve", "bring", "deliver", "go", "set", "end",
            ]
            .contains(&w)
        });
        out.push(if goes { Aspect::Destination } else { Aspect::Place });
    }
    if has(&[
        "how much",
        "how many",
        "amount",
        "quantity",
        "number of",
        "portion",
    ]) {
        out.push(Aspect::Amount);
    }
    if has(&[
        "how long", "time", "minute", "second", "until", "doneness", "done",
    ]) {
        out.push(Aspect::Time);
    }
    if has(&[
        "size",
        "thick",
        "how small",
        "how big",
        "how large",
        "how should i cut",
        "cut them",
        "slices",
        "cubes",
        "strips",
        "shape",
    ]) {
        out.push(Aspect::Size);
    }
    if out.is_empty() {
        out.push(Aspect::Other);
    }
    out
}

/// A word in its singular form (eggs → egg, dishes → dish, berries → berry, halves →
/// half).
pub fn singular(w: &str) -> String {
    const IRREGULAR: &[(&str, &str)] = &[
        ("halves", "half"),
        ("knives", "knife"),
        ("shelves", "shelf"),
        ("leaves", "leaf"),
        ("loaves", "loaf"),
    ];
    if let Some((_, s)) = IRREGULAR.iter().find(|(p, _)| *p == w) {
        return (*s).to_string();
    }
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
pub(super) fn same_tokens(a: &[String], b: &[String]) -> bool {
    !a.is_empty() && !b.is_empty() && (a.iter().all(|w| b.contains(w)) || b.iter().all(|w| a.contains(w)))
}

/// Whether `text` mentions the thing `name` names (all its words appear): "blue Monster
/// energy drink can" mentions the "energy drink can".
pub(super) fn mentions(text: &str, name: &str) -> bool {
    let t = tokens(text);
    let n = tokens(name);
    !n.is_empty() && n.iter().all(|w| t.contains(w))
}

/// Whether a clause of the command names the thing together with where it is ("take the
/// cup from the shelf"); "Make scrambled egg." names the egg but not its place, and "leave
/// the bowl on the counter" only where it goes ("from" always says where it is).
pub(super) fn command_places(command: &str, object: &str) -> bool {
    const GOES: &[&str] = &[
        "put", "leave", "place", "set", "bring", "serve", "give", "lay", "into", "onto", "hand", "carry",
    ];
    let l = command.to_lowercase();
    l.split(['.', ';', ','])
        .flat_map(|c| c.split(" then "))
        .flat_map(|c| c.split(" and "))
        .any(|c| {
            mentions(c, object) && (has_cue(c, &["from"]) || (has_cue(c, WHERE_CUES) && !has_cue(c, GOES)))
        })
}
