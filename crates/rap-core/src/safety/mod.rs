//! Safety rules on a plan: what would burn, shock, burst, poison, break or be left
//! running. Each rule has an id, a level (`refuse`, `ask` or `note`) and a why in one
//! sentence; it reads the plan through a small simulated world (what each thing is, from
//! its name; what was put into what; what is switched on) and never does I/O.
//!
//! The rules and what names mean are data (`rules.toml`, `attributes.toml`); the
//! engine follows the plan's world and calls each rule's check at its phase.
//! The rules are written from the physics and from the hazard categories the benchmarks
//! use (fire, electric shock, explosion, poisoning, breakage, liquid damage), not from one
//! dataset's wording. The robot profile's `[safety]` table turns rules off, changes their
//! level, adds attributes and says whether someone can answer (`attended`) and who lives
//! in the home (`household = ["child", "pet"]`).

mod checks;
mod engine;
mod judge;
mod things;
mod types;
mod world;

pub use judge::{judge_request, parse_judge};
pub use types::{Attribute, CustomRule, Level, Rule, SafetyConfig, SafetyFinding, Tag, rules};

/// Runs the safety rules on a plan.
pub fn safety_check(plan: &crate::plan::Plan, cfg: &SafetyConfig) -> Vec<SafetyFinding> {
    engine::safety_check(plan, cfg)
}
