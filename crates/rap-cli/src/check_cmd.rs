//! `rap check`: the world check on a plan from a file or standard input, as a table or
//! JSON; the exit code says whether it found anything.

use crate::read_profile;
use crate::render::findings_table;
use clap::Args;
use rap_core::Plan;
use rap_core::check::{Finding, FindingKind, Known, check};
use rap_core::safety::{Level, SafetyFinding, safety_check};
use serde_json::{Value, json};
use std::io::Read;
use std::path::PathBuf;

/// Arguments of `rap check`.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// A RAP (a JSON array of steps), a `rap plan --json` result or a session log (its
    /// final plan, with its command and answers), or `-` for standard input.
    pub plan: PathBuf,
    /// The robot profile (its vocabulary and initial state).
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// What the robot knows is there.
    #[arg(long, value_name = "TEXT")]
    pub scene: Option<String>,
    /// Print one JSON object `{ok, findings}`.
    #[arg(long)]
    pub json: bool,
}

/// A plan to check and what came with it: the command and the answers.
pub struct ToCheck {
    /// The plan.
    pub plan: Plan,
    /// The command, when the file says.
    pub command: Option<String>,
    /// The answers, each with its question.
    pub answers: Vec<String>,
}

/// A plan with the command and answers that came with it, from the text of a file: a RAP,
/// a `rap plan --json` result, or a session log (the inputs `rap export` takes).
pub fn read_plan(text: &str) -> Result<ToCheck, String> {
    let v: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => {
            // A session log: one JSON event a line, its finished event's final plan.
            let looks_like_log = text
                .lines()
                .next()
                .is_some_and(|l| serde_json::from_str::<Value>(l).is_ok());
            if !looks_like_log {
                return Err(format!("it is not JSON ({e})"));
            }
            let source = rap_export::plan_from_text(text)?;
            let answers = source
                .answers
                .into_iter()
                .filter_map(|a| Some(rap_core::check::told(&a.question, &a.answer?)))
                .collect();
            return Ok(ToCheck {
                plan: source.plan,
                command: source.command,
                answers,
            });
        }
    };
    let command = v.get("command").and_then(Value::as_str).map(str::to_string);
    let (plan, answers) = match &v {
        Value::Array(_) => (v.clone(), Vec::new()),
        Value::Object(o) => {
            let plan = o
                .get("final_plan")
                .filter(|p| !p.is_null())
                .or_else(|| o.get("last_plan"))
                .cloned()
                .ok_or("it is an object without a final_plan (a `rap plan --json` result has one)")?;
            let answers = rap_export::answers_of(&v)
                .into_iter()
                .filter_map(|a| Some(rap_core::check::told(&a.question, &a.answer?)))
                .collect();
            (plan, answers)
        }
        _ => {
            return Err(
                "it holds neither a RAP (a JSON array of steps) nor a `rap plan --json` result".into(),
            );
        }
    };
    let plan: Plan = serde_json::from_value(plan).map_err(|e| format!("its plan is not a RAP ({e})"))?;
    if plan.steps.is_empty() {
        return Err("its plan has no steps".into());
    }
    Ok(ToCheck {
        plan,
        command,
        answers,
    })
}

/// Whether a finding is a defect (an inconsistency or a missing fact), not an assumption
/// the plan states.
fn is_defect(f: &Finding) -> bool {
    f.kind != FindingKind::Assumption
}

/// Whether a safety finding stops or questions the plan (a note only informs).
fn acts(f: &SafetyFinding) -> bool {
    f.level >= Level::Ask
}

/// The `--json` form of findings: `ok` when none is a defect and no safety rule refuses
/// or asks (assumptions and safety notes are listed). Safety findings are
/// `{"kind": "safety", "level", "rule", "step", "message"}`.
pub fn findings_json(findings: &[Finding], safety: &[SafetyFinding]) -> Value {
    let mut all: Vec<Value> = findings
        .iter()
        .map(|f| {
            json!({
                "step": f.step,
                "rule": f.rule.as_str(),
                "kind": f.kind,
                "message": f.message,
                "question": f.question,
            })
        })
        .collect();
    all.extend(safety.iter().map(
        |f| json!({"kind": "safety", "level": f.level, "rule": f.rule, "step": f.step, "message": f.message}),
    ));
    json!({
        "ok": !findings.iter().any(is_defect) && !safety.iter().any(acts),
        "findings": all,
    })
}

/// `rap check`: 0 when no defect is found (assumptions the plan states are shown, not
/// counted), 1 when one is, 2 for bad input.
pub fn run(args: &CheckArgs) -> i32 {
    let fail = |msg: String| {
        eprintln!("error: {msg}");
        2
    };
    let profile = match read_profile(args.profile.as_deref()) {
        Ok(p) => p,
        Err(crate::Fail(code, msg)) => {
            eprintln!("error: {msg}");
            return code;
        }
    };
    let (name, text) = if args.plan.as_os_str() == "-" {
        let mut bytes = Vec::new();
        if let Err(e) = std::io::stdin().read_to_end(&mut bytes) {
            return fail(format!("Standard input cannot be read: {e}."));
        }
        (
            "standard input".to_string(),
            String::from_utf8_lossy(&bytes).into_owned(),
        )
    } else {
        match std::fs::read(&args.plan) {
            Ok(b) => (
                args.plan.display().to_string(),
                String::from_utf8_lossy(&b).into_owned(),
            ),
            Err(e) => return fail(format!("The plan {} cannot be read: {e}.", args.plan.display())),
        }
    };
    let ToCheck {
        plan,
        command,
        answers,
    } = match read_plan(&text) {
        Ok(p) => p,
        Err(why) => return fail(format!("The plan in {name} cannot be checked: {why}.")),
    };
    let known = Known {
        command: command.as_deref(),
        scene: args.scene.as_deref(),
        initial_state: &profile.initial_state,
        answers: &answers,
    };
    let findings = check(&plan, &profile.vocabulary, known);
    let safety = safety_check(&plan, &profile.safety);
    if args.json {
        outln!("{}", findings_json(&findings, &safety));
    } else if findings.is_empty() && safety.is_empty() {
        outln!(
            "No findings: the plan of {} runs as written.",
            crate::count(plan.steps.len(), "step")
        );
    } else {
        if !findings.is_empty() {
            outln!("{}", findings_table(&findings));
        }
        for f in &safety {
            outln!("safety [{}] {}: {}", f.level.as_str(), f.rule, f.message);
        }
        let defects = findings.iter().filter(|f| is_defect(f)).count();
        let acting = safety.iter().filter(|f| acts(f)).count();
        outln!(
            "{defects} finding(s), {} assumption(s) and {acting} safety finding(s) that refuse or ask ({} note(s)) in a plan of {}.",
            findings.len() - defects,
            safety.len() - acting,
            crate::count(plan.steps.len(), "step")
        );
    }
    i32::from(findings.iter().any(is_defect) || safety.iter().any(acts))
}
