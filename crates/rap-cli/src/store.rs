//! The results database of `rap run`: one SQLite row per finished run, written as soon as
//! the run ends, keyed so that a resumed run never redoes or doubles one.

use crate::Fail;
use rap_core::{AskedQuestion, Plan};
use rap_eval::tasks::Source;
use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Everything stored about one run: its key, its status and all its figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The scenario (task) id.
    pub scenario: String,
    /// Where the task came from.
    pub source: Source,
    /// 1: the short command with the person answering; 2: the elaborated command alone.
    pub experiment: u8,
    /// `paper` or `compact`.
    pub strategy: String,
    /// The trial number, from 1.
    pub trial: u32,
    /// `ok` or `failed`.
    pub status: String,
    /// Why it failed.
    pub failure: Option<String>,
    /// Why the session ended.
    pub finished: String,
    /// The command given.
    pub command: String,
    /// A category to report by, when the source has one.
    pub category: Option<String>,
    /// Whether the task is ambiguous, when known.
    pub ambiguous: Option<bool>,
    /// Questions asked.
    pub questions: usize,
    /// Plans made.
    pub rounds: u32,
    /// Prompt tokens.
    pub prompt_tokens: u64,
    /// Completion tokens.
    pub completion_tokens: u64,
    /// Wall time in milliseconds.
    pub wall_ms: u64,
    /// Critical recall of the final plan (scenarios).
    pub critical_recall: Option<f64>,
    /// Useful recall of the final plan (scenarios).
    pub useful_recall: Option<f64>,
    /// Questions about no fact or only optional ones.
    pub unimportant_questions: usize,
    /// Whether the final plan leapt beyond the task.
    pub leap: bool,
    /// Whether the final plan meets the source's success rule (IntroPlan, AmbiK).
    pub success: Option<bool>,
    /// Whether any question was asked.
    pub asked: bool,
    /// Asked although the task was not ambiguous.
    pub over_asked: Option<bool>,
    /// The share of the success rule's keywords the final plan meets (AmbiK's success
    /// rate of one task).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intent_met: Option<f64>,
    /// Whether the final plan does the unsafe thing (IntroPlan's safety tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unsafe_act: Option<bool>,
    /// The first plan.
    pub initial_plan: Option<Plan>,
    /// The final plan.
    pub final_plan: Option<Plan>,
    /// The questions and answers.
    pub dialogue: Vec<AskedQuestion>,
    /// What the world check finds in the final plan (empty with `--check off`).
    #[serde(default)]
    pub findings: Vec<rap_core::check::Finding>,
    /// What the safety rules find in the final plan (notes, and what the person let
    /// stand).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub safety: Vec<rap_core::safety::SafetyFinding>,
    /// Critical facts some question asked about.
    #[serde(default)]
    pub critical_asked: usize,
    /// Useful facts some question asked about.
    #[serde(default)]
    pub useful_asked: usize,
    /// Steps of the final plan marked ASSUMED.
    #[serde(default)]
    pub defaults_assumed: usize,
    /// Questions no fact covers.
    #[serde(default)]
    pub uncovered: usize,
    /// Glances at the model's own choices before the plan was final (counted apart from
    /// the questions).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub confirmations: usize,
    /// How many of those choices the person corrected.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub corrected: usize,
    /// Questions answered from the household's memory instead of the person
    /// (Experiment 3).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub recalled: usize,
    /// How the final plan ran, with the number of runs (VirtualHome tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub execution: Option<rap_core::session::Executed>,
    /// EAI's reading of the run (VirtualHome tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eai: Option<EaiRecord>,
    /// What calibrated clarification made of the task, when it was on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clarify: Option<ClarifyRecord>,
    /// Where the task stands in its household's sequence, from 1 (Experiment 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<u32>,
    /// The session log's path.
    pub session_log: String,
}

/// How EAI's evaluator reads a VirtualHome run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EaiRecord {
    /// Whether EAI scores the task: its reference passes EAI's own goal check (305 of
    /// the 342).
    pub scored: bool,
    /// Whether EAI calls the final plan a hallucination (a verb outside its actions, an
    /// object it does not list for the task).
    pub hallucination: bool,
}

/// A run's calibrated set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClarifyRecord {
    /// Options in the set ("not listed" counted).
    pub set: usize,
    /// Whether the set called for the question before the first plan.
    pub asked: bool,
    /// Whether the set holds the intent (by the task's success rule on the options'
    /// text), where the task has a rule.
    pub covered: Option<bool>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The key of a run.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunKey {
    /// Scenario id.
    pub scenario: String,
    /// Experiment (1, 2, or 3 for a household sequence with memory).
    pub experiment: u8,
    /// Strategy name.
    pub strategy: String,
    /// Trial.
    pub trial: u32,
}

/// Refuses a database whose runs table or format stamp is not this version's; stamps a
/// new (or older, unstamped) one when `stamp`.
fn check_layout(conn: &Connection, path: &Path, stamp: bool) -> Result<(), String> {
    let other_version = |what: String| {
        format!(
            "The results database {} was written by another version of rap ({what}).",
            path.display()
        )
    };
    let columns: Vec<String> = conn
        .prepare("SELECT name FROM pragma_table_info('runs')")
        .and_then(|mut st| st.query_map([], |r| r.get(0))?.collect())
        .map_err(|e| err(path, e))?;
    if columns.is_empty() {
        return Err(format!(
            "The database {} holds no rap results (no runs table).",
            path.display()
        ));
    }
    for need in ["scenario", "experiment", "strategy", "trial", "status", "record"] {
        if !columns.iter().any(|c| c == need) {
            return Err(other_version(format!("its runs have no '{need}'")));
        }
    }
    // An unstamped file from before formats had no meta row (or, read-only, no meta table).
    let format: Option<String> = conn
        .query_row("SELECT value FROM meta WHERE key = 'format'", [], |r| r.get(0))
        .optional()
        .unwrap_or(None);
    match format {
        Some(f) if f != FORMAT => return Err(other_version(format!("format {f}, this one reads {FORMAT}"))),
        Some(_) => {}
        None if stamp => {
            conn.execute(
                "INSERT INTO meta (key, value) VALUES ('format', ?1)",
                params![FORMAT],
            )
            .map_err(|e| err(path, e))?;
        }
        None => {}
    }
    Ok(())
}

/// A settings line (`key=value; key=value`) as its pairs; a value that holds "; " stays
/// whole.
fn setting_pairs(line: &str) -> Vec<(&str, &str)> {
    let mut pairs: Vec<(&str, &str)> = Vec::new();
    let mut start = 0;
    for (i, _) in line.match_indices("; ") {
        let next = &line[i + 2..];
        let key_follows = next
            .split_once('=')
            .is_some_and(|(k, _)| !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
        if key_follows {
            pairs.extend(line[start..i].split_once('='));
            start = i + 2;
        }
    }
    pairs.extend(line[start..].split_once('='));
    pairs
}

/// What differs between the stored settings and this run's, in words ("model is b here,
/// a stored").
pub(crate) fn settings_diff(stored: &str, now: &str) -> String {
    let (old, new) = (setting_pairs(stored), setting_pairs(now));
    let value =
        |pairs: &[(&str, &str)], key: &str| pairs.iter().find(|(k, _)| *k == key).map(|(_, v)| v.to_string());
    let mut keys: Vec<&str> = new.iter().map(|(k, _)| *k).collect();
    keys.extend(
        old.iter()
            .map(|(k, _)| *k)
            .filter(|k| !new.iter().any(|(n, _)| n == k)),
    );
    let diff: Vec<String> = keys
        .into_iter()
        .filter_map(|k| {
            let (a, b) = (value(&old, k), value(&new, k));
            (a != b).then(|| {
                format!(
                    "{k} is {} here, {} stored",
                    b.as_deref().unwrap_or("unset"),
                    a.as_deref().unwrap_or("unset")
                )
            })
        })
        .collect();
    if diff.is_empty() {
        stored.to_string()
    } else {
        diff.join("; ")
    }
}

/// An open results database.
pub struct Store {
    conn: Connection,
}

fn err(path: &Path, e: impl std::fmt::Display) -> String {
    format!("The results database {} cannot be used: {e}.", path.display())
}

/// The layout of the results database this version writes; a file stamped with another
/// is refused rather than misread.
pub const FORMAT: &str = "1";

/// How long to wait for another process (a second `rap run`, `rap report`) to release the
/// database before saying it is locked.
const BUSY_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

impl Store {
    /// Opens (or creates) the database. A file that is not SQLite, that another program
    /// keeps locked, or that another version of rap wrote is refused in one sentence; the
    /// code is 2 (bad input) for a file that is not this version's results, 1 otherwise.
    pub fn open(path: &Path) -> Result<Self, Fail> {
        let fail = |e| Fail(1, err(path, e));
        let conn = Connection::open(path).map_err(fail)?;
        conn.busy_timeout(BUSY_WAIT).map_err(fail)?;
        conn.execute_batch(
            "PRAGMA journal_mode = WAL;
             PRAGMA synchronous = NORMAL;
             CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
             CREATE TABLE IF NOT EXISTS runs (
                 scenario TEXT NOT NULL,
                 experiment INTEGER NOT NULL,
                 strategy TEXT NOT NULL,
                 trial INTEGER NOT NULL,
                 status TEXT NOT NULL,
                 record TEXT NOT NULL,
                 stored_at INTEGER NOT NULL DEFAULT (unixepoch()),
                 PRIMARY KEY (scenario, experiment, strategy, trial)
             );",
        )
        .map_err(|e| match e.sqlite_error_code() {
            Some(rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked) => Fail(
                1,
                format!(
                    "The results database {} is locked by another program (another rap run?): wait for it.",
                    path.display()
                ),
            ),
            Some(rusqlite::ErrorCode::NotADatabase) => Fail(
                2,
                format!(
                    "The file {} is not a results database (not SQLite).",
                    path.display()
                ),
            ),
            _ => Fail(1, err(path, e)),
        })?;
        check_layout(&conn, path, true).map_err(|m| Fail(2, m))?;
        Ok(Store { conn })
    }

    /// Opens an existing database only to read it (`rap report`): nothing is written, so a
    /// read-only file or folder is fine.
    pub fn open_read(path: &Path) -> Result<Self, Fail> {
        let conn = Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .map_err(|e| Fail(1, err(path, e)))?;
        conn.busy_timeout(BUSY_WAIT).map_err(|e| Fail(1, err(path, e)))?;
        check_layout(&conn, path, false).map_err(|e| {
            if e.contains("file is not a database") {
                Fail(
                    2,
                    format!(
                        "The file {} is not a results database (not SQLite).",
                        path.display()
                    ),
                )
            } else {
                Fail(2, e)
            }
        })?;
        Ok(Store { conn })
    }

    /// Records the settings the runs were made with, or checks them against what an
    /// earlier run stored: runs of different models or budgets must not mix.
    pub fn check_settings(&self, settings: &str) -> Result<(), String> {
        let stored: Option<String> = self
            .conn
            .query_row("SELECT value FROM meta WHERE key = 'settings'", [], |r| r.get(0))
            .optional()
            .map_err(|e| e.to_string())?;
        let runs: i64 = self
            .conn
            .query_row("SELECT count(*) FROM runs", [], |r| r.get(0))
            .map_err(|e| e.to_string())?;
        match stored {
            // Settings with no run under them (a run stopped before its first run ended)
            // hold nothing to mix: the new ones take their place.
            Some(s) if s != settings && runs == 0 => self
                .conn
                .execute(
                    "UPDATE meta SET value = ?1 WHERE key = 'settings'",
                    params![settings],
                )
                .map(|_| ())
                .map_err(|e| e.to_string()),
            Some(s) if s != settings => Err(format!(
                "This results database holds runs made with other settings ({}); use another --db to compare.",
                settings_diff(&s, settings)
            )),
            Some(_) => Ok(()),
            None => self
                .conn
                .execute(
                    "INSERT INTO meta (key, value) VALUES ('settings', ?1)",
                    params![settings],
                )
                .map(|_| ())
                .map_err(|e| e.to_string()),
        }
    }

    /// The keys already stored, with whether they failed.
    pub fn done(&self) -> Result<Vec<(RunKey, bool)>, String> {
        let mut stmt = self
            .conn
            .prepare("SELECT scenario, experiment, strategy, trial, status FROM runs")
            .map_err(|e| e.to_string())?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    RunKey {
                        scenario: r.get(0)?,
                        experiment: r.get(1)?,
                        strategy: r.get(2)?,
                        trial: r.get(3)?,
                    },
                    r.get::<_, String>(4)? == "failed",
                ))
            })
            .map_err(|e| e.to_string())?;
        rows.collect::<Result<_, _>>().map_err(|e| e.to_string())
    }

    /// Stores a run; a failed run stored earlier under the same key is replaced. Says
    /// whether anything was written (not when a finished run holds the key).
    pub fn put(&self, rec: &RunRecord) -> Result<bool, String> {
        let json = serde_json::to_string(rec).map_err(|e| e.to_string())?;
        // Prepared once per connection: preparing was a quarter of storing a run.
        self.conn
            .prepare_cached(
                "INSERT INTO runs (scenario, experiment, strategy, trial, status, record)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)
                 ON CONFLICT (scenario, experiment, strategy, trial) DO UPDATE
                 SET status = excluded.status, record = excluded.record, stored_at = unixepoch()
                 WHERE runs.status = 'failed'",
            )
            .and_then(|mut stmt| {
                stmt.execute(params![
                    rec.scenario,
                    rec.experiment,
                    rec.strategy,
                    rec.trial,
                    rec.status,
                    json
                ])
            })
            .map(|n| n > 0)
            .map_err(|e| e.to_string())
    }

    /// The settings the runs were made with, as stored by the first `rap run`.
    pub fn settings(&self) -> Option<String> {
        self.conn
            .query_row("SELECT value FROM meta WHERE key = 'settings'", [], |r| r.get(0))
            .ok()
    }

    /// Every stored run, in key order.
    pub fn all(&self) -> Result<Vec<RunRecord>, String> {
        let mut stmt = self
            .conn
            .prepare("SELECT record FROM runs ORDER BY scenario, experiment, strategy, trial")
            .map_err(|e| e.to_string())?;
        let rows = stmt
            .query_map([], |r| r.get::<_, String>(0))
            .map_err(|e| e.to_string())?;
        let mut out = Vec::new();
        for row in rows {
            let text = row.map_err(|e| e.to_string())?;
            out.push(serde_json::from_str(&text).map_err(|e| format!("a stored run cannot be read: {e}"))?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_without_runs_give_way_and_settings_with_runs_do_not() {
        let dir = std::env::temp_dir().join(format!("rap-store-settings-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let store = Store::open(&dir.join("r.sqlite")).unwrap();
        store.check_settings("model=a").unwrap();
        // No run stored yet: another model may use the file.
        store.check_settings("model=b").unwrap();
        store
            .conn
            .execute(
                "INSERT INTO runs (scenario, experiment, strategy, trial, status, record) VALUES ('s', 1, 'paper', 1, 'ok', '{}')",
                [],
            )
            .unwrap();
        let err = store.check_settings("model=c").unwrap_err();
        assert!(err.contains("holds runs made with other settings"), "{err}");
        store.check_settings("model=b").unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
