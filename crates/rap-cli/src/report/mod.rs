//! `rap report`: the stored runs as JSON, Markdown and one offline HTML file, with the
//! paper's tables (RAPs before and after, Experiment 2 side by side, figures per task)
//! and SVG charts comparing strategies. The report is built once as a
//! [`Document`] (sections of paragraphs, tables, plans and charts) that `render.rs`
//! writes as Markdown and as HTML. Rendering is pure: records in, text out.

use crate::store::RunRecord;
use rap_core::{Mark, Plan, align_plans, step_line};
use rap_eval::stats::{Interval, mean_ci, paired};
use std::collections::BTreeMap;

mod clarify;
mod document;
mod memory;
mod render;
mod virtualhome;
use document::{Block, Comparison, Document, Section};
pub use render::bar_chart;

/// The paper's figures, to compare with: questions per task (both tasks) and rounds.
pub fn paper_figures(scenario: &str) -> Option<(f64, f64)> {
    match scenario {
        "scrambled-egg" => Some((2.66, 2.33)),
        "cut-carrots" => Some((2.66, 2.00)),
        _ => None,
    }
}

/// Means over the runs of one scenario, strategy and experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Scenario id.
    pub scenario: String,
    /// Strategy.
    pub strategy: String,
    /// Experiment.
    pub experiment: u8,
    /// Runs stored.
    pub runs: usize,
    /// Runs that made a final plan.
    pub ok: usize,
    /// Questions (mean and 95 % interval over the runs that made a final plan).
    pub questions: Interval,
    /// Rounds.
    pub rounds: Interval,
    /// Prompt tokens.
    pub prompt_tokens: Interval,
    /// Completion tokens.
    pub completion_tokens: Interval,
    /// Wall time in seconds.
    pub seconds: Interval,
    /// Critical recall (over runs that have it).
    pub critical_recall: Option<Interval>,
    /// Useful recall.
    pub useful_recall: Option<Interval>,
    /// Unimportant questions.
    pub unimportant: Interval,
    /// Runs whose plan leapt.
    pub leaps: usize,
    /// World-check findings per final plan: inconsistencies and missing facts, not the
    /// assumptions the plan states.
    pub findings: Interval,
    /// Critical facts asked about per run.
    pub critical_asked: Interval,
    /// Useful facts asked about per run.
    pub useful_asked: Interval,
    /// Defaults the final plan says it assumed.
    pub defaults_assumed: Interval,
    /// Glances at the model's own choices before the end (counted apart from questions).
    pub confirmations: Interval,
    /// Choices the person corrected at them.
    pub corrected: Interval,
    /// Questions no fact covers.
    pub uncovered: Interval,
}

/// Summaries of runs grouped by a key.
fn summarise<K: Ord + Clone>(records: &[RunRecord], key: impl Fn(&RunRecord) -> K) -> Vec<(K, Summary)> {
    let mut groups: BTreeMap<K, Vec<&RunRecord>> = BTreeMap::new();
    for r in records {
        groups.entry(key(r)).or_default().push(r);
    }
    groups
        .into_iter()
        .map(|(k, rs)| {
            let ok: Vec<&&RunRecord> = rs.iter().filter(|r| r.status == "ok").collect();
            let m = |f: &dyn Fn(&RunRecord) -> f64| interval(ok.iter().map(|r| f(r)));
            let s = Summary {
                scenario: rs[0].scenario.clone(),
                strategy: rs[0].strategy.clone(),
                experiment: rs[0].experiment,
                runs: rs.len(),
                ok: ok.len(),
                questions: m(&|r| r.questions as f64),
                rounds: m(&|r| f64::from(r.rounds)),
                prompt_tokens: m(&|r| r.prompt_tokens as f64),
                completion_tokens: m(&|r| r.completion_tokens as f64),
                seconds: m(&|r| r.wall_ms as f64 / 1000.0),
                critical_recall: mean_ci(&ok.iter().filter_map(|r| r.critical_recall).collect::<Vec<_>>()),
                useful_recall: mean_ci(&ok.iter().filter_map(|r| r.useful_recall).collect::<Vec<_>>()),
                unimportant: m(&|r| r.unimportant_questions as f64),
                leaps: ok.iter().filter(|r| r.leap).count(),
                findings: m(&|r| defects(r) as f64),
                critical_asked: m(&|r| r.critical_asked as f64),
                useful_asked: m(&|r| r.useful_asked as f64),
                defaults_assumed: m(&|r| r.defaults_assumed as f64),
                confirmations: m(&|r| r.confirmations as f64),
                corrected: m(&|r| r.corrected as f64),
                uncovered: m(&|r| r.uncovered as f64),
            };
            (k, s)
        })
        .collect()
}

/// The interval of the values; zero over nothing (tables show "—" where no run finished).
fn interval(values: impl Iterator<Item = f64>) -> Interval {
    let v: Vec<f64> = values.collect();
    mean_ci(&v).unwrap_or(Interval {
        mean: 0.0,
        half: None,
        n: 0,
    })
}

/// A share with its interval, in percent: `67% ± 20`.
fn pct_ci(v: Option<Interval>) -> String {
    v.map_or_else(
        || "—".into(),
        |i| match i.half {
            Some(h) => format!("{:.0}% ± {:.0}", i.mean * 100.0, h * 100.0),
            None => format!("{:.0}%", i.mean * 100.0),
        },
    )
}

/// Two plans as aligned rows: (mark, left step, right step).
fn side_by_side(left: &Plan, right: &Plan) -> Vec<(Mark, String, String)> {
    align_plans(left, right)
        .into_iter()
        .map(|(a, b, m)| {
            (
                m,
                a.map(|i| step_line(&left.steps[i])).unwrap_or_default(),
                b.map(|j| step_line(&right.steps[j])).unwrap_or_default(),
            )
        })
        .collect()
}

/// The representative run of a scenario and strategy: trial 1 if it succeeded, else the
/// first that did.
fn representative<'a>(
    records: &'a [RunRecord],
    scenario: &str,
    strategy: &str,
    experiment: u8,
) -> Option<&'a RunRecord> {
    records
        .iter()
        .filter(|r| {
            r.scenario == scenario
                && r.strategy == strategy
                && r.experiment == experiment
                && r.final_plan.is_some()
        })
        .min_by_key(|r| r.trial)
}

fn finding_lines(r: &RunRecord) -> Vec<String> {
    r.findings
        .iter()
        .map(|f| format!("step {} {}: {}", f.step, f.rule.as_str(), f.message))
        .chain(r.safety.iter().map(|f| {
            format!(
                "step {} safety {} ({}): {}",
                f.step,
                f.rule,
                f.level.as_str(),
                f.message
            )
        }))
        .collect()
}

fn comparisons(records: &[RunRecord]) -> Vec<(String, Vec<Comparison>)> {
    let mut keys: Vec<(String, String)> = records
        .iter()
        .filter(|r| r.experiment == 1)
        .map(|r| (r.scenario.clone(), r.strategy.clone()))
        .collect();
    keys.sort();
    keys.dedup();
    let mut out: Vec<(String, Vec<Comparison>)> = Vec::new();
    for (scenario, strategy) in keys {
        let Some(e1) = representative(records, &scenario, &strategy, 1) else {
            continue;
        };
        let mut list = Vec::new();
        if let (Some(first), Some(last)) = (&e1.initial_plan, &e1.final_plan) {
            list.push(Comparison {
                title: format!(
                    "Experiment 1 ({strategy}, trial {}): the first RAP and the final RAP",
                    e1.trial
                ),
                left_title: "(a) first RAP, from the command alone".into(),
                right_title: format!("(b) final RAP after {} round(s)", e1.rounds),
                rows: side_by_side(first, last),
                findings: Some(finding_lines(e1)),
            });
        }
        if let (Some(last), Some(e2)) = (&e1.final_plan, representative(records, &scenario, &strategy, 2))
            && let Some(elab) = &e2.final_plan
        {
            list.push(Comparison {
                title: format!(
                    "Experiment 2 ({strategy}): the final RAP beside the RAP from the elaborated command"
                ),
                left_title: "(a) final RAP from the short command".into(),
                right_title: "(b) RAP from the human-elaborated command".into(),
                rows: side_by_side(last, elab),
                findings: None,
            });
        }
        if !list.is_empty() {
            match out.iter_mut().find(|(s, _)| *s == scenario) {
                Some((_, l)) => l.extend(list),
                None => out.push((scenario, list)),
            }
        }
    }
    out
}

const FIGURE_HEAD: [&str; 15] = [
    "scenario",
    "strategy",
    "exp",
    "runs (ok)",
    "questions",
    "rounds",
    "prompt tok",
    "completion tok",
    "time s",
    "critical recall",
    "useful recall",
    "unimportant q",
    "leaps",
    "check findings",
    "paper q / rounds",
];

fn figure_row(s: &Summary) -> Vec<String> {
    if s.ok == 0 {
        // No final plan to measure: means over nothing would read as zeros.
        let mut row = vec![
            s.scenario.clone(),
            s.strategy.clone(),
            s.experiment.to_string(),
            format!("{} (0)", s.runs),
        ];
        row.resize(FIGURE_HEAD.len(), "—".into());
        return row;
    }
    vec![
        s.scenario.clone(),
        s.strategy.clone(),
        s.experiment.to_string(),
        format!("{} ({})", s.runs, s.ok),
        s.questions.show(2),
        s.rounds.show(2),
        s.prompt_tokens.show(0),
        s.completion_tokens.show(0),
        s.seconds.show(1),
        pct_ci(s.critical_recall),
        pct_ci(s.useful_recall),
        s.unimportant.show(2),
        s.leaps.to_string(),
        s.findings.show(2),
        match (s.experiment, paper_figures(&s.scenario)) {
            (1, Some((q, r))) => format!("{q:.2} / {r:.2}"),
            _ => "—".into(),
        },
    ]
}

/// The figures per scenario, strategy and experiment, for the tables and charts.
pub fn summaries(records: &[RunRecord]) -> Vec<Summary> {
    summarise(records, |r| {
        (r.scenario.clone(), r.strategy.clone(), r.experiment)
    })
    .into_iter()
    .map(|(_, s)| s)
    .collect()
}

/// The runs of one results database, with the label it is shown under.
#[derive(Debug, Clone)]
pub struct Db {
    /// How the database is named in the report's tables (its file name).
    pub label: String,
    /// The settings its runs were made with, when stored.
    pub settings: Option<String>,
    /// Its runs.
    pub records: Vec<RunRecord>,
}

/// A figure read from a run, for paired comparisons: name, decimals, the value.
type Figure = (&'static str, usize, fn(&RunRecord) -> Option<f64>);

const PAIRED_FIGURES: [Figure; 9] = [
    ("questions", 2, |r| Some(r.questions as f64)),
    ("rounds", 2, |r| Some(f64::from(r.rounds))),
    ("prompt tokens", 0, |r| Some(r.prompt_tokens as f64)),
    ("completion tokens", 0, |r| Some(r.completion_tokens as f64)),
    ("time s", 1, |r| Some(r.wall_ms as f64 / 1000.0)),
    ("critical recall", 2, |r| r.critical_recall),
    ("useful recall", 2, |r| r.useful_recall),
    ("unimportant q", 2, |r| Some(r.unimportant_questions as f64)),
    ("check findings", 2, |r| Some(defects(r) as f64)),
];

const PAIRED_HEAD: [&str; 5] = [
    "figure",
    "pairs",
    "difference (b − a)",
    "95 % interval",
    "reading",
];

/// One row per figure: the mean difference b − a over the pairs with its 95 % interval,
/// and what it says (a sign only where the interval leaves out zero).
fn paired_rows(pairs: &[(&RunRecord, &RunRecord)]) -> Vec<Vec<String>> {
    PAIRED_FIGURES
        .iter()
        .filter_map(|(name, decimals, get)| {
            let values: Vec<(Option<f64>, Option<f64>)> =
                pairs.iter().map(|(a, b)| (get(a), get(b))).collect();
            let d = paired(&values)?;
            let reading = if !d.excludes_zero() {
                "no clear difference"
            } else if d.mean > 0.0 {
                "higher in b"
            } else {
                "lower in b"
            };
            let range = match d.half {
                Some(_) => format!("[{:.*}, {:.*}]", decimals, d.low(), decimals, d.high()),
                None => "—".into(),
            };
            Some(vec![
                name.to_string(),
                d.n.to_string(),
                d.show(*decimals),
                range,
                reading.into(),
            ])
        })
        .collect()
}

/// Runs of the two strategies on the same scenario, experiment and trial, both finished.
fn strategy_pairs(records: &[RunRecord], experiment: u8) -> Vec<(&RunRecord, &RunRecord)> {
    let ok = |r: &&RunRecord| r.status == "ok" && r.experiment == experiment;
    let mut out = Vec::new();
    for a in records.iter().filter(ok).filter(|r| r.strategy == "paper") {
        if let Some(b) = records
            .iter()
            .filter(ok)
            .find(|b| b.strategy == "compact" && b.scenario == a.scenario && b.trial == a.trial)
        {
            out.push((a, b));
        }
    }
    out
}

/// Runs of two databases under the same key, both finished.
fn db_pairs<'a>(a: &'a [RunRecord], b: &'a [RunRecord]) -> Vec<(&'a RunRecord, &'a RunRecord)> {
    a.iter()
        .filter(|r| r.status == "ok")
        .filter_map(|x| {
            b.iter()
                .find(|y| {
                    y.status == "ok"
                        && y.scenario == x.scenario
                        && y.experiment == x.experiment
                        && y.strategy == x.strategy
                        && y.trial == x.trial
                })
                .map(|y| (x, y))
        })
        .collect()
}

/// The paired comparisons a report holds: a title, what a and b are, the rows.
fn paired_sections(dbs: &[Db]) -> Vec<(String, Vec<Vec<String>>)> {
    let mut out = Vec::new();
    for db in dbs {
        for experiment in [1u8, 2] {
            let pairs = strategy_pairs(&db.records, experiment);
            if pairs.len() >= 2 {
                let of = if dbs.len() > 1 {
                    format!(" ({})", db.label)
                } else {
                    String::new()
                };
                out.push((
                    format!("Experiment {experiment}{of}: a = paper, b = compact, paired by task and trial"),
                    paired_rows(&pairs),
                ));
            }
        }
    }
    if let Some((first, rest)) = dbs.split_first() {
        for other in rest {
            let pairs = db_pairs(&first.records, &other.records);
            if pairs.len() >= 2 {
                out.push((
                    format!(
                        "a = {}, b = {}, paired by task, experiment, strategy and trial",
                        first.label, other.label
                    ),
                    paired_rows(&pairs),
                ));
            }
        }
    }
    out
}

/// What the "Questions asked" table counts.
const QUESTIONS_NOTE: &str = "Per run: the scenario's critical and useful facts some question asked about, the steps of the final plan marked ASSUMED (a default instead of a question), and questions about no fact.";

/// How to read the paired comparisons.
const PAIRED_NOTE: &str = "The mean difference b − a over runs of the same task and trial, with its 95 % interval (paired t). A sign is read only where the interval leaves out zero.";

/// "db.sqlite (its settings): 24 runs stored, 0 failed." (the name only with several).
fn stored_line(db: &Db, many: bool) -> String {
    let failed = db.records.iter().filter(|r| r.status != "ok").count();
    let of = match (&db.settings, many) {
        (Some(s), true) => format!("{} ({s}): ", db.label),
        (None, true) => format!("{}: ", db.label),
        _ => String::new(),
    };
    format!(
        "{of}{} runs stored, {failed} failed. Questions answered by {}.",
        db.records.len(),
        answered_by(db.settings.as_deref(), &db.records)
    )
}

/// Who answered the questions, from the stored settings: a model playing the person
/// (`person=model:...`), else the rule-based simulated person, with what it knows for
/// the tasks' sources (a scenario's facts, IntroPlan's or AmbiK's user intent).
fn answered_by(settings: Option<&str>, records: &[RunRecord]) -> String {
    if let Some(m) = settings.and_then(|s| s.split("; person=model:").nth(1)) {
        return format!(
            "a person played by the model {}",
            m.split("; ").next().unwrap_or(m)
        );
    }
    let mut knows: Vec<&str> = Vec::new();
    for r in records {
        let what = match r.source {
            rap_eval::tasks::Source::Scenario => "each scenario's facts",
            rap_eval::tasks::Source::Introplan => "IntroPlan's user intent (the object and the place)",
            rap_eval::tasks::Source::Ambik => "AmbiK's user intent",
            rap_eval::tasks::Source::Virtualhome => "each VirtualHome task's description and goal in words",
        };
        if !knows.contains(&what) {
            knows.push(what);
        }
    }
    match knows.as_slice() {
        [] => "the rule-based simulated person".into(),
        _ => format!(
            "the rule-based simulated person, who knows {}",
            knows.join(" and ")
        ),
    }
}

/// The figures table of one or more databases (a first column names the database when
/// there are several).
fn figure_table(dbs: &[Db]) -> (Vec<String>, Vec<Vec<String>>) {
    let many = dbs.len() > 1;
    let mut head: Vec<String> = FIGURE_HEAD.iter().map(|h| h.to_string()).collect();
    if many {
        head.insert(0, "database".into());
    }
    let mut rows = Vec::new();
    for db in dbs {
        for s in summaries(&db.records) {
            let mut row = figure_row(&s);
            if many {
                row.insert(0, db.label.clone());
            }
            rows.push(row);
        }
    }
    (head, rows)
}

/// Which questions were asked (Experiment 1): facts of each importance asked about,
/// defaults the final plan says it assumed, and questions no fact covers.
fn question_table(dbs: &[Db]) -> (Vec<String>, Vec<Vec<String>>) {
    let many = dbs.len() > 1;
    let mut head: Vec<String> = [
        "scenario",
        "strategy",
        "runs (ok)",
        "critical facts asked",
        "useful facts asked",
        "defaults assumed",
        "glances at its choices",
        "choices corrected",
        "questions no fact covers",
    ]
    .iter()
    .map(|h| h.to_string())
    .collect();
    if many {
        head.insert(0, "database".into());
    }
    let mut rows = Vec::new();
    for db in dbs {
        for s in summaries(&db.records)
            .into_iter()
            .filter(|s| s.experiment == 1 && s.ok > 0)
        {
            let mut row = vec![
                s.scenario.clone(),
                s.strategy.clone(),
                format!("{} ({})", s.runs, s.ok),
                s.critical_asked.show(2),
                s.useful_asked.show(2),
                s.defaults_assumed.show(2),
                s.confirmations.show(2),
                s.corrected.show(2),
                s.uncovered.show(2),
            ];
            if many {
                row.insert(0, db.label.clone());
            }
            rows.push(row);
        }
    }
    (head, rows)
}

/// The whole report as Markdown.
pub fn markdown(records: &[RunRecord]) -> String {
    markdown_many(&[Db {
        label: String::new(),
        settings: None,
        records: records.to_vec(),
    }])
}

/// The whole report as one HTML file with inline styles and SVG: it opens offline.
pub fn html(records: &[RunRecord]) -> String {
    html_many(&[Db {
        label: String::new(),
        settings: None,
        records: records.to_vec(),
    }])
}

/// The Markdown report of several databases side by side (the first one's plans shown).
pub fn markdown_many(dbs: &[Db]) -> String {
    render::markdown(&document(dbs))
}

/// The HTML report of several databases side by side (the first one's plans shown).
pub fn html_many(dbs: &[Db]) -> String {
    render::html(&document(dbs))
}

/// The strategies' bar charts of Experiment 1.
fn charts(records: &[RunRecord]) -> Vec<String> {
    let sums: Vec<Summary> = summaries(records)
        .into_iter()
        .filter(|s| s.experiment == 1)
        .collect();
    let label = |s: &Summary| format!("{} · {}", s.scenario, s.strategy);
    let bars = |f: &dyn Fn(&Summary) -> Interval| sums.iter().map(|s| (label(s), f(s))).collect::<Vec<_>>();
    vec![
        bar_chart(
            "Prompt tokens per finished plan (Experiment 1)",
            &bars(&|s| s.prompt_tokens),
            &|v| format!("{v:.0}"),
        ),
        bar_chart("Questions asked", &bars(&|s| s.questions), &|v| format!("{v:.2}")),
        bar_chart("Rounds", &bars(&|s| s.rounds), &|v| format!("{v:.2}")),
        bar_chart(
            "Critical recall",
            &bars(&|s| {
                s.critical_recall.unwrap_or(Interval {
                    mean: 0.0,
                    half: None,
                    n: 0,
                })
            }),
            &|v| format!("{:.0}%", v * 100.0),
        ),
    ]
}

const FIGURES_NOTE: &str = "Mean ± half the 95 % confidence interval (Student's t) over the runs that made a final plan; \"runs (ok)\" gives their number.";

/// The paper's own figures, said only beside runs of the paper's tasks.
const PAPER_NOTE: &str = " The paper (GPT-4) reports 2.66 questions per task and 2.33 rounds for *Make scrambled egg*, 2.00 for *Cut carrots*.";

fn table(head: &[String], rows: Vec<Vec<String>>) -> Block {
    Block::Table(head.to_vec(), rows)
}

fn document(dbs: &[Db]) -> Document {
    let records: &[RunRecord] = dbs.first().map_or(&[], |d| &d.records);
    let mut sections = Vec::new();
    let (head, rows) = figure_table(dbs);
    sections.push(Section {
        title: "Figures per task".into(),
        blocks: vec![
            Block::Para(if records.iter().any(|r| paper_figures(&r.scenario).is_some()) {
                format!("{FIGURES_NOTE}{PAPER_NOTE}")
            } else {
                FIGURES_NOTE.into()
            }),
            table(&head, rows),
        ],
    });
    let tasks = task_rows(dbs);
    if !tasks.is_empty() {
        sections.push(Section {
            title: "Tasks".into(),
            blocks: vec![
                Block::Para(
                    "What each task asked the robot, per experiment (2 is the elaborated command).".into(),
                ),
                table(&["scenario".into(), "exp".into(), "command".into()], tasks),
            ],
        });
    }
    let (qhead, qrows) = question_table(dbs);
    if !qrows.is_empty() {
        sections.push(Section {
            title: "Questions asked (Experiment 1)".into(),
            blocks: vec![Block::Para(QUESTIONS_NOTE.into()), table(&qhead, qrows)],
        });
    }
    let paired = paired_sections(dbs);
    if !paired.is_empty() {
        let mut blocks = vec![Block::Para(PAIRED_NOTE.into())];
        for (title, rows) in paired {
            blocks.push(Block::Heading(title));
            blocks.push(Block::Table(PAIRED_HEAD.map(String::from).to_vec(), rows));
        }
        sections.push(Section {
            title: "Paired comparisons".into(),
            blocks,
        });
    }
    sections.push(Section {
        title: "Strategies compared".into(),
        blocks: vec![Block::Charts {
            svgs: charts(records),
            strategies: records.iter().map(|r| r.strategy.clone()).collect(),
        }],
    });
    for t in crate::benchmarks::tables(records)
        .into_iter()
        .chain(memory::table(records))
        .chain(clarify::table(records))
        .chain(virtualhome::tables(records))
    {
        sections.push(Section {
            title: t.title,
            blocks: vec![Block::Para(t.note), Block::Table(t.head, t.rows)],
        });
    }
    for (scenario, comps) in comparisons(records) {
        sections.push(Section {
            title: scenario,
            blocks: comps.into_iter().map(Block::Plans).collect(),
        });
    }
    let failures: Vec<String> = records
        .iter()
        .filter(|r| r.status != "ok")
        .map(|r| {
            format!(
                "{} / exp {} / {} / trial {}: {}",
                r.scenario,
                r.experiment,
                r.strategy,
                r.trial,
                r.failure.as_deref().unwrap_or("unknown")
            )
        })
        .collect();
    if !failures.is_empty() {
        sections.push(Section {
            title: "Failed runs".into(),
            blocks: vec![Block::List(failures)],
        });
    }
    Document {
        opening: dbs.iter().map(|db| stored_line(db, dbs.len() > 1)).collect(),
        sections,
    }
}

/// Each task's command, once per scenario and experiment, in the order runs were stored.
fn task_rows(dbs: &[Db]) -> Vec<Vec<String>> {
    let mut rows: Vec<Vec<String>> = Vec::new();
    for r in dbs.iter().flat_map(|d| &d.records) {
        let key = [r.scenario.clone(), r.experiment.to_string()];
        if !r.command.is_empty() && !rows.iter().any(|row| row[..2] == key) {
            rows.push(vec![key[0].clone(), key[1].clone(), r.command.clone()]);
        }
    }
    rows
}

/// A run's world-check findings that are defects (inconsistencies and missing facts), not
/// assumptions the plan states.
fn defects(r: &RunRecord) -> usize {
    r.findings
        .iter()
        .filter(|f| f.kind != rap_core::check::FindingKind::Assumption)
        .count()
}
