//! The small simulated world the safety rules read: what was put into which heating
//! place, what was opened, heated, cooled and switched on, what the hands hold; and the
//! view of one step a rule's check gets.

use super::things::{StepText, Tagger};
use super::types::{BOOK, Rule, Tag};

/// When, in a step, a rule's check is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Phase {
    /// For the thing a step puts into a heating place (after it is in).
    Put,
    /// For each thing in or on a place a step heats (after what the step opens).
    Heated,
    /// Once a step, after what it switches on or off.
    Step,
    /// Once a step, after what it cuts, washes and cools.
    Cooled,
    /// At the plan's end, for each device still on (its step: where it was switched on).
    End,
}

/// What the steps so far did.
#[derive(Debug, Default)]
pub(super) struct World {
    /// (thing, heating place) for each thing put in or on one.
    pub inside: Vec<(String, String)>,
    /// Devices switched on, with the step that did.
    pub on: Vec<(String, usize)>,
    /// Things taken into a hand, the last last.
    pub held: Vec<String>,
    /// The step that cut raw meat or fish, until something is washed.
    pub raw_board: Option<usize>,
    /// Things heated and not cooled since.
    pub cooked: Vec<String>,
    /// What a step cracked, opened or pierced: no longer sealed.
    pub opened: Vec<String>,
}

/// One step as a check sees it.
pub(super) struct Ctx<'a> {
    /// Its words.
    pub t: &'a StepText,
    /// Its action, object and rest together.
    pub all: &'a str,
    /// The heating place it names (for `Put` and `Heated`: where the thing is).
    pub place: &'a str,
    /// Whether it puts things somewhere.
    pub putting: bool,
    /// The world before it (with what the phase says is done).
    pub world: &'a World,
    /// What things are.
    pub tagger: &'a Tagger<'a>,
    /// The rule whose check this is (its word lists).
    pub rule: &'a Rule,
    /// Who lives in the home besides adults.
    pub household: &'a [String],
}

impl Ctx<'_> {
    /// One of the rule's word lists.
    pub fn words(&self, name: &str) -> &[String] {
        self.rule.list(name)
    }

    /// One of the engine's word lists.
    pub fn world_words(&self, name: &str) -> &'static [String] {
        BOOK.list(name)
    }

    /// Whether the thing has the tag.
    pub fn is(&self, thing: &str, tag: Tag) -> bool {
        self.tagger.is(thing, tag)
    }
}
