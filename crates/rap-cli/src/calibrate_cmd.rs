//! `rap calibrate`: scores labelled tasks' options with the configured model, turns the
//! scores into a conformal threshold (KnowNo, IntroPlan) and writes the calibration file
//! that `--clarify calibrated` reads; with `--test`, measures it on other tasks.

use crate::Fail;
use crate::model_args::ModelArgs;
use clap::Args;
use rap_core::Model;
use rap_core::clarify::{self, Calibration, Method};
use rap_eval::calibration::{self, CalibTask};
use serde_json::json;
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `rap calibrate`.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// Labelled tasks: an IntroPlan / KnowNo mobile-manipulation file, an AmbiK CSV
    /// (`*.csv`), or scenario TOML files with `[[intents]]` (a file or a folder of them).
    #[arg(value_name = "TASKS")]
    pub file: PathBuf,
    /// The calibration tasks by position, `A..B` (from A up to, not including, B);
    /// default: all.
    #[arg(long, value_name = "A..B", value_parser = parse_range)]
    pub tasks: Option<(usize, usize)>,
    /// Also measure the calibration on these tasks (`C..D`): coverage with its interval,
    /// help rate, mean set size and IntroPlan's success, over-ask and over-step rates.
    #[arg(long, value_name = "C..D", value_parser = parse_range)]
    pub test: Option<(usize, usize)>,
    /// The error level ε: the sets hold the intent with probability at least 1 − ε.
    #[arg(long, default_value_t = 0.15, value_parser = parse_epsilon)]
    pub epsilon: f64,
    /// Where to write the calibration.
    #[arg(short, long, default_value = "calibration.json", value_name = "FILE")]
    pub output: PathBuf,
    /// Print one JSON object (`{"calibration", "test"}`) on standard output.
    #[arg(long)]
    pub json: bool,
    /// Score by the share of K sampled answers instead of the first token's
    /// log-probabilities (for backends that give none, such as Anthropic's).
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u32).range(1..))]
    pub samples: Option<u32>,
    /// Tasks scored at once.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..))]
    pub concurrency: u32,
    /// The model and how to reach it.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// `A..B` with A < B.
fn parse_range(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("'{s}' is not a range: write A..B, e.g. 0..200");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let (a, b): (usize, usize) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if a >= b {
        return Err(format!("'{s}' holds no task: the end must be after the start"));
    }
    Ok((a, b))
}

fn parse_epsilon(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(e) if e > 0.0 && e < 1.0 => Ok(e),
        _ => Err(format!(
            "'{s}' is no error level: give a number between 0 and 1, e.g. 0.15"
        )),
    }
}

/// `--clarify` and `--calibration`, shared by `rap plan`, `rap run`, `rap serve` and
/// `rap ros`.
#[derive(Debug, Clone, Args)]
pub struct ClarifyArgs {
    /// When to ask before the first plan: `off` (the model's own judgement, in the loop)
    /// or `calibrated` (score the scene's options and ask only when the calibrated set
    /// holds more than one; needs --calibration and a --scene that lists the objects).
    #[arg(long, default_value = "off", value_parser = ["off", "calibrated"])]
    pub clarify: String,
    /// The calibration file `rap calibrate` wrote (for this model, backend and prompt).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
}

impl ClarifyArgs {
    /// The calibration, read and checked against the model, when clarifying is on.
    pub fn load(&self, model: &dyn Model, args: &ModelArgs) -> Result<Option<Calibration>, Fail> {
        if self.clarify != "calibrated" {
            if self.calibration.is_some() {
                return Err(Fail(2, "--calibration is used with --clarify calibrated.".into()));
            }
            return Ok(None);
        }
        let Some(path) = &self.calibration else {
            return Err(Fail(
                2,
                "--clarify calibrated needs --calibration FILE (made by `rap calibrate`).".into(),
            ));
        };
        let text = std::fs::read_to_string(path).map_err(|e| {
            Fail(
                2,
                format!("The calibration {} cannot be read: {e}.", path.display()),
            )
        })?;
        let cal: Calibration = serde_json::from_str(&text)
            .map_err(|e| Fail(2, format!("{} is not a calibration file: {e}.", path.display())))?;
        let temperature = Method::parse(&cal.method)
            .ok_or_else(|| {
                Fail(
                    2,
                    format!(
                        "{} names an unknown scoring method {:?}.",
                        path.display(),
                        cal.method
                    ),
                )
            })?
            .temperature(args.temperature);
        cal.check(&model_identity(model), &backend_name(args), temperature)
            .map_err(|why| {
                Fail(
                    2,
                    format!("The calibration {} cannot be used: {why}.", path.display()),
                )
            })?;
        Ok(Some(cal))
    }
}

/// What the calibrated options leave for a command in a scene (the model scores them);
/// a scene without objects is bad input, a model that cannot score a failure.
pub async fn clarified(
    cal: &Calibration,
    model: &dyn Model,
    scene: Option<&str>,
    command: &str,
) -> Result<clarify::Clarified, Fail> {
    clarify::clarify_for(cal, model, scene, command).await.map_err(|e| match e {
        clarify::ClarifyError::NoScene => Fail(
            2,
            "--clarify calibrated needs a --scene that lists the objects (\"a Coke, a Sprite and an apple\"): the options come from it.".into(),
        ),
        clarify::ClarifyError::Propose(why) => {
            Fail(1, format!("The model could not propose what the command may mean: {why}."))
        }
        clarify::ClarifyError::Score(why) => Fail(1, format!("The options could not be scored: {why}.")),
    })
}

/// The model a calibration is for: the name the backend reports (between quotes in its
/// description), not where it is served.
pub fn model_identity(model: &dyn Model) -> String {
    let d = model.describe();
    d.split('\'').nth(1).map_or(d.clone(), str::to_string)
}

/// The backend's name in a calibration file.
pub fn backend_name(args: &ModelArgs) -> String {
    format!("{:?}", args.kind()).to_lowercase()
}

/// Scores tasks, `concurrency` at a time, in their order.
async fn score_all(
    model: Arc<dyn Model>,
    tasks: &[CalibTask],
    method: Method,
    temperature: f32,
    concurrency: usize,
) -> Result<Vec<Vec<f64>>, Fail> {
    let limit = Arc::new(tokio::sync::Semaphore::new(concurrency));
    let mut set = tokio::task::JoinSet::new();
    for (i, t) in tasks.iter().cloned().enumerate() {
        let (model, limit) = (model.clone(), limit.clone());
        set.spawn(async move {
            let _permit = limit.acquire_owned().await;
            let scores = clarify::score(
                model.as_ref(),
                &t.scene,
                &t.command,
                &t.options,
                method,
                temperature,
            )
            .await;
            (
                i,
                scores.map_err(|why| format!("task {} ({:?}): {why}", t.id, t.command)),
            )
        });
    }
    let bar = indicatif::ProgressBar::new(tasks.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} tasks scored [{elapsed_precise}, ETA {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut out = vec![Vec::new(); tasks.len()];
    while let Some(done) = set.join_next().await {
        let (i, scores) = done.map_err(|e| Fail(1, format!("a scoring task failed: {e}.")))?;
        out[i] = scores.map_err(|why| Fail(1, format!("The options could not be scored: {why}.")))?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// The labelled tasks of a file or a folder, by what it is.
fn read_tasks(path: &std::path::Path) -> Result<Vec<CalibTask>, Fail> {
    let bad = |e: String| Fail(2, format!("{}: {e}", path.display()));
    let read = |p: &std::path::Path| {
        std::fs::read_to_string(p)
            .map_err(|e| Fail(2, format!("The tasks file {} cannot be read: {e}.", p.display())))
    };
    let scenario = |p: &std::path::Path| -> Result<Option<CalibTask>, Fail> {
        let s = rap_eval::Scenario::from_toml(&read(p)?)
            .map_err(|e| Fail(2, format!("{}: {e}.", p.display())))?;
        Ok(calibration::scenario_task(&s))
    };
    let ext = |p: &std::path::Path| {
        p.extension()
            .and_then(|x| x.to_str())
            .unwrap_or_default()
            .to_lowercase()
    };
    let tasks = if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| bad(format!("cannot be read: {e}.")))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| ext(p) == "toml" && p.file_name().is_some_and(|n| n != "household.toml"))
            .collect();
        files.sort();
        let mut out = Vec::new();
        for f in files {
            out.extend(scenario(&f)?);
        }
        out
    } else {
        match ext(path).as_str() {
            "csv" => rap_eval::tasks::ambik_calibration(&read(path)?).map_err(|e| bad(format!("{e}.")))?,
            "toml" => scenario(path)?.into_iter().collect(),
            _ => rap_eval::tasks::parse_labelled(&read(path)?)
                .iter()
                .map(|l| l.task())
                .collect(),
        }
    };
    if tasks.is_empty() {
        return Err(bad(
            "holds no labelled tasks (IntroPlan blocks with Task: and User intent lines, AmbiK rows with options, or scenarios with [[intents]])."
                .into(),
        ));
    }
    Ok(tasks)
}

fn slice<'a>(
    all: &'a [CalibTask],
    range: Option<(usize, usize)>,
    what: &str,
) -> Result<&'a [CalibTask], Fail> {
    let (a, b) = range.unwrap_or((0, all.len()));
    if b > all.len() {
        return Err(Fail(
            2,
            format!("{what} {a}..{b} go past the file's {} tasks.", all.len()),
        ));
    }
    Ok(&all[a..b])
}

/// Runs `rap calibrate`.
pub async fn calibrate(args: CalibrateArgs) -> Result<i32, Fail> {
    let all = read_tasks(&args.file)?;
    let calib = slice(&all, args.tasks, "The calibration tasks")?;
    let test = args
        .test
        .map(|r| slice(&all, Some(r), "The test tasks"))
        .transpose()?;
    let model: Arc<dyn Model> = Arc::from(args.model.build().await?);
    let method = args.samples.map_or(Method::Logprobs, Method::Samples);
    let temperature = method.temperature(args.model.temperature);
    eprintln!(
        "Scoring {} calibration task(s) with {} ({}).",
        calib.len(),
        model.describe(),
        method.name()
    );
    let scores = score_all(
        model.clone(),
        calib,
        method,
        temperature,
        args.concurrency as usize,
    )
    .await?;
    let nonconformity: Vec<f64> = calib
        .iter()
        .zip(&scores)
        .map(|(t, s)| 1.0 - t.truth.iter().map(|i| s[*i]).fold(0.0, f64::max))
        .collect();
    let qhat = clarify::quantile(&nonconformity, args.epsilon);
    let (a, b) = args.tasks.unwrap_or((0, all.len()));
    let calibration = Calibration {
        format: clarify::FORMAT.into(),
        model: model_identity(model.as_ref()),
        backend: backend_name(&args.model),
        prompt_hash: clarify::prompt_hash(),
        method: method.name(),
        temperature,
        epsilon: args.epsilon,
        qhat,
        n: calib.len(),
        options: if calib.iter().all(|t| t.options.choices.is_empty()) {
            "scene".into()
        } else {
            "written".into()
        },
        tasks: format!("{} {a}..{b}", args.file.display()),
        made: rap_memory::time_text(rap_memory::now_ms()),
    };
    let text = serde_json::to_string_pretty(&calibration).unwrap_or_default();
    std::fs::write(&args.output, text + "\n").map_err(|e| {
        Fail(
            1,
            format!(
                "The calibration {} cannot be written: {e}.",
                args.output.display()
            ),
        )
    })?;
    eprintln!("Wrote {}.", args.output.display());
    let mut out = json!({ "calibration": calibration });
    if !args.json {
        outln!(
            "Calibrated on {} tasks at ε = {}: q̂ = {:.4} (an option is in the set when its score is at least {:.4}).",
            calibration.n,
            args.epsilon,
            qhat,
            1.0 - qhat
        );
    }
    if let Some(test) = test {
        eprintln!("Scoring {} test task(s).", test.len());
        let scores = score_all(model, test, method, temperature, args.concurrency as usize).await?;
        let judged: Vec<calibration::Judged> = test
            .iter()
            .zip(&scores)
            .map(|(t, s)| calibration::judge(s, &t.truth, qhat, t.ambiguous))
            .collect();
        let f = calibration::figures(&judged);
        if !args.json {
            outln!(
                "Test on {} tasks: coverage {:.3} (95 % {:.3} to {:.3}; promised at least {:.3}), help rate {:.3}, mean set size {:.2}, success rate {:.3}, over-ask rate {:.3}, over-step rate {:.3}.",
                f.n,
                f.coverage,
                f.coverage_interval.0,
                f.coverage_interval.1,
                1.0 - args.epsilon,
                f.help_rate,
                f.mean_set_size,
                f.success_rate,
                f.over_ask_rate,
                f.over_step_rate
            );
        }
        out["test"] = serde_json::to_value(&f).unwrap_or_default();
    }
    if args.json {
        outln!("{out}");
    }
    Ok(0)
}
