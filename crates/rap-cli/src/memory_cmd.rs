//! The household memory from the command line: the flags `rap plan`, `rap serve` and
//! `rap ros` share (`--household`, `--memory`, `--memory-max-age`, `--memory-tokens`),
//! and `rap memory list/show/edit/forget/export/import`.

use crate::Fail;
use clap::{Args, Subcommand};
use comfy_table::{ContentArrangement, Table, presets::UTF8_FULL_CONDENSED};
use rap_core::memory::Memory;
use rap_memory::{Row, Store, parse_age};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

/// Which household's memory a session uses, and how.
#[derive(Debug, Clone, Args)]
pub struct MemoryArgs {
    /// The household whose memory the sessions use and add to.
    #[arg(long, value_name = "NAME", env = "RAP_HOUSEHOLD", default_value = rap_memory::DEFAULT_HOUSEHOLD)]
    pub household: String,
    /// Whether what the person says is remembered and used in later sessions (the file:
    /// memory.sqlite in $RAP_DATA_DIR, else $XDG_DATA_HOME/rap, else ~/.local/share/rap).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub memory: String,
    /// Confirm a remembered fact older than this with the person instead of trusting it
    /// (30d, 12h, 2w; default: no age limit).
    #[arg(long, value_name = "AGE", value_parser = parse_age)]
    pub memory_max_age: Option<Duration>,
    /// Most tokens of remembered facts a prompt carries (the most relevant first).
    #[arg(long, value_name = "N", default_value_t = rap_core::memory::DEFAULT_TOKENS)]
    pub memory_tokens: u32,
}

impl MemoryArgs {
    /// Whether the memory is on.
    pub fn on(&self) -> bool {
        self.memory == "on"
    }

    /// The household's name, checked.
    pub fn household(&self) -> Result<String, Fail> {
        household_name(&self.household)
    }

    /// Opens the memory file when the memory is on (a file that is not rap's memory is a
    /// failure before anything else is done).
    pub fn open(&self) -> Result<Option<Store>, Fail> {
        if !self.on() {
            return Ok(None);
        }
        self.household()?;
        let path = rap_memory::default_path().map_err(|e| Fail(1, format!("{e}.")))?;
        Store::open(&path).map(Some).map_err(|e| Fail(1, format!("{e}.")))
    }

    /// The household's memory as a session starts with it.
    pub fn memory(&self, store: &Store) -> Result<Memory, Fail> {
        store
            .memory(
                &self.household()?,
                rap_memory::now_ms(),
                self.memory_max_age,
                self.memory_tokens,
            )
            .map_err(|e| Fail(1, format!("{e}.")))
    }
}

/// A household name, checked (bad input otherwise).
pub fn household_name(name: &str) -> Result<String, Fail> {
    rap_memory::household_name(name).map_err(|e| Fail(2, format!("{e}.")))
}

/// Arguments of `rap memory`.
#[derive(Debug, Clone, Args)]
pub struct MemoryCmdArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: MemoryAction,
    /// The household.
    #[arg(long, global = true, value_name = "NAME", env = "RAP_HOUSEHOLD", default_value = rap_memory::DEFAULT_HOUSEHOLD)]
    pub household: String,
}

/// What `rap memory` does.
#[derive(Debug, Clone, Subcommand)]
pub enum MemoryAction {
    /// List the household's facts: what each is about, the answer, when and where from.
    List {
        /// As one JSON array.
        #[arg(long)]
        json: bool,
    },
    /// Show one fact with the answers it replaced.
    Show {
        /// The fact's id (from `list`).
        id: i64,
        /// As one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Change a fact's answer (the old one stays in its history).
    Edit {
        /// The fact's id.
        id: i64,
        /// The new answer.
        #[arg(required = true, num_args = 1..)]
        answer: Vec<String>,
    },
    /// Forget a fact and its history, or every fact of the household with --all.
    Forget {
        /// The fact's id.
        #[arg(required_unless_present = "all")]
        id: Option<i64>,
        /// Every fact of the household (at a terminal, after you confirm).
        #[arg(long, conflicts_with = "id")]
        all: bool,
        /// Do not ask before forgetting everything (scripts).
        #[arg(long, requires = "all")]
        yes: bool,
    },
    /// Write the household's facts (with their histories) as JSON.
    Export {
        /// To this file instead of standard output.
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// Add the facts of an export to the household.
    Import {
        /// The export (JSON, from `rap memory export`).
        file: PathBuf,
    },
}

/// Runs `rap memory`.
pub fn run(args: &MemoryCmdArgs) -> i32 {
    match memory(args) {
        Ok(code) => code,
        Err(Fail(code, msg)) => {
            eprintln!("error: {msg}");
            code
        }
    }
}

fn memory(args: &MemoryCmdArgs) -> Result<i32, Fail> {
    let household = household_name(&args.household)?;
    let path = rap_memory::default_path().map_err(|e| Fail(1, format!("{e}.")))?;
    let reads_only = matches!(
        args.action,
        MemoryAction::List { .. } | MemoryAction::Show { .. } | MemoryAction::Export { .. }
    );
    // Reading a memory that was never made makes none.
    let mut store = if reads_only && !path.exists() {
        Store::in_memory()
    } else {
        Store::open(&path)
    }
    .map_err(|e| Fail(1, format!("{e}.")))?;
    let fail = |e: rap_memory::Error| Fail(1, format!("{e}."));
    match &args.action {
        MemoryAction::List { json } => {
            let rows = store.facts(&household).map_err(fail)?;
            if *json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&rows).unwrap_or_else(|_| "[]".into())
                );
            } else if rows.is_empty() {
                // A typo in --household looks the same as a new household: say which
                // households there are.
                let others: Vec<String> = store
                    .households()
                    .map_err(fail)?
                    .into_iter()
                    .map(|(h, n)| format!("{h} ({n})"))
                    .collect();
                match others.is_empty() {
                    true => outln!("The household {household} remembers nothing yet."),
                    false => outln!(
                        "The household {household} remembers nothing yet; the households with facts: {}.",
                        others.join(", ")
                    ),
                }
            } else {
                outln!("{}", facts_table(&rows));
            }
        }
        MemoryAction::Show { id, json } => {
            let Some(row) = store.get(&household, *id).map_err(fail)? else {
                return Err(no_fact(*id, &household));
            };
            let history = store.history(&household, *id).map_err(fail)?;
            if *json {
                let mut v = serde_json::to_value(&row).unwrap_or_default();
                v["history"] = serde_json::to_value(&history).unwrap_or_default();
                outln!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            } else {
                outln!("Fact {} of {household} ({}):", row.id, row.status);
                outln!("  about:    {}", row.about());
                outln!("  question: {}", row.question);
                outln!("  answer:   {}", row.answer);
                outln!("  said:     {} in {} ({})", row.said, row.session, row.source);
                outln!(
                    "  used:     {} time{}",
                    row.uses,
                    if row.uses == 1 { "" } else { "s" }
                );
                for h in &history {
                    outln!("  before:   {} ({}, {})", h.answer, h.said, h.session);
                }
            }
        }
        MemoryAction::Edit { id, answer } => {
            let answer = answer.join(" ");
            match store.edit(&household, *id, &answer, "rap memory edit") {
                Ok(Some(_)) => eprintln!("Fact {id} now says {answer:?} (the old answer is in its history)."),
                Ok(None) => return Err(no_fact(*id, &household)),
                Err(e) if answer.trim().is_empty() => return Err(Fail(2, format!("{e}."))),
                Err(e) => return Err(fail(e)),
            }
        }
        MemoryAction::Forget { id, all, yes } => {
            if *all {
                // At a terminal, everything goes only after a yes, as `rm -i` asks.
                if !*yes && std::io::stdin().is_terminal() {
                    let n = store.facts(&household).map_err(fail)?.len();
                    eprint!("Forget all {n} fact(s) of {household}, with their history? [y/N] ");
                    let mut line = String::new();
                    let _ = std::io::stdin().read_line(&mut line);
                    if !matches!(line.trim().to_lowercase().as_str(), "y" | "yes") {
                        eprintln!("Nothing forgotten.");
                        return Ok(1);
                    }
                }
                let n = store.forget_all(&household).map_err(fail)?;
                eprintln!(
                    "Forgot everything of {household} ({n} fact{} with history).",
                    if n == 1 { "" } else { "s" }
                );
            } else if let Some(id) = id {
                if !store.forget(&household, *id).map_err(fail)? {
                    return Err(no_fact(*id, &household));
                }
                eprintln!("Forgot fact {id} and its history.");
            }
        }
        MemoryAction::Export { output } => {
            let v = store.export(&household).map_err(fail)?;
            let text = serde_json::to_string_pretty(&v).unwrap_or_default();
            match output {
                Some(p) => {
                    std::fs::write(p, text + "\n").map_err(|e| {
                        Fail(1, format!("The export {} cannot be written: {e}.", p.display()))
                    })?;
                    eprintln!("Wrote {}.", p.display());
                }
                None => outln!("{text}"),
            }
        }
        MemoryAction::Import { file } => {
            let text = std::fs::read_to_string(file)
                .map_err(|e| Fail(2, format!("The export {} cannot be read: {e}.", file.display())))?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| Fail(2, format!("{} is not JSON: {e}.", file.display())))?;
            let done = store
                .import(&household, &v)
                .map_err(|e| Fail(2, format!("{}: {e}.", file.display())))?;
            eprintln!("Imported into {household}: {}.", done.summary());
        }
    }
    Ok(0)
}

fn no_fact(id: i64, household: &str) -> Fail {
    Fail(
        2,
        format!("The household {household} has no fact {id}: `rap memory list` shows the ids."),
    )
}

/// The facts as a table for people.
fn facts_table(rows: &[Row]) -> String {
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED);
    t.set_content_arrangement(ContentArrangement::Disabled);
    t.set_header(["id", "about", "question", "answer", "said", "session", "used"]);
    for r in rows {
        t.add_row([
            r.id.to_string(),
            r.about(),
            r.question.clone(),
            r.answer.clone(),
            r.said.clone(),
            r.session.clone(),
            r.uses.to_string(),
        ]);
    }
    t.to_string()
}
