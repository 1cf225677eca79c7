//! The `rap` command: its arguments, front-ends (console, scenario person), session log
//! and output. `main.rs` only calls [`run`].

#![warn(missing_docs)]

/// Prints a line to standard output; a reader that went away (`rap report --json | head`)
/// ends the command quietly with 141, as Unix tools end on a closed pipe, never a panic.
macro_rules! outln {
    ($($t:tt)*) => { $crate::to_stdout(format_args!($($t)*), true) };
}

/// [`outln!`] without the newline.
macro_rules! out {
    ($($t:tt)*) => { $crate::to_stdout(format_args!($($t)*), false) };
}

pub mod benchmarks;
pub mod calibrate_cmd;
pub mod check_cmd;
pub mod console;
pub mod export_cmd;
pub mod memory_cmd;
pub mod merge_cmd;
pub mod model_args;
pub mod person_cmd;
pub mod plan_cmd;
pub mod render;
pub mod report;
pub mod review;
pub mod ros_cmd;
pub mod run_cmd;
pub mod run_sim;
pub mod serve_cmd;
pub mod sim_cmd;
pub mod store;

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
    // Usage lines are fixed: on a typo, clap would print the flags used as if required.
    #[command(override_usage = "rap plan [OPTIONS] [COMMAND]\n       rap plan --scenario FILE [OPTIONS]")]
    Plan(Box<plan_cmd::PlanArgs>),
    /// Print the JSON Schema of a plan (or, with --envelope, of `rap export --to json`).
    #[command(override_usage = "rap schema [--envelope]")]
    Schema(SchemaArgs),
    /// Write a finished plan as files robot software loads (BehaviorTree.CPP XML, JSON, PDDL).
    #[command(override_usage = "rap export FILE --to bt|json|pddl [OPTIONS]")]
    Export(export_cmd::ExportArgs),
    /// Print the system prompt the planner sends.
    #[command(override_usage = "rap prompt [OPTIONS]")]
    Prompt(plan_cmd::PromptArgs),
    /// Run Experiments 1 and 2 over scenarios and benchmarks, into a results database.
    #[command(override_usage = "rap run [OPTIONS] [SCENARIO_DIR_OR_FILES]...")]
    Run(Box<run_cmd::RunArgs>),
    /// Report the runs in a results database (JSON, Markdown, HTML).
    #[command(override_usage = "rap report [OPTIONS] DB...")]
    Report(ReportArgs),
    /// Join results databases of the same settings (the shards of one experiment).
    #[command(override_usage = "rap merge -o FILE DB...")]
    Merge(merge_cmd::MergeArgs),
    /// Run the world check on a plan: steps that cannot work as written, facts assumed.
    #[command(override_usage = "rap check [OPTIONS] PLAN")]
    Check(check_cmd::CheckArgs),
    /// Serve the dialogue as a web page and an HTTP API (sessions survive a restart).
    #[command(override_usage = "rap serve [OPTIONS]")]
    Serve(Box<serve_cmd::ServeArgs>),
    /// Measure the person who answers in experiments (rule-based, or --person-model) on
    /// labelled questions.
    #[command(override_usage = "rap person LABELLED.json... [--person-model MODEL] [OPTIONS]")]
    Person(Box<person_cmd::PersonArgs>),
    /// Calibrate when to ask (conformal prediction, as KnowNo and IntroPlan): score labelled
    /// tasks' options, write the threshold for --clarify calibrated.
    #[command(
        override_usage = "rap calibrate TASKS [--tasks A..B] [--test C..D] [--epsilon E] [-o FILE] [OPTIONS]"
    )]
    Calibrate(Box<calibrate_cmd::CalibrateArgs>),
    /// What a household has told before: list, show, edit, forget, export, import.
    #[command(override_usage = "rap memory list|show|edit|forget|export|import [OPTIONS]")]
    Memory(memory_cmd::MemoryCmdArgs),
    /// Set up the household simulator (VirtualHome's executor), or list its tasks.
    #[command(override_usage = "rap sim setup|tasks")]
    Sim(sim_cmd::SimArgs),
    /// Run a plan in a VirtualHome task: each step ok or failed, whether the goal is reached.
    #[command(override_usage = "rap execute PLAN --virtualhome TASK_ID [--json]")]
    Execute(sim_cmd::ExecuteArgs),
    /// Bridge to ROS over rosbridge: commands and answers from topics, plans to one.
    #[command(override_usage = "rap ros --rosbridge ws://HOST:9090 [OPTIONS]")]
    Ros(Box<ros_cmd::RosArgs>),
}

/// Arguments of `rap schema`.
#[derive(Debug, Clone, clap::Args)]
pub struct SchemaArgs {
    /// The schema of the envelope `rap export --to json` writes, instead of the plan's.
    #[arg(long)]
    pub envelope: bool,
}

/// Arguments of `rap report`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// The results databases written by `rap run`; several are reported side by side,
    /// labelled by their stored settings, and compared pairwise with the first.
    #[arg(required = true, num_args = 1..)]
    pub db: Vec<std::path::PathBuf>,
    /// Print every stored run as one JSON array (with several databases, one
    /// `{database, settings, runs}` object each).
    #[arg(long)]
    pub json: bool,
    /// Write the report as Markdown to this file.
    #[arg(long, value_name = "FILE")]
    pub md: Option<std::path::PathBuf>,
    /// Write the report as one offline HTML file.
    #[arg(long, value_name = "FILE")]
    pub html: Option<std::path::PathBuf>,
}

fn report(args: &ReportArgs) -> i32 {
    let mut dbs = Vec::new();
    let mut json = Vec::new();
    for path in &args.db {
        if !path.exists() {
            eprintln!(
                "error: The results database {} does not exist: make it with `rap run`.",
                path.display()
            );
            return 2;
        }
        let (settings, records) = match store::Store::open_read(path)
            .and_then(|s| Ok((s.settings(), s.all().map_err(|m| Fail(1, m))?)))
        {
            Ok(r) => r,
            Err(Fail(code, e)) => {
                eprintln!("error: {e}");
                return code;
            }
        };
        let file = path.display().to_string();
        // Tables name a database by its file; the settings are listed once at the top.
        let name = path
            .file_name()
            .map_or_else(|| file.clone(), |n| n.to_string_lossy().into_owned());
        let label = name;
        json.push(serde_json::json!({"database": file, "settings": &settings, "runs": &records}));
        dbs.push(report::Db {
            label,
            settings,
            records,
        });
    }
    if args.json {
        let out = if dbs.len() == 1 {
            serde_json::to_string_pretty(&dbs[0].records)
        } else {
            serde_json::to_string_pretty(&json)
        };
        outln!("{}", out.unwrap_or_else(|_| "[]".into()));
    }
    for (path, text) in [
        (&args.md, report::markdown_many(&dbs)),
        (&args.html, report::html_many(&dbs)),
    ] {
        if let Some(path) = path {
            if let Err(e) = std::fs::write(path, text) {
                eprintln!("error: The report {} cannot be written: {e}.", path.display());
                return 1;
            }
            eprintln!("Wrote {}.", path.display());
        }
    }
    if !args.json && args.md.is_none() && args.html.is_none() {
        out!("{}", report::markdown_many(&dbs));
    }
    0
}

/// A command that could not do its job: the exit code and one sentence for the user.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fail(pub i32, pub String);

/// Runs an async command on a fresh runtime and turns its result into an exit code,
/// printing a failure as `error: ...`.
pub fn block_on(command: impl std::future::Future<Output = Result<i32, Fail>>) -> i32 {
    let result = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Fail(1, format!("the async runtime cannot start: {e}")))
        .and_then(|rt| {
            let result = rt.block_on(command);
            // A thread may still wait for a line of standard input (after Ctrl-C):
            // dropping the runtime would wait for it forever.
            rt.shutdown_background();
            result
        });
    match result {
        Ok(code) => code,
        Err(Fail(code, msg)) => {
            eprintln!("error: {msg}");
            code
        }
    }
}

/// Writes to standard output for [`outln!`] and [`out!`]: on a closed pipe the process
/// ends at once with 141 (128 + SIGPIPE), what a shell shows for `yes | head`.
pub fn to_stdout(args: std::fmt::Arguments<'_>, newline: bool) {
    use std::io::Write;
    let mut o = std::io::stdout().lock();
    let written = o
        .write_fmt(args)
        .and_then(|_| if newline { o.write_all(b"\n") } else { Ok(()) })
        .and_then(|_| o.flush());
    if let Err(e) = written
        && e.kind() == std::io::ErrorKind::BrokenPipe
    {
        std::process::exit(141);
    }
}

/// Resolves when the process is asked to stop: Ctrl-C (SIGINT) or SIGTERM, which is how
/// Kubernetes, Slurm and systemd stop a job. Every command ends the same way on either.
pub async fn stop_requested() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}

/// "1 step", "3 steps": a count with its noun, singular for one.
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// Reads a robot profile file, or gives the paper's robot when there is none.
pub fn read_profile(path: Option<&std::path::Path>) -> Result<rap_core::RobotProfile, Fail> {
    let Some(p) = path else {
        return Ok(rap_core::RobotProfile::paper());
    };
    let text = std::fs::read_to_string(p).map_err(|e| {
        Fail(
            2,
            format!("The robot profile {} cannot be read: {e}.", p.display()),
        )
    })?;
    rap_core::RobotProfile::from_toml(&text).map_err(|e| Fail(2, format!("{}: {e}.", p.display())))
}

/// Runs the command line and returns the process exit code.
pub fn run() -> i32 {
    let cli = Cli::parse();
    match cli.command {
        Command::Schema(args) => {
            let schema = if args.envelope {
                rap_export::envelope_schema()
            } else {
                rap_core::plan::plan_schema()
            };
            outln!("{}", serde_json::to_string_pretty(&schema).unwrap_or_default());
            0
        }
        Command::Export(args) => export_cmd::run(&args),
        Command::Prompt(args) => plan_cmd::print_prompt(&args),
        Command::Plan(args) => block_on(plan_cmd::plan(*args)),
        Command::Run(args) => block_on(run_cmd::run(*args)),
        Command::Report(args) => report(&args),
        Command::Merge(args) => merge_cmd::run(&args),
        Command::Check(args) => check_cmd::run(&args),
        Command::Serve(args) => block_on(serve_cmd::serve(*args)),
        Command::Ros(args) => block_on(ros_cmd::ros(*args)),
        Command::Person(args) => block_on(person_cmd::person(*args)),
        Command::Memory(args) => memory_cmd::run(&args),
        Command::Calibrate(args) => block_on(calibrate_cmd::calibrate(*args)),
        Command::Sim(args) => sim_cmd::sim(&args),
        Command::Execute(args) => sim_cmd::execute(&args),
    }
}
