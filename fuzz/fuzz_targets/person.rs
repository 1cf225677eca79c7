//! Any bytes as a model's question to the simulated person of a shared scenario: the
//! question analysis must never panic, and gives each fact at most once.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rap_core::Scenario;
use std::sync::LazyLock;

static PERSON: LazyLock<rap_core::SimulatedPerson> = LazyLock::new(|| {
    let text = include_str!("../../../shared/scenarios/cut-carrots.toml");
    Scenario::from_toml(text).expect("the shared scenario loads").person()
});

fuzz_target!(|data: &[u8]| {
    let question = String::from_utf8_lossy(data);
    let facts = PERSON.facts_for(&question);
    let mut unique = facts.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), facts.len());
    assert_eq!(PERSON.answer_one(&question).is_some(), !facts.is_empty());
});
