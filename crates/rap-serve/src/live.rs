//! The sessions a server holds. Each is a task that drives the core's session with the
//! model and a person who answers over HTTP; its log on disk is the source of truth
//! (events are written there first, then broadcast to whoever watches), so that a
//! restarted server lists every session and resumes those that were not over.

use rap_core::memory::Memory;
use rap_core::reply::question_index;
use rap_core::{
    Ask, BoxFuture, ChatRequest, ChatResponse, Event, FinishReason, Model, ModelError, Outcome, Person, Plan,
    Question, Review, ReviewError, Session, SessionConfig, TextSink, diff_plans, drive,
};
use rap_log::{SessionLog, read_log};
use rap_memory::Keeper;
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::task::AbortHandle;

/// What a session's watchers get: its logged events (numbered as the lines of its log)
/// and the pieces of the model's reply as it is written.
#[derive(Debug, Clone)]
pub enum Msg {
    /// An event, exactly as its log line.
    Event {
        /// Its number: its line in the log, from 1.
        seq: u64,
        /// Its `type`.
        kind: &'static str,
        /// The log line.
        line: Arc<str>,
    },
    /// A piece of the reply being written.
    Delta {
        /// The text.
        text: Arc<str>,
    },
    /// The session's task ended: no more events until it is resumed.
    Closed,
}

/// What a new watcher of a session gets.
pub struct Subscription {
    /// The log's event lines with their types, as on disk.
    pub lines: Vec<(String, String)>,
    /// What comes after them.
    pub rx: broadcast::Receiver<Msg>,
    /// Whether more can come (the session has a task).
    pub alive: bool,
}

/// Where a session stands, as the API reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum State {
    /// The model is at work.
    Running,
    /// Waiting for the person's answers.
    Waiting,
    /// Over, with a final plan.
    Finished,
    /// Over without one: it failed.
    Failed,
    /// Over without one: stopped (`DELETE`, or the server's Ctrl-C before a restart
    /// could resume it).
    Stopped,
}

/// What the API shows of a session, kept up to date from its events.
#[derive(Debug, Clone)]
struct View {
    command: String,
    profile: String,
    state: State,
    plans: Vec<Plan>,
    analysis: String,
    waiting: Vec<Question>,
    /// The answers given so far to the waiting questions (`Some(None)`: left to the
    /// robot), kept until every one has one.
    given: Vec<Option<Option<String>>>,
    answered: Vec<Value>,
    outcome: Option<Outcome>,
    log_error: Option<String>,
    /// When the session began to wait for answers.
    waiting_since: Option<Instant>,
    /// Whether it waited so long that its task was ended (`--idle-timeout`); answering
    /// it resumes it from its log.
    parked: bool,
}

impl View {
    fn new() -> View {
        View {
            command: String::new(),
            profile: String::new(),
            state: State::Running,
            plans: Vec::new(),
            analysis: String::new(),
            waiting: Vec::new(),
            given: Vec::new(),
            answered: Vec::new(),
            outcome: None,
            log_error: None,
            waiting_since: None,
            parked: false,
        }
    }

    fn apply(&mut self, event: &Event) {
        match event {
            Event::Started { command, profile, .. } => {
                self.command = command.clone();
                self.profile = profile.clone();
            }
            Event::Request { .. } | Event::Judging { .. } => self.state = State::Running,
            Event::Plan { plan, analysis, .. } => {
                self.plans.push(plan.clone());
                self.analysis = analysis.clone();
            }
            Event::Asked { questions, .. } => {
                self.waiting = questions.clone();
                self.given = vec![None; questions.len()];
                self.state = State::Waiting;
                self.waiting_since = Some(Instant::now());
            }
            Event::Recalled { round, answers } => {
                for r in answers {
                    self.answered.push(json!({
                        "round": round, "question": r.question, "answer": r.answer,
                        "remembered": true, "memory": r.memory,
                    }));
                }
            }
            Event::Answered { round, answers } => {
                for (q, qa) in self.waiting.iter().zip(answers) {
                    self.answered.push(json!({
                        "round": round, "id": q.id, "question": qa.question, "answer": qa.answer,
                    }));
                }
                self.waiting.clear();
                self.given.clear();
                self.state = State::Running;
            }
            Event::Reviewed { decision, .. } => {
                if *decision == rap_core::ReviewDecision::Rejected {
                    self.outcome = None;
                    self.state = State::Running;
                }
            }
            // A run that failed goes back to the model (a `finished` follows otherwise).
            Event::Executed { .. } => {
                self.outcome = None;
                self.state = State::Running;
            }
            Event::Finished { outcome } => {
                self.waiting.clear();
                self.given.clear();
                self.state = if outcome.final_plan.is_some() {
                    State::Finished
                } else if outcome.finished == rap_core::FinishReason::Interrupted {
                    State::Stopped
                } else {
                    State::Failed
                };
                if let Some(plan) = &outcome.final_plan
                    && self.plans.last() != Some(plan)
                {
                    self.plans.push(plan.clone());
                }
                self.outcome = Some((**outcome).clone());
            }
            Event::Reply { .. } | Event::Repair { .. } | Event::Skipped { .. } | Event::Unstated { .. } => {}
        }
    }
}

/// The answers handed to a waiting session, and where its task waits for them.
#[derive(Default)]
struct Control {
    answer: Option<oneshot::Sender<Vec<Option<String>>>>,
    /// Answers that came before the task asked for them (between the `asked` event and
    /// the person being called).
    early: Option<Vec<Option<String>>>,
    review: Option<mpsc::Sender<ReviewMsg>>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<AbortHandle>,
}

type ReviewMsg = (Review, oneshot::Sender<Result<(), ReviewError>>);

struct Inner {
    log: SessionLog,
    seq: u64,
    view: View,
    control: Control,
}

/// One session of the server.
pub struct Live {
    /// The session's id (its log's name).
    pub id: String,
    path: PathBuf,
    inner: Mutex<Inner>,
    tx: broadcast::Sender<Msg>,
    /// The server's count of sessions the model works on (running), kept by `record`
    /// and `answer`: a session that waits for answers costs no model time.
    active: Arc<AtomicUsize>,
    /// Where what the person says is kept, when the memory is on.
    memory: Option<(MemoryOptions, Mutex<Keeper>)>,
}

/// Why an API call on a session was refused, with the status it maps to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// 404.
    NotFound(String),
    /// 409: not in the state the call needs.
    Conflict(String),
    /// 422: the request names what is not there or says what cannot be.
    Invalid(String),
    /// 429: too many sessions at once.
    Busy(String),
    /// 500: the disk failed.
    Internal(String),
}

impl Live {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic elsewhere while holding the lock leaves a view that is still whole.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn new(
        log: SessionLog,
        seq: u64,
        view: View,
        active: Arc<AtomicUsize>,
        memory: Option<(MemoryOptions, Keeper)>,
    ) -> Arc<Live> {
        let (tx, _) = broadcast::channel(1024);
        if under_way(view.state) {
            active.fetch_add(1, Ordering::Relaxed);
        }
        Arc::new(Live {
            active,
            memory: memory.map(|(o, k)| (o, Mutex::new(k))),
            id: log.id(),
            path: log.path().to_path_buf(),
            inner: Mutex::new(Inner {
                log,
                seq,
                view,
                control: Control::default(),
            }),
            tx,
        })
    }

    /// Writes an event to the log, updates the view and tells the watchers.
    fn record(&self, event: &Event) {
        let mut inner = self.lock();
        let line = inner.log.write(event);
        if let Some(e) = inner.log.error() {
            inner.view.log_error = Some(e.to_string());
        }
        inner.seq += 1;
        let before = under_way(inner.view.state);
        inner.view.apply(event);
        match (before, under_way(inner.view.state)) {
            (true, false) => {
                self.active.fetch_sub(1, Ordering::Relaxed);
            }
            (false, true) => {
                self.active.fetch_add(1, Ordering::Relaxed);
            }
            _ => {}
        }
        let _ = self.tx.send(Msg::Event {
            seq: inner.seq,
            kind: event.kind(),
            line: line.into(),
        });
        drop(inner);
        // Kept after the log: the log is the truth, the memory learns from it.
        if let Some((options, keeper)) = &self.memory {
            let mut keeper = keeper.lock().unwrap_or_else(|e| e.into_inner());
            if let Err(e) = options.observe(&mut keeper, event) {
                self.lock().view.log_error = Some(format!("the household memory was not written: {e}"));
            }
        }
    }

    fn delta(&self, text: &str) {
        let _ = self.tx.send(Msg::Delta { text: text.into() });
    }

    /// The log's lines as they are on disk and a receiver of what comes after them, taken
    /// together so that nothing falls between.
    pub fn subscribe(&self) -> Result<Subscription, Refusal> {
        let inner = self.lock();
        let lines = rap_log::read_lines(&self.path).map_err(Refusal::Internal)?;
        Ok(Subscription {
            lines,
            rx: self.tx.subscribe(),
            alive: inner.control.task.is_some(),
        })
    }

    /// Whether the final plan was approved or edited by the person.
    pub fn approved(&self) -> bool {
        self.lock().view.outcome.as_ref().is_some_and(Outcome::approved)
    }

    /// The session log as it is on disk.
    pub fn log_text(&self) -> Result<String, String> {
        rap_log::read_text(&self.path)
    }

    /// The session as the API shows it.
    pub fn view(&self) -> Value {
        let inner = self.lock();
        let v = &inner.view;
        let plan = v.plans.last();
        let marks = |before: Option<&Plan>, after: Option<&Plan>| -> Value {
            match (before, after) {
                (Some(b), Some(a)) => json!(diff_plans(b, a).after),
                _ => Value::Null,
            }
        };
        let n = v.plans.len();
        json!({
            "id": self.id,
            "command": v.command,
            "profile": v.profile,
            "state": v.state,
            "round": n,
            "plan": plan,
            // Against the previous round's plan: what the last answers changed.
            "plan_marks": marks(n.checked_sub(2).and_then(|i| v.plans.get(i)), plan),
            "initial_plan": v.plans.first(),
            // The final plan against the first, as the paper's figures show them.
            "final_marks": v.outcome.as_ref().and_then(|o| o.final_plan.as_ref())
                .map(|f| marks(v.plans.first(), Some(f))).unwrap_or(Value::Null),
            "analysis": v.analysis,
            "questions": v.waiting.iter().zip(v.given.iter().chain(std::iter::repeat(&None))).map(|(q, given)| {
                let mut item = json!({
                    "id": q.id, "text": q.text, "importance": q.importance, "reason": q.reason,
                    "answered": given.is_some(),
                });
                if let Some(answer) = given {
                    item["answer"] = json!(answer);
                }
                item
            }).collect::<Vec<_>>(),
            "answered": v.answered,
            "parked": v.parked,
            "household": self.memory.as_ref().map(|_| self.household()),
            "outcome": v.outcome,
            "events": inner.seq,
            "log_error": v.log_error,
        })
    }

    /// Takes the person's answers to waiting questions: `(question_id, answer)`, `None`
    /// (or a blank answer) to leave one to the robot. The session goes on once every
    /// question has an answer; until then the answers are kept and the session waits for
    /// the rest, unless `decline_rest` leaves them to the robot.
    pub fn answer(&self, answers: &[(String, Option<String>)], decline_rest: bool) -> Result<(), Refusal> {
        let mut inner = self.lock();
        if inner.view.state != State::Waiting || (inner.control.task.is_none() && !inner.view.parked) {
            return Err(Refusal::Conflict(format!(
                "The session is not waiting for answers (it is {}).",
                state_name(inner.view.state)
            )));
        }
        if answers.is_empty() && !decline_rest {
            return Err(Refusal::Invalid(
                "No answers: give some (question_id, answer), or send \"decline_rest\": true to leave every question to the robot.".into(),
            ));
        }
        let mut given = inner.view.given.clone();
        given.resize(inner.view.waiting.len(), None);
        let mut seen = Vec::new();
        for (id, answer) in answers {
            let i = question_index(&inner.view.waiting, id).map_err(Refusal::Invalid)?;
            if seen.contains(&i) {
                return Err(Refusal::Invalid(format!(
                    "The question {id:?} is answered twice."
                )));
            }
            seen.push(i);
            given[i] = Some(answer.clone().filter(|a| !a.trim().is_empty()));
        }
        if !decline_rest && given.iter().any(Option::is_none) {
            // Kept: the rest may come in a later request.
            inner.view.given = given;
            return Ok(());
        }
        let ordered: Vec<Option<String>> = given.into_iter().map(Option::flatten).collect();
        match inner.control.answer.take() {
            Some(tx) => {
                let _ = tx.send(ordered);
            }
            None => inner.control.early = Some(ordered),
        }
        // Shown at once; the `answered` event follows. The model works on it again: it
        // counts against the limit (an answered session is never refused).
        inner.view.state = State::Running;
        inner.view.waiting_since = None;
        self.active.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// Passes the person's review to the session and waits for it to be taken.
    pub async fn review(&self, review: Review) -> Result<(), Refusal> {
        let sender = {
            let inner = self.lock();
            if inner.view.state != State::Finished {
                return Err(Refusal::Conflict(format!(
                    "There is no final plan to review (the session is {}).",
                    state_name(inner.view.state)
                )));
            }
            inner.control.review.clone()
        };
        let Some(sender) = sender else {
            return Err(Refusal::Conflict("The plan was already reviewed.".into()));
        };
        let (tx, rx) = oneshot::channel();
        sender
            .send((review, tx))
            .await
            .map_err(|_| Refusal::Conflict("The plan was already reviewed.".into()))?;
        match rx.await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e @ (ReviewError::NoReason | ReviewError::EmptyPlan))) => {
                Err(Refusal::Invalid(capital(&e)))
            }
            Ok(Err(e)) => Err(Refusal::Conflict(capital(&e))),
            Err(_) => Err(Refusal::Conflict(
                "The session stopped before the review was taken.".into(),
            )),
        }
    }

    /// Stops a session that is running or waiting; returns once it has stopped.
    pub async fn stop(&self) -> Result<(), Refusal> {
        let mut rx = self.tx.subscribe();
        {
            let mut inner = self.lock();
            let over = matches!(inner.view.state, State::Finished | State::Failed | State::Stopped);
            match inner.control.stop.take() {
                Some(stop) if !over => {
                    let _ = stop.send(());
                }
                other => {
                    inner.control.stop = other;
                    return Err(Refusal::Conflict(format!(
                        "The session is already over (it is {}).",
                        state_name(inner.view.state)
                    )));
                }
            }
        }
        loop {
            match rx.recv().await {
                Ok(Msg::Closed) | Err(broadcast::error::RecvError::Closed) => return Ok(()),
                _ => {}
            }
        }
    }

    /// The household the session keeps what it learns in.
    pub fn household(&self) -> String {
        self.memory
            .as_ref()
            .map(|(_, k)| {
                k.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .household()
                    .to_string()
            })
            .unwrap_or_default()
    }

    /// Whether it waits for answers longer than `limit` with a task: then it is parked.
    fn idle_for(&self, limit: Duration) -> bool {
        let inner = self.lock();
        inner.view.state == State::Waiting
            && inner.control.task.is_some()
            && inner.view.waiting_since.is_some_and(|t| t.elapsed() >= limit)
    }

    /// Ends the task of a session that waits (its log stays; answering resumes it).
    fn park(&self) {
        let task = {
            let mut inner = self.lock();
            inner.view.parked = true;
            inner.control.task.take()
        };
        if let Some(task) = task {
            task.abort();
            self.closed();
        }
    }

    /// Whether it is parked.
    pub fn parked(&self) -> bool {
        self.lock().view.parked
    }

    fn closed(&self) {
        let mut inner = self.lock();
        inner.control = Control::default();
        let _ = self.tx.send(Msg::Closed);
    }
}

/// Whether a session in this state counts against `--max-sessions`: only one the model
/// works on; one that waits for answers or a review does not.
fn under_way(s: State) -> bool {
    matches!(s, State::Running)
}

fn capital(e: &ReviewError) -> String {
    let s = e.to_string();
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect::<String>() + ".")
        .unwrap_or_default()
}

fn state_name(s: State) -> &'static str {
    match s {
        State::Running => "running",
        State::Waiting => "waiting",
        State::Finished => "finished",
        State::Failed => "failed",
        State::Stopped => "stopped",
    }
}

/// A new session as an API client asks for it.
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NewSession {
    /// The command for the robot (left out with `virtualhome`: the task's name).
    #[serde(default)]
    pub command: String,
    /// What the robot knows is there; default: the server's scene.
    #[serde(default)]
    pub scene: Option<String>,
    /// `paper` or `compact`; default: the server's.
    #[serde(default)]
    pub strategy: Option<String>,
    /// Most plans; default: the server's.
    #[serde(default)]
    pub max_rounds: Option<u32>,
    /// Most questions; default: the server's.
    #[serde(default)]
    pub max_questions: Option<u32>,
    /// The household whose memory the session uses and adds to; default: the server's.
    #[serde(default)]
    pub household: Option<String>,
    /// A VirtualHome task to plan in (a server started with `--virtualhome`): its objects
    /// are the scene, its robot the executor's humanoid, its name the command unless one
    /// is given; the approved plan runs there and a failure goes back to the model.
    #[serde(default)]
    pub virtualhome: Option<String>,
}

/// The household memory a server's sessions share (the same as `rap ros`'s).
pub use rap_memory::Shared as MemoryOptions;

/// The longest command a request may carry; commands are a sentence or two.
const MAX_COMMAND: usize = 2_000;

/// Every session of one server.
pub struct Sessions {
    model: Arc<dyn Model>,
    template: SessionConfig,
    dir: PathBuf,
    max_active: usize,
    active: Arc<AtomicUsize>,
    map: Mutex<BTreeMap<String, Arc<Live>>>,
    memory: Option<MemoryOptions>,
    calibration: Option<rap_core::clarify::Calibration>,
    simulator: Option<crate::world::SharedSimulator>,
}

impl Sessions {
    /// The sessions in `dir`: each log there is listed, and the sessions that were not
    /// over are resumed (replayed from their logs; one that no longer replays, because
    /// the settings changed, is marked failed, saying why).
    pub fn load(
        model: Arc<dyn Model>,
        template: SessionConfig,
        dir: &Path,
        max_active: usize,
        memory: Option<MemoryOptions>,
        calibration: Option<rap_core::clarify::Calibration>,
        simulator: Option<crate::world::SharedSimulator>,
    ) -> Result<Arc<Self>, String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("The sessions folder {} cannot be created: {e}.", dir.display()))?;
        let sessions = Arc::new(Sessions {
            template: SessionConfig {
                json_schema: model.supports_json_schema(),
                ..template
            },
            model,
            dir: dir.to_path_buf(),
            max_active: max_active.max(1),
            active: Arc::new(AtomicUsize::new(0)),
            map: Mutex::new(BTreeMap::new()),
            memory,
            calibration,
            simulator,
        });
        let entries = std::fs::read_dir(dir)
            .map_err(|e| format!("The sessions folder {} cannot be read: {e}.", dir.display()))?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
            .collect();
        paths.sort();
        for path in paths {
            let Ok(contents) = read_log(&path) else { continue };
            if !matches!(contents.events.first(), Some(Event::Started { .. })) {
                continue;
            }
            let Ok(log) = SessionLog::append(&path) else {
                continue;
            };
            let mut view = View::new();
            for e in &contents.events {
                view.apply(e);
            }
            let keeper = sessions.keeper_of(&log, &contents.events);
            let live = Live::new(
                log,
                contents.lines.len() as u64,
                view,
                sessions.active.clone(),
                keeper,
            );
            sessions.lock().insert(live.id.clone(), live.clone());
            // Running and waiting sessions go on; a finished one is resumed only when a
            // review comes (`ready_for_review`), a failed one is over.
            let state = live.lock().view.state;
            if matches!(state, State::Running | State::Waiting)
                && let Err(why) = sessions.resume(&live, &contents.events)
            {
                let (session, _) = Session::new(sessions.config(&contents.events[0]));
                let why = format!("it cannot be resumed: {why}");
                live.record(&Event::Finished {
                    outcome: Box::new(session.snapshot(FinishReason::Failed, Some(why))),
                });
            }
        }
        Ok(sessions)
    }

    fn lock(&self) -> MutexGuard<'_, BTreeMap<String, Arc<Live>>> {
        self.map.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The memory a logged session keeps what it learns in: the household its `started`
    /// event names, read up to where the log ends.
    fn keeper_of(&self, log: &SessionLog, events: &[Event]) -> Option<(MemoryOptions, Keeper)> {
        let options = self.memory.clone()?;
        let Some(Event::Started { memory, .. }) = events.first() else {
            return None;
        };
        let household = memory.household.clone()?;
        let mut keeper = Keeper::new(&household, &log.id());
        keeper.prime(events);
        Some((options, keeper))
    }

    /// The household memory, when it is on.
    pub fn memory(&self) -> Option<&MemoryOptions> {
        self.memory.as_ref()
    }

    /// Parks every session that has waited for answers longer than `limit`.
    pub fn park_idle(&self, limit: Duration) {
        for live in self.list() {
            if live.idle_for(limit) {
                live.park();
            }
        }
    }

    /// Resumes a parked session from its log (before its answers are taken or it is
    /// stopped); nothing for one that is not parked.
    pub fn wake(self: &Arc<Self>, live: &Arc<Live>) -> Result<(), Refusal> {
        if !live.parked() {
            return Ok(());
        }
        let contents = read_log(&live.path).map_err(Refusal::Internal)?;
        self.resume(live, &contents.events)
            .map_err(|why| Refusal::Conflict(format!("The session cannot be resumed: {why}.")))?;
        live.lock().view.parked = false;
        Ok(())
    }

    /// The model's description, as the page shows it.
    pub fn model_name(&self) -> String {
        self.model.describe()
    }

    /// Whether sessions may name a VirtualHome task (the server runs a simulator).
    pub fn simulated(&self) -> bool {
        self.simulator.is_some()
    }

    /// What every session starts from (the command aside).
    pub fn template(&self) -> &SessionConfig {
        &self.template
    }

    /// The session with this id.
    pub fn get(&self, id: &str) -> Option<Arc<Live>> {
        self.lock().get(id).cloned()
    }

    /// Every session, the newest first.
    pub fn list(&self) -> Vec<Arc<Live>> {
        self.lock().values().rev().cloned().collect()
    }

    /// The configuration a session of this server starts from, given its `started` event.
    fn config(&self, started: &Event) -> SessionConfig {
        let mut cfg = self.template.clone();
        if let Event::Started {
            command,
            strategy,
            scene,
            budget,
            world,
            ..
        } = started
        {
            cfg.command = command.clone();
            cfg.strategy = *strategy;
            cfg.scene = scene.clone();
            cfg.budget = *budget;
            if let Some(task) = world {
                crate::world::resume(&mut cfg, self.simulator.as_ref(), task);
            }
        }
        cfg
    }

    /// Starts a session; it runs at once.
    pub fn start(self: &Arc<Self>, mut req: NewSession) -> Result<Arc<Live>, Refusal> {
        // A task's command is its name unless one is given.
        let world = match req.virtualhome.as_deref().map(str::trim) {
            Some(task) => {
                let setting = crate::world::setting(self.simulator.as_ref(), task).map_err(|e| {
                    if e.bad_input {
                        Refusal::Invalid(e.message)
                    } else {
                        Refusal::Internal(e.message)
                    }
                })?;
                Some((task.to_string(), setting))
            }
            None => None,
        };
        if let Some((_, setting)) = &world
            && req.command.trim().is_empty()
        {
            req.command = setting.command.clone();
        }
        let command = req.command.trim();
        if command.is_empty() {
            return Err(Refusal::Invalid(
                "The command is empty: say what the robot should do, e.g. \"Make scrambled egg.\".".into(),
            ));
        }
        if command.chars().count() > MAX_COMMAND {
            return Err(Refusal::Invalid(format!(
                "The command is longer than {MAX_COMMAND} characters."
            )));
        }
        let s = &self.template;
        let strategy = match req.strategy.as_deref() {
            None => s.strategy,
            Some(name) => name
                .parse()
                .map_err(|_| Refusal::Invalid(format!("Unknown strategy {name:?}: use paper or compact.")))?,
        };
        let household = match (&self.memory, req.household.as_deref().map(str::trim)) {
            (None, Some(_)) => {
                return Err(Refusal::Invalid(
                    "This server keeps no household memory (it runs with --memory off): leave out \"household\".".into(),
                ));
            }
            (None, None) => None,
            (Some(m), h) => Some(
                rap_memory::household_name(h.unwrap_or(&m.household))
                    .map_err(|e| Refusal::Invalid(format!("{e}.")))?,
            ),
        };
        let mut budget = s.budget;
        if let Some(r) = req.max_rounds {
            if r == 0 {
                return Err(Refusal::Invalid("max_rounds must be at least 1.".into()));
            }
            budget.max_rounds = r.min(50);
        }
        if let Some(q) = req.max_questions {
            budget.max_questions = Some(q);
        }
        // The check and the new session under one lock: two requests at once cannot both
        // take the last place.
        let mut map = self.lock();
        let active = self.active.load(Ordering::Relaxed);
        if active >= self.max_active {
            return Err(Refusal::Busy(format!(
                "{active} sessions are under way, as many as this server takes (--max-sessions); finish or stop one first."
            )));
        }
        let memory = match (&self.memory, &household) {
            (Some(m), Some(h)) => m.memory(h).map_err(Refusal::Internal)?,
            _ => Memory::default(),
        };
        let (world, profile, scene) = match world {
            Some((task, setting)) => (Some(task), setting.profile, Some(setting.scene)),
            None => (None, s.profile.clone(), s.scene.clone()),
        };
        let cfg = SessionConfig {
            memory,
            world,
            profile,
            command: command.to_string(),
            strategy,
            scene: req.scene.filter(|t| !t.trim().is_empty()).or(scene),
            budget,
            ..s.clone()
        };
        let log = SessionLog::create(&self.dir).map_err(Refusal::Internal)?;
        let keeper = match (&self.memory, household) {
            (Some(m), Some(h)) => Some((m.clone(), Keeper::new(&h, &log.id()))),
            _ => None,
        };
        let live = Live::new(log, 0, View::new(), self.active.clone(), keeper);
        map.insert(live.id.clone(), live.clone());
        drop(map);
        let Some(cal) = self.calibration.clone() else {
            let (session, started) = Session::new(cfg);
            self.spawn(&live, session, started);
            return Ok(live);
        };
        // The options are scored first (a model call), then the session starts from
        // what they leave; a failure to score ends it, saying why.
        let (this, l) = (self.clone(), live.clone());
        tokio::spawn(async move {
            let mut cfg = cfg;
            match rap_core::clarify::clarify_for(
                &cal,
                this.model.as_ref(),
                cfg.scene.as_deref(),
                &cfg.command,
            )
            .await
            {
                Ok(c) => {
                    cfg.clarify = Some(c);
                    let (session, started) = Session::new(cfg);
                    this.spawn(&l, session, started);
                }
                Err(why) => {
                    let (session, started) = Session::new(cfg);
                    for e in &started {
                        l.record(e);
                    }
                    l.record(&Event::Finished {
                        outcome: Box::new(session.snapshot(FinishReason::Failed, Some(why.to_string()))),
                    });
                }
            }
        });
        Ok(live)
    }

    /// Replays a session from its log and runs it on from there.
    fn resume(self: &Arc<Self>, live: &Arc<Live>, events: &[Event]) -> Result<(), String> {
        let cfg = self.config(&events[0]);
        let (session, missing) = Session::replay(cfg, events)?;
        self.spawn(live, session, missing);
        Ok(())
    }

    /// Resumes a finished session that is not yet reviewed, so that it can take a
    /// review (after a restart, such sessions wait without a task).
    pub fn ready_for_review(self: &Arc<Self>, live: &Arc<Live>) -> Result<(), Refusal> {
        {
            let inner = live.lock();
            if inner.control.task.is_some() {
                return Ok(());
            }
            if inner.view.outcome.as_ref().is_some_and(Outcome::approved) {
                return Err(Refusal::Conflict("The plan was already reviewed.".into()));
            }
        }
        let contents = read_log(&live.path).map_err(Refusal::Internal)?;
        self.resume(live, &contents.events)
            .map_err(|why| Refusal::Conflict(format!("The session cannot be resumed: {why}.")))
    }

    /// Starts the session's task. Its first events (`first`: a new session's start, a
    /// replay's missing ones) are recorded by the task itself, which cannot take the
    /// session's lock before the task is registered here: a client that sees the first
    /// question (a calibrated session's round 0) can always answer it.
    fn spawn(self: &Arc<Self>, live: &Arc<Live>, session: Session, first: Vec<Event>) {
        let (stop_tx, stop_rx) = oneshot::channel();
        let (review_tx, review_rx) = mpsc::channel(1);
        let mut inner = live.lock();
        inner.control.stop = Some(stop_tx);
        inner.control.review = Some(review_tx);
        let world = self.simulator.clone().zip(session.world().map(str::to_string));
        let task = tokio::spawn(run(
            self.model.clone(),
            live.clone(),
            session,
            first,
            (stop_rx, review_rx),
            world,
        ));
        inner.control.task = Some(task.abort_handle());
    }

    /// Ends every session's task without a word in its log, as a server that goes down
    /// does: a new server resumes them.
    pub fn shutdown(&self) {
        for live in self.list() {
            let task = live.lock().control.task.take();
            if let Some(task) = task {
                task.abort();
                live.closed();
            }
        }
    }
}

/// A session's task: the loop to its end, then, with a final plan, the person's review
/// (a rejection starts the loop again), until it is over or stopped.
async fn run(
    model: Arc<dyn Model>,
    live: Arc<Live>,
    mut session: Session,
    first: Vec<Event>,
    (mut stop, mut reviews): (oneshot::Receiver<()>, mpsc::Receiver<ReviewMsg>),
    world: Option<(crate::world::SharedSimulator, String)>,
) {
    for e in &first {
        live.record(e);
    }
    let streamed = Streamed {
        inner: model.as_ref(),
        live: &live,
    };
    let mut person = WebPerson { live: live.clone() };
    loop {
        let mut on_event = |e: &Event| live.record(e);
        let outcome = tokio::select! {
            outcome = drive(&mut session, &streamed, &mut person, &mut on_event) => outcome,
            _ = &mut stop => {
                let outcome = session.snapshot(FinishReason::Interrupted, Some("stopped by the person".into()));
                live.record(&Event::Finished { outcome: Box::new(outcome) });
                break;
            }
        };
        if outcome.final_plan.is_none() || outcome.review.is_some() {
            break;
        }
        let msg = tokio::select! {
            msg = reviews.recv() => msg,
            _ = &mut stop => break,
        };
        let Some((review, reply)) = msg else { break };
        match session.on_review(review) {
            Ok(events) => {
                for e in &events {
                    live.record(e);
                }
                let _ = reply.send(Ok(()));
                // An approved plan of a task runs there; a failure is one more round.
                if let Some((sim, task)) = &world {
                    crate::world::run_approved(&mut session, &|e| live.record(e), sim, task).await;
                }
            }
            Err(e) => {
                let _ = reply.send(Err(e));
            }
        }
    }
    live.closed();
}

/// The model, with each piece of its reply passed to the session's watchers.
struct Streamed<'a> {
    inner: &'a dyn Model,
    live: &'a Live,
}

impl Model for Streamed<'_> {
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn supports_json_schema(&self) -> bool {
        self.inner.supports_json_schema()
    }

    /// The pieces go to the watchers; the caller's sink gets the whole text at the end.
    fn chat_streaming<'a>(
        &'a self,
        request: &'a ChatRequest,
        on_text: TextSink<'a>,
    ) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        Box::pin(async move {
            let sink = |text: &str| self.live.delta(text);
            let reply = self.inner.chat_streaming(request, &sink).await?;
            on_text(&reply.text);
            Ok(reply)
        })
    }
}

/// The person behind the page or API client: answers arrive by [`Live::answer`].
struct WebPerson {
    live: Arc<Live>,
}

impl Person for WebPerson {
    fn answer<'a>(&'a mut self, _ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        Box::pin(async move {
            let rx = {
                let mut inner = self.live.lock();
                if let Some(early) = inner.control.early.take() {
                    return early;
                }
                let (tx, rx) = oneshot::channel();
                inner.control.answer = Some(tx);
                rx
            };
            match rx.await {
                Ok(answers) => answers,
                // Dropped only when the task ends; it is being stopped.
                Err(_) => std::future::pending().await,
            }
        })
    }
}
