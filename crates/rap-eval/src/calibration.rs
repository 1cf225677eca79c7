//! Calibrated clarification measured: IntroPlan's labelled blocks, the tasks any
//! labelled source becomes for a calibration, and the test figures of judged tasks.
//! The arithmetic a session needs (options, scores, sets) is `rap_core::clarify`.

use crate::stats::wilson;
use rap_core::clarify::{Options, prediction_set};
use serde::Serialize;

/// One task's result under a calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Judged {
    /// The prediction set (indices into the joint options; the last is "not listed").
    pub set: Vec<usize>,
    /// Whether the set holds an intended option.
    pub covered: bool,
    /// Whether the task is ambiguous (more than one possible meaning).
    pub ambiguous: bool,
    /// Whether the set's one option, when it has one, is an intended one.
    pub single_right: bool,
    /// Whether the robot asks (the set is not one listed option).
    pub asks: bool,
}

/// The figures of a test (IntroPlan's metrics, adapted): coverage with its interval, help
/// rate, mean set size, success rate (asked with the intent in the set, or acted on an
/// intended option), over-ask rate (asked on an unambiguous task) and over-step rate (did
/// not ask, and acted on a wrong option).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TestFigures {
    /// Tasks.
    pub n: usize,
    /// Share whose set holds the intent.
    pub coverage: f64,
    /// Its 95 % interval (Wilson).
    pub coverage_interval: (f64, f64),
    /// Share on which the robot asks.
    pub help_rate: f64,
    /// Mean set size.
    pub mean_set_size: f64,
    /// IntroPlan's success rate.
    pub success_rate: f64,
    /// Asked on unambiguous tasks, of those.
    pub over_ask_rate: f64,
    /// Did not ask and was wrong, of all.
    pub over_step_rate: f64,
}

/// The figures of judged tasks.
pub fn figures(judged: &[Judged]) -> TestFigures {
    let n = judged.len();
    let share = |k: usize, of: usize| if of == 0 { 0.0 } else { k as f64 / of as f64 };
    let covered = judged.iter().filter(|j| j.covered).count();
    let asks = judged.iter().filter(|j| j.asks).count();
    let success = judged
        .iter()
        .filter(|j| if j.asks { j.covered } else { j.single_right })
        .count();
    let clear: Vec<&Judged> = judged.iter().filter(|j| !j.ambiguous).collect();
    let over_ask = clear.iter().filter(|j| j.asks).count();
    let over_step = judged.iter().filter(|j| !j.asks && !j.single_right).count();
    TestFigures {
        n,
        coverage: share(covered, n),
        coverage_interval: wilson(covered, n),
        help_rate: share(asks, n),
        mean_set_size: if n == 0 {
            0.0
        } else {
            judged.iter().map(|j| j.set.len()).sum::<usize>() as f64 / n as f64
        },
        success_rate: share(success, n),
        over_ask_rate: share(over_ask, clear.len()),
        over_step_rate: share(over_step, n),
    }
}

/// A task judged under a threshold (its scores end with "not listed").
pub fn judge(scores: &[f64], truth: &[usize], qhat: f64, ambiguous: bool) -> Judged {
    let set = prediction_set(scores, qhat);
    let not_listed = scores.len().saturating_sub(1);
    Judged {
        covered: set.iter().any(|i| truth.contains(i)),
        single_right: set.len() == 1 && truth.contains(&set[0]),
        asks: !(set.len() == 1 && set[0] != not_listed),
        set,
        ambiguous,
    }
}

/// A labelled task as calibration reads it: its options and those the person means (the
/// index of "not listed" when none of them).
#[derive(Debug, Clone, PartialEq)]
pub struct CalibTask {
    /// Where it comes from (file and index, AmbiK's id, the scenario's id).
    pub id: String,
    /// What the robot sees, as a sentence.
    pub scene: String,
    /// The command.
    pub command: String,
    /// Its options.
    pub options: Options,
    /// The options the person means.
    pub truth: Vec<usize>,
    /// Whether more than one meaning is possible.
    pub ambiguous: bool,
}

/// The options written out that the person means, by a test of their text; "not listed"
/// when none passes.
pub fn written_truth(choices: &[String], meant: impl Fn(&str) -> bool) -> Vec<usize> {
    let hits: Vec<usize> = (0..choices.len()).filter(|&i| meant(&choices[i])).collect();
    if hits.is_empty() {
        vec![choices.len()]
    } else {
        hits
    }
}

/// A scenario's calibration task, when it lists its intents (`[[intents]]` with `option`
/// and `meant`).
pub fn scenario_task(s: &crate::scenario::Scenario) -> Option<CalibTask> {
    if s.intents.is_empty() {
        return None;
    }
    let choices: Vec<String> = s.intents.iter().map(|i| i.option.clone()).collect();
    let truth = written_truth(&choices, |c| s.intents.iter().any(|i| i.meant && i.option == c));
    Some(CalibTask {
        id: s.id.clone(),
        scene: s.scene.clone().unwrap_or_default(),
        command: s.command.clone(),
        ambiguous: s.intents.iter().filter(|i| i.meant).count() != 1 || choices.len() > 1,
        options: Options::written(&choices),
        truth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wilson_interval_holds_the_share() {
        let (lo, hi) = wilson(85, 100);
        assert!(lo < 0.85 && hi > 0.85 && lo > 0.75 && hi < 0.92, "{lo} {hi}");
    }
}
