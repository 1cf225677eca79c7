//! The world check: a RAP run step by step on a simulated world (what each hand holds,
//! where the robot is, which containers are open, which places are known), finding steps
//! that cannot work as written and facts the plan silently assumes. It does not ask the
//! model anything; it is pure and takes microseconds per plan.
//!
//! Conventions, as the paper's and our prompts' examples write RAPs: after `MOVE X` the
//! robot is at X, and the MOVE step's own ROBOT POSITION may be where it starts or X;
//! `GRIPPER_L`/`GRIPPER_R` say what each hand holds *after* the step; PLACE, GIVE and
//! RELEASE empty the hand, POUR keeps the container in it.

mod types;
mod vocabulary;
mod words;
mod world;

use crate::plan::Plan;
pub use types::*;
pub use vocabulary::{ActionKind, Vocabulary};
pub use words::{names, question_aspects, same_subject, same_thing, singular};
use world::World;

/// Runs the check over a plan.
pub fn check(plan: &Plan, vocab: &Vocabulary, known: Known<'_>) -> Vec<Finding> {
    let mut w = World::new(vocab, known);
    for (i, step) in plan.steps.iter().enumerate() {
        w.step(i + 1, step);
    }
    let mut found = w.finish();
    found.retain(|f| !vocab.off.iter().any(|o| o == f.rule.as_str()));
    found
}
