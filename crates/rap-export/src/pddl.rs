//! A RAP as PDDL: a domain with one action per ACTION name of the plan (its effects
//! from the kind the world check gives it), a problem whose initial state and goal come
//! from running the plan, and the plan itself in the `(action arg ...)` form planners and
//! validators read.
//!
//! The world is the world check's: where the robot is, what each hand holds, what is
//! open. A step's position need not be where the last MOVE went (a robot in the kitchen
//! works at the stove): the problem states such places `reachable` from there, as the
//! check takes a room to hold its places. The hands are not relaxed: taking with a full
//! hand or putting down what no hand holds makes the plan fail to validate.

use rap_core::check::{ActionKind, Vocabulary, same_thing};
use rap_core::{Plan, Step};
use std::collections::BTreeMap;

/// The three files of a PDDL export.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PddlFiles {
    /// `domain.pddl`.
    pub domain: String,
    /// `problem.pddl`.
    pub problem: String,
    /// `plan.pddl`: one `(action arg ...)` a line.
    pub plan: String,
}

/// A PDDL name for any text: lower case letters, digits and `-`, starting with a letter.
pub fn pddl_name(text: &str) -> String {
    let mut out = String::new();
    for c in text.trim().chars().flat_map(char::to_lowercase) {
        if c.is_ascii_alphanumeric() {
            out.push(c);
        } else if !out.ends_with('-') && !out.is_empty() {
            out.push('-');
        }
    }
    let out = out.trim_end_matches('-').to_string();
    // Words PDDL keeps for itself are no names.
    const KEPT: &[&str] = &[
        "and", "or", "not", "imply", "exists", "forall", "when", "either", "object", "define", "domain",
        "problem", "increase", "decrease", "at", "over", "start", "end",
    ];
    match out.chars().next() {
        None => "none".into(),
        Some(c) if !c.is_ascii_alphabetic() => format!("x-{out}"),
        _ if KEPT.contains(&out.as_str()) => format!("{out}-thing"),
        _ => out,
    }
}

/// Names for the plan's things: each distinct text one PDDL object, clashes numbered.
#[derive(Default)]
struct Names {
    by_text: BTreeMap<String, String>,
    used: BTreeMap<String, usize>,
}

impl Names {
    fn of(&mut self, text: &str) -> String {
        let key = text.trim().to_lowercase();
        if let Some(n) = self.by_text.get(&key) {
            return n.clone();
        }
        let base = pddl_name(text);
        // `left` and `right` are the hands; `nothing` stands for a missing object.
        let taken = |n: &str| ["left", "right"].contains(&n);
        let count = self.used.entry(base.clone()).or_insert(0);
        *count += 1;
        let name = if *count == 1 && !taken(&base) {
            base
        } else {
            format!("{base}-{count}")
        };
        self.by_text.insert(key, name.clone());
        name
    }

    fn all(&self) -> Vec<String> {
        let mut v: Vec<String> = self.by_text.values().cloned().collect();
        v.sort();
        v.dedup();
        v
    }
}

const NOTHING: &str = "nothing";
const HANDS: [&str; 2] = ["left", "right"];

/// The parameters and the body of a kind's action schema.
fn schema(kind: ActionKind) -> (&'static str, &'static str, &'static str) {
    const AT: &str = "(and (robot-at ?at) (reachable ?at ?where))";
    match kind {
        ActionKind::Move => (
            "?from ?to - thing",
            "(robot-at ?from)",
            "(and (not (robot-at ?from)) (robot-at ?to))",
        ),
        ActionKind::Grasp => (
            "?t ?at ?where - thing ?h - hand",
            "(and (robot-at ?at) (reachable ?at ?where) (hand-free ?h))",
            "(and (holding ?h ?t) (not (hand-free ?h)) (done ?t))",
        ),
        ActionKind::Place | ActionKind::Give => (
            "?t ?at ?where - thing ?h - hand",
            "(and (robot-at ?at) (reachable ?at ?where) (holding ?h ?t))",
            "(and (not (holding ?h ?t)) (hand-free ?h) (done ?t))",
        ),
        ActionKind::Pour => (
            "?t ?at ?where ?held - thing ?h - hand",
            "(and (robot-at ?at) (reachable ?at ?where) (holding ?h ?held))",
            "(done ?t)",
        ),
        ActionKind::Open => ("?t ?at ?where - thing", AT, "(and (opened ?t) (done ?t))"),
        ActionKind::Close => ("?t ?at ?where - thing", AT, "(and (not (opened ?t)) (done ?t))"),
        _ => ("?t ?at ?where - thing", AT, "(done ?t)"),
    }
}

/// A plan walked through for PDDL: the actions it uses, its lines, and the state it
/// ends in.
struct Walk {
    names: Names,
    actions: BTreeMap<String, ActionKind>,
    lines: Vec<String>,
    reachable: Vec<(String, String)>,
    hands: [Option<String>; 2],
    start: String,
    at: String,
    places: Vec<String>,
    acted: Vec<String>,
    opened: Vec<(String, bool)>,
    releasing: std::collections::BTreeSet<String>,
}

impl Walk {
    /// Before the first step: the robot where the plan starts, both hands free.
    fn new(plan: &Plan) -> Self {
        let mut names = Names::default();
        names.of(NOTHING);
        let start = plan
            .steps
            .first()
            .and_then(|s| s.robot_position.clone())
            .unwrap_or_else(|| "start".into());
        let at = names.of(&start);
        Walk {
            places: vec![at.clone()],
            at,
            start,
            names,
            actions: BTreeMap::new(),
            lines: Vec::new(),
            reachable: Vec::new(),
            hands: [None, None],
            acted: Vec::new(),
            opened: Vec::new(),
            releasing: Default::default(),
        }
    }

    /// One step: its line, and what it changes.
    fn step(&mut self, step: &Step, vocab: &Vocabulary) {
        let at = self.at.clone();
        let kind = vocab.kind(&step.action).unwrap_or(ActionKind::Other);
        let action = pddl_name(&step.action);
        self.actions.entry(action.clone()).or_insert(kind);
        let object_text = step.object.clone().unwrap_or_else(|| NOTHING.into());
        if kind == ActionKind::Move {
            let to_text = step
                .object
                .clone()
                .or(step.robot_position.clone())
                .unwrap_or(self.start.clone());
            let to = self.names.of(&to_text);
            self.lines.push(format!("({action} {at} {to})"));
            self.at = to;
            self.places.push(self.at.clone());
            return;
        }
        let object = self.names.of(&object_text);
        let place = step
            .robot_position
            .as_deref()
            .map_or_else(|| self.at.clone(), |p| self.names.of(p));
        self.places.push(place.clone());
        if place != self.at && !self.reachable.contains(&(self.at.clone(), place.clone())) {
            self.reachable.push((self.at.clone(), place.clone()));
        }
        // What the step acts on is done self.at the end (a PLACE self.names it as it was taken).
        if !matches!(kind, ActionKind::Place | ActionKind::Give) {
            self.acted.push(object.clone());
        }
        let args = format!("{object} {at} {place}");
        match kind {
            ActionKind::Grasp => {
                let h = grasping_hand(step, &object_text, &self.hands);
                self.hands[h] = Some(object_text.clone());
                self.lines.push(format!("({action} {args} {})", HANDS[h]));
            }
            ActionKind::Place | ActionKind::Give => {
                // The thing as it was taken ("mixing bowl with eggs" is put down as "mixing
                // bowl with beaten eggs"): self.names match loosely, as in the world check.
                let h = self
                    .hands
                    .iter()
                    .position(|held| held.as_deref().is_some_and(|t| same_thing(t, &object_text)));
                let (h, thing) = match h {
                    Some(h) => (h, self.names.of(self.hands[h].as_deref().unwrap_or(NOTHING))),
                    None => (1, object.clone()),
                };
                self.hands[h] = None;
                self.acted.push(thing.clone());
                self.lines
                    .push(format!("({action} {thing} {at} {place} {})", HANDS[h]));
            }
            ActionKind::Pour => {
                // The container poured from: what a hand holds, the right one first.
                let h = [1, 0].into_iter().find(|&h| self.hands[h].is_some()).unwrap_or(1);
                let held = self.names.of(self.hands[h].as_deref().unwrap_or(NOTHING));
                self.lines.push(format!("({action} {args} {held} {})", HANDS[h]));
            }
            ActionKind::Open | ActionKind::Close => {
                self.opened.retain(|(t, _)| *t != object);
                self.opened.push((object.clone(), kind == ActionKind::Open));
                self.lines.push(format!("({action} {args})"));
            }
            _ => {
                // A step that uses up what a hand held (CRACK an egg): the plan says the
                // hand is empty after it. Such steps get a variant that frees the hand.
                let declared = [&step.gripper_l, &step.gripper_r];
                match (0..2).find(|&h| self.hands[h].is_some() && declared[h].is_none()) {
                    Some(h) => {
                        let held = self.names.of(self.hands[h].as_deref().unwrap_or(NOTHING));
                        self.hands[h] = None;
                        self.releasing.insert(format!("{action}-release"));
                        self.lines
                            .push(format!("({action}-release {args} {held} {})", HANDS[h]));
                    }
                    None => self.lines.push(format!("({action} {args})")),
                }
            }
        }
    }
}

/// Writes a plan as PDDL; `name` names the domain and the problem. Action names the
/// vocabulary does not know are kept, with the effects of an unmodelled action.
pub fn to_pddl(plan: &Plan, vocab: &Vocabulary, name: &str) -> PddlFiles {
    let mut w = Walk::new(plan);
    for step in &plan.steps {
        w.step(step, vocab);
    }
    let domain_name = format!("rap-{}", pddl_name(name));
    let mut domain = format!(
        "; The actions of a RAP, written by rap export --to pddl.\n\
         (define (domain {domain_name})\n  (:requirements :strips :typing)\n  (:types thing hand)\n  \
         (:predicates\n    (robot-at ?l - thing)\n    (reachable ?from ?to - thing)\n    \
         (holding ?h - hand ?t - thing)\n    (hand-free ?h - hand)\n    (opened ?t - thing)\n    \
         (done ?t - thing))\n"
    );
    for (action, kind) in &w.actions {
        let (params, pre, eff) = schema(*kind);
        domain.push_str(&format!(
            "  (:action {action}\n    :parameters ({params})\n    :precondition {pre}\n    :effect {eff})\n"
        ));
    }
    for action in &w.releasing {
        domain.push_str(&format!(
            "  (:action {action}\n    :parameters (?t ?at ?where ?held - thing ?h - hand)\n    \
             :precondition (and (robot-at ?at) (reachable ?at ?where) (holding ?h ?held))\n    \
             :effect (and (not (holding ?h ?held)) (hand-free ?h) (done ?t)))\n"
        ));
    }
    domain.push_str(")\n");

    let mut init = vec![format!("(robot-at {})", w.names.of(&w.start))];
    init.extend(HANDS.iter().map(|h| format!("(hand-free {h})")));
    w.places.sort();
    w.places.dedup();
    init.extend(w.places.iter().map(|p| format!("(reachable {p} {p})")));
    init.extend(w.reachable.iter().map(|(a, b)| format!("(reachable {a} {b})")));
    let at = &w.at;
    let mut goal = vec![format!("(robot-at {at})")];
    for (h, held) in HANDS.iter().zip(&w.hands) {
        goal.push(match held {
            Some(t) => format!("(holding {h} {})", w.names.of(t)),
            None => format!("(hand-free {h})"),
        });
    }
    w.acted.sort();
    w.acted.dedup();
    goal.extend(w.acted.iter().map(|t| format!("(done {t})")));
    goal.extend(
        w.opened
            .iter()
            .filter(|(_, open)| *open)
            .map(|(t, _)| format!("(opened {t})")),
    );
    let indent = |v: &[String]| v.iter().map(|l| format!("    {l}\n")).collect::<String>();
    let problem = format!(
        "; The world of a RAP, written by rap export --to pddl: the robot where the plan \
         starts, both hands free;\n; the goal is the state the plan ends in.\n\
         (define (problem {domain_name}-problem)\n  (:domain {domain_name})\n  (:objects\n    {} - thing\n    left right - hand)\n  \
         (:init\n{}  )\n  (:goal (and\n{}  )))\n",
        w.names.all().join(" "),
        indent(&init),
        indent(&goal)
    );
    let mut plan_text = w.lines.join("\n");
    plan_text.push('\n');
    PddlFiles {
        domain,
        problem,
        plan: plan_text,
    }
}

/// The hand a GRASP uses: the one the step says holds the object afterwards, else a
/// free one (the right first), else the right.
fn grasping_hand(step: &Step, object: &str, hands: &[Option<String>; 2]) -> usize {
    let declared = [&step.gripper_l, &step.gripper_r];
    if let Some(h) = (0..2).find(|&h| declared[h].as_deref().is_some_and(|g| same_thing(g, object))) {
        return h;
    }
    [1, 0].into_iter().find(|&h| hands[h].is_none()).unwrap_or(1)
}
