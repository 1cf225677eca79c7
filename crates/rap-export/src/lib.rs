//! Exports of a Robot Action Plan for robot software, as pure functions: a
//! BehaviorTree.CPP v4 tree ([`to_behavior_tree`]), PDDL ([`to_pddl`]) and a JSON
//! envelope ([`Envelope`]). Reading what to export (a RAP, a `--json` result, a session log) is
//! [`plan_from_text`].

#![warn(missing_docs)]

pub mod pddl;

pub use pddl::{PddlFiles, to_pddl};
use quick_xml::Writer;
use quick_xml::events::{BytesDecl, BytesEnd, BytesStart, Event};
use rap_core::Plan;
use rap_core::check::Vocabulary;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// A name BehaviorTree.CPP accepts for a node ID or a port: letters, digits and `_`,
/// starting with a letter (`ROBOT POSITION` → `ROBOT_POSITION`, `2nd` → `P_2nd`). `name`
/// and `ID` are a node's own attributes, so keys of those names become `name_` / `ID_`.
pub fn bt_name(key: &str) -> String {
    let mut out: String = key
        .trim()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !out.starts_with(|c: char| c.is_ascii_alphabetic()) {
        out.insert_str(0, "P_");
    }
    if out == "name" || out == "ID" {
        out.push('_');
    }
    out
}

/// A step value as a port's text: strings as they are, `null` as empty, anything else
/// as JSON.
fn port_text(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The plan as a BehaviorTree.CPP v4 XML document: one `BehaviorTree` (`tree_id`) whose
/// `Sequence` holds one action per step (its ACTION as the node ID, every key as an
/// input port), and a `TreeNodesModel` that declares each action ID with the ports it
/// is given, so that Groot2 opens the file and BehaviorTree.CPP loads it once the robot
/// registers those actions. Every attribute is escaped.
pub fn to_behavior_tree(plan: &Plan, tree_id: &str) -> String {
    let tree_id = bt_name(tree_id);
    // Each action ID with the ports its steps use, in first-seen order.
    let mut models: Vec<(String, Vec<String>)> = Vec::new();
    let steps: Vec<(String, Vec<(String, String)>)> = plan
        .steps
        .iter()
        .map(|step| {
            // The step as the RAP writes it: the core keys, then the extras in order.
            let v = serde_json::to_value(step).unwrap_or(Value::Null);
            let fields = v
                .as_object()
                .into_iter()
                .flatten()
                .filter(|(k, _)| *k != "ACTION");
            // Two keys may make one name ("ROBOT POSITION", "ROBOT_POSITION"): the second
            // gets a number, since an XML element cannot repeat an attribute.
            let mut ports: Vec<(String, String)> = Vec::new();
            for (k, value) in fields {
                let base = bt_name(k);
                let mut name = base.clone();
                let mut n = 2;
                while ports.iter().any(|(p, _)| *p == name) {
                    name = format!("{base}_{n}");
                    n += 1;
                }
                ports.push((name, port_text(value)));
            }
            let id = bt_name(if step.action.trim().is_empty() {
                "UNNAMED"
            } else {
                &step.action
            });
            match models.iter_mut().find(|(m, _)| *m == id) {
                Some((_, known)) => {
                    for (p, _) in &ports {
                        if !known.contains(p) {
                            known.push(p.clone());
                        }
                    }
                }
                None => models.push((id.clone(), ports.iter().map(|(p, _)| p.clone()).collect())),
            }
            (id, ports)
        })
        .collect();

    let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
    // Writing to a Vec cannot fail, so the results are not looked at.
    let _ = w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)));
    let mut root = BytesStart::new("root");
    root.push_attribute(("BTCPP_format", "4"));
    root.push_attribute(("main_tree_to_execute", tree_id.as_str()));
    let _ = w.write_event(Event::Start(root));
    let mut tree = BytesStart::new("BehaviorTree");
    tree.push_attribute(("ID", tree_id.as_str()));
    let _ = w.write_event(Event::Start(tree));
    let _ = w.write_event(Event::Start(BytesStart::new("Sequence")));
    for (n, (id, ports)) in steps.iter().enumerate() {
        let mut node = BytesStart::new(id.as_str());
        let label = format!("step {}", n + 1);
        node.push_attribute(("name", label.as_str()));
        for (p, v) in ports {
            node.push_attribute((p.as_str(), v.as_str()));
        }
        let _ = w.write_event(Event::Empty(node));
    }
    let _ = w.write_event(Event::End(BytesEnd::new("Sequence")));
    let _ = w.write_event(Event::End(BytesEnd::new("BehaviorTree")));
    let _ = w.write_event(Event::Start(BytesStart::new("TreeNodesModel")));
    for (id, ports) in &models {
        let mut action = BytesStart::new("Action");
        action.push_attribute(("ID", id.as_str()));
        let _ = w.write_event(Event::Start(action));
        for p in ports {
            let mut port = BytesStart::new("input_port");
            port.push_attribute(("name", p.as_str()));
            port.push_attribute(("type", "std::string"));
            let _ = w.write_event(Event::Empty(port));
        }
        let _ = w.write_event(Event::End(BytesEnd::new("Action")));
    }
    let _ = w.write_event(Event::End(BytesEnd::new("TreeNodesModel")));
    let _ = w.write_event(Event::End(BytesEnd::new("root")));
    let mut xml = String::from_utf8(w.into_inner()).unwrap_or_default();
    xml.push('\n');
    xml
}

/// The plan with what a robot's software needs to know about it: the command, what the
/// person answered, the model and when. `rap schema --envelope` prints its JSON Schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Envelope {
    /// The layout of this object; changes only with a new version number.
    pub format: String,
    /// The command the plan is for.
    pub command: String,
    /// The plan (as `rap schema` describes it).
    pub plan: Plan,
    /// The questions asked and what the person said (`null`: declined).
    pub answers: Vec<Answer>,
    /// The model that made the plan, when known.
    pub model: Option<String>,
    /// When the session ended, as an HTTP date (`Sun, 13 Dec 2026 21:20:06 GMT`), when
    /// the file says.
    pub time: Option<String>,
}

/// One question and its answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Answer {
    /// The question.
    pub question: String,
    /// The answer, `null` when the person left it to the robot.
    pub answer: Option<String>,
}

/// The envelope's format version.
pub const ENVELOPE_FORMAT: &str = "rap-plan-envelope/1";

/// The JSON Schema of [`Envelope`].
pub fn envelope_schema() -> Value {
    serde_json::to_value(schemars::schema_for!(Envelope)).unwrap_or(Value::Null)
}

/// The questions of a `rap plan --json` result (or a session's outcome) and what the
/// person said to each (`None`: declined).
pub fn answers_of(result: &Value) -> Vec<Answer> {
    result
        .get("questions")
        .and_then(Value::as_array)
        .map(|qs| {
            qs.iter()
                .map(|q| Answer {
                    question: q
                        .get("text")
                        .and_then(Value::as_str)
                        .unwrap_or_default()
                        .to_string(),
                    answer: q.get("answer").and_then(Value::as_str).map(str::to_string),
                })
                .collect()
        })
        .unwrap_or_default()
}

/// What a file to export held: the plan, and what else it said about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// The plan to export: the final one (or, from a failed session, none).
    pub plan: Plan,
    /// The command, when the file says.
    pub command: Option<String>,
    /// Questions and answers, when the file has them.
    pub answers: Vec<Answer>,
    /// The model, when the file says.
    pub model: Option<String>,
    /// When the session ended (a session log's last event), as an HTTP date.
    pub time: Option<String>,
    /// What the person decided at review, as the file says.
    pub approval: Approval,
}

/// Whether the person let a plan leave for a robot, as the file to export says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Approval {
    /// A bare RAP: a file the user wrote or picked, so theirs to export.
    NotApplicable,
    /// A session's final plan that nobody reviewed.
    NotReviewed,
    /// Approved, as the model made it or edited.
    Approved,
    /// Rejected at review: never exported.
    Rejected,
}

/// Reads what to export from a file's text: a RAP (a JSON list of steps), a `rap plan
/// --json` result (its `final_plan`), or a session log (one JSON event a line; its
/// `finished` event's final plan). A session without a final plan is refused: a plan
/// the session did not finish is never exported. What the review decided is in
/// [`Source::approval`], for the caller's gate.
pub fn plan_from_text(text: &str) -> Result<Source, String> {
    let from_result = |v: &Value, model: Option<String>| -> Result<Source, String> {
        let Some(plan) = v.get("final_plan").filter(|p| !p.is_null()) else {
            // Why there is none, in the session's own words: an unsafe plan the rules
            // refused, a failure, an interruption.
            let finished = v.get("finished").and_then(Value::as_str).unwrap_or("");
            let failure = v
                .get("failure")
                .and_then(Value::as_str)
                .map(|f| f.trim().trim_end_matches('.'));
            return Err(match (finished, failure) {
                ("unsafe", Some(why)) => {
                    format!("it holds no final plan: the safety rules refused it ({why})")
                }
                ("unsafe", None) => "it holds no final plan: the safety rules refused it".into(),
                (_, Some(why)) if !why.is_empty() => format!(
                    "it holds no final plan: the session ended {} ({why})",
                    finished.replace('_', " ")
                ),
                _ => "it holds no final plan (the session did not finish with one)".into(),
            });
        };
        let plan: Plan =
            serde_json::from_value(plan.clone()).map_err(|e| format!("its final plan is not a RAP: {e}"))?;
        let answers = answers_of(v);
        let approval = match v.pointer("/review/decision").and_then(Value::as_str) {
            Some("rejected") => Approval::Rejected,
            Some(_) => Approval::Approved,
            None => Approval::NotReviewed,
        };
        Ok(Source {
            plan,
            command: v.get("command").and_then(Value::as_str).map(str::to_string),
            answers,
            model: model.or_else(|| v.get("model").and_then(Value::as_str).map(str::to_string)),
            time: None,
            approval,
        })
    };
    let trimmed = text.trim_start();
    if trimmed.starts_with('[') {
        let plan: Plan = serde_json::from_str(text).map_err(|e| format!("it is not a RAP: {e}"))?;
        return Ok(Source {
            plan,
            command: None,
            answers: Vec::new(),
            model: None,
            time: None,
            approval: Approval::NotApplicable,
        });
    }
    if let Ok(v) = serde_json::from_str::<Value>(text) {
        // A log of one line is its `finished` event: the outcome is inside.
        if v.get("type").and_then(Value::as_str) == Some("finished") {
            return from_result(v.get("outcome").unwrap_or(&Value::Null), None);
        }
        return from_result(&v, None);
    }
    // A session log: the last `finished` event.
    let finished = text
        .lines()
        .rev()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|e| e.get("type").and_then(Value::as_str) == Some("finished"))
        .ok_or("it is neither a RAP, a `rap plan --json` result nor a finished session log")?;
    let mut source = from_result(finished.get("outcome").unwrap_or(&Value::Null), None)?;
    source.time = finished
        .get("ts_ms")
        .and_then(Value::as_u64)
        .map(|ms| httpdate::fmt_http_date(std::time::UNIX_EPOCH + std::time::Duration::from_millis(ms)));
    Ok(source)
}

/// The formats a plan is exported to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// BehaviorTree.CPP v4 XML.
    Bt,
    /// The plan in its [`Envelope`].
    Json,
    /// PDDL: a domain, a problem and the plan, three files.
    Pddl,
}

impl std::str::FromStr for Format {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bt" => Ok(Format::Bt),
            "json" => Ok(Format::Json),
            "pddl" => Ok(Format::Pddl),
            other => Err(format!("unknown export format {other:?}: use bt, json or pddl")),
        }
    }
}

impl Format {
    /// Its media type, for a single-file format.
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Bt => "application/xml",
            Format::Json => "application/json",
            Format::Pddl => "text/plain",
        }
    }

    /// Whether it is written as a folder of files.
    pub fn is_folder(self) -> bool {
        self == Format::Pddl
    }
}

/// A finished plan written in a format: each file's name and text (one for `bt` and
/// `json`; `domain.pddl`, `problem.pddl` and `plan.pddl` for `pddl`). `vocab` gives
/// PDDL's actions their kinds (the robot profile's vocabulary).
pub fn export(source: Source, format: Format, vocab: &Vocabulary) -> Vec<(&'static str, String)> {
    match format {
        Format::Bt => vec![("plan.xml", to_behavior_tree(&source.plan, "RapPlan"))],
        Format::Json => {
            let envelope = Envelope {
                format: ENVELOPE_FORMAT.into(),
                command: source.command.unwrap_or_default(),
                plan: source.plan,
                answers: source.answers,
                model: source.model,
                time: source.time,
            };
            vec![(
                "plan.json",
                serde_json::to_string_pretty(&envelope).unwrap_or_default() + "\n",
            )]
        }
        Format::Pddl => {
            let files = to_pddl(&source.plan, vocab, "plan");
            vec![
                ("domain.pddl", files.domain),
                ("problem.pddl", files.problem),
                ("plan.pddl", files.plan),
            ]
        }
    }
}

/// Writes an export: a file for one-file formats, a folder (made if needed) for `pddl`.
/// Returns the files written.
pub fn write_export(
    source: Source,
    format: Format,
    vocab: &Vocabulary,
    out: &std::path::Path,
) -> Result<Vec<std::path::PathBuf>, String> {
    let files = export(source, format, vocab);
    if format.is_folder() {
        std::fs::create_dir_all(out)
            .map_err(|e| format!("The folder {} cannot be made: {e}.", out.display()))?;
        let mut written = Vec::new();
        for (name, text) in files {
            let path = out.join(name);
            std::fs::write(&path, text).map_err(|e| format!("{} cannot be written: {e}.", path.display()))?;
            written.push(path);
        }
        return Ok(written);
    }
    let text: String = files.into_iter().map(|(_, t)| t).collect();
    std::fs::write(out, text).map_err(|e| format!("{} cannot be written: {e}.", out.display()))?;
    Ok(vec![out.to_path_buf()])
}
