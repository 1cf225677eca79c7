//! The folders and files a test works with.

use serde_json::Value;
use std::path::{Path, PathBuf};

/// A fresh, empty folder for one test: `rap-<kind>-test-<name>-<pid>` in the system's
/// temporary folder (whatever an earlier run left there is removed first).
pub fn temp_dir(kind: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rap-{kind}-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("the temporary folder is writable");
    dir
}

/// A path in the shared folder beside the repository (`../shared/REL`).
pub fn shared(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared")
        .join(rel)
}

/// The events of the one session log in a folder; panics unless there is exactly one.
pub fn log_lines(dir: &Path) -> Vec<Value> {
    let files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a readable folder entry").path())
        .collect();
    assert_eq!(files.len(), 1, "one session log: {files:?}");
    log_of(&files[0])
}

/// The events of one session log, a JSON value a line.
pub fn log_of(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

/// A reply of the parser's corpus (`crates/rap-core/tests/corpus/NAME`): replies in every
/// form models write them, used by more than the parser's tests.
pub fn corpus(name: &str) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../rap-core/tests/corpus")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
