//! The household memory on disk: facts kept, replaced with history, confirmed, used,
//! forgotten, exported and imported; concurrent writers; files that are not ours.

use rap_core::facts::fact_of;
use rap_core::learn::{Change, Learned, Source};
use rap_memory::{Store, data_dir, parse_age};
use std::time::Duration;

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("rap-memory-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir.join("data").join("memory.sqlite")
}

fn learn(question: &str, answer: &str) -> Change {
    Change::Learn(Learned {
        question: question.into(),
        answer: answer.into(),
        fact: fact_of(question),
        source: Source::Answer,
    })
}

const DAY: i64 = 86_400_000;

#[test]
fn facts_are_kept_replaced_with_history_and_confirmed_when_changed_or_old() {
    let path = temp("keep");
    let mut store = Store::open(&path).unwrap();
    store
        .apply(
            "home",
            "s1",
            1_000,
            &learn("Where are the eggs?", "In the fridge."),
        )
        .unwrap();
    store
        .apply("home", "s1", 1_000, &learn("How many eggs?", "Two."))
        .unwrap();
    store
        .apply(
            "cabin",
            "s9",
            1_000,
            &learn("Where are the eggs?", "In the cellar."),
        )
        .unwrap();
    drop(store);

    // Reopened: the facts are there, per household, with their source session.
    let mut store = Store::open(&path).unwrap();
    let facts = store.facts("home").unwrap();
    assert_eq!(facts.len(), 2);
    assert_eq!(
        (facts[0].answer.as_str(), facts[0].session.as_str()),
        ("In the fridge.", "s1")
    );
    assert_eq!(store.facts("cabin").unwrap().len(), 1, "households are apart");

    // The same answer again is no change; another answer replaces and is confirmed once.
    store
        .apply(
            "home",
            "s2",
            2_000,
            &learn("Where are the eggs kept?", "in the fridge"),
        )
        .unwrap();
    let m = store.memory("home", 3_000, None, 400).unwrap();
    assert!(m.facts.iter().all(|f| f.trusted()), "{m:?}");
    store
        .apply(
            "home",
            "s3",
            4_000,
            &learn("Where are the eggs?", "In the pantry now."),
        )
        .unwrap();
    let facts = store.facts("home").unwrap();
    assert_eq!(facts.len(), 2, "replaced, not added");
    let eggs = facts.iter().find(|f| f.answer == "In the pantry now.").unwrap();
    assert!(eggs.changed);
    let history = store.history("home", eggs.id).unwrap();
    assert_eq!(
        history.len(),
        2,
        "both earlier answers stay as history: {history:?}"
    );
    assert_eq!(history[0].answer, "in the fridge");
    assert_eq!(history[0].status, "replaced");
    let m = store.memory("home", 5_000, None, 400).unwrap();
    let f = m.get(eggs.id).unwrap();
    assert_eq!(f.confirm.as_deref(), Some("MASTER changed it last time"));
    store
        .apply("home", "s4", 6_000, &Change::Confirmed(eggs.id))
        .unwrap();
    let m = store.memory("home", 7_000, None, 400).unwrap();
    assert!(m.get(eggs.id).unwrap().trusted(), "confirmed: trusted again");

    // Older than the maximum age: confirmed rather than trusted.
    let m = store
        .memory(
            "home",
            7_000 + 40 * DAY,
            Some(Duration::from_secs(30 * 86_400)),
            400,
        )
        .unwrap();
    assert_eq!(
        m.get(eggs.id).unwrap().confirm.as_deref(),
        Some("it was said 40 days ago")
    );

    // Uses are counted; a correction replaces; a withdrawal leaves no current fact.
    let two = facts.iter().find(|f| f.answer == "Two.").unwrap().id;
    store.apply("home", "s5", 8_000, &Change::Used(two)).unwrap();
    store.apply("home", "s5", 8_000, &Change::Used(two)).unwrap();
    assert_eq!(store.get("home", two).unwrap().unwrap().uses, 2);
    store
        .apply(
            "home",
            "s6",
            9_000,
            &Change::Corrected {
                id: two,
                answer: "Three.".into(),
            },
        )
        .unwrap();
    let three = store
        .facts("home")
        .unwrap()
        .into_iter()
        .find(|f| f.answer == "Three.")
        .unwrap();
    assert_eq!(three.question, "How many eggs?");
    assert_eq!(store.history("home", three.id).unwrap()[0].answer, "Two.");
    store
        .apply("home", "s7", 9_500, &Change::Withdrawn(three.id))
        .unwrap();
    assert!(store.facts("home").unwrap().iter().all(|f| f.id != three.id));

    // Edit by hand (not marked changed), forget one with its history, forget all.
    let new = store
        .edit("home", eggs.id, "Second shelf of the fridge.", "rap memory edit")
        .unwrap()
        .unwrap();
    assert!(!store.get("home", new).unwrap().unwrap().changed);
    assert_eq!(store.edit("home", 9_999, "x", "t").unwrap(), None);
    assert!(
        store.edit("home", new, "  ", "t").is_err(),
        "an empty answer is no fact"
    );
    assert!(store.forget("home", new).unwrap());
    assert!(
        store.history("home", new).unwrap().is_empty(),
        "its history went with it"
    );
    assert!(!store.forget("home", new).unwrap());
    assert_eq!(store.forget_all("cabin").unwrap(), 1);
    assert!(store.facts("cabin").unwrap().is_empty());
}

#[test]
fn export_and_import_carry_facts_between_households_and_machines() {
    let mut a = Store::in_memory().unwrap();
    a.apply(
        "home",
        "s1",
        1_000,
        &learn("Where are the eggs?", "In the fridge."),
    )
    .unwrap();
    a.apply(
        "home",
        "s1",
        2_000,
        &learn("Where are the eggs?", "In the pantry."),
    )
    .unwrap();
    let export = a.export("home").unwrap();
    assert_eq!(export["format"], rap_memory::FORMAT);
    assert_eq!(export["facts"].as_array().unwrap().len(), 1);
    assert_eq!(export["facts"][0]["history"][0]["answer"], "In the fridge.");
    let mut b = Store::in_memory().unwrap();
    assert_eq!(b.import("flat", &export).unwrap().added, 1);
    let again = b.import("flat", &export).unwrap();
    assert_eq!(
        (again.added, again.known),
        (0, 1),
        "the same fact is not added twice"
    );
    let got = b.facts("flat").unwrap();
    assert_eq!(
        (
            got[0].answer.as_str(),
            got[0].session.as_str(),
            got[0].source.as_str()
        ),
        ("In the pantry.", "s1", "import")
    );
    let err = b.import("flat", &serde_json::json!({"facts": []})).unwrap_err();
    assert!(err.0.contains("not an export"), "{err}");
    let err = b
        .import(
            "flat",
            &serde_json::json!({"format": rap_memory::FORMAT, "facts": [{"question": "Where?"}]}),
        )
        .unwrap_err();
    assert!(err.0.contains("fact 1"), "{err}");
}

#[test]
fn an_older_export_never_replaces_what_was_said_since() {
    let mut a = Store::in_memory().unwrap();
    a.apply(
        "home",
        "s1",
        1_000,
        &learn("Where are the eggs?", "In the fridge."),
    )
    .unwrap();
    let old = a.export("home").unwrap();
    a.apply(
        "home",
        "s2",
        2_000,
        &learn("Where are the eggs?", "No, in the pantry now."),
    )
    .unwrap();
    // The old export comes back: the newer answer stands, and the import says so.
    let done = a.import("home", &old).unwrap();
    assert_eq!(
        (done.added, done.replaced, done.known, done.older),
        (0, 0, 0, 1),
        "{done:?}"
    );
    assert_eq!(
        done.summary(),
        "0 added, 1 older than what is known now (left out)"
    );
    let now = a.facts("home").unwrap();
    assert_eq!(now.len(), 1);
    assert_eq!(now[0].answer, "No, in the pantry now.");
    // A newer export replaces, and a fact about something else is added.
    let mut b = Store::in_memory().unwrap();
    b.apply("home", "s0", 500, &learn("Where are the eggs?", "In the basket."))
        .unwrap();
    let mut newer = a.export("home").unwrap();
    newer["facts"].as_array_mut().unwrap().push(serde_json::json!({
        "question": "Which pan should I use?", "answer": "The small one.", "said_ms": 3_000
    }));
    let done = b.import("home", &newer).unwrap();
    assert_eq!((done.added, done.replaced, done.older), (1, 1, 0), "{done:?}");
    assert_eq!(done.summary(), "1 added, 1 replaced an older answer");
    let answers: Vec<String> = b.facts("home").unwrap().into_iter().map(|r| r.answer).collect();
    assert!(
        answers.contains(&"No, in the pantry now.".to_string())
            && !answers.contains(&"In the basket.".to_string()),
        "{answers:?}"
    );
}

#[test]
fn concurrent_writers_lose_nothing() {
    let path = temp("concurrent");
    drop(Store::open(&path).unwrap());
    let writers: Vec<_> = (0..4)
        .map(|w| {
            let path = path.clone();
            std::thread::spawn(move || {
                let mut store = Store::open(&path).unwrap();
                for i in 0..25 {
                    let q = format!(
                        "Where is the thing{}x{}?",
                        ["a", "b", "c", "d"][w],
                        "y".repeat(i + 1)
                    );
                    store
                        .apply("home", &format!("w{w}"), i as i64, &learn(&q, "There."))
                        .unwrap();
                }
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    assert_eq!(Store::open(&path).unwrap().facts("home").unwrap().len(), 100);
}

#[cfg(unix)]
#[test]
fn the_file_is_readable_by_its_owner_only() {
    use std::os::unix::fs::PermissionsExt;
    let path = temp("private");
    Store::open(&path).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    let dir = std::fs::metadata(path.parent().unwrap())
        .unwrap()
        .permissions()
        .mode()
        & 0o777;
    assert_eq!(dir, 0o700);
}

#[test]
fn a_damaged_or_foreign_file_is_refused_and_left_as_it_is() {
    let path = temp("damaged");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let garbage = b"this is not a database, it is a shopping list: eggs, milk".repeat(100);
    std::fs::write(&path, &garbage).unwrap();
    let err = Store::open(&path).err().expect("refused");
    assert!(err.0.contains("is not rap's household memory"), "{err}");
    assert!(err.0.contains("--memory off"), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), garbage, "nothing lost");

    let path = temp("foreign");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let other = rusqlite::Connection::open(&path).unwrap();
    other
        .execute_batch("CREATE TABLE recipes (name TEXT); INSERT INTO recipes VALUES ('omelette');")
        .unwrap();
    drop(other);
    let before = std::fs::read(&path).unwrap();
    let err = Store::open(&path).err().expect("refused");
    assert!(
        err.0
            .contains("an SQLite database but not rap's household memory"),
        "{err}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), before, "left as it is");
}

#[test]
fn the_data_folder_follows_the_environment() {
    let env = |vars: &'static [(&'static str, &'static str)]| {
        move |k: &str| vars.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
    };
    assert_eq!(
        data_dir(env(&[
            ("RAP_DATA_DIR", "/d"),
            ("XDG_DATA_HOME", "/x"),
            ("HOME", "/h")
        ]))
        .unwrap(),
        std::path::PathBuf::from("/d")
    );
    assert_eq!(
        data_dir(env(&[("XDG_DATA_HOME", "/x"), ("HOME", "/h")])).unwrap(),
        std::path::PathBuf::from("/x/rap")
    );
    assert_eq!(
        data_dir(env(&[("XDG_DATA_HOME", ""), ("HOME", "/h")])).unwrap(),
        std::path::PathBuf::from("/h/.local/share/rap")
    );
    assert!(data_dir(env(&[])).unwrap_err().0.contains("RAP_DATA_DIR"));
}

#[test]
fn ages_read_as_people_write_them() {
    assert_eq!(parse_age("30d").unwrap(), Duration::from_secs(30 * 86_400));
    assert_eq!(parse_age("12h").unwrap(), Duration::from_secs(12 * 3_600));
    assert_eq!(parse_age("2 weeks").unwrap(), Duration::from_secs(14 * 86_400));
    assert_eq!(parse_age("7").unwrap(), Duration::from_secs(7 * 86_400));
    assert!(parse_age("soon").is_err());
    assert!(parse_age("3 fortnights").is_err());
}

/// Real replies of a capable model (`../shared/data/replies/`), replayed reply by reply
/// in one household whose memory is this crate's store: what the memory saves when the
/// model asks its own questions, in its own words.
mod replayed {
    use super::*;
    use rap_core::*;
    use rap_eval::Scenario;
    use rap_testkit::Scripted;
    use rap_testkit::files::shared;

    /// The recorded Experiment 1 sessions: (file, scenario, strategy) and their replies.
    fn recorded() -> Vec<((String, String, Strategy), Vec<String>)> {
        rap_testkit::replies::recorded(&rap_testkit::replies::SESSIONS)
            .into_iter()
            .filter(|r| r.experiment == 1)
            .map(|r| ((r.file, r.scenario, r.strategy.parse().unwrap()), r.replies))
            .collect()
    }

    /// One replayed session in a household (`None`: no memory); the questions put to
    /// the person and the ones answered from memory.
    fn session(store: Option<&mut Store>, scenario: &str, strategy: Strategy, replies: &[String]) -> Outcome {
        let text = std::fs::read_to_string(shared(&format!("scenarios/{scenario}.toml"))).unwrap();
        let sc = Scenario::from_toml(&text).unwrap();
        let mut cfg = SessionConfig {
            strategy,
            scene: sc.scene.clone(),
            check: true,
            budget: Budget {
                ask: AskLevel::Useful,
                questions_per_round: Some(3),
                ..Budget::default()
            },
            ..SessionConfig::new(sc.command.clone())
        };
        let model = Scripted::replay(replies.to_vec()).usage(0, 0);
        let mut person = sc.person();
        let out = match store {
            Some(store) => {
                cfg.memory = store.memory("home", rap_memory::now_ms(), None, 400).unwrap();
                let (mut s, _) = Session::new(cfg);
                let mut keeper = rap_memory::Keeper::new("home", scenario);
                let mut events = Vec::new();
                let out = pollster::block_on(drive(&mut s, &model, &mut person, &mut |e: &Event| {
                    events.push(e.clone())
                }));
                for e in &events {
                    keeper.observe(store, e).unwrap();
                }
                out
            }
            None => {
                let (mut s, _) = Session::new(cfg);
                pollster::block_on(drive(&mut s, &model, &mut person, &mut |_: &Event| {}))
            }
        };
        assert!(out.final_plan.is_some(), "{scenario}: {:?}", out.failure);
        if std::env::var("RAP_DEBUG_MEMORY").is_ok() {
            eprintln!(
                "session {scenario} {} ({} replies):",
                strategy.name(),
                replies.len()
            );
            for q in &out.questions {
                eprintln!("  asked: {} -> {:?}", q.text, q.answer);
            }
            for r in &out.recalled {
                eprintln!("  recalled: {} -> {}", r.question, r.answer);
            }
        }
        out
    }

    /// The same recorded session twice in one household: nothing the person answered the
    /// first time is asked again. (A replay cannot read what it is told, so its later
    /// replies may still ask what the first session never reached, and what the person
    /// declined is no fact: both are asked, and counted.)
    #[test]
    fn the_same_task_again_in_one_household_asks_nothing_answered_before() {
        let mut lines = Vec::new();
        let (mut first_all, mut second_all, mut declined_all, mut new_all) = (0, 0, 0, 0);
        for ((file, scenario, strategy), replies) in recorded() {
            let mut store = Store::in_memory().unwrap();
            let first = session(Some(&mut store), &scenario, strategy, &replies);
            let second = session(Some(&mut store), &scenario, strategy, &replies);
            let off = session(None, &scenario, strategy, &replies);
            assert_eq!(
                off.questions.len(),
                first.questions.len(),
                "without memory it asks as the first did"
            );
            let covered = |q: &str, answered: bool| {
                first
                    .questions
                    .iter()
                    .any(|a| a.answer.is_some() == answered && fact_of(&a.text).covers(&fact_of(q)))
            };
            for q in &second.questions {
                assert!(
                    !covered(&q.text, true),
                    "{file} {scenario}: asked again: {}",
                    q.text
                );
            }
            let declined = second
                .questions
                .iter()
                .filter(|q| covered(&q.text, false))
                .count();
            let new = second.questions.len() - declined;
            lines.push(format!(
                "{file} {scenario} {}: first {}, again {} ({} from memory; {declined} declined before, {new} not asked before)",
                strategy.name(),
                first.questions.len(),
                second.questions.len(),
                second.recalled.len()
            ));
            first_all += first.questions.len();
            second_all += second.questions.len();
            declined_all += declined;
            new_all += new;
        }
        eprintln!(
            "{}\nall: {first_all} questions the first time, {second_all} again ({declined_all} declined before, {new_all} not asked before)",
            lines.join("\n")
        );
        assert!(
            second_all * 2 < first_all,
            "memory saves more than half of the questions"
        );
    }

    /// Another recorded session of the same task (the model's other words) after the
    /// first, in one household: what the first session's answers save the second.
    #[test]
    fn a_second_session_in_other_words_is_answered_from_the_first() {
        let rec = recorded();
        let (mut off_all, mut on_all, mut recalled_all) = (0, 0, 0);
        let mut lines = Vec::new();
        for ((file, scenario, strategy), replies) in
            rec.iter().filter(|((f, _, _), _)| f.ends_with("-2.jsonl"))
        {
            let Some((_, earlier)) = rec
                .iter()
                .find(|((f, s, st), _)| !f.ends_with("-2.jsonl") && s == scenario && st == strategy)
            else {
                continue;
            };
            let mut store = Store::in_memory().unwrap();
            session(Some(&mut store), scenario, *strategy, earlier);
            let with = session(Some(&mut store), scenario, *strategy, replies);
            let (on, recalled) = (with.questions.len(), with.recalled.len());
            let off = session(None, scenario, *strategy, replies).questions.len();
            lines.push(format!(
                "{file} {scenario} {}: {off} questions without memory, {on} with ({recalled} from memory)",
                strategy.name()
            ));
            assert!(on <= off, "{}", lines.last().unwrap());
            off_all += off;
            on_all += on;
            recalled_all += recalled;
        }
        eprintln!(
            "{}\nall: {off_all} without, {on_all} with, {recalled_all} from memory",
            lines.join("\n")
        );
        assert!(
            on_all < off_all,
            "memory saves questions across sessions in other words"
        );
    }
}

/// A fact keeps its id for life: edited twice, confirmed, corrected in a session and
/// replaced by an import, it is still the same id, its answers before under it; a new
/// fact gets a new id, and a forgotten one takes its history with it.
#[test]
fn a_fact_keeps_its_id_for_life() {
    let mut store = Store::open(&temp("ids")).unwrap();
    store
        .apply(
            "home",
            "s1",
            1_000,
            &learn("Where are the eggs?", "In the fridge."),
        )
        .unwrap();
    let id = store.facts("home").unwrap()[0].id;
    for answer in ["Door of the fridge.", "Top shelf of the fridge."] {
        assert_eq!(
            store.edit("home", id, answer, "rap memory edit").unwrap(),
            Some(id)
        );
    }
    assert_eq!(
        store.get("home", id).unwrap().unwrap().answer,
        "Top shelf of the fridge."
    );
    store.apply("home", "s2", 2_000, &Change::Confirmed(id)).unwrap();
    store
        .apply(
            "home",
            "s3",
            3_000,
            &Change::Corrected {
                id,
                answer: "In the pantry now.".into(),
            },
        )
        .unwrap();
    store
        .apply("home", "s3", 3_000, &learn("How many eggs?", "Two."))
        .unwrap();
    let facts = store.facts("home").unwrap();
    assert_eq!(facts.len(), 2, "{facts:?}");
    let eggs = facts
        .iter()
        .find(|f| f.question == "Where are the eggs?")
        .unwrap();
    assert_eq!((eggs.id, eggs.answer.as_str()), (id, "In the pantry now."));
    assert_ne!(facts.iter().find(|f| f.answer == "Two.").unwrap().id, id);
    let before: Vec<String> = store
        .history("home", id)
        .unwrap()
        .into_iter()
        .map(|r| r.answer)
        .collect();
    assert_eq!(
        before,
        [
            "Top shelf of the fridge.",
            "Door of the fridge.",
            "In the fridge."
        ]
    );
    // A newer answer imported from another machine replaces it, under the same id.
    let mut other = Store::in_memory().unwrap();
    other
        .apply(
            "home",
            "t1",
            4_000,
            &learn("Where are the eggs?", "In the cellar."),
        )
        .unwrap();
    store.import("home", &other.export("home").unwrap()).unwrap();
    assert_eq!(store.get("home", id).unwrap().unwrap().answer, "In the cellar.");
    assert_eq!(store.history("home", id).unwrap().len(), 4);
    assert!(store.forget("home", id).unwrap());
    assert!(store.get("home", id).unwrap().is_none());
    assert_eq!(store.facts("home").unwrap().len(), 1);
}

/// A memory written before facts kept their ids (no `fact` column) opens, and each fact
/// takes the id of its first answer, its later answers under it.
#[test]
fn an_older_memory_file_gets_its_facts_ids() {
    let path = temp("old-format");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute_batch(
        "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
         INSERT INTO meta VALUES ('format', 'rap-memory 1');
         CREATE TABLE facts (id INTEGER PRIMARY KEY, household TEXT NOT NULL, question TEXT NOT NULL,
           answer TEXT NOT NULL, things TEXT NOT NULL, aspects TEXT NOT NULL, source TEXT NOT NULL,
           session TEXT NOT NULL, said_ms INTEGER NOT NULL, uses INTEGER NOT NULL DEFAULT 0, used_ms INTEGER,
           confirmed_ms INTEGER, changed INTEGER NOT NULL DEFAULT 0, status TEXT NOT NULL DEFAULT 'current',
           replaced_by INTEGER);
         INSERT INTO facts (id, household, question, answer, things, aspects, source, session, said_ms, status, replaced_by)
           VALUES (1, 'home', 'Where are the eggs?', 'In the fridge.', '[\"egg\"]', '[\"place\"]', 'answer', 's1', 1, 'replaced', 3),
                  (2, 'home', 'How many eggs?', 'Two.', '[\"egg\"]', '[\"amount\"]', 'answer', 's1', 1, 'current', NULL),
                  (3, 'home', 'Where are the eggs?', 'In the pantry.', '[\"egg\"]', '[\"place\"]', 'edit', 's2', 2, 'replaced', 4),
                  (4, 'home', 'Where are the eggs?', 'On the counter.', '[\"egg\"]', '[\"place\"]', 'edit', 's3', 3, 'current', NULL);",
    )
    .unwrap();
    drop(conn);
    let mut store = Store::open(&path).unwrap();
    let eggs = store.get("home", 1).unwrap().unwrap();
    assert_eq!(
        (eggs.answer.as_str(), eggs.status.as_str()),
        ("On the counter.", "current")
    );
    assert_eq!(store.history("home", 1).unwrap().len(), 2);
    assert_eq!(store.get("home", 2).unwrap().unwrap().answer, "Two.");
    assert_eq!(
        store.edit("home", 1, "In the fridge again.", "t").unwrap(),
        Some(1)
    );
    let ids: Vec<i64> = store.facts("home").unwrap().iter().map(|f| f.id).collect();
    assert_eq!(ids, [1, 2]);
}
