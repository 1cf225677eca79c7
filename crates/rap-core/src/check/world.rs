//! The simulated world the check runs a plan on: hands, position, open containers,
//! located and made things; one step at a time.

use super::types::*;
use super::vocabulary::*;
use super::words::*;
use crate::plan::Step;

/// What a hand holds, as the check counts it: a worn mitt or glove is no load.
pub(super) fn load(hand: &Option<String>) -> Option<String> {
    hand.as_ref()
        .filter(|h| names(h).first().is_none_or(|w| !WORN.contains(&w.as_str())))
        .cloned()
}

/// The container a place is in, if it is in one, and only one: "the counter next to the
/// microwave" is beside it; "the cabinets and shelves" or "the holder or the drawer" are
/// places to search, not one container to open; "the bowl; if none, the refrigerator"
/// is the bowl.
pub(super) fn inside(vocab: &Vocabulary, place: &str) -> Option<String> {
    let l = format!(" {} ", base_name(place).to_lowercase());
    // Only the first place counts: "the fruit bowl; if none are there, the refrigerator"
    // names the refrigerator as a fallback, not as where the thing is.
    const FALLBACK: [&str; 6] = [";", " if ", " otherwise", " else ", " failing that", " unless "];
    let head = BESIDE
        .iter()
        .chain(FALLBACK.iter())
        .filter_map(|b| l.find(b))
        .min()
        .map_or(l.as_str(), |i| &l[..i]);
    if head.contains(" or ") || head.contains(" and ") || has_cue(head, &["search", "look"]) {
        return None;
    }
    let c = vocab.container(head)?;
    // "cupboards", "drawers": several of them, to search.
    let plural = head
        .split(|ch: char| !ch.is_alphabetic())
        .any(|w| w.len() > 1 && w.ends_with('s') && singular(w) != w && tokens(&c).contains(&singular(w)));
    (!plural).then_some(c)
}

/// One step as the check reads it: its number, the step, its object, the hands it
/// declares and those before it, its notes and its place.
pub(super) struct At<'s> {
    n: usize,
    step: &'s Step,
    object: String,
    declared: [Option<String>; 2],
    hands: [Option<String>; 2],
    notes: String,
    location: Option<String>,
    hands_in_note: bool,
}

/// The simulated world as the check runs a plan through it.
pub(super) struct World<'a> {
    vocab: &'a Vocabulary,
    command: &'a str,
    /// The scene, the profile's initial state and the answers.
    known_text: Vec<&'a str>,
    out: Vec<Finding>,
    hands: [Option<String>; 2],
    position: Option<String>,
    /// After an action the check does not know, the robot may be anywhere.
    lost: bool,
    /// Open containers, with the step that opened each.
    open: Vec<(String, usize)>,
    /// Objects whose place the plan itself tells: put there, found with a place, held.
    located: Vec<String>,
    /// Where a FIND said an object is, for the GRASP that takes it, with the FIND's notes.
    found_at: Vec<(String, String, String)>,
    /// The words that name what earlier steps made or changed, and their actions' names
    /// ("toast", "peel"): the plan knows where those are.
    made: Vec<String>,
    /// The container opened just before, which the GRASPs right after take from.
    just_opened: Option<String>,
}

impl<'a> World<'a> {
    pub(super) fn new(vocab: &'a Vocabulary, known: Known<'a>) -> Self {
        World {
            vocab,
            command: known.command.unwrap_or_default(),
            known_text: known
                .scene
                .into_iter()
                .chain(known.initial_state.iter().map(String::as_str))
                .chain(known.answers.iter().map(String::as_str))
                .collect(),
            out: Vec::new(),
            hands: [None, None],
            position: None,
            lost: false,
            open: Vec::new(),
            located: Vec::new(),
            found_at: Vec::new(),
            made: Vec::new(),
            just_opened: None,
        }
    }

    fn push(
        &mut self,
        step: usize,
        rule: Rule,
        message: String,
        question: Option<String>,
        object: Option<String>,
    ) {
        self.out.push(Finding {
            step,
            rule,
            kind: rule.kind(),
            message,
            question,
            object,
        });
    }

    /// A missing fact, or the assumption the plan made in its place.
    fn fact(
        &mut self,
        n: usize,
        rule: Rule,
        stated: Stated,
        message: String,
        question: String,
        object: String,
    ) {
        match stated {
            Stated::Given(_) => {}
            Stated::Tentative(v) => self.out.push(Finding {
                step: n,
                rule,
                kind: FindingKind::Assumption,
                message: format!("step {n}: the plan assumes '{}' ({message})", v.trim()),
                question: None,
                object: Some(object),
            }),
            Stated::No => self.push(
                n,
                rule,
                format!("step {n}: {message}"),
                Some(question),
                Some(object),
            ),
        }
    }

    /// Whether the plan, the command or what is known tells where `object` is.
    fn is_located(&self, object: &str) -> bool {
        let main = names(object);
        self.located.iter().any(|o| related(o, object))
            || main.first().is_some_and(|h| self.made.contains(h))
            || main
                .iter()
                .skip(1)
                .any(|h| self.made.contains(h) && PARTS.contains(&main[0].as_str()))
            || tokens(object).iter().any(|w| MADE.contains(&w.as_str()))
            || self.known_text.iter().any(|t| mentions(t, object))
            || command_places(self.command, object)
            || self.hands.iter().flatten().any(|h| related(h, object))
    }

    pub(super) fn step(&mut self, n: usize, step: &Step) {
        let object = step.object.clone().unwrap_or_default();
        let kind = self.vocab.kind(&step.action);
        let declared = [load(&step.gripper_l), load(&step.gripper_r)];
        let declared_pos = step.robot_position.clone();
        let notes = step_notes(step);
        // The note says how the hands take part: the step is more than its action.
        let hands_in_note = has_cue(&notes, HAND_CUES);
        // Both hands hold one thing, or its halves: a two-handed step.
        let two_handed = matches!(&declared, [Some(a), Some(b)] if related(a, b))
            || has_cue(&notes, &["both hands"])
            || object.to_lowercase().contains("both hands");
        self.unknown_or_assumed(n, step, kind);
        self.track_position(n, kind, &object, &declared_pos);
        self.lost = kind.is_none();

        let hands = self.hands.clone();
        let mut sim = hands.clone();
        let location = match stated(step, LOCATION_KEYS) {
            Stated::Given(l) | Stated::Tentative(l) => Some(l),
            Stated::No => None,
        };
        // Things taken one after the other from the drawer just opened are in it.
        let opened_before = self.just_opened.clone();
        if kind != Some(ActionKind::Grasp) {
            self.just_opened = None;
        }
        // Putting on or taking off a mitt or a glove: worn, not held.
        let worn = names(&object).first().is_some_and(|w| WORN.contains(&w.as_str()));
        let at = At {
            n,
            step,
            object: object.clone(),
            declared: declared.clone(),
            hands: hands.clone(),
            notes: notes.clone(),
            location: location.clone(),
            hands_in_note,
        };
        match kind {
            Some(ActionKind::Grasp | ActionKind::Place) if worn => {}
            Some(ActionKind::Grasp) => self.grasp(&at, &mut sim, opened_before),
            Some(ActionKind::Find) => self.find(&at),
            Some(k @ (ActionKind::Place | ActionKind::Give)) => self.place(&at, k, &mut sim),
            Some(ActionKind::Pour) => self.pour(&at),
            Some(ActionKind::Add) => self.add(&at),
            Some(k @ (ActionKind::Open | ActionKind::Close | ActionKind::Press)) => {
                self.switch(&at, k, two_handed, &mut sim)
            }
            Some(ActionKind::Cut) => self.cut(&at),
            Some(ActionKind::Stir) => self.stir(&at),
            Some(k @ (ActionKind::Cook | ActionKind::Wait)) => self.timed(&at, k),
            _ => {}
        }
        if matches!(
            kind,
            Some(ActionKind::Other) | Some(ActionKind::Pour) | Some(ActionKind::Wash)
        ) {
            self.made.extend(names(&object));
        }
        // What something was put on or into ("the plate" of "plate with the pizza") is a
        // thing the plan already uses as a place.
        if matches!(kind, Some(ActionKind::Place | ActionKind::Pour | ActionKind::Add))
            && let Some(l) = &location
        {
            self.located.push(l.clone());
        }
        // The action's own name names what it makes: TOAST makes toast, PEEL the peel.
        self.made.extend(tokens(&step.action.replace('_', " ")));

        self.compare_hands(n, kind, &sim, &declared, hands_in_note || two_handed);
        for h in declared.iter().flatten() {
            self.located.push(h.clone());
        }
        // Go on from what the plan says, so that one slip is reported once.
        self.hands = declared;
    }

    /// An action the vocabulary does not know (a defect only for a robot that can do
    /// only its listed actions), and what a step's `ASSUMED` key says it took for granted.
    fn unknown_or_assumed(&mut self, n: usize, step: &Step, kind: Option<ActionKind>) {
        if kind.is_none() {
            // Not a defect unless the robot can do only its listed actions; else what the
            // plan assumes the robot can do, shown at review.
            let message = format!(
                "step {n}: the action '{}' is not one the robot knows",
                step.action
            );
            if self.vocab.closed {
                self.push(n, Rule::UnknownAction, message, None, None);
            } else {
                self.out.push(Finding {
                    step: n,
                    rule: Rule::UnknownAction,
                    kind: FindingKind::Assumption,
                    message: format!(
                        "step {n}: the plan assumes the robot can {}, an action the check does not know",
                        step.action
                    ),
                    question: None,
                    object: None,
                });
            }
        }
        if let Some(a) = step.extra.iter().find_map(|(k, v)| {
            (action_name(k) == "ASSUMED")
                .then(|| crate::plan::value_text(v))
                .flatten()
                .filter(|t| !t.trim().is_empty())
        }) {
            self.push(
                n,
                Rule::Assumed,
                format!("step {n}: the plan assumes: {}", a.trim()),
                None,
                step.object.clone(),
            );
        }
    }

    /// The declared hands after the step against the simulation (`as_declared`: a note
    /// says how the hands take part, or the step is two-handed).
    fn compare_hands(
        &mut self,
        n: usize,
        kind: Option<ActionKind>,
        sim: &[Option<String>; 2],
        declared: &[Option<String>; 2],
        as_declared: bool,
    ) {
        // The declared hands after the step against the simulation. Unknown or
        // unmodelled actions may change a hand in ways we cannot tell; a note that says
        // how the hands take part, or a two-handed step, is taken as it declares.
        let modelled = !matches!(kind, None | Some(ActionKind::Other));
        if modelled && !as_declared {
            for h in 0..2 {
                let ok = match (&sim[h], &declared[h]) {
                    (None, None) => true,
                    (Some(a), Some(b)) => related(a, b),
                    _ => false,
                };
                if !ok {
                    let said = declared[h].as_deref().unwrap_or("nothing").to_string();
                    let sim_said = sim[h].as_deref().unwrap_or("nothing").to_string();
                    self.push(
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
        }
    }

    /// FIND: where the plan says a thing is.
    fn find(&mut self, at: &At<'_>) {
        let (object, notes, location) = (&at.object, &at.notes, &at.location);
        if let Some(l) = &location {
            self.found_at.push((object.clone(), l.clone(), notes.clone()));
        }
        let hinted = clauses(notes).any(|c| has_cue(c, PLACE_CUES));
        if location.is_some() || hinted || self.open.iter().any(|(o, _)| mentions(object, o)) {
            self.located.push(object.clone());
        }
    }

    /// POUR: from a held thing, and how much.
    fn pour(&mut self, at: &At<'_>) {
        let (n, step, object, notes, hands, hands_in_note) =
            (at.n, at.step, &at.object, &at.notes, &at.hands, at.hands_in_note);
        if hands.iter().all(Option::is_none) && !hands_in_note {
            self.push(
                n,
                Rule::NotHeld,
                format!("step {n}: POUR, but no hand holds anything to pour from"),
                None,
                Some(object.clone()),
            );
        }
        let poured = [
            object.as_str(),
            &crate::plan::value_text(step.extra.get("CONTENT").unwrap_or(&serde_json::Value::Null))
                .unwrap_or_default(),
        ]
        .join(" ");
        let whole = has_cue(notes, WHOLE_CUES)
            || has_cue(&notes.replace(';', " "), DRAINS)
            || has_cue(&object.to_lowercase(), DRAINS)
            || self.is_made(&poured)
            || tokens(&poured).iter().any(|w| PARTS.contains(&w.as_str()))
            || action_name(&step.action) == "TRANSFER";
        if !whole {
            let s = self.amount(step, notes);
            self.fact(
                n,
                Rule::NeedsAmount,
                s,
                format!("how much {} to pour is not given", object.trim()),
                format!("How much {} should the robot pour?", object.trim()),
                object.clone(),
            );
        }
    }

    /// ADD: how much.
    fn add(&mut self, at: &At<'_>) {
        let (n, step, object, notes) = (at.n, at.step, &at.object, &at.notes);
        let what = match stated(step, &["CONTENT", "INGREDIENT"]) {
            Stated::Given(w) | Stated::Tentative(w) => w,
            Stated::No => object.clone(),
        };
        let s = self.amount(step, notes);
        self.fact(
            n,
            Rule::NeedsAmount,
            s,
            format!("how much {} to add is not given", what.trim()),
            format!("How much {} should the robot add?", what.trim()),
            what,
        );
    }

    /// OPEN, CLOSE, PRESS: a free hand, and what is open.
    fn switch(&mut self, at: &At<'_>, k: ActionKind, two_handed: bool, sim: &mut [Option<String>; 2]) {
        let (n, step, object, hands, declared, hands_in_note) = (
            at.n,
            at.step,
            &at.object,
            &at.hands,
            &at.declared,
            at.hands_in_note,
        );
        let full = hands.iter().all(Option::is_some) && declared.iter().all(Option::is_some);
        // Opening what the hands hold (a cracked egg) takes the hands that hold it.
        let opens_held = hands.iter().flatten().any(|h| related(h, object));
        if full && !opens_held && !two_handed && !hands_in_note {
            self.push(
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
        // Opening a jar or a bottle leaves its lid or cap in a hand; closing it puts the
        // one held back on.
        for h in 0..2 {
            let part = |x: &Option<String>| x.as_deref().is_some_and(is_detached_part);
            if k == ActionKind::Open && hands[h].is_none() && part(&declared[h]) {
                sim[h] = declared[h].clone();
            }
            if k == ActionKind::Close && part(&hands[h]) && declared[h].is_none() {
                sim[h] = None;
            }
        }
        if let Some(c) = self.vocab.container(object) {
            if k == ActionKind::Open {
                self.open.push((c.clone(), n));
                self.just_opened = Some(c);
            } else if k == ActionKind::Close {
                self.open.retain(|(o, _)| !same_thing(o, &c));
            }
        }
    }

    /// CUT: a blade held, and the size.
    fn cut(&mut self, at: &At<'_>) {
        let (n, step, object, notes, hands, declared) =
            (at.n, at.step, &at.object, &at.notes, &at.hands, &at.declared);
        let tool_in_note = BLADES.iter().any(|b| has_cue(notes, &[b]));
        if !tool_in_note && !hands.iter().chain(declared).flatten().any(|h| is_tool(h, BLADES)) {
            self.push(
                n,
                Rule::NeedsTool,
                format!("step {n}: CUT, but no hand holds a knife"),
                None,
                None,
            );
        }
        let what = format!("{} {}", step.action, object).to_lowercase();
        let no_size = has_cue(&what, NO_SIZE_CUTS);
        if !no_size {
            let s = self.with_cues(step, SIZE_KEYS, notes, SIZE_CUES);
            self.fact(
                n,
                Rule::NeedsSize,
                s,
                format!("how small to cut the {} is not given", object.trim()),
                format!("What size should the robot cut the {} into?", object.trim()),
                object.clone(),
            );
        }
        self.made.extend(names(object));
    }

    /// STIR: a utensil held.
    fn stir(&mut self, at: &At<'_>) {
        let (n, step, object, notes, hands, declared) =
            (at.n, at.step, &at.object, &at.notes, &at.hands, &at.declared);
        let tool_in_note = STIRRERS.iter().any(|s| has_cue(notes, &[s]));
        if !APPLIANCES.iter().any(|a| mentions(object, a))
            && !tool_in_note
            && !hands
                .iter()
                .chain(declared)
                .flatten()
                .any(|h| is_tool(h, STIRRERS))
        {
            self.push(
                n,
                Rule::NeedsTool,
                format!("step {n}: {}, but no hand holds a utensil", step.action),
                None,
                None,
            );
        }
        self.made.extend(names(object));
    }

    /// COOK, WAIT: how long.
    fn timed(&mut self, at: &At<'_>, k: ActionKind) {
        let (n, step, object, notes) = (at.n, at.step, &at.object, &at.notes);
        let s = self.with_cues(step, TIME_KEYS, notes, TIME_CUES);
        let verb = step.action.to_lowercase().replace('_', " ");
        let question = if object.is_empty() || k == ActionKind::Wait {
            format!("How long should the robot {verb}?")
        } else {
            format!("How long should the robot {verb} the {}?", object.trim())
        };
        self.fact(
            n,
            Rule::NeedsTime,
            s,
            format!("how long to {verb} is not given"),
            question,
            object.clone(),
        );
        self.made.extend(names(object));
    }

    /// Whether a thing was made or changed by an earlier step ("beaten eggs", "the
    /// scrambled egg", "carrot pieces").
    fn is_made(&self, what: &str) -> bool {
        tokens(what).iter().any(|w| MADE.contains(&w.as_str()))
            || names(what).first().is_some_and(|h| self.made.contains(h))
    }

    /// An amount: the keys, else a note or the command that gives one.
    fn amount(&self, step: &Step, notes: &str) -> Stated {
        let s = stated(step, AMOUNT_KEYS);
        if s != Stated::No {
            return s;
        }
        let digit = notes.chars().any(|c| c.is_ascii_digit());
        if digit || has_cue(notes, AMOUNT_CUES) {
            return Stated::Given(notes.to_string());
        }
        self.in_command(AMOUNT_CUES, true)
    }

    /// A value from the keys, else from a note or the command that holds one of the cues
    /// (a size "into thin strips", an end condition "until golden").
    fn with_cues(&self, step: &Step, keys: &[&str], notes: &str, cues: &[&str]) -> Stated {
        let s = stated(step, keys);
        if s != Stated::No {
            return s;
        }
        if has_cue(notes, cues) {
            return Stated::Given(notes.to_string());
        }
        self.in_command(cues, false)
    }

    /// The command as the value, when it holds one of the cues (or, for amounts, a number).
    fn in_command(&self, cues: &[&str], numbers: bool) -> Stated {
        let c = self.command.to_lowercase();
        if has_cue(&c, cues) || (numbers && c.chars().any(|ch| ch.is_ascii_digit())) {
            Stated::Given(c)
        } else {
            Stated::No
        }
    }

    fn track_position(
        &mut self,
        n: usize,
        kind: Option<ActionKind>,
        object: &str,
        declared_pos: &Option<String>,
    ) {
        // Where the robot is: only a MOVE changes it.
        if let (Some(at), Some(p)) = (&self.position, declared_pos)
            && kind != Some(ActionKind::Move)
            && !self.lost
            && !same_place(at, p)
        {
            let message = format!("step {n}: the robot is at '{p}' but was at '{at}' and did not MOVE");
            self.push(n, Rule::PositionJump, message, None, None);
        }
        if kind == Some(ActionKind::Move) {
            if let (Some(at), Some(p)) = (&self.position, declared_pos)
                && !self.lost
                && !same_place(at, p)
                && !same_place(object, p)
            {
                let message = format!("step {n}: the MOVE starts at '{p}' but the robot was at '{at}'");
                self.push(n, Rule::PositionJump, message, None, None);
            }
            self.position = Some(if object.is_empty() {
                declared_pos.clone().unwrap_or_default()
            } else {
                object.to_string()
            });
        } else if let Some(p) = declared_pos {
            self.position = Some(p.clone());
        }
    }

    /// A GRASP: which hand takes it, whether it comes out of a closed container, and
    /// whether anything tells where it is.
    fn grasp(&mut self, at: &At<'_>, sim: &mut [Option<String>; 2], opened_before: Option<String>) {
        let (n, step, object, notes) = (at.n, at.step, at.object.as_str(), at.notes.as_str());
        let (declared, hands, location) = (&at.declared, &at.hands, at.location.clone());
        // Which hand: the one that declares the object after the step, else a free one.
        let target = declared
            .iter()
            .position(|d| d.as_deref().is_some_and(|d| related(d, object)))
            .or_else(|| sim.iter().position(Option::is_none));
        if let Some(h) = target {
            if let Some(before) = &hands[h]
                && !related(before, object)
            {
                let message = format!(
                    "step {n}: the {} hand takes '{object}' but already holds '{before}'",
                    hand_name(h)
                );
                self.push(n, Rule::HandFull, message, None, Some(object.to_string()));
            }
            sim[h] = declared[h].clone().or(Some(object.to_string()));
            // Taken with both hands, or two things at once: the other hand declares it too.
            let other = 1 - h;
            if declared[other].as_deref().is_some_and(|d| related(d, object)) && hands[other].is_none() {
                sim[other] = declared[other].clone();
            }
        } else {
            let message = format!("step {n}: both hands are full, so '{object}' cannot be taken");
            self.push(n, Rule::HandFull, message, None, Some(object.to_string()));
        }
        // Taking out of a closed container (the place this step or its FIND gives).
        let from = location.clone().or_else(|| {
            // The FIND of this very thing: "mixing bowl with eggs" is not the eggs.
            self.found_at
                .iter()
                .rev()
                .find(|(o, _, _)| mentions(o, object))
                .map(|(_, l, _)| l.clone())
        });
        let opens_in_note = has_cue(notes, &["open"])
            || self.found_at.iter().any(|(o, l, fnotes)| {
                mentions(o, object) && (has_cue(&l.to_lowercase(), &["open"]) || has_cue(fnotes, &["open"]))
            });
        if let Some(c) = from.as_deref().and_then(|f| inside(self.vocab, f))
            && !self.open.iter().any(|(o, _)| same_thing(o, &c))
            && !opens_in_note
        {
            let message = format!("step {n}: '{object}' is taken from the {c}, which is not open");
            self.push(n, Rule::ClosedContainer, message, None, Some(object.to_string()));
        }
        // Where it is: a LOCATION here or on its FIND, a note that says where, the drawer
        // just opened, a place the plan put it, what an earlier step made of it, or what
        // the command, the scene, the profile or the person said.
        let hinted = clauses(notes).any(|c| has_cue(c, PLACE_CUES));
        let told = location.is_some() || hinted || opened_before.is_some() || self.is_located(object);
        if !told && !object.trim().is_empty() {
            let o = base_name(object).trim().to_string();
            self.push(
                n,
                Rule::UnknownLocation,
                format!("step {n}: nothing says where to find the {o}"),
                Some(format!("Where can the robot find the {o}?")),
                Some(object.to_string()),
            );
        } else if let Stated::Tentative(l) = stated(step, LOCATION_KEYS) {
            self.out.push(Finding {
                step: n,
                rule: Rule::UnknownLocation,
                kind: FindingKind::Assumption,
                message: format!(
                    "step {n}: the plan assumes the {} is at '{}'",
                    base_name(object).trim(),
                    l.trim()
                ),
                question: None,
                object: Some(object.to_string()),
            });
        }
        self.located.push(object.to_string());
    }

    /// A PLACE or GIVE: the hand that holds it empties, and a place inside a container
    /// must be open.
    fn place(&mut self, at: &At<'_>, kind: ActionKind, sim: &mut [Option<String>; 2]) {
        let (n, step, object, hands_in_note) = (at.n, at.step, at.object.as_str(), at.hands_in_note);
        let (declared, hands, location) = (&at.declared, &at.hands, at.location.clone());
        // The paper's "PUT_IN blender" names where the held thing goes.
        let into_object = kind == ActionKind::Place
            && matches!(
                action_name(&step.action).as_str(),
                "PUT_IN" | "PUT_INTO" | "PUT_ON" | "INSERT" | "PUT_DOWN_IN"
            );
        let held = hands
            .iter()
            .position(|h| h.as_deref().is_some_and(|h| related(h, object)));
        match held {
            None if into_object && hands.iter().any(Option::is_some) => {
                for (h, d) in sim.iter_mut().zip(declared) {
                    if d.is_none() {
                        *h = None;
                    }
                }
            }
            Some(_) => {
                // One thing is put down: of the hands that hold the like, those the plan
                // empties, else the first (two alike oranges: either hand may be it).
                let like: Vec<usize> = (0..2)
                    .filter(|&h| hands[h].as_deref().is_some_and(|x| related(x, object)))
                    .collect();
                let emptied: Vec<usize> = like.iter().copied().filter(|&h| declared[h].is_none()).collect();
                for h in if emptied.is_empty() {
                    &like[..1]
                } else {
                    &emptied[..]
                } {
                    sim[*h] = None;
                }
            }
            None if hands_in_note => {}
            None => {
                let message = format!("step {n}: '{object}' is put down but no hand holds it");
                self.push(n, Rule::NotHeld, message, None, Some(object.to_string()));
            }
        }
        if kind == ActionKind::Place {
            let into = location.as_deref().unwrap_or(object);
            if let Some(c) = inside(self.vocab, into)
                && !self.open.iter().any(|(o, _)| same_thing(o, &c))
            {
                let message = format!("step {n}: '{object}' is put into the {c}, which is not open");
                self.push(n, Rule::ClosedContainer, message, None, Some(object.to_string()));
            }
            self.located.push(object.to_string());
            // Where it is now: the old place no longer counts.
            self.found_at.retain(|(o, _, _)| !same_thing(o, object));
            if let Some(l) = &location {
                self.found_at.push((object.to_string(), l.clone(), String::new()));
            }
        }
    }

    pub(super) fn finish(mut self) -> Vec<Finding> {
        for (c, n) in std::mem::take(&mut self.open) {
            self.push(
                n,
                Rule::LeftOpen,
                format!("step {n}: the {c} is opened and never closed"),
                None,
                None,
            );
        }
        let mut out = self.out;
        // A missing fact is one question however many steps need it: keep the first.
        let mut seen: Vec<(Rule, FindingKind, Vec<String>)> = Vec::new();
        out.retain(|f| {
            if f.rule.kind() != FindingKind::MissingFact {
                return true;
            }
            let key = (f.rule, f.kind, names(f.object.as_deref().unwrap_or_default()));
            let dup = seen.iter().any(|(r, k, o)| {
                *r == key.0
                    && *k == key.1
                    && (o == &key.2 || o.first().is_some_and(|h| key.2.first() == Some(h)))
            });
            if !dup {
                seen.push(key);
            }
            !dup
        });
        out.sort_by_key(|f| f.step);
        out
    }
}

pub(super) fn hand_name(h: usize) -> &'static str {
    if h == 0 { "left" } else { "right" }
}

/// Rooms: a position given as a room holds every place in it (the stove is in the
/// kitchen), since the check has no map.
pub(super) const ROOMS: &[&str] = &[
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

/// Places that are one appliance: the stove, its oven and the drawer under it are in
/// reach of one another.
pub(super) const RANGE: &[&str] = &["stove", "oven", "cooktop", "hob", "range", "burner", "cooker"];

/// Whether two positions can be the same place: a word in common ("kitchen" and "kitchen
/// counter next to the stove"), one of them only a room, or both parts of the range.
pub(super) fn same_place(a: &str, b: &str) -> bool {
    let (x, y) = (tokens(a), tokens(b));
    let room = |t: &[String]| ROOMS.iter().any(|r| tokens(r) == t);
    let range = |t: &[String]| t.iter().any(|w| RANGE.contains(&w.as_str()));
    match (room(&x), room(&y)) {
        (true, true) => x == y,
        (true, false) | (false, true) => true,
        (false, false) => x.iter().any(|w| y.contains(w)) || (range(&x) && range(&y)),
    }
}
