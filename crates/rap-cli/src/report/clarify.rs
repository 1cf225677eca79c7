//! The calibrated-clarification table: per strategy, how often the calibrated set held the
//! intent (with its 95 % interval, beside the promised 1 − ε), how often the robot asked
//! before planning, and the sets' mean size.

use crate::benchmarks::Table;
use crate::store::RunRecord;
use std::collections::BTreeMap;

/// The table, when the records were made with `--clarify calibrated`.
pub fn table(records: &[RunRecord]) -> Option<Table> {
    let mut by: BTreeMap<&str, Vec<&RunRecord>> = BTreeMap::new();
    for r in records
        .iter()
        .filter(|r| r.clarify.is_some() && r.experiment == 1)
    {
        by.entry(r.strategy.as_str()).or_default().push(r);
    }
    if by.is_empty() {
        return None;
    }
    let rows = by
        .into_iter()
        .map(|(strategy, runs)| {
            let judged: Vec<bool> = runs
                .iter()
                .filter_map(|r| r.clarify.as_ref().and_then(|c| c.covered))
                .collect();
            let covered = judged.iter().filter(|c| **c).count();
            let (lo, hi) = rap_eval::stats::wilson(covered, judged.len());
            let asked = runs
                .iter()
                .filter(|r| r.clarify.as_ref().is_some_and(|c| c.asked))
                .count();
            let size = runs
                .iter()
                .map(|r| r.clarify.as_ref().map_or(0, |c| c.set))
                .sum::<usize>() as f64
                / runs.len() as f64;
            let coverage = if judged.is_empty() {
                "—".to_string()
            } else {
                format!(
                    "{:.1}% ({:.1}% to {:.1}%)",
                    100.0 * covered as f64 / judged.len() as f64,
                    100.0 * lo,
                    100.0 * hi
                )
            };
            vec![
                strategy.to_string(),
                runs.len().to_string(),
                coverage,
                format!("{:.1}%", 100.0 * asked as f64 / runs.len() as f64),
                format!("{size:.2}"),
            ]
        })
        .collect();
    Some(Table {
        title: "Calibrated clarification".into(),
        note: "With --clarify calibrated: how often the calibrated set held the intent (the task's success rule met \
               by an option in the set), with its 95 % Wilson interval, to compare with the promised 1 − ε of the \
               calibration named in the settings (it holds only for tasks like the calibration tasks); how often the \
               set called for a question before the first plan; the sets' mean size (\"not listed\" counted)."
            .into(),
        head: ["strategy", "runs", "coverage (95 % interval)", "asked before planning", "mean set size"]
            .map(String::from)
            .to_vec(),
        rows,
    })
}
