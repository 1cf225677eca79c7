//! Sessions planned in a simulated task (`rap serve --virtualhome`): the task's command,
//! scene and robot for a new or resumed session, and its approved plan run in the
//! server's one simulator, a failure going back to the model.

use rap_core::{Action, Event, Session, SessionConfig, Setting, Simulator, SimulatorError};
use std::sync::{Arc, Mutex};

/// The simulator a server's sessions may plan in: one process, a plan at a time.
#[derive(Clone)]
pub struct SharedSimulator(Arc<Mutex<Box<dyn Simulator>>>);

impl std::fmt::Debug for SharedSimulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SharedSimulator")
    }
}

impl SharedSimulator {
    /// One simulator for the server's sessions.
    pub fn new(sim: Box<dyn Simulator>) -> Self {
        SharedSimulator(Arc::new(Mutex::new(sim)))
    }

    fn with<T>(
        &self,
        f: impl FnOnce(&mut dyn Simulator) -> Result<T, SimulatorError>,
    ) -> Result<T, SimulatorError> {
        let mut sim = self.0.lock().map_err(|_| SimulatorError {
            message: "the simulator is unusable after a crash".into(),
            bad_input: false,
        })?;
        f(sim.as_mut())
    }
}

/// The setting of a task, or why not in one sentence (and whether the request was at
/// fault).
pub fn setting(sim: Option<&SharedSimulator>, task: &str) -> Result<Setting, SimulatorError> {
    let Some(sim) = sim else {
        return Err(SimulatorError {
            message:
                "This server runs no simulator (start it with --virtualhome): leave out \"virtualhome\"."
                    .into(),
            bad_input: true,
        });
    };
    sim.with(|s| s.setting(task)).map_err(|e| SimulatorError {
        message: e.sentence(),
        ..e
    })
}

/// A resumed session's task: its robot again, so that it replays as it was made.
pub fn resume(cfg: &mut SessionConfig, sim: Option<&SharedSimulator>, task: &str) {
    cfg.world = Some(task.to_string());
    if let Ok(s) = setting(sim, task) {
        cfg.profile = s.profile;
    }
}

/// Runs the approved final plan of a session in its task and records what came of it:
/// the `executed` event and either the next round (a failure sent back) or the end. A
/// simulator that fails is one `finished` event saying so; the plan stays approved.
pub async fn run_approved(
    session: &mut Session,
    record: &(dyn Fn(&Event) + Sync),
    sim: &SharedSimulator,
    task: &str,
) {
    let Action::Done(outcome) = session.next_action() else {
        return;
    };
    let Some(plan) = outcome
        .final_plan
        .clone()
        .filter(|_| outcome.approved() && outcome.execution.is_none())
    else {
        return;
    };
    let (sim, id) = (sim.clone(), task.to_string());
    let run = tokio::task::spawn_blocking(move || sim.with(|s| s.execute(&id, &plan)).map_err(|e| e.message))
        .await
        .unwrap_or_else(|e| Err(format!("the simulator's thread failed: {e}")));
    match run.map(|run| session.on_execution(run)) {
        Ok(Ok(events)) => events.iter().for_each(record),
        Ok(Err(why)) => record(&not_run(&outcome, &why.to_string())),
        Err(why) => record(&not_run(&outcome, &why)),
    }
}

fn not_run(outcome: &rap_core::Outcome, why: &str) -> Event {
    let mut o = outcome.clone();
    o.failure = Some(format!("The plan was not run: {why}."));
    Event::Finished { outcome: Box::new(o) }
}
