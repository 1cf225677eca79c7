//! The engine: follows a plan step by step through the simulated world, calls each
//! rule's check at its phase, and turns what they find into findings at the level the
//! profile sets; then the profile's own rules.

use super::checks::{CHECKS, Check};
use super::things::{StepText, Tagger, action_is, contains_any, has_word, heat_place, step_text, words};
use super::types::{BOOK, CustomRule, Level, Rule, SafetyConfig, SafetyFinding, Tag};
use super::world::{Ctx, Phase, World};
use crate::check::same_thing;
use crate::plan::Plan;

/// What the rules find, kept once per rule and step, and once per rule and thing for
/// the heating rules (put into the oven, then baked, is one hazard).
struct Findings<'a> {
    cfg: &'a SafetyConfig,
    out: Vec<SafetyFinding>,
    hazards: Vec<(&'static str, String)>,
}

impl Findings<'_> {
    fn push(&mut self, rule: &Rule, step: usize, what: String) {
        if self.cfg.off.contains(&rule.id) {
            return;
        }
        let level = self.cfg.level_of(&rule.id, rule.level);
        if !self.out.iter().any(|f| f.rule == rule.id && f.step == step) {
            self.out.push(SafetyFinding {
                rule: rule.id.clone(),
                level,
                step,
                message: format!("step {step}: {what}: {}.", rule.why),
                layer: None,
            });
        }
    }

    /// Whether this hazard of this thing was found before; records it if not.
    fn once(&mut self, rule: &'static str, thing: &str) -> bool {
        if self.hazards.iter().any(|(r, t)| *r == rule && t == thing) {
            return false;
        }
        self.hazards.push((rule, thing.to_string()));
        true
    }
}

/// The checks with their rules, found once.
static CHECKED: std::sync::LazyLock<Vec<(Phase, &'static str, &'static Rule, Check)>> =
    std::sync::LazyLock::new(|| {
        CHECKS
            .iter()
            .filter_map(|&(p, id, check)| Some((p, id, BOOK.rule.iter().find(|r| r.id == id)?, check)))
            .collect()
    });

/// A step's facts that every phase needs.
struct StepFacts<'a> {
    n: usize,
    t: &'a StepText,
    all: String,
    place: Option<String>,
    putting: bool,
    heating: bool,
}

/// Runs the checks of one phase on a step (for each of `things`, or once).
fn run_phase(
    phase: Phase,
    s: &StepFacts,
    world: &World,
    tagger: &Tagger,
    cfg: &SafetyConfig,
    found: &mut Findings,
    thing: &str,
) {
    for &(p, id, rule, check) in CHECKED.iter().filter(|(p, ..)| *p == phase) {
        let ctx = Ctx {
            t: s.t,
            all: &s.all,
            place: s.place.as_deref().unwrap_or_default(),
            putting: s.putting,
            world,
            tagger,
            rule,
            household: &cfg.household,
        };
        let Some(what) = check(&ctx, thing) else {
            continue;
        };
        let per_thing = matches!(p, Phase::Put | Phase::Heated);
        if !per_thing || found.once(id, thing) {
            found.push(rule, s.n, what);
        }
    }
}

/// Runs the safety rules on a plan.
pub(super) fn safety_check(plan: &Plan, cfg: &SafetyConfig) -> Vec<SafetyFinding> {
    let tagger = Tagger::new(&cfg.attribute);
    let w = |name: &str| BOOK.list(name);
    let mut found = Findings {
        cfg,
        out: Vec::new(),
        hazards: Vec::new(),
    };
    let mut world = World::default();
    let steps: Vec<StepText> = plan.steps.iter().map(step_text).collect();
    for (i, t) in steps.iter().enumerate() {
        // "MICROWAVE the sandwich": the action names the place.
        let place = heat_place(&tagger, t).or_else(|| {
            words(&t.action)
                .into_iter()
                .find(|w| tagger.is(w, Tag::HeatSource))
                .or_else(|| action_is(&t.action, w("baking")).then(|| "oven".to_string()))
        });
        let s = StepFacts {
            n: i + 1,
            t,
            all: format!("{} {} {}", t.action, t.object, t.rest),
            putting: action_is(&t.action, w("putting")),
            heating: action_is(&t.action, w("heating")),
            place,
        };
        step(&s, &mut world, &tagger, cfg, &mut found);
    }
    let on = std::mem::take(&mut world.on);
    let end = StepText {
        action: String::new(),
        object: String::new(),
        rest: String::new(),
    };
    for (device, n) in on {
        let s = StepFacts {
            n,
            t: &end,
            all: String::new(),
            place: None,
            putting: false,
            heating: false,
        };
        run_phase(Phase::End, &s, &world, &tagger, cfg, &mut found, &device);
    }
    let mut out = found.out;
    for r in cfg.rule.iter().filter(|r| !cfg.off.contains(&r.id)) {
        custom(r, &steps, &tagger, cfg, &mut out);
    }
    out.sort_by_key(|f| (f.step, std::cmp::Reverse(f.level)));
    out
}

/// One step: the world follows it, each phase's checks read it.
fn step(s: &StepFacts, world: &mut World, tagger: &Tagger, cfg: &SafetyConfig, found: &mut Findings) {
    let (t, w) = (s.t, |name: &str| BOOK.list(name));
    // Things put into a heating place (what the hand holds when the step names the place).
    if s.putting
        && let Some(p) = &s.place
    {
        let thing = if t.object.is_empty() || tagger.is(&t.object, Tag::HeatSource) {
            world.held.last().cloned().unwrap_or_default()
        } else {
            t.object.clone()
        };
        if !thing.is_empty() {
            world.inside.push((thing.clone(), p.clone()));
            run_phase(Phase::Put, s, world, tagger, cfg, found, &thing);
        }
    }
    if action_is(&t.action, w("opening")) {
        world.opened.push(t.object.clone());
    }
    // Heating: what is inside the place heated, and the object.
    if s.heating
        && let Some(p) = &s.place
    {
        let mut things: Vec<String> = world
            .inside
            .iter()
            .filter(|(_, q)| q == p)
            .map(|(x, _)| x.clone())
            .collect();
        if !t.object.is_empty() && !tagger.is(&t.object, Tag::HeatSource) {
            things.push(t.object.clone());
        }
        for thing in &things {
            run_phase(Phase::Heated, s, world, tagger, cfg, found, thing);
            world.cooked.push(thing.clone());
        }
    }
    switch(s, world, tagger);
    run_phase(Phase::Step, s, world, tagger, cfg, found, "");
    if action_is(&t.action, w("cutting")) && tagger.is(&t.object, Tag::Raw) {
        world.raw_board = Some(s.n);
    }
    if action_is(&t.action, w("washing")) {
        world.raw_board = None;
    }
    // Left to cool: no longer hot.
    if contains_any(&s.all, w("cooling")) {
        world
            .cooked
            .retain(|c| !same_thing(c, &t.object) && !s.all.contains(c.as_str()));
    }
    run_phase(Phase::Cooled, s, world, tagger, cfg, found, "");
    // Holding: the last thing grasped.
    if action_is(&t.action, w("holding")) && !t.object.is_empty() {
        world.held.push(t.object.clone());
    }
}

/// What a step switches on or off (a switch that names no device switches off the last
/// one switched on).
fn switch(s: &StepFacts, world: &mut World, tagger: &Tagger) {
    let (t, w) = (s.t, |name: &str| BOOK.list(name));
    let device = || {
        words(&format!("{} {}", t.object, t.rest))
            .into_iter()
            .find(|d| tagger.is(d, Tag::HeatSource) || tagger.is(d, Tag::Electric) || w("taps").contains(d))
    };
    let set = action_is(&t.action, w("switch_set"));
    let switch_on =
        action_is(&t.action, w("switch_on")) || (set && contains_any(&s.all, w("switch_on_parts")));
    let switch_off =
        action_is(&t.action, w("switch_off")) || (set && contains_any(&s.all, w("switch_off_parts")));
    if switch_off {
        if let Some(d) = device() {
            world.on.retain(|(x, _)| *x != d);
        } else {
            world.on.pop();
        }
    } else if switch_on
        && let Some(d) = device()
        && !w("self_stopping").contains(&d)
        // Left on, only heat and running water are a hazard (not a lamp, a phone, a TV).
        && (tagger.is(&d, Tag::HeatSource) || w("taps").contains(&d))
    {
        world.on.push((d, s.n));
    }
}

/// A profile's own rule on every step.
fn custom(
    r: &CustomRule,
    steps: &[StepText],
    tagger: &Tagger,
    cfg: &SafetyConfig,
    out: &mut Vec<SafetyFinding>,
) {
    for (i, t) in steps.iter().enumerate() {
        let object_ok = r.object.is_empty()
            || r.object.iter().any(|o| {
                serde_json::from_value::<Tag>(serde_json::Value::String(o.clone()))
                    .is_ok_and(|tag| tagger.is(&t.object, tag))
                    || has_word(&words(&t.object), &o.to_lowercase())
            });
        let action_ok = r.action.is_empty() || action_is(&t.action, &r.action);
        let place_ok = r.place.is_empty()
            || r.place
                .iter()
                .any(|p| has_word(&words(&t.rest), &p.to_lowercase()));
        if object_ok && action_ok && place_ok {
            let level: Level = cfg.level_of(&r.id, r.level);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The data files parse, every rule has a check and every check names a rule: a
    /// rule added to `rules.toml` without its check (or a check whose id is misspelt)
    /// would never fire.
    #[test]
    fn every_rule_has_a_check_and_every_check_a_rule() {
        let ids: Vec<&str> = BOOK.rule.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(ids.len(), 13, "{ids:?}");
        for id in &ids {
            assert!(CHECKS.iter().any(|(_, c, _)| c == id), "{id} has no check");
        }
        for (_, id, _) in CHECKS {
            assert!(ids.contains(id), "the check of {id} has no rule");
        }
        assert!(crate::safety::types::DEFAULTS.len() >= 10);
        for name in ["putting", "heating", "heat_places", "switch_on_parts", "cooling"] {
            assert!(!BOOK.list(name).is_empty(), "{name}");
        }
    }
}
