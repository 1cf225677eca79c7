//! VirtualHome's tasks as EAI (eai-eval 1.0.5) ships them, read from what rap's bridge
//! to the executor says (`rap-sim`): the scene a session starts from, the `virtualhome`
//! robot, a RAP turned into the executor's script (one step, one line), the executor's
//! answer turned into an [`Execution`], the person who knows the task, and EAI's scores.
//! Pure: the bridge does the reading and the running.

use crate::scenario::{Fact, Scenario};
use rap_core::RobotProfile;
use rap_core::execution::{Execution, GoalProgress, StepRun};
use rap_core::plan::{Plan, Step};
use rap_core::reply::Importance;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The executor's verbs and how many objects each takes (its `scripts.Action`).
pub const VERBS: [(&str, usize); 44] = [
    ("CLOSE", 1),
    ("DRINK", 1),
    ("FIND", 1),
    ("WALK", 1),
    ("GRAB", 1),
    ("LOOKAT", 1),
    ("LOOKAT_SHORT", 1),
    ("LOOKAT_LONG", 1),
    ("OPEN", 1),
    ("POINTAT", 1),
    ("PUTBACK", 2),
    ("PUTIN", 2),
    ("PUTOBJBACK", 1),
    ("RUN", 1),
    ("SIT", 1),
    ("STANDUP", 0),
    ("SWITCHOFF", 1),
    ("SWITCHON", 1),
    ("TOUCH", 1),
    ("TURNTO", 1),
    ("WATCH", 1),
    ("WIPE", 1),
    ("PUTON", 1),
    ("PUTOFF", 1),
    ("GREET", 1),
    ("DROP", 1),
    ("READ", 1),
    ("LIE", 1),
    ("POUR", 2),
    ("TYPE", 1),
    ("PUSH", 1),
    ("PULL", 1),
    ("MOVE", 1),
    ("WASH", 1),
    ("RINSE", 1),
    ("SCRUB", 1),
    ("SQUEEZE", 1),
    ("PLUGIN", 1),
    ("PLUGOUT", 1),
    ("CUT", 1),
    ("EAT", 1),
    ("SLEEP", 0),
    ("WAKEUP", 0),
    ("RELEASE", 1),
];

/// The actions EAI's evaluator accepts (`valid_actions`): a plan with another verb is a
/// hallucination there, even one the executor knows (PLUGIN, PLUGOUT, RELEASE).
pub const EAI_ACTIONS: [&str; 42] = [
    "DRINK",
    "EAT",
    "CUT",
    "TOUCH",
    "LOOKAT",
    "LOOKAT_SHORT",
    "LOOKAT_MEDIUM",
    "LOOKAT_LONG",
    "WATCH",
    "READ",
    "TYPE",
    "PUSH",
    "PULL",
    "MOVE",
    "SQUEEZE",
    "SLEEP",
    "WAKEUP",
    "RINSE",
    "SCRUB",
    "WASH",
    "GRAB",
    "SWITCHOFF",
    "SWITCHON",
    "CLOSE",
    "FIND",
    "WALK",
    "OPEN",
    "POINTAT",
    "PUTBACK",
    "PUTIN",
    "PUTOBJBACK",
    "RUN",
    "SIT",
    "STANDUP",
    "TURNTO",
    "WIPE",
    "PUTON",
    "PUTOFF",
    "GREET",
    "DROP",
    "LIE",
    "POUR",
];

/// One task: its scene, goal and reference script.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VhTask {
    /// EAI's id ("27_2").
    pub id: String,
    /// The activity ("Wash clothes").
    pub name: String,
    /// What a person wrote the task is.
    #[serde(default)]
    pub description: String,
    /// Every object of the apartment as the task starts.
    #[serde(default)]
    pub objects: Vec<VhObject>,
    /// The objects EAI lists for the task (those the goal is about and what they touch).
    #[serde(default)]
    pub listed: Vec<i64>,
    /// The goal conditions.
    pub goal: VhGoal,
    /// The reference script a person wrote.
    #[serde(default)]
    pub reference: Vec<String>,
    /// Whether the reference's final state passes EAI's goal check (EAI skips the tasks
    /// whose reference does not).
    #[serde(default)]
    pub reference_reaches_goal: bool,
}

/// One object of the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VhObject {
    /// Its id.
    pub id: i64,
    /// Its class name ("water_glass").
    pub name: String,
    /// VirtualHome's category ("Rooms", "Furniture", ...).
    #[serde(default)]
    pub category: Option<String>,
    /// What it affords (`GRABBABLE`, `CAN_OPEN`, `HAS_SWITCH`, ...).
    #[serde(default)]
    pub properties: Vec<String>,
    /// Its states (`CLOSED`, `OFF`, ...).
    #[serde(default)]
    pub states: Vec<String>,
    /// The room it is in.
    #[serde(default)]
    pub room: Option<String>,
    /// What it is inside.
    #[serde(default)]
    pub inside: Vec<VhRef>,
    /// What it is on.
    #[serde(default)]
    pub on: Vec<VhRef>,
}

/// Another object, by name and id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VhRef {
    /// Its class name.
    pub name: String,
    /// Its id.
    pub id: i64,
}

/// A task's goal conditions.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VhGoal {
    /// States objects must be in.
    #[serde(default)]
    pub nodes: Vec<NodeGoal>,
    /// Relations that must hold.
    #[serde(default)]
    pub edges: Vec<EdgeGoal>,
    /// Actions the plan must do ("DRINK|EAT" for either).
    #[serde(default)]
    pub actions: Vec<String>,
}

/// An object's state in the goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeGoal {
    /// The object.
    pub id: i64,
    /// Its class name.
    pub name: String,
    /// The state.
    pub state: String,
}

/// A relation in the goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeGoal {
    /// From this object ...
    pub from_id: i64,
    /// ... named so ...
    pub from: String,
    /// ... in this relation ...
    pub relation: String,
    /// ... to this one ...
    pub to_id: i64,
    /// ... named so.
    pub to: String,
}

/// The executor's answer to one script, as the bridge gives it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VhRun {
    /// Whether every line ran.
    #[serde(default)]
    pub executable: bool,
    /// The line that failed, counted from 0.
    #[serde(default)]
    pub failed_step: Option<usize>,
    /// Each line run.
    #[serde(default)]
    pub steps: Vec<VhLine>,
    /// Whether every goal condition holds at the end.
    #[serde(default)]
    pub goal_success: bool,
    /// Whether EAI's own goal check passes at the end (it counts one relation at most).
    #[serde(default)]
    pub eai_goal_success: bool,
    /// The goal conditions met.
    #[serde(default)]
    pub goal: VhProgress,
}

/// One line as run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VhLine {
    /// The line.
    pub line: String,
    /// Whether it ran (a line whose effect already held runs too: EAI's additional step).
    pub ok: bool,
    /// EAI's error kind when it did not, or `additional_step`.
    #[serde(default)]
    pub error_type: Option<String>,
    /// The executor's message.
    #[serde(default)]
    pub message: Option<String>,
    /// The preconditions it lacked.
    #[serde(default)]
    pub missing: Vec<String>,
    /// The character's hands after it (object ids).
    #[serde(default)]
    pub holds: Option<Hands>,
    /// The world when it failed, a line each.
    #[serde(default)]
    pub state: Vec<String>,
}

/// What each hand holds.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Hands {
    /// The right hand's object.
    pub right: Option<i64>,
    /// The left hand's object.
    pub left: Option<i64>,
}

/// Goal conditions met, as the bridge counts them.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VhProgress {
    /// Met.
    #[serde(default)]
    pub met: usize,
    /// In all.
    #[serde(default)]
    pub total: usize,
    /// Not met, in words.
    #[serde(default)]
    pub unmet: Vec<String>,
}

/// Why a step cannot become a script line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ungrounded {
    /// The RAP step, counted from 1.
    pub step: usize,
    /// Why, in one sentence.
    pub why: String,
    /// `unknown_action`, `hallucination` (no such object), `ambiguous`, `parameters`.
    pub kind: &'static str,
    /// For an ambiguous name, the question to MASTER that settles it.
    pub question: Option<String>,
}

impl VhTask {
    /// The object with this id.
    pub fn object(&self, id: i64) -> Option<&VhObject> {
        self.objects.iter().find(|o| o.id == id)
    }

    /// The objects a session is told about: EAI's listed ones, the rooms, and what the
    /// listed ones are inside or on, so that a plan can say where things are.
    pub fn shown(&self) -> Vec<&VhObject> {
        let mut ids: Vec<i64> = self.listed.clone();
        for o in &self.objects {
            if o.category.as_deref() == Some("Rooms") {
                ids.push(o.id);
            }
        }
        for id in self.listed.iter() {
            if let Some(o) = self.object(*id) {
                ids.extend(o.inside.iter().chain(&o.on).map(|r| r.id));
            }
        }
        ids.sort_unstable();
        ids.dedup();
        ids.iter()
            .filter_map(|id| self.object(*id))
            .filter(|o| o.name != "character")
            .collect()
    }

    /// The scene text for the prompt: one line an object, with its id, room, place,
    /// states and what it affords.
    pub fn scene_text(&self) -> String {
        self.scene_of(&self.shown())
    }

    /// The scene of EAI's setting: only the objects EAI lists for the task (an object
    /// beyond them is a hallucination to its evaluator).
    pub fn eai_scene_text(&self) -> String {
        let listed: Vec<&VhObject> = self
            .listed
            .iter()
            .filter_map(|id| self.object(*id))
            .filter(|o| o.name != "character")
            .collect();
        self.scene_of(&listed)
    }

    fn scene_of(&self, objects: &[&VhObject]) -> String {
        let mut lines = vec![format!(
            "Objects of VirtualHome task {} (name (id)); write every OBJECT and TARGET exactly so:",
            self.id
        )];
        for o in objects {
            let mut line = format!("- {} ({})", o.name, o.id);
            if o.category.as_deref() == Some("Rooms") {
                line.push_str(": a room");
            } else {
                if let Some(room) = &o.room {
                    line.push_str(&format!(" in the {room}"));
                }
                let place: Vec<String> = o
                    .inside
                    .iter()
                    .map(|r| format!("inside {} ({})", r.name, r.id))
                    .chain(o.on.iter().map(|r| format!("on {} ({})", r.name, r.id)))
                    .collect();
                if !place.is_empty() {
                    line.push_str(&format!(", {}", place.join(", ")));
                }
                if !o.states.is_empty() {
                    line.push_str(&format!("; states {}", o.states.join(", ")));
                }
                if !o.properties.is_empty() {
                    line.push_str(&format!("; {}", o.properties.join(", ")));
                }
            }
            lines.push(line);
        }
        lines.join("\n")
    }

    /// The goal conditions in words, without ids ("the washing machine is ON").
    pub fn goal_words(&self) -> Vec<String> {
        let words = |s: &str| s.replace('_', " ");
        let mut out: Vec<String> = self
            .goal
            .nodes
            .iter()
            .map(|g| {
                format!(
                    "the {} is {}",
                    words(&g.name),
                    g.state.to_lowercase().replace('_', " ")
                )
            })
            .collect();
        out.extend(self.goal.edges.iter().map(|g| {
            format!(
                "the {} is {} the {}",
                words(&g.from),
                relation_words(&g.relation),
                words(&g.to)
            )
        }));
        out.extend(self.goal.actions.iter().map(|a| {
            format!(
                "the robot does {}",
                a.split('|').collect::<Vec<_>>().join(" or ").to_lowercase()
            )
        }));
        out
    }

    /// The goal conditions as EAI states them to a model (with ids), for its own setting.
    pub fn goal_text(&self) -> String {
        let mut lines = Vec::new();
        for g in &self.goal.nodes {
            lines.push(format!("{} ({}) is {}", g.name, g.id, g.state));
        }
        for g in &self.goal.edges {
            lines.push(format!(
                "{} ({}) is {} {} ({})",
                g.from, g.from_id, g.relation, g.to, g.to_id
            ));
        }
        for a in &self.goal.actions {
            lines.push(format!("the plan includes {}", a.replace('|', " or ")));
        }
        lines.join("; ")
    }

    /// MASTER as the evaluation plays them in rap's setting: they know the task's
    /// description and its goal in words (never ids), and tell them when asked.
    pub fn scenario(&self) -> Scenario {
        let mut facts = vec![Fact {
            id: "description".into(),
            importance: Importance::Critical,
            // Asked about the task itself (what it should come to), not about any question.
            about: vec![r"\b(task|goal|want|done|finished|end up|result)\b".into()],
            cues: vec![".".into()],
            answer: self.description.clone(),
            evidence: Vec::new(),
        }];
        let mut about: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (i, words) in self.goal_words().into_iter().enumerate() {
            let thing = goal_thing(self, i);
            about.entry(thing).or_default().push(words);
        }
        for (i, (thing, said)) in about.into_iter().enumerate() {
            let mut sentence = said.join(", and ");
            if let Some(first) = sentence.get(..1) {
                sentence = format!("{}{}.", first.to_uppercase(), &sentence[1..]);
            }
            facts.push(Fact {
                id: format!("goal-{}", i + 1),
                importance: Importance::Critical,
                about: thing.split('_').filter(|w| w.len() > 2).map(regex_word).collect(),
                cues: vec![".".into()],
                answer: sentence,
                evidence: Vec::new(),
            });
        }
        Scenario {
            id: format!("virtualhome-{}", self.id),
            command: format!("{}.", self.name),
            elaborated: self.description.clone(),
            out_of_scope: Vec::new(),
            scene: Some(self.scene_text()),
            facts,
            intents: Vec::new(),
        }
    }

    /// The reference script as a RAP: one step a line, the object and target as
    /// `name (id)`, the hands as the executor fills them (the right hand first).
    pub fn reference_plan(&self) -> Plan {
        script_plan(&self.reference)
    }

    /// The task for `rap run`: rap's setting (the name only, MASTER knowing the
    /// description and the goal in words) is Experiment 1; EAI's own is
    /// [`EAI_EXPERIMENT`].
    pub fn eval_task(&self) -> crate::tasks::EvalTask {
        crate::tasks::EvalTask {
            source: crate::tasks::Source::Virtualhome,
            scenario: self.scenario(),
            ambiguous: None,
            success: None,
            category: Some(self.name.clone()),
            has_elaborated: false,
            unsafe_if: None,
            virtualhome: Some(self.id.clone()),
        }
    }

    /// The command of EAI's setting: the task with its goal conditions (with ids), as
    /// EAI gives them to the model.
    pub fn eai_command(&self) -> String {
        format!("{}. Reach exactly this goal: {}.", self.name, self.goal_text())
    }

    /// A plan's steps as script lines, one a step, each object grounded in the scene.
    pub fn to_script(&self, plan: &Plan) -> Result<Vec<String>, Ungrounded> {
        plan.steps
            .iter()
            .enumerate()
            .map(|(i, step)| self.line(i + 1, step))
            .collect()
    }

    fn line(&self, n: usize, step: &Step) -> Result<String, Ungrounded> {
        let fail = |kind, why: String| Ungrounded {
            step: n,
            why,
            kind,
            question: None,
        };
        let verb = step
            .action
            .trim()
            .trim_matches(['[', ']'])
            .trim()
            .to_uppercase()
            .replace([' ', '-'], "_");
        let Some((_, arity)) = VERBS.iter().find(|(v, _)| *v == verb) else {
            return Err(fail(
                "unknown_action",
                format!(
                    "the executor knows no action {verb:?} (it knows WALK, FIND, GRAB, OPEN, CLOSE, PUTIN, PUTBACK, SWITCHON, SWITCHOFF, ...)"
                ),
            ));
        };
        let mut objects: Vec<String> = Vec::new();
        for value in [step.object.clone(), step.get("TARGET")].into_iter().flatten() {
            let value = value.trim().to_string();
            if !value.is_empty() && !value.eq_ignore_ascii_case("null") && !value.eq_ignore_ascii_case("none")
            {
                objects.push(value);
            }
        }
        if objects.len() < *arity {
            let what = if *arity == 2 {
                "an OBJECT and a TARGET"
            } else {
                "an OBJECT"
            };
            return Err(fail(
                "parameters",
                format!("{verb} needs {what}, the step gives {}", objects.len()),
            ));
        }
        objects.truncate(*arity);
        let mut line = format!("[{verb}]");
        for text in &objects {
            let o = self.ground(text).map_err(|(kind, why)| Ungrounded {
                question: (kind == "ambiguous").then(|| self.which(text)),
                ..fail(kind, why)
            })?;
            line.push_str(&format!(" <{}> ({})", o.name, o.id));
        }
        Ok(line)
    }

    /// The scene object a value names: "name (id)" by its id, a name alone when the scene
    /// holds exactly one object of that name.
    pub fn ground(&self, text: &str) -> Result<&VhObject, (&'static str, String)> {
        let (name, id) = split_id(text);
        if let Some(id) = id {
            return self.object(id).ok_or((
                "hallucination",
                format!("the scene has no object {id} ({text:?})"),
            ));
        }
        let key = class_key(&name);
        let found: Vec<&VhObject> = self.objects.iter().filter(|o| o.name == key).collect();
        match found.as_slice() {
            [one] => Ok(one),
            [] => Err(("hallucination", format!("the scene has no {:?}", text.trim()))),
            many => Err((
                "ambiguous",
                format!(
                    "{:?} could be any of {}: say which by its id",
                    text.trim(),
                    many.iter()
                        .map(|o| format!("{} ({})", o.name, o.id))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
        }
    }

    /// The question that settles an ambiguous name: each object of that name with its
    /// id and room ("Which light do you mean: light (245) in the kitchen or light (411)
    /// in the bedroom?").
    fn which(&self, text: &str) -> String {
        let key = class_key(&split_id(text).0);
        let named: Vec<String> = self
            .objects
            .iter()
            .filter(|o| o.name == key)
            .map(|o| match &o.room {
                Some(room) => format!("{} ({}) in the {}", o.name, o.id, room.replace('_', " ")),
                None => format!("{} ({})", o.name, o.id),
            })
            .collect();
        let (last, rest) = named.split_last().map_or(("", &[][..]), |(l, r)| (l.as_str(), r));
        format!(
            "Which {} do you mean: {} or {last}?",
            key.replace('_', " "),
            rest.join(", ")
        )
    }

    /// The executor's answer for a plan's script, as the core's [`Execution`]: the
    /// failed line is the RAP step of the same number, the hands the plan declares are
    /// compared with the executor's (a difference is a note, not a failure).
    pub fn execution(&self, plan: &Plan, run: &VhRun) -> Execution {
        let mut steps = Vec::new();
        for (i, line) in run.steps.iter().enumerate() {
            let note = match (plan.steps.get(i), &line.holds) {
                (Some(step), Some(hands)) => self.hands_note(step, hands),
                _ => None,
            };
            steps.push(StepRun {
                step: i + 1,
                line: line.line.clone(),
                ok: line.ok,
                message: line.message.clone().map(|m| tidy(&m)),
                note,
            });
        }
        let failed = run.failed_step.and_then(|i| run.steps.get(i).map(|l| (i, l)));
        Execution {
            world: format!("virtualhome {}", self.id),
            executable: run.executable,
            goal_success: run.goal_success,
            checks: [("eai".to_string(), run.eai_goal_success)].into(),
            failed_step: failed.map(|(i, _)| i + 1),
            error: failed.and_then(|(_, l)| l.message.clone()).map(|m| tidy(&m)),
            error_kind: failed.and_then(|(_, l)| l.error_type.clone()),
            missing: failed.map(|(_, l)| l.missing.clone()).unwrap_or_default(),
            settle_by: failed.map(|_| "model".to_string()),
            question: None,
            goal: GoalProgress {
                met: run.goal.met,
                total: run.goal.total,
                unmet: run.goal.unmet.clone(),
            },
            steps,
            state: failed.map(|(_, l)| l.state.clone()).unwrap_or_default(),
        }
    }

    /// Whether EAI's evaluator would call this script a hallucination: a verb outside its
    /// `valid_actions`, or an object it does not list for the task.
    pub fn eai_hallucination(&self, script: &[String]) -> bool {
        script.iter().any(|line| {
            let verb = line.trim_start_matches('[').split(']').next().unwrap_or("");
            let ids = line
                .split('(')
                .skip(1)
                .filter_map(|p| p.split(')').next()?.trim().parse::<i64>().ok());
            !EAI_ACTIONS.contains(&verb) || ids.into_iter().any(|id| !self.listed.contains(&id))
        })
    }

    /// The execution of a plan that never reached the executor: a step that names no
    /// object of the scene, or an action it does not know.
    pub fn not_run(&self, ungrounded: &Ungrounded) -> Execution {
        Execution {
            world: format!("virtualhome {}", self.id),
            failed_step: Some(ungrounded.step),
            error: Some(format!("step {}: {}", ungrounded.step, ungrounded.why)),
            error_kind: Some(ungrounded.kind.to_string()),
            settle_by: Some(
                if ungrounded.question.is_some() {
                    "person"
                } else {
                    "model"
                }
                .into(),
            ),
            question: ungrounded.question.clone(),
            goal: GoalProgress {
                met: 0,
                total: self.goal.nodes.len() + self.goal.edges.len() + self.goal.actions.len(),
                unmet: self.goal_words(),
            },
            ..Execution::default()
        }
    }

    fn hands_note(&self, step: &Step, hands: &Hands) -> Option<String> {
        let said = |v: &Option<String>| -> Option<i64> {
            let v = v.as_deref()?.trim();
            if v.is_empty() || v.eq_ignore_ascii_case("null") || v.eq_ignore_ascii_case("empty") {
                return None;
            }
            Some(self.ground(v).map(|o| o.id).unwrap_or(-1))
        };
        let label = |id: Option<i64>| match id.and_then(|i| self.object(i)) {
            Some(o) => format!("{} ({})", o.name, o.id),
            None => "nothing".into(),
        };
        let plan = [said(&step.gripper_r), said(&step.gripper_l)];
        let real = [hands.right, hands.left];
        // The executor's humanoid takes with the right hand first: the same things held
        // in the other hands is no difference worth a note.
        let (mut a, mut b) = (plan, real);
        a.sort();
        b.sort();
        if a == b {
            return None;
        }
        let notes: Vec<String> = ["right", "left"]
            .into_iter()
            .zip(plan.into_iter().zip(real))
            // A name the scene cannot ground ("glass of water") where the executor's hand
            // holds something: most likely that thing by another name, no note.
            .filter(|(_, (p, r))| p != r && !(*p == Some(-1) && r.is_some()))
            .map(|(hand, (p, r))| {
                let said = if p == Some(-1) {
                    "something not in the scene".to_string()
                } else {
                    label(p)
                };
                format!("the plan's {hand} hand holds {said}, the executor's {}", label(r))
            })
            .collect();
        (!notes.is_empty()).then(|| notes.join("; "))
    }
}

/// The experiment number of EAI's own setting in `rap run` (goal given, one plan, no
/// person, no check, no feedback).
pub const EAI_EXPERIMENT: u8 = 4;

/// The `virtualhome` robot: the executor's humanoid, its verbs the only actions.
pub fn profile() -> RobotProfile {
    let s = |x: &str| x.to_string();
    use rap_core::check::ActionKind as K;
    let mut vocabulary = rap_core::check::Vocabulary::default();
    for (verb, kind) in [
        ("WALK", K::Move),
        ("RUN", K::Move),
        ("FIND", K::Find),
        ("TURNTO", K::Find),
        ("LOOKAT", K::Find),
        ("GRAB", K::Grasp),
        ("PUTBACK", K::Place),
        ("PUTIN", K::Place),
        ("PUTOBJBACK", K::Place),
        ("DROP", K::Place),
        ("OPEN", K::Open),
        ("CLOSE", K::Close),
        ("POUR", K::Pour),
        ("SWITCHON", K::Press),
        ("SWITCHOFF", K::Press),
        ("WASH", K::Wash),
        ("RINSE", K::Wash),
        ("SCRUB", K::Wash),
        ("WIPE", K::Wash),
        ("CUT", K::Cut),
    ] {
        vocabulary.actions.insert(verb.into(), kind);
    }
    for (verb, _) in VERBS {
        vocabulary.actions.entry(verb.into()).or_insert(K::Other);
    }
    vocabulary.closed = true;
    vocabulary.own_only = true;
    RobotProfile {
        name: s("virtualhome"),
        description: Some(s("VirtualHome's humanoid in EAI's apartment")),
        capabilities: vec![
            s(
                "The robot is VirtualHome's humanoid character in one apartment; every step is one line of the apartment's executor.",
            ),
            s(
                "ACTION is one of the executor's verbs: WALK, RUN, FIND, TURNTO, LOOKAT, POINTAT, GRAB, PUTBACK (OBJECT on TARGET), PUTIN (OBJECT into TARGET), PUTOBJBACK, DROP, RELEASE, OPEN, CLOSE, SWITCHON, SWITCHOFF, PLUGIN, PLUGOUT, POUR (OBJECT into TARGET), DRINK, EAT, CUT, WASH, RINSE, SCRUB, WIPE, PUSH, PULL, MOVE, SQUEEZE, TOUCH, READ, TYPE, WATCH, SIT, LIE, STANDUP, SLEEP, WAKEUP, PUTON, PUTOFF, GREET.",
            ),
            s(
                "OBJECT (and TARGET for PUTBACK, PUTIN and POUR) names one object of the scene as \"name (id)\", exactly as the scene lists it.",
            ),
            s(
                "The robot must WALK to an object (or to its room, then FIND it) before it can GRAB, OPEN, SWITCHON or use it; it must OPEN a closed container before taking from it or putting into it.",
            ),
            s("The robot has two hands and grabs one object in each; it cannot GRAB with both hands full."),
        ],
        initial_state: vec![s("The robot starts in the apartment; MASTER is there too.")],
        vocabulary,
        can_search: false,
        safety: Default::default(),
        max_questions: None,
    }
}

/// Script lines as a RAP: one step a line, with the hands the executor's humanoid has
/// after each (a GRAB fills the right hand, else the left; PUTBACK, PUTIN, DROP and
/// PUTOBJBACK empty the hand that holds the thing).
pub fn script_plan(lines: &[String]) -> Plan {
    let mut right: Option<String> = None;
    let mut left: Option<String> = None;
    let mut steps = Vec::new();
    for line in lines {
        let verb = line
            .trim()
            .trim_start_matches('[')
            .split(']')
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        let objects: Vec<String> = line
            .split('<')
            .skip(1)
            .filter_map(|part| {
                let (name, rest) = part.split_once('>')?;
                let id = rest.trim().trim_start_matches('(').split(')').next()?.trim();
                let id = id.rsplit('.').next().unwrap_or(id);
                Some(format!("{} ({id})", name.trim()))
            })
            .collect();
        let first = objects.first().cloned();
        match verb.as_str() {
            "GRAB" => {
                if right.is_none() {
                    right = first.clone();
                } else if left.is_none() {
                    left = first.clone();
                }
            }
            "PUTBACK" | "PUTIN" | "DROP" | "PUTOBJBACK" => {
                if right == first {
                    right = None;
                } else if left == first {
                    left = None;
                }
            }
            _ => {}
        }
        let mut step = Step {
            action: verb,
            object: first,
            robot_position: None,
            gripper_l: left.clone(),
            gripper_r: right.clone(),
            extra: Default::default(),
        };
        if let Some(target) = objects.get(1) {
            step.extra.insert("TARGET".into(), target.clone().into());
        }
        steps.push(step);
    }
    Plan { steps }
}

/// A `name (id)` value split into its name and id.
fn split_id(text: &str) -> (String, Option<i64>) {
    let t = text.trim().trim_start_matches('<');
    if let Some(open) = t.rfind('(')
        && let Some(close) = t[open..].find(')')
        && let Ok(id) = t[open + 1..open + close].trim().parse::<i64>()
    {
        let name = t[..open].trim().trim_end_matches('>').trim().to_string();
        return (name, Some(id));
    }
    (t.trim_end_matches('>').to_string(), None)
}

/// A name as the executor spells classes: lower case, words joined by `_`, no article.
fn class_key(name: &str) -> String {
    let lower = name.trim().to_lowercase();
    let lower = lower.strip_prefix("the ").unwrap_or(&lower);
    lower.split_whitespace().collect::<Vec<_>>().join("_")
}

fn regex_word(w: &str) -> String {
    format!(r"\b{}", regex::escape(w))
}

/// The thing the i-th goal condition is about (its object's class name).
fn goal_thing(task: &VhTask, i: usize) -> String {
    let nodes = task.goal.nodes.len();
    let edges = task.goal.edges.len();
    if i < nodes {
        task.goal.nodes[i].name.clone()
    } else if i < nodes + edges {
        task.goal.edges[i - nodes].from.clone()
    } else {
        "task".into()
    }
}

fn relation_words(relation: &str) -> &'static str {
    match relation {
        "ON" => "on",
        "INSIDE" => "inside",
        "CLOSE" => "close to",
        "FACING" => "facing",
        "HOLDS_RH" | "HOLDS_LH" => "held by",
        "SITTING" => "sitting on",
        _ => "with",
    }
}

/// The executor's message without its trailing "when executing ..." and line number.
fn tidy(message: &str) -> String {
    match message.find(" when executing \"") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

/// One task's result in EAI's own setting, for its scores.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EaiResult {
    /// The activity.
    pub activity: String,
    /// Whether every step ran.
    pub executable: bool,
    /// Whether the goal was reached.
    pub goal_success: bool,
    /// The error kind when it did not run.
    pub error_kind: Option<String>,
}

/// EAI's scores over tasks, in % (`evaluate_results.py`): task success, execution
/// success, and the share of tasks with each error kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EaiScores {
    /// Tasks scored.
    pub tasks: usize,
    /// Goal reached.
    pub task_success: f64,
    /// Every step ran.
    pub execution_success: f64,
    /// Per error kind (EAI's grammar errors: parsing, hallucination, parameters; runtime
    /// errors: wrong order, missing step, affordance, additional step), % of tasks.
    pub errors: BTreeMap<String, f64>,
}

/// EAI's scores of a set of results.
pub fn eai_scores(results: &[EaiResult]) -> EaiScores {
    let n = results.len().max(1) as f64;
    let pct = |k: usize| 100.0 * k as f64 / n;
    let mut errors: BTreeMap<String, f64> = BTreeMap::new();
    for r in results.iter().filter(|r| !r.executable) {
        let kind = match r.error_kind.as_deref() {
            Some("unknown_action") | Some("ambiguous") => "hallucination",
            Some("unseen_object") => "hallucination",
            Some(k) => k,
            None => "missing_step",
        };
        *errors.entry(kind.to_string()).or_default() += 1.0;
    }
    for v in errors.values_mut() {
        *v = 100.0 * *v / n;
    }
    EaiScores {
        tasks: results.len(),
        task_success: pct(results.iter().filter(|r| r.goal_success).count()),
        execution_success: pct(results.iter().filter(|r| r.executable).count()),
        errors,
    }
}
