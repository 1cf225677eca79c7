//! The VirtualHome tables: EAI's setting and rap's side by side, scored as EAI scores
//! action sequencing (task success, execution success, error kinds), with EAI's
//! published leaderboard above, and the same per activity.

use crate::benchmarks::Table;
use crate::store::RunRecord;
use rap_eval::tasks::Source;
use rap_eval::virtualhome::EAI_EXPERIMENT;
use std::collections::BTreeMap;

/// EAI's published rows (VirtualHome, action sequencing), task success and execution
/// success in %: Li et al., Embodied Agent Interface, NeurIPS 2024 (leaderboard).
const PUBLISHED: &[(&str, f64, f64)] = &[
    ("Mistral Large", 73.4, 83.6),
    ("Gemini 1.5 Pro", 73.1, 83.3),
    ("Claude-3.5 Sonnet", 72.8, 75.4),
    ("o1-preview", 71.1, 78.4),
    ("GPT-4o", 61.6, 71.1),
    ("Llama 3 70B", 55.7, 63.0),
    ("GPT-3.5-turbo", 14.7, 31.8),
];

/// The error kinds of EAI's trajectory evaluation, in its order.
const ERRORS: [&str; 6] = [
    "hallucination",
    "parameters",
    "wrong_order",
    "missing_step",
    "affordance",
    "additional_step",
];

fn setting(experiment: u8) -> &'static str {
    if experiment == EAI_EXPERIMENT {
        "EAI's: the goal given, one plan, no person, no check, no feedback"
    } else {
        "rap's: the task's name, MASTER answers, world check, executor feedback"
    }
}

/// Whether EAI's goal check alone passes for a run (its hallucination rule aside).
fn eai_goal(r: &RunRecord) -> bool {
    r.execution
        .as_ref()
        .is_some_and(|e| e.run.checks.get("eai").copied().unwrap_or(e.run.goal_success))
}

/// What EAI's evaluator makes of a run: (scored, task success, execution success, error
/// kind).
fn eai_view(r: &RunRecord) -> (bool, bool, bool, Option<String>) {
    let scored = r.eai.as_ref().is_some_and(|e| e.scored);
    let hallucination = r.eai.as_ref().is_some_and(|e| e.hallucination);
    let Some(run) = r.execution.as_ref().map(|e| &e.run) else {
        return (scored, false, false, Some("parsing".into()));
    };
    let eai_goal = run.checks.get("eai").copied().unwrap_or(run.goal_success);
    let error = if hallucination {
        Some("hallucination".to_string())
    } else if run.executable {
        None
    } else {
        match run.error_kind.as_deref() {
            Some("unknown_action" | "ambiguous" | "unseen_object") => Some("hallucination".into()),
            Some(k) => Some(k.to_string()),
            None => Some("missing_step".into()),
        }
    };
    (scored, error.is_none() && eai_goal, error.is_none(), error)
}

fn pct(k: usize, n: usize) -> String {
    if n == 0 {
        "—".into()
    } else {
        format!("{:.1}", 100.0 * k as f64 / n as f64)
    }
}

fn mean(values: &[f64]) -> String {
    if values.is_empty() {
        "—".into()
    } else {
        format!("{:.2}", values.iter().sum::<f64>() / values.len() as f64)
    }
}

/// The tables, when the records hold VirtualHome runs.
pub fn tables(records: &[RunRecord]) -> Vec<Table> {
    let runs: Vec<&RunRecord> = records
        .iter()
        .filter(|r| r.source == Source::Virtualhome)
        .collect();
    if runs.is_empty() {
        return Vec::new();
    }
    let mut rows: Vec<Vec<String>> = PUBLISHED
        .iter()
        .map(|(model, task, exec)| {
            let mut row = vec![
                format!("{model} (published, not rerun)"),
                "EAI's".into(),
                "—".into(),
            ];
            row.extend([
                format!("{task:.1}"),
                format!("{exec:.1}"),
                "—".into(),
                "—".into(),
                "—".into(),
                "—".into(),
            ]);
            row.extend(ERRORS.iter().map(|_| "—".to_string()));
            row
        })
        .collect();
    let mut by_setting: BTreeMap<(u8, String), Vec<&RunRecord>> = BTreeMap::new();
    for r in &runs {
        by_setting
            .entry((r.experiment, r.strategy.clone()))
            .or_default()
            .push(r);
    }
    for ((experiment, strategy), group) in by_setting.iter().rev() {
        let scored: Vec<&&RunRecord> = group.iter().filter(|r| eai_view(r).0).collect();
        let n = scored.len();
        let views: Vec<_> = scored.iter().map(|r| eai_view(r)).collect();
        let goal_all = group
            .iter()
            .filter(|r| r.execution.as_ref().is_some_and(|e| e.run.goal_success))
            .count();
        let questions: Vec<f64> = group.iter().map(|r| r.questions as f64).collect();
        let attempts: Vec<f64> = group
            .iter()
            .filter_map(|r| r.execution.as_ref().map(|e| e.attempts as f64))
            .collect();
        let mut row = vec![
            format!("rap ({strategy})"),
            setting(*experiment).split(':').next().unwrap_or("").to_string(),
            n.to_string(),
            pct(views.iter().filter(|v| v.1).count(), n),
            pct(views.iter().filter(|v| v.2).count(), n),
            pct(scored.iter().filter(|r| eai_goal(r)).count(), n),
            format!("{} ({} of {})", pct(goal_all, group.len()), goal_all, group.len()),
            mean(&questions),
            mean(&attempts),
        ];
        row.extend(
            ERRORS
                .iter()
                .map(|k| pct(views.iter().filter(|v| v.3.as_deref() == Some(*k)).count(), n)),
        );
        rows.push(row);
    }
    let mut head: Vec<String> = [
        "model",
        "setting",
        "tasks EAI scores",
        "task success %",
        "execution success %",
        "EAI's goal check alone %",
        "goal reached, every condition, all tasks %",
        "questions a task",
        "runs a task",
    ]
    .map(String::from)
    .to_vec();
    head.extend(ERRORS.iter().map(|k| format!("{} %", k.replace('_', " "))));
    let mut tables = vec![Table {
        title: "VirtualHome: plans run in EAI's executor".into(),
        note: format!(
            "Each final plan was run in VirtualHome's evolving-graph executor (EAI, eai-eval 1.0.5). Task success and execution success are EAI's, on the tasks EAI scores (those whose reference passes its own goal check) with its goal check, which counts at most one relation goal, and its rule that an object it does not list for the task (a room walked to, say) or a verb outside its list (PLUGIN, PLUGOUT, RELEASE) is a hallucination; \"EAI's goal check alone\" leaves that rule out; \"goal reached\" counts every condition on every task run. Settings: {}; {}. Errors are shares of the tasks EAI scores. Published rows are EAI's leaderboard (Li et al., NeurIPS 2024), one plan in EAI's setting: not rerun here.",
            setting(EAI_EXPERIMENT),
            setting(1)
        ),
        head,
        rows,
    }];
    let mut activities: BTreeMap<String, [Vec<&RunRecord>; 2]> = BTreeMap::new();
    for r in &runs {
        let i = usize::from(r.experiment != EAI_EXPERIMENT);
        activities
            .entry(r.category.clone().unwrap_or_default())
            .or_default()[i]
            .push(r);
    }
    let rows = activities
        .into_iter()
        .map(|(activity, [eai, ours])| {
            let reached = |g: &[&RunRecord]| {
                let k = g
                    .iter()
                    .filter(|r| r.execution.as_ref().is_some_and(|e| e.run.goal_success))
                    .count();
                format!("{} of {}", k, g.len())
            };
            let questions: Vec<f64> = ours.iter().map(|r| r.questions as f64).collect();
            let attempts: Vec<f64> = ours
                .iter()
                .filter_map(|r| r.execution.as_ref().map(|e| e.attempts as f64))
                .collect();
            vec![
                activity,
                reached(&eai),
                reached(&ours),
                mean(&questions),
                mean(&attempts),
            ]
        })
        .collect();
    tables.push(Table {
        title: "VirtualHome per activity".into(),
        note: "Runs that reached the goal (every condition) in each setting, and rap's questions and plan runs a task.".into(),
        head: ["activity", "EAI's setting", "rap's setting", "questions a task", "runs a task"]
            .map(String::from)
            .to_vec(),
        rows,
    });
    tables
}
