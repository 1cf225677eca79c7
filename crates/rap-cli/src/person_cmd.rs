//! `rap person`: measures the person who answers in experiments (the rule-based simulated
//! person, or a model playing it with `--person-model`) on labelled questions: which
//! facts each answer gives, against the facts a careful person would use.

use crate::Fail;
use crate::model_args::ModelArgs;
use clap::Args;
use rap_eval::Scenario;
use rap_eval::model_person::{ModelPerson, PersonError};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Arguments of `rap person`.
#[derive(Debug, Clone, Args)]
pub struct PersonArgs {
    /// Labelled questions: a JSON list of `{scenario, question, facts}` (the facts a
    /// careful person would use, by id; `[]` where none does).
    #[arg(required = true, num_args = 1..)]
    pub labelled: Vec<PathBuf>,
    /// Folders where the scenarios the questions name are (`<scenario>.toml`); the
    /// labelled file's own folder is looked in first, and last a `shared/scenarios` beside
    /// any folder above it.
    #[arg(long, value_name = "DIR", default_value = "../shared/scenarios")]
    pub scenarios: Vec<PathBuf>,
    /// Let a model play the person (its name on the backend below) instead of the
    /// rule-based person.
    #[arg(long, value_name = "MODEL")]
    pub person_model: Option<String>,
    /// Print one JSON object: the totals and every question.
    #[arg(long)]
    pub json: bool,
    /// The backend the person model is reached on.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// One labelled question.
#[derive(Debug, Clone, serde::Deserialize)]
struct Labelled {
    scenario: String,
    question: String,
    facts: Vec<String>,
}

fn scenario(name: &str, near: &Path, dirs: &[PathBuf]) -> Result<Scenario, Fail> {
    let file = format!("{name}.toml");
    // Also a `shared/scenarios` beside any folder above the labelled file, so that the
    // default works from any folder, not only from the repository's root.
    let above = near
        .canonicalize()
        .unwrap_or_else(|_| near.to_path_buf())
        .ancestors()
        .map(|a| a.join("shared").join("scenarios"))
        .collect::<Vec<_>>();
    let path = std::iter::once(near.to_path_buf())
        .chain(dirs.iter().cloned())
        .chain(above)
        .map(|d| d.join(&file))
        .find(|p| p.exists())
        .ok_or_else(|| {
            Fail(
                2,
                format!("The scenario {name} is in none of the folders given (--scenarios)."),
            )
        })?;
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Fail(2, format!("The scenario {} cannot be read: {e}.", path.display())))?;
    Scenario::from_toml(&text).map_err(|e| Fail(2, format!("{}: {e}.", path.display())))
}

/// `rap person`: prints how many questions got exactly the labelled facts, how many wrong
/// facts were given and how many were left out (and, for a person model, how many of its
/// replies could not be read); exit 0, 2 for bad input, 1 when the person model cannot be
/// reached.
pub async fn person(args: PersonArgs) -> Result<i32, Fail> {
    let model = args.model.person_model(args.person_model.as_deref(), &[]).await?;
    let mut rows = Vec::new();
    let (mut exact, mut wrong, mut missed, mut bad) = (0usize, 0usize, 0usize, 0usize);
    for file in &args.labelled {
        let text = std::fs::read_to_string(file)
            .map_err(|e| Fail(2, format!("{} cannot be read: {e}.", file.display())))?;
        let set: Vec<Labelled> = serde_json::from_str(&text).map_err(|e| {
            Fail(
                2,
                format!("{} is not a list of labelled questions: {e}.", file.display()),
            )
        })?;
        let near = file.parent().unwrap_or(Path::new("."));
        let mut scenarios = std::collections::BTreeMap::new();
        for q in set {
            if !scenarios.contains_key(&q.scenario) {
                scenarios.insert(q.scenario.clone(), scenario(&q.scenario, near, &args.scenarios)?);
            }
            let s = &scenarios[&q.scenario];
            if let Some(id) = q.facts.iter().find(|id| !s.facts.iter().any(|f| &f.id == *id)) {
                return Err(Fail(
                    2,
                    format!(
                        "{}: the scenario {} has no fact {id}.",
                        file.display(),
                        q.scenario
                    ),
                ));
            }
            let mut unreadable = None;
            let (answer, given) = match &model {
                Some(m) => match ModelPerson::new(m.clone(), s)
                    .ask(std::slice::from_ref(&q.question))
                    .await
                {
                    Ok(a) => a
                        .into_iter()
                        .next()
                        .map_or((None, Vec::new()), |a| (a.text, a.facts)),
                    // A reply the person cannot be read from is a question it did not
                    // answer, counted; a model that cannot be reached ends the measurement.
                    Err(PersonError::Reply(why)) => {
                        unreadable = Some(why);
                        (None, Vec::new())
                    }
                    Err(PersonError::Model(why)) => return Err(Fail(1, format!("{why}."))),
                },
                None => {
                    let p = s.person();
                    let given = p.facts_for(&q.question).iter().map(|f| f.to_string()).collect();
                    (p.answer_one(&q.question), given)
                }
            };
            let w = given.iter().filter(|g| !q.facts.contains(g)).count();
            let m = q.facts.iter().filter(|e| !given.contains(e)).count();
            wrong += w;
            missed += m;
            exact += usize::from(w == 0 && m == 0);
            bad += usize::from(unreadable.is_some());
            rows.push(json!({
                "scenario": q.scenario, "question": q.question, "expected": q.facts,
                "given": given, "answer": answer, "exact": w == 0 && m == 0,
                "unreadable": unreadable,
            }));
        }
    }
    let who = args.person_model.as_ref().map_or_else(
        || "the rule-based simulated person".to_string(),
        |m| format!("a person played by {m}"),
    );
    let n = rows.len();
    if args.json {
        outln!(
            "{}",
            json!({"person": who, "questions": n, "exact": exact, "wrong_facts": wrong, "missed_facts": missed, "unreadable_replies": bad, "answers": rows})
        );
    } else {
        for r in rows.iter().filter(|r| r["exact"] == false) {
            outln!(
                "{} | {} | expected {} | given {}",
                r["scenario"].as_str().unwrap_or_default(),
                r["question"].as_str().unwrap_or_default(),
                list(&r["expected"]),
                list(&r["given"])
            );
        }
        let unread = if bad > 0 {
            format!(", {bad} replies it could not be read from")
        } else {
            String::new()
        };
        outln!(
            "{who}: {exact} of {n} exact ({:.1} %), {wrong} wrong facts given, {missed} facts left out{unread}.",
            if n == 0 {
                0.0
            } else {
                100.0 * exact as f64 / n as f64
            }
        );
    }
    Ok(0)
}

fn list(v: &Value) -> String {
    let ids: Vec<&str> = v
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if ids.is_empty() {
        "none".into()
    } else {
        ids.join(", ")
    }
}
