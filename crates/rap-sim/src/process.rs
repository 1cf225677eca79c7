//! The executor's process: started once, one JSON request a line in, one answer a line
//! out. Its standard error is kept (the last lines) to say why it died.

use crate::SimError;
use rap_core::{Execution, Plan, Setting, Simulator, SimulatorError};
use rap_eval::virtualhome::{VhRun, VhTask};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex};

/// The bridge program, run with `python -c` so that nothing of ours sits in the
/// environment to go stale.
const BRIDGE: &str = include_str!("virtualhome_bridge.py");

/// VirtualHome's executor in its own process.
pub struct VirtualHome {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    stderr: Arc<Mutex<Vec<u8>>>,
    tasks: HashMap<String, VhTask>,
}

impl VirtualHome {
    /// Starts the executor of the environment `rap sim setup` made.
    pub fn start() -> Result<Self, SimError> {
        let python = crate::setup::installed(&crate::setup::env_dir())?;
        let mut sim = Self::start_with(&python)?;
        sim.hello()?;
        Ok(sim)
    }

    /// Starts the bridge with this Python (one that has `virtualhome_eval`).
    pub fn start_with(python: &Path) -> Result<Self, SimError> {
        let spawn = || {
            Command::new(python)
                .args(["-u", "-c", BRIDGE])
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
        };
        // A program written a moment ago can be "busy" (ETXTBSY) while another thread's
        // child, forked before it closed, still holds it open: that passes, so try again.
        let mut tries = 0;
        let mut child = loop {
            match spawn() {
                Err(e) if e.raw_os_error() == Some(26) && tries < 20 => {
                    tries += 1;
                    std::thread::sleep(std::time::Duration::from_millis(25));
                }
                other => {
                    break other.map_err(|e| {
                        SimError::Died(format!("could not start ({}: {e})", python.display()))
                    })?;
                }
            }
        };
        let (Some(stdin), Some(stdout), Some(mut err)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            return Err(SimError::Died("has no pipes".into()));
        };
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let keep = stderr.clone();
        // The executor prints as it works; only the end is kept, to say why it died.
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                if let Ok(mut k) = keep.lock() {
                    k.extend_from_slice(&buf[..n]);
                    let len = k.len();
                    if len > 16_384 {
                        k.drain(..len - 8_192);
                    }
                }
            }
        });
        Ok(VirtualHome {
            child,
            stdin,
            stdout: BufReader::new(stdout),
            stderr,
            tasks: HashMap::new(),
        })
    }

    /// The executor's version and task count, in words.
    pub fn hello(&mut self) -> Result<String, SimError> {
        let v = self.request(json!({"op": "hello"}))?;
        Ok(format!(
            "{}, {} tasks",
            v["version"].as_str().unwrap_or("?"),
            v["tasks"].as_u64().unwrap_or(0)
        ))
    }

    /// One task, read once a run.
    pub fn task(&mut self, id: &str) -> Result<&VhTask, SimError> {
        if !self.tasks.contains_key(id) {
            let v = self.request(json!({"op": "task", "id": id}))?;
            let task: VhTask = serde_json::from_value(v["task"].clone())
                .map_err(|e| SimError::Died(format!("sent a task that cannot be read ({e})")))?;
            self.tasks.insert(id.to_string(), task);
        }
        Ok(&self.tasks[id])
    }

    /// Runs script lines from the task's initial state.
    pub fn run_script(&mut self, id: &str, script: &[String]) -> Result<VhRun, SimError> {
        let v = self.request(json!({"op": "execute", "id": id, "script": script}))?;
        serde_json::from_value(v)
            .map_err(|e| SimError::Died(format!("sent a result that cannot be read ({e})")))
    }

    fn request(&mut self, request: Value) -> Result<Value, SimError> {
        let died = |s: &Self, what: &str| {
            let tail = s.stderr_tail();
            SimError::Died(if tail.is_empty() {
                what.to_string()
            } else {
                format!("{what}: {tail}")
            })
        };
        let line = format!("{request}\n");
        if self
            .stdin
            .write_all(line.as_bytes())
            .and_then(|_| self.stdin.flush())
            .is_err()
        {
            return Err(died(self, "ended"));
        }
        let mut answer = String::new();
        match self.stdout.read_line(&mut answer) {
            Ok(0) | Err(_) => {
                // Let the stderr reader catch the last words.
                let _ = self.child.wait();
                std::thread::sleep(std::time::Duration::from_millis(50));
                return Err(died(self, "ended"));
            }
            Ok(_) => {}
        }
        let v: Value = serde_json::from_str(&answer)
            .map_err(|_| SimError::Died(format!("sent a line that is not JSON: {:.200}", answer.trim())))?;
        if v["ok"].as_bool() == Some(true) {
            Ok(v)
        } else {
            Err(SimError::Refused(
                v["error"]
                    .as_str()
                    .unwrap_or("the simulator refused the request")
                    .to_string(),
            ))
        }
    }

    fn stderr_tail(&self) -> String {
        let bytes = self.stderr.lock().map(|b| b.clone()).unwrap_or_default();
        let text = String::from_utf8_lossy(&bytes);
        text.lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .map(|l| l.trim().chars().take(300).collect())
            .unwrap_or_default()
    }
}

impl Drop for VirtualHome {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Simulator for VirtualHome {
    fn describe(&self) -> String {
        "VirtualHome (EAI's evolving-graph executor, eai-eval 1.0.5)".into()
    }

    fn tasks(&mut self) -> Result<Vec<(String, String)>, SimulatorError> {
        let v = self.request(json!({"op": "tasks"}))?;
        Ok(v["tasks"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|t| {
                        (
                            t["id"].as_str().unwrap_or("").to_string(),
                            t["name"].as_str().unwrap_or("").to_string(),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default())
    }

    fn setting(&mut self, task: &str) -> Result<Setting, SimulatorError> {
        let t = self.task(task)?;
        Ok(Setting {
            command: format!("{}.", t.name),
            scene: t.scene_text(),
            profile: rap_eval::virtualhome::profile(),
        })
    }

    fn execute(&mut self, task: &str, plan: &Plan) -> Result<Execution, SimulatorError> {
        let t = self.task(task)?.clone();
        match t.to_script(plan) {
            Err(ungrounded) => Ok(t.not_run(&ungrounded)),
            Ok(_) if plan.steps.is_empty() => Err(SimulatorError {
                message: "the plan has no steps".into(),
                bad_input: true,
            }),
            Ok(script) => {
                let run = self.run_script(task, &script)?;
                Ok(t.execution(plan, &run))
            }
        }
    }
}
