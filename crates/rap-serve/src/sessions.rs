//! Every session of one server: started from API requests or resumed from their logs,
//! each driven by its own task.

use crate::live::{Live, MemoryOptions, Refusal, ReviewMsg};
use crate::view::{State, View};
use rap_core::memory::Memory;
use rap_core::{
    Ask, BoxFuture, ChatRequest, ChatResponse, Event, FinishReason, Model, ModelError, Outcome, Person,
    Session, SessionConfig, TextSink, drive,
};
use rap_log::{SessionLog, read_log};
use rap_memory::Keeper;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};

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
    /// Most questions the person is asked: a number, `null` for no limit, absent for the
    /// server's (`--max-questions`).
    #[serde(default, deserialize_with = "given")]
    pub max_questions: Option<Option<u32>>,
    /// The household whose memory the session uses and adds to; default: the server's.
    #[serde(default)]
    pub household: Option<String>,
    /// A VirtualHome task to plan in (a server started with `--virtualhome`): its objects
    /// are the scene, its robot the executor's humanoid, its name the command unless one
    /// is given; the approved plan runs there and a failure goes back to the model.
    #[serde(default)]
    pub virtualhome: Option<String>,
}

/// A field that may be given as `null`: `Some(None)`, told apart from one left out.
fn given<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Option<u32>>, D::Error> {
    <Option<u32> as serde::Deserialize>::deserialize(d).map(Some)
}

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
            budget.max_questions = q.map(|q| q.min(50));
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
