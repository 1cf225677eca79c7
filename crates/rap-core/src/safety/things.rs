//! How the safety rules read a plan's words: what a thing is (its tags, from the
//! attributes), what a step's action says it does, and where a step puts things.

use super::types::{Attribute, BOOK, DEFAULTS, Tag};
use crate::plan::Step;
use std::cell::RefCell;
use std::collections::HashMap;

/// Lowercase words of a text, split at anything but letters, digits and `'`.
pub(super) fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(str::to_string)
        .collect()
}

/// Whether the words hold `w`, or its plural.
pub(super) fn has_word(ws: &[String], w: &str) -> bool {
    ws.iter()
        .any(|x| x == w || x.strip_suffix('s') == Some(w) || x.strip_suffix("es") == Some(w))
}

/// Whether the words hold any of `list` (or a plural).
pub(super) fn has_any(ws: &[String], list: &[String]) -> bool {
    list.iter().any(|w| has_word(ws, w))
}

/// Whether the text holds any of `list` as a part of it (not only as whole words).
pub(super) fn contains_any(text: &str, list: &[String]) -> bool {
    list.iter().any(|w| text.contains(w.as_str()))
}

/// Reads what things are.
pub(super) struct Tagger<'a> {
    extra: &'a [Attribute],
    /// Tags already read, by name: a plan names the same things again and again.
    seen: RefCell<HashMap<String, Vec<Tag>>>,
}

impl<'a> Tagger<'a> {
    /// The default attributes, then the profile's.
    pub(super) fn new(extra: &'a [Attribute]) -> Self {
        Tagger {
            extra,
            seen: RefCell::default(),
        }
    }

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
        for a in DEFAULTS.iter().chain(self.extra) {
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

    /// Whether the thing of this name has the tag.
    pub(super) fn is(&self, name: &str, tag: Tag) -> bool {
        self.tags(name).contains(&tag)
    }
}

/// A step's words: its action, its object, and the rest of its values (where it goes,
/// the notes).
pub(super) struct StepText {
    /// The action, lowercase, `_` and `-` read as spaces.
    pub action: String,
    /// The object, lowercase.
    pub object: String,
    /// Every other value, lowercase, joined.
    pub rest: String,
}

/// Reads a step's words.
pub(super) fn step_text(step: &Step) -> StepText {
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
        let (stand, heat) = (BOOK.list("stand_words"), BOOK.list("heat_places"));
        let bare = words(p).iter().all(|w| stand.contains(w) || heat.contains(w));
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

/// Whether the action says the step does one of `any` (words or phrases of it).
pub(super) fn action_is(action: &str, any: &[String]) -> bool {
    let ws = words(action);
    any.iter().any(|a| {
        let aw = words(a);
        ws.windows(aw.len().max(1)).any(|w| w == aw.as_slice())
    })
}

/// The heating place a step names (its object, or where it puts things), if any.
/// "The counter next to the stove" is not on the stove, nor "away from the oven" in it.
pub(super) fn heat_place(tagger: &Tagger, t: &StepText) -> Option<String> {
    let (beside, filler) = (BOOK.list("beside"), BOOK.list("filler"));
    for source in [&t.rest, &t.object] {
        let ws = words(source);
        for (i, w) in ws.iter().enumerate() {
            let before: Vec<&String> = ws[i.saturating_sub(3)..i]
                .iter()
                .filter(|x| !filler.contains(x))
                .collect();
            if tagger.is(w, Tag::HeatSource) && !before.iter().any(|b| beside.contains(b)) {
                return Some(w.clone());
            }
        }
    }
    None
}
