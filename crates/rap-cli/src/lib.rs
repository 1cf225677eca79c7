//! The `rap` command: its arguments, front-ends (console, scenario person), session log
//! and output. `main.rs` only calls [`run`].

pub mod console;
pub mod log;
pub mod plan_cmd;
pub mod render;

use clap::{Parser, Subcommand};

/// Turns a short command for a household robot into a precise Robot Action Plan by
/// letting an LLM find what it does not know and ask you.
#[derive(Debug, Parser)]
#[command(name = "rap", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Plan a command interactively (or with a scenario's simulated person).
    Plan(Box<plan_cmd::PlanArgs>),
    /// Print the JSON Schema of a plan.
    Schema,
    /// Print the system prompt the planner sends.
    Prompt(plan_cmd::PromptArgs),
}

/// Runs the command line and returns the process exit code.
pub fn run() -> i32 {
    let cli = Cli::parse();
    match cli.command {
        Command::Schema => {
            println!(
                "{}",
                serde_json::to_string_pretty(&rap_core::plan::plan_schema()).unwrap_or_default()
            );
            0
        }
        Command::Prompt(args) => plan_cmd::print_prompt(&args),
        Command::Plan(args) => plan_cmd::plan(*args),
    }
}
