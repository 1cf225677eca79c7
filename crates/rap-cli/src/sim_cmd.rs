//! `rap sim setup` (the executor's Python environment) and `rap execute` (a plan run in
//! a VirtualHome task), and the flags `rap plan` uses to plan in a task and run the result.

use crate::Fail;
use clap::{Args, Subcommand};
use rap_core::{Execution, Plan};
use rap_sim::{Simulator, SimulatorError, VirtualHome};
use serde_json::{Value, json};
use std::path::PathBuf;

/// Arguments of `rap sim`.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// What to do.
    #[command(subcommand)]
    pub what: SimCommand,
}

/// The `rap sim` subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum SimCommand {
    /// Make the executor's Python environment once (about 510 MB in rap's cache folder).
    Setup,
    /// List the VirtualHome tasks: id and activity.
    Tasks,
}

/// Arguments of `rap execute`.
#[derive(Debug, Clone, Args)]
pub struct ExecuteArgs {
    /// A RAP (a JSON array of steps), a `rap plan --json` result or a session log.
    pub plan: PathBuf,
    /// The VirtualHome task whose initial state the plan runs from (`rap sim tasks`).
    #[arg(long, value_name = "TASK_ID", required = true)]
    pub virtualhome: String,
    /// Print one JSON object: executable, goal_success, failed_step, error, goal, steps.
    #[arg(long)]
    pub json: bool,
}

/// The flags of `rap plan` for a VirtualHome task.
#[derive(Debug, Clone, Args)]
pub struct VirtualHomeArgs {
    /// Plan in this VirtualHome task: its objects are the scene, the executor's verbs the
    /// robot's actions, its name the command unless one is given.
    #[arg(long, value_name = "TASK_ID")]
    pub virtualhome: Option<String>,
    /// Run the final plan in the task (after the review, when there is one); a failed
    /// step goes back to the model.
    #[arg(long, requires = "virtualhome")]
    pub execute: bool,
    /// How many times a plan that failed when run goes back to the model (0: run once).
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub execute_feedback: u32,
}

/// `rap sim`.
pub fn sim(args: &SimArgs) -> i32 {
    match args.what {
        SimCommand::Setup => {
            let python = std::env::var("RAP_PYTHON").unwrap_or_else(|_| "python3".into());
            let dir = rap_sim::setup::env_dir();
            match rap_sim::setup::setup(&dir, &python, &mut |line| eprintln!("{line}")) {
                Ok(_) => 0,
                Err(e) => {
                    eprintln!("error: {e}.");
                    1
                }
            }
        }
        SimCommand::Tasks => match start().and_then(|mut s| s.tasks().map_err(sim_fail)) {
            Ok(tasks) => {
                for (id, name) in tasks {
                    outln!("{id}\t{name}");
                }
                0
            }
            Err(Fail(code, m)) => {
                eprintln!("error: {m}");
                code
            }
        },
    }
}

/// Starts the executor, or says in one sentence why not.
pub fn start() -> Result<VirtualHome, Fail> {
    VirtualHome::start().map_err(|e| sim_fail(e.into()))
}

/// A simulator error as a command failure: an unknown task is bad input (2).
pub fn sim_fail(e: SimulatorError) -> Fail {
    Fail(if e.bad_input { 2 } else { 1 }, e.sentence())
}

/// `rap execute`: exit 0 when the goal is reached, 1 when not, 2 for bad input.
pub fn execute(args: &ExecuteArgs) -> i32 {
    let run = || -> Result<Execution, Fail> {
        let text = std::fs::read_to_string(&args.plan)
            .map_err(|e| Fail(2, format!("{} cannot be read: {e}.", args.plan.display())))?;
        let plan: Plan = crate::check_cmd::read_plan(&text)
            .map_err(|why| Fail(2, format!("{} holds no plan to run: {why}.", args.plan.display())))?
            .plan;
        let mut sim = start()?;
        sim.execute(&args.virtualhome, &plan).map_err(sim_fail)
    };
    match run() {
        Ok(execution) => {
            if args.json {
                outln!("{}", execution_json(&args.virtualhome, &execution));
            } else {
                out!("{}", execution_text(&execution));
            }
            if execution.goal_success { 0 } else { 1 }
        }
        Err(Fail(code, m)) => {
            if args.json {
                outln!(
                    "{}",
                    json!({"task": args.virtualhome, "error": m, "executable": false, "goal_success": false})
                );
            }
            eprintln!("error: {m}");
            code
        }
    }
}

/// `rap execute --json`: the run with the task's id.
pub fn execution_json(task: &str, run: &Execution) -> Value {
    let mut v = serde_json::to_value(run).unwrap_or_else(|_| json!({}));
    v["task"] = json!(task);
    v
}

/// The run for people: a line a step, then what it came to.
pub fn execution_text(run: &Execution) -> String {
    let mut out = String::new();
    for s in &run.steps {
        let mark = if s.ok { "ok    " } else { "FAILED" };
        out.push_str(&format!("{:>3} {mark} {}", s.step, s.line));
        if let Some(m) = s.message.as_deref().filter(|_| !s.ok) {
            out.push_str(&format!("\n           {m}"));
        }
        if let Some(n) = &s.note {
            out.push_str(&format!("\n           note: {n}"));
        }
        out.push('\n');
    }
    if !run.missing.is_empty() {
        out.push_str(&format!("Missing precondition: {}.\n", run.missing.join("; ")));
    }
    if run.steps.is_empty()
        && let Some(e) = &run.error
    {
        out.push_str(&format!("Not run: {e}.\n"));
    }
    out.push_str(&format!(
        "Executable: {}. Goal: {} ({} of {} conditions met).\n",
        if run.executable { "yes" } else { "no" },
        if run.goal_success {
            "reached"
        } else {
            "not reached"
        },
        run.goal.met,
        run.goal.total
    ));
    if !run.goal_success && !run.goal.unmet.is_empty() {
        out.push_str(&format!("Unmet: {}.\n", run.goal.unmet.join("; ")));
    }
    out
}
