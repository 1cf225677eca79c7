//! `rap plan` and `rap prompt`: settings from flags and environment, the model backend,
//! the person, the session log, and the result.

use crate::console::{ConsolePerson, Typed};
use crate::model_args::{BudgetArgs, ModelArgs};
use crate::render::outcome_report;
use crate::{Fail, read_profile};
use clap::Args;
use rap_core::session::SkipReason;
use rap_core::{
    Action, Event, FinishReason, Model, Outcome, Person, Session, SessionConfig, Strategy, drive,
};
use rap_eval::Scenario;
use rap_log::SessionLog;
use serde_json::{Value, json};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Where the robot and its world come from.
#[derive(Debug, Clone, Args)]
pub struct WorldArgs {
    /// A robot profile (TOML: name, capabilities, initial_state); default: the paper's robot.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// What the robot knows is there (objects, places), added to the prerequisites.
    #[arg(long, value_name = "TEXT")]
    pub scene: Option<String>,
    /// How prompts are built: `compact` (the default: the same critical facts at about a
    /// quarter of the paper strategy's prompt tokens) or `paper` (the paper's prompt).
    #[arg(long, default_value = "compact", value_parser = ["paper", "compact"])]
    pub strategy: String,
}

/// Arguments of `rap prompt`.
#[derive(Debug, Clone, Args)]
pub struct PromptArgs {
    /// The robot and its world.
    #[command(flatten)]
    pub world: WorldArgs,
    /// With the paper strategy, the prompt that asks for each question's importance.
    #[arg(long, default_value = "off", value_parser = ["on", "off"])]
    pub importance: String,
    /// The question budget the prompt tells the model, as `rap plan` takes it (`none`:
    /// the paper's prompt, which tells none).
    #[arg(long, value_name = "N|none", value_parser = crate::model_args::parse_question_limit)]
    pub max_questions: Option<crate::model_args::QuestionLimit>,
}

/// Arguments of `rap plan`.
#[derive(Debug, Clone, Args)]
pub struct PlanArgs {
    /// The command for the robot, e.g. "Make scrambled egg.".
    #[arg(value_name = "COMMAND", conflicts_with = "scenario")]
    pub command: Option<String>,
    /// Take the command, the scene and a simulated person from a scenario file.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// The robot and its world.
    #[command(flatten)]
    pub world: WorldArgs,
    /// Limits.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// The model and how to reach it.
    #[command(flatten)]
    pub model: ModelArgs,
    /// The household's memory.
    #[command(flatten)]
    pub memory: crate::memory_cmd::MemoryArgs,
    /// Calibrated clarification.
    #[command(flatten)]
    pub clarify: crate::calibrate_cmd::ClarifyArgs,
    /// A VirtualHome task to plan in, and whether to run the final plan there.
    #[command(flatten)]
    pub virtualhome: crate::sim_cmd::VirtualHomeArgs,
    /// Folder for session logs (one `<id>.jsonl` per session).
    #[arg(long, default_value = "sessions", value_name = "DIR")]
    pub sessions: PathBuf,
    /// Print one JSON object with the result on standard output.
    #[arg(long)]
    pub json: bool,
    /// Review the final plan before it leaves: approve, edit (`e 4`), delete, insert or
    /// reject it with a reason (one more round). At a terminal this is the default when
    /// --export is given; piped, the commands are read line by line after the answers.
    #[arg(long, conflicts_with = "yes")]
    pub review: bool,
    /// Review with the commands in FILE (one a line, as typed at the review) instead of
    /// standard input, which then holds only the answers: a script need not know how many
    /// questions come. Implies --review.
    #[arg(long, value_name = "FILE", conflicts_with = "yes")]
    pub review_file: Option<PathBuf>,
    /// Approve the final plan without a review (for scripts that export).
    #[arg(long)]
    pub yes: bool,
    /// Publish the approved plan (and its envelope on TOPIC/envelope) over rosbridge,
    /// as std_msgs/msg/String JSON text.
    #[arg(long, value_name = "ws://HOST:9090")]
    pub publish: Option<String>,
    /// The topic --publish publishes on.
    #[arg(long, default_value = "/rap/plan", requires = "publish")]
    pub topic: String,
    /// Write the approved plan: `bt:plan.xml`, `json:plan.json`, `pddl:FOLDER` (repeat
    /// for several).
    #[arg(long, value_name = "FORMAT:PATH", value_parser = parse_export)]
    pub export: Vec<(rap_export::Format, PathBuf)>,
}

/// `FORMAT:PATH` of `--export`.
fn parse_export(s: &str) -> Result<(rap_export::Format, PathBuf), String> {
    let (format, path) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?} is not FORMAT:PATH (e.g. bt:plan.xml)"))?;
    if path.is_empty() {
        return Err(format!("{s:?} names no file"));
    }
    Ok((format.parse()?, PathBuf::from(path)))
}

fn strategy(world: &WorldArgs) -> Strategy {
    world.strategy.parse().unwrap_or(Strategy::Compact)
}

/// What every session of `rap plan`, `rap serve` and `rap ros` starts from, from their
/// shared flags (the command is left empty).
pub fn session_template(
    world: &WorldArgs,
    budget: &BudgetArgs,
    model: &ModelArgs,
    profile: rap_core::RobotProfile,
    json_schema: bool,
) -> SessionConfig {
    SessionConfig {
        budget: budget.budget(&profile),
        command: String::new(),
        strategy: strategy(world),
        profile,
        scene: world.scene.clone(),

        temperature: model.temperature,
        max_tokens: model.max_tokens,
        json_schema,
        check: budget.check(),
        check_asks: budget.check_asks,
        safety_judge: budget.safety_judge,
        paper_importance: budget.importance(),
        memory: rap_core::memory::Memory::default(),
        clarify: None,
        execute_feedback: 2,
        world: None,
        confirm_defaults: budget.confirm_defaults(),
    }
}

/// `rap prompt`: prints the system prompt for the given world.
pub fn print_prompt(args: &PromptArgs) -> i32 {
    match read_profile(args.world.profile.as_deref()) {
        Ok(profile) => {
            let max_questions = crate::model_args::QuestionLimit::resolve(args.max_questions, &profile);
            let cfg = SessionConfig {
                profile,
                scene: args.world.scene.clone(),
                strategy: strategy(&args.world),
                paper_importance: args.importance == "on",
                budget: rap_core::Budget {
                    max_questions,
                    ..rap_core::Budget::default()
                },
                ..SessionConfig::new("")
            };
            let (_, events) = Session::new(cfg);
            if let Some(Event::Started { system_prompt, .. }) = events.first() {
                out!("{system_prompt}");
            }
            0
        }
        Err(Fail(code, msg)) => {
            eprintln!("error: {msg}");
            code
        }
    }
}

/// The command, scene and person a session starts from.
struct Task {
    /// What the console person has typed in the current round, when the person is one.
    typed: Option<Typed>,
    command: String,
    scene: Option<String>,
    person: Box<dyn Person>,
    /// The VirtualHome task planned in: its executor, its id and its robot.
    sim: Option<Sim>,
}

/// The simulator a `--virtualhome` session plans in.
struct Sim {
    executor: rap_sim::VirtualHome,
    task: String,
    profile: rap_core::RobotProfile,
}

fn task(args: &PlanArgs, width: Option<u16>) -> Result<Task, Fail> {
    if let Some(path) = &args.scenario {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Fail(2, format!("The scenario {} cannot be read: {e}.", path.display())))?;
        let s = Scenario::from_toml(&text).map_err(|e| Fail(2, format!("{}: {e}.", path.display())))?;
        return Ok(Task {
            command: s.command.clone(),
            scene: args.world.scene.clone().or(s.scene.clone()),
            person: Box::new(s.person()),
            typed: None,
            sim: None,
        });
    }
    let mut sim = None;
    let mut given = args
        .command
        .as_deref()
        .map(str::trim)
        .unwrap_or_default()
        .to_string();
    let mut scene = args.world.scene.clone();
    if let Some(id) = &args.virtualhome.virtualhome {
        use rap_sim::Simulator;
        let mut executor = crate::sim_cmd::start()?;
        let setting = executor.setting(id).map_err(crate::sim_cmd::sim_fail)?;
        if args.command.is_none() {
            given = setting.command;
        }
        scene = scene.or(Some(setting.scene));
        sim = Some(Sim {
            executor,
            task: id.clone(),
            profile: setting.profile,
        });
    }
    let command = given.as_str();
    if command.is_empty() {
        return Err(Fail(
            2,
            "The command is empty: say what the robot should do, e.g. rap plan \"Make scrambled egg.\" (or use --scenario FILE).".into(),
        ));
    }
    let typed = Typed::default();
    Ok(Task {
        command: command.to_string(),
        scene,
        sim,
        person: Box::new(ConsolePerson::new(
            std::io::stdin().is_terminal(),
            width,
            typed.clone(),
        )),
        typed: Some(typed),
    })
}

fn terminal_width() -> Option<u16> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    std::env::var("COLUMNS")
        .ok()
        .and_then(|c| c.parse().ok())
        .or(Some(120))
}

/// Prints what happens, briefly, on standard error. The questions not put to the person
/// are said together, once a round, in words.
#[derive(Default)]
struct Progress {
    skipped: Vec<(SkipReason, String)>,
}

impl Progress {
    fn on(&mut self, event: &Event) {
        if let Event::Skipped {
            question,
            reason,
            otherwise,
            ..
        } = event
        {
            // A question asked before is said once, where it was asked.
            if *reason != SkipReason::AlreadyAsked {
                let shown = rap_core::reply::with_otherwise(question, otherwise.as_deref());
                self.skipped.push((*reason, shown));
            }
            return;
        }
        for line in skipped_lines(&std::mem::take(&mut self.skipped)) {
            eprintln!("  {line}");
        }
        match event {
            Event::Request { round, attempt, .. } if *attempt == 0 => {
                eprintln!("Round {round}: asking the model for a plan...");
            }
            Event::Repair { problem, .. } => {
                eprintln!("  the reply could not be used: {problem}; asking again")
            }
            Event::Plan {
                round,
                plan,
                nothing_missing,
                findings,
                ..
            } => {
                let note = if *nothing_missing {
                    "; nothing is missing"
                } else {
                    ""
                };
                let check = match findings.len() {
                    0 => String::new(),
                    n => format!(
                        " (the world check found {n}: {})",
                        findings
                            .iter()
                            .map(|f| f.rule.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                };
                eprintln!(
                    "Round {round}: a plan of {}{note}{check}.",
                    crate::count(plan.steps.len(), "step")
                );
            }
            Event::Judging { .. } => eprintln!("  asking the safety judge about the final plan"),
            Event::Recalled { answers, .. } => {
                for r in answers {
                    eprintln!(
                        "  from memory: {} -> {} (fact {})",
                        r.question, r.answer, r.memory
                    );
                }
            }
            Event::Unstated { facts, .. } => {
                eprintln!(
                    "  the world check finds {} fact(s) the plan leaves unstated; the model is asked to ask or assume them",
                    facts.len()
                )
            }
            _ => {}
        }
    }
}

/// The questions a round did not put to the person, one line per reason, in words: "2
/// questions wait for the next round: A · B".
fn skipped_lines(skipped: &[(SkipReason, String)]) -> Vec<String> {
    let mut reasons: Vec<SkipReason> = Vec::new();
    for (r, _) in skipped {
        if !reasons.contains(r) {
            reasons.push(*r);
        }
    }
    reasons
        .into_iter()
        .map(|reason| {
            let questions: Vec<&str> = skipped
                .iter()
                .filter(|(r, _)| *r == reason)
                .map(|(_, q)| q.as_str())
                .collect();
            let n = questions.len();
            let (one, many) = match reason {
                SkipReason::OverRoundLimit => (
                    "question waits for the next round",
                    "questions wait for the next round",
                ),
                SkipReason::BelowAsk => (
                    "question is left to the model, which assumes a value (below --ask)",
                    "questions are left to the model, which assumes values (below --ask)",
                ),
                SkipReason::OverBudget => (
                    "question is not asked: the question budget is spent",
                    "questions are not asked: the question budget is spent",
                ),
                SkipReason::RobotFinds => (
                    "question is left to the robot, which searches for the thing itself",
                    "questions are left to the robot, which searches for the things itself",
                ),
                SkipReason::AlreadyAsked => ("question was asked before", "questions were asked before"),
                SkipReason::HasDefault => (
                    "question is settled by the model's default, shown before the plan is final",
                    "questions are settled by the model's defaults, shown before the plan is final",
                ),
            };
            format!(
                "{n} {}: {}",
                if n == 1 { one } else { many },
                questions.join(" · ")
            )
        })
        .collect()
}

/// `rap plan`: runs one session; the exit code says whether a final plan was made. With
/// `--json`, standard output always gets the one result object, also when the session
/// could not start (a dead server, bad input): `finished` is `failed` and `failure` says why.
pub async fn plan(args: PlanArgs) -> Result<i32, Fail> {
    let json = args.json;
    let strategy = strategy(&args.world);
    let command = args.command.clone().unwrap_or_default();
    let scenario = args.scenario.clone();
    let result = plan_session(args).await;
    if json && let Err(Fail(_, why)) = &result {
        // The command is the scenario's when one was given and could be read.
        let command = scenario
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|t| Scenario::from_toml(&t).ok())
            .map_or(command, |s| s.command);
        let (session, _) = Session::new(SessionConfig {
            strategy,
            ..SessionConfig::new(command)
        });
        let outcome = session.snapshot(FinishReason::Failed, Some(why.clone()));
        let mut v = result_json(&outcome, "", "");
        v["model"] = Value::Null;
        v["session_log"] = Value::Null;
        outln!("{v}");
    }
    result
}

async fn plan_session(args: PlanArgs) -> Result<i32, Fail> {
    let width = terminal_width();
    let interactive = std::io::stdin().is_terminal();
    // Nothing leaves unapproved: decided before the model is asked anything.
    let leaves = !args.export.is_empty() || args.publish.is_some();
    let review = args.review || args.review_file.is_some() || (interactive && leaves && !args.yes);
    // Read before the model is asked anything: a missing file is bad input.
    let mut review_input = match &args.review_file {
        Some(path) => crate::review::Input::file(path).map_err(|m| Fail(2, m))?,
        None => crate::review::Input::Stdin { interactive },
    };
    if leaves && !review && !args.yes {
        return Err(Fail(
            2,
            "--export and --publish send an approved plan only: add --review (the review commands are read from standard input after the answers), --review-file FILE or --yes.".into(),
        ));
    }
    if let Some(url) = &args.publish {
        rap_ros::check_url(url).map_err(|e| Fail(2, e))?;
    }
    let profile = read_profile(args.world.profile.as_deref())?;
    // A memory file that is not rap's fails before the model is asked anything.
    let store = args.memory.open()?;
    let memory = match &store {
        Some(store) => args.memory.memory(store)?,
        None => rap_core::memory::Memory::default(),
    };
    let Task {
        command,
        scene,
        mut person,
        typed,
        mut sim,
    } = task(&args, width)?;
    // A VirtualHome task brings its robot, unless a profile was given.
    let profile = match (&sim, &args.world.profile) {
        (Some(sim), None) => sim.profile.clone(),
        _ => profile,
    };
    let vocab = profile.vocabulary.clone();
    let backend = args.model.build().await?;
    // Read and checked before anything is asked: a calibration for another model is bad
    // input.
    let calibration = args.clarify.load(backend.as_ref(), &args.model)?;
    let clarify = match &calibration {
        Some(cal) => Some(calibrated(cal, backend.as_ref(), scene.as_deref(), &command).await?),
        None => None,
    };
    // On a terminal the reply is counted as it is written.
    let backend: Box<dyn Model> = if std::io::stderr().is_terminal() {
        Box::new(crate::console::ShowWriting { inner: backend })
    } else {
        backend
    };
    let log = SessionLog::create(&args.sessions).map_err(|m| Fail(1, m))?;
    let log_path = log.path().display().to_string();
    let mut log = Recorder::new(log, store, &args.memory.household);

    let cfg = SessionConfig {
        command,
        scene,
        memory,
        clarify,
        execute_feedback: args.virtualhome.execute_feedback,
        world: sim.as_ref().map(|s| s.task.clone()),
        ..session_template(
            &args.world,
            &args.budget,
            &args.model,
            profile,
            backend.supports_json_schema(),
        )
    };
    let (mut session, started) = Session::new(cfg);
    for e in &started {
        log.write(e);
    }
    eprintln!("Planning with {}.", backend.describe());

    // The rounds, then the review gate (a rejection is one more round, then the new
    // plan is reviewed), then the run in the simulator (a failure is one more round too).
    let gate = Gate {
        review,
        yes: args.yes,
        leaves,
        width,
    };
    let outcome = loop {
        let Some(outcome) = rounds(&mut session, backend.as_ref(), person.as_mut(), &mut log).await else {
            return Ok(interrupted(
                &session,
                &mut log,
                typed.as_ref(),
                &args,
                backend.as_ref(),
            ));
        };
        let Some(outcome) = gate
            .review(&mut session, outcome, &mut review_input, &mut log)
            .await?
        else {
            eprintln!("Rejected; asking the model again.");
            continue;
        };
        let runs = args.virtualhome.execute && (outcome.approved() || !(review || args.yes));
        match (&mut sim, &outcome.final_plan) {
            (Some(sim), Some(plan)) if runs => {
                if let Some(outcome) = run_in_simulator(&mut session, sim, plan, &mut log)? {
                    break outcome;
                }
            }
            _ => break outcome,
        }
    };
    if let Some(err) = log.log.error() {
        eprintln!("warning: {err}");
    }
    print_outcome(&outcome, &log_path, backend.as_ref(), args.json, width);
    let approved = outcome.approved();
    if approved && (!args.export.is_empty() || args.publish.is_some()) {
        send_approved(&args, &outcome, &log_path, backend.as_ref(), &vocab).await?;
    }
    let reviewed_as_asked = approved || !(review || args.yes);
    let goal_reached = outcome.execution.as_ref().is_none_or(|e| e.run.goal_success);
    Ok(
        if outcome.final_plan.is_some() && reviewed_as_asked && goal_reached {
            0
        } else {
            1
        },
    )
}

/// The calibrated options for the command, said on standard error: one meaning left,
/// or how many (then one question comes first).
async fn calibrated(
    cal: &rap_core::clarify::Calibration,
    model: &dyn Model,
    scene: Option<&str>,
    command: &str,
) -> Result<rap_core::clarify::Clarified, Fail> {
    let c = crate::calibrate_cmd::clarified(cal, model, scene, command).await?;
    match c.question(command) {
        Some(_) => eprintln!(
            "The calibrated options leave {} meaning(s){}: one question first.",
            c.options.len(),
            if c.not_listed {
                " and something not listed"
            } else {
                ""
            }
        ),
        None => eprintln!("The calibrated options leave one meaning: {}.", c.options[0]),
    }
    Ok(c)
}

/// Sends an approved plan where `--export` and `--publish` say.
async fn send_approved(
    args: &PlanArgs,
    outcome: &Outcome,
    log_path: &str,
    backend: &dyn Model,
    vocab: &rap_core::check::Vocabulary,
) -> Result<(), Fail> {
    let result = result_json(outcome, log_path, &backend.describe()).to_string();
    let source = rap_export::plan_from_text(&result)
        .map_err(|why| Fail(1, format!("The plan cannot be exported: {why}.")))?;
    for (format, path) in &args.export {
        let written = rap_export::write_export(source.clone(), *format, vocab, path)
            .map_err(|m| Fail(1, format!("The export failed: {m}")))?;
        eprintln!("Wrote {}.", crate::render::paths(&written));
    }
    if let Some(url) = &args.publish {
        let plan = source.plan.to_json_text();
        let (_, envelope) = rap_export::export(source, rap_export::Format::Json, vocab).remove(0);
        let messages = [
            (args.topic.clone(), plan),
            (format!("{}/envelope", args.topic), envelope),
        ];
        rap_ros::publish_once(url, &messages)
            .await
            .map_err(|why| Fail(1, format!("The plan was not published: {why}.")))?;
        eprintln!("Published the plan on {} via {url}.", args.topic);
    }
    Ok(())
}

/// The review gate of `rap plan`: whether the plan is reviewed, approved by `--yes`,
/// and leaves (export, publish).
struct Gate {
    review: bool,
    yes: bool,
    leaves: bool,
    width: Option<u16>,
}

impl Gate {
    /// Reviews a final plan when asked to: the outcome to go on with, or `None` when the
    /// plan was rejected and the model is asked again.
    async fn review(
        &self,
        session: &mut Session,
        outcome: Outcome,
        input: &mut crate::review::Input,
        log: &mut Recorder,
    ) -> Result<Option<Outcome>, Fail> {
        if outcome.final_plan.is_none() || !(self.review || self.yes) {
            return Ok(Some(outcome));
        }
        let decision = if self.yes {
            Some(rap_core::Review::Approve)
        } else {
            crate::review::at_console(&outcome, input, self.width).await
        };
        let Some(decision) = decision else {
            let nothing = if self.leaves {
                ": nothing is exported or published"
            } else {
                ""
            };
            eprintln!("The plan was not approved{nothing}.");
            return Ok(Some(outcome));
        };
        let rejected = matches!(decision, rap_core::Review::Reject { .. });
        match session.on_review(decision) {
            Ok(events) => events.iter().for_each(|e| log.write(e)),
            Err(e) => return Err(Fail(1, format!("The review was not taken: {e}."))),
        }
        if rejected {
            return Ok(None);
        }
        Ok(Some(match session.next_action() {
            Action::Done(o) => *o,
            _ => outcome,
        }))
    }
}

/// Runs the final plan in the simulator and feeds the result to the session: the
/// outcome when it is over (the goal reached, or no repair left), `None` when the failure
/// went back to the model. A simulator that dies is one sentence; the log stays.
fn run_in_simulator(
    session: &mut Session,
    sim: &mut Sim,
    plan: &rap_core::Plan,
    log: &mut Recorder,
) -> Result<Option<Outcome>, Fail> {
    use rap_sim::Simulator;
    let run = sim
        .executor
        .execute(&sim.task, plan)
        .map_err(|e| Fail(1, format!("The plan was not run: {e}; the session log is kept.")))?;
    eprintln!("Ran the plan: {}.", run.summary());
    let events = session
        .on_execution(run)
        .map_err(|e| Fail(1, format!("The run was not taken: {e}.")))?;
    events.iter().for_each(|e| log.write(e));
    Ok(match session.next_action() {
        Action::Done(o) => Some(*o),
        _ => {
            eprintln!("Sent the failure back to the model for a repair.");
            None
        }
    })
}

/// Where a session's events go: the log, and the household's memory (what the person
/// said is kept as it comes; a memory that cannot be written is said once and the
/// session goes on).
struct Recorder {
    log: SessionLog,
    memory: Option<(rap_memory::Store, rap_memory::Keeper)>,
    warned: bool,
}

impl Recorder {
    fn new(log: SessionLog, store: Option<rap_memory::Store>, household: &str) -> Self {
        let session = log
            .path()
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Recorder {
            memory: store.map(|s| (s, rap_memory::Keeper::new(household.trim(), &session))),
            log,
            warned: false,
        }
    }

    fn write(&mut self, event: &Event) {
        self.log.write(event);
        if let Some((store, keeper)) = &mut self.memory
            && let Err(e) = keeper.observe(store, event)
            && !self.warned
        {
            self.warned = true;
            eprintln!("warning: the household memory was not written: {e}.");
        }
    }
}

/// Runs the session's rounds to their end, logging and showing each event; `None` when
/// Ctrl-C or SIGTERM came first.
async fn rounds(
    session: &mut Session,
    backend: &dyn Model,
    person: &mut dyn Person,
    log: &mut Recorder,
) -> Option<Outcome> {
    let mut progress = Progress::default();
    let mut on_event = |e: &Event| {
        log.write(e);
        progress.on(e);
    };
    tokio::select! {
        outcome = drive(session, backend, person, &mut on_event) => Some(outcome),
        _ = crate::stop_requested() => None,
    }
}

/// After Ctrl-C or SIGTERM: the answers typed in the round and the interrupted finish are logged, and
/// the exit code is 130.
fn interrupted(
    session: &Session,
    log: &mut Recorder,
    typed: Option<&Typed>,
    args: &PlanArgs,
    backend: &dyn Model,
) -> i32 {
    let log_path = log.log.path().display().to_string();
    // Answers typed in the interrupted round are logged too: nothing typed is lost.
    if let (Some(typed), Action::AskPerson(ask)) = (typed, session.next_action()) {
        let answers = typed.lock().map(|t| t.clone()).unwrap_or_default();
        if !answers.is_empty() {
            log.write(&Event::Answered {
                round: ask.round,
                answers,
            });
        }
    }
    let o = session.snapshot(
        FinishReason::Interrupted,
        Some("interrupted (Ctrl-C or SIGTERM)".into()),
    );
    log.write(&Event::Finished {
        outcome: Box::new(o.clone()),
    });
    if args.json {
        outln!("{}", result_json(&o, &log_path, &backend.describe()));
    }
    eprintln!("\nInterrupted; everything so far is in {log_path}.");
    130
}

fn print_outcome(outcome: &Outcome, log_path: &str, backend: &dyn Model, json: bool, width: Option<u16>) {
    if json {
        outln!("{}", result_json(outcome, log_path, &backend.describe()));
    } else {
        out!(
            "{}",
            outcome_report(
                outcome,
                log_path,
                width.or(std::io::stdout().is_terminal().then_some(120))
            )
        );
    }
    if let Some(why) = &outcome.failure {
        eprintln!("error: {why}");
    }
}

/// The `--json` result: the outcome plus the model and the session log's path.
pub fn result_json(outcome: &Outcome, session_log: &str, model: &str) -> Value {
    let mut v = serde_json::to_value(outcome).unwrap_or_else(|_| json!({}));
    if let Value::Object(map) = &mut v {
        map.insert("model".into(), json!(model));
        map.insert("session_log".into(), json!(session_log));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipped_questions_are_said_once_a_reason_in_words() {
        let skipped = [
            (SkipReason::OverRoundLimit, "Where is the salt?".to_string()),
            (SkipReason::BelowAsk, "Which plate?".to_string()),
            (SkipReason::OverRoundLimit, "How long?".to_string()),
        ];
        assert_eq!(
            skipped_lines(&skipped),
            [
                "2 questions wait for the next round: Where is the salt? · How long?",
                "1 question is left to the model, which assumes a value (below --ask): Which plate?",
            ]
        );
        assert!(skipped_lines(&[]).is_empty());
    }
}
