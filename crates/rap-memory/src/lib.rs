//! A household's memory: what the person answered (where things are kept, what they
//! prefer, amounts, how they like things done) and what they set at review, kept in one
//! SQLite file so that a later session is not asked again.
//!
//! Each fact keeps the question it answered, the answer in the person's words, what it is
//! about (object and aspect, as `rap_core::facts` reads a question), the session and time
//! it came from, and how often it was used. A later answer about the same thing and aspect
//! replaces an earlier one, which stays as history. The rules (what replaces what, how a
//! confirmation reads, what a session teaches) are `rap_core::memory`'s; this crate keeps
//! them on disk. Several processes may write at once (WAL, a busy wait, and every change
//! in one immediate transaction); the file is made readable by its owner only.

#![warn(missing_docs)]

use rap_core::check::Aspect;
use rap_core::facts::{Fact, fact_of};
use rap_core::learn::{Change, Learned, Learner, Source};
use rap_core::memory::{Memory, Remembered, replaces};
use rap_core::session::Event;
use rusqlite::{Connection, OptionalExtension, TransactionBehavior, params};
use serde::Serialize;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The format stamp of a memory file (a file without it is not ours and is never touched).
pub const FORMAT: &str = "rap-memory 1";
/// The household a command uses when none is named.
pub const DEFAULT_HOUSEHOLD: &str = "home";
/// The file's name in the data folder.
pub const FILE_NAME: &str = "memory.sqlite";

/// A failure of the memory, as one sentence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error(pub String);

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Error {}

/// The data folder: `$RAP_DATA_DIR`, else `$XDG_DATA_HOME/rap`, else
/// `~/.local/share/rap`. `env` reads a variable (the process environment in the
/// commands, a map in tests).
pub fn data_dir(env: impl Fn(&str) -> Option<String>) -> Result<PathBuf, Error> {
    let set = |k: &str| env(k).filter(|v| !v.trim().is_empty());
    if let Some(d) = set("RAP_DATA_DIR") {
        return Ok(PathBuf::from(d));
    }
    if let Some(d) = set("XDG_DATA_HOME") {
        return Ok(Path::new(&d).join("rap"));
    }
    set("HOME")
        .map(|h| Path::new(&h).join(".local/share/rap"))
        .ok_or_else(|| {
            Error(
                "no data folder for the household memory: set RAP_DATA_DIR (or HOME), or use --memory off"
                    .into(),
            )
        })
}

/// The memory file in the data folder of the process's environment.
pub fn default_path() -> Result<PathBuf, Error> {
    Ok(data_dir(|k| std::env::var(k).ok())?.join(FILE_NAME))
}

/// A household's name, checked: not empty (once trimmed), without control characters.
pub fn household_name(name: &str) -> Result<String, Error> {
    let n = name.trim();
    if n.is_empty() || n.chars().any(char::is_control) {
        return Err(Error(format!(
            "{name:?} is no household name: give a word such as home or cabin"
        )));
    }
    Ok(n.to_string())
}

/// Milliseconds since 1970 now.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// A time in milliseconds as people read it ("Tue, 22 Dec 2026 10:04:05 GMT").
pub fn time_text(ms: i64) -> String {
    httpdate::fmt_http_date(UNIX_EPOCH + Duration::from_millis(ms.max(0) as u64))
}

/// One stored fact, current or in the history.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Row {
    /// Its id.
    pub id: i64,
    /// The household.
    pub household: String,
    /// The question it answered.
    pub question: String,
    /// The answer, in the person's words.
    pub answer: String,
    /// The things it is about.
    pub things: Vec<String>,
    /// What about them.
    pub aspects: Vec<Aspect>,
    /// Where it came from: `answer`, `review`, `edit` or `import`.
    pub source: String,
    /// The session it came from (its log's name), or the command that made it.
    pub session: String,
    /// When it was said, in milliseconds since 1970.
    pub said_ms: i64,
    /// When it was said, in words.
    pub said: String,
    /// How often it answered a question or was confirmed.
    pub uses: i64,
    /// When it was last used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub used_ms: Option<i64>,
    /// When the person last confirmed it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub confirmed_ms: Option<i64>,
    /// Whether it replaced a different answer (it is confirmed once before it is trusted).
    pub changed: bool,
    /// `current`, `replaced` or `withdrawn`.
    pub status: String,
    /// The version that replaced it, in the history.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replaced_by: Option<i64>,
    /// This version's own number (the fact's `id` stays as its answer changes).
    pub version: i64,
}

impl Row {
    /// Its fact, as a question's fact.
    pub fn fact(&self) -> Fact {
        Fact {
            aspects: self.aspects.clone(),
            things: self.things.clone(),
        }
    }

    /// What it is about, in words ("egg, frying pan: place").
    pub fn about(&self) -> String {
        let aspects: Vec<&str> = self
            .aspects
            .iter()
            .map(|a| match a {
                Aspect::Place => "place",
                Aspect::Destination => "where it goes",
                Aspect::Amount => "amount",
                Aspect::Time => "time",
                Aspect::Size => "size",
                Aspect::Other => "how / which",
            })
            .collect();
        format!("{}: {}", self.things.join(", "), aspects.join(", "))
    }
}

/// One household memory file.
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS facts (
  id INTEGER PRIMARY KEY,
  household TEXT NOT NULL,
  question TEXT NOT NULL,
  answer TEXT NOT NULL,
  things TEXT NOT NULL,
  aspects TEXT NOT NULL,
  source TEXT NOT NULL,
  session TEXT NOT NULL,
  said_ms INTEGER NOT NULL,
  uses INTEGER NOT NULL DEFAULT 0,
  used_ms INTEGER,
  confirmed_ms INTEGER,
  changed INTEGER NOT NULL DEFAULT 0,
  status TEXT NOT NULL DEFAULT 'current',
  replaced_by INTEGER,
  fact INTEGER
);
CREATE INDEX IF NOT EXISTS facts_household ON facts (household, status);
";

const COLUMNS: &str = "id, household, question, answer, things, aspects, source, session, said_ms, uses, \
                       used_ms, confirmed_ms, changed, status, replaced_by, fact";

/// What an import did with the export's facts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Imported {
    /// New facts.
    pub added: usize,
    /// Facts that replaced older answers about the same things.
    pub replaced: usize,
    /// Facts the household holds already (the same question and answer).
    pub known: usize,
    /// Facts older than what the household has said since about the same things: left out.
    pub older: usize,
}

impl Imported {
    /// In words: "2 added, 1 replaced an older answer, 1 already known, 1 older than what
    /// is known now (left out)".
    pub fn summary(&self) -> String {
        let mut parts = vec![format!("{} added", self.added)];
        if self.replaced > 0 {
            parts.push(format!("{} replaced an older answer", self.replaced));
        }
        if self.known > 0 {
            parts.push(format!("{} already known", self.known));
        }
        if self.older > 0 {
            parts.push(format!("{} older than what is known now (left out)", self.older));
        }
        parts.join(", ")
    }
}

impl Store {
    /// Opens (or makes) the memory file. A new file and its folder are made readable by
    /// the owner only. A file that is not rap's memory (another database, a damaged one,
    /// something else) is refused with a sentence that says so, and left as it is.
    pub fn open(path: &Path) -> Result<Store, Error> {
        let shown = path.display().to_string();
        let fresh = !path.exists() || std::fs::metadata(path).map(|m| m.len() == 0).unwrap_or(false);
        if fresh {
            make_private(path)
                .map_err(|e| Error(format!("could not make the household memory {shown}: {e}")))?;
        }
        let conn = Connection::open(path)
            .map_err(|e| Error(format!("could not open the household memory {shown}: {e}")))?;
        conn.busy_timeout(Duration::from_secs(10))
            .map_err(|e| Error(format!("could not open the household memory {shown}: {e}")))?;
        let store = Store {
            conn,
            path: path.to_path_buf(),
        };
        store.check_format(fresh)?;
        store
            .conn
            .execute_batch("PRAGMA journal_mode = WAL;")
            .map_err(|e| store.fail(e))?;
        Ok(store)
    }

    /// A memory that lives only as long as the value (for experiments: trials must not
    /// learn from each other, nor from the household's own memory).
    pub fn in_memory() -> Result<Store, Error> {
        let conn =
            Connection::open_in_memory().map_err(|e| Error(format!("could not make a memory: {e}")))?;
        let store = Store {
            conn,
            path: PathBuf::from(":memory:"),
        };
        store.check_format(true)?;
        Ok(store)
    }

    /// Where it is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn fail(&self, e: rusqlite::Error) -> Error {
        fail_at(&self.path, e)
    }

    fn check_format(&self, fresh: bool) -> Result<(), Error> {
        let tables: i64 = self
            .conn
            .query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))
            .map_err(|e| self.fail(e))?;
        if tables == 0 && fresh {
            self.conn.execute_batch(SCHEMA).map_err(|e| self.fail(e))?;
            self.conn
                .execute(
                    "INSERT OR IGNORE INTO meta (key, value) VALUES ('format', ?1)",
                    [FORMAT],
                )
                .map_err(|e| self.fail(e))?;
            return self.migrate();
        }
        let format: Option<String> = self
            .conn
            .query_row("SELECT value FROM meta WHERE key = 'format'", [], |r| r.get(0))
            .optional()
            .unwrap_or(None);
        match format.as_deref() {
            Some(FORMAT) => self.migrate(),
            Some(other) => Err(Error(format!(
                "{} holds a household memory of another format ({other}, this rap reads {FORMAT}); it was left as it is",
                self.path.display()
            ))),
            None => Err(Error(format!(
                "{} is an SQLite database but not rap's household memory; it was left as it is: move it away, \
                 point RAP_DATA_DIR elsewhere, or use --memory off",
                self.path.display()
            ))),
        }
    }

    /// A memory of an older rap: the `fact` column (a fact's id for life) added and filled
    /// in where it is empty (a version's fact is that of the oldest fact it replaced, else
    /// its own row's id), in one transaction; a newer rap's file is left as it is.
    fn migrate(&self) -> Result<(), Error> {
        let fail = |e| self.fail(e);
        let tx = self.conn.unchecked_transaction().map_err(fail)?;
        if tx.prepare("SELECT fact FROM facts LIMIT 0").is_err() {
            tx.execute_batch("ALTER TABLE facts ADD COLUMN fact INTEGER")
                .map_err(fail)?;
        }
        tx.execute_batch("CREATE INDEX IF NOT EXISTS facts_fact ON facts (household, fact);")
            .map_err(fail)?;
        // Every open passes here: a file whose rows all have their fact reads no more.
        let unfilled: bool = tx
            .query_row(
                "SELECT EXISTS (SELECT 1 FROM facts WHERE fact IS NULL)",
                [],
                |r| r.get(0),
            )
            .map_err(fail)?;
        if !unfilled {
            return tx.commit().map_err(fail);
        }
        let rows: Vec<(i64, Option<i64>, Option<i64>)> = {
            let mut stmt = tx
                .prepare("SELECT id, replaced_by, fact FROM facts ORDER BY id")
                .map_err(fail)?;
            let rows = stmt
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
                .map_err(fail)?;
            rows.collect::<Result<_, _>>().map_err(fail)?
        };
        let mut older: std::collections::HashMap<i64, Vec<i64>> = Default::default();
        for (id, by, _) in &rows {
            if let Some(by) = by {
                older.entry(*by).or_default().push(*id);
            }
        }
        let mut fact_of: std::collections::HashMap<i64, i64> = Default::default();
        for (id, _, fact) in &rows {
            let f = fact.unwrap_or_else(|| {
                older
                    .get(id)
                    .and_then(|o| o.iter().filter_map(|v| fact_of.get(v)).min().copied())
                    .unwrap_or(*id)
            });
            fact_of.insert(*id, f);
            if fact.is_none() {
                tx.execute("UPDATE facts SET fact = ?1 WHERE id = ?2", params![f, id])
                    .map_err(fail)?;
            }
        }
        tx.commit().map_err(fail)
    }

    /// The household's current facts, oldest first.
    pub fn facts(&self, household: &str) -> Result<Vec<Row>, Error> {
        self.rows(
            &format!(
                "SELECT {COLUMNS} FROM facts WHERE household = ?1 AND status = 'current' ORDER BY fact, id"
            ),
            params![household],
        )
    }

    fn rows(&self, sql: &str, p: impl rusqlite::Params) -> Result<Vec<Row>, Error> {
        let mut stmt = self.conn.prepare(sql).map_err(|e| self.fail(e))?;
        let rows = stmt.query_map(p, row_of).map_err(|e| self.fail(e))?;
        rows.collect::<Result<Vec<Row>, _>>().map_err(|e| self.fail(e))
    }

    /// One fact of the household by its id: its current version, else its last (a fact
    /// withdrawn, or merged into another).
    pub fn get(&self, household: &str, id: i64) -> Result<Option<Row>, Error> {
        Ok(self
            .rows(
                &format!(
                    "SELECT {COLUMNS} FROM facts WHERE household = ?1 AND fact = ?2 \
                     ORDER BY status = 'current' DESC, id DESC LIMIT 1"
                ),
                params![household, id],
            )?
            .pop())
    }

    /// The answers a fact had before (and the facts merged into it), newest first.
    pub fn history(&self, household: &str, id: i64) -> Result<Vec<Row>, Error> {
        let mut out: Vec<Row> = Vec::new();
        let Some(now) = self.get(household, id)? else {
            return Ok(out);
        };
        let mut frontier = vec![now.version];
        while let Some(next) = frontier.pop() {
            let older = self.rows(
                &format!(
                    "SELECT {COLUMNS} FROM facts WHERE household = ?1 AND replaced_by = ?2 ORDER BY id DESC"
                ),
                params![household, next],
            )?;
            for r in older {
                if !out.iter().any(|o| o.version == r.version) {
                    frontier.push(r.version);
                    out.push(r);
                }
            }
        }
        out.sort_by_key(|r| std::cmp::Reverse(r.version));
        Ok(out)
    }

    /// The household's facts as a session gets them: each to be confirmed first when it
    /// is older than `max_age` (since said or last confirmed) or replaced a different
    /// answer.
    pub fn memory(
        &self,
        household: &str,
        now_ms: i64,
        max_age: Option<Duration>,
        tokens: u32,
    ) -> Result<Memory, Error> {
        let facts = self
            .facts(household)?
            .into_iter()
            .map(|r| {
                let since = r.confirmed_ms.unwrap_or(r.said_ms).max(r.said_ms);
                let age = Duration::from_millis(now_ms.saturating_sub(since).max(0) as u64);
                let confirm = if r.changed && r.confirmed_ms.is_none_or(|c| c < r.said_ms) {
                    Some("MASTER changed it last time".to_string())
                } else if max_age.is_some_and(|m| age > m) {
                    Some(format!("it was said {} ago", age_text(age)))
                } else {
                    None
                };
                Remembered {
                    id: r.id,
                    question: r.question,
                    answer: r.answer,
                    things: r.things,
                    aspects: r.aspects,
                    confirm,
                }
            })
            .collect();
        Ok(Memory {
            facts,
            tokens,
            household: Some(household.to_string()),
        })
    }

    /// Applies what a session taught (`session`: its log's name).
    pub fn apply(
        &mut self,
        household: &str,
        session: &str,
        now_ms: i64,
        change: &Change,
    ) -> Result<(), Error> {
        match change {
            Change::Learn(l) => self.learn(household, session, now_ms, l, None, true).map(|_| ()),
            Change::Used(id) => self.exec(
                "UPDATE facts SET uses = uses + 1, used_ms = ?3 WHERE household = ?1 AND fact = ?2 AND status = 'current'",
                params![household, id, now_ms],
            ),
            Change::Confirmed(id) => self.exec(
                "UPDATE facts SET uses = uses + 1, used_ms = ?3, confirmed_ms = ?3 \
                 WHERE household = ?1 AND fact = ?2 AND status = 'current'",
                params![household, id, now_ms],
            ),
            Change::Withdrawn(id) => self.exec(
                "UPDATE facts SET status = 'withdrawn' WHERE household = ?1 AND fact = ?2 AND status = 'current'",
                params![household, id],
            ),
            Change::Corrected { id, answer } => {
                self.correct(household, session, now_ms, *id, answer, Source::Answer).map(|_| ())
            }
        }
    }

    fn exec(&self, sql: &str, p: impl rusqlite::Params) -> Result<(), Error> {
        self.conn.execute(sql, p).map(|_| ()).map_err(|e| self.fail(e))
    }

    /// A new answer to a stored fact's question (a correction, or an edit in the memory
    /// itself, which is not marked changed: the person meant it). The fact's id.
    fn correct(
        &mut self,
        household: &str,
        session: &str,
        now_ms: i64,
        id: i64,
        answer: &str,
        source: Source,
    ) -> Result<Option<i64>, Error> {
        let Some(old) = self.get(household, id)? else {
            return Ok(None);
        };
        let learned = Learned {
            question: old.question.clone(),
            answer: answer.trim().to_string(),
            fact: old.fact(),
            source,
        };
        self.learn(
            household,
            session,
            now_ms,
            &learned,
            Some(id),
            source != Source::Edit,
        )
        .map(Some)
    }

    /// Stores a fact, replacing the current ones it replaces (and `also`), in one
    /// transaction. Its id: that of the fact it replaces (the oldest, when it replaces
    /// several), else a new one.
    fn learn(
        &mut self,
        household: &str,
        session: &str,
        now_ms: i64,
        l: &Learned,
        also: Option<i64>,
        mark_changed: bool,
    ) -> Result<i64, Error> {
        let path = self.path.clone();
        let fail = |e: rusqlite::Error| fail_at(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(fail)?;
        let current: Vec<Row> = {
            let mut stmt = tx
                .prepare(&format!(
                    "SELECT {COLUMNS} FROM facts WHERE household = ?1 AND status = 'current'"
                ))
                .map_err(fail)?;
            let rows = stmt.query_map(params![household], row_of).map_err(fail)?;
            rows.collect::<Result<Vec<Row>, _>>().map_err(fail)?
        };
        let replaced: Vec<&Row> = current
            .iter()
            .filter(|r| Some(r.id) == also || replaces(&l.fact, &r.fact()))
            .collect();
        let changed = mark_changed && replaced.iter().any(|r| same(&r.answer) != same(&l.answer));
        tx.execute(
            "INSERT INTO facts (household, question, answer, things, aspects, source, session, said_ms, changed) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            params![
                household,
                l.question,
                l.answer,
                serde_json::to_string(&l.fact.things).unwrap_or_default(),
                serde_json::to_string(&l.fact.aspects).unwrap_or_default(),
                l.source.as_str(),
                session,
                now_ms,
                changed
            ],
        )
        .map_err(fail)?;
        let version = tx.last_insert_rowid();
        let id = replaced.iter().map(|r| r.id).min().unwrap_or(version);
        tx.execute("UPDATE facts SET fact = ?1 WHERE id = ?2", params![id, version])
            .map_err(fail)?;
        for r in replaced {
            tx.execute(
                "UPDATE facts SET status = 'replaced', replaced_by = ?1 WHERE id = ?2",
                params![version, r.version],
            )
            .map_err(fail)?;
        }
        tx.commit().map_err(fail)?;
        Ok(id)
    }

    /// Changes a fact's answer by hand (`rap memory edit`, the page): the old one goes to
    /// the history, the fact keeps its id (returned), `None` when there is no such current
    /// fact.
    pub fn edit(&mut self, household: &str, id: i64, answer: &str, by: &str) -> Result<Option<i64>, Error> {
        if answer.trim().is_empty() {
            return Err(Error(
                "an empty answer is no fact: use forget to remove one".into(),
            ));
        }
        match self.get(household, id)? {
            Some(r) if r.status == "current" => {
                self.correct(household, by, now_ms(), id, answer, Source::Edit)
            }
            _ => Ok(None),
        }
    }

    /// Forgets a fact and its history. Whether there was one.
    pub fn forget(&mut self, household: &str, id: i64) -> Result<bool, Error> {
        let Some(now) = self.get(household, id)? else {
            return Ok(false);
        };
        let mut versions: Vec<i64> = self.history(household, id)?.iter().map(|r| r.version).collect();
        versions.push(now.version);
        for v in versions {
            self.exec(
                "DELETE FROM facts WHERE household = ?1 AND id = ?2",
                params![household, v],
            )?;
        }
        self.exec(
            "DELETE FROM facts WHERE household = ?1 AND fact = ?2",
            params![household, id],
        )?;
        Ok(true)
    }

    /// Forgets everything of a household. How many facts (history included) went.
    pub fn forget_all(&mut self, household: &str) -> Result<usize, Error> {
        self.conn
            .execute("DELETE FROM facts WHERE household = ?1", params![household])
            .map_err(|e| self.fail(e))
    }

    /// The household's facts with their histories as JSON (`rap memory export`).
    pub fn export(&self, household: &str) -> Result<Value, Error> {
        let mut facts = Vec::new();
        for r in self.facts(household)? {
            let history = self.history(household, r.id)?;
            let mut v = serde_json::to_value(&r).unwrap_or(Value::Null);
            v["history"] = serde_json::to_value(&history).unwrap_or(Value::Null);
            facts.push(v);
        }
        Ok(json!({"format": FORMAT, "household": household, "facts": facts}))
    }

    /// Adds the facts of an export (of this or another household): each current fact
    /// becomes one of this household, unless it holds the same question and answer
    /// already. How many were added.
    pub fn import(&mut self, household: &str, export: &Value) -> Result<Imported, Error> {
        if export.get("format").and_then(Value::as_str) != Some(FORMAT) {
            return Err(Error(format!(
                "that is not an export of rap's household memory (its \"format\" is not \"{FORMAT}\")"
            )));
        }
        let Some(items) = export.get("facts").and_then(Value::as_array) else {
            return Err(Error("the export has no \"facts\" list".into()));
        };
        let have = self.facts(household)?;
        let mut done = Imported::default();
        for (n, item) in items.iter().enumerate() {
            let text = |k: &str| {
                item.get(k)
                    .and_then(Value::as_str)
                    .map(str::trim)
                    .unwrap_or_default()
            };
            let (question, answer) = (text("question"), text("answer"));
            if question.is_empty() || answer.is_empty() {
                return Err(Error(format!(
                    "fact {} of the export has no question or no answer",
                    n + 1
                )));
            }
            if have.iter().any(|r| r.question == question && r.answer == answer) {
                done.known += 1;
                continue;
            }
            let asked = fact_of(question);
            let fact = Fact {
                things: item
                    .get("things")
                    .and_then(|v| serde_json::from_value(v.clone()).ok())
                    .unwrap_or(asked.things),
                aspects: item
                    .get("aspects")
                    .and_then(|v| serde_json::from_value(v.clone()).ok())
                    .unwrap_or(asked.aspects),
            };
            let session = match text("session") {
                "" => "import".to_string(),
                s => s.to_string(),
            };
            let said = item.get("said_ms").and_then(Value::as_i64).unwrap_or_else(now_ms);
            // An older answer never replaces a newer one: what the household said since
            // stands ("No, in the pantry now." is not undone by an old "In the fridge.").
            let current = self.facts(household)?;
            let replaced: Vec<&Row> = current.iter().filter(|r| replaces(&fact, &r.fact())).collect();
            if replaced.iter().any(|r| r.said_ms > said) {
                done.older += 1;
                continue;
            }
            let learned = Learned {
                question: question.to_string(),
                answer: answer.to_string(),
                fact,
                source: Source::Import,
            };
            let replaces_some = !replaced.is_empty();
            self.learn(household, &session, said, &learned, None, false)?;
            if replaces_some {
                done.replaced += 1;
            } else {
                done.added += 1;
            }
        }
        Ok(done)
    }

    /// The households that have facts, with how many current facts each.
    pub fn households(&self) -> Result<Vec<(String, i64)>, Error> {
        let mut stmt = self
            .conn
            .prepare("SELECT household, count(*) FROM facts WHERE status = 'current' GROUP BY household ORDER BY household")
            .map_err(|e| self.fail(e))?;
        let rows = stmt
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(|e| self.fail(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.fail(e))
    }
}

/// A database failure as one sentence about the memory file.
fn fail_at(path: &Path, e: rusqlite::Error) -> Error {
    let shown = path.display();
    match e.sqlite_error_code() {
        Some(rusqlite::ErrorCode::NotADatabase) => Error(format!(
            "{shown} is not rap's household memory (it is damaged or not a database); it was left as it is: \
                 move it away, point RAP_DATA_DIR elsewhere, or use --memory off"
        )),
        Some(rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked) => Error(format!(
            "the household memory {shown} stayed locked by another process; try again"
        )),
        _ => Error(format!("the household memory {shown} could not be used: {e}")),
    }
}

/// Teaches the memory what one session's events say, as they come (so that a crash
/// loses nothing the person said).
#[derive(Debug, Clone)]
pub struct Keeper {
    household: String,
    session: String,
    learner: Learner,
}

impl Keeper {
    /// A keeper for one session of a household (`session`: its log's name).
    pub fn new(household: &str, session: &str) -> Self {
        Keeper {
            household: household.to_string(),
            session: session.to_string(),
            learner: Learner::new(),
        }
    }

    /// The household.
    pub fn household(&self) -> &str {
        &self.household
    }

    /// Reads events that were already kept (a session resumed from its log) without
    /// changing anything, so that what comes next is read in context.
    pub fn prime(&mut self, events: &[Event]) {
        for e in events {
            self.learner.observe(e);
        }
    }

    /// Applies what an event changes.
    pub fn observe(&mut self, store: &mut Store, event: &Event) -> Result<(), Error> {
        let now = now_ms();
        for change in self.learner.observe(event) {
            store.apply(&self.household, &self.session, now, &change)?;
        }
        Ok(())
    }
}

/// One household memory for the sessions of a long-lived front-end (`rap serve`,
/// `rap ros`): one connection behind a lock (SQLite serialises the writers of other
/// processes), the household of a session that names none, and how facts are given.
#[derive(Clone)]
pub struct Shared {
    /// The memory file.
    pub store: std::sync::Arc<std::sync::Mutex<Store>>,
    /// The household of a session that names none.
    pub household: String,
    /// Facts older than this are confirmed, not trusted.
    pub max_age: Option<Duration>,
    /// Most tokens of remembered facts in a prompt.
    pub tokens: u32,
}

impl std::fmt::Debug for Shared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared")
            .field("household", &self.household)
            .field("max_age", &self.max_age)
            .field("tokens", &self.tokens)
            .finish_non_exhaustive()
    }
}

impl Shared {
    /// A household's memory as a session starts with it.
    pub fn memory(&self, household: &str) -> Result<Memory, String> {
        let store = self.store.lock().unwrap_or_else(|e| e.into_inner());
        store
            .memory(household, now_ms(), self.max_age, self.tokens)
            .map_err(|e| e.to_string())
    }

    /// Applies what an event teaches, for one session's keeper; the failure as a
    /// sentence.
    pub fn observe(&self, keeper: &mut Keeper, event: &Event) -> Result<(), Error> {
        let mut store = self.store.lock().unwrap_or_else(|e| e.into_inner());
        keeper.observe(&mut store, event)
    }
}

/// An answer as compared: lower case, without the final stop and outer blanks.
fn same(a: &str) -> String {
    a.trim().trim_end_matches('.').trim().to_lowercase()
}

fn row_of(r: &rusqlite::Row<'_>) -> rusqlite::Result<Row> {
    let things: String = r.get(4)?;
    let aspects: String = r.get(5)?;
    let said_ms: i64 = r.get(8)?;
    let version: i64 = r.get(0)?;
    Ok(Row {
        household: r.get(1)?,
        question: r.get(2)?,
        answer: r.get(3)?,
        things: serde_json::from_str(&things).unwrap_or_default(),
        aspects: serde_json::from_str(&aspects).unwrap_or_default(),
        source: r.get(6)?,
        session: r.get(7)?,
        said_ms,
        said: time_text(said_ms),
        uses: r.get(9)?,
        used_ms: r.get(10)?,
        confirmed_ms: r.get(11)?,
        changed: r.get(12)?,
        status: r.get(13)?,
        replaced_by: r.get(14)?,
        // A row an older rap wrote before its fact was read is its own fact.
        id: r.get::<_, Option<i64>>(15)?.unwrap_or(version),
        version,
    })
}

/// A duration in the largest whole unit ("40 days", "3 hours").
fn age_text(d: Duration) -> String {
    let s = d.as_secs();
    let (n, unit) = if s >= 86_400 {
        (s / 86_400, "day")
    } else if s >= 3_600 {
        (s / 3_600, "hour")
    } else {
        (s / 60, "minute")
    };
    format!("{n} {unit}{}", if n == 1 { "" } else { "s" })
}

/// Reads a duration as people write it: `90s`, `30m`, `12h`, `30d`, `2w` (a bare number
/// is days).
pub fn parse_age(text: &str) -> Result<Duration, String> {
    let t = text.trim().to_lowercase();
    let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (n, unit) = t.split_at(split);
    let n: u64 = n
        .parse()
        .map_err(|_| format!("'{text}' is no age: write a number and a unit, like 30d, 12h or 2w"))?;
    let secs = match unit.trim() {
        "s" | "sec" | "secs" | "second" | "seconds" => 1,
        "m" | "min" | "mins" | "minute" | "minutes" => 60,
        "h" | "hour" | "hours" => 3_600,
        "" | "d" | "day" | "days" => 86_400,
        "w" | "week" | "weeks" => 7 * 86_400,
        other => return Err(format!("'{other}' is no unit of age (s, m, h, d or w)")),
    };
    Ok(Duration::from_secs(n.saturating_mul(secs)))
}

/// Makes an empty file readable and writable by its owner only, and its folder (when it
/// has to be made) by its owner only.
fn make_private(path: &Path) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty() && !d.exists()) {
        let mut b = std::fs::DirBuilder::new();
        b.recursive(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::DirBuilderExt;
            b.mode(0o700);
        }
        b.create(dir)?;
    }
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(false);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(0o600);
    }
    o.open(path).map(|_| ())
}
