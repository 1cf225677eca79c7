//! Prompt building. The `paper` strategy: one system prompt with the paper's five parts
//! (Role, Prerequisites, Process, Output, Example) and the whole chat each round.

use crate::model::{ChatMessage, Role};
use crate::plan::Plan;
use crate::profile::RobotProfile;
use serde::{Deserialize, Serialize};

/// How prompts are built and replies requested.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Strategy {
    /// Faithful to the paper: five-part system prompt, whole history, free-text reply.
    Paper,
    /// The project's own: a short prompt, a structured JSON reply, and each round only the
    /// command, a ledger of what the person said and the last plan.
    Compact,
}

impl Strategy {
    /// The name used on the command line and in logs.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Paper => "paper",
            Strategy::Compact => "compact",
        }
    }
}

impl std::str::FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(Strategy::Paper),
            "compact" => Ok(Strategy::Compact),
            other => Err(format!("unknown strategy '{other}' (known: paper, compact)")),
        }
    }
}

const ROLE: &str = "\
You plan the actions of a household robot. MASTER gives the robot a short command. Your job \
is to turn it into a Robot Action Plan (RAP) precise enough for the robot to carry out \
without guessing. A short command leaves things out, so you also work out what the robot \
still does not know and ask MASTER about it, then improve the RAP with the answers.";

const PROCESS: &str = "\
Every reply has exactly three parts, in this order, each starting with its label on a line \
of its own:

a) RAP
Write the full, revised RAP as a JSON list (the format is under Output). Base it on the \
command and on everything MASTER has answered so far. The first time, you only have the \
command. Make every step unambiguous for the robot. Do not add tasks MASTER did not ask \
for.

b) Analysis
Think step by step about what the robot would still lack to carry out this RAP: where \
things are, how much, how long, which tool, where the result goes. List the information \
that should be added. If nothing is missing, write only: none

c) Questions
Ask MASTER for the information you listed in b), one numbered question per line. Several \
questions at once are fine; ask only what matters for doing the task. MASTER may answer \
some, all or none of them; when MASTER declines, decide sensibly yourself and do not ask \
the same thing again. If you have no questions, write only: none";

const OUTPUT: &str = "\
The RAP is a JSON list of steps in the order the robot does them. Every step is an object \
with these keys:
- \"ACTION\": the kind of motion (for example MOVE, FIND, GRASP, PLACE, OPEN, CLOSE, POUR, \
CUT, WAIT, GIVE);
- \"OBJECT\": what the motion acts on (null when nothing);
- \"ROBOT POSITION\": where the robot is during the step;
- \"GRIPPER_L\" and \"GRIPPER_R\": what the left and the right hand hold after the step \
(null when the hand is empty).
Add further keys to a step when it needs them (for example \"TIME\", \"LOCATION\", \
\"AMOUNT\"). Write the list inside a ```json code block.";

const EXAMPLE_DRINK: &str = r#"Command: Get me an energy drink from the refrigerator in the kitchen.

a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "OPEN", "OBJECT": "refrigerator door", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "energy drink", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "GRASP", "OBJECT": "energy drink", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "energy drink"},
  {"ACTION": "CLOSE", "OBJECT": "refrigerator door", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "energy drink"},
  {"ACTION": "MOVE", "OBJECT": "living room", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "energy drink"},
  {"ACTION": "GIVE", "OBJECT": "energy drink", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}
]
```

b) Analysis
1. The refrigerator may hold several drinks; the robot needs the brand or the look of the can.
2. It is not said whether MASTER wants it opened or handed over closed.
Information to add: the brand of the energy drink; whether to open it.

c) Questions
1. Which energy drink should I bring (brand or colour of the can)?
2. Shall I open the can before I give it to you?

MASTER: 1. The blue can from Monster. 2. I don't know, decide yourself.

a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "OPEN", "OBJECT": "refrigerator door", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "blue Monster energy drink can", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "refrigerator"},
  {"ACTION": "GRASP", "OBJECT": "blue Monster energy drink can", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "energy drink can"},
  {"ACTION": "CLOSE", "OBJECT": "refrigerator door", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "energy drink can"},
  {"ACTION": "MOVE", "OBJECT": "living room", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "energy drink can"},
  {"ACTION": "GIVE", "OBJECT": "energy drink can", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null, "NOTE": "hand it over unopened"}
]
```

b) Analysis
none

c) Questions
none"#;

const EXAMPLE_MILK: &str = r#"Command: Make banana milk.

a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "banana", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "GRASP", "OBJECT": "banana", "ROBOT POSITION": "kitchen", "GRIPPER_L": "banana", "GRIPPER_R": null},
  {"ACTION": "PUT_IN", "OBJECT": "blender", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "milk", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "GRASP", "OBJECT": "milk", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "POUR", "OBJECT": "blender", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "PLACE", "OBJECT": "milk", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "BLEND", "OBJECT": "blender", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
]
```

b) Analysis
1. Where the banana, the milk and the blender are is unknown.
2. The amount of milk and the blending time are not given.
3. How the drink is served is not given.
Information to add: locations of banana, milk and blender; amount of milk; blending time; serving.

c) Questions
1. Where are the bananas, the milk and the blender?
2. How much milk, and how long should I blend?
3. How should I serve it?

MASTER: 1. Bananas are in the fruit basket on the table, the milk in the refrigerator, the blender on the counter. 2. 200 ml, blend for 30 seconds. 3. (no answer)

a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "banana", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "fruit basket on the table"},
  {"ACTION": "GRASP", "OBJECT": "banana", "ROBOT POSITION": "kitchen", "GRIPPER_L": "banana", "GRIPPER_R": null},
  {"ACTION": "MOVE", "OBJECT": "kitchen counter", "ROBOT POSITION": "kitchen", "GRIPPER_L": "banana", "GRIPPER_R": null},
  {"ACTION": "PUT_IN", "OBJECT": "blender", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "MOVE", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "OPEN", "OBJECT": "refrigerator door", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "GRASP", "OBJECT": "milk", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "CLOSE", "OBJECT": "refrigerator door", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "MOVE", "OBJECT": "kitchen counter", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "POUR", "OBJECT": "blender", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": "milk", "AMOUNT": "200 ml"},
  {"ACTION": "MOVE", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "OPEN", "OBJECT": "refrigerator door", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": "milk"},
  {"ACTION": "PLACE", "OBJECT": "milk", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "refrigerator"},
  {"ACTION": "CLOSE", "OBJECT": "refrigerator door", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "MOVE", "OBJECT": "kitchen counter", "ROBOT POSITION": "refrigerator", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "BLEND", "OBJECT": "blender", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "30 seconds"},
  {"ACTION": "GRASP", "OBJECT": "blender jug", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": "blender jug"},
  {"ACTION": "POUR", "OBJECT": "glass", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": "blender jug", "AMOUNT": "all of it"},
  {"ACTION": "PLACE", "OBJECT": "blender jug", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "blender base"},
  {"ACTION": "GRASP", "OBJECT": "glass of banana milk", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": "glass of banana milk"},
  {"ACTION": "MOVE", "OBJECT": "living room", "ROBOT POSITION": "kitchen counter", "GRIPPER_L": null, "GRIPPER_R": "glass of banana milk"},
  {"ACTION": "GIVE", "OBJECT": "glass of banana milk", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}
]
```

b) Analysis
none

c) Questions
none"#;

/// Added to the paper's Process when questions carry their importance (not in the paper;
/// the `compact` strategy always asks for it). Each word says what goes wrong without the
/// answer, so that the words sort: a question budget spends on the first.
const IMPORTANCE: &str = "\
Start each question with its importance in square brackets, by what goes wrong if the robot \
guesses: [critical] when a wrong guess ruins the task or does harm (the wrong thing used or \
brought, food spoiled, something broken or soiled), [useful] when a wrong guess still gives \
MASTER something usable, [optional] for a taste the robot can settle itself. End each \
question with what you will do if MASTER does not answer (for example: [optional] Soft or \
firm? Otherwise I will cook them soft.).";

/// The paper's word on how many questions to ask, which a question budget replaces.
const SEVERAL: &str = "Several questions at once are fine; ask only what matters for doing the task.";

/// What the model is told of the question budget: how many questions MASTER answers in
/// all, and what a question is worth.
pub fn budget_rule(max_questions: u32) -> String {
    match max_questions {
        0 => "MASTER will answer no questions for this task: settle everything yourself, write it in the \
              steps, mark each choice in the step's \"ASSUMED\" key and ask nothing."
            .to_string(),
        n => format!(
            "MASTER will answer at most {n} question{} in all for this task, so ask only what a wrong guess \
             would ruin, the most important first, one thing per question; never what the scene, a \
             search of the home or common sense settles. Settle everything else yourself: write it in \
             the step and mark it in the step's \"ASSUMED\" key.",
            if n == 1 { "" } else { "s" }
        ),
    }
}

/// The paper's two examples with their questions marked as [`IMPORTANCE`] asks (each
/// with its importance and its default), so that the examples show what the rule says.
fn marked_examples(drink: &str, milk: &str) -> (String, String) {
    const MARKS: [(&str, &str); 5] = [
        (
            "1. Which energy drink should I bring (brand or colour of the can)?",
            "1. [critical] Which energy drink should I bring (brand or colour of the can)? Otherwise I will bring the first one I see.",
        ),
        (
            "2. Shall I open the can before I give it to you?",
            "2. [optional] Shall I open the can before I give it to you? Otherwise I will hand it over closed.",
        ),
        (
            "1. Where are the bananas, the milk and the blender?",
            "1. [useful] Where are the bananas, the milk and the blender? Otherwise I will search the kitchen for them.",
        ),
        (
            "2. How much milk, and how long should I blend?",
            "2. [useful] How much milk, and how long should I blend? Otherwise I will use 200 ml and blend for 30 seconds.",
        ),
        (
            "3. How should I serve it?",
            "3. [optional] How should I serve it? Otherwise I will pour it into a glass and bring it to you.",
        ),
    ];
    let (mut d, mut m) = (drink.to_string(), milk.to_string());
    for (plain, marked) in MARKS {
        d = d.replace(plain, marked);
        m = m.replace(plain, marked);
    }
    (d, m)
}

/// The `paper` strategy's system prompt for a robot profile and an optional scene;
/// `importance` asks for each question's importance and default as well, and a question
/// budget is told (it implies the importance: the budget spends on the most important).
pub fn paper_system_prompt(
    profile: &RobotProfile,
    scene: Option<&str>,
    importance: bool,
    max_questions: Option<u32>,
) -> String {
    // A budget replaces the paper's "several questions at once are fine".
    let mut process = match max_questions {
        Some(n) => PROCESS.replace(SEVERAL, &budget_rule(n)),
        None => PROCESS.to_string(),
    };
    let marked = importance || max_questions.is_some_and(|n| n > 0);
    let (drink, milk) = if marked {
        process.push('\n');
        process.push_str(IMPORTANCE);
        marked_examples(EXAMPLE_DRINK, EXAMPLE_MILK)
    } else {
        (EXAMPLE_DRINK.to_string(), EXAMPLE_MILK.to_string())
    };
    format!(
        "# Role\n{ROLE}\n\n# Prerequisites\n{}\n\n# Process\n{process}\n\n# Output\n{OUTPUT}\n\n\
         # Example 1\n{drink}\n\n# Example 2\n{milk}\n",
        profile.prerequisites(scene)
    )
}

/// The heading of what the household's memory tells the model.
const TOLD_BEFORE: &str = "What MASTER has told before, in earlier sessions (use it; do not ask it again; \
an item marked \"to confirm\" may have changed: if the plan depends on it, ask MASTER whether it still holds):";

/// The first user message: the command, with what MASTER has told before, when anything
/// is.
fn first_message(command: &str, told_before: &[String]) -> ChatMessage {
    let mut text = format!("Command: {}", command.trim());
    if !told_before.is_empty() {
        text.push_str(&format!("\n\n{TOLD_BEFORE}\n"));
        for line in told_before {
            text.push_str(&format!("- {line}\n"));
        }
    }
    ChatMessage::new(Role::User, text.trim_end().to_string())
}

/// The heading of what the calibrated options settled before the first plan.
const SETTLED: &str = "Settled before planning (the calibrated options leave one meaning):";

/// The first message of the paper strategy with what was settled before planning: the
/// calibrated options' one meaning, or the question put to MASTER and the answer.
pub fn opening_message(
    command: &str,
    told_before: &[String],
    settled: Option<&str>,
    asked: Option<&QA>,
) -> ChatMessage {
    let mut text = first_message(command, told_before).content;
    if let Some(s) = settled {
        text.push_str(&format!("\n\n{SETTLED} {s}"));
    }
    if let Some(qa) = asked {
        text.push_str(&format!(
            "\n\nBefore planning, MASTER was asked: {}\nMASTER answered: {}",
            qa.question,
            qa.answer.as_deref().unwrap_or(REFUSAL_TEXT)
        ));
    }
    ChatMessage::new(Role::User, text)
}

/// One answer of the person to one question, for building the next message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QA {
    /// The question as asked.
    pub question: String,
    /// The answer, or `None` when the person declined.
    pub answer: Option<String>,
    /// Whether the world check asked it (with `--check-asks`), not the model: the model
    /// is told so.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_check: bool,
    /// The remembered fact the question asked the person to confirm, when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirms: Option<i64>,
    /// Whether the answer came from the household's memory, not from the person now.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub remembered: bool,
}

/// The text a declined question is passed on with, so the model decides by itself.
pub const REFUSAL_TEXT: &str =
    "(no answer: MASTER does not know or leaves it to you; decide sensibly yourself)";

/// What the model is told besides the answers: which of its questions were not put to
/// MASTER and why, and which facts the world check finds the plan leaves unstated.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RoundNotes {
    /// Each question not asked, with why, in words.
    pub not_asked: Vec<(String, String)>,
    /// What the world check finds missing, one line a fact.
    pub unstated: Vec<String>,
    /// Remembered facts told now: what MASTER said in earlier sessions, one line each.
    pub told_before: Vec<String>,
    /// What the calibrated options settled before the first plan, when they did.
    pub settled: Option<String>,
    /// How many more questions MASTER answers, when a budget limits them.
    pub questions_left: Option<u32>,
    /// Steps of the last plan that cannot work as written, sent with the answers.
    pub repair: Option<String>,
}

impl RoundNotes {
    /// Whether there is nothing to tell.
    pub fn is_empty(&self) -> bool {
        self.not_asked.is_empty()
            && self.unstated.is_empty()
            && self.told_before.is_empty()
            && self.settled.is_none()
            && self.questions_left.is_none()
            && self.repair.is_none()
    }

    /// The notes as text, empty when there are none.
    pub fn text(&self) -> String {
        let mut text = String::new();
        if let Some(s) = &self.settled {
            text.push_str(&format!("\n{SETTLED} {s}\n"));
        }
        if !self.told_before.is_empty() {
            text.push_str(&format!("\n{TOLD_BEFORE}\n"));
            for line in &self.told_before {
                text.push_str(&format!("- {line}\n"));
            }
        }
        if !self.not_asked.is_empty() {
            text.push_str("\nYour questions not put to MASTER:\n");
            for (q, why) in &self.not_asked {
                text.push_str(&format!("- {q} ({why})\n"));
            }
        }
        if !self.unstated.is_empty() {
            text.push_str(
                "\nThe world check finds facts your plan leaves unstated. For each, either ask MASTER \
                 about it among your questions, in your own words, or choose a sensible value, write it \
                 in the step and mark it in the step's \"ASSUMED\" key:\n",
            );
            for f in &self.unstated {
                text.push_str(&format!("- {f}\n"));
            }
        }
        if let Some(r) = &self.repair {
            text.push_str(&format!("\nBesides: {}.\n", crate::text::capitalised(r)));
        }
        match self.questions_left {
            Some(0) => text.push_str(
                "\nMASTER will answer no more questions: settle what is still open yourself, write it in the \
                 steps and mark it in their \"ASSUMED\" key, and ask nothing.\n",
            ),
            Some(1) => text.push_str("\nMASTER will answer at most 1 more question.\n"),
            Some(n) => text.push_str(&format!("\nMASTER will answer at most {n} more questions.\n")),
            None => {}
        }
        text
    }
}

/// The user message that carries the person's answers back to the model, with what it
/// should know of the round besides them.
pub fn answers_message(answers: &[QA], notes: &RoundNotes) -> ChatMessage {
    let mut text = String::new();
    if !answers.is_empty() {
        text.push_str("MASTER answers:\n");
    }
    for (i, qa) in answers.iter().enumerate() {
        let a = qa.answer.as_deref().unwrap_or(REFUSAL_TEXT);
        let who = if qa.from_check {
            " (asked by the world check, not by you)"
        } else if qa.remembered {
            " (answered from what MASTER told before)"
        } else {
            ""
        };
        text.push_str(&format!("{}. Q{who}: {}\n   A: {}\n", i + 1, qa.question, a));
    }
    text.push_str(&notes.text());
    text.push('\n');
    text.push_str(revise_line(Strategy::Paper));
    ChatMessage::new(Role::User, text.trim_start().to_string())
}

/// The user message that carries the person's corrections of the model's own choices
/// (shown to the person numbered), for one more plan and no more questions.
pub fn corrections_message(strategy: Strategy, chosen: &[crate::reply::Chosen], answer: &str) -> String {
    let mut text = String::from("MASTER looked at what you chose yourself:\n");
    for (i, c) in chosen.iter().enumerate() {
        text.push_str(&format!("{}. {}\n", i + 1, c.text));
    }
    text.push_str(&format!(
        "MASTER says: {}\n\nChange what MASTER corrects, keep the rest (still marked ASSUMED); MASTER will \
         answer no more questions.\n{}",
        answer.trim(),
        revise_line(strategy)
    ));
    text
}

/// The user message sent when the person rejects the final plan, with their reason.
pub fn rejection_message(strategy: Strategy, reason: &str) -> String {
    format!(
        "MASTER rejected this RAP before the robot ran it. Reason: {}\n\n{}",
        reason.trim(),
        revise_line(strategy)
    )
}

/// The last line of a message that asks for the plan again after the session had ended
/// (a rejection, a failed run), in the strategy's reply form.
pub fn revise_line(strategy: Strategy) -> &'static str {
    match strategy {
        Strategy::Paper => "Write the revised a) RAP, b) Analysis and c) Questions.",
        Strategy::Compact => "Revise the plan accordingly and reply with the JSON object.",
    }
}

/// The user message sent when a reply held no usable plan, saying what was wrong.
pub fn repair_message(problem: &str) -> ChatMessage {
    ChatMessage::new(
        Role::User,
        format!(
            "Your last reply could not be used: {problem}. Reply again with all three parts: \
             a) RAP as a JSON list of step objects with the keys ACTION, OBJECT, ROBOT POSITION, \
             GRIPPER_L and GRIPPER_R inside a ```json code block, b) Analysis, c) Questions."
        ),
    )
}

const COMPACT_RULES: &str = "\
Each time, reply with one JSON object and nothing else:
{\"plan\": [steps], \"analysis\": text, \"missing\": [text], \"questions\": [{\"question\", \"importance\", \"reason\", \"default\"}]}
- plan: the full, revised RAP. Each step has \"ACTION\" (MOVE, FIND, GRASP, PLACE, OPEN, CLOSE, POUR, CUT, \
COOK, WAIT, GIVE, ...), \"OBJECT\", \"ROBOT POSITION\", \"GRIPPER_L\", \"GRIPPER_R\" (what each hand holds \
after the step; null when empty), and optionally \"TIME\", \"LOCATION\", \"AMOUNT\", \"CUT_SIZE\", \
\"NOTE\", \"ASSUMED\" or another key the step needs.
- A hand holds one thing at a time; it must be empty to grasp. Open closed containers (refrigerator, \
drawer) before taking things out and close them after. FIND an object before grasping it unless its \
place is known.
- analysis: briefly, what the robot still lacks to carry out the plan (where things are, how much, how \
long, which tool, where the result goes).
- missing: those items as a list; [] when nothing is missing.
- questions: one thing each, only what MASTER alone can answer. importance, by what goes wrong if the \
robot guesses: \"critical\" (a wrong guess ruins the task or does harm: the wrong thing used or brought, \
food spoiled, something broken or soiled), \"useful\" (a wrong guess still gives MASTER something usable) \
or \"optional\" (a taste the robot can settle). reason says why you ask; default says what you will do \
if MASTER does not answer (\"I will use the frying pan\"). Never ask again what MASTER already answered \
or declined; for declined items use your default. [] when nothing is missing.
- Where you settle something with a default instead of asking (a preference, a declined item), say so \
in the step: \"ASSUMED\": what you assumed.
- Plan only what was asked: no extra dishes or tasks.";

/// The `compact` strategy's system prompt: role, prerequisites and the reply rules, short,
/// with the question budget when there is one.
pub fn compact_system_prompt(
    profile: &RobotProfile,
    scene: Option<&str>,
    max_questions: Option<u32>,
) -> String {
    let budget = max_questions.map_or_else(String::new, |n| format!("- {}\n", budget_rule(n)));
    format!(
        "You plan the actions of a household robot for MASTER's command as a Robot Action Plan (RAP), \
         precise enough to carry out without guessing, and ask MASTER for what is missing.\n\n\
         Robot and home:\n{}\n\n{COMPACT_RULES}\n{budget}",
        profile.prerequisites(scene)
    )
}

/// The one user message of a `compact` round: the command, the ledger of what MASTER
/// said (declined items too), the notes of the round and the last plan.
pub fn compact_state_message(
    command: &str,
    ledger: &[QA],
    notes: &RoundNotes,
    last_plan: Option<&Plan>,
) -> ChatMessage {
    let mut text = format!("Command: {}\n", command.trim());
    if !ledger.is_empty() {
        text.push_str("\nMASTER has said:\n");
        for qa in ledger {
            let who = if qa.from_check {
                " (the world check asked)"
            } else if qa.remembered {
                " (told before)"
            } else {
                ""
            };
            match &qa.answer {
                Some(a) => text.push_str(&format!("- {}{who} -> {}\n", qa.question, a)),
                None => text.push_str(&format!(
                    "- {}{who} -> (declined: choose yourself)\n",
                    qa.question
                )),
            }
        }
    }
    text.push_str(&notes.text());
    if let Some(plan) = last_plan {
        text.push_str(&format!("\nYour last plan:\n{}\n", plan.to_json_text()));
        text.push_str("\nRevise the plan with what MASTER said and reply with the JSON object.");
    } else {
        text.push_str("\nReply with the JSON object.");
    }
    ChatMessage::new(Role::User, text)
}

/// The repair message for a structured reply that had no usable plan.
pub fn compact_repair_message(problem: &str) -> ChatMessage {
    ChatMessage::new(
        Role::User,
        format!(
            "Your last reply could not be used: {problem}. Reply with only the JSON object \
             {{\"plan\": [...], \"analysis\": \"...\", \"missing\": [...], \"questions\": [...]}}, \
             where every plan step has ACTION, OBJECT, ROBOT POSITION, GRIPPER_L and GRIPPER_R."
        ),
    )
}
