//! `rap run --virtualhome`: VirtualHome's tasks as runs, each in two settings (EAI's own:
//! the goal given, one plan, no person, no check, no feedback; rap's: the task's name,
//! the simulated person, the check and the executor's feedback), with every final plan
//! run in the one executor process of the run.

use crate::Fail;
use rap_core::{Budget, Event, Outcome, Session, SessionConfig};
use rap_eval::tasks::EvalTask;
use rap_eval::virtualhome::EAI_EXPERIMENT;
use rap_sim::{Simulator, VirtualHome};
use std::sync::{Arc, Mutex};

/// The executor a run's VirtualHome tasks share (one process; a plan at a time).
pub type SharedSim = Arc<Mutex<VirtualHome>>;

/// The run's executor, or why it cannot be used (a thread that held it panicked).
fn locked(sim: &SharedSim) -> Result<std::sync::MutexGuard<'_, VirtualHome>, String> {
    sim.lock()
        .map_err(|_| "the simulator is unusable after a crash".to_string())
}

/// The tasks `--virtualhome` names (`all`, or ids), `--limit` applied, and the executor.
pub fn load(names: &[String], limit: Option<usize>) -> Result<(Vec<EvalTask>, SharedSim), Fail> {
    let mut sim = crate::sim_cmd::start()?;
    let all = sim.tasks().map_err(crate::sim_cmd::sim_fail)?;
    let ids: Vec<String> = if names.iter().any(|n| n == "all") {
        all.into_iter().map(|(id, _)| id).collect()
    } else {
        for n in names {
            if !all.iter().any(|(id, _)| id == n) {
                return Err(Fail(
                    2,
                    format!(
                        "There is no VirtualHome task '{n}': `rap sim tasks` lists them (or give --virtualhome all)."
                    ),
                ));
            }
        }
        names.to_vec()
    };
    let mut tasks = Vec::new();
    for id in ids.iter().take(limit.unwrap_or(usize::MAX)) {
        let task = sim.task(id).map_err(|e| crate::sim_cmd::sim_fail(e.into()))?;
        tasks.push(task.eval_task());
    }
    Ok((tasks, Arc::new(Mutex::new(sim))))
}

/// The experiments a task runs: a VirtualHome task EAI's setting and rap's (Experiment
/// 1); any other Experiments 1 and 2.
pub fn experiments(task: &EvalTask) -> &'static [u8] {
    if task.virtualhome.is_some() {
        &[EAI_EXPERIMENT, 1]
    } else {
        &[1, 2]
    }
}

/// A VirtualHome run's session settings: the task's robot, and for EAI's setting its
/// command with the goal, one round, no check, no feedback.
pub fn configure(
    cfg: &mut SessionConfig,
    experiment: u8,
    sim: &SharedSim,
    id: &str,
    feedback: u32,
) -> Result<(), String> {
    let task = locked(sim)?.task(id).map_err(|e| e.to_string())?.clone();
    cfg.profile = rap_eval::virtualhome::profile();
    cfg.scene = Some(task.scene_text());
    cfg.execute_feedback = feedback;
    cfg.world = Some(id.to_string());
    if experiment == EAI_EXPERIMENT {
        cfg.command = task.eai_command();
        cfg.scene = Some(task.eai_scene_text());
        cfg.check = false;
        cfg.execute_feedback = 0;
        cfg.budget = Budget {
            max_rounds: 1,
            ..cfg.budget
        };
    }
    Ok(())
}

/// A run's session: driven to its end, then for a VirtualHome task its final plan run,
/// a failure sent back being one more drive, until it is over; with EAI's reading of
/// the last run.
pub async fn drive_and_run(
    session: &mut Session,
    model: &dyn rap_core::Model,
    person: &mut dyn rap_core::Person,
    on_event: &mut (dyn FnMut(&Event) + Send),
    vh: Option<&(SharedSim, String)>,
) -> (Outcome, Option<crate::store::EaiRecord>) {
    let mut outcome = rap_core::drive(session, model, person, on_event).await;
    let Some((sim, id)) = vh else {
        return (outcome, None);
    };
    loop {
        match execute(session, outcome.clone(), sim, id, on_event).await {
            Ok((_, true)) => outcome = rap_core::drive(session, model, person, on_event).await,
            Ok((done, false)) => {
                outcome = done;
                break;
            }
            Err(why) => {
                outcome.finished = rap_core::FinishReason::Failed;
                outcome.failure = Some(format!("the plan was not run: {why}"));
                outcome.final_plan = None;
                break;
            }
        }
    }
    let eai = eai_record(sim, id, &outcome);
    (outcome, eai)
}

/// Runs the final plan (again after each repair) until the goal is reached or no repair
/// is left; `Err` when the executor failed (the run then fails).
async fn execute(
    session: &mut Session,
    outcome: Outcome,
    sim: &SharedSim,
    id: &str,
    on_event: &mut (dyn FnMut(&Event) + Send),
) -> Result<(Outcome, bool), String> {
    let Some(plan) = outcome.final_plan.clone() else {
        return Ok((outcome, false));
    };
    let (sim, id2) = (sim.clone(), id.to_string());
    let run =
        tokio::task::spawn_blocking(move || locked(&sim)?.execute(&id2, &plan).map_err(|e| e.to_string()))
            .await
            .map_err(|e| format!("the simulator's thread failed: {e}"))??;
    let events = session.on_execution(run).map_err(|e| e.to_string())?;
    for e in &events {
        on_event(e);
    }
    Ok(match session.next_action() {
        rap_core::Action::Done(o) => (*o, false),
        _ => (outcome, true),
    })
}

/// EAI's reading of a finished run, for its scores: whether EAI scores the task (its
/// reference passes EAI's own goal check) and whether EAI calls the plan a
/// hallucination.
pub fn eai_record(sim: &SharedSim, id: &str, outcome: &Outcome) -> Option<crate::store::EaiRecord> {
    let mut sim = locked(sim).ok()?;
    let task = sim.task(id).ok()?;
    let hallucination = outcome
        .final_plan
        .as_ref()
        .map(|p| {
            task.to_script(p)
                .map_or(true, |script| task.eai_hallucination(&script))
        })
        .unwrap_or(false);
    Some(crate::store::EaiRecord {
        scored: task.reference_reaches_goal,
        hallucination,
    })
}
