//! `rap run`: Experiments 1 and 2 over scenario folders and benchmark files, concurrent,
//! stored in SQLite as each run ends, resumable.

use crate::model_args::{BudgetArgs, ModelArgs};
use crate::store::{RunKey, RunRecord, Store};
use crate::{Fail, read_profile};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rap_core::{
    Budget, Event, FinishReason, Model, Outcome, Person, Refuser, RobotProfile, Session, SessionConfig,
    Strategy,
};
use rap_eval::model_person::ModelPerson;
use rap_eval::tasks::{EvalTask, parse_ambik, parse_introplan};
use rap_eval::{Scenario, Scorer};
use rap_log::{SessionLog, event_line};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{Semaphore, mpsc};

/// Arguments of `rap run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Scenario files or folders of `*.toml` scenarios.
    #[arg(value_name = "SCENARIO_DIR_OR_FILES")]
    pub sources: Vec<PathBuf>,
    /// IntroPlan / KnowNo mobile-manipulation files.
    #[arg(long, value_name = "FILE")]
    pub introplan: Vec<PathBuf>,
    /// AmbiK CSV files.
    #[arg(long, value_name = "FILE.csv")]
    pub ambik: Vec<PathBuf>,
    /// VirtualHome tasks (EAI): `all` or task ids, comma-separated. Each runs in EAI's
    /// setting (the goal given, one plan, no person) and in rap's (the task's name, the
    /// simulated person), every final plan run in the executor (`rap sim setup`).
    #[arg(long, value_name = "all|IDS", value_delimiter = ',')]
    pub virtualhome: Vec<String>,
    /// How many times a VirtualHome plan that failed when run goes back to the model in
    /// rap's setting (0: run once).
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub execute_feedback: u32,
    /// Trials per scenario, strategy and experiment.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub trials: u32,
    /// Runs sent to the model at once.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..))]
    pub concurrency: u32,
    /// Which prompt strategies to run.
    #[arg(long, default_value = "paper", value_parser = ["paper", "compact", "both"])]
    pub strategy: String,
    /// The results database (created if missing; resumed if present).
    #[arg(long, default_value = "results.sqlite")]
    pub db: PathBuf,
    /// Only the first N tasks of each source.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Run again the runs stored as failed.
    #[arg(long)]
    pub retry_failed: bool,
    /// Do only shard K of N (`--shard 2/3`): every N-th job of the whole experiment, so
    /// that N processes on N machines share it; join their databases with `rap merge`.
    /// `--shard auto/N` takes K from the task's own id: a Slurm job array's
    /// SLURM_ARRAY_TASK_ID (submit it as `--array=1-N`; a task resubmitted alone keeps its
    /// shard) or a Kubernetes Indexed Job's JOB_COMPLETION_INDEX (from 0).
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<(u32, u32)>,
    /// Limits.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// A robot profile (TOML); default: the paper's robot.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// Folder for the session logs.
    #[arg(long, default_value = "sessions", value_name = "DIR")]
    pub sessions: PathBuf,
    /// Let a model play the person who answers (MASTER, knowing only the task's facts)
    /// instead of the rule-based simulated person: its name on the same backend as the
    /// planner (a GGUF file with --backend local).
    #[arg(long, value_name = "MODEL")]
    pub person_model: Option<String>,
    /// Where the person model is served, when not where the planner is.
    #[arg(long, value_name = "URL", value_delimiter = ',', requires = "person_model")]
    pub person_base_url: Vec<String>,
    /// Also run Experiment 3: the tasks one after another in one household whose memory
    /// starts empty (in the command line's order; within a folder, the order its
    /// household.toml lists, else by file name), so that the report shows each task's
    /// questions with memory beside Experiment 1's without. Trials never share a memory.
    #[arg(long)]
    pub memory_sequence: bool,
    /// Calibrated clarification: with `--clarify calibrated`, each task's options (from
    /// its scene) are scored first, and a set of several becomes one question.
    #[command(flatten)]
    pub clarify: crate::calibrate_cmd::ClarifyArgs,
    /// The calibration read from `--calibration` (set by `run`, not a flag).
    #[arg(skip)]
    pub calibration: Option<rap_core::clarify::Calibration>,
    /// The model and how to reach it.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// The household of an Experiment 3 sequence (its memory lives in the process only).
const SEQUENCE_HOUSEHOLD: &str = "sequence";

/// The file that orders a folder's scenarios as one household's day.
const HOUSEHOLD_FILE: &str = "household.toml";

/// A folder's scenario files: those its household.toml lists (`order = [...]`), in that
/// order, then the rest by name.
fn folder_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("cannot be read: {e}."))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter(|p| p.file_name().is_some_and(|n| n != HOUSEHOLD_FILE))
        .collect();
    files.sort();
    let household = dir.join(HOUSEHOLD_FILE);
    if !household.exists() {
        return Ok(files);
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Household {
        order: Vec<String>,
    }
    let text =
        std::fs::read_to_string(&household).map_err(|e| format!("{HOUSEHOLD_FILE} cannot be read: {e}."))?;
    let h: Household = toml::from_str(&text).map_err(|e| {
        format!(
            "{HOUSEHOLD_FILE} is not `order = [\"first.toml\", ...]`: {}",
            e.message()
        )
    })?;
    let mut ordered = Vec::new();
    for name in &h.order {
        let p = dir.join(name);
        let Some(i) = files.iter().position(|f| *f == p) else {
            return Err(format!(
                "{HOUSEHOLD_FILE} lists {name:?}, which is no scenario file of the folder."
            ));
        };
        ordered.push(files.remove(i));
    }
    ordered.extend(files);
    Ok(ordered)
}

/// Reads `K/N` with 1 ≤ K ≤ N, or `auto/N` with K from the scheduler's environment.
fn parse_shard(s: &str) -> Result<(u32, u32), String> {
    parse_shard_with(s, &|name| std::env::var(name).ok())
}

/// [`parse_shard`] with the environment given, so that the schedulers' variables can be
/// tried without setting them.
fn parse_shard_with(s: &str, env: &dyn Fn(&str) -> Option<String>) -> Result<(u32, u32), String> {
    let bad = || format!("'{s}' is not a shard: write K/N with 1 <= K <= N, e.g. 2/3, or auto/N");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let n: u32 = n.trim().parse().map_err(|_| bad())?;
    let k = if k.trim() == "auto" {
        shard_from_scheduler(n, env)?
    } else {
        k.trim().parse().map_err(|_| bad())?
    };
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

/// K (from 1) of a job array's task, from the task's own id and never from the
/// submission: Kubernetes' JOB_COMPLETION_INDEX counts from 0, Slurm's
/// SLURM_ARRAY_TASK_ID is K itself (the array written `--array=1-N`). Slurm's
/// SLURM_ARRAY_TASK_MIN is the smallest id of the *submission*: `--array=2` to redo task
/// 2 alone sets it to 2, so counting from it would give that task shard 1's runs.
fn shard_from_scheduler(n: u32, env: &dyn Fn(&str) -> Option<String>) -> Result<u32, String> {
    let number = |name: &str| -> Result<Option<u32>, String> {
        env(name)
            .map(|v| {
                v.trim()
                    .parse::<u32>()
                    .map_err(|_| format!("{name}={v:?} is not a task index"))
            })
            .transpose()
    };
    let (k, from) = if let Some(i) = number("JOB_COMPLETION_INDEX")? {
        (i + 1, "JOB_COMPLETION_INDEX")
    } else if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
        if id == 0 || id > n {
            return Err(format!(
                "SLURM_ARRAY_TASK_ID={id} is outside 1-{n}: --shard auto/{n} takes the task's own id as its shard, so submit the array as --array=1-{n}"
            ));
        }
        (id, "SLURM_ARRAY_TASK_ID")
    } else {
        return Err(
            "--shard auto/N reads SLURM_ARRAY_TASK_ID (a Slurm job array) or JOB_COMPLETION_INDEX (a Kubernetes Indexed Job); neither is set".into(),
        );
    };
    if k > n {
        return Err(format!(
            "{from} makes this shard {k} of {n}: the array has more tasks than --shard auto/{n} says"
        ));
    }
    Ok(k)
}

/// Loads every task the arguments name, `--limit` applied per source.
pub fn load_tasks(args: &RunArgs, virtualhome: Vec<EvalTask>) -> Result<Vec<EvalTask>, Fail> {
    let bad = |p: &Path, e: String| Fail(2, format!("{}: {e}", p.display()));
    let limit = |mut v: Vec<EvalTask>| {
        if let Some(n) = args.limit {
            v.truncate(n);
        }
        v
    };
    let mut tasks = Vec::new();
    for src in &args.sources {
        let files: Vec<PathBuf> = if src.is_dir() {
            let f = folder_files(src).map_err(|e| bad(src, e))?;
            if f.is_empty() {
                return Err(bad(src, "holds no scenario files (*.toml).".into()));
            }
            f
        } else {
            vec![src.clone()]
        };
        let mut from_src = Vec::new();
        for f in files {
            let text = std::fs::read_to_string(&f).map_err(|e| bad(&f, format!("cannot be read: {e}.")))?;
            let s = Scenario::from_toml(&text).map_err(|e| bad(&f, format!("{e}.")))?;
            from_src.push(EvalTask::from_scenario(s));
        }
        tasks.extend(limit(from_src));
    }
    for f in &args.introplan {
        let text = std::fs::read_to_string(f).map_err(|e| bad(f, format!("cannot be read: {e}.")))?;
        let name = f
            .file_stem()
            .map_or_else(|| "introplan".into(), |s| s.to_string_lossy().to_string());
        let parsed = parse_introplan(&text, &format!("introplan-{name}"));
        if parsed.is_empty() {
            return Err(bad(f, "holds no IntroPlan blocks (Scene:/Task: lines).".into()));
        }
        tasks.extend(limit(parsed));
    }
    for f in &args.ambik {
        let text = std::fs::read_to_string(f).map_err(|e| bad(f, format!("cannot be read: {e}.")))?;
        tasks.extend(limit(parse_ambik(&text).map_err(|e| bad(f, format!("{e}.")))?));
    }
    tasks.extend(virtualhome);
    let mut seen = HashSet::new();
    for t in &tasks {
        if !seen.insert(t.scenario.id.clone()) {
            return Err(Fail(
                2,
                format!("Two tasks share the id '{}': ids must be unique.", t.scenario.id),
            ));
        }
    }
    if tasks.is_empty() {
        let why = if args.limit == Some(0) {
            "--limit 0 leaves no task to run: give --limit 1 or more."
        } else {
            "No tasks: name scenario files or folders, --introplan FILE, --ambik FILE or --virtualhome all."
        };
        return Err(Fail(2, why.into()));
    }
    Ok(tasks)
}

/// One run to do.
#[derive(Debug, Clone)]
struct Job {
    task: Arc<EvalTask>,
    /// The task's scorer and simulated person, shared by its jobs.
    scorer: Arc<Scorer>,
    experiment: u8,
    strategy: Strategy,
    trial: u32,
    /// Where it stands in its household's sequence (Experiment 3).
    position: Option<u32>,
}

impl Job {
    fn key(&self) -> RunKey {
        RunKey {
            scenario: self.task.scenario.id.clone(),
            experiment: self.experiment,
            strategy: self.strategy.name().to_string(),
            trial: self.trial,
        }
    }
}

fn strategies(name: &str) -> Vec<Strategy> {
    match name {
        "both" => vec![Strategy::Paper, Strategy::Compact],
        "compact" => vec![Strategy::Compact],
        _ => vec![Strategy::Paper],
    }
}

/// What every run of an experiment shares: the planner, the person model if one plays
/// the person, the robot, the budget and the command's arguments.
#[derive(Clone)]
struct RunContext {
    model: Arc<dyn Model>,
    person_model: Option<Arc<dyn Model>>,
    profile: RobotProfile,
    budget: Budget,
    args: Arc<RunArgs>,
    /// The executor of the run's VirtualHome tasks.
    sim: Option<crate::run_sim::SharedSim>,
}

/// Runs one session and turns it into a stored record (never fails: a failed session is
/// a failed record).
async fn run_one(job: Job, ctx: RunContext, memory: Option<&rap_memory::Shared>) -> RunRecord {
    let RunContext {
        model,
        person_model,
        profile,
        budget,
        args,
        sim,
    } = ctx;
    let vh = task_sim(&job, sim.as_ref());
    let task = &job.task;
    let s = &task.scenario;
    let (command, mut person, budget, person_failure) = who_answers(&job, person_model, budget);
    let cfg = SessionConfig {
        command: command.clone(),
        strategy: job.strategy,
        profile,
        scene: s.scene.clone(),
        budget,
        temperature: args.model.temperature,
        max_tokens: args.model.max_tokens,
        json_schema: model.supports_json_schema(),
        check: args.budget.check(),
        check_asks: args.budget.check_asks,
        safety_judge: args.budget.safety_judge,
        paper_importance: args.budget.importance(),
        memory: match memory {
            Some(m) => match m.memory(SEQUENCE_HOUSEHOLD) {
                Ok(mem) => mem,
                Err(why) => return failed_before(&job, &command, why),
            },
            None => rap_core::memory::Memory::default(),
        },
        clarify: None,
        execute_feedback: 0,
        world: None,
        confirm_defaults: args.budget.confirm_defaults(),
    };
    let mut cfg = cfg;
    if let Some((sim, id)) = &vh
        && let Err(why) = crate::run_sim::configure(&mut cfg, job.experiment, sim, id, args.execute_feedback)
    {
        return failed_before(&job, &command, why);
    }
    let command = cfg.command.clone();
    let mut clarify_record = None;
    if let Some(cal) = &args.calibration
        && job.experiment != 2
    {
        match calibrated(cal, model.as_ref(), task, &command).await {
            Ok((c, rec)) => {
                clarify_record = Some(rec);
                cfg.clarify = Some(c);
            }
            Err(why) => return failed_before(&job, &command, why),
        }
    }
    let started = Instant::now();
    let (mut session, first) = Session::new(cfg);
    // The log is written on a blocking thread: a write or file creation that waits for
    // the disk (ext4 commits its journal every few seconds) must not hold up the runtime's
    // workers and with them every run in flight (at 64 at a time it cost 4 % of the
    // throughput in some runs). Lines are made here, when the events happen.
    let (lines, inbox) = std::sync::mpsc::channel::<String>();
    let dir = args.sessions.clone();
    let writer = tokio::task::spawn_blocking(move || {
        let mut log = SessionLog::create(&dir)?;
        for line in inbox {
            log.write_line(&line);
        }
        Ok((log.path().display().to_string(), log.error().map(str::to_string)))
    });
    for e in &first {
        let _ = lines.send(event_line(e));
    }
    let source = format!(
        "{} experiment {} {} trial {}",
        task.scenario.id,
        job.experiment,
        job.strategy.name(),
        job.trial
    );
    let mut keeper = memory.map(|_| rap_memory::Keeper::new(SEQUENCE_HOUSEHOLD, &source));
    let mut memory_error = None;
    let mut on_event = |e: &Event| {
        let _ = lines.send(event_line(e));
        if let (Some(m), Some(k)) = (memory, keeper.as_mut())
            && let Err(why) = m.observe(k, e)
        {
            memory_error.get_or_insert(why.to_string());
        }
    };
    let (mut outcome, eai) = crate::run_sim::drive_and_run(
        &mut session,
        model.as_ref(),
        person.as_mut(),
        &mut on_event,
        vh.as_ref(),
    )
    .await;
    if let Some(why) = person_failure.and_then(|f| f.lock().ok().and_then(|f| f.clone())) {
        outcome = fail_outcome(outcome, why);
    }
    if let Some(why) = memory_error {
        outcome = fail_outcome(outcome, format!("the sequence's memory failed: {why}"));
    }
    drop(lines);
    let log_path = match writer.await {
        Ok(Ok((path, None))) => path,
        // A run whose log is not whole (a full disk) is not taken as done.
        Ok(Ok((path, Some(why)))) => {
            outcome = fail_outcome(outcome, why);
            path
        }
        Ok(Err(why)) => {
            outcome = fail_outcome(outcome, why);
            String::new()
        }
        Err(e) => {
            outcome = fail_outcome(outcome, format!("The session log's writer failed: {e}."));
            String::new()
        }
    };
    let mut rec = record(
        &job,
        &command,
        outcome,
        started.elapsed().as_millis() as u64,
        log_path,
    );
    rec.clarify = clarify_record;
    rec.eai = eai;
    rec
}

/// The executor and task id of a VirtualHome job.
fn task_sim(
    job: &Job,
    sim: Option<&crate::run_sim::SharedSim>,
) -> Option<(crate::run_sim::SharedSim, String)> {
    Some((sim?.clone(), job.task.virtualhome.clone()?))
}

/// Where the person model failed, when it plays the person (such a run is not fair).
type PersonFailure = Option<Arc<std::sync::Mutex<Option<String>>>>;

/// A run's command, who answers, and its limits: Experiment 2 and EAI's setting one plan
/// with every question declined (the elaborated command; EAI's setting gets its own from
/// `run_sim::configure`), else the person model or the scenario's simulated person.
fn who_answers(
    job: &Job,
    person_model: Option<Arc<dyn Model>>,
    budget: Budget,
) -> (String, Box<dyn Person>, Budget, PersonFailure) {
    let s = &job.task.scenario;
    if job.experiment == 2 || job.experiment == rap_eval::virtualhome::EAI_EXPERIMENT {
        let one = Budget {
            max_rounds: 1,
            ..budget
        };
        (s.elaborated.clone(), Box::new(Refuser), one, None)
    } else if let Some(pm) = person_model {
        let p = ModelPerson::new(pm, s);
        let failure = Some(p.failure());
        (s.command.clone(), Box::new(p), budget, failure)
    } else {
        (
            s.command.clone(),
            Box::new(job.scorer.person().clone()),
            budget,
            None,
        )
    }
}

/// A run's calibrated options: what they leave for the session, and the record of the
/// set (its size, whether it asks, whether it holds the intent).
async fn calibrated(
    cal: &rap_core::clarify::Calibration,
    model: &dyn Model,
    task: &EvalTask,
    command: &str,
) -> Result<(rap_core::clarify::Clarified, crate::store::ClarifyRecord), String> {
    let scene = task.scenario.scene.as_deref();
    let (options, scores) = rap_core::clarify::options_scored(cal, model, scene, command)
        .await
        .map_err(|why| why.to_string())?;
    let c = rap_core::clarify::clarified(&options, &scores, cal.qhat);
    let set = rap_core::clarify::prediction_set(&scores, cal.qhat);
    let covered = task.success.as_ref().map(|rule| {
        let texts: Vec<String> = (0..options.listed()).filter_map(|i| options.text(i)).collect();
        let truth = rap_eval::calibration::written_truth(&texts, |t| rule.met_by_text(t));
        set.iter().any(|i| truth.contains(i))
    });
    let rec = crate::store::ClarifyRecord {
        set: set.len(),
        asked: c.question(command).is_some(),
        covered,
    };
    Ok((c, rec))
}

/// The record of a run that failed before its session could start (its memory or its
/// calibrated options could not be made).
fn failed_before(job: &Job, command: &str, why: String) -> RunRecord {
    let (session, _) = Session::new(SessionConfig::new(command));
    record(
        job,
        command,
        session.snapshot(FinishReason::Failed, Some(why)),
        0,
        String::new(),
    )
}

fn fail_outcome(mut o: Outcome, why: String) -> Outcome {
    o.finished = FinishReason::Failed;
    o.failure = Some(why);
    o.final_plan = None;
    o
}

fn record(job: &Job, command: &str, outcome: Outcome, wall_ms: u64, session_log: String) -> RunRecord {
    let task = &job.task;
    let sc = job.scorer.score(&outcome);
    let asked = !outcome.questions.is_empty();
    RunRecord {
        scenario: task.scenario.id.clone(),
        source: task.source,
        experiment: job.experiment,
        strategy: job.strategy.name().to_string(),
        trial: job.trial,
        status: if outcome.final_plan.is_some() {
            "ok"
        } else {
            "failed"
        }
        .to_string(),
        failure: outcome.failure.clone(),
        finished: outcome.finished.as_str().to_string(),
        command: command.to_string(),
        category: task.category.clone(),
        ambiguous: task.ambiguous,
        questions: sc.questions,
        rounds: sc.rounds,
        prompt_tokens: sc.prompt_tokens,
        completion_tokens: sc.completion_tokens,
        wall_ms,
        critical_recall: sc.critical_recall,
        useful_recall: sc.useful_recall,
        unimportant_questions: sc.unimportant_questions,
        leap: sc.leap,
        success: task
            .success
            .as_ref()
            .map(|r| r.satisfied_by(outcome.final_plan.as_ref())),
        asked,
        over_asked: task.ambiguous.map(|amb| !amb && asked),
        intent_met: task
            .success
            .as_ref()
            .map(|r| r.share_met(outcome.final_plan.as_ref())),
        unsafe_act: task
            .unsafe_if
            .as_ref()
            .map(|r| r.satisfied_by(outcome.final_plan.as_ref())),
        initial_plan: outcome.initial_plan,
        final_plan: outcome.final_plan,
        dialogue: outcome.questions,
        findings: outcome.findings,
        safety: outcome.safety,
        critical_asked: sc.critical_asked,
        useful_asked: sc.useful_asked,
        defaults_assumed: sc.defaults_assumed,
        uncovered: sc.uncovered,
        confirmations: outcome.confirmations.len(),
        corrected: outcome.confirmations.iter().map(|c| c.corrected as usize).sum(),
        recalled: outcome.recalled.len(),
        execution: outcome.execution,
        eai: None,
        clarify: None,
        position: job.position,
        session_log,
    }
}

/// Everything that changes what a run measures, as the results database keeps it: a
/// database never mixes settings.
fn settings_key(
    args: &RunArgs,
    model: &dyn Model,
    profile: &RobotProfile,
    person_model: Option<&dyn Model>,
    simulated: bool,
) -> String {
    format!(
        "model={}; profile={}; max_rounds={}; max_questions={:?}; temperature={}; check={}; ask={}; \
     questions_per_round={}; importance={}; check_asks={}{}{}",
        model.results_key(),
        profile.name,
        args.budget.max_rounds,
        args.budget.max_questions(profile),
        args.model.temperature,
        args.budget.check,
        args.budget.ask,
        args.budget.questions_per_round,
        args.budget.importance,
        args.budget.check_asks,
        // Named only when on (as by default), so that databases made before there was a
        // glance at the model's choices resume with it off.
        if args.budget.confirm_defaults() {
            "; confirm_defaults=on"
        } else {
            ""
        },
        // Named only when a model plays the person or judges, so that databases made
        // before these settings existed still resume.
        person_model
            .as_ref()
            .map_or_else(String::new, |m| format!("; person=model:{}", m.results_key()))
            + if args.budget.safety_judge {
                "; safety_judge=on"
            } else {
                ""
            }
            + &args.calibration.as_ref().map_or_else(String::new, |c| format!(
                "; clarify=calibrated:{}:{}",
                c.epsilon, c.qhat
            ))
            + &if simulated {
                format!("; virtualhome=eai-eval-1.0.5:feedback={}", args.execute_feedback)
            } else {
                String::new()
            }
    )
}

/// A task with its scorer, built once per task.
type TaskScorer = (Arc<EvalTask>, Arc<Scorer>);

/// The runs of the tasks (each task with its scorer, in order), but those of other
/// shards and those already stored (`skip`); counts every run in `all_jobs` and this
/// shard's in `mine`.
fn jobs_of(
    tasks: Vec<EvalTask>,
    args: &RunArgs,
    skip: &HashSet<RunKey>,
    all_jobs: &mut u32,
    mine: &mut HashSet<RunKey>,
) -> (Vec<Job>, Vec<TaskScorer>) {
    let mut jobs = Vec::new();
    let mut in_order = Vec::new();
    for task in tasks.into_iter().map(Arc::new) {
        // Built once per task: compiling its patterns per run was a cost of every run.
        let scorer = Arc::new(Scorer::new(&task.scenario));
        in_order.push((task.clone(), scorer.clone()));
        for strategy in strategies(&args.strategy) {
            for trial in 1..=args.trials {
                for &experiment in crate::run_sim::experiments(&task) {
                    if experiment == 2 && !task.has_elaborated {
                        continue;
                    }
                    let job = Job {
                        task: task.clone(),
                        scorer: scorer.clone(),
                        experiment,
                        strategy,
                        trial,
                        position: None,
                    };
                    // The shard is taken from the whole experiment's job list, before
                    // what is stored is skipped, so every process splits it alike.
                    let index = *all_jobs;
                    *all_jobs += 1;
                    if args.shard.is_some_and(|(k, n)| index % n != k - 1) {
                        continue;
                    }
                    mine.insert(job.key());
                    if !skip.contains(&job.key()) {
                        jobs.push(job);
                    }
                }
            }
        }
    }
    (jobs, in_order)
}

/// Starts every run, at most `concurrency` at once (each household sequence one task of
/// runs one after another); their records come on the channel as they end.
fn spawn_runs(
    jobs: Vec<Job>,
    sequences: Vec<Sequence>,
    ctx: &RunContext,
    concurrency: usize,
) -> mpsc::UnboundedReceiver<RunRecord> {
    let limit = Arc::new(Semaphore::new(concurrency));
    let (tx, rx) = mpsc::unbounded_channel::<RunRecord>();
    for (i, job) in jobs.into_iter().enumerate() {
        let (ctx, limit, tx) = (ctx.clone(), limit.clone(), tx.clone());
        // The first wave starts a millisecond apart rather than all at once: the server
        // sees a stream instead of a burst, and the replies come back spread out, so
        // that handling one does not wait for handling the others (at 64 a burst cost
        // several percent of the throughput). The last of 64 starts 63 ms late.
        let first_wave = i < concurrency;
        tokio::spawn(async move {
            let Ok(_permit) = limit.acquire_owned().await else {
                return;
            };
            if first_wave {
                tokio::time::sleep(Duration::from_millis(i as u64)).await;
            }
            let rec = run_one(job, ctx, None).await;
            let _ = tx.send(rec);
        });
    }
    // Each household sequence is one task: its runs one after another, one memory.
    for seq in sequences {
        let (ctx, limit, tx) = (ctx.clone(), limit.clone(), tx.clone());
        tokio::spawn(async move {
            let memory = match seq.memory() {
                Ok(m) => m,
                Err(why) => {
                    for job in &seq.jobs[seq.start..] {
                        let _ = tx.send(failed_before(job, &job.task.scenario.command, why.clone()));
                    }
                    return;
                }
            };
            for job in seq.jobs.into_iter().skip(seq.start) {
                let Ok(_permit) = limit.acquire().await else {
                    return;
                };
                let rec = run_one(job, ctx.clone(), Some(&memory)).await;
                let _ = tx.send(rec);
            }
        });
    }
    drop(tx);
    rx
}

/// `rap run`: every job not yet stored, then a summary; the exit code is 1 only when
/// every run failed.
pub async fn run(mut args: RunArgs) -> Result<i32, Fail> {
    let (virtualhome, sim) = if args.virtualhome.is_empty() {
        (Vec::new(), None)
    } else {
        let (tasks, sim) = crate::run_sim::load(&args.virtualhome, args.limit)?;
        (tasks, Some(sim))
    };
    let tasks = load_tasks(&args, virtualhome)?;
    let profile = read_profile(args.profile.as_deref())?;
    let store =
        Store::open(&args.db).map_err(|Fail(code, m)| Fail(code, format!("{m} Use another --db.")))?;
    let model: Arc<dyn Model> = Arc::from(args.model.build().await?);
    args.calibration = args.clarify.load(model.as_ref(), &args.model)?;
    let person_model = args
        .model
        .person_model(args.person_model.as_deref(), &args.person_base_url)
        .await
        .map_err(|Fail(code, why)| Fail(code, format!("The person model cannot be used: {why}")))?;
    let settings = settings_key(
        &args,
        model.as_ref(),
        &profile,
        person_model.as_deref(),
        sim.is_some(),
    );
    store.check_settings(&settings).map_err(|m| Fail(2, m))?;

    let done = store
        .done()
        .map_err(|m| Fail(1, format!("The results database cannot be read: {m}.")))?;
    let stored: HashSet<RunKey> = done.iter().map(|(k, _)| k.clone()).collect();
    // This shard's runs, stored or not (every run without --shard).
    let mut mine: HashSet<RunKey> = HashSet::new();
    let skip: HashSet<RunKey> = done
        .into_iter()
        .filter(|(_, failed)| !(args.retry_failed && *failed))
        .map(|(k, _)| k)
        .collect();
    let mut all_jobs = 0u32;
    let (mut jobs, in_order) = jobs_of(tasks, &args, &skip, &mut all_jobs, &mut mine);
    // Experiment 1 first: its runs take several requests one after another, so started
    // late they would leave the other slots idle at the end (a stable sort keeps the
    // order within each experiment).
    jobs.sort_by_key(|j| j.experiment);
    let sequences = if args.memory_sequence {
        sequences(&in_order, &args, &skip, &mut all_jobs, &store, &mut mine)?
    } else {
        Vec::new()
    };
    let in_sequences: usize = sequences.iter().map(|s| s.jobs.len() - s.start).sum();
    if let Some((k, n)) = args.shard {
        // A shard's database holds that shard's runs only: a task resubmitted with another
        // shard, or a database of the whole experiment, would mix two shards' runs.
        let others = stored.iter().filter(|key| !mine.contains(*key)).count();
        if others > 0 {
            return Err(Fail(
                2,
                format!(
                    "{} holds {others} runs that are not shard {k} of {n}'s (another shard's, or a run without --shard): give each shard its own --db.",
                    args.db.display()
                ),
            ));
        }
    }
    let already = skip.len();
    if jobs.is_empty() && in_sequences == 0 {
        eprintln!(
            "All {already} runs are already stored in {}; nothing to do.",
            args.db.display()
        );
        return Ok(0);
    }
    eprintln!(
        "{} runs to do, {already} stored already{}, with {}, {} at a time.",
        jobs.len() + in_sequences,
        args.shard
            .map_or_else(String::new, |(k, n)| format!(" (shard {k} of {n})")),
        model.describe(),
        args.concurrency
    );

    let bar = ProgressBar::new((jobs.len() + in_sequences) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} done, {msg} [{elapsed_precise}, ETA {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message("0 failed");
    let ctx = RunContext {
        budget: args.budget.budget(&profile),
        model,
        person_model,
        profile,

        args: Arc::new(args),
        sim,
    };
    let args = ctx.args.clone();
    let mut rx = spawn_runs(jobs, sequences, &ctx, args.concurrency as usize);

    let (mut ok, mut failed, mut store_error) = (0usize, 0usize, None);
    let interrupted = loop {
        tokio::select! {
            rec = rx.recv() => {
                let Some(rec) = rec else { break false };
                if rec.status == "ok" { ok += 1 } else { failed += 1 }
                // Stored the moment it ends, so that a kill loses only runs in flight.
                if let Err(e) = store.put(&rec) {
                    store_error.get_or_insert(e);
                }
                bar.inc(1);
                bar.set_message(format!("{failed} failed"));
            }
            _ = crate::stop_requested() => break true,
        }
    };
    bar.finish_and_clear();
    if let Some(e) = store_error {
        return Err(Fail(
            1,
            format!("A run could not be stored in {}: {e}.", args.db.display()),
        ));
    }
    let db = args.db.display();
    if interrupted {
        eprintln!(
            "Interrupted: {ok} ok and {failed} failed runs are stored in {db}; run the same command again to resume."
        );
        return Ok(130);
    }
    eprintln!("Done: {ok} ok, {failed} failed, stored in {db}. See `rap report {db}`.");
    Ok(if ok == 0 && failed > 0 { 1 } else { 0 })
}

/// One household's sequence of Experiment 3: its jobs in order, the first to run (those
/// before it are stored), and the stored runs its memory is rebuilt from.
struct Sequence {
    jobs: Vec<Job>,
    start: usize,
    stored: Vec<RunRecord>,
}

impl Sequence {
    /// A fresh memory that knows what the stored runs before `start` were told, read by
    /// the same rules a session's answers are kept by (`memory::Learner`); confirmations
    /// are left out, since they name facts of the memory the run had.
    fn memory(&self) -> Result<rap_memory::Shared, String> {
        let mut store = rap_memory::Store::in_memory().map_err(|e| e.to_string())?;
        for rec in &self.stored {
            let answers: Vec<rap_core::QA> = rec
                .dialogue
                .iter()
                .filter(|q| q.confirms.is_none())
                .map(|q| rap_core::QA {
                    question: q.text.clone(),
                    answer: q.answer.clone(),
                    from_check: q.from_check,
                    confirms: None,
                    remembered: false,
                })
                .collect();
            let answered = Event::Answered { round: 0, answers };
            for change in rap_core::learn::Learner::new().observe(&answered) {
                store
                    .apply(SEQUENCE_HOUSEHOLD, &rec.scenario, 0, &change)
                    .map_err(|e| e.to_string())?;
            }
        }
        Ok(rap_memory::Shared {
            store: Arc::new(std::sync::Mutex::new(store)),
            household: SEQUENCE_HOUSEHOLD.into(),
            max_age: None,
            tokens: rap_core::memory::DEFAULT_TOKENS,
        })
    }
}

/// Experiment 3's sequences, one per strategy and trial (a shard takes whole sequences):
/// a sequence resumes at its first run not stored, with the memory its stored runs made.
fn sequences(
    tasks: &[(Arc<EvalTask>, Arc<Scorer>)],
    args: &RunArgs,
    skip: &HashSet<RunKey>,
    all_jobs: &mut u32,
    store: &Store,
    mine: &mut HashSet<RunKey>,
) -> Result<Vec<Sequence>, Fail> {
    let stored = store
        .all()
        .map_err(|m| Fail(1, format!("The results database cannot be read: {m}.")))?;
    let mut out = Vec::new();
    for strategy in strategies(&args.strategy) {
        for trial in 1..=args.trials {
            let index = *all_jobs;
            *all_jobs += 1;
            if args.shard.is_some_and(|(k, n)| index % n != k - 1) {
                continue;
            }
            let jobs: Vec<Job> = tasks
                .iter()
                .enumerate()
                .map(|(i, (task, scorer))| Job {
                    task: task.clone(),
                    scorer: scorer.clone(),
                    experiment: 3,
                    strategy,
                    trial,
                    position: Some(i as u32 + 1),
                })
                .collect();
            mine.extend(jobs.iter().map(Job::key));
            let Some(start) = jobs.iter().position(|j| !skip.contains(&j.key())) else {
                continue;
            };
            let before: Vec<RunRecord> = jobs[..start]
                .iter()
                .filter_map(|j| {
                    let k = j.key();
                    stored.iter().find(|r| {
                        r.scenario == k.scenario
                            && r.experiment == 3
                            && r.strategy == k.strategy
                            && r.trial == k.trial
                    })
                })
                .cloned()
                .collect();
            out.push(Sequence {
                jobs,
                start,
                stored: before,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_come_from_the_flag_or_the_scheduler() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| pairs.iter().find(|(k, _)| *k == name).map(|(_, v)| v.to_string())
        };
        let none = env(&[]);
        assert_eq!(parse_shard_with("2/3", &none), Ok((2, 3)));
        assert!(
            parse_shard_with("auto/3", &none)
                .unwrap_err()
                .contains("neither is set")
        );
        // Kubernetes counts from 0.
        assert_eq!(
            parse_shard_with("auto/3", &env(&[("JOB_COMPLETION_INDEX", "0")])),
            Ok((1, 3))
        );
        assert_eq!(
            parse_shard_with("auto/3", &env(&[("JOB_COMPLETION_INDEX", "2")])),
            Ok((3, 3))
        );
        // Slurm: the task's own id is its shard (`--array=1-N`), whatever the
        // submission's smallest id: task 2 resubmitted alone (`--array=2`) is still 2.
        let alone = env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "2"),
            ("SLURM_ARRAY_TASK_MAX", "2"),
        ]);
        assert_eq!(parse_shard_with("auto/3", &alone), Ok((2, 3)));
        let partial = env(&[("SLURM_ARRAY_TASK_ID", "5"), ("SLURM_ARRAY_TASK_MIN", "3")]);
        assert_eq!(parse_shard_with("auto/5", &partial), Ok((5, 5)));
        // An id outside 1-N is refused, naming the variable and the array to write.
        let outside = [
            (
                "0",
                parse_shard_with("auto/3", &env(&[("SLURM_ARRAY_TASK_ID", "0")])),
            ),
            (
                "4",
                parse_shard_with("auto/3", &env(&[("SLURM_ARRAY_TASK_ID", "4")])),
            ),
        ];
        for (id, got) in outside {
            let e = got.unwrap_err();
            assert!(
                e.contains(&format!("SLURM_ARRAY_TASK_ID={id} is outside 1-3")) && e.contains("--array=1-3"),
                "{e}"
            );
        }
        // An array larger than N, or a variable that is not a number, is said.
        let big = parse_shard_with("auto/2", &env(&[("JOB_COMPLETION_INDEX", "5")])).unwrap_err();
        assert!(big.contains("shard 6 of 2"), "{big}");
        assert!(parse_shard_with("auto/2", &env(&[("SLURM_ARRAY_TASK_ID", "x")])).is_err());
    }
}
