//! rap's simulators: a plan executed in a world nobody here wrote. VirtualHome's
//! evolving-graph executor, as EAI (`eai-eval` 1.0.5) ships it, lives in a Python
//! environment of its own in rap's cache folder ([`setup`], `rap sim setup`) and runs
//! as one long-lived process a run ([`VirtualHome`]), spoken to in JSON lines by one
//! small program of ours (`src/virtualhome_bridge.py`). Front-ends hold it as the core's
//! [`Simulator`] trait, so another simulator can be added the same way.

#![warn(missing_docs)]

mod process;
pub mod setup;

pub use process::VirtualHome;
pub use rap_core::{Setting, Simulator, SimulatorError};

/// A simulator failure, one sentence each.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimError {
    /// The simulator's environment is not set up.
    #[error("the VirtualHome simulator is not set up ({0}): run `rap sim setup` first")]
    Missing(String),
    /// The simulator process could not start or ended.
    #[error("the simulator process {0}")]
    Died(String),
    /// The simulator answered that a request cannot be done (an unknown task).
    #[error("{0}")]
    Refused(String),
    /// Setting it up failed.
    #[error("{0}")]
    Setup(String),
}

impl From<SimError> for SimulatorError {
    fn from(e: SimError) -> Self {
        SimulatorError {
            bad_input: e.is_bad_input(),
            message: e.to_string(),
        }
    }
}

impl SimError {
    /// Whether the input was at fault (an unknown task), not the simulator.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, SimError::Refused(_))
    }
}
