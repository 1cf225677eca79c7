//! How rap is measured: the scenario format, the simulated person who answers from a
//! scenario's facts and the person played by a model, the benchmark task readers
//! (IntroPlan, AmbiK, VirtualHome), the scenario scores, calibration figures and statistics. The loop
//! itself is `rap_core`, which knows nothing of this crate. Pure, like the core: no I/O.

#![warn(missing_docs)]

pub mod calibration;
pub mod model_person;
pub mod scenario;
pub mod score;
pub mod simulated;
pub mod stats;
pub mod tasks;
pub mod virtualhome;

pub use scenario::Scenario;
pub use score::{Score, Scorer, score};
pub use simulated::SimulatedPerson;
