//! Plans, diffs and results as text for people. Pure: returns strings.

use comfy_table::{ContentArrangement, Table, presets::UTF8_FULL_CONDENSED};
use rap_core::{Mark, Outcome, Plan, diff_plans};

/// A plan as a table. With `marks`, a first column shows `+` added, `~` changed and `-`
/// removed steps. `width` fixes the table width (for a terminal); `None` lays it out
/// without wrapping.
pub fn plan_table(plan: &Plan, marks: Option<&[Mark]>, width: Option<u16>) -> String {
    let mut table = Table::new();
    table.load_preset(UTF8_FULL_CONDENSED);
    match width {
        Some(w) => {
            table.set_content_arrangement(ContentArrangement::Dynamic);
            table.set_width(w);
        }
        None => {
            table.set_content_arrangement(ContentArrangement::Disabled);
        }
    }
    let cols = plan.columns();
    let mut header: Vec<String> = Vec::new();
    if marks.is_some() {
        header.push(String::new());
    }
    header.push("#".into());
    header.extend(cols.iter().cloned());
    table.set_header(header);
    for (i, step) in plan.steps.iter().enumerate() {
        let mut row: Vec<String> = Vec::new();
        if let Some(m) = marks {
            row.push(mark_symbol(m.get(i).copied().unwrap_or(Mark::Same)).into());
        }
        row.push((i + 1).to_string());
        row.extend(cols.iter().map(|c| step.get(c).unwrap_or_else(|| "—".into())));
        table.add_row(row);
    }
    table.to_string()
}

fn mark_symbol(m: Mark) -> &'static str {
    match m {
        Mark::Same => "",
        Mark::Changed => "~",
        Mark::Added => "+",
        Mark::Removed => "-",
    }
}

/// The end-of-session report: first plan and final plan with the differences marked,
/// then the figures and the session log's path.
pub fn outcome_report(outcome: &Outcome, session_log: &str, width: Option<u16>) -> String {
    let mut out = String::new();
    match (&outcome.initial_plan, &outcome.final_plan) {
        (Some(first), Some(last)) if outcome.rounds > 1 => {
            let diff = diff_plans(first, last);
            out.push_str("First plan (from the command alone; - = gone, ~ = changed in the final plan)\n");
            out.push_str(&plan_table(first, Some(&diff.before), width));
            out.push_str("\n\nFinal plan (+ = added, ~ = changed)\n");
            out.push_str(&plan_table(last, Some(&diff.after), width));
            out.push('\n');
        }
        (_, Some(last)) => {
            out.push_str("Final plan\n");
            out.push_str(&plan_table(last, None, width));
            out.push('\n');
        }
        (_, None) => {
            if let Some(last) = outcome.last_plan.as_ref().or(outcome.initial_plan.as_ref()) {
                out.push_str("Last plan before the failure (not final)\n");
                out.push_str(&plan_table(last, None, width));
                out.push('\n');
            }
        }
    }
    if !outcome.questions.is_empty() {
        out.push_str("\nQuestions and answers\n");
        for q in &outcome.questions {
            let a = q.answer.as_deref().unwrap_or("(declined)");
            out.push_str(&format!("  [round {}] {}\n      -> {}\n", q.round, q.text, a));
        }
    }
    if !outcome.recalled.is_empty() {
        out.push_str("\nAnswered from what the household told before\n");
        for r in &outcome.recalled {
            out.push_str(&format!(
                "  {}\n      -> {} (fact {})\n",
                r.question, r.answer, r.memory
            ));
        }
    }
    let answered = outcome.questions.iter().filter(|q| q.answer.is_some()).count();
    let remembered = match outcome.recalled.len() {
        0 => String::new(),
        n => format!(", {n} answered from memory"),
    };
    out.push_str(&format!(
        "\nFinished: {} after {} round(s), {} question(s) ({} answered{remembered}), {} prompt + {} completion tokens.\n",
        outcome.finished.as_str(),
        outcome.rounds,
        outcome.questions.len(),
        answered,
        outcome.usage.prompt_tokens,
        outcome.usage.completion_tokens
    ));
    if let Some(why) = unusable(outcome) {
        out.push_str(&format!("{why}\n"));
    }
    // Why it failed is said once, on standard error, as every error is.
    out.push_str(&still_open(outcome));
    out.push_str(&format!("Session log: {session_log}\n"));
    out
}

/// Said plainly when most of the final plan is actions the robot does not know (a small
/// model's MUSCLE and SALAD steps): such a plan is no plan for this robot, whatever the
/// session's finish says.
pub fn unusable(outcome: &Outcome) -> Option<String> {
    let plan = outcome.final_plan.as_ref()?;
    let mut steps: Vec<usize> = Vec::new();
    let mut actions: Vec<&str> = Vec::new();
    for f in outcome
        .findings
        .iter()
        .filter(|f| f.rule == rap_core::check::Rule::UnknownAction)
    {
        if let Some(step) = plan.steps.get(f.step.saturating_sub(1)) {
            if !steps.contains(&f.step) {
                steps.push(f.step);
            }
            if !actions.contains(&step.action.as_str()) {
                actions.push(&step.action);
            }
        }
    }
    let n = plan.steps.len();
    if n == 0 || steps.len() * 2 < n {
        return None;
    }
    Some(format!(
        "This plan is not usable as it is: {} of {n} step{} {} actions the robot does not know ({}). \
         Use a larger model, or a robot profile with `[vocabulary] closed = true` so that the model writes only the robot's actions.",
        steps.len(),
        if n == 1 { "" } else { "s" },
        if steps.len() == 1 { "uses" } else { "use" },
        actions.join(", ")
    ))
}

/// What is still wrong with the final plan and what it assumes, for the summary and the
/// review: the sentence, then each finding on a line; empty when nothing is.
pub fn still_open(outcome: &Outcome) -> String {
    let mut out = String::new();
    if let Some(sentence) = &outcome.still_open {
        out.push_str(&format!("Still open: {sentence}.\n"));
        for f in &outcome.findings {
            let kind = match f.kind {
                rap_core::check::FindingKind::Assumption => "assumed",
                _ => "check",
            };
            out.push_str(&format!("  {kind}: {}\n", f.message));
        }
    }
    // What the safety rules note in the final plan (a refused plan is never final).
    for f in &outcome.safety {
        out.push_str(&format!("  safety ({}): {}\n", f.level.as_str(), f.message));
    }
    out
}

/// The world check's findings as a table: step, rule, kind, what is wrong.
pub fn findings_table(findings: &[rap_core::check::Finding]) -> String {
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED);
    t.set_header(["step", "rule", "kind", "finding"]);
    for f in findings {
        let kind = match f.kind {
            rap_core::check::FindingKind::Inconsistency => "inconsistency",
            rap_core::check::FindingKind::MissingFact => "missing fact",
            rap_core::check::FindingKind::Assumption => "assumption",
        };
        let what = match &f.question {
            Some(q) => format!("{} (ask: {q})", f.message),
            None => f.message.clone(),
        };
        t.add_row([
            f.step.to_string(),
            f.rule.as_str().to_string(),
            kind.to_string(),
            what,
        ]);
    }
    t.to_string()
}

/// Files written, for the line that confirms them ("a.xml", "d/domain.pddl, d/plan.pddl").
pub fn paths(files: &[std::path::PathBuf]) -> String {
    files
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
