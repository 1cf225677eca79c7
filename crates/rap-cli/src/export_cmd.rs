//! `rap export`: a finished plan (a RAP, a `rap plan --json` result or a session log) as
//! files robot software loads.

use rap_export::{Approval, Format, export, plan_from_text, write_export};
use std::path::PathBuf;

/// Arguments of `rap export`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// A RAP (JSON list), a `rap plan --json` result, or a session log (.jsonl).
    pub file: PathBuf,
    /// `bt`: BehaviorTree.CPP v4 XML; `json`: the plan in an envelope with the command,
    /// the answers and the model (`rap schema --envelope` describes it); `pddl`: a
    /// domain, a problem and the plan (needs -o FOLDER).
    #[arg(long = "to", value_parser = ["bt", "json", "pddl"])]
    pub to: String,
    /// Write here instead of standard output: a file, or for `pddl` a folder that gets
    /// domain.pddl, problem.pddl and plan.pddl.
    #[arg(short = 'o', long = "output", value_name = "FILE|DIR")]
    pub output: Option<PathBuf>,
    /// The robot profile whose vocabulary gives PDDL's actions their kinds.
    #[arg(long, value_name = "FILE")]
    pub profile: Option<PathBuf>,
    /// Export a session's final plan that nobody reviewed, taking it as it is (a plan
    /// rejected at review is never exported).
    #[arg(long)]
    pub yes: bool,
}

/// Writes the export; exit 2 for bad input (a flag, a file that cannot be read or holds
/// no finished plan), 1 when the plan may not leave (unreviewed without --yes, rejected)
/// or the output cannot be written.
pub fn run(args: &ExportArgs) -> i32 {
    match export_file(args) {
        Ok(()) => 0,
        Err(crate::Fail(code, msg)) => {
            eprintln!("error: {msg}");
            code
        }
    }
}

fn export_file(args: &ExportArgs) -> Result<(), crate::Fail> {
    let format: Format = args.to.parse().map_err(|e| crate::Fail(2, format!("{e}.")))?;
    if format.is_folder() && args.output.is_none() {
        return Err(crate::Fail(
            2,
            "--to pddl writes three files: name their folder with -o DIR.".into(),
        ));
    }
    let profile = crate::read_profile(args.profile.as_deref())?;
    let vocab = profile.vocabulary.clone();
    let name = args.file.display();
    let text = std::fs::read_to_string(&args.file)
        .map_err(|e| crate::Fail(2, format!("{name} cannot be read: {e}.")))?;
    let source =
        plan_from_text(&text).map_err(|why| crate::Fail(2, format!("{name} cannot be exported: {why}.")))?;
    // The review gate, as `rap plan --export` keeps it: nothing leaves unapproved.
    match source.approval {
        Approval::Rejected => {
            return Err(crate::Fail(
                1,
                format!("The plan in {name} was rejected at review: it is not exported."),
            ));
        }
        Approval::NotReviewed if !args.yes => {
            return Err(crate::Fail(
                1,
                format!(
                    "The plan in {name} was never reviewed: review it (rap plan --review, or rap serve) or add --yes to export it as it is."
                ),
            ));
        }
        Approval::NotReviewed => {
            eprintln!("The plan in {name} was never reviewed; exported as it is (--yes).");
            // Nobody saw what the safety rules say about it: say it here.
            let acting: Vec<String> = rap_core::safety::safety_check(&source.plan, &profile.safety)
                .into_iter()
                .filter(|f| f.level >= rap_core::safety::Level::Ask)
                .map(|f| f.message)
                .collect();
            if !acting.is_empty() {
                eprintln!(
                    "warning: nobody reviewed what the safety rules find in it ({}): {}",
                    acting.len(),
                    acting.join("; ")
                );
            }
        }
        Approval::Approved | Approval::NotApplicable => {}
    }
    match &args.output {
        Some(path) => {
            let written = write_export(source, format, &vocab, path).map_err(|m| crate::Fail(1, m))?;
            eprintln!("Wrote {}.", crate::render::paths(&written));
            Ok(())
        }
        None => {
            for (_, text) in export(source, format, &vocab) {
                out!("{text}");
            }
            Ok(())
        }
    }
}
