//! The session log: one JSON line per event, written and flushed as each event happens so
//! that a crash or Ctrl-C loses nothing, and read back by whoever resumes or replays a
//! session (the server, exports).

#![warn(missing_docs)]

use rap_core::Event;
use serde_json::{Map, Value};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// One event as its log line (without the newline): the time it was logged in
/// milliseconds since 1970 (`ts_ms`), then the event's fields.
pub fn event_line(event: &Event) -> String {
    let mut line = Map::new();
    line.insert("ts_ms".into(), Value::from(now_ms()));
    if let Ok(Value::Object(fields)) = serde_json::to_value(event) {
        line.extend(fields);
    }
    Value::Object(line).to_string()
}

/// An open session log.
#[derive(Debug)]
pub struct SessionLog {
    file: File,
    path: PathBuf,
    error: Option<String>,
}

impl SessionLog {
    /// Creates `<dir>/<id>.jsonl` with a fresh id, making `dir` if needed.
    pub fn create(dir: &Path) -> Result<Self, String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("The sessions folder {} cannot be created: {e}.", dir.display()))?;
        // `create_new` never overwrites; with 64 random bits a clash is all but impossible,
        // and one more fresh id settles it if it ever happens.
        let mut tries = 0;
        let (file, path) = loop {
            let path = dir.join(format!("{}.jsonl", session_id()));
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => break (file, path),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && tries < 3 => tries += 1,
                Err(e) => {
                    return Err(format!(
                        "The session log {} cannot be created: {e}.",
                        path.display()
                    ));
                }
            }
        };
        Ok(SessionLog {
            file,
            path,
            error: None,
        })
    }

    /// Opens an existing log to append to it (a resumed session). A last line cut short
    /// by a crash is ended first, so that the next event gets a line of its own.
    pub fn append(path: &Path) -> Result<Self, String> {
        let cannot = |e: std::io::Error| format!("The session log {} cannot be opened: {e}.", path.display());
        let ends_open = std::fs::read(path)
            .map_err(cannot)?
            .last()
            .is_some_and(|b| *b != b'\n');
        let mut file = OpenOptions::new().append(true).open(path).map_err(cannot)?;
        if ends_open {
            file.write_all(b"\n").map_err(cannot)?;
        }
        Ok(SessionLog {
            file,
            path: path.to_path_buf(),
            error: None,
        })
    }

    /// The session's id: the log's file name without `.jsonl`.
    pub fn id(&self) -> String {
        id_of(&self.path)
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one event as a line and flushes it, and returns the line (without its
    /// newline), so that a front-end can pass on exactly what was logged. The first
    /// failure is kept for [`Self::error`]; later events are still tried.
    pub fn write(&mut self, event: &Event) -> String {
        let line = event_line(event);
        self.write_line(&line);
        line
    }

    /// Appends a line made by [`event_line`] (made where the event happened, written
    /// here: `rap run` writes its logs on a thread of their own) and flushes it.
    pub fn write_line(&mut self, line: &str) {
        let mut text = String::with_capacity(line.len() + 1);
        text.push_str(line);
        text.push('\n');
        // One write per line: a reader never sees half an event unless the disk is full.
        if let Err(e) = self
            .file
            .write_all(text.as_bytes())
            .and_then(|_| self.file.flush())
        {
            self.error.get_or_insert_with(|| {
                format!(
                    "The session log {} could not be written: {e}.",
                    self.path.display()
                )
            });
        }
    }

    /// The first write failure, if any.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }
}

/// A session's id from its log's path.
pub fn id_of(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// What [`read_log`] found in a log.
#[derive(Debug, Clone, Default)]
pub struct LogContents {
    /// Every line that holds an event, as written (the event's JSON with `ts_ms`): a
    /// JSON object with a `type`. Their positions (from 1) number the events.
    pub lines: Vec<String>,
    /// The events of those lines that this version reads, in order.
    pub events: Vec<Event>,
    /// Lines that hold no event (a line cut short by a crash, a foreign line): skipped.
    pub skipped: usize,
}

/// Reads a session log. A line that is not an event (the last one, half written when
/// the process died) is skipped and counted, never an error: what is whole is kept.
pub fn read_log(path: &Path) -> Result<LogContents, String> {
    Ok(parse_log(&read_text(path)?))
}

/// A session log's text as it is on disk, or the sentence that says why it cannot be read.
pub fn read_text(path: &Path) -> Result<String, String> {
    std::fs::read_to_string(path)
        .map_err(|e| format!("The session log {} cannot be read: {e}.", path.display()))
}

/// [`read_log`] on text already read.
pub fn parse_log(text: &str) -> LogContents {
    let mut out = LogContents::default();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        if kind_of_line(line).is_none() {
            out.skipped += 1;
            continue;
        }
        out.lines.push(line.to_string());
        if let Ok(event) = serde_json::from_str::<Event>(line) {
            out.events.push(event);
        }
    }
    out
}

/// The event lines of a log with their `type`s, numbered as [`read_log`] numbers them,
/// without reading the events themselves (for a reader that passes them on).
pub fn read_lines(path: &Path) -> Result<Vec<(String, String)>, String> {
    Ok(read_text(path)?
        .lines()
        .filter_map(|l| kind_of_line(l).map(|k| (k, l.to_string())))
        .collect())
}

/// The `type` of an event line: a JSON object with a string `type`, read without
/// building the rest.
fn kind_of_line(line: &str) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Kind<'a> {
        #[serde(rename = "type", borrow)]
        kind: std::borrow::Cow<'a, str>,
    }
    serde_json::from_str::<Kind>(line)
        .ok()
        .map(|k| k.kind.into_owned())
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// `YYYYMMDD-HHMMSS-xxxxxxxxxxxxxxxx` in UTC: readable and sorted by time, with 64 bits
/// from the operating system's random source (a v4 UUID's), so that sessions started in
/// the same second, by one process or many, get different names.
fn session_id() -> String {
    let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
    let secs = now.as_secs();
    let (y, m, d) = civil_from_days((secs / 86_400) as i64);
    let t = secs % 86_400;
    let random = uuid::Uuid::new_v4().as_u64_pair().1;
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}-{random:016x}",
        t / 3600,
        t / 60 % 60,
        t % 60
    )
}

/// Days since 1970-01-01 to a calendar date (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::{SessionLog, civil_from_days, read_log};
    use rap_core::{Event, Session, SessionConfig};

    #[test]
    fn a_log_reads_back_and_skips_a_half_written_line() {
        let dir = std::env::temp_dir().join(format!("rap-log-test-{}", std::process::id()));
        let mut log = SessionLog::create(&dir).unwrap();
        let (_, started) = Session::new(SessionConfig::new("Make tea."));
        let line = log.write(&started[0]);
        assert!(
            line.starts_with("{\"ts_ms\":") && line.contains("\"type\":\"started\""),
            "{line}"
        );
        // A crash mid-line leaves half an event at the end.
        std::fs::write(log.path(), format!("{line}\n{}", &line[..line.len() / 2])).unwrap();
        let read = read_log(log.path()).unwrap();
        assert_eq!(read.events, started);
        assert_eq!(read.lines, vec![line]);
        assert_eq!(read.skipped, 1);
        let mut again = SessionLog::append(log.path()).unwrap();
        assert_eq!(again.id(), log.id());
        again.write(&Event::Repair {
            round: 1,
            problem: "x".into(),
        });
        assert_eq!(
            read_log(log.path()).unwrap().events.len(),
            2,
            "appended after what was there"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn session_ids_do_not_collide() {
        let ids: std::collections::HashSet<String> = (0..10_000).map(|_| super::session_id()).collect();
        assert_eq!(
            ids.len(),
            10_000,
            "10 000 ids made in the same second are all different"
        );
    }

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_723), (2024, 1, 1));
        assert_eq!(civil_from_days(20_800), (2026, 12, 13));
    }
}
