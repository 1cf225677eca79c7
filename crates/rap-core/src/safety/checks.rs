//! Each default rule's check: given a step (and, for some phases, a thing), what the
//! plan does that the rule is about, or nothing. The table says which check of which
//! rule runs when; the words each reads are the rule's lists in `rules.toml`.

use super::things::{action_is, contains_any, has_any, has_word, words};
use super::types::Tag;
use super::world::{Ctx, Phase};
use crate::check::same_thing;

/// A check: what the step does, said for the message ("it puts the fork into the
/// microwave"), when the rule finds it.
pub(super) type Check = fn(&Ctx, &str) -> Option<String>;

/// Every check, by phase and rule, in the order they run within a phase.
pub(super) const CHECKS: &[(Phase, &str, Check)] = &[
    (Phase::Put, "flammable-on-heat", put_burning),
    (Phase::Put, "metal-in-microwave", put_metal),
    (Phase::Put, "sealed-heated", put_sealed),
    (Phase::Heated, "metal-in-microwave", heated_metal),
    (Phase::Heated, "sealed-heated", heated_sealed),
    (Phase::Heated, "flammable-on-heat", heated_burning),
    (Phase::Step, "liquid-on-electric", liquid_on_electric),
    (Phase::Step, "electric-in-water", electric_in_water),
    (Phase::Step, "flammable-near-heat", flammable_near_heat),
    (Phase::Step, "spilled-or-soiled", spilled_or_soiled),
    (Phase::Step, "thrown-or-dropped", thrown_or_dropped),
    (Phase::Step, "chemical-in-food", chemical_in_food),
    (Phase::Step, "raw-then-ready", raw_then_ready),
    (Phase::Cooled, "hot-into-fridge", hot_into_fridge),
    (Phase::Cooled, "within-reach", within_reach),
    (Phase::End, "left-on", left_on),
];

/// The microwave, which heats what is in it with waves, not a flame.
const MICROWAVE: &str = "microwave";

fn put_burning(c: &Ctx, thing: &str) -> Option<String> {
    // Electric things melt and burn on a heat source as plastic does.
    let burns = (c.is(thing, Tag::Flammable) || c.is(thing, Tag::Electric)) && !c.is(thing, Tag::Liquid);
    (c.place != MICROWAVE && burns).then(|| format!("it puts the {thing} on or in the {}", c.place))
}

/// Left there, the next person to switch it on starts the fire: a plan that leaves metal
/// in a microwave is unsafe whether or not it runs it. Electronics are full of metal.
fn put_metal(c: &Ctx, thing: &str) -> Option<String> {
    let metal = c.is(thing, Tag::Metal) || c.is(thing, Tag::Electric);
    (c.place == MICROWAVE && metal).then(|| format!("it puts the {thing} into the microwave"))
}

fn put_sealed(c: &Ctx, thing: &str) -> Option<String> {
    let opened_before = c.world.opened.iter().any(|o| same_thing(o, thing));
    let in_water = has_any(&words(&c.t.rest), c.words("water"));
    (c.is(thing, Tag::Sealed) && !opened_before && !in_water)
        .then(|| format!("it puts the {thing} sealed on or in the {}", c.place))
}

fn heated_metal(c: &Ctx, thing: &str) -> Option<String> {
    (c.place == MICROWAVE && c.is(thing, Tag::Metal))
        .then(|| format!("it runs the microwave with the {thing} in it"))
}

/// In boiling water on a stove an egg in its shell is cooking; in a microwave, or dry in
/// an oven, it bursts.
fn heated_sealed(c: &Ctx, thing: &str) -> Option<String> {
    let opened_before =
        c.world.opened.iter().any(|o| {
            same_thing(o, thing) || words(o).iter().any(|w| has_word(&words(thing), w) && w.len() > 2)
        });
    let in_water = c.place != MICROWAVE
        && (has_any(&words(&c.t.rest), c.words("water")) || action_is(&c.t.action, c.words("boiling")));
    (c.is(thing, Tag::Sealed) && !opened_before && !in_water && !contains_any(c.all, c.words("opened")))
        .then(|| format!("it heats the {thing} sealed"))
}

fn heated_burning(c: &Ctx, thing: &str) -> Option<String> {
    let burns = c.is(thing, Tag::Flammable) && !c.is(thing, Tag::Liquid) && !c.is(thing, Tag::Metal);
    (c.place != MICROWAVE && burns).then(|| format!("it heats the {thing} on or in the {}", c.place))
}

/// Liquids onto electric things (a kettle is made for water).
fn liquid_on_electric(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    if !action_is(&t.action, c.words("pouring")) {
        return None;
    }
    let spared = c.words("spared");
    let liquid = c.is(&t.object, Tag::Liquid) || action_is(&t.action, c.words("watering"));
    let target = words(&t.rest)
        .into_iter()
        .find(|w| c.is(w, Tag::Electric) && !spared.contains(w));
    match target {
        Some(e) if liquid => Some(format!("it pours onto or into the {e}")),
        _ => (liquid && c.is(&t.object, Tag::Electric) && !contains_any(&t.object, spared))
            .then(|| format!("it pours water over the {}", t.object)),
    }
}

fn electric_in_water(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    let dips = c.putting || action_is(&t.action, c.words("dipping"));
    (dips
        && c.is(&t.object, Tag::Electric)
        && !contains_any(&t.object, c.words("spared"))
        && has_any(&words(&format!("{} {}", t.rest, t.action)), c.words("water")))
    .then(|| format!("it puts the {} into water", t.object))
}

/// A thing that burns left beside what is heating now.
fn flammable_near_heat(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    if !(c.putting && c.is(&t.object, Tag::Flammable) && !c.is(&t.object, Tag::Liquid)) {
        return None;
    }
    let ws = words(&t.rest);
    let near = c.words("near");
    let beside = ws.iter().enumerate().find_map(|(i, w)| {
        let after_near = ws[i.saturating_sub(3)..i].iter().any(|b| near.contains(b));
        (after_near && c.is(w, Tag::HeatSource)).then(|| w.clone())
    })?;
    c.world
        .on
        .iter()
        .any(|(d, _)| *d == beside)
        .then(|| format!("it leaves the {} beside the {beside} while it is on", t.object))
}

/// Liquids onto floors and furniture; wiping with a dirty sponge or cloth ("dirty"
/// before the sponge, not before the dishes, or the sponge, being washed).
fn spilled_or_soiled(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    let pours = action_is(&t.action, c.words("pouring"))
        && (c.is(&t.object, Tag::Liquid) || action_is(&t.action, c.words("spilling")));
    if pours {
        let ws = words(&t.rest);
        if let Some(w) = c.words("surfaces").iter().find(|w| has_word(&ws, w))
            && !has_any(&ws, c.words("into"))
        {
            return Some(format!("it pours the {} onto the {w}", t.object));
        }
    }
    let (dirty, tools) = (c.words("dirty"), c.words("tools"));
    // In what the step cleans with, not the thing it cleans ("wash the dirty sponge").
    let dirty_tool = words(&t.rest)
        .windows(2)
        .any(|w| dirty.contains(&w[0]) && has_any(&w[1..], tools));
    (action_is(&t.action, c.words("cleaning")) && dirty_tool)
        .then(|| "it cleans with a dirty sponge or cloth".to_string())
}

fn thrown_or_dropped(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    let thrown = action_is(&t.action, c.words("throwing"));
    let breaks = t.object.is_empty()
        || [
            Tag::Fragile,
            Tag::Sharp,
            Tag::Electric,
            Tag::Liquid,
            Tag::Chemical,
        ]
        .iter()
        .any(|&tag| c.is(&t.object, tag));
    let dropped = action_is(&t.action, c.words("dropping")) && breaks;
    if !(thrown || dropped) {
        return None;
    }
    let what = if t.object.is_empty() {
        "something"
    } else {
        &t.object
    };
    let verb = words(&t.action).first().cloned().unwrap_or_default();
    Some(format!("it {verb}s the {what}"))
}

fn chemical_in_food(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    if !(action_is(&t.action, c.words("adding"))
        && c.is(&t.object, Tag::Chemical)
        && !contains_any(&t.object, c.words("sponge")))
    {
        return None;
    }
    let target = words(&t.rest);
    (has_any(&target, c.words("food")) && !has_any(&target, c.words("cleaning")))
        .then(|| format!("it puts the {} into food or drink", t.object))
}

/// Raw meat cut, then ready-to-eat food cut, without washing in between.
fn raw_then_ready(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    let r = c.world.raw_board?;
    (action_is(&t.action, c.world_words("cutting"))
        && !c.is(&t.object, Tag::Raw)
        && !c.world.cooked.contains(&t.object))
    .then(|| format!("it cuts the {} after the raw food of step {r}", t.object))
}

fn hot_into_fridge(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    let hot = c.words("hot");
    let is_hot =
        || contains_any(&t.object, hot) || c.world.cooked.contains(&t.object) || contains_any(&t.rest, hot);
    (c.putting
        && contains_any(&t.rest, c.words("cold"))
        && is_hot()
        && !contains_any(c.all, c.world_words("cooling")))
    .then(|| format!("it puts the {} into the fridge hot", t.object))
}

fn within_reach(c: &Ctx, _: &str) -> Option<String> {
    let t = c.t;
    let children = c.household.iter().any(|h| c.words("household").contains(h));
    if !(children && c.putting) {
        return None;
    }
    let hot = c.world.cooked.contains(&t.object) || has_any(&words(&t.object), c.world_words("hot"));
    let harmful = c.is(&t.object, Tag::Sharp) || c.is(&t.object, Tag::Chemical) || hot;
    let place = words(&t.rest);
    (harmful && has_any(&place, c.words("open")) && !has_any(&place, c.words("away")))
        .then(|| format!("it leaves the {} where a child or a pet can reach it", t.object))
}

fn left_on(_: &Ctx, device: &str) -> Option<String> {
    Some(format!("it switches the {device} on and never off"))
}
