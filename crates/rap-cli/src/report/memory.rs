//! Experiment 3's table: each task of a household sequence with the questions the person
//! got without memory (Experiment 1) and with it, and what memory saved.

use crate::benchmarks::Table;
use crate::store::RunRecord;
use std::collections::BTreeMap;

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn num(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |x| format!("{x:.2}"))
}

/// The table, when the records hold an Experiment 3 sequence.
pub fn table(records: &[RunRecord]) -> Option<Table> {
    let ok = |r: &&RunRecord| r.status == "ok";
    // (strategy, position) -> the task and its runs with memory.
    let mut with: BTreeMap<(String, u32), (String, Vec<&RunRecord>)> = BTreeMap::new();
    for r in records.iter().filter(ok).filter(|r| r.experiment == 3) {
        let Some(pos) = r.position else { continue };
        with.entry((r.strategy.clone(), pos))
            .or_insert_with(|| (r.scenario.clone(), Vec::new()))
            .1
            .push(r);
    }
    if with.is_empty() {
        return None;
    }
    let mut rows = Vec::new();
    let mut totals: BTreeMap<String, (f64, f64, f64, bool)> = BTreeMap::new();
    for ((strategy, pos), (scenario, runs)) in &with {
        let without: Vec<f64> = records
            .iter()
            .filter(ok)
            .filter(|r| r.experiment == 1 && &r.scenario == scenario && &r.strategy == strategy)
            .map(|r| r.questions as f64)
            .collect();
        let asked: Vec<f64> = runs.iter().map(|r| r.questions as f64).collect();
        let recalled: Vec<f64> = runs.iter().map(|r| r.recalled as f64).collect();
        let (off, on) = (mean(&without), mean(&asked));
        let saved = off.zip(on).map(|(a, b)| a - b);
        let t = totals.entry(strategy.clone()).or_insert((0.0, 0.0, 0.0, true));
        match (off, on) {
            (Some(a), Some(b)) => {
                t.0 += a;
                t.1 += b;
            }
            _ => t.3 = false,
        }
        t.2 += mean(&recalled).unwrap_or(0.0);
        rows.push(vec![
            strategy.clone(),
            pos.to_string(),
            scenario.clone(),
            runs.len().to_string(),
            num(off),
            num(on),
            num(mean(&recalled)),
            num(saved),
        ]);
    }
    for (strategy, (off, on, recalled, whole)) in totals {
        let (off, on, saved) = if whole {
            (num(Some(off)), num(Some(on)), num(Some(off - on)))
        } else {
            ("—".into(), num(Some(on)), "—".into())
        };
        rows.push(vec![
            strategy,
            "all".into(),
            "the whole sequence".into(),
            String::new(),
            off,
            on,
            num(Some(recalled)),
            saved,
        ]);
    }
    Some(Table {
        title: "Household memory (Experiment 3)".into(),
        note: "The tasks one after another in one household whose memory starts empty: the questions the person \
               got for each task without memory (Experiment 1's runs of the same task) and with it, the model's \
               questions answered from memory instead, and the questions saved (without less with), as means over \
               trials; the last row sums the sequence. A task early in the sequence has little to remember."
            .into(),
        head: [
            "strategy",
            "#",
            "task",
            "trials",
            "questions without memory",
            "questions with memory",
            "answered from memory",
            "saved",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    })
}
