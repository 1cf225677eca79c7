//! The recorded replies of a capable model to rap's own prompts
//! (`../shared/data/replies/*.jsonl`: one request and its reply a line), grouped into the
//! sessions they came from, for replaying reply by reply.

use crate::files::shared;
use serde_json::Value;

/// The two files of whole recorded experiments on the two scenarios of `../shared/scenarios`.
pub const SESSIONS: [&str; 2] = ["capable-model-replies.jsonl", "capable-model-replies-2.jsonl"];

/// Every recorded file: the third holds the `orange-juice` and `tidy-books` runs (their
/// scenarios beside it), whose Experiment 3 households are grouped by experiment too.
pub const ALL: [&str; 3] = [
    "capable-model-replies.jsonl",
    "capable-model-replies-2.jsonl",
    "capable-model-replies-3.jsonl",
];

/// One recorded session: a scenario, strategy and experiment of one file.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// The file it is in.
    pub file: String,
    /// The scenario's id.
    pub scenario: String,
    /// The strategy's name (`paper`, `compact`).
    pub strategy: String,
    /// The experiment (1, 2, 3).
    pub experiment: u64,
    /// Its replies in the order they stand in the file.
    pub replies: Vec<String>,
    /// Whether each reply answered a repair request (its request's last message began
    /// with [`crate::model::REPAIR_REQUEST`]).
    pub repairs: Vec<bool>,
}

/// The lines of a recorded file as JSON values; panics with the file's name when it is
/// not there or a line is no JSON.
pub fn lines(file: &str) -> Vec<Value> {
    let path = shared(&format!("data/replies/{file}"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{file}: {e}")))
        .collect()
}

/// The sessions of these files, in the order they first appear.
pub fn recorded(files: &[&str]) -> Vec<Recorded> {
    let mut out: Vec<Recorded> = Vec::new();
    for file in files {
        for v in lines(file) {
            let scenario = v["scenario"].as_str().unwrap_or_default().to_string();
            let strategy = v["strategy"].as_str().unwrap_or_default().to_string();
            let experiment = v["experiment"].as_u64().unwrap_or_default();
            let reply = v["reply"].as_str().unwrap_or_default().to_string();
            let repair = v["messages"]
                .as_array()
                .and_then(|m| m.last())
                .and_then(|m| m["content"].as_str())
                .is_some_and(|c| c.starts_with(crate::model::REPAIR_REQUEST));
            let same = |r: &&mut Recorded| {
                r.file == *file
                    && r.scenario == scenario
                    && r.strategy == strategy
                    && r.experiment == experiment
            };
            match out.iter_mut().find(same) {
                Some(r) => {
                    r.replies.push(reply);
                    r.repairs.push(repair);
                }
                None => out.push(Recorded {
                    file: file.to_string(),
                    scenario,
                    strategy,
                    experiment,
                    replies: vec![reply],
                    repairs: vec![repair],
                }),
            }
        }
    }
    out
}

/// One session's replies round by round (by how many messages each request held).
pub fn rounds(file: &str, scenario: &str, experiment: u64, strategy: &str) -> Vec<String> {
    let mut rounds: Vec<(usize, String)> = lines(file)
        .into_iter()
        .filter(|v| v["scenario"] == scenario && v["experiment"] == experiment && v["strategy"] == strategy)
        .map(|v| {
            (
                v["messages"].as_array().map_or(0, Vec::len),
                v["reply"].as_str().unwrap_or_default().to_string(),
            )
        })
        .collect();
    rounds.sort();
    rounds.into_iter().map(|(_, r)| r).collect()
}
