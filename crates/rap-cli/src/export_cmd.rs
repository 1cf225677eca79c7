//! `rap export`: a finished plan (a RAP, a `rap plan --json` result or a session log) as
//! a file robot software loads.

use rap_export::{Format, export, plan_from_text};
use std::path::PathBuf;

/// Arguments of `rap export`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// A RAP (JSON list), a `rap plan --json` result, or a session log (.jsonl).
    pub file: PathBuf,
    /// `bt`: BehaviorTree.CPP v4 XML; `json`: the plan in an envelope with the command,
    /// the answers and the model (`rap schema --envelope` describes it).
    #[arg(long = "to", value_parser = ["bt", "json"])]
    pub to: String,
    /// Write here instead of standard output.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: Option<PathBuf>,
}

/// Writes the export; exit 1 when the file cannot be read or holds no finished plan.
pub fn run(args: &ExportArgs) -> i32 {
    let text = match std::fs::read_to_string(&args.file) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {} cannot be read: {e}.", args.file.display());
            return 1;
        }
    };
    let source = match plan_from_text(&text) {
        Ok(s) => s,
        Err(why) => {
            eprintln!("error: {} cannot be exported: {why}.", args.file.display());
            return 1;
        }
    };
    let format: Format = args.to.parse().unwrap_or(Format::Json);
    let out = export(source, format);
    match &args.output {
        Some(path) => match std::fs::write(path, out) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {} cannot be written: {e}.", path.display());
                1
            }
        },
        None => {
            print!("{out}");
            0
        }
    }
}
