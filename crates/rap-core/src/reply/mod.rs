//! Reading model replies: a best-effort plan, analysis and questions plus diagnostics.
//! Nothing here panics on any input; what could not be read is said in a diagnostic.

use crate::json_repair::{FoundJson, find_json};
use crate::plan::{Plan, Step};
use regex::Regex;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::sync::LazyLock;

mod schema;

pub use schema::*;

/// How much a missing fact matters to the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Importance {
    /// The robot cannot do the task right without it.
    Critical,
    /// The result is better with it.
    Useful,
    /// Nice to know.
    Optional,
}

/// A question the model wants to ask the person.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Question {
    /// Which question of the session it is (`r1q2`: round 1, second question), given
    /// when it is asked; empty in a parsed reply. Answers name questions by it.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub id: String,
    /// The question as the person reads it.
    pub text: String,
    /// How much it matters, when the model said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub importance: Option<Importance>,
    /// Why it is asked, when the model said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Whether the world check asked it (a fact the plan assumed), not the model.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_check: bool,
    /// The remembered fact it asks the person to confirm, when it does (the household's
    /// memory holds an answer that is old or was changed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirms: Option<i64>,
    /// What the model does when the question is not answered ("I will use the frying
    /// pan"), when it said: the person sees it beside the question, and it is the plan's
    /// default when the question is not asked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub otherwise: Option<String>,
    /// The model's own choices the person glances at before the plan is final, when this
    /// is that one question (its text lists them, numbered; it is no question about the
    /// task and counts apart).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub chosen: Vec<Chosen>,
    /// The choices of a multiple-choice question, labelled A, B, ... in order as its
    /// text lists them (the calibrated options' question): front-ends offer them as
    /// buttons; a lone label answered stands for its choice.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub options: Vec<String>,
}

/// One choice the model made itself: a value it marked `ASSUMED` in a step, or its
/// default for a question it was not asked.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Chosen {
    /// The choice as the person reads it ("step 5 (COOK egg): 3 minutes", "I will use the
    /// frying pan.").
    pub text: String,
    /// The choice alone, without where it is from ("3 minutes").
    pub value: String,
    /// The question not asked, when the choice is the model's default for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub question: Option<String>,
}

/// A question as the person reads it, with the model's default when it said one:
/// "Which pan? (otherwise: I will use the frying pan)".
pub fn with_otherwise(text: &str, otherwise: Option<&str>) -> String {
    match otherwise.map(|o| o.trim().trim_end_matches('.')) {
        Some(o) if !o.is_empty() => format!("{text} (otherwise: {o})"),
        _ => text.to_string(),
    }
}

/// The position of the question with this id among the questions asked, or the sentence
/// that says there is none (for front-ends that take answers by id).
pub fn question_index(questions: &[Question], id: &str) -> Result<usize, String> {
    questions.iter().position(|q| q.id == id).ok_or_else(|| {
        let ids: Vec<&str> = questions.iter().map(|q| q.id.as_str()).collect();
        format!(
            "There is no waiting question {id:?}; the questions are {}.",
            ids.join(", ")
        )
    })
}

/// Something in a reply that had to be mended, guessed or left out.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Diagnostic {
    /// A stable machine-readable kind.
    pub code: DiagCode,
    /// What happened, for people.
    pub message: String,
}

/// The kinds of [`Diagnostic`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiagCode {
    /// No JSON plan with at least one step was found.
    NoPlan,
    /// The JSON had to be mended to parse.
    RepairedJson,
    /// A step lacks one of the five core keys.
    MissingKey,
    /// A step was not an object and was dropped.
    BadStep,
    /// A value was not a string and was turned into text.
    CoercedValue,
    /// The reply had no analysis section.
    NoAnalysis,
    /// The reply had no questions section; questions were looked for elsewhere.
    NoQuestionsSection,
    /// Lines of the questions section that are not questions (remarks, "no more
    /// questions") were left out.
    NotAQuestion,
    /// The reply held more than one plan; the last one in the plan section was used.
    SeveralPlans,
    /// The plan was read from a Markdown table rather than JSON.
    TablePlan,
}

/// What one reply said.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ParsedReply {
    /// The plan, when a usable one was found.
    pub plan: Option<Plan>,
    /// The uncertainty analysis text.
    pub analysis: String,
    /// Whether the analysis says nothing is missing (`none`, or a sentence saying so).
    /// False when the reply has no analysis: what is missing is then unknown.
    pub nothing_missing: bool,
    /// Whether the reply has an analysis at all (a `b)` section, or `analysis`/`missing`
    /// in a structured reply).
    #[serde(default)]
    pub has_analysis: bool,
    /// Whether the plan's JSON was cut off and closed by the repairer: the reply is
    /// incomplete and must never be taken as final.
    #[serde(default)]
    pub cut_off: bool,
    /// What the model says is missing, as a list (structured replies only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<String>,
    /// The questions, in the model's order.
    pub questions: Vec<Question>,
    /// What had to be mended or guessed.
    pub diagnostics: Vec<Diagnostic>,
}

impl ParsedReply {
    fn diag(&mut self, code: DiagCode, message: impl Into<String>) {
        self.diagnostics.push(Diagnostic {
            code,
            message: message.into(),
        });
    }
}

/// Reads a reply in either shape: the paper's free text with `a)`, `b)`, `c)` sections, or
/// a structured JSON object `{plan, analysis, missing, questions}`.
pub fn parse_reply(text: &str) -> ParsedReply {
    let text = strip_thinking(text);
    let text = text.as_ref();
    let found = find_json(text);
    if let Some(obj) = found.iter().find(|f| is_structured(&f.value)) {
        return parse_structured(obj);
    }
    parse_sections(text, &found)
}

/// Drops `<think>...</think>` blocks that reasoning models put before the answer (an
/// unclosed one runs to the end, so nothing of it is read as the plan).
fn strip_thinking(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.contains("<think>") {
        return text.into();
    }
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("<think>") {
        out.push_str(&rest[..start]);
        match rest[start..].find("</think>") {
            Some(end) => rest = &rest[start + end + "</think>".len()..],
            None => rest = "",
        }
    }
    out.push_str(rest);
    out.into()
}

fn is_structured(v: &Value) -> bool {
    v.as_object().is_some_and(|o| {
        find_key(o, &["plan", "rap"]).is_some() && find_key(o, &["questions", "analysis"]).is_some()
    })
}

/// Looks a key up ignoring case, spaces, `_` and `-`.
fn find_key<'a>(obj: &'a Map<String, Value>, names: &[&str]) -> Option<&'a Value> {
    obj.iter()
        .find(|(k, _)| names.contains(&norm_key(k).as_str()))
        .map(|(_, v)| v)
}

fn norm_key(k: &str) -> String {
    k.trim()
        .chars()
        .filter(|c| !matches!(c, ' ' | '_' | '-'))
        .flat_map(char::to_lowercase)
        .collect()
}

fn parse_structured(found: &FoundJson) -> ParsedReply {
    let mut out = ParsedReply::default();
    note_repairs(&mut out, found);
    out.cut_off = found.cut_off();
    let obj = found.value.as_object().cloned().unwrap_or_default();
    if let Some(plan_value) = find_key(&obj, &["plan", "rap"]) {
        out.plan = plan_from_value(plan_value, &mut out);
    }
    if out.plan.is_none() {
        out.diag(
            DiagCode::NoPlan,
            "the reply's \"plan\" holds no step with an ACTION",
        );
    }
    out.analysis = find_key(&obj, &["analysis"]).map(text_of).unwrap_or_default();
    out.has_analysis = find_key(&obj, &["analysis", "missing"]).is_some();
    if !out.has_analysis {
        out.diag(
            DiagCode::NoAnalysis,
            "the reply has no \"analysis\" or \"missing\"",
        );
    }
    out.missing = match find_key(&obj, &["missing"]) {
        Some(Value::Array(items)) => items.iter().map(text_of).filter(|s| !is_none(s)).collect(),
        Some(Value::String(s)) if !is_none(s) => vec![s.clone()],
        _ => Vec::new(),
    };
    if let Some(Value::Array(items)) = find_key(&obj, &["questions"]) {
        for item in items {
            let q = match item {
                Value::Object(q) => {
                    let (text, said) = otherwise_of(
                        &find_key(q, &["question", "text", "q"])
                            .map(text_of)
                            .unwrap_or_default(),
                    );
                    Question {
                        text,
                        importance: find_key(q, &["importance", "priority"]).and_then(|v| {
                            serde_json::from_value(Value::String(text_of(v).to_lowercase())).ok()
                        }),
                        reason: find_key(q, &["reason", "why"])
                            .map(text_of)
                            .filter(|s| !s.is_empty()),
                        otherwise: find_key(q, &["default", "otherwise"])
                            .map(text_of)
                            .map(|s| s.trim().to_string())
                            .filter(|s| !s.is_empty() && !is_none(s))
                            .or(said),
                        ..Default::default()
                    }
                }
                other => {
                    let (text, otherwise) = otherwise_of(&text_of(other));
                    Question {
                        text,
                        otherwise,
                        ..Default::default()
                    }
                }
            };
            if !q.text.trim().is_empty() && !is_none(&q.text) && !is_remark(&q.text) {
                out.questions.push(q);
            }
        }
    }
    out.nothing_missing =
        out.has_analysis && out.questions.is_empty() && (out.missing.is_empty() || is_none(&out.analysis));
    out
}

fn text_of(v: &Value) -> String {
    match v {
        Value::String(s) => s.trim().to_string(),
        Value::Null => String::new(),
        other => other.to_string(),
    }
}

fn note_repairs(out: &mut ParsedReply, found: &FoundJson) {
    if !found.repairs.is_empty() {
        let what = found.repairs.join(", ");
        out.diag(
            DiagCode::RepairedJson,
            format!("the plan's JSON was mended: {what}"),
        );
    }
}

/// A section of a free-text reply.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Section {
    Plan,
    Analysis,
    Questions,
}

/// Section headings: `a)`, `(b)`, `c.` (any decoration before: `#`, `>`, `**`), or a
/// section word, either standing alone on its line (`## Analysis`, `**2. Questions**`,
/// `1. RAP`) or followed by a colon (`Analysis: ...` inline).
static HEADING: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(
        r"(?im)^[ \t>#*_]*(?:\(?([abc])(?:-\d+)?\s*[\).:]|(?:(?:\d|step\s*\d|part\s*\d)\s*[\).:]?\s*)?(?:\*\*|__)?\s*(robot action plan|make (?:the )?rap|(?:revised |updated |modified |final )?rap|(?:uncertainty )?analysis|questions(?: and answers)?|questions? (?:for|to) master|question)\s*(?:\*\*|__)?\s*(?::|\r?$))",
    )
    .expect("heading regex")
});

static TITLE: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(
        r"(?i)^[\s*_]*(?:make\s+(?:the\s+|a\s+)?(?:modified\s+)?rap|robot action plan|rap|uncertainty analysis|analysis|questions?(?:\s+and\s+answers)?)\b[\s*_:.\-]*",
    )
    .expect("title regex")
});

/// Byte ranges of the `a)`, `b)` and `c)` sections (a repeated letter continues its section).
fn sections(text: &str) -> Vec<(Section, usize, usize)> {
    let mut heads: Vec<(Section, usize, usize)> = Vec::new();
    for caps in HEADING.captures_iter(text) {
        let whole = caps.get(0).expect("match");
        let sec = if let Some(letter) = caps.get(1) {
            match letter.as_str().to_ascii_lowercase().as_str() {
                "a" => Section::Plan,
                "b" => Section::Analysis,
                _ => Section::Questions,
            }
        } else {
            let word = caps.get(2).map(|m| m.as_str().to_lowercase()).unwrap_or_default();
            if word.contains("analysis") {
                Section::Analysis
            } else if word.starts_with("question") {
                Section::Questions
            } else {
                Section::Plan
            }
        };
        if heads.last().is_some_and(|h| h.0 == sec) {
            continue;
        }
        heads.push((sec, whole.start(), whole.end()));
    }
    let mut out = Vec::new();
    for (i, &(sec, _, body_start)) in heads.iter().enumerate() {
        let end = heads.get(i + 1).map_or(text.len(), |h| h.1);
        out.push((sec, body_start, end));
    }
    out
}

fn section_text<'a>(text: &'a str, secs: &[(Section, usize, usize)], want: Section) -> Option<String> {
    let parts: Vec<&'a str> = secs
        .iter()
        .filter(|s| s.0 == want)
        .map(|&(_, a, b)| &text[a..b])
        .collect();
    if parts.is_empty() {
        return None;
    }
    let joined = parts.join("\n");
    Some(TITLE.replace(&joined, "").trim().to_string())
}

fn parse_sections(text: &str, found: &[FoundJson]) -> ParsedReply {
    let mut out = ParsedReply::default();
    let secs = sections(text);
    // The plan: in section a) the last JSON value that holds steps (a model that writes
    // two plans there revises the first), else the first one anywhere.
    let plan_sec = secs.iter().find(|s| s.0 == Section::Plan).map(|s| s.1..s.2);
    let in_plan_sec = |f: &FoundJson| plan_sec.as_ref().is_some_and(|r| r.contains(&f.span.start));
    let mut chosen: Option<(&FoundJson, Plan, ParsedReply)> = None;
    let mut plans_in_sec = 0;
    for cand in found.iter().filter(|f| in_plan_sec(f)) {
        let mut scratch = ParsedReply::default();
        if let Some(plan) = plan_from_value(&cand.value, &mut scratch) {
            plans_in_sec += 1;
            chosen = Some((cand, plan, scratch));
        }
    }
    if chosen.is_none() {
        for cand in found.iter().filter(|f| !in_plan_sec(f)) {
            let mut scratch = ParsedReply::default();
            if let Some(plan) = plan_from_value(&cand.value, &mut scratch) {
                chosen = Some((cand, plan, scratch));
                break;
            }
        }
    }
    let mut table_span = None;
    match chosen {
        Some((cand, plan, scratch)) => {
            note_repairs(&mut out, cand);
            out.cut_off = cand.cut_off();
            out.diagnostics.extend(scratch.diagnostics);
            out.plan = Some(plan);
            if plans_in_sec > 1 {
                out.diag(
                    DiagCode::SeveralPlans,
                    format!("the plan section holds {plans_in_sec} plans; the last one was used"),
                );
            }
        }
        None => {
            if let Some((value, span)) = markdown_table(text, plan_sec.clone()) {
                let mut scratch = ParsedReply::default();
                if let Some(plan) = plan_from_value(&value, &mut scratch) {
                    out.diagnostics.extend(scratch.diagnostics);
                    out.diag(DiagCode::TablePlan, "the plan was read from a Markdown table");
                    out.plan = Some(plan);
                    table_span = Some(span);
                }
            }
        }
    }
    if out.plan.is_none() {
        out.diag(
            DiagCode::NoPlan,
            "the reply holds no JSON list of steps with an ACTION",
        );
    }
    // Text outside JSON (and outside a table plan), so that brackets in the plan are not
    // read as questions.
    let mut prose = String::with_capacity(text.len());
    let mut last = 0;
    let mut spans: Vec<_> = found.iter().map(|f| f.span.clone()).chain(table_span).collect();
    spans.sort_by_key(|s| s.start);
    for span in spans {
        if span.start >= last {
            prose.push_str(&text[last..span.start]);
            last = span.end;
        }
    }
    prose.push_str(&text[last.min(text.len())..]);
    let prose_secs = sections(&prose);

    match section_text(&prose, &prose_secs, Section::Analysis) {
        Some(a) => {
            out.has_analysis = true;
            out.nothing_missing = is_none(&a);
            out.analysis = a;
        }
        None => out.diag(DiagCode::NoAnalysis, "the reply has no b) analysis section"),
    }
    match section_text(&prose, &prose_secs, Section::Questions) {
        Some(q) => {
            if !is_none(&q) {
                let all = split_questions(&q);
                let before = all.len();
                out.questions = all.into_iter().filter(|q| !is_remark(&q.text)).collect();
                let dropped = before - out.questions.len();
                if dropped > 0 {
                    out.diag(
                        DiagCode::NotAQuestion,
                        format!(
                            "{dropped} line(s) of the questions section are not questions and were left out"
                        ),
                    );
                }
            }
        }
        None => {
            // No c) heading: take lines that end in a question mark, wherever they are.
            let loose: Vec<Question> = split_questions(&prose)
                .into_iter()
                .filter(|q| q.text.ends_with('?') && !is_remark(&q.text))
                .collect();
            if out.analysis.is_empty() || !loose.is_empty() {
                out.diag(
                    DiagCode::NoQuestionsSection,
                    format!(
                        "the reply has no c) questions section; {} question(s) found in the text",
                        loose.len()
                    ),
                );
            }
            out.questions = loose;
        }
    }
    if out.nothing_missing && !out.questions.is_empty() {
        // "none" with questions after it: the questions win, the analysis was a preamble.
        out.nothing_missing = false;
    }
    out
}

/// One table row, as a step object.
type Row = Map<String, Value>;

/// A plan written as a Markdown table (`| ACTION | OBJECT | ... |`, a `|---|` rule, one
/// row a step), preferring one in the plan section: the steps as JSON objects, and the
/// table's byte range.
fn markdown_table(
    text: &str,
    prefer: Option<std::ops::Range<usize>>,
) -> Option<(Value, std::ops::Range<usize>)> {
    let mut tables: Vec<(Vec<Row>, std::ops::Range<usize>)> = Vec::new();
    let mut header: Option<Vec<String>> = None;
    let mut rows: Vec<Map<String, Value>> = Vec::new();
    let mut start = 0;
    let mut end = 0;
    let mut offset = 0;
    let mut flush =
        |header: &mut Option<Vec<String>>, rows: &mut Vec<Map<String, Value>>, s: usize, e: usize| {
            if header.take().is_some() && !rows.is_empty() {
                tables.push((std::mem::take(rows), s..e));
            }
            rows.clear();
        };
    for line in text.split_inclusive('\n') {
        let line_start = offset;
        offset += line.len();
        let t = line.trim();
        if !(t.starts_with('|') && t.len() > 1) {
            flush(&mut header, &mut rows, start, end);
            continue;
        }
        let cells: Vec<String> = t
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().replace("**", "").replace('`', ""))
            .collect();
        let is_rule = cells
            .iter()
            .all(|c| !c.is_empty() && c.chars().all(|ch| matches!(ch, '-' | ':' | ' ')));
        match &header {
            None => {
                if cells.iter().any(|c| canonical_key(c) == Some("ACTION")) {
                    header = Some(cells);
                    start = line_start;
                    end = offset;
                }
            }
            Some(_) if is_rule => end = offset,
            Some(names) => {
                let mut step = Map::new();
                for (name, cell) in names.iter().zip(cells) {
                    if name.is_empty() {
                        continue;
                    }
                    let v = if matches!(cell.as_str(), "" | "—" | "–" | "-") {
                        Value::Null
                    } else {
                        Value::String(cell)
                    };
                    step.insert(name.clone(), v);
                }
                rows.push(step);
                end = offset;
            }
        }
    }
    flush(&mut header, &mut rows, start, end);
    let pick = tables
        .iter()
        .rposition(|(_, span)| prefer.as_ref().is_some_and(|p| p.contains(&span.start)))
        .unwrap_or(0);
    let (steps, span) = tables.into_iter().nth(pick)?;
    Some((Value::Array(steps.into_iter().map(Value::Object).collect()), span))
}

static ITEM_START: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(r"(?i)^\s*(?:[-*•]|\(?\d+[\).:]|q\d+[\).:]|question\s*\d+\s*[\).:])\s*").expect("item regex")
});

/// Splits a questions section into questions: list items, else lines, else sentences.
fn split_questions(text: &str) -> Vec<Question> {
    let mut items: Vec<String> = Vec::new();
    let listed = text.lines().any(|l| ITEM_START.is_match(l));
    let mut after_blank = false;
    for line in text.lines() {
        // Matched on the line itself: lower-casing can change byte offsets.
        if let Some(m) = ITEM_START.find(line) {
            items.push(line[m.end()..].trim().to_string());
        } else if line.trim().is_empty() {
            after_blank = true;
            continue;
        } else if listed && after_blank {
            // Prose after a list ("Let me know if ...") is a remark unless it asks.
            if line.trim_end().ends_with('?') {
                items.push(line.trim().to_string());
            }
        } else if listed
            && let Some(last) = items.last_mut()
            && !last.trim_end().ends_with('?')
        {
            // A question written over two lines.
            last.push(' ');
            last.push_str(line.trim());
        } else {
            items.push(line.trim().to_string());
        }
        after_blank = false;
    }
    // One paragraph with several questions in it: split after each question mark.
    let items: Vec<String> = items
        .into_iter()
        .flat_map(|item| {
            if item.matches('?').count() > 1 && !listed {
                item.split_inclusive('?').map(|s| s.trim().to_string()).collect()
            } else {
                vec![item]
            }
        })
        .collect();
    items
        .into_iter()
        .map(|t| t.replace("**", "").replace("__", "").trim().to_string())
        .filter(|t| !t.is_empty() && !t.ends_with(':') && !is_none(t))
        .map(|text| {
            let (importance, text) = importance_tag(&text);
            let (text, otherwise) = otherwise_of(&text);
            Question {
                text,
                importance,
                otherwise,
                ..Default::default()
            }
        })
        .filter(|q| !q.text.is_empty())
        .collect()
}

/// `[critical] Where are the eggs?`, `(useful) ...`, `Optional: ...`, or the tag at the
/// end: the importance a free-text question was marked with (the paper prompt with
/// importances asks for it), and the question without the tag.
static IMPORTANCE_TAG: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(
        r"(?i)^\s*(?:\[\s*(critical|useful|optional)\s*\]|\(\s*(critical|useful|optional)\s*\)|(critical|useful|optional)\s*:)\s*|\s*(?:\[\s*(critical|useful|optional)\s*\]|\(\s*(critical|useful|optional)\s*\))\s*$",
    )
    .expect("valid regex")
});

fn importance_tag(text: &str) -> (Option<Importance>, String) {
    let mut importance = None;
    let stripped = IMPORTANCE_TAG.replace_all(text, |c: &regex::Captures| {
        let word = (1..=5).find_map(|i| c.get(i)).map(|m| m.as_str().to_lowercase());
        importance = importance.or(word.and_then(|w| serde_json::from_value(Value::String(w)).ok()));
        ""
    });
    (importance, stripped.trim().to_string())
}

/// The default a question states at its end, as models write it: "... Otherwise I will
/// peel them with the knife.", "... (If there is none, I will use a knife.)", "... If
/// not, I'll bring the first one.", "...? I will look in the drawer first.": the
/// question without it, and what the robot will do (from "I will" on). A question that
/// only asks about a fallback ("If there is none, may I use a knife?") keeps it.
static OTHERWISE: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(
        r"(?i)\s*[(\[]?\s*(?:otherwise|if\s+not|failing\s+that|if\s+(?:there\s+is|there\s+are|you\s+have)\s+(?:none|no\s+\w+(?:\s+\w+)?|no\s+preference)|if\s+you\s+(?:do\s+not|don't)\s+(?:say|mind|answer|know)|if\s+(?:it\s+is\s+)?not\s+(?:answered|said))\s*[,:]?\s*((?:i\s|i'|we\s|the\s+robot\s|my\s+default)[^?]*?)[.)\]]*\s*$",
    )
    .expect("valid regex")
});

/// A plain statement of what the robot will do after the question: "Where are the
/// carrots kept? I will look in the vegetable drawer first."
static THEN_I_WILL: LazyLock<Regex> =
    LazyLock::new(|| Regex::new(r"(?i)\?\s+((?:i\s+will|i'll)\s[^?]*?)[.)\]]*\s*$").expect("valid regex"));

fn otherwise_of(text: &str) -> (String, Option<String>) {
    if let Some(c) = THEN_I_WILL.captures(text)
        && let (Some(all), Some(said)) = (c.get(0), c.get(1))
    {
        // The question keeps its question mark.
        let question = text[..all.start() + 1].trim();
        let said = said.as_str().trim();
        return (
            question.to_string(),
            Some(format!("{}.", crate::text::capitalised(said))),
        );
    }
    let Some(c) = OTHERWISE.captures(text) else {
        return (text.trim().to_string(), None);
    };
    let (Some(all), Some(said)) = (c.get(0), c.get(1)) else {
        return (text.trim().to_string(), None);
    };
    let question = text[..all.start()].trim();
    if question.is_empty() {
        return (text.trim().to_string(), None);
    }
    let said = said.as_str().trim().trim_end_matches(['.', ')', ']']).trim();
    (
        question.to_string(),
        Some(format!("{}.", crate::text::capitalised(said))),
    )
}

/// One sentence that says there is nothing (more) to know or ask, in the many ways models
/// put it: `none`, `N/A`, `Nothing is missing.`, `I have no more questions at this time.`,
/// `All the information needed is now available.`, `The RAP is complete.` A lead-in
/// ("At this point,", "Based on MASTER's answers,") may come first.
static NONE_SENTENCE: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(
        r"(?x)^
        (?:(?:at\s+this\s+(?:point|time|stage)|at\s+the\s+moment|for\s+now|now|currently|so\s+far|
             based\s+on\s+[^,]{1,80}|given\s+[^,]{1,80}|with\s+[^,]{1,80}|thanks\s+to\s+[^,]{1,80}|
             after\s+[^,]{1,80}|i\s+(?:think|believe)(?:\s+that)?|it\s+(?:seems|appears)(?:\s+that)?|
             as\s+far\s+as\s+i\s+can\s+tell|in\s+(?:this|the)\s+(?:case|current\s+plan)|
             (?:ok(?:ay)?|great|good|thank\s+you|thanks|perfect)
           )[,:\s]+)*
        (?:
            (?:none|n/?a|nil|null|nothing|no\s+questions?|no\s+further\s+questions?)
              (?:\s+(?:at\s+(?:this|the)\s+(?:point|time|moment|stage)|for\s+now|so\s+far|
                     (?:is\s+|are\s+)?(?:needed|required|necessary|missing|left|remaining|to\s+(?:ask|add|report))|
                     (?:else|more|further)(?:\s+(?:is\s+)?(?:needed|required|missing|to\s+(?:ask|add)))?|
                     from\s+me|here))*
          | nothing\s+(?:else\s+|more\s+|further\s+)?(?:is\s+)?(?:missing|needed|required|unclear|unknown|left\s+to\s+(?:ask|clarify))
              (?:\s+(?:any\s*more|anymore|now|at\s+this\s+(?:point|time|stage)|for\s+(?:the\s+)?(?:robot|task|plan|rap)|
                     (?:to|in\s+order\s+to)\s+(?:carry\s+out|complete|do|perform)\s+(?:the|this)\s+(?:task|plan|rap)))*
          | (?:there\s+(?:is|are)\s+|i\s+(?:have|see)\s+|we\s+have\s+)?no\s+(?:(?:further|more|additional|other|remaining|open|outstanding)\s+)*
              (?:questions?|information|info|details?|missing\s+information|uncertaint(?:y|ies)|ambiguit(?:y|ies)|clarifications?)
              (?:\s+(?:is\s+|are\s+)?(?:needed|required|necessary|missing|left|remaining|remain|to\s+(?:ask|add)|to\s+be\s+(?:added|asked|clarified|given)))?
              (?:\s+(?:for\s+(?:now|master|you|the\s+(?:robot|task|plan|rap))|at\s+(?:this|the)\s+(?:point|time|moment|stage)|right\s+now|now|
                     (?:for\s+the\s+robot\s+)?(?:to|in\s+order\s+to)\s+(?:carry\s+out|complete|do|perform)\s+(?:the|this)\s+(?:task|plan|rap)))*
          | i\s+(?:do\s+not|don't|dont)\s+have\s+(?:any\s+)?(?:(?:further|more|other|additional)\s+)*questions?
              (?:\s+(?:for\s+(?:now|master|you)|at\s+(?:this|the)\s+(?:point|time|moment|stage)|right\s+now|now))*
          | (?:all|every)\s+(?:of\s+)?(?:the\s+)?(?:(?:necessary|required|needed|relevant|essential)\s+)?(?:information|details?|facts?)
              (?:\s+(?:needed|required|necessary)(?:\s+(?:to|for)\s+[^.]{1,80})?)?
              \s+(?:is|are|has\s+been|have\s+been|seems?\s+to\s+be)\s+(?:now\s+)?(?:available|provided|present|given|included|known|clear|specified|covered|in\s+the\s+(?:plan|rap))
          | (?:the\s+)?(?:(?:revised|updated|final|current)\s+)?(?:rap|plan)\s+(?:is|seems|looks)\s+(?:now\s+)?(?:fully\s+)?(?:complete|clear|sufficient|unambiguous|specified|ready|executable|final)
              (?:\s+(?:and\s+)?(?:complete|clear|sufficient|unambiguous|specified|ready|executable|final|as\s+it\s+stands))*
          | everything\s+(?:(?:needed|necessary|required)\s+)?(?:is\s+)?(?:now\s+)?(?:known|clear|specified|available|covered|in\s+place)
          | the\s+robot\s+(?:now\s+)?(?:has|knows)\s+(?:everything|all\s+(?:the\s+)?(?:information|it\s+needs))(?:\s+it\s+needs)?(?:\s+to\s+[^.]{1,80})?
        )\s*$",
    )
    .expect("none regex")
});

/// Words that turn a "nothing missing" sentence into a list of what is missing.
static EXCEPTION: LazyLock<Regex> = LazyLock::new(|| {
    Regex::new(r"(?i)\b(?:except|but|however|unless|apart\s+from|besides|other\s+than|only\s+(?:the|where|how|which|whether)|still|yet\s+to)\b")
        .expect("exception regex")
});

/// Whether a section says there is nothing: `none`, `N/A`, `No further questions.`, or
/// sentences that each say so ("All the information is available. Nothing else is
/// needed."). A sentence that names an exception ("nothing except the salt") is not none.
pub fn is_none(text: &str) -> bool {
    let cleaned = text
        .replace(['*', '`', '"', '\u{201c}', '\u{201d}', '_'], "")
        .replace(['\u{2014}', '\u{2013}'], ".")
        .replace(" - ", ".");
    let mut sentences = 0;
    for sentence in cleaned.split(['.', '!', ';', '\n', '?']) {
        let t = sentence
            .trim()
            .trim_start_matches(|c: char| {
                matches!(c, '\'' | '-' | ':' | '>' | '(' | '[' | '•') || c.is_whitespace()
            })
            .trim_end_matches(|c: char| {
                matches!(c, ')' | ']' | ',' | ':' | '-' | '—' | '–' | '\'') || c.is_whitespace()
            });
        let t = ITEM_START.replace(t, "");
        let t = t.trim();
        // A list number left alone by the split ("1. None." gives "1").
        if t.chars().all(|c| c.is_ascii_digit() || c.is_whitespace()) {
            continue;
        }
        if t.chars().count() > 240 || EXCEPTION.is_match(t) {
            return false;
        }
        let lower = t.to_lowercase().replace(['\u{2019}', '\''], "'");
        let lower = lower.replace("don't", "dont").replace("dont", "don't");
        if !NONE_SENTENCE.is_match(&lower) {
            return false;
        }
        sentences += 1;
    }
    sentences > 0
}

/// Whether a line in a questions section is a remark, not a question about the task: "Let
/// me know if ...", "Feel free to ...", "Thank you", "I hope this helps", a "no more
/// questions" sentence, a lead-in ending in a colon, or a lone word.
pub fn is_remark(text: &str) -> bool {
    static REMARK: LazyLock<Regex> = LazyLock::new(|| {
        Regex::new(
            r"(?ix)^[\s*_>-]*(?:
                let\s+me\s+know\s+if | feel\s+free | thank | thanks | i\s+hope | hope\s+this |
                happy\s+to | glad\s+to | once\s+(?:you|master)\s+(?:answer|reply|respond) |
                (?:please\s+)?answer\s+(?:these|the\s+(?:questions|above)) |
                if\s+you\s+(?:have|need|want)\s+(?:any|anything)\s+(?:other|else|more|further) |
                (?:here\s+are|these\s+are|below\s+are)\s+(?:my|the|some)\s+questions |
                i\s+(?:will|would|can)\s+(?:then\s+)?(?:update|revise|refine|adjust)\s+the\s+(?:plan|rap)
            )",
        )
        .expect("remark regex")
    });
    let t = text.trim();
    // A lone word without a question mark ("BREAK", "Eggs") asks nothing.
    let one_word = t.split_whitespace().count() < 2;
    !t.contains('?') && (REMARK.is_match(t) || is_none(t) || t.ends_with(':') || one_word)
}

/// Turns a JSON value into a plan when it holds steps: a list of step objects, an object
/// wrapping one (`{"RAP": [...]}`, `{"steps": [...]}`), numbered steps or a single step.
fn plan_from_value(v: &Value, out: &mut ParsedReply) -> Option<Plan> {
    let steps_value: Vec<&Value> = match v {
        Value::Array(items) => items.iter().collect(),
        Value::Object(obj) => {
            if let Some(inner) = find_key(
                obj,
                &["rap", "plan", "steps", "robotactionplan", "actions", "actionplan"],
            ) {
                return plan_from_value(inner, out);
            }
            if obj.keys().any(|k| canonical_key(k) == Some("ACTION")) {
                vec![v]
            } else if !obj.is_empty() && obj.values().all(Value::is_object) {
                obj.values().collect()
            } else {
                return None;
            }
        }
        _ => return None,
    };
    let mut steps = Vec::new();
    for (i, sv) in steps_value.iter().enumerate() {
        match sv {
            Value::Object(obj) => steps.push(step_from_object(obj, i + 1, out)),
            other => out.diag(
                DiagCode::BadStep,
                format!(
                    "step {} is not an object and was dropped: {}",
                    i + 1,
                    short(&other.to_string())
                ),
            ),
        }
    }
    if steps.iter().any(|s| !s.action.is_empty()) {
        Some(Plan { steps })
    } else {
        None
    }
}

/// The RAP key a model's key stands for, if it is one of the five.
fn canonical_key(k: &str) -> Option<&'static str> {
    let n: String = k
        .trim()
        .chars()
        .map(|c| if c == '_' || c == '-' { ' ' } else { c })
        .flat_map(char::to_uppercase)
        .collect::<String>()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    match n.as_str() {
        "ACTION" | "ACTION CLASS" | "MOTION" => Some("ACTION"),
        "OBJECT" | "TARGET" | "TARGET OBJECT" => Some("OBJECT"),
        "ROBOT POSITION" | "ROBOTPOSITION" | "POSITION" | "ROBOT LOCATION" | "ROBOT POS" => {
            Some("ROBOT POSITION")
        }
        "GRIPPER L" | "GRIPPER LEFT" | "LEFT GRIPPER" | "LEFT HAND" | "GRIPPERL" => Some("GRIPPER_L"),
        "GRIPPER R" | "GRIPPER RIGHT" | "RIGHT GRIPPER" | "RIGHT HAND" | "GRIPPERR" => Some("GRIPPER_R"),
        "STEP" | "STEP NUMBER" | "NO" | "#" => Some("STEP"),
        _ => None,
    }
}

fn step_from_object(obj: &Map<String, Value>, n: usize, out: &mut ParsedReply) -> Step {
    let mut step = Step::default();
    let mut seen = [false; 5];
    // "TARGET" stands for OBJECT only in a step without OBJECT: beside it, it is the
    // second object (PUTIN's container), kept as its own key.
    let has_object = obj.keys().any(|k| k.trim().eq_ignore_ascii_case("OBJECT"));
    for (k, v) in obj {
        let canon = canonical_key(k)
            .filter(|c| !(*c == "OBJECT" && has_object && !k.trim().eq_ignore_ascii_case("OBJECT")));
        let Some(canon) = canon else {
            step.extra.insert(k.clone(), v.clone());
            continue;
        };
        let idx = match canon {
            "ACTION" => 0,
            "OBJECT" => 1,
            "ROBOT POSITION" => 2,
            "GRIPPER_L" => 3,
            "GRIPPER_R" => 4,
            // A step number only repeats the list's order.
            _ => continue,
        };
        seen[idx] = true;
        let text = scalar_text(v, k, n, out);
        let empty_hand = idx >= 3;
        let text = text.filter(|t| !is_empty_value(t, empty_hand));
        match idx {
            0 => step.action = text.unwrap_or_default(),
            1 => step.object = text,
            2 => step.robot_position = text,
            3 => step.gripper_l = text,
            _ => step.gripper_r = text,
        }
    }
    for (i, key) in crate::plan::CORE_KEYS.iter().enumerate() {
        if !seen[i] {
            out.diag(
                DiagCode::MissingKey,
                format!("step {n} has no {key}; it was left empty"),
            );
        }
    }
    step
}

fn scalar_text(v: &Value, key: &str, n: usize, out: &mut ParsedReply) -> Option<String> {
    match v {
        Value::Null => None,
        Value::String(s) => Some(s.trim().to_string()),
        Value::Array(items) => {
            out.diag(
                DiagCode::CoercedValue,
                format!("step {n}: {key} was a list and was joined"),
            );
            let parts: Vec<String> = items.iter().map(text_of).filter(|s| !s.is_empty()).collect();
            (!parts.is_empty()).then(|| parts.join(", "))
        }
        other => {
            out.diag(DiagCode::CoercedValue, format!("step {n}: {key} was not text"));
            Some(other.to_string())
        }
    }
}

/// Words that mean "nothing here" in a value; for a hand also "empty" and "free".
fn is_empty_value(t: &str, hand: bool) -> bool {
    let l = t.trim().to_lowercase();
    matches!(l.as_str(), "" | "none" | "null" | "n/a" | "na" | "-" | "nothing")
        || hand && matches!(l.as_str(), "empty" | "free" | "open" | "(empty)")
}

fn short(s: &str) -> String {
    if s.chars().count() > 60 {
        format!("{}…", s.chars().take(60).collect::<String>())
    } else {
        s.to_string()
    }
}
