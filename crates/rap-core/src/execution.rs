//! A plan run for real: what a robot or a simulator reports after executing the final
//! plan, and the message that sends a failure back to the model. The core runs nothing;
//! a front-end executes the plan (for example in VirtualHome's executor) and feeds the
//! result to [`crate::Session::on_execution`].

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What executing a plan gave.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Execution {
    /// The world or simulator it ran in ("virtualhome 27_2").
    pub world: String,
    /// Whether every step ran.
    pub executable: bool,
    /// Whether the goal holds at the end: every condition.
    pub goal_success: bool,
    /// Other goal checks by name, where a benchmark scores its own way (VirtualHome:
    /// `eai`, EAI's evaluator, which counts at most one relation goal).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub checks: BTreeMap<String, bool>,
    /// The RAP step that failed, counted from 1; `None` when all ran.
    pub failed_step: Option<usize>,
    /// Why it failed, in the executor's words; `None` when all ran.
    pub error: Option<String>,
    /// The kind of failure (for VirtualHome EAI's: `missing_step`, `affordance`,
    /// `wrong_order`, `unseen_object`, `hallucination`, `parsing`, `ungrounded`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_kind: Option<String>,
    /// The preconditions the failed step lacked (`CLOSE(65, 1000)`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub missing: Vec<String>,
    /// What the failure can be settled by: `model` (a repair) or `person` (only MASTER
    /// knows: which of several objects is meant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle_by: Option<String>,
    /// The question that settles it, when only MASTER can ("Which light do you mean:
    /// light (411) in the bedroom or light (245) in the kitchen?"): the session puts it
    /// to the person before the repair.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub question: Option<String>,
    /// The goal conditions met.
    pub goal: GoalProgress,
    /// Each step as it was run.
    #[serde(default)]
    pub steps: Vec<StepRun>,
    /// The world around the failure, a line each (what the robot holds, where it is,
    /// what the failed step's objects are near), for the model's repair.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub state: Vec<String>,
}

/// How many goal conditions hold.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GoalProgress {
    /// Conditions met.
    pub met: usize,
    /// Conditions in all.
    pub total: usize,
    /// The conditions not met, in words.
    #[serde(default)]
    pub unmet: Vec<String>,
}

/// One step as it was run.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StepRun {
    /// The RAP step, counted from 1.
    pub step: usize,
    /// What the executor was given for it (`[WALK] <kitchen> (205)`).
    pub line: String,
    /// Whether it ran.
    pub ok: bool,
    /// The executor's message when it did not (or when it ran with a remark).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// Where the plan's hands differ from the executor's after the step: a note, not a
    /// failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl Execution {
    /// One line for people: "goal reached", "step 4 failed: ...", "all steps ran; the
    /// goal is not reached (2 of 5 conditions unmet)".
    pub fn summary(&self) -> String {
        if self.goal_success {
            return format!(
                "goal reached in {} ({} of {} conditions)",
                self.world, self.goal.met, self.goal.total
            );
        }
        match (self.failed_step, &self.error) {
            (Some(n), Some(e)) => format!("step {n} failed in {}: {e}", self.world),
            (Some(n), None) => format!("step {n} failed in {}", self.world),
            (None, Some(e)) => format!("not run in {}: {e}", self.world),
            (None, None) => format!(
                "every step ran in {}, but the goal is not reached ({} of {} conditions unmet)",
                self.world,
                self.goal.total - self.goal.met.min(self.goal.total),
                self.goal.total
            ),
        }
    }
}

/// A simulator's failure: one sentence, and whether the request was at fault (an
/// unknown task) rather than the simulator.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct SimulatorError {
    /// What went wrong, in one sentence without a full stop.
    pub message: String,
    /// Whether the input was at fault.
    pub bad_input: bool,
}

impl SimulatorError {
    /// The message as a sentence for people: capitalised, with its full stop.
    pub fn sentence(&self) -> String {
        format!("{}.", crate::text::capitalised(&self.message))
    }
}

/// What a session in a simulated task starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// The task's own command (its name).
    pub command: String,
    /// The scene the robot knows.
    pub scene: String,
    /// The robot.
    pub profile: crate::RobotProfile,
}

/// A world plans are run in (VirtualHome's executor, in `rap-sim`): the narrow trait
/// front-ends hold, as they hold a `Model`.
pub trait Simulator: Send {
    /// Which simulator, with its version.
    fn describe(&self) -> String;
    /// Every task: id and name.
    fn tasks(&mut self) -> Result<Vec<(String, String)>, SimulatorError>;
    /// The task's command, scene and robot.
    fn setting(&mut self, task: &str) -> Result<Setting, SimulatorError>;
    /// Runs a plan from the task's initial state.
    fn execute(&mut self, task: &str, plan: &crate::Plan) -> Result<Execution, SimulatorError>;
}

/// The message that tells the model how its final plan fared when it was run, for it to
/// repair the plan (`ask` is the strategy's closing line).
pub fn feedback_message(run: &Execution, ask: &str) -> String {
    let mut text = String::from("The robot ran your final RAP");
    text.push_str(&format!(" in {} and it did not reach the goal.\n", run.world));
    let ran = run.steps.iter().filter(|s| s.ok).count();
    match run.failed_step {
        Some(n) => {
            let line = run
                .steps
                .iter()
                .find(|s| s.step == n)
                .map(|s| s.line.as_str())
                .unwrap_or("");
            text.push_str(&format!(
                "Steps before step {n} ran ({ran} in all); step {n} failed"
            ));
            if !line.is_empty() {
                text.push_str(&format!(" ({line})"));
            }
            text.push_str(&format!(
                ": {}\n",
                run.error.as_deref().unwrap_or("the executor refused it")
            ));
            if !run.missing.is_empty() {
                text.push_str(&format!("Missing precondition: {}.\n", run.missing.join("; ")));
            }
        }
        None if run.error.is_some() => {
            text.push_str(&format!(
                "It could not be run: {}\n",
                run.error.as_deref().unwrap_or("")
            ));
        }
        None => {
            text.push_str("Every step ran, but these goal conditions do not hold at the end:\n");
            for u in &run.goal.unmet {
                text.push_str(&format!("- {u}\n"));
            }
        }
    }
    if !run.state.is_empty() {
        text.push_str("The world at that point:\n");
        for s in &run.state {
            text.push_str(&format!("- {s}\n"));
        }
    }
    if run.settle_by.as_deref() == Some("person") {
        text.push_str("Only MASTER can settle this (which object is meant): ask MASTER in your questions.\n");
    }
    text.push_str(
        "Repair the plan so that it runs from the start and reaches the goal: keep the steps that \
         worked, add the steps that were missing, use only objects of the scene with their ids.\n\n",
    );
    text.push_str(ask);
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_step_goes_back_with_its_line_and_precondition() {
        let run = Execution {
            world: "virtualhome 1_1".into(),
            failed_step: Some(2),
            error: Some("<character> (65) is not close to <lamp> (1000)".into()),
            missing: vec!["CLOSE(65, 1000)".into()],
            steps: vec![
                StepRun {
                    step: 1,
                    line: "[WALK] <bedroom> (73)".into(),
                    ok: true,
                    ..StepRun::default()
                },
                StepRun {
                    step: 2,
                    line: "[SWITCHON] <lamp> (1000)".into(),
                    ok: false,
                    ..StepRun::default()
                },
            ],
            ..Execution::default()
        };
        let text = feedback_message(&run, "Reply again.");
        assert!(
            text.contains("step 2 failed ([SWITCHON] <lamp> (1000)): <character> (65) is not close"),
            "{text}"
        );
        assert!(text.contains("Missing precondition: CLOSE(65, 1000)."), "{text}");
        assert!(text.ends_with("Reply again."), "{text}");
        assert_eq!(
            run.summary(),
            "step 2 failed in virtualhome 1_1: <character> (65) is not close to <lamp> (1000)"
        );
    }

    #[test]
    fn a_plan_that_ran_but_missed_the_goal_lists_what_is_unmet() {
        let run = Execution {
            world: "w".into(),
            executable: true,
            goal: GoalProgress {
                met: 1,
                total: 3,
                unmet: vec!["lamp (1000) is ON".into(), "tv (2) is ON".into()],
            },
            ..Execution::default()
        };
        let text = feedback_message(&run, "");
        assert!(text.contains("- lamp (1000) is ON\n- tv (2) is ON"), "{text}");
        assert!(
            run.summary().contains("2 of 3 conditions unmet"),
            "{}",
            run.summary()
        );
    }
}
