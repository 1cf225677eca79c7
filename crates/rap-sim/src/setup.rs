//! `rap sim setup`: the executor's Python environment, made once in rap's cache folder
//! (a venv with `eai-eval==1.0.5` and `numpy`, both pinned with their hashes and
//! installed without their other declared dependencies, which only EAI's other
//! benchmarks and its LLM calls use).

use crate::SimError;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The pinned packages, with the SHA-256 of every wheel pip may pick (numpy for CPython
/// 3.10 to 3.13 on x86-64 and ARM64 Linux).
pub const REQUIREMENTS: &str = "\
eai-eval==1.0.5 --hash=sha256:fe09f2a84cfb2451e111d02a2fa57e18797e747b73de23cb036d0d4e6502099f
numpy==2.2.6 \\
  --hash=sha256:fc7b73d02efb0e18c000e9ad8b83480dfcd5dfd11065997ed4c6747470ae8915 \\
  --hash=sha256:efd28d4e9cd7d7a8d39074a4d44c63eda73401580c5c76acda2ce969e0a38e83 \\
  --hash=sha256:ba10f8411898fc418a521833e014a77d3ca01c15b0c6cdcce6a0d2897e6dbbdf \\
  --hash=sha256:b64d8d4d17135e00c8e346e0a738deb17e754230d7e0810ac5012750bbd85a5a \\
  --hash=sha256:fd83c01228a688733f1ded5201c678f0c53ecc1006ffbc404db9f7a899ac6249 \\
  --hash=sha256:f2618db89be1b4e05f7a1a847a9c1c0abd63e63a1607d892dd54668dd92faf87 \\
  --hash=sha256:1bc23a79bfabc5d056d106f9befb8d50c31ced2fbc70eedb8155aec74a45798f \\
  --hash=sha256:f92729c95468a2f4f15e9bb94c432a9229d0d50de67304399627a943201baa2f
";

/// The marker written when the environment is complete; its text names what is in it.
const READY: &str = "rap-sim eai-eval==1.0.5 numpy==2.2.6\n";

/// rap's cache folder: `$RAP_CACHE_DIR`, else `$XDG_CACHE_HOME/rap`, else `~/.cache/rap`
/// (as the embedded model's).
pub fn cache_dir() -> PathBuf {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    var("RAP_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("rap")))
        .or_else(|| var("HOME").map(|h| h.join(".cache/rap")))
        .unwrap_or_else(|| PathBuf::from(".cache/rap"))
}

/// Where the environment lives.
pub fn env_dir() -> PathBuf {
    cache_dir().join("sim").join("virtualhome-eai-1.0.5")
}

/// The environment's Python, when the environment is complete.
pub fn installed(dir: &Path) -> Result<PathBuf, SimError> {
    let python = dir.join("bin").join("python");
    match std::fs::read_to_string(dir.join(".rap-ready")) {
        Ok(text) if text == READY && python.exists() => Ok(python),
        Ok(_) => Err(SimError::Missing(format!(
            "{} is from another version of rap",
            dir.display()
        ))),
        Err(_) => Err(SimError::Missing(format!("{} does not exist", dir.display()))),
    }
}

/// Makes the environment in `dir` unless it is complete already, saying each stage on
/// `progress`; returns its Python. A failed set-up leaves nothing half made under `dir`.
pub fn setup(dir: &Path, python: &str, progress: &mut dyn FnMut(&str)) -> Result<PathBuf, SimError> {
    if let Ok(p) = installed(dir) {
        progress(&format!(
            "The VirtualHome simulator is set up already in {}.",
            dir.display()
        ));
        return Ok(p);
    }
    let fail = |m: String| SimError::Setup(m);
    let version = Command::new(python)
        .args(["-c", "import sys; print('%d.%d' % sys.version_info[:2])"])
        .output()
        .map_err(|_| fail(format!("{python} cannot be run: install Python 3.10 to 3.13 (Debian: apt-get install python3 python3-venv) or name one with RAP_PYTHON, and run rap sim setup again")))?;
    let version = String::from_utf8_lossy(&version.stdout).trim().to_string();
    if !["3.10", "3.11", "3.12", "3.13"].contains(&version.as_str()) {
        return Err(fail(format!(
            "{python} is Python {version}; the executor's pinned numpy needs 3.10 to 3.13: name another with RAP_PYTHON and run rap sim setup again"
        )));
    }
    let parent = dir.parent().unwrap_or(dir);
    std::fs::create_dir_all(parent).map_err(|e| {
        fail(format!(
            "cannot make {}: {e}: set RAP_CACHE_DIR to a writable folder",
            parent.display()
        ))
    })?;
    let part = dir.with_file_name(format!(
        "{}.part",
        dir.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    let _ = std::fs::remove_dir_all(&part);
    progress(&format!(
        "Making a Python {version} environment in {}.",
        dir.display()
    ));
    let made = Command::new(python)
        .args(["-m", "venv"])
        .arg(&part)
        .stdout(Stdio::null())
        .output()
        .map_err(|e| fail(format!("{python} -m venv failed: {e}")))?;
    if !made.status.success() {
        let _ = std::fs::remove_dir_all(&part);
        let err = String::from_utf8_lossy(&made.stderr);
        let why = if err.contains("ensurepip") {
            "Python's venv module is missing (Debian: apt-get install python3-venv)".to_string()
        } else {
            last_line(&err)
        };
        return Err(fail(format!(
            "could not make the environment: {why}; then run rap sim setup again"
        )));
    }
    let req = part.join("requirements.txt");
    std::fs::write(&req, REQUIREMENTS).map_err(|e| fail(format!("cannot write {}: {e}", req.display())))?;
    progress(
        "Fetching eai-eval 1.0.5 (27 MB; about 390 MB unpacked) and numpy 2.2.6 from PyPI, checked against their SHA-256.",
    );
    let py = part.join("bin").join("python");
    let pip = Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--require-hashes",
            "--only-binary=:all:",
        ])
        .args([
            "--disable-pip-version-check",
            "--no-input",
            "--progress-bar",
            "on",
            "-r",
        ])
        .arg(&req)
        .stdout(Stdio::inherit())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| fail(format!("pip could not start: {e}")))?;
    if !pip.status.success() {
        let _ = std::fs::remove_dir_all(&part);
        let err = String::from_utf8_lossy(&pip.stderr);
        let why = if err.contains("HASH") || err.contains("hash") {
            "a downloaded package does not have its pinned SHA-256; nothing was installed".to_string()
        } else if err.contains("No matching distribution") || err.contains("Could not find a version") {
            format!("PyPI has no wheel of the pinned packages for this machine's Python {version}")
        } else if err.contains("connection") || err.contains("Connection") || err.contains("resolve") {
            "PyPI cannot be reached (no network?)".to_string()
        } else {
            last_line(&err)
        };
        return Err(fail(format!(
            "could not install the executor: {why}; then run rap sim setup again"
        )));
    }
    progress("Checking that the executor loads its 342 tasks.");
    let mut sim = crate::VirtualHome::start_with(&py)
        .map_err(|e| fail(format!("the installed executor does not start: {e}")))?;
    let hello = sim
        .hello()
        .map_err(|e| fail(format!("the installed executor does not answer: {e}")))?;
    drop(sim);
    std::fs::write(part.join(".rap-ready"), READY)
        .map_err(|e| fail(format!("cannot write in {}: {e}", part.display())))?;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::rename(&part, dir).map_err(|e| {
        fail(format!(
            "cannot move {} to {}: {e}",
            part.display(),
            dir.display()
        ))
    })?;
    progress(&format!(
        "The VirtualHome simulator is ready in {} ({hello}).",
        dir.display()
    ));
    installed(dir)
}

fn last_line(text: &str) -> String {
    text.lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("it failed")
        .trim()
        .to_string()
}
