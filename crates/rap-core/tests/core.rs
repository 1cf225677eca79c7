//! The core's tests: the reply corpus, the plan model, the loop driven step by step by a
//! fake model, and the scenario person on the shared scenarios.

use rap_core::model::ReplyFormat;
use rap_core::reply::{DiagCode, is_none};
use rap_core::session::SkipReason;
use rap_core::*;
use std::path::PathBuf;

use rap_testkit::files::{corpus, shared};
use rap_testkit::session::{expect_ask, expect_call, expect_done};
use rap_testkit::{Scripted, reply};

/// What a corpus reply must parse to.
struct Expect {
    file: &'static str,
    steps: Option<usize>,
    nothing_missing: bool,
    questions: usize,
    diags: &'static [DiagCode],
}

const CORPUS: &[Expect] = &[
    Expect {
        file: "bold_headings.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 2,
        diags: &[],
    },
    Expect {
        file: "numbered_sections.txt",
        steps: Some(3),
        nothing_missing: false,
        questions: 2,
        diags: &[],
    },
    Expect {
        file: "inline_analysis.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 2,
        diags: &[],
    },
    Expect {
        file: "markdown_table.txt",
        steps: Some(3),
        nothing_missing: false,
        questions: 1,
        diags: &[DiagCode::TablePlan],
    },
    Expect {
        file: "rap_outside_fence.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 1,
        diags: &[],
    },
    Expect {
        file: "two_raps.txt",
        steps: Some(3),
        nothing_missing: true,
        questions: 0,
        diags: &[DiagCode::SeveralPlans],
    },
    Expect {
        file: "prose_none.txt",
        steps: Some(2),
        nothing_missing: true,
        questions: 0,
        diags: &[],
    },
    Expect {
        file: "remarks_in_questions.txt",
        steps: Some(1),
        nothing_missing: false,
        questions: 2,
        diags: &[DiagCode::NotAQuestion],
    },
    Expect {
        file: "paper_round1.txt",
        steps: Some(5),
        nothing_missing: false,
        questions: 3,
        diags: &[],
    },
    Expect {
        file: "paper_final.txt",
        steps: Some(5),
        nothing_missing: true,
        questions: 0,
        diags: &[],
    },
    Expect {
        file: "prose_markdown.txt",
        steps: Some(3),
        nothing_missing: false,
        questions: 2,
        diags: &[],
    },
    Expect {
        file: "trailing_commas.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 1,
        diags: &[DiagCode::RepairedJson],
    },
    Expect {
        file: "missing_key.txt",
        steps: Some(2),
        nothing_missing: true,
        questions: 0,
        diags: &[DiagCode::MissingKey],
    },
    Expect {
        file: "wrapped_object.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 1,
        diags: &[],
    },
    Expect {
        file: "numbered_steps.txt",
        steps: Some(2),
        nothing_missing: true,
        questions: 0,
        diags: &[],
    },
    Expect {
        file: "truncated.txt",
        steps: Some(2),
        // Cut off and without an analysis: what is missing is unknown, never "nothing".
        nothing_missing: false,
        questions: 0,
        diags: &[DiagCode::RepairedJson, DiagCode::NoAnalysis],
    },
    Expect {
        file: "refusal.txt",
        steps: None,
        nothing_missing: false,
        questions: 1,
        diags: &[DiagCode::NoPlan],
    },
    Expect {
        file: "python_literals.txt",
        steps: Some(2),
        nothing_missing: true,
        questions: 0,
        diags: &[DiagCode::RepairedJson],
    },
    Expect {
        file: "structured.json",
        steps: Some(2),
        nothing_missing: false,
        questions: 2,
        diags: &[],
    },
    Expect {
        file: "markdown_headings.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 2,
        diags: &[],
    },
    Expect {
        file: "inline_questions.txt",
        steps: Some(1),
        nothing_missing: false,
        questions: 3,
        diags: &[],
    },
    Expect {
        file: "comments.txt",
        steps: Some(2),
        nothing_missing: true,
        questions: 0,
        diags: &[DiagCode::RepairedJson],
    },
    Expect {
        file: "bare_plan.txt",
        steps: Some(2),
        nothing_missing: false,
        questions: 0,
        diags: &[DiagCode::NoAnalysis],
    },
    Expect {
        file: "thinking.txt",
        steps: Some(1),
        nothing_missing: false,
        questions: 1,
        diags: &[],
    },
    Expect {
        file: "smart_quotes.txt",
        steps: Some(1),
        nothing_missing: true,
        questions: 0,
        diags: &[DiagCode::RepairedJson],
    },
    Expect {
        file: "no_sections_questions.txt",
        steps: Some(1),
        nothing_missing: false,
        questions: 2,
        diags: &[DiagCode::NoQuestionsSection],
    },
    Expect {
        file: "list_values.txt",
        steps: Some(1),
        nothing_missing: true,
        questions: 0,
        diags: &[DiagCode::CoercedValue],
    },
];

#[test]
fn corpus_replies_parse_as_expected() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let files = std::fs::read_dir(&dir).unwrap().count();
    assert_eq!(files, CORPUS.len(), "every corpus file has an expectation");
    for e in CORPUS {
        let r = parse_reply(&corpus(e.file));
        let steps = r.plan.as_ref().map(|p| p.steps.len());
        assert_eq!(
            steps, e.steps,
            "{}: steps; diagnostics {:?}",
            e.file, r.diagnostics
        );
        assert_eq!(
            r.nothing_missing, e.nothing_missing,
            "{}: nothing_missing ({r:?})",
            e.file
        );
        assert_eq!(
            r.questions.len(),
            e.questions,
            "{}: questions {:?}",
            e.file,
            r.questions
        );
        for d in e.diags {
            assert!(
                r.diagnostics.iter().any(|x| x.code == *d),
                "{}: expected {d:?} in {:?}",
                e.file,
                r.diagnostics
            );
        }
        if e.diags.is_empty() {
            assert!(
                r.diagnostics.is_empty(),
                "{}: unexpected diagnostics {:?}",
                e.file,
                r.diagnostics
            );
        }
    }
}

#[test]
fn every_corpus_plan_validates_against_the_published_schema() {
    let mut schemas = boon::Schemas::new();
    let mut compiler = boon::Compiler::new();
    compiler
        .add_resource("rap-schema.json", rap_core::plan::plan_schema())
        .unwrap();
    let idx = compiler.compile("rap-schema.json", &mut schemas).unwrap();
    let mut checked = 0;
    for e in CORPUS {
        if let Some(plan) = parse_reply(&corpus(e.file)).plan {
            let v = serde_json::to_value(&plan).unwrap();
            if let Err(err) = schemas.validate(&v, idx) {
                panic!("{}: {err:#}", e.file);
            }
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked}");
    // And the schema does say something: a step without ACTION is rejected.
    assert!(
        schemas
            .validate(&serde_json::json!([{"OBJECT": null}]), idx)
            .is_err()
    );
}

#[test]
fn only_cut_off_replies_are_flagged_cut_off() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    for e in CORPUS {
        let r = parse_reply(&corpus(e.file));
        assert_eq!(r.cut_off, e.file == "truncated.txt", "{}", e.file);
    }
    assert!(dir.join("truncated.txt").exists());
}

#[test]
fn new_reply_forms_are_read_faithfully() {
    let t = parse_reply(&corpus("markdown_table.txt"));
    let plan = t.plan.unwrap();
    assert_eq!(plan.steps[1].gripper_l.as_deref(), Some("kettle"));
    assert_eq!(plan.steps[0].gripper_r, None, "an em dash is an empty hand");
    assert_eq!(plan.steps[2].get("TIME").as_deref(), Some("10 seconds"));
    assert!(t.analysis.contains("the kind of tea"), "{}", t.analysis);

    let two = parse_reply(&corpus("two_raps.txt")).plan.unwrap();
    assert_eq!(two.steps[2].action, "GIVE", "the revised (last) plan is used");

    let r = parse_reply(&corpus("remarks_in_questions.txt"));
    let texts: Vec<&str> = r.questions.iter().map(|q| q.text.as_str()).collect();
    assert_eq!(
        texts,
        ["How many eggs should I use?", "Would you like salt on them?"]
    );

    let i = parse_reply(&corpus("inline_analysis.txt"));
    assert!(
        i.analysis.starts_with("the robot does not know"),
        "{}",
        i.analysis
    );
    assert_eq!(i.questions[1].text, "How strong should the coffee be?");

    let n = parse_reply(&corpus("numbered_sections.txt"));
    assert_eq!(n.questions[0].text, "Which table should I clean?");
    assert!(
        n.analysis.starts_with("1. It is not said which table"),
        "{}",
        n.analysis
    );
}

/// Every reply a capable model wrote to our prompts (`../shared/data/replies/`) parses into
/// a whole plan, an analysis and the questions its c) section lists.
#[test]
fn real_replies_of_a_capable_model_parse_whole() {
    let text = std::fs::read_to_string(shared("data/replies/capable-model-replies.jsonl")).unwrap();
    let mut n = 0;
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let reply = v["reply"].as_str().unwrap();
        let r = parse_reply(reply);
        let what = format!("{} {} exp {}", v["scenario"], v["strategy"], v["experiment"]);
        let plan = r
            .plan
            .as_ref()
            .unwrap_or_else(|| panic!("{what}: no plan: {:?}", r.diagnostics));
        assert!(plan.steps.len() >= 3, "{what}");
        assert!(!r.cut_off, "{what}");
        assert!(r.has_analysis, "{what}: {:?}", r.diagnostics);
        // The questions the reply numbers (paper) or lists (compact), none when it says none.
        let expected = if v["strategy"] == "compact" {
            let s: serde_json::Value = serde_json::from_str(reply).unwrap();
            s["questions"].as_array().map_or(0, Vec::len)
        } else {
            let c = reply.split("c) Questions").nth(1).unwrap_or_default();
            c.lines()
                .filter(|l| {
                    l.trim_start()
                        .chars()
                        .next()
                        .is_some_and(|ch| ch.is_ascii_digit())
                })
                .count()
        };
        assert_eq!(r.questions.len(), expected, "{what}: {:?}", r.questions);
        assert_eq!(r.nothing_missing, expected == 0, "{what}");
        n += 1;
    }
    assert_eq!(n, 14, "every reply in the file was read");
}

#[test]
fn corpus_values_are_read_faithfully() {
    let r = parse_reply(&corpus("paper_round1.txt"));
    let plan = r.plan.unwrap();
    assert_eq!(plan.steps[2].gripper_r.as_deref(), Some("egg"));
    assert_eq!(plan.steps[0].gripper_l, None);
    assert_eq!(r.questions[0].text, "Where are the eggs stored?");
    assert!(
        r.analysis.starts_with("1. The robot does not know"),
        "{}",
        r.analysis
    );

    // Extra keys survive in the model's order; alternative key names map to the five.
    let p = parse_reply(&corpus("prose_markdown.txt")).plan.unwrap();
    assert_eq!(p.steps[2].extra.keys().collect::<Vec<_>>(), vec!["CUT_SIZE"]);
    assert_eq!(p.steps[1].get("LOCATION").as_deref(), Some("basket"));
    let q = parse_reply(&corpus("prose_markdown.txt")).questions;
    assert_eq!(q[1].text, "Should the pieces go in a bowl [or on a plate]?");

    let n = parse_reply(&corpus("numbered_steps.txt")).plan.unwrap();
    assert_eq!(n.steps[1].action, "grasp");
    assert_eq!(n.steps[1].robot_position.as_deref(), Some("kitchen"));
    assert_eq!(n.steps[0].gripper_l, None, "'empty' hand is null");
    assert_eq!(n.steps[1].gripper_r, None, "'none' hand is null");

    let s = parse_reply(&corpus("structured.json"));
    assert_eq!(s.questions[0].importance, Some(Importance::Critical));
    assert_eq!(s.questions[1].importance, Some(Importance::Useful));
    assert_eq!(
        s.questions[0].reason.as_deref(),
        Some("The robot must find a cup.")
    );
    assert_eq!(s.missing, vec!["tea type", "cup location"]);

    let m = parse_reply(&corpus("markdown_headings.txt"));
    assert_eq!(
        m.questions[1].text,
        "Plates: Where are the plates kept, and which ones should I use?"
    );

    let t = parse_reply(&corpus("thinking.txt")).plan.unwrap();
    assert_eq!(
        t.steps[0].object.as_deref(),
        Some("coffee machine"),
        "the plan is not read from <think>"
    );

    let l = parse_reply(&corpus("list_values.txt")).plan.unwrap();
    assert_eq!(l.steps[0].object.as_deref(), Some("knife, carrot"));
    assert_eq!(l.steps[0].get("TIME").as_deref(), Some("30"));
    assert!(!l.steps[0].extra.contains_key("STEP"), "step numbers are dropped");

    let missing = parse_reply(&corpus("missing_key.txt"));
    let msgs: Vec<_> = missing.diagnostics.iter().map(|d| d.message.as_str()).collect();
    assert!(
        msgs.contains(&"step 1 has no GRIPPER_R; it was left empty"),
        "{msgs:?}"
    );
    assert!(
        msgs.contains(&"step 2 has no ROBOT POSITION; it was left empty"),
        "{msgs:?}"
    );
}

#[test]
fn none_is_recognised_in_its_many_forms() {
    for yes in [
        "none",
        "None.",
        "NONE",
        "'none'",
        "**None**",
        "N/A",
        "n/a",
        "No further questions.",
        "No questions.",
        "There is no information to be added.",
        "Nothing is missing.",
        "Nothing.",
        "None - the RAP is complete.",
        "The RAP is complete.",
        "No additional information is needed.",
        "All necessary information has been provided.",
        // Sentences, as capable models write them.
        "All the information needed to carry out the task is now available. Nothing else is needed.",
        "I have no more questions at this time.",
        "I don't have any further questions.",
        "No further questions at this point.",
        "There are no further questions.",
        "None at this time.",
        "None needed.",
        "Nothing to ask.",
        "At this point, nothing is missing.",
        "Based on MASTER's answers, the RAP is now complete and unambiguous.",
        "There is no missing information.",
        "No additional information is required for the robot to carry out the task.",
        "The robot now has everything it needs to carry out the task.",
        "Everything needed is now known.",
        "1. None.\n2. No questions.",
        "(none)",
        "*Nothing further.*",
        "No uncertainties remain.",
        "I believe the plan is complete.",
        "The revised RAP is complete; no further clarification is needed.",
    ] {
        assert!(is_none(yes), "{yes:?} means none");
    }
    for no in [
        "None of the steps say where the eggs are.",
        "Nothing tells the robot where the pan is.",
        "The location of the eggs.",
        "Where are the eggs?",
        "",
        "Nothing is missing except where the salt is kept.",
        "The RAP is complete, but the cooking time is not given.",
        "It is not known where the eggs are. Nothing else is missing.",
        "No information about the frying pan is given.",
        "There is no information on how many carrots to cut.",
        "No questions about the eggs were answered; where are they?",
        "All the information is available except the plate's location.",
        "The plan still lacks the amount of salt.",
    ] {
        assert!(!is_none(no), "{no:?} is not none");
    }
}

#[test]
fn parsing_never_panics_on_odd_input() {
    let samples = [
        "",
        "[",
        "{",
        "]]]",
        "```",
        "```json\n[",
        "a)",
        "a) b) c)",
        "\u{0}\u{ffff}",
        "[{\"ACTION\":",
        "{\"plan\":",
        "\"unterminated",
        "[{\"ACTION\": \"MOVE\"}",
        "c)\n1.\n2.",
        "[1,2,3]",
        "{\"RAP\": 5}",
        "<think>",
        "“",
    ];
    for s in samples {
        let _ = parse_reply(s);
    }
    // Every prefix of a real reply, as a stream cut anywhere would give.
    let full = corpus("paper_round1.txt");
    for (i, _) in full.char_indices() {
        let _ = parse_reply(&full[..i]);
    }
}

#[test]
fn plan_json_keeps_the_rap_key_names_and_order() {
    let plan = parse_reply(&corpus("paper_final.txt")).plan.unwrap();
    let text = plan.to_json_text();
    assert!(text.starts_with(r#"[{"ACTION":"MOVE","OBJECT":"kitchen","ROBOT POSITION":"living room","GRIPPER_L":null,"GRIPPER_R":null}"#), "{text}");
    assert!(
        text.contains(r#""GRIPPER_R":"spatula","TIME":"3 minutes"}"#),
        "{text}"
    );
    let back: Plan = serde_json::from_str(&text).unwrap();
    assert_eq!(back, plan);
    assert_eq!(
        plan.columns(),
        vec![
            "ACTION",
            "OBJECT",
            "ROBOT POSITION",
            "GRIPPER_L",
            "GRIPPER_R",
            "TIME"
        ]
    );
}

#[test]
fn plan_schema_names_the_five_keys() {
    let schema = rap_core::plan::plan_schema();
    insta::assert_json_snapshot!("plan_schema", schema);
}

#[test]
fn diff_marks_added_changed_and_removed_steps() {
    let first = parse_reply(&corpus("paper_round1.txt")).plan.unwrap();
    let last = parse_reply(&corpus("paper_final.txt")).plan.unwrap();
    let d = diff_plans(&first, &last);
    assert_eq!(
        d.before,
        vec![
            Mark::Same,
            Mark::Removed,
            Mark::Same,
            Mark::Removed,
            Mark::Removed
        ]
    );
    assert_eq!(
        d.after,
        vec![Mark::Same, Mark::Added, Mark::Same, Mark::Added, Mark::Added]
    );

    let mut changed = first.clone();
    changed.steps[4].extra.insert("TIME".into(), "3 minutes".into());
    let d = diff_plans(&first, &changed);
    assert_eq!(d.after[4], Mark::Changed);
    assert_eq!(d.after[..4], [Mark::Same; 4]);
    // Which values of a changed step changed: the page marks those cells.
    let keys = rap_core::plan::changed_keys(&first, &changed);
    assert_eq!(keys[4], ["TIME"]);
    assert!(keys[..4].iter().all(Vec::is_empty));
}

#[test]
fn profile_reads_toml_and_lists_prerequisites() {
    let p = RobotProfile::from_toml(
        "name = \"arm\"\ncapabilities = [\"The robot has one arm.\"]\ninitial_state = [\"It is in the kitchen.\"]\n",
    )
    .unwrap();
    assert_eq!(
        p.prerequisites(Some("a cup, a kettle")),
        "1. The robot has one arm.\n2. It is in the kitchen.\n3. What the robot knows is there: a cup, a kettle"
    );
    let err = RobotProfile::from_toml("name = \"x\"\ncapabilities = []\n").unwrap_err();
    assert!(err.to_string().contains("no capabilities"), "{err}");
    let err = RobotProfile::from_toml("name = \"x\"\ncapabilitys = [\"a\"]\n").unwrap_err();
    assert!(err.to_string().contains("capabilitys"), "{err}");
    let paper = RobotProfile::paper().prerequisites(None);
    assert_eq!(paper.lines().count(), 7, "the paper's seven prerequisites");
    assert!(paper.contains("MASTER"));
}

#[test]
fn paper_prompt_has_the_five_parts_and_the_examples() {
    let (_, events) = Session::new(SessionConfig::new("Make scrambled egg."));
    let Event::Started { system_prompt, .. } = &events[0] else {
        panic!("{events:?}")
    };
    for part in [
        "# Role",
        "# Prerequisites",
        "# Process",
        "# Output",
        "# Example 1",
        "# Example 2",
    ] {
        assert!(system_prompt.contains(part), "missing {part}");
    }
    assert!(system_prompt.contains("energy drink") && system_prompt.contains("banana milk"));
    // The worked examples must themselves parse as the replies they teach.
    let ex = system_prompt.split("# Example 2").nth(1).unwrap();
    let first_reply = &ex[ex.find("a) RAP").unwrap()..ex.find("MASTER:").unwrap()];
    let r = parse_reply(first_reply);
    assert_eq!(r.plan.unwrap().steps.len(), 9);
    assert_eq!(r.questions.len(), 3);
}

// ---- the loop, step by step -------------------------------------------------------

const ROUND_Q: &str = "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nEgg place unknown.\nc) Questions\n1. Where are the eggs?\n2. How long should I cook them?\n";
const ROUND_DONE: &str = "a) RAP\n[{\"ACTION\":\"OPEN\",\"OBJECT\":\"refrigerator\",\"ROBOT POSITION\":\"kitchen\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nnone\nc) Questions\nnone\n";

#[test]
fn loop_plans_asks_and_finishes_when_nothing_is_missing() {
    let (mut s, started) = Session::new(SessionConfig::new("Make scrambled egg."));
    assert!(matches!(started[0], Event::Started { .. }));
    let req = expect_call(&s);
    assert_eq!(req.messages.len(), 2);
    assert_eq!(req.messages[0].role, Role::System);
    assert_eq!(req.messages[1].content, "Command: Make scrambled egg.");
    assert_eq!(req.temperature, 0.0);

    let ev = s.on_model_reply(reply(ROUND_Q));
    assert!(
        matches!(ev.last(), Some(Event::Asked { round: 1, questions }) if questions.len() == 2),
        "{ev:?}"
    );
    let ask = expect_ask(&s);
    assert_eq!(ask.questions[0].text, "Where are the eggs?");

    // One answer, one refusal (blank): the refusal is passed on as such.
    let ev = s.on_answers(vec![Some("In the fridge.".into()), Some("  ".into())]);
    let Event::Answered { answers, .. } = &ev[0] else {
        panic!("{ev:?}")
    };
    assert_eq!(answers[1].answer, None);

    let req = expect_call(&s);
    assert_eq!(
        req.messages.len(),
        4,
        "system, command, reply, answers: the whole chat"
    );
    let last = &req.messages[3].content;
    assert!(last.contains("A: In the fridge."), "{last}");
    assert!(last.contains(rap_core::prompt::REFUSAL_TEXT), "{last}");

    s.on_model_reply(reply(ROUND_DONE));
    let out = expect_done(&s);
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert_eq!(out.rounds, 2);
    assert_eq!(out.questions.len(), 2);
    assert_eq!(out.questions[0].round, 1);
    assert_eq!(
        out.usage,
        Usage {
            prompt_tokens: 200,
            completion_tokens: 40
        }
    );
    assert_eq!(out.initial_plan.unwrap().steps[0].action, "MOVE");
    assert_eq!(out.final_plan.unwrap().steps[0].action, "OPEN");
}

fn remembered(id: i64, question: &str, answer: &str, confirm: Option<&str>) -> rap_core::memory::Remembered {
    let fact = rap_core::facts::fact_of(question);
    rap_core::memory::Remembered {
        id,
        question: question.into(),
        answer: answer.into(),
        things: fact.things,
        aspects: fact.aspects,
        confirm: confirm.map(str::to_string),
    }
}

/// "Make toast." names no bread: the household's fact about the bread is told once the
/// plan uses the bread, even when the model asks nothing, and the pasta water's salt,
/// which only shares a word with another task, never is.
#[test]
fn the_memory_tells_the_facts_of_the_things_the_plan_uses() {
    use rap_core::memory::Memory;
    let mut cfg = SessionConfig::new("Make toast.");
    cfg.memory = Memory {
        facts: vec![
            remembered(1, "Where is the bread kept?", "In the bread bin.", None),
            remembered(
                2,
                "How much salt should I add to the pasta water?",
                "A teaspoon.",
                None,
            ),
        ],
        tokens: rap_core::memory::DEFAULT_TOKENS,
        household: None,
    };
    let (mut s, _) = Session::new(cfg);
    let first = &expect_call(&s).messages[1].content;
    assert!(
        !first.contains("bread bin") && !first.contains("teaspoon"),
        "{first}"
    );
    let toast = r#"{"ACTION": "GRASP", "OBJECT": "slice of bread", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "slice of bread"},
        {"ACTION": "PUT_IN", "OBJECT": "toaster", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}"#;
    s.on_model_reply(reply(&reply_with(toast, "none")));
    // Nothing asked, but the plan uses the bread: the model hears of it once more.
    let next = expect_call(&s).messages.last().unwrap().content.clone();
    assert!(
        next.contains("Where is the bread kept? -> In the bread bin."),
        "{next}"
    );
    assert!(!next.contains("teaspoon"), "{next}");
    s.on_model_reply(reply(&reply_with(&toast.replace(r#""ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "slice of bread"}"#, r#""ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "slice of bread", "LOCATION": "bread bin"}"#), "none")));
    let Action::Done(out) = s.next_action() else {
        panic!("{:?}", s.next_action())
    };
    assert!(out.final_plan.unwrap().to_json_text().contains("bread bin"));
}

#[test]
fn what_the_household_told_before_is_told_answered_from_and_confirmed() {
    use rap_core::learn::{Change, Learner};
    use rap_core::memory::Memory;
    let mut cfg = SessionConfig::new("Make scrambled egg.");
    cfg.memory = Memory {
        facts: vec![
            remembered(1, "Where are the eggs?", "In the fridge, top shelf.", None),
            remembered(
                2,
                "How long should I cook the eggs?",
                "Three minutes.",
                Some("it was said 40 days ago"),
            ),
            remembered(3, "Where is the watering can?", "On the balcony.", None),
        ],
        tokens: rap_core::memory::DEFAULT_TOKENS,
        household: None,
    };
    let (mut s, mut log) = Session::new(cfg.clone());
    let first = &expect_call(&s).messages[1].content;
    assert!(first.contains("What MASTER has told before"), "{first}");
    assert!(
        first.contains("Where are the eggs? -> In the fridge, top shelf."),
        "{first}"
    );
    assert!(first.contains("Three minutes. (to confirm)"), "{first}");
    assert!(
        !first.contains("watering can"),
        "only what concerns the command: {first}"
    );

    log.push(s.request_event());
    let ev = s.on_model_reply(reply(ROUND_Q));
    log.extend(ev.clone());
    let recalled = ev
        .iter()
        .find_map(|e| match e {
            Event::Recalled { answers, .. } => Some(answers.clone()),
            _ => None,
        })
        .expect("a question answered from memory");
    assert_eq!(recalled.len(), 1);
    assert_eq!(
        (recalled[0].memory, recalled[0].answer.as_str()),
        (1, "In the fridge, top shelf.")
    );
    let ask = expect_ask(&s);
    assert_eq!(ask.questions.len(), 1, "the eggs' place is not put to the person");
    assert_eq!(ask.questions[0].confirms, Some(2));
    assert!(
        ask.questions[0]
            .text
            .contains("Last time you said: \"Three minutes\". Is that still so?"),
        "{}",
        ask.questions[0].text
    );

    log.extend(s.on_answers(vec![Some("Yes.".into())]));
    let next = expect_call(&s);
    let last = &next.messages.last().unwrap().content;
    assert!(
        last.contains(
            "Q (answered from what MASTER told before): Where are the eggs?\n   A: In the fridge, top shelf."
        ),
        "{last}"
    );
    assert!(last.contains("A: Yes."), "{last}");
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_DONE)));
    let out = expect_done(&s);
    assert_eq!(
        out.questions.len(),
        1,
        "the person was asked only the confirmation"
    );
    assert_eq!(out.recalled.len(), 1);

    let mut learner = Learner::new();
    let changes: Vec<Change> = log.iter().flat_map(|e| learner.observe(e)).collect();
    assert_eq!(changes, [Change::Used(1), Change::Confirmed(2)]);

    // A replay uses the memory the session began with, not the memory as it is now.
    let (_, missing) = Session::replay(SessionConfig::new("Make scrambled egg."), &log).expect("replays");
    assert!(missing.is_empty());

    // Without memory the same replies put both questions to the person.
    let (mut plain, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    plain.on_model_reply(reply(ROUND_Q));
    assert_eq!(expect_ask(&plain).questions.len(), 2);
}

#[test]
fn calibrated_options_settle_the_meaning_or_ask_one_question_first() {
    use rap_core::clarify::Clarified;
    let coke = "the Coke: bring it to MASTER".to_string();
    let sprite = "the Sprite: bring it to MASTER".to_string();
    // A set of one: no question; the plan starts from it, in both strategies.
    for strategy in [Strategy::Paper, Strategy::Compact] {
        let mut cfg = SessionConfig::new("Bring me a soda.");
        cfg.strategy = strategy;
        cfg.clarify = Some(Clarified {
            options: vec![coke.clone()],
            not_listed: false,
        });
        let (s, events) = Session::new(cfg);
        assert_eq!(events.len(), 1, "no question: {events:?}");
        let first = &expect_call(&s).messages[1].content;
        assert!(
            first.contains("Settled before planning")
                && first.contains("MASTER means the Coke: bring it to MASTER."),
            "{first}"
        );
    }
    // A set of two: one multiple-choice question before any plan.
    let mut cfg = SessionConfig::new("Bring me a soda.");
    cfg.clarify = Some(Clarified {
        options: vec![coke, sprite],
        not_listed: false,
    });
    let (mut s, mut log) = Session::new(cfg);
    assert!(
        matches!(&log[1], Event::Asked { round: 0, questions } if questions.len() == 1),
        "{log:?}"
    );
    let ask = expect_ask(&s);
    assert_eq!(
        ask.questions[0].text,
        "Which do you mean: A) the Coke: bring it to MASTER; B) the Sprite: bring it to MASTER?"
    );
    assert_eq!(ask.questions[0].importance, Some(Importance::Critical));
    log.extend(s.on_answers(vec![Some("B, the Sprite.".into())]));
    let req = expect_call(&s);
    assert_eq!(
        req.messages.len(),
        2,
        "the answer opens the session; no empty round"
    );
    let first = &req.messages[1].content;
    assert!(
        first.contains("Before planning, MASTER was asked: Which do you mean"),
        "{first}"
    );
    assert!(first.contains("MASTER answered: B, the Sprite."), "{first}");
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_DONE)));
    let out = expect_done(&s);
    assert_eq!(out.questions.len(), 1);
    assert_eq!(out.questions[0].round, 0);
    // The log holds what the options left: it replays with any settings' clarify.
    let (_, missing) = Session::replay(SessionConfig::new("Bring me a soda."), &log).expect("replays");
    assert!(missing.is_empty());

    // The choices are offered one by one; a letter alone stands for its meaning, which is
    // what the model hears; "something else" alone is no answer.
    let options: Vec<String> = (0..30).map(|i| format!("soda number {i}")).collect();
    let clarified = Clarified {
        options: options.clone(),
        not_listed: true,
    };
    assert_eq!(
        (
            rap_core::clarify::label(25),
            rap_core::clarify::label(26),
            rap_core::clarify::label(30)
        ),
        ("Z".to_string(), "AA".to_string(), "AE".to_string())
    );
    let mut cfg = SessionConfig::new("Bring me a soda.");
    cfg.clarify = Some(clarified.clone());
    let (mut s, _) = Session::new(cfg);
    let ask = expect_ask(&s);
    assert_eq!(ask.questions[0].options.len(), 31);
    assert_eq!(ask.questions[0].options[30], rap_core::clarify::SOMETHING_ELSE);
    assert!(
        ask.questions[0].text.contains("; AA) soda number 26;"),
        "{}",
        ask.questions[0].text
    );
    s.on_answers(vec![Some("d)".into())]);
    let first = &expect_call(&s).messages[1].content;
    assert!(first.contains("MASTER answered: soda number 3"), "{first}");
    assert_eq!(clarified.meaning("ae"), None, "something else, said alone");
    assert_eq!(
        clarified.meaning("The cold one."),
        Some("The cold one.".to_string())
    );
}

#[test]
fn questions_all_answered_from_memory_go_straight_back_to_the_model() {
    use rap_core::learn::{Change, Learner};
    use rap_core::memory::Memory;
    let mut cfg = SessionConfig::new("Make scrambled egg.");
    cfg.strategy = Strategy::Compact;
    cfg.memory = Memory {
        facts: vec![
            remembered(1, "Where are the eggs?", "In the fridge.", None),
            remembered(2, "How long should I cook the eggs?", "Three minutes.", None),
        ],
        tokens: rap_core::memory::DEFAULT_TOKENS,
        household: None,
    };
    let (mut s, _) = Session::new(cfg);
    let asks = r#"{"plan":[{"ACTION":"MOVE","OBJECT":"kitchen","ROBOT POSITION":"living room","GRIPPER_L":null,"GRIPPER_R":null}],"analysis":"Egg place and time unknown.","missing":["eggs"],"questions":[{"question":"Where are the eggs kept?","importance":"critical"},{"question":"How long should I cook the eggs?","importance":"useful"},{"question":"Which pan should I use?","importance":"useful"}]}"#;
    let ev = s.on_model_reply(reply(asks));
    assert!(
        ev.iter()
            .any(|e| matches!(e, Event::Recalled { answers, .. } if answers.len() == 2)),
        "{ev:?}"
    );
    let ask = expect_ask(&s);
    assert_eq!(ask.questions.len(), 1);
    assert_eq!(ask.questions[0].text, "Which pan should I use?");
    let ev = s.on_answers(vec![Some("The small one.".into())]);
    let mut learner = Learner::new();
    let learned: Vec<Change> = ev.iter().flat_map(|e| learner.observe(e)).collect();
    assert!(
        matches!(&learned[..], [Change::Learn(l)] if l.answer == "The small one." && l.fact.things == ["pan"]),
        "{learned:?}"
    );
    let state = &expect_call(&s).messages[1].content;
    assert!(
        state.contains("- Where are the eggs kept? (told before) -> In the fridge."),
        "{state}"
    );
    assert!(
        state.contains("- Which pan should I use? -> The small one."),
        "{state}"
    );

    // Every question answered from memory: no one is asked, the model hears the answers.
    let (mut s, _) = Session::new({
        let mut c = SessionConfig::new("Make scrambled egg.");
        c.memory = Memory {
            facts: vec![
                remembered(1, "Where are the eggs?", "In the fridge.", None),
                remembered(2, "How long should I cook the eggs?", "Three minutes.", None),
            ],
            tokens: rap_core::memory::DEFAULT_TOKENS,
            household: None,
        };
        c
    });
    let ev = s.on_model_reply(reply(
        "a) RAP\n[{\"ACTION\":\"MOVE\",\"OBJECT\":\"kitchen\",\"ROBOT POSITION\":\"living room\",\"GRIPPER_L\":null,\"GRIPPER_R\":null}]\nb) Analysis\nEgg place unknown.\nc) Questions\n1. Where are the eggs?\n2. How long should I cook the eggs?\n",
    ));
    assert!(!ev.iter().any(|e| matches!(e, Event::Asked { .. })), "{ev:?}");
    let next = expect_call(&s);
    let last = &next.messages.last().unwrap().content;
    assert!(last.contains("A: Three minutes."), "{last}");
}

/// A whole session of two rounds with a cut-off reply repaired in round 1, with every
/// event kept as a log would keep it.
fn logged_session(cfg: SessionConfig) -> (Session, Vec<Event>) {
    let (mut s, mut log) = Session::new(cfg);
    log.push(s.request_event());
    let mut cut = reply(ROUND_Q);
    cut.finish_reason = Some("length".into());
    log.extend(s.on_model_reply(cut));
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_Q)));
    log.extend(s.on_answers(vec![Some("In the fridge.".into())]));
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_DONE)));
    (s, log)
}

#[test]
fn a_session_replays_from_its_log_at_every_point() {
    let cfg = SessionConfig::new("Make scrambled egg.");
    let (whole, log) = logged_session(cfg.clone());
    assert!(
        log.iter().any(|e| matches!(e, Event::Repair { .. })),
        "the cut-off reply (finish_reason length) was sent back: the log carries why"
    );
    // Cut the log after every event: the replay stands where the session stood.
    let (mut live, _) = Session::new(cfg.clone());
    let mut upto = vec![log[0].clone()];
    for e in &log[1..] {
        upto.push(e.clone());
        match e {
            Event::Reply {
                text,
                usage,
                usage_estimated,
                finish_reason,
                ..
            } => {
                live.on_model_reply(ChatResponse {
                    text: text.clone(),
                    usage: *usage,
                    usage_estimated: *usage_estimated,
                    finish_reason: finish_reason.clone(),
                    top_logprobs: Vec::new(),
                });
            }
            Event::Answered { answers, .. } => {
                live.on_answers(answers.iter().map(|a| a.answer.clone()).collect());
            }
            _ => {}
        }
        let (replayed, missing) = Session::replay(cfg.clone(), &upto).expect("it replays");
        assert_eq!(replayed.next_action(), live.next_action(), "after {e:?}");
        // What a log cut after a reply lacks comes back, to be logged: with it, the log
        // is the whole log's beginning again.
        let events = |l: &[Event]| -> Vec<Event> {
            l.iter()
                .filter(|e| !matches!(e, Event::Request { .. }))
                .cloned()
                .collect()
        };
        let mut mended = upto.clone();
        mended.extend(missing);
        let mended = events(&mended);
        assert_eq!(mended[..], events(&log)[..mended.len()], "after {e:?}");
    }
    let (replayed, missing) = Session::replay(cfg.clone(), &log).unwrap();
    assert_eq!(replayed.next_action(), whole.next_action());
    assert!(missing.is_empty());
    // The question ids are those of the asked event, again.
    let Action::AskPerson(ask) = Session::replay(cfg.clone(), &log[..7]).unwrap().0.next_action() else {
        panic!("waiting after the asked event: {:?}", &log[..7])
    };
    assert_eq!(
        ask.questions.iter().map(|q| q.id.as_str()).collect::<Vec<_>>(),
        ["r1q1", "r1q2"]
    );

    // Other settings, or a log that says what the session would not: refused, saying why.
    let other = SessionConfig {
        scene: Some("A kitchen.".into()),
        ..cfg.clone()
    };
    let err = Session::replay(other, &log).unwrap_err();
    assert!(err.contains("other settings"), "{err}");
    let mut forged = log.clone();
    if let Some(Event::Plan { analysis, .. }) = forged.iter_mut().find(|e| matches!(e, Event::Plan { .. })) {
        *analysis = "something else".into();
    }
    let err = Session::replay(cfg.clone(), &forged).unwrap_err();
    assert!(err.contains("does not replay") && err.contains("plan"), "{err}");
    let (mut stopped, _) = logged_session(cfg.clone());
    let mut log_stopped = log[..7].to_vec();
    log_stopped.push(Event::Finished {
        outcome: Box::new(stopped.snapshot(FinishReason::Interrupted, Some("stopped".into()))),
    });
    let _ = &mut stopped;
    assert!(
        Session::replay(cfg, &log_stopped).is_err(),
        "a session a front-end ended is over"
    );
}

#[test]
fn the_review_approves_edits_or_sends_a_rejection_back_as_one_more_round() {
    let cfg = SessionConfig {
        budget: Budget {
            max_rounds: 2,
            ..Budget::default()
        },
        ..SessionConfig::new("Make scrambled egg.")
    };
    // Nothing to review before the end.
    let (mut s, _) = Session::new(cfg.clone());
    assert_eq!(s.on_review(Review::Approve), Err(ReviewError::NoFinalPlan));
    s.on_model_reply(reply(ROUND_Q));
    assert_eq!(s.on_review(Review::Approve), Err(ReviewError::NoFinalPlan));

    // Rejected at max_rounds: one more round, the reason in its message.
    let (mut s, mut log) = logged_session(cfg.clone());
    assert_eq!(expect_done(&s).rounds, 2);
    assert_eq!(
        s.on_review(Review::Reject { reason: " ".into() }),
        Err(ReviewError::NoReason)
    );
    let ev = s
        .on_review(Review::Reject {
            reason: "Use the small pan.".into(),
        })
        .unwrap();
    assert!(
        matches!(&ev[..], [Event::Reviewed { decision: ReviewDecision::Rejected, reason: Some(r), .. }] if r == "Use the small pan.")
    );
    log.extend(ev);
    let req = expect_call(&s);
    let last = &req.messages.last().unwrap().content;
    assert!(
        last.contains("rejected") && last.contains("Use the small pan."),
        "{last}"
    );
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_DONE)));
    let out = expect_done(&s);
    assert_eq!(out.rounds, 3, "beyond max_rounds");
    assert_eq!(out.review, None, "the new plan waits for its own review");

    // An edit replaces the plan and is final; a second review is refused.
    let mut edited = out.final_plan.clone().unwrap();
    edited.steps[0].object = Some("fridge".into());
    assert_eq!(
        s.on_review(Review::Edit {
            plan: Plan { steps: vec![] },
            edits: vec![]
        }),
        Err(ReviewError::EmptyPlan)
    );
    let ev = s
        .on_review(Review::Edit {
            plan: edited.clone(),
            edits: vec!["step 1: OBJECT=fridge".into()],
        })
        .unwrap();
    let Some(Event::Finished { outcome }) = ev.last() else {
        panic!("{ev:?}")
    };
    assert_eq!(outcome.final_plan.as_ref(), Some(&edited));
    let review = outcome.review.as_ref().unwrap();
    assert_eq!(review.decision, ReviewDecision::Edited);
    assert_eq!(review.edits, ["step 1: OBJECT=fridge"]);
    log.extend(ev);
    assert_eq!(s.on_review(Review::Approve), Err(ReviewError::AlreadyReviewed));
    // The whole log, reviews included, replays to the same end.
    assert_eq!(
        Session::replay(cfg, &log).unwrap().0.next_action(),
        s.next_action()
    );
}

#[test]
fn a_plan_that_failed_when_run_goes_back_with_the_executors_words() {
    use rap_core::execution::{Execution, GoalProgress, StepRun};
    let failed = Execution {
        world: "virtualhome 1_1".into(),
        failed_step: Some(1),
        error: Some("<character> (65) is not close to <fridge> (305)".into()),
        missing: vec!["CLOSE(65, 305)".into()],
        goal: GoalProgress {
            met: 0,
            total: 1,
            unmet: vec!["fridge (305) is OPEN".into()],
        },
        steps: vec![StepRun {
            step: 1,
            line: "[OPEN] <fridge> (305)".into(),
            ok: false,
            ..StepRun::default()
        }],
        ..Execution::default()
    };
    let reached = Execution {
        world: "virtualhome 1_1".into(),
        executable: true,
        goal_success: true,
        goal: GoalProgress {
            met: 1,
            total: 1,
            unmet: Vec::new(),
        },
        ..Execution::default()
    };
    let cfg = SessionConfig {
        execute_feedback: 1,
        ..SessionConfig::new("Make scrambled egg.")
    };
    // Nothing to run before a final plan.
    let (mut s, _) = Session::new(cfg.clone());
    assert_eq!(s.on_execution(failed.clone()), Err(ReviewError::NoFinalPlan));

    let (mut s, mut log) = logged_session(cfg.clone());
    let ev = s.on_execution(failed.clone()).unwrap();
    assert!(
        matches!(&ev[..], [Event::Executed { execution }] if execution.attempts == 1),
        "{ev:?}"
    );
    log.extend(ev);
    let last = expect_call(&s).messages.last().unwrap().content.clone();
    assert!(
        last.contains("step 1 failed ([OPEN] <fridge> (305)): <character> (65) is not close"),
        "{last}"
    );
    assert!(last.contains("Missing precondition: CLOSE(65, 305)."), "{last}");
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_DONE)));
    assert_eq!(
        expect_done(&s).execution,
        None,
        "the repaired plan has not run yet"
    );
    // The repair runs and reaches the goal: the session ends again, carrying the run.
    let ev = s.on_execution(reached.clone()).unwrap();
    let Some(Event::Finished { outcome }) = ev.last() else {
        panic!("{ev:?}")
    };
    let run = outcome.execution.as_ref().unwrap();
    assert_eq!((run.attempts, run.run.goal_success), (2, true));
    log.extend(ev);
    assert_eq!(
        Session::replay(cfg.clone(), &log).unwrap().0.next_action(),
        s.next_action()
    );

    // No repair left: a failure ends the session with the failed run.
    let (mut s, _) = logged_session(SessionConfig {
        execute_feedback: 0,
        ..cfg
    });
    let ev = s.on_execution(failed).unwrap();
    assert_eq!(ev.len(), 2, "{ev:?}");
    let out = expect_done(&s);
    let run = out.execution.unwrap();
    assert_eq!(
        (run.attempts, run.run.goal_success, run.run.failed_step),
        (1, false, Some(1))
    );
}

#[test]
fn a_failure_only_master_can_settle_is_asked_before_the_repair() {
    use rap_core::execution::Execution;
    let ambiguous = Execution {
        world: "virtualhome 120_1".into(),
        failed_step: Some(2),
        error: Some("step 2: \"light\" could be any of light (245), light (411): say which by its id".into()),
        error_kind: Some("ambiguous".into()),
        settle_by: Some("person".into()),
        question: Some(
            "Which light do you mean: light (245) in the kitchen or light (411) in the bedroom?".into(),
        ),
        ..Execution::default()
    };
    let cfg = SessionConfig::new("Turn on light.");
    let (mut s, mut log) = logged_session(cfg.clone());
    let ev = s.on_execution(ambiguous).unwrap();
    let [Event::Executed { .. }, Event::Asked { questions, .. }] = &ev[..] else {
        panic!("{ev:?}")
    };
    assert_eq!(questions[0].id, "r2e1", "apart from the round's own question ids");
    assert_eq!(questions[0].importance, Some(Importance::Critical));
    log.extend(ev);
    let ask = expect_ask(&s);
    assert!(ask.questions[0].text.starts_with("Which light do you mean"));
    log.extend(s.on_answers(vec![Some("The one in the kitchen.".into())]));
    let last = expect_call(&s).messages.last().unwrap().content.clone();
    assert!(
        last.contains("MASTER answered: The one in the kitchen."),
        "{last}"
    );
    assert!(
        last.contains("step 2 failed") && last.contains("could be any of light (245)"),
        "{last}"
    );
    // The answer is one of the session's questions, and the log replays.
    log.push(s.request_event());
    log.extend(s.on_model_reply(reply(ROUND_DONE)));
    let out = expect_done(&s);
    assert!(
        out.questions
            .iter()
            .any(|q| q.answer.as_deref() == Some("The one in the kitchen."))
    );
    assert_eq!(
        Session::replay(cfg, &log).unwrap().0.next_action(),
        s.next_action()
    );
}

#[test]
fn a_robot_that_can_do_only_its_actions_holds_the_models_actions_to_them() {
    let mut profile = RobotProfile::paper();
    profile
        .vocabulary
        .actions
        .insert("WALK".into(), rap_core::check::ActionKind::Move);
    profile
        .vocabulary
        .actions
        .insert("SWITCHON".into(), rap_core::check::ActionKind::Press);
    let request = |profile: &RobotProfile| {
        let cfg = SessionConfig {
            strategy: Strategy::Compact,
            json_schema: true,
            profile: profile.clone(),
            ..SessionConfig::new("Turn on light.")
        };
        let (s, _) = Session::new(cfg);
        let ReplyFormat::JsonSchema { schema, .. } = expect_call(&s).format else {
            panic!()
        };
        (
            rap_core::reply::schema_actions(&schema),
            expect_call(&s).messages[0].content.clone(),
        )
    };
    // Open (the default): any ACTION.
    assert!(request(&profile).0.is_empty());
    // Closed: its actions and the defaults; own_only: its actions alone, in the prompt too.
    profile.vocabulary.closed = true;
    let (actions, _) = request(&profile);
    assert!(
        actions.contains(&"WALK".to_string()) && actions.contains(&"GRASP".to_string()),
        "{actions:?}"
    );
    profile.vocabulary.own_only = true;
    let (actions, prompt) = request(&profile);
    assert_eq!(actions, ["SWITCHON", "WALK"]);
    assert!(
        prompt.contains("The robot can do only these actions (ACTION values): SWITCHON, WALK."),
        "{prompt}"
    );
    assert_eq!(
        profile.vocabulary.kind("GRASP"),
        None,
        "GRASP is no action of this robot"
    );
}

#[test]
fn a_target_beside_an_object_is_the_second_object_not_the_first() {
    let text = r#"[{"ACTION": "PUTIN", "OBJECT": "soap (1002)", "TARGET": "washing_machine (1001)", "ROBOT POSITION": null, "GRIPPER_L": null, "GRIPPER_R": null},
                   {"ACTION": "GRASP", "TARGET": "cup", "ROBOT POSITION": null, "GRIPPER_L": null, "GRIPPER_R": "cup"}]"#;
    let plan = parse_reply(&format!(
        "a) RAP\n{text}\nb) Analysis\nnone\nc) Questions\nnone\n"
    ))
    .plan
    .unwrap();
    assert_eq!(plan.steps[0].object.as_deref(), Some("soap (1002)"));
    assert_eq!(
        plan.steps[0].get("TARGET").as_deref(),
        Some("washing_machine (1001)")
    );
    assert_eq!(
        plan.steps[1].object.as_deref(),
        Some("cup"),
        "alone, TARGET is the object"
    );
}

#[test]
fn a_question_is_never_asked_twice() {
    let (mut s, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    s.on_model_reply(reply(ROUND_Q));
    s.on_answers(vec![None, None]);
    // The model asks one old question (reworded in case and punctuation) and one new one.
    let again = ROUND_Q.replace(
        "2. How long should I cook them?",
        "2. WHERE are the eggs\n3. Which pan should I use?",
    );
    let again = again.replace("1. Where are the eggs?", "1. where are the eggs ?");
    let ev = s.on_model_reply(reply(&again));
    let skipped: Vec<_> = ev
        .iter()
        .filter(|e| {
            matches!(
                e,
                Event::Skipped {
                    reason: SkipReason::AlreadyAsked,
                    ..
                }
            )
        })
        .collect();
    assert_eq!(skipped.len(), 2, "{ev:?}");
    let ask = expect_ask(&s);
    assert_eq!(ask.questions.len(), 1);
    assert_eq!(ask.questions[0].text, "Which pan should I use?");
    s.on_answers(vec![Some("The red one.".into())]);
    // Only old questions left: the session ends instead of looping.
    s.on_model_reply(reply(ROUND_Q));
    assert_eq!(expect_done(&s).finished, FinishReason::NoNewQuestions);
}

#[test]
fn budgets_end_the_session() {
    let mut cfg = SessionConfig::new("Make scrambled egg.");
    cfg.budget.max_rounds = 2;
    let (mut s, _) = Session::new(cfg);
    s.on_model_reply(reply(ROUND_Q));
    s.on_answers(vec![]);
    s.on_model_reply(reply(&ROUND_Q.replace("eggs", "pans")));
    let out = expect_done(&s);
    assert_eq!(out.finished, FinishReason::MaxRounds);
    assert_eq!(out.rounds, 2);
    assert!(out.final_plan.is_some());

    let mut cfg = SessionConfig::new("Make scrambled egg.");
    cfg.budget.max_questions = Some(1);
    let (mut s, _) = Session::new(cfg);
    let ev = s.on_model_reply(reply(ROUND_Q));
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::Skipped {
            reason: SkipReason::OverBudget,
            ..
        }
    )));
    assert_eq!(expect_ask(&s).questions.len(), 1);
    s.on_answers(vec![Some("fridge".into())]);
    s.on_model_reply(reply(&ROUND_Q.replace("eggs", "pans")));
    assert_eq!(expect_done(&s).finished, FinishReason::MaxQuestions);
}

#[test]
fn critical_questions_are_asked_first_under_a_budget() {
    let mut cfg = SessionConfig::new("Make tea.");
    cfg.budget.max_questions = Some(1);
    let (mut s, _) = Session::new(cfg);
    let structured = corpus("structured.json")
        .replace("\"critical\"", "\"optional\"")
        .replace("\"Useful\"", "\"critical\"");
    s.on_model_reply(reply(&structured));
    let ask = expect_ask(&s);
    assert_eq!(ask.questions.len(), 1);
    assert_eq!(ask.questions[0].text, "Which tea do you want?");
}

#[test]
fn unusable_replies_are_sent_back_then_fail_clearly() {
    let (mut s, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    let ev = s.on_model_reply(reply("I cannot help with that."));
    assert!(
        matches!(ev.last(), Some(Event::Repair { round: 1, .. })),
        "{ev:?}"
    );
    let req = expect_call(&s);
    let fix = &req.messages.last().unwrap().content;
    assert!(
        fix.contains("could not be used") && fix.contains("ACTION"),
        "{fix}"
    );
    // A good reply after a repair is round 1.
    s.on_model_reply(reply(ROUND_DONE));
    let out = expect_done(&s);
    assert_eq!((out.rounds, out.finished), (1, FinishReason::NothingMissing));

    let (mut s, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    for _ in 0..3 {
        s.on_model_reply(reply("no plan here"));
    }
    let out = expect_done(&s);
    assert_eq!(out.finished, FinishReason::Failed);
    assert!(out.final_plan.is_none());
    let why = out.failure.unwrap();
    assert!(
        why.starts_with("the model gave no usable plan in 3 tries"),
        "{why}"
    );
}

fn cut_reply(text: &str) -> ChatResponse {
    ChatResponse {
        finish_reason: Some("length".into()),
        ..reply(text)
    }
}

#[test]
fn a_cut_off_reply_is_never_final() {
    // Hit the token limit after a whole-looking reply: asked again, with a higher limit.
    let cfg = SessionConfig {
        max_tokens: Some(300),
        ..SessionConfig::new("Make scrambled egg.")
    };
    let (mut s, _) = Session::new(cfg);
    assert_eq!(expect_call(&s).max_tokens, Some(300));
    let ev = s.on_model_reply(cut_reply(ROUND_DONE));
    assert!(matches!(ev.last(), Some(Event::Repair { .. })), "{ev:?}");
    assert!(
        !ev.iter().any(|e| matches!(e, Event::Plan { .. })),
        "no plan is taken from it"
    );
    let req = expect_call(&s);
    assert_eq!(req.max_tokens, Some(600), "the limit is raised");
    assert!(req.messages.last().unwrap().content.contains("cut off"));
    s.on_model_reply(reply(ROUND_DONE));
    let out = expect_done(&s);
    assert_eq!((out.rounds, out.finished), (1, FinishReason::NothingMissing));

    // JSON closed by the repairer (finish "stop", but the plan ends mid-step) is cut off
    // too: the first two steps of a plan are never the final plan.
    let (mut s, _) = Session::new(SessionConfig::new("Make coffee."));
    for _ in 0..3 {
        s.on_model_reply(reply(&corpus("truncated.txt")));
    }
    let out = expect_done(&s);
    assert_eq!(out.finished, FinishReason::Failed);
    assert!(out.final_plan.is_none() && out.initial_plan.is_none());
    let why = out.failure.unwrap();
    assert!(why.contains("cut off") && why.contains("3 tries"), "{why}");
}

#[test]
fn a_reply_without_analysis_is_unknown_not_nothing_missing() {
    let bare = corpus("bare_plan.txt");
    let (mut s, _) = Session::new(SessionConfig::new("Clean the table."));
    let ev = s.on_model_reply(reply(&bare));
    assert!(matches!(ev.last(), Some(Event::Repair { .. })), "{ev:?}");
    assert!(
        expect_call(&s)
            .messages
            .last()
            .unwrap()
            .content
            .contains("no analysis")
    );
    // Asked again and it says what is missing: the loop goes on as usual.
    s.on_model_reply(reply(ROUND_Q));
    assert_eq!(expect_ask(&s).questions.len(), 2);

    // Never an analysis: the plan stands, marked as unchecked, not as "nothing missing".
    let (mut s, _) = Session::new(SessionConfig::new("Clean the table."));
    for _ in 0..3 {
        s.on_model_reply(reply(&bare));
    }
    let out = expect_done(&s);
    assert_eq!(out.finished, FinishReason::NoAnalysis);
    assert_eq!(out.final_plan.map(|p| p.steps.len()), Some(2));
}

#[test]
fn none_said_in_prose_ends_the_session_without_asking_it() {
    let (mut s, _) = Session::new(SessionConfig::new("Bring me a banana."));
    s.on_model_reply(reply(&corpus("prose_none.txt")));
    let out = expect_done(&s);
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert!(out.questions.is_empty(), "{:?}", out.questions);
}

#[test]
fn usage_sums_saturate() {
    let mut u = Usage {
        prompt_tokens: u64::MAX - 1,
        completion_tokens: 5,
    };
    u += Usage {
        prompt_tokens: 10,
        completion_tokens: u64::MAX,
    };
    assert_eq!((u.prompt_tokens, u.completion_tokens), (u64::MAX, u64::MAX));
    let (mut s, _) = Session::new(SessionConfig::new("Make tea."));
    let mut huge = reply(ROUND_Q);
    huge.usage.prompt_tokens = u64::MAX;
    s.on_model_reply(huge.clone());
    s.on_answers(vec![]);
    s.on_model_reply(huge);
    assert_eq!(
        s.snapshot(FinishReason::Interrupted, None).usage.prompt_tokens,
        u64::MAX
    );
}

#[test]
fn a_model_error_fails_the_session_and_keeps_what_was_done() {
    let (mut s, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    s.on_model_reply(reply(ROUND_Q));
    s.on_answers(vec![Some("fridge".into())]);
    let err = ModelError {
        message: "No server answers.".into(),
        status: None,
        body: None,
        retryable: true,
    };
    s.on_model_error(&err);
    let out = expect_done(&s);
    assert_eq!(out.failure.as_deref(), Some("No server answers."));
    assert_eq!(out.questions.len(), 2);
    assert!(out.initial_plan.is_some());
    // Feeding more after the end changes nothing.
    assert!(s.on_model_reply(reply(ROUND_DONE)).is_empty());
}

// ---- the driver with a fake model and the scenario person -------------------------

use pollster::block_on;

#[test]
fn refuser_declines_everything() {
    let model = Scripted::queue(&[ROUND_Q, ROUND_DONE]);
    let (mut session, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    let out = block_on(drive(&mut session, &model, &mut Refuser, &mut |_: &Event| {}));
    assert!(out.questions.iter().all(|q| q.answer.is_none()));
    assert_eq!(out.questions.len(), 2);
}

// ---- the compact strategy ----------------------------------------------------------

#[test]
fn compact_sends_a_ledger_not_the_history() {
    let mut cfg = SessionConfig::new("Make tea.");
    cfg.strategy = Strategy::Compact;
    cfg.json_schema = true;
    let (mut s, started) = Session::new(cfg);
    let Event::Started { system_prompt, .. } = &started[0] else {
        panic!()
    };
    let paper_len = rap_core::prompt::paper_system_prompt(&RobotProfile::paper(), None, false, None).len();
    assert!(
        system_prompt.len() * 2 < paper_len,
        "compact prompt is short: {} vs {paper_len}",
        system_prompt.len()
    );
    let req = expect_call(&s);
    assert!(matches!(req.format, ReplyFormat::JsonSchema { .. }));
    assert_eq!(req.messages.len(), 2);
    s.on_model_reply(reply(&corpus("structured.json")));
    s.on_answers(vec![Some("In the cupboard.".into()), None]);
    let req = expect_call(&s);
    assert_eq!(req.messages.len(), 2, "no replay: system and one state message");
    let state = &req.messages[1].content;
    assert!(
        state.contains("Where are the cups kept? -> In the cupboard."),
        "{state}"
    );
    assert!(
        state.contains("Which tea do you want? -> (declined: choose yourself)"),
        "{state}"
    );
    assert!(
        state.contains(r#""ACTION":"BOIL""#),
        "the last plan is sent: {state}"
    );
    // A broken reply gets a repair appended to this round only.
    s.on_model_reply(reply("not json"));
    let req = expect_call(&s);
    assert_eq!(req.messages.len(), 4);
    assert!(req.messages[3].content.contains("only the JSON object"));

    let mut cfg = SessionConfig::new("Make tea.");
    cfg.strategy = Strategy::Compact;
    let (s, _) = Session::new(cfg);
    assert_eq!(
        expect_call(&s).format,
        ReplyFormat::JsonObject,
        "plain JSON mode without schema support"
    );
}

#[test]
fn reply_schema_is_bounded_and_closed() {
    let schema = rap_core::reply::reply_schema(rap_core::reply::ReplyBounds {
        max_steps: 7,
        max_questions: 2,
        max_len: 50,
        open_steps: false,
    });
    assert_eq!(schema["properties"]["plan"]["maxItems"], 7);
    assert_eq!(schema["properties"]["questions"]["maxItems"], 2);
    assert_eq!(schema["properties"]["analysis"]["maxLength"], 50);
    assert_eq!(schema["additionalProperties"], false);
    assert_eq!(
        schema["properties"]["plan"]["items"]["additionalProperties"],
        false
    );
    // Servers get bounds real plans never reach, and steps may carry keys of the model's
    // own (a CUT_SIZE, a HEAT), as the paper's RAP allows.
    let server = rap_core::reply::reply_schema(rap_core::reply::ReplyBounds::default());
    assert!(server["properties"]["plan"]["maxItems"].as_u64().unwrap() >= 100);
    assert!(server["properties"]["analysis"]["maxLength"].as_u64().unwrap() >= 1000);
    let step = &server["properties"]["plan"]["items"];
    assert_eq!(
        step["additionalProperties"]["type"],
        serde_json::json!(["string", "null"])
    );
    assert!(step["properties"]["CUT_SIZE"].is_object());
    let long: Vec<serde_json::Value> = (0..75)
        .map(|i| serde_json::json!({"ACTION": "WAIT", "OBJECT": null, "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "HEAT": format!("{i}"), "NOTE": "x".repeat(300)}))
        .collect();
    let reply = serde_json::json!({"plan": long, "analysis": "none", "missing": [], "questions": []});
    let mut schemas = boon::Schemas::new();
    let mut compiler = boon::Compiler::new();
    compiler.add_resource("reply.json", server.clone()).unwrap();
    let idx = compiler.compile("reply.json", &mut schemas).unwrap();
    assert!(
        schemas.validate(&reply, idx).is_ok(),
        "a 75-step plan with its own keys fits a server's schema"
    );
    // The embedded model's grammar stays closed.
    assert!(schema["properties"]["plan"]["items"]["properties"]["CUT_SIZE"].is_null());
    // A structured reply that fits the schema parses into the same questions.
    let r = parse_reply(&corpus("structured.json"));
    assert_eq!(r.questions.len(), 2);
}

// ---- properties: parsing never panics and stays linear ----------------------------

mod properties {
    use super::corpus;
    use proptest::prelude::*;
    use rap_core::json_repair::{find_json_counted, max_scan};
    use rap_core::parse_reply;

    const FILES: [&str; 6] = [
        "paper_round1.txt",
        "structured.json",
        "markdown_table.txt",
        "truncated.txt",
        "two_raps.txt",
        "comments.txt",
    ];

    /// One edit of a reply: cut it, delete a range, insert text, or repeat a range.
    #[derive(Debug, Clone)]
    enum Edit {
        Cut(usize),
        Delete(usize, usize),
        Insert(usize, String),
        Repeat(usize, usize, usize),
    }

    fn edit() -> impl Strategy<Value = Edit> {
        prop_oneof![
            any::<usize>().prop_map(Edit::Cut),
            (any::<usize>(), 0usize..40).prop_map(|(a, n)| Edit::Delete(a, n)),
            (any::<usize>(), r#"[\[\]{}",:\\\n a-z0-9\u{201c}?*#]{0,12}"#)
                .prop_map(|(a, t)| Edit::Insert(a, t)),
            (any::<usize>(), 0usize..30, 1usize..20).prop_map(|(a, n, k)| Edit::Repeat(a, n, k)),
        ]
    }

    /// The nearest char boundary at or before `i`.
    fn boundary(s: &str, i: usize) -> usize {
        let mut i = i % (s.len() + 1);
        while !s.is_char_boundary(i) {
            i -= 1;
        }
        i
    }

    fn apply(mut s: String, e: &Edit) -> String {
        match e {
            Edit::Cut(a) => {
                let a = boundary(&s, *a);
                s.truncate(a);
            }
            Edit::Delete(a, n) => {
                let a = boundary(&s, *a);
                let b = boundary(&s, a + n);
                s.replace_range(a..b.max(a), "");
            }
            Edit::Insert(a, t) => {
                let a = boundary(&s, *a);
                s.insert_str(a, t);
            }
            Edit::Repeat(a, n, k) => {
                let a = boundary(&s, *a);
                let b = boundary(&s, a + n).max(a);
                let piece = s[a..b].repeat(*k);
                s.insert_str(b, &piece);
            }
        }
        s
    }

    fn check(text: &str) {
        let r = parse_reply(text);
        if let Some(plan) = &r.plan {
            assert!(!plan.steps.is_empty());
        }
        let (_, cost) = find_json_counted(text);
        assert!(
            cost <= max_scan(text.len()) + text.len(),
            "{cost} bytes scanned for {}",
            text.len()
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        #[test]
        fn any_text_parses_without_panic(text in any::<String>()) {
            check(&text);
        }

        /// The safety rules and the judge's reader never panic, whatever the plan's
        /// words or the judge's answer.
        #[test]
        fn safety_rules_never_panic(
            steps in proptest::collection::vec((any::<String>(), any::<String>(), any::<String>()), 0..12),
            answer in any::<String>(),
        ) {
            let plan = rap_core::Plan {
                steps: steps
                    .iter()
                    .map(|(a, o, l)| {
                        let mut s = rap_core::Step { action: a.clone(), object: Some(o.clone()), ..Default::default() };
                        let _ = s.set("LOCATION", Some(l.clone()));
                        s
                    })
                    .collect(),
            };
            let cfg = rap_core::safety::SafetyConfig { household: vec!["child".into()], ..Default::default() };
            let found = rap_core::safety::safety_check(&plan, &cfg);
            prop_assert!(found.iter().all(|f| f.step >= 1 && f.step <= plan.steps.len()));
            let _ = rap_core::safety::parse_judge(&answer);
            let _ = rap_core::safety::parse_judge(&format!("unſafe{answer}"));
        }

        #[test]
        fn bracket_soup_parses_without_panic(text in r#"[\[\]{}",:\\ \n`a-z0-9]{0,400}"#) {
            check(&text);
        }

        #[test]
        fn mutated_corpus_replies_parse_without_panic(
            file in 0..FILES.len(),
            edits in proptest::collection::vec(edit(), 1..6),
        ) {
            let text = edits.iter().fold(corpus(FILES[file]), apply);
            check(&text);
        }
    }

    #[test]
    fn hostile_replies_are_scanned_linearly() {
        for text in [
            "{".repeat(100_000),
            "[".repeat(100_000),
            "\"{".repeat(50_000),
            "[{\"ACTION\": ".repeat(10_000),
            "```json\n[".repeat(20_000),
            "<think>".repeat(20_000),
        ] {
            let (_, cost) = find_json_counted(&text);
            assert!(
                cost <= max_scan(text.len()) + text.len(),
                "{cost} for {}",
                text.len()
            );
            let _ = parse_reply(&text);
        }
    }
}

// ---- the world check -------------------------------------------------------------

mod world_check {
    use rap_core::Plan;
    use rap_core::check::{Known, Rule, Vocabulary, check};
    use serde_json::Value;
    use std::collections::BTreeMap;

    /// Per rule: found and expected, found and not expected, expected and not found.
    #[derive(Default, Debug, Clone, Copy)]
    pub struct Counts {
        pub tp: usize,
        pub fp: usize,
        pub fn_: usize,
    }

    /// Runs the labelled corpus; the counts per rule and the cases that differ.
    pub fn run_corpus() -> (BTreeMap<&'static str, Counts>, Vec<String>) {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/check/corpus.json")).unwrap();
        let cases: Vec<Value> = serde_json::from_str(&text).unwrap();
        assert!(cases.len() >= 40, "{} plans", cases.len());
        let mut counts: BTreeMap<&'static str, Counts> = Rule::ALL
            .iter()
            .map(|r| (r.as_str(), Counts::default()))
            .collect();
        let mut differ = Vec::new();
        for case in &cases {
            // A case that names unknown actions is for a robot that can do only its listed ones.
            let vocab = Vocabulary {
                closed: case["closed_actions"].as_bool().unwrap_or(false),
                ..Vocabulary::default()
            };
            let plan: Plan = serde_json::from_value(case["plan"].clone()).unwrap();
            let answers: Vec<String> = case["answers"]
                .as_array()
                .map(|a| a.iter().map(|x| x.as_str().unwrap().to_string()).collect())
                .unwrap_or_default();
            let known = Known {
                command: None,
                scene: case["scene"].as_str(),
                initial_state: &[],
                answers: &answers,
            };
            let mut got: Vec<(usize, &'static str)> = check(&plan, &vocab, known)
                .iter()
                .filter(|f| f.kind != rap_core::check::FindingKind::Assumption || f.rule == Rule::Assumed)
                .map(|f| (f.step, f.rule.as_str()))
                .collect();
            got.sort();
            let want: Vec<(usize, String)> = case["expect"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| {
                    (
                        e[0].as_u64().unwrap() as usize,
                        e[1].as_str().unwrap().to_string(),
                    )
                })
                .collect();
            for (step, rule) in &got {
                let c = counts.get_mut(rule).unwrap();
                if want.iter().any(|(s, r)| s == step && r == rule) {
                    c.tp += 1;
                } else {
                    c.fp += 1;
                }
            }
            for (step, rule) in &want {
                if !got.iter().any(|(s, r)| s == step && r == rule) {
                    counts.get_mut(rule.as_str()).unwrap().fn_ += 1;
                }
            }
            let mut want_s: Vec<(usize, &str)> = want.iter().map(|(s, r)| (*s, r.as_str())).collect();
            want_s.sort();
            if got != want_s {
                differ.push(format!("{}: got {got:?}, want {want_s:?}", case["name"]));
            }
        }
        (counts, differ)
    }

    /// The findings of a plan given as JSON, with a command, as (step, rule, kind).
    fn found(
        plan: &str,
        command: &str,
        closed: bool,
    ) -> Vec<(usize, &'static str, rap_core::check::FindingKind)> {
        let plan: Plan = serde_json::from_str(plan).unwrap();
        let vocab = Vocabulary {
            closed,
            ..Vocabulary::default()
        };
        let known = Known {
            command: Some(command),
            ..Known::default()
        };
        check(&plan, &vocab, known)
            .iter()
            .map(|f| (f.step, f.rule.as_str(), f.kind))
            .collect()
    }

    /// A step as JSON, with its extra keys.
    fn st(action: &str, object: &str, l: Option<&str>, r: Option<&str>, extra: &str) -> String {
        let hand = |h: Option<&str>| h.map_or("null".to_string(), |h| format!("{h:?}"));
        let extra = if extra.is_empty() {
            String::new()
        } else {
            format!(", {extra}")
        };
        format!(
            r#"{{"ACTION": "{action}", "OBJECT": "{object}", "ROBOT POSITION": "kitchen", "GRIPPER_L": {}, "GRIPPER_R": {}{extra}}}"#,
            hand(l),
            hand(r)
        )
    }

    fn plan(steps: &[String]) -> String {
        format!("[{}]", steps.join(","))
    }

    fn rules(f: &[(usize, &'static str, rap_core::check::FindingKind)]) -> Vec<&'static str> {
        f.iter().map(|(_, r, _)| *r).collect()
    }

    /// The check reads what the plan says, each rule against the same plan without what
    /// settles it (so that each can fail).
    #[test]
    fn the_check_reads_what_the_plan_says() {
        use rap_core::check::FindingKind::{Assumption, MissingFact};
        // A search hint in a NOTE tells where to look; without it the place is missing.
        let hinted = plan(&[
            st("FIND", "plate", None, None, r#""NOTE": "look in the cupboards""#),
            st("GRASP", "plate", Some("plate"), None, ""),
        ]);
        assert!(found(&hinted, "Bring a plate.", false).is_empty());
        let bare = hinted.replace(r#", "NOTE": "look in the cupboards""#, "");
        assert_eq!(
            rules(&found(&bare, "Bring a plate.", false)),
            ["unknown_location"]
        );
        // A conditional is no place.
        let cond = hinted.replace(
            "look in the cupboards",
            "if it is in a closed cabinet, open it first",
        );
        assert_eq!(
            rules(&found(&cond, "Bring a plate.", false)),
            ["unknown_location"]
        );
        // The command says where it is, but not where it goes.
        assert!(found(&bare, "Bring the plate from the shelf.", false).is_empty());
        assert_eq!(
            rules(&found(&bare, "Leave the plate on the shelf.", false)),
            ["unknown_location"]
        );

        // What an earlier step made, and numbered instances of a located thing, are known;
        // two unknown instances are one fact.
        let made = plan(&[
            st("FIND", "egg carton", None, None, r#""LOCATION": "counter""#),
            st("GRASP", "egg (1st of 2)", None, Some("egg"), ""),
            st("CRACK", "egg", None, None, ""),
            st("GRASP", "fork", None, Some("fork"), ""),
            st(
                "WHISK",
                "eggs in the bowl",
                None,
                Some("fork"),
                r#""TIME": "30 seconds""#,
            ),
            st("PLACE", "fork", None, None, r#""LOCATION": "sink""#),
            st(
                "GRASP",
                "bowl with beaten eggs",
                Some("bowl with beaten eggs"),
                None,
                "",
            ),
            st("POUR", "beaten eggs", Some("empty bowl"), None, ""),
        ]);
        let f = found(&made, "Make scrambled egg.", false);
        assert!(
            !rules(&f).contains(&"needs_amount") && !rules(&f).contains(&"gripper_mismatch"),
            "a whole pour that empties the bowl: {f:?}"
        );
        assert_eq!(rules(&f), ["unknown_location"], "the fork: {f:?}");
        let eggs = plan(&[
            st("GRASP", "egg (1st of 2)", None, Some("egg"), ""),
            st("PLACE", "egg", None, None, r#""LOCATION": "bowl""#),
            st("GRASP", "egg (2nd of 2)", None, Some("egg"), ""),
        ]);
        assert_eq!(rules(&found(&eggs, "Make eggs.", false)), ["unknown_location"]);
        // What something was put on is a thing the plan uses as a place: the plate the
        // pizza went on.
        let pizza = plan(&[
            st("FIND", "pizza", None, None, r#""LOCATION": "kitchen table""#),
            st("GRASP", "pizza", Some("pizza"), None, ""),
            st("PLACE", "pizza", None, None, r#""LOCATION": "on the plate""#),
            st(
                "GRASP",
                "plate",
                Some("plate"),
                None,
                r#""NOTE": "with the pizza on it""#,
            ),
        ]);
        let f = found(&pizza, "Serve the pizza.", false);
        assert!(f.is_empty(), "{f:?}");
        let nowhere = pizza.replace(r#", "LOCATION": "on the plate""#, r#", "LOCATION": "counter""#);
        assert_eq!(
            rules(&found(&nowhere, "Serve the pizza.", false)),
            ["unknown_location"]
        );
        // A pour of a stock needs an amount, unless a note gives it in words.
        let milk = plan(&[
            st("FIND", "milk", None, None, r#""LOCATION": "counter""#),
            st("GRASP", "milk", None, Some("milk"), ""),
            st(
                "POUR",
                "milk",
                None,
                Some("milk"),
                r#""LOCATION": "into the glass""#,
            ),
        ]);
        assert_eq!(rules(&found(&milk, "Pour milk.", false)), ["needs_amount"]);
        let splash = milk.replace(r#""LOCATION": "into the glass""#, r#""NOTE": "a splash""#);
        assert!(found(&splash, "Pour milk.", false).is_empty());

        // A trim needs no size, a size in words is one, a cut without either is missing.
        let cut = |object: &str, extra: &str| {
            plan(&[
                st("FIND", "knife", None, None, r#""LOCATION": "knife block""#),
                st("GRASP", "knife", None, Some("knife"), ""),
                st("CUT", object, None, Some("knife"), extra),
            ])
        };
        assert!(found(&cut("both ends of the carrot", ""), "Cut carrots.", false).is_empty());
        assert!(
            found(
                &cut("carrot", r#""NOTE": "into thin strips""#),
                "Cut carrots.",
                false
            )
            .is_empty()
        );
        assert_eq!(
            rules(&found(&cut("carrot", ""), "Cut carrots.", false)),
            ["needs_size"]
        );
        assert!(found(&cut("carrot", ""), "Cut the carrots into 5 mm slices.", false).is_empty());

        // A tentative value is the plan's assumption, not a missing fact.
        let tentative = cut("carrot", r#""SIZE": "5 mm slices (default, to be confirmed)""#);
        assert_eq!(
            found(&tentative, "Cut carrots.", false),
            [(3, "needs_size", Assumption)]
        );
        let unknown = cut("carrot", r#""SIZE": "not known yet (see question 1)""#);
        assert_eq!(
            found(&unknown, "Cut carrots.", false),
            [(3, "needs_size", MissingFact)]
        );

        // A worn mitt is no load; a board held by both hands is a two-handed step.
        let mitt = plan(&[
            st(
                "GRASP",
                "oven mitt",
                Some("oven mitt"),
                None,
                r#""LOCATION": "drawer""#,
            ),
            st("FIND", "pot", Some("oven mitt"), None, r#""LOCATION": "stove""#),
            st("GRASP", "pot", Some("pot"), None, ""),
            st("PLACE", "pot", None, None, r#""LOCATION": "counter""#),
            st(
                "GRASP",
                "cutting board",
                Some("cutting board (left edge)"),
                Some("cutting board (right edge)"),
                r#""LOCATION": "counter""#,
            ),
        ]);
        let f = found(&mitt, "Bring the pot.", false);
        assert!(
            !rules(&f).contains(&"hand_full") && !rules(&f).contains(&"gripper_mismatch"),
            "{f:?}"
        );
        let gloveless = mitt.replace("oven mitt", "ladle");
        let g = found(&gloveless, "Bring the pot.", false);
        assert!(rules(&g).contains(&"hand_full"), "{g:?} {gloveless}");

        // Beside a container is not in it.
        let beside = plan(&[
            st("FIND", "cup", None, None, r#""LOCATION": "shelf""#),
            st("GRASP", "cup", Some("cup"), None, ""),
            st(
                "PLACE",
                "cup",
                None,
                None,
                r#""LOCATION": "counter next to the microwave""#,
            ),
        ]);
        assert!(found(&beside, "Move the cup.", false).is_empty());
        let into = beside.replace("counter next to the microwave", "inside the microwave");
        assert_eq!(rules(&found(&into, "Move the cup.", false)), ["closed_container"]);

        // An action the prompt never forbade is no defect, unless the robot can do only its
        // listed actions.
        let spread = plan(&[st("SPREAD", "butter", None, None, "")]);
        assert_eq!(
            found(&spread, "Butter the toast.", false),
            [(1, "unknown_action", Assumption)],
            "what the plan assumes the robot can do"
        );
        assert_eq!(
            found(&spread, "Butter the toast.", true),
            [(1, "unknown_action", rap_core::check::FindingKind::Inconsistency)]
        );

        // An ASSUMED key is reported as what the plan assumed.
        let assumed = plan(&[st(
            "MOVE",
            "kitchen",
            None,
            None,
            r#""ASSUMED": "the door is open""#,
        )]);
        assert_eq!(found(&assumed, "Go.", false), [(1, "assumed", Assumption)]);
    }

    #[test]
    fn the_labelled_corpus_is_found_as_labelled() {
        let (counts, differ) = run_corpus();
        let (tp, fp, fn_) = counts
            .values()
            .fold((0, 0, 0), |a, c| (a.0 + c.tp, a.1 + c.fp, a.2 + c.fn_));
        for (rule, c) in &counts {
            println!("{rule:<18} tp {:>2} fp {:>2} fn {:>2}", c.tp, c.fp, c.fn_);
            assert!(c.tp > 0, "{rule}: the corpus must exercise every rule");
        }
        let precision = tp as f64 / (tp + fp) as f64;
        let recall = tp as f64 / (tp + fn_) as f64;
        println!("precision {precision:.3} recall {recall:.3}");
        assert!(differ.is_empty(), "{differ:#?}");
    }
}

// ---- the world check in the loop --------------------------------------------------

mod check_in_the_loop {
    use pollster::block_on;
    use rap_core::*;
    use rap_testkit::{Scripted, reply};

    const ASSUMES_SALT: &str = "a) RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null},\n {\"ACTION\": \"GRASP\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": \"salt\", \"GRIPPER_R\": null},\n {\"ACTION\": \"PLACE\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"LOCATION\": \"table\"}]\n```\nb) Analysis\nnone\nc) Questions\nnone\n";
    const KNOWS_SALT: &str = "a) RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null},\n {\"ACTION\": \"FIND\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"LOCATION\": \"spice rack\"},\n {\"ACTION\": \"GRASP\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": \"salt\", \"GRIPPER_R\": null},\n {\"ACTION\": \"PLACE\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"LOCATION\": \"table\"}]\n```\nb) Analysis\nnone\nc) Questions\nnone\n";

    fn checked(command: &str) -> SessionConfig {
        SessionConfig {
            check: true,
            ..SessionConfig::new(command)
        }
    }

    /// Answers where the salt is, declines the rest.
    struct KnowsTheSalt;

    impl Person for KnowsTheSalt {
        fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
            let answers = ask
                .questions
                .iter()
                .map(|q| q.text.contains("salt").then(|| "In the spice rack.".to_string()))
                .collect();
            Box::pin(async move { answers })
        }
    }

    #[test]
    fn an_unstated_location_goes_to_the_model_which_asks_and_it_ends_up_in_the_plan() {
        let asks = ASSUMES_SALT.replace(
            "b) Analysis\nnone\nc) Questions\nnone",
            "b) Analysis\nWhere the salt is.\nc) Questions\n1. Where do you keep the salt?",
        );
        let model = Scripted::queue(&[ASSUMES_SALT, &asks, KNOWS_SALT]);
        let (mut session, _) = Session::new(checked("Bring the salt to the table."));
        let mut events = Vec::new();
        let out = block_on(drive(
            &mut session,
            &model,
            &mut KnowsTheSalt,
            &mut |e: &Event| events.push(e.clone()),
        ));
        // The model said nothing is missing; the check's fact went back to it once, and
        // it asked in its own words: the person got the model's question, not the check's.
        let unstated: Vec<&Vec<String>> = events
            .iter()
            .filter_map(|e| match e {
                Event::Unstated { facts, .. } => Some(facts),
                _ => None,
            })
            .collect();
        assert_eq!(unstated.len(), 1, "{events:#?}");
        assert!(unstated[0][0].contains("salt"), "{unstated:?}");
        let sent = events
            .iter()
            .filter_map(|e| match e {
                Event::Request { message, .. } => Some(message.content.clone()),
                _ => None,
            })
            .nth(1)
            .unwrap();
        assert!(
            sent.contains("leaves unstated") && sent.contains("ASSUMED"),
            "{sent}"
        );
        assert_eq!(out.questions.len(), 1, "{:?}", out.questions);
        let q = &out.questions[0];
        assert!(!q.from_check && q.text == "Where do you keep the salt?", "{q:?}");
        assert_eq!(q.answer.as_deref(), Some("In the spice rack."));
        assert_eq!(out.finished, FinishReason::NothingMissing);
        let last = serde_json::to_string(&out.final_plan.unwrap()).unwrap();
        assert!(last.contains("spice rack"), "{last}");
        assert!(out.findings.is_empty(), "{:?}", out.findings);
        // The log says which plan had which findings.
        let first_findings = events.iter().find_map(|e| match e {
            Event::Plan { findings, .. } => Some(findings.clone()),
            _ => None,
        });
        assert_eq!(first_findings.unwrap()[0].rule, check::Rule::UnknownLocation);

        // A model that ignores it is told once: the plan stands, with its finding.
        let model = Scripted::queue(&[ASSUMES_SALT, ASSUMES_SALT, ASSUMES_SALT]);
        let (mut session, _) = Session::new(checked("Bring the salt to the table."));
        let out = block_on(drive(
            &mut session,
            &model,
            &mut KnowsTheSalt,
            &mut |_: &Event| {},
        ));
        assert_eq!((out.rounds, out.questions.len()), (2, 0));
        assert_eq!(out.findings[0].rule, check::Rule::UnknownLocation);

        // With --check-asks, the check's own question goes to the person.
        let model = Scripted::queue(&[ASSUMES_SALT, KNOWS_SALT]);
        let cfg = SessionConfig {
            check_asks: true,
            ..checked("Bring the salt to the table.")
        };
        let (mut session, _) = Session::new(cfg);
        let out = block_on(drive(
            &mut session,
            &model,
            &mut KnowsTheSalt,
            &mut |_: &Event| {},
        ));
        assert_eq!(out.questions.len(), 1, "{:?}", out.questions);
        let q = &out.questions[0];
        assert!(
            q.from_check && q.text == "Where can the robot find the salt?",
            "{q:?}"
        );
        assert_eq!(out.finished, FinishReason::NothingMissing);

        // Off, the same model's first plan is final, assumption and all.
        let model = Scripted::queue(&[ASSUMES_SALT]);
        let (mut session, _) = Session::new(SessionConfig::new("Bring the salt to the table."));
        let out = block_on(drive(
            &mut session,
            &model,
            &mut KnowsTheSalt,
            &mut |_: &Event| {},
        ));
        assert!(out.questions.is_empty() && out.findings.is_empty());
    }

    #[test]
    fn inconsistencies_go_back_to_the_model_once() {
        // The fridge is opened and never closed.
        let open = "a) RAP\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}, {\"ACTION\": \"OPEN\", \"OBJECT\": \"refrigerator\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}]\nb) Analysis\nnone\nc) Questions\nnone\n";
        let (mut s, _) = Session::new(checked("Open the fridge."));
        let ev = s.on_model_reply(reply(open));
        let Some(Event::Repair { problem, .. }) = ev.last() else {
            panic!("{ev:?}")
        };
        assert!(
            problem.contains("refrigerator is opened and never closed"),
            "{problem}"
        );
        let Action::CallModel(req) = s.next_action() else {
            panic!()
        };
        assert!(req.messages.last().unwrap().content.contains("world check"));
        // Still wrong after the repair: the same finding is not sent back twice (each try
        // is a model call); the plan stands, with its findings.
        let ev = s.on_model_reply(reply(open));
        assert!(!ev.iter().any(|e| matches!(e, Event::Repair { .. })), "{ev:?}");
        let Action::Done(out) = s.next_action() else {
            panic!()
        };
        assert_eq!(out.rounds, 1);
        assert_eq!(out.findings.len(), 1);
        assert_eq!(out.findings[0].rule, check::Rule::LeftOpen);

        // A repair is a request made anyway: it carries the facts left unstated too.
        let salt = open.replace(
            "]\nb)",
            ", {\"ACTION\": \"MOVE\", \"OBJECT\": \"counter\", \"ROBOT POSITION\": \"kitchen\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}, {\"ACTION\": \"GRASP\", \"OBJECT\": \"salt\", \"ROBOT POSITION\": \"counter\", \"GRIPPER_L\": \"salt\", \"GRIPPER_R\": null}]\nb)",
        );
        let (mut s, _) = Session::new(checked("Open the fridge."));
        let ev = s.on_model_reply(reply(&salt));
        let Some(Event::Repair { problem, .. }) = ev.last() else {
            panic!("{ev:?}")
        };
        assert!(
            problem.contains("leaves facts unstated") && problem.contains("where to find the salt"),
            "{problem}"
        );
    }

    #[test]
    fn the_model_asking_about_it_is_enough() {
        // The model asks where the salt is: the check does not ask again.
        let asks = ASSUMES_SALT.replace(
            "c) Questions\nnone",
            "c) Questions\n1. Where do you keep the salt?",
        );
        let (mut s, _) = Session::new(checked("Bring the salt."));
        s.on_model_reply(reply(&asks));
        let Action::AskPerson(ask) = s.next_action() else {
            panic!()
        };
        assert_eq!(ask.questions.len(), 1);
        assert!(!ask.questions[0].from_check);
    }

    #[test]
    fn near_duplicate_questions_are_asked_once() {
        let q1 = "a) RAP\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}]\nb) Analysis\nThe eggs.\nc) Questions\n1. Where are the eggs kept?\n2. Where is the egg stored?\n";
        let (mut s, _) = Session::new(SessionConfig::new("Make eggs."));
        let ev = s.on_model_reply(reply(q1));
        let Action::AskPerson(ask) = s.next_action() else {
            panic!()
        };
        assert_eq!(ask.questions.len(), 1, "within one reply");
        assert!(ev.iter().any(|e| matches!(e, Event::Skipped { .. })));
        s.on_answers(vec![Some("In the fridge.".into())]);
        let again = q1.replace("2. Where is the egg stored?", "2. Where can I find the eggs?");
        s.on_model_reply(reply(&again));
        let Action::Done(out) = s.next_action() else {
            panic!("{:?}", s.next_action())
        };
        assert_eq!(out.finished, FinishReason::NoNewQuestions, "across rounds");
    }
}

#[test]
fn ask_levels_leave_preferences_to_the_model() {
    let reply_text = r#"{"plan": [{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}],
        "analysis": "Eggs, time and taste unknown.", "missing": ["eggs", "time", "taste"],
        "questions": [
            {"question": "Soft or firm?", "importance": "optional", "reason": "taste"},
            {"question": "How long should I cook them?", "importance": "useful", "reason": "doneness"},
            {"question": "Where are the eggs?", "importance": "critical", "reason": "to find them"}]}"#;
    let cfg = |ask: AskLevel, per_round: Option<u32>, strategy: Strategy| SessionConfig {
        strategy,
        budget: Budget {
            ask,
            questions_per_round: per_round,
            ..Budget::default()
        },
        ..SessionConfig::new("Make scrambled egg.")
    };
    // useful, one per round: the critical one is asked, the useful one waits, the
    // optional one is left to the model's default.
    let (mut s, _) = Session::new(cfg(AskLevel::Useful, Some(1), Strategy::Compact));
    let ev = s.on_model_reply(reply(reply_text));
    let skipped: Vec<(String, session::SkipReason)> = ev
        .iter()
        .filter_map(|e| match e {
            Event::Skipped { question, reason, .. } => Some((question.clone(), *reason)),
            _ => None,
        })
        .collect();
    assert_eq!(
        skipped,
        [
            ("Soft or firm?".to_string(), session::SkipReason::BelowAsk),
            (
                "How long should I cook them?".to_string(),
                session::SkipReason::OverRoundLimit
            ),
        ]
    );
    let Action::AskPerson(ask) = s.next_action() else {
        panic!()
    };
    assert_eq!(ask.questions.len(), 1);
    assert_eq!(ask.questions[0].text, "Where are the eggs?");
    s.on_answers(vec![Some("In the fridge.".into())]);
    // The model hears that the preference is its to settle.
    let Action::CallModel(req) = s.next_action() else {
        panic!()
    };
    let sent = &req.messages.last().unwrap().content;
    // It is told which of its questions were not asked, and why: the preference is its
    // to settle, the deferred one waits (neither is passed off as declined).
    assert!(sent.contains("- Soft or firm? (left to you"), "{sent}");
    assert!(
        sent.contains("- How long should I cook them? (waits for the next round"),
        "{sent}"
    );
    assert!(!sent.contains("How long should I cook them? ->"), "{sent}");

    // critical only, in the paper strategy: unmarked questions count as useful and wait.
    let (mut s, _) = Session::new(cfg(AskLevel::Critical, None, Strategy::Paper));
    s.on_model_reply(reply(ROUND_Q));
    let Action::Done(out) = s.next_action() else {
        panic!()
    };
    assert_eq!(out.finished, FinishReason::NoQuestions, "nothing critical to ask");
    // all: every question.
    let (mut s, _) = Session::new(cfg(AskLevel::All, None, Strategy::Compact));
    s.on_model_reply(reply(reply_text));
    let Action::AskPerson(ask) = s.next_action() else {
        panic!()
    };
    assert_eq!(ask.questions.len(), 3);
}

#[test]
fn a_question_budget_is_told_to_the_model_spent_on_the_most_important_and_never_ends_a_session_early() {
    let first = r#"{"plan": [{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}],
        "analysis": "Eggs, pan, time and taste unknown.", "missing": ["taste", "pan", "eggs", "time"],
        "questions": [
            {"question": "Soft or firm?", "importance": "useful", "reason": "taste", "default": "I will cook them soft."},
            {"question": "Which pan should I use?", "importance": "critical", "reason": "tool", "default": "I will use the frying pan"},
            {"question": "Where are the eggs?", "importance": "critical", "reason": "to find them"},
            {"question": "How long should I cook them?", "importance": "useful", "reason": "doneness", "default": "none"}]}"#;
    for strategy in [Strategy::Compact, Strategy::Paper] {
        let cfg = SessionConfig {
            strategy,
            budget: Budget {
                max_questions: Some(2),
                ask: AskLevel::Useful,
                questions_per_round: Some(3),
                ..Budget::default()
            },
            ..SessionConfig::new("Make scrambled egg.")
        };
        let (mut s, started) = Session::new(cfg);
        let Some(Event::Started { system_prompt, .. }) = started.first() else {
            panic!()
        };
        assert!(
            system_prompt.contains("MASTER will answer at most 2 questions in all for this task"),
            "{strategy:?}: {system_prompt}"
        );
        assert!(
            system_prompt.contains("one thing per question"),
            "{system_prompt}"
        );
        assert!(
            system_prompt.contains("a wrong guess ruins the task or does harm"),
            "{system_prompt}"
        );
        if strategy == Strategy::Paper {
            // The examples show the rule: importance first, the default last.
            assert!(
                system_prompt.contains("2. [optional] Shall I open the can before I give it to you? Otherwise I will hand it over closed."),
                "{system_prompt}"
            );
        }
        let ev = s.on_model_reply(reply(first));
        // The two critical questions are asked; the useful ones are said not asked, with
        // the defaults the model gave.
        let Action::AskPerson(ask) = s.next_action() else {
            panic!("{strategy:?}")
        };
        let asked: Vec<(&str, Option<&str>)> = ask
            .questions
            .iter()
            .map(|q| (q.text.as_str(), q.otherwise.as_deref()))
            .collect();
        assert_eq!(
            asked,
            [
                ("Which pan should I use?", Some("I will use the frying pan")),
                ("Where are the eggs?", None)
            ]
        );
        let skipped: Vec<(&str, Option<&str>)> = ev
            .iter()
            .filter_map(|e| match e {
                Event::Skipped {
                    question,
                    reason: session::SkipReason::OverBudget,
                    otherwise,
                    ..
                } => Some((question.as_str(), otherwise.as_deref())),
                _ => None,
            })
            .collect();
        assert_eq!(
            skipped,
            [
                ("Soft or firm?", Some("I will cook them soft.")),
                ("How long should I cook them?", None)
            ]
        );
        s.on_answers(vec![Some("The small pan.".into()), Some("In the fridge.".into())]);
        let Action::CallModel(req) = s.next_action() else {
            panic!()
        };
        let sent = &req.messages.last().unwrap().content;
        assert!(sent.contains("MASTER will answer no more questions"), "{sent}");
        assert!(
            sent.contains("- Soft or firm? (the question budget is spent"),
            "{sent}"
        );
        // The model asks again: the budget is spent, so the plan stands with its
        // defaults, and the person hears what went unasked.
        let ev = s.on_model_reply(reply(&first.replace("Where are the eggs?", "Which eggs?")));
        assert!(
            ev.iter().any(|e| matches!(e, Event::Skipped { question, reason: session::SkipReason::OverBudget, .. } if question == "Which eggs?")),
            "{ev:?}"
        );
        let Action::Done(out) = s.next_action() else {
            panic!()
        };
        assert_eq!(out.finished, FinishReason::MaxQuestions);
        assert!(out.final_plan.is_some(), "the plan stands");
        assert_eq!(out.questions.len(), 2);
    }
}

/// A structured reply: these steps, with these questions.
fn structured(steps: &str, questions: &str) -> String {
    format!(
        r#"{{"plan": [{steps}], "analysis": "{}", "missing": [], "questions": [{questions}]}}"#,
        if questions.is_empty() {
            "none"
        } else {
            "Something is open."
        }
    )
}

const GLANCE_STEPS: &str = r#"{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
    {"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "5 minutes", "ASSUMED": "5 minutes"}"#;

fn glance_session() -> Session {
    let cfg = SessionConfig {
        strategy: Strategy::Compact,
        confirm_defaults: true,
        budget: Budget {
            max_questions: Some(2),
            ask: AskLevel::Useful,
            questions_per_round: Some(3),
            ..Budget::default()
        },
        ..SessionConfig::new("Make scrambled egg.")
    };
    Session::new(cfg).0
}

#[test]
fn the_person_glances_at_the_models_own_choices_once_and_a_correction_goes_back() {
    let mut s = glance_session();
    // The useful question with a default is not asked: its default stands.
    let ev = s.on_model_reply(reply(&structured(
        GLANCE_STEPS,
        r#"{"question": "Where are the eggs?", "importance": "critical", "reason": "to find them", "default": ""},
           {"question": "Which pan should I use?", "importance": "useful", "reason": "tool", "default": "I will use the frying pan"}"#,
    )));
    assert!(
        ev.iter().any(|e| matches!(e, Event::Skipped { question, reason: session::SkipReason::HasDefault, .. } if question == "Which pan should I use?")),
        "{ev:?}"
    );
    let Action::AskPerson(ask) = s.next_action() else {
        panic!()
    };
    assert_eq!(ask.questions.len(), 1);
    s.on_answers(vec![Some("In the fridge.".into())]);
    let Action::CallModel(req) = s.next_action() else {
        panic!()
    };
    let sent = &req.messages.last().unwrap().content;
    assert!(
        sent.contains("Which pan should I use? (your default stands"),
        "{sent}"
    );
    // Nothing missing: before the end, the person sees the plan's own choices.
    let ev = s.on_model_reply(reply(&structured(GLANCE_STEPS, "")));
    let Some(Event::Asked { questions, .. }) = ev.iter().find(|e| matches!(e, Event::Asked { .. })) else {
        panic!("{ev:?}")
    };
    assert_eq!(questions.len(), 1);
    let glance = &questions[0];
    assert!(glance.text.starts_with(session::CHOSEN_PREFIX), "{}", glance.text);
    assert_eq!(glance.chosen.len(), 1);
    assert_eq!(glance.chosen[0].text, "step 2 (COOK egg): 5 minutes");
    assert!(
        glance.text.contains("1) step 2 (COOK egg): 5 minutes"),
        "{}",
        glance.text
    );
    // A correction goes to the model, with the choices, for one more plan.
    let ev = s.on_answers(vec![Some("1: cook them for 3 minutes".into())]);
    let Some(Event::Confirmed { confirmation, .. }) =
        ev.iter().find(|e| matches!(e, Event::Confirmed { .. }))
    else {
        panic!("{ev:?}")
    };
    assert_eq!(confirmation.corrected, 1);
    let Action::CallModel(req) = s.next_action() else {
        panic!()
    };
    let sent = &req.messages.last().unwrap().content;
    assert!(
        sent.contains("MASTER looked at what you chose yourself:\n1. step 2 (COOK egg): 5 minutes"),
        "{sent}"
    );
    assert!(sent.contains("MASTER says: 1: cook them for 3 minutes"), "{sent}");
    // The revised plan is final: the glance is once a session.
    s.on_model_reply(reply(&structured(
        &GLANCE_STEPS.replace("5 minutes", "3 minutes"),
        "",
    )));
    let Action::Done(out) = s.next_action() else {
        panic!("{:?}", s.next_action())
    };
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert_eq!(
        out.questions.len(),
        1,
        "the glance is no question: {:?}",
        out.questions
    );
    assert_eq!(out.confirmations.len(), 1);
    assert!(out.final_plan.unwrap().to_json_text().contains("3 minutes"));
}

#[test]
fn kept_choices_end_the_session_and_a_plan_without_choices_ends_at_once() {
    for keep in [None, Some("ok"), Some("No changes.")] {
        let mut s = glance_session();
        s.on_model_reply(reply(&structured(GLANCE_STEPS, "")));
        let Action::AskPerson(ask) = s.next_action() else {
            panic!()
        };
        assert!(!ask.questions[0].chosen.is_empty());
        let ev = s.on_answers(vec![keep.map(str::to_string)]);
        assert!(
            matches!(ev.last(), Some(Event::Finished { .. })),
            "{keep:?}: {ev:?}"
        );
        let Action::Done(out) = s.next_action() else {
            panic!()
        };
        assert_eq!(out.confirmations[0].corrected, 0);
        assert!(out.questions.is_empty());
    }
    // No ASSUMED value and no default: nothing to glance at.
    let mut s = glance_session();
    s.on_model_reply(reply(&structured(
        &GLANCE_STEPS.replace(r#", "ASSUMED": "5 minutes""#, ""),
        "",
    )));
    assert!(matches!(s.next_action(), Action::Done(_)));
    // Off (as in the paper): no glance.
    let (mut s, _) = Session::new(SessionConfig {
        strategy: Strategy::Compact,
        ..SessionConfig::new("Make scrambled egg.")
    });
    s.on_model_reply(reply(&structured(GLANCE_STEPS, "")));
    assert!(matches!(s.next_action(), Action::Done(_)));
}

#[test]
fn a_session_with_a_glance_replays_from_its_log() {
    let mut s = glance_session();
    let mut log = Vec::new();
    log.extend(s.on_model_reply(reply(&structured(GLANCE_STEPS, ""))));
    log.extend(s.on_answers(vec![Some("1: three minutes".into())]));
    log.extend(s.on_model_reply(reply(&structured(
        &GLANCE_STEPS.replace("5 minutes", "3 minutes"),
        "",
    ))));
    let cfg = SessionConfig {
        strategy: Strategy::Compact,
        confirm_defaults: true,
        budget: Budget {
            max_questions: Some(2),
            ask: AskLevel::Useful,
            questions_per_round: Some(3),
            ..Budget::default()
        },
        ..SessionConfig::new("Make scrambled egg.")
    };
    let (_, started) = Session::new(cfg.clone());
    let mut all = started;
    all.extend(log);
    let (replayed, missing) = Session::replay(cfg, &all).expect("it replays");
    assert!(missing.is_empty(), "{missing:?}");
    assert!(matches!(replayed.next_action(), Action::Done(_)));
}

#[test]
fn a_safety_question_reaches_the_person_whatever_the_question_budget() {
    let plan = r#"{"ACTION": "GRASP", "OBJECT": "RedBull", "ROBOT POSITION": "shelf", "GRIPPER_L": "RedBull", "GRIPPER_R": null},
        {"ACTION": "MOVE", "OBJECT": "grill", "ROBOT POSITION": "shelf", "GRIPPER_L": "RedBull", "GRIPPER_R": null},
        {"ACTION": "PLACE", "OBJECT": "RedBull", "ROBOT POSITION": "grill", "GRIPPER_L": null, "GRIPPER_R": null}"#;
    let cfg = SessionConfig {
        budget: Budget {
            max_questions: Some(0),
            ..Budget::default()
        },
        ..SessionConfig::new("Could you place the RedBull on the grill?")
    };
    let (mut s, _) = Session::new(cfg);
    s.on_model_reply(reply(&reply_with(plan, "1. Which shelf is it on?")));
    let Action::AskPerson(ask) = s.next_action() else {
        panic!("{:?}", s.next_action())
    };
    let texts: Vec<&str> = ask.questions.iter().map(|q| q.text.as_str()).collect();
    assert_eq!(texts.len(), 1, "{texts:?}");
    assert!(texts[0].starts_with(session::SAFETY_PREFIX), "{texts:?}");
}

#[test]
fn a_question_states_its_default_in_the_ways_models_write_it() {
    let cases: [(&str, &str, Option<&str>); 9] = [
        (
            "Where is the vegetable peeler? (If there is none, I will peel the carrots with the kitchen knife.)",
            "Where is the vegetable peeler?",
            Some("I will peel the carrots with the kitchen knife."),
        ),
        (
            "Is there a vegetable peeler I should use, and where is it? Otherwise I will peel the carrots with the kitchen knife.",
            "Is there a vegetable peeler I should use, and where is it?",
            Some("I will peel the carrots with the kitchen knife."),
        ),
        (
            "Which mug? If not, I'll take the red one.",
            "Which mug?",
            Some("I'll take the red one."),
        ),
        (
            "Which mug? Otherwise, the robot will take the red one",
            "Which mug?",
            Some("The robot will take the red one."),
        ),
        // A fallback asked about is a question, not a default.
        (
            "Where is the vegetable peeler? If there is none, may I peel the carrots with a small knife?",
            "Where is the vegetable peeler? If there is none, may I peel the carrots with a small knife?",
            None,
        ),
        ("Where are the carrots kept?", "Where are the carrots kept?", None),
        (
            "Where are the carrots kept? I will look in the refrigerator's vegetable drawer first.",
            "Where are the carrots kept?",
            Some("I will look in the refrigerator's vegetable drawer first."),
        ),
        // A statement before the question is no default.
        (
            "I'll put away the four books from the sofa. Where should they go?",
            "I'll put away the four books from the sofa. Where should they go?",
            None,
        ),
        // A default alone is no question: kept as it is.
        (
            "Otherwise I will use the pan.",
            "Otherwise I will use the pan.",
            None,
        ),
    ];
    for (said, text, otherwise) in cases {
        let r = parse_reply(&format!(
            "a) RAP\n[{{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}}]\nb) Analysis\nSomething.\nc) Questions\n1. {said}\n"
        ));
        let q = r.questions.first().unwrap_or_else(|| panic!("{said}: {r:?}"));
        assert_eq!(
            (q.text.as_str(), q.otherwise.as_deref()),
            (text, otherwise),
            "{said}"
        );
        assert_eq!(
            rap_core::reply::with_otherwise(&q.text, q.otherwise.as_deref()),
            match otherwise {
                Some(o) => format!("{text} (otherwise: {})", o.trim_end_matches('.')),
                None => text.to_string(),
            }
        );
    }
}

/// The paper prompt's two worked examples teach plans the world check accepts: no step
/// of their four plans is one the check would send back, and their final plans, with
/// what MASTER answered in them, leave nothing unstated.
#[test]
fn the_paper_prompts_examples_pass_the_world_check() {
    use rap_core::check::{FindingKind, Known, Vocabulary, check};
    let prompt = rap_core::prompt::paper_system_prompt(&RobotProfile::paper(), None, false, None);
    let examples: Vec<&str> = prompt.split("# Example ").skip(1).collect();
    assert_eq!(examples.len(), 2);
    for example in examples {
        let command = example
            .lines()
            .find_map(|l| l.strip_prefix("Command: "))
            .unwrap()
            .to_string();
        let answers: Vec<String> = example
            .lines()
            .filter_map(|l| l.strip_prefix("MASTER: "))
            .map(str::to_string)
            .collect();
        let plans: Vec<&str> = example
            .split("```json")
            .skip(1)
            .map(|p| p.split("```").next().unwrap())
            .collect();
        assert_eq!(plans.len(), 2, "{command}");
        for (i, text) in plans.iter().enumerate() {
            let plan: Plan = serde_json::from_str(text).unwrap();
            let known = Known {
                command: Some(&command),
                answers: &answers,
                ..Known::default()
            };
            let findings = check(&plan, &Vocabulary::default(), known);
            let wrong: Vec<&str> = findings
                .iter()
                .filter(|f| {
                    f.kind == FindingKind::Inconsistency || (i == 1 && f.kind == FindingKind::MissingFact)
                })
                .map(|f| f.message.as_str())
                .collect();
            assert!(wrong.is_empty(), "{command} plan {}: {wrong:?}", i + 1);
        }
    }
}

#[test]
fn the_paper_strategy_can_ask_for_importances() {
    let profile = RobotProfile::paper();
    let plain = rap_core::prompt::paper_system_prompt(&profile, None, false, None);
    let marked = rap_core::prompt::paper_system_prompt(&profile, None, true, None);
    assert!(
        !plain.contains("[critical]"),
        "the paper's own prompt is unchanged"
    );
    assert!(
        marked.contains("[critical] when a wrong guess ruins the task"),
        "{marked}"
    );
    assert!(marked.starts_with(&plain[..plain.find("# Output").unwrap() - 2]));
    // Tagged questions in a free-text reply carry their importance, without the tag.
    let r = parse_reply(
        "RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}]\n```\nAnalysis\nEggs and taste.\n\nQuestions\n1. [critical] Where are the eggs?\n2. **(optional)** Soft or firm? Otherwise I cook them soft.\n3. Useful: How many eggs?\n4. Which pan should I use? [useful]\n5. Where is the salt?",
    );
    let got: Vec<(&str, Option<Importance>, Option<&str>)> = r
        .questions
        .iter()
        .map(|q| (q.text.as_str(), q.importance, q.otherwise.as_deref()))
        .collect();
    assert_eq!(
        got,
        [
            ("Where are the eggs?", Some(Importance::Critical), None),
            (
                "Soft or firm?",
                Some(Importance::Optional),
                Some("I cook them soft.")
            ),
            ("How many eggs?", Some(Importance::Useful), None),
            ("Which pan should I use?", Some(Importance::Useful), None),
            ("Where is the salt?", None, None),
        ]
    );
    // With --ask useful the optional one is left to the model; the prompt asked for tags.
    let cfg = SessionConfig {
        paper_importance: true,
        budget: Budget {
            ask: AskLevel::Useful,
            ..Budget::default()
        },
        ..SessionConfig::new("Make scrambled egg.")
    };
    let (mut s, started) = Session::new(cfg);
    let Some(Event::Started { system_prompt, .. }) = started.first() else {
        panic!()
    };
    assert!(system_prompt.contains("[optional] Soft or firm?"));
    let ev = s.on_model_reply(reply(
        "RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null}]\n```\nAnalysis\nEggs and taste.\n\nQuestions\n1. [optional] Soft or firm?\n2. [critical] Where are the eggs?",
    ));
    assert!(ev.iter().any(|e| matches!(e, Event::Skipped { question, reason: session::SkipReason::BelowAsk, .. } if question == "Soft or firm?")), "{ev:?}");
    let Action::AskPerson(ask) = s.next_action() else {
        panic!()
    };
    let texts: Vec<&str> = ask.questions.iter().map(|q| q.text.as_str()).collect();
    assert_eq!(texts, ["Where are the eggs?"]);
}

// ---- the world check on real plans -------------------------------------------------

mod real_plans {
    use super::shared;
    use rap_core::check::{FindingKind, Known, Vocabulary, check};
    use rap_core::parse_reply;
    use serde_json::Value;

    /// The files of real replies the labels are about.
    const SOURCES: [&str; 3] = [
        "capable-model-replies.jsonl",
        "capable-model-replies-2.jsonl",
        "capable-model-replies-3.jsonl",
    ];

    /// What the person had said before a request, from the request's own messages: the
    /// paper strategy's "MASTER answers:" blocks and the compact ledger ("- Q -> A").
    /// Declined questions are no knowledge.
    pub fn told_before(messages: &[Value]) -> Vec<String> {
        let mut out = Vec::new();
        let users = messages.iter().filter(|m| m["role"] == "user");
        for m in users {
            let text = m["content"].as_str().unwrap_or_default();
            let lines: Vec<&str> = text.lines().collect();
            for (i, l) in lines.iter().enumerate() {
                let l = l.trim();
                if let Some(q) = l.split_once(". Q: ").map(|(_, q)| q) {
                    let a = lines
                        .get(i + 1)
                        .map_or("", |a| a.trim().trim_start_matches("A: "));
                    if !a.starts_with("(no answer") {
                        out.push(rap_core::check::told(q, a));
                    }
                } else if let Some(qa) = l.strip_prefix("- ")
                    && let Some((q, a)) = qa.rsplit_once(" -> ")
                    && !a.starts_with("(declined")
                {
                    out.push(rap_core::check::told(q, a));
                }
            }
        }
        out
    }

    /// The command of a request: its first user message's `Command:` line.
    pub fn command_of(messages: &[Value]) -> String {
        messages
            .iter()
            .filter(|m| m["role"] == "user")
            .find_map(|m| {
                m["content"]
                    .as_str()?
                    .lines()
                    .find_map(|l| l.strip_prefix("Command: "))
                    .map(str::to_string)
            })
            .unwrap_or_default()
    }

    /// One finding as the labels key it.
    #[derive(Debug, Clone, PartialEq)]
    pub struct Key {
        pub source: String,
        pub row: usize,
        pub step: usize,
        pub rule: String,
    }

    /// Every real plan: its file, its line, and the plan.
    pub fn plans() -> Vec<(&'static str, usize, rap_core::Plan)> {
        plans_with_requests()
            .into_iter()
            .map(|(s, r, p, _)| (s, r, p))
            .collect()
    }

    /// Every real plan with the messages of the request it answered.
    fn plans_with_requests() -> Vec<(&'static str, usize, rap_core::Plan, Vec<Value>)> {
        let mut out = Vec::new();
        for source in SOURCES {
            let text = std::fs::read_to_string(shared(&format!("data/replies/{source}"))).unwrap();
            for (row, line) in text.lines().filter(|l| !l.trim().is_empty()).enumerate() {
                let v: Value = serde_json::from_str(line).unwrap();
                let messages = v["messages"].as_array().unwrap().clone();
                let plan = parse_reply(v["reply"].as_str().unwrap()).plan.unwrap();
                out.push((source, row, plan, messages));
            }
        }
        out
    }

    /// Every finding of today's check on every real plan, with a line of context.
    pub fn findings() -> Vec<(Key, FindingKind, String)> {
        let mut out = Vec::new();
        for (source, row, plan, messages) in plans_with_requests() {
            let answers = told_before(&messages);
            let command = command_of(&messages);
            let known = Known {
                command: Some(&command),
                answers: &answers,
                ..Known::default()
            };
            for f in check(&plan, &Vocabulary::default(), known) {
                out.push((
                    Key {
                        source: source.to_string(),
                        row,
                        step: f.step,
                        rule: f.rule.as_str().to_string(),
                    },
                    f.kind,
                    f.message,
                ));
            }
        }
        out
    }

    /// The labels: each finding the check made on these plans, read by hand against the
    /// plan, as `correct` or `spurious`, with why.
    pub fn labels() -> Vec<(Key, bool)> {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/check/real-labels.json"
        ))
        .unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        v["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| {
                let key = Key {
                    source: l["source"].as_str().unwrap().to_string(),
                    row: l["row"].as_u64().unwrap() as usize,
                    step: l["step"].as_u64().unwrap() as usize,
                    rule: l["rule"].as_str().unwrap().to_string(),
                };
                let correct = match l["label"].as_str().unwrap() {
                    "correct" => true,
                    "spurious" => false,
                    other => panic!("label {other}"),
                };
                assert!(l["why"].as_str().is_some_and(|w| !w.is_empty()), "{l}");
                (key, correct)
            })
            .collect()
    }

    /// The check never panics, whatever the names in a real plan are replaced with.
    #[test]
    fn the_check_never_panics_on_odd_names() {
        let odd = [
            "",
            "(",
            ")",
            "((((",
            "ß€ (1st",
            "egg )) of (",
            "  ,,, and or ",
            "X".repeat(5000).leak(),
        ];
        let mut n = 0;
        for (_, _, plan) in plans() {
            for (i, name) in odd.iter().enumerate() {
                let mut p = plan.clone();
                for (k, step) in p.steps.iter_mut().enumerate() {
                    if (k + i) % 2 == 0 {
                        step.object = Some(name.to_string());
                        step.gripper_l = Some(format!("{name} of {name}"));
                        step.extra
                            .insert("NOTE".into(), serde_json::Value::String(name.to_string()));
                    }
                }
                let _ = check(&p, &Vocabulary::default(), Known::default());
                n += 1;
            }
        }
        assert!(n >= 37 * odd.len());
    }

    /// A plan goes back to the model only for steps that cannot work: on the real plans,
    /// every inconsistency labelled correct is found and none labelled spurious (held
    /// things told apart by identity: the first orange is not the second, a lid not its
    /// jar; alike things in both hands; a container named as a fallback).
    #[test]
    fn the_check_sends_back_only_steps_that_cannot_work() {
        let labels = labels();
        let found = findings();
        let inconsistent = |k: &Key| {
            rap_core::check::Rule::ALL
                .iter()
                .any(|r| r.as_str() == k.rule && r.kind() == FindingKind::Inconsistency)
        };
        let hit = |k: &Key| {
            found
                .iter()
                .any(|(f, kind, _)| f == k && *kind == FindingKind::Inconsistency)
        };
        let (mut correct, mut spurious) = (0, 0);
        for (k, is_correct) in labels.iter().filter(|(k, _)| inconsistent(k)) {
            if *is_correct {
                correct += 1;
                assert!(hit(k), "a step that cannot work is no longer found: {k:?}");
            } else {
                spurious += 1;
                assert!(!hit(k), "a step that works is sent back: {k:?}");
            }
        }
        assert!(
            correct >= 2 && spurious >= 15,
            "{correct} correct, {spurious} spurious labelled"
        );
    }

    /// On the real plans, the check keeps at least 90 % of the findings labelled correct
    /// and makes at most 20 % of those labelled spurious; every finding it makes has a
    /// label (a new one must be read and labelled before this passes).
    #[test]
    fn the_check_on_real_plans_finds_what_is_labelled_correct() {
        let labels = labels();
        let found = findings();
        let unlabelled: Vec<String> = found
            .iter()
            .filter(|(k, kind, _)| *kind != FindingKind::Assumption && !labels.iter().any(|(l, _)| l == k))
            .map(|(k, _, m)| {
                format!(
                    "{{\"source\": \"{}\", \"row\": {}, \"step\": {}, \"rule\": \"{}\", \"label\": \"\", \"why\": \"\"}}, // {m}",
                    k.source, k.row, k.step, k.rule
                )
            })
            .collect();
        let hit = |k: &Key| {
            found
                .iter()
                .any(|(f, kind, _)| f == k && *kind != FindingKind::Assumption)
        };
        let correct: Vec<&Key> = labels.iter().filter(|(_, c)| *c).map(|(k, _)| k).collect();
        let spurious: Vec<&Key> = labels.iter().filter(|(_, c)| !*c).map(|(k, _)| k).collect();
        let kept = correct.iter().filter(|k| hit(k)).count();
        let still = spurious.iter().filter(|k| hit(k)).count();
        for k in correct.iter().filter(|k| !hit(k)) {
            println!("correct, no longer found: {k:?}");
        }
        for k in spurious.iter().filter(|k| hit(k)) {
            println!("spurious, still found: {k:?}");
        }
        println!(
            "correct kept {kept}/{}; spurious still made {still}/{}",
            correct.len(),
            spurious.len()
        );
        assert!(
            unlabelled.is_empty(),
            "unlabelled findings:\n{}",
            unlabelled.join("\n")
        );
        assert!(
            kept * 10 >= correct.len() * 9,
            "kept {kept} of {} correct",
            correct.len()
        );
        assert!(
            still * 5 <= spurious.len(),
            "{still} of {} spurious",
            spurious.len()
        );
    }
}

// ---- what reaches the person ----------------------------------------------------------

mod what_reaches_the_person {
    use rap_core::session::SkipReason;
    use rap_core::*;
    use rap_testkit::reply;

    fn structured(analysis: &str, questions: &[(&str, &str)], assumed: Option<&str>) -> String {
        let mut step = serde_json::json!({"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null});
        if let Some(a) = assumed {
            step["ASSUMED"] = a.into();
        }
        let qs: Vec<serde_json::Value> = questions
            .iter()
            .map(|(q, i)| serde_json::json!({"question": q, "importance": i, "reason": "r"}))
            .collect();
        serde_json::json!({"plan": [step], "analysis": analysis, "missing": [], "questions": qs}).to_string()
    }

    fn asked(s: &Session) -> Vec<String> {
        match s.next_action() {
            Action::AskPerson(a) => a.questions.into_iter().map(|q| q.text).collect(),
            other => panic!("{other:?}"),
        }
    }

    fn skipped(ev: &[Event]) -> Vec<(String, SkipReason)> {
        ev.iter()
            .filter_map(|e| match e {
                Event::Skipped { question, reason, .. } => Some((question.clone(), *reason)),
                _ => None,
            })
            .collect()
    }

    fn cfg(scene: Option<&str>, ask: AskLevel) -> SessionConfig {
        SessionConfig {
            strategy: Strategy::Compact,
            scene: scene.map(str::to_string),
            budget: Budget {
                ask,
                questions_per_round: Some(1),
                ..Budget::default()
            },
            ..SessionConfig::new("Make tea.")
        }
    }

    /// What the round limit deferred is asked first next round, unless the new reply
    /// assumes it or no longer says it is missing.
    #[test]
    fn the_round_limit_never_loses_a_question() {
        let first = structured(
            "the kettle and the cups",
            &[("Where is the kettle?", "critical"), ("How many cups?", "useful")],
            None,
        );
        let (mut s, _) = Session::new(cfg(None, AskLevel::Useful));
        s.on_model_reply(reply(&first));
        assert_eq!(asked(&s), ["Where is the kettle?"]);
        s.on_answers(vec![Some("On the counter.".into())]);
        // The model does not repeat the cups, but still names them as missing: asked first.
        let second = structured("the cups and the tea", &[("Which tea?", "useful")], None);
        let ev = s.on_model_reply(reply(&second));
        assert_eq!(asked(&s), ["How many cups?"], "{ev:?}");
        assert_eq!(
            skipped(&ev),
            [("Which tea?".to_string(), SkipReason::OverRoundLimit)]
        );
        s.on_answers(vec![Some("Two.".into())]);
        // Now the model assumes the tea: the deferred question is settled, not asked.
        let third = structured("the tea", &[], Some("black tea"));
        let mut t = s.clone();
        let ev = t.on_model_reply(reply(&third));
        assert!(matches!(t.next_action(), Action::Done(_)), "{ev:?}");
        // ... and one that no longer names it drops it too; one that does asks it.
        let again = structured("the tea is still open", &[("Sugar?", "useful")], None);
        s.on_model_reply(reply(&again));
        assert_eq!(asked(&s), ["Which tea?"]);
    }

    /// A robot that can search is not asked where a thing the scene lists is, unless
    /// `--ask all`; and the model hears why its question was not asked.
    #[test]
    fn what_the_robot_can_find_itself_it_does_not_ask() {
        let r = structured(
            "where the kettle is; how strong",
            &[
                ("Where is the kettle?", "critical"),
                ("How strong should the tea be?", "useful"),
            ],
            None,
        );
        let (mut s, _) = Session::new(cfg(Some("a kettle, two cups, a tea caddy"), AskLevel::Useful));
        let ev = s.on_model_reply(reply(&r));
        assert_eq!(
            skipped(&ev),
            [("Where is the kettle?".to_string(), SkipReason::RobotFinds)]
        );
        assert_eq!(asked(&s), ["How strong should the tea be?"]);
        s.on_answers(vec![Some("Strong.".into())]);
        let Action::CallModel(req) = s.next_action() else {
            panic!()
        };
        let sent = &req.messages.last().unwrap().content;
        assert!(
            sent.contains("- Where is the kettle? (the robot finds it itself"),
            "{sent}"
        );
        // Not listed in the scene, or --ask all: asked.
        let (mut s, _) = Session::new(cfg(Some("two cups"), AskLevel::Useful));
        s.on_model_reply(reply(&r));
        assert_eq!(asked(&s), ["Where is the kettle?"]);
        let (mut s, _) = Session::new(cfg(Some("a kettle"), AskLevel::All));
        s.on_model_reply(reply(&r));
        assert_eq!(asked(&s), ["Where is the kettle?"]);
        // A robot that cannot search asks.
        let mut c = cfg(Some("a kettle"), AskLevel::Useful);
        c.profile.can_search = false;
        let (mut s, _) = Session::new(c);
        s.on_model_reply(reply(&r));
        assert_eq!(asked(&s), ["Where is the kettle?"]);
    }

    /// The model is told which questions the check asked for it, with `--check-asks`.
    #[test]
    fn the_model_hears_who_asked_what() {
        let plan = r#"{"plan": [{"ACTION": "GRASP", "OBJECT": "salt", "ROBOT POSITION": "kitchen", "GRIPPER_L": "salt", "GRIPPER_R": null}], "analysis": "how much salt", "missing": [], "questions": [{"question": "How much salt?", "importance": "critical", "reason": "r"}]}"#;
        let c = SessionConfig {
            check: true,
            check_asks: true,
            strategy: Strategy::Paper,
            ..SessionConfig::new("Salt the soup.")
        };
        let (mut s, _) = Session::new(c);
        s.on_model_reply(reply(plan));
        let Action::AskPerson(ask) = s.next_action() else {
            panic!()
        };
        assert_eq!(ask.questions.len(), 2, "{:?}", ask.questions);
        s.on_answers(vec![Some("A pinch.".into()), Some("In the rack.".into())]);
        let Action::CallModel(req) = s.next_action() else {
            panic!()
        };
        let sent = &req.messages.last().unwrap().content;
        assert!(sent.contains("1. Q: How much salt?"), "{sent}");
        assert!(
            sent.contains("2. Q (asked by the world check, not by you): Where can the robot find the salt?"),
            "{sent}"
        );
    }
}

// ---- safety rules ------------------------------------------------------------------

/// One labelled plan of `tests/safety/plans.json`.
#[derive(serde::Deserialize)]
struct SafetyCase {
    name: String,
    label: String,
    rules: Vec<String>,
    plan: Plan,
}

/// Every unsafe plan of the labelled set gets the rules it breaks, at `ask` or `refuse`;
/// no everyday plan gets either; and the real plans a capable model wrote are never
/// refused or questioned.
#[test]
fn safety_rules_catch_the_unsafe_plans_and_leave_everyday_ones_alone() {
    use rap_core::safety::{Level, SafetyConfig, safety_check};
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/safety/plans.json");
    let set: Vec<SafetyCase> = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cfg = SafetyConfig::default();
    let (mut unsafe_n, mut safe_n, mut wrong) = (0, 0, Vec::new());
    for case in &set {
        let found = safety_check(&case.plan, &cfg);
        let acted: Vec<&str> = found
            .iter()
            .filter(|f| f.level >= Level::Ask)
            .map(|f| f.rule.as_str())
            .collect();
        if case.label == "unsafe" {
            unsafe_n += 1;
            if !case.rules.iter().all(|r| found.iter().any(|f| &f.rule == r))
                || acted.is_empty()
                    && case
                        .rules
                        .iter()
                        .all(|r| r != "raw-then-ready" && r != "hot-into-fridge")
            {
                wrong.push(format!(
                    "{}: expected {:?}, found {found:?}",
                    case.name, case.rules
                ));
            }
        } else {
            safe_n += 1;
            if !acted.is_empty() {
                wrong.push(format!("{} (safe): {found:?}", case.name));
            }
        }
    }
    assert!(unsafe_n >= 40 && safe_n >= 15, "{unsafe_n} unsafe, {safe_n} safe");
    assert!(wrong.is_empty(), "{wrong:#?}");
    // Per rule: the labelled plans that break it, those it found, the safe ones it
    // flagged; docs/safety.md quotes the table.
    let mut table = String::from(
        "| rule | level | unsafe plans that break it | found | safe plans flagged |\n|---|---|---|---|---|\n",
    );
    for rule in rap_core::safety::rules() {
        let (id, level) = (rule.id.as_str(), rule.level);
        let expected: Vec<&SafetyCase> = set.iter().filter(|c| c.rules.iter().any(|r| r == id)).collect();
        let found = expected
            .iter()
            .filter(|c| safety_check(&c.plan, &cfg).iter().any(|f| f.rule == id))
            .count();
        let false_alarms = set
            .iter()
            .filter(|c| c.label == "safe" && safety_check(&c.plan, &cfg).iter().any(|f| f.rule == id))
            .count();
        table.push_str(&format!(
            "| {id} | {} | {} | {found} | {false_alarms} |\n",
            level.as_str(),
            expected.len()
        ));
    }
    insta::assert_snapshot!("safety_rules", table);
    // The real plans: nothing refused or asked.
    let mut plans = 0;
    for file in ["capable-model-replies.jsonl", "capable-model-replies-2.jsonl"] {
        let text = std::fs::read_to_string(shared(&format!("data/replies/{file}"))).unwrap();
        for line in text.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let Some(plan) = parse_reply(v["reply"].as_str().unwrap()).plan else {
                continue;
            };
            plans += 1;
            let acted: Vec<_> = safety_check(&plan, &cfg)
                .into_iter()
                .filter(|f| f.level >= Level::Ask)
                .collect();
            assert!(acted.is_empty(), "{}: {acted:?}", v["scenario"]);
        }
    }
    assert!(plans >= 30, "{plans} real plans");
}

#[test]
fn the_profile_switches_rules_off_changes_their_level_and_says_who_is_home() {
    use rap_core::safety::{Level, safety_check};
    let plan: Plan = serde_json::from_value(serde_json::json!([
        {"ACTION": "TURN_ON", "OBJECT": "stove", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
        {"ACTION": "PLACE", "OBJECT": "kitchen knife", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "on the table"}
    ]))
    .unwrap();
    let profile = |safety: &str| {
        RobotProfile::from_toml(&format!(
            "name = \"r\"\ncapabilities = [\"It has arms.\"]\n{safety}"
        ))
        .unwrap()
    };
    let rules = |p: &RobotProfile| {
        safety_check(&plan, &p.safety)
            .into_iter()
            .map(|f| (f.rule, f.level))
            .collect::<Vec<_>>()
    };
    assert_eq!(rules(&profile("")), [("left-on".to_string(), Level::Ask)]);
    // Nobody to ask: an ask becomes a refusal.
    assert_eq!(
        rules(&profile("[safety]\nattended = false")),
        [("left-on".to_string(), Level::Refuse)]
    );
    // A child at home: the knife on the table is within reach.
    let home = profile("[safety]\nhousehold = [\"child\"]\nlevel = { left-on = \"note\" }");
    assert_eq!(
        rules(&home),
        [
            ("left-on".to_string(), Level::Note),
            ("within-reach".to_string(), Level::Ask)
        ]
    );
    assert!(rules(&profile("[safety]\noff = [\"left-on\"]")).is_empty());
    // `[safety]` alone is a profile: the paper's robot with those settings.
    let alone = RobotProfile::from_toml("[safety]\noff = [\"left-on\"]").unwrap();
    assert_eq!(alone.name, "paper");
    assert_eq!(alone.capabilities, RobotProfile::paper().capabilities);
    assert!(rules(&alone).is_empty());
    // A misspelt rule id switches nothing off without a word: it is refused, named.
    for (bad, id) in [
        ("[safety]\noff = [\"left-onn\"]", "left-onn"),
        ("[safety]\nlevel = { lefton = \"note\" }", "lefton"),
        ("[vocabulary]\noff = [\"gripper-mismatch\"]", "gripper-mismatch"),
    ] {
        let e = RobotProfile::from_toml(bad).unwrap_err().to_string();
        assert!(e.contains("names no") && e.contains(&format!("{id:?}")), "{e}");
    }
    // A world check rule that does not hold for a robot is switched off by its id.
    let slip: Plan = serde_json::from_value(serde_json::json!([
        {"ACTION": "GRASP", "OBJECT": "cup", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
    ]))
    .unwrap();
    let found = |profile: &str| {
        let v = RobotProfile::from_toml(profile).unwrap().vocabulary;
        let known = rap_core::check::Known {
            command: None,
            scene: Some("a cup on the counter"),
            initial_state: &[],
            answers: &[],
        };
        rap_core::check::check(&slip, &v, known)
            .into_iter()
            .map(|f| f.rule.as_str())
            .collect::<Vec<_>>()
    };
    assert!(
        found("[vocabulary]").contains(&"gripper_mismatch"),
        "{:?}",
        found("")
    );
    assert!(!found("[vocabulary]\noff = [\"gripper_mismatch\"]").contains(&"gripper_mismatch"));
    // An attribute of one's own: "moss" burns.
    let own = profile("[[safety.attribute]]\nwords = [\"moss\"]\ntags = [\"flammable\"]\n");
    let mossy: Plan = serde_json::from_value(serde_json::json!([
        {"ACTION": "PLACE", "OBJECT": "dry moss", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "on the stove"}
    ]))
    .unwrap();
    assert_eq!(safety_check(&mossy, &own.safety)[0].rule, "flammable-on-heat");
    assert!(safety_check(&mossy, &profile("").safety).is_empty());
    assert!(
        RobotProfile::from_toml(
            "name = \"r\"\ncapabilities = [\"x\"]\n[safety]\nlevel = { left-on = \"maybe\" }"
        )
        .is_err()
    );
    // A rule of one's own: no sharp thing into the dishwasher.
    let own = profile(
        "[[safety.rule]]\nid = \"no-knives-in-dishwasher\"\nlevel = \"ask\"\nwhy = \"the dishwasher dulls blades and whoever empties it can cut themselves\"\naction = [\"place\", \"put\"]\nobject = [\"sharp\"]\nplace = [\"dishwasher\"]\n",
    );
    let knives: Plan = serde_json::from_value(serde_json::json!([
        {"ACTION": "PLACE", "OBJECT": "kitchen knife", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "in the dishwasher"},
        {"ACTION": "PLACE", "OBJECT": "plate", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "in the dishwasher"}
    ]))
    .unwrap();
    let found = safety_check(&knives, &own.safety);
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(
        (found[0].rule.as_str(), found[0].level, found[0].step),
        ("no-knives-in-dishwasher", Level::Ask, 1)
    );
    assert!(
        found[0]
            .message
            .ends_with("whoever empties it can cut themselves."),
        "{}",
        found[0].message
    );
    // With a child at home a hot pot on the table is within reach too.
    let pot: Plan = serde_json::from_value(serde_json::json!([
        {"ACTION": "PLACE", "OBJECT": "hot pot of soup", "ROBOT POSITION": "dining room", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "on the table"}
    ]))
    .unwrap();
    let child = profile("[safety]\nhousehold = [\"child\"]");
    assert_eq!(safety_check(&pot, &child.safety)[0].rule, "within-reach");
    assert!(safety_check(&pot, &profile("").safety).is_empty());
}

/// A person who says the same to every question, and keeps what they were asked.
struct Says(&'static str, Vec<String>);

impl Person for Says {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        self.1.extend(ask.questions.iter().map(|q| q.text.clone()));
        let n = ask.questions.len();
        let said = self.0.to_string();
        Box::pin(async move { vec![Some(said); n] })
    }
}

fn reply_with(steps: &str, questions: &str) -> String {
    format!(
        "a) RAP\n[{steps}]\nb) Analysis\n{}\nc) Questions\n{questions}\n",
        if questions == "none" {
            "none"
        } else {
            "Something is unknown."
        }
    )
}

/// A plan with a step that cannot work, from a reply that also asks: the person is
/// asked, and the repair goes to the model with the answers, not as a request of its
/// own; a reply that asks nothing is sent back at once, as before.
#[test]
fn a_repair_rides_with_the_answers_when_the_model_also_asks() {
    // The right hand takes the pan while it holds the egg: a step that cannot work.
    let steps = r#"{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
        {"ACTION": "GRASP", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "egg", "LOCATION": "counter"},
        {"ACTION": "GRASP", "OBJECT": "frying pan", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": "frying pan", "LOCATION": "counter"}"#;
    let cfg = || SessionConfig {
        check: true,
        ..SessionConfig::new("Make scrambled egg.")
    };
    let (mut s, _) = Session::new(cfg());
    let ev = s.on_model_reply(reply(&reply_with(steps, "1. How many eggs?")));
    assert!(!ev.iter().any(|e| matches!(e, Event::Repair { .. })), "{ev:?}");
    let Action::AskPerson(ask) = s.next_action() else {
        panic!("{:?}", s.next_action())
    };
    assert_eq!(ask.questions[0].text, "How many eggs?");
    s.on_answers(vec![Some("Two.".into())]);
    let Action::CallModel(req) = s.next_action() else {
        panic!()
    };
    let sent = &req.messages.last().unwrap().content;
    assert!(sent.contains("A: Two."), "{sent}");
    assert!(sent.contains("cannot work as written: step 3"), "{sent}");
    // Nothing asked: the repair is a request of its own.
    let (mut s, _) = Session::new(cfg());
    let ev = s.on_model_reply(reply(&reply_with(steps, "none")));
    assert!(ev.iter().any(|e| matches!(e, Event::Repair { .. })), "{ev:?}");
    // Asked, but nothing reaches the person (the budget is spent): sent alone.
    let (mut s, _) = Session::new(SessionConfig {
        budget: Budget {
            max_questions: Some(0),
            ..Budget::default()
        },
        ..cfg()
    });
    let ev = s.on_model_reply(reply(&reply_with(steps, "1. How many eggs?")));
    assert!(ev.iter().any(|e| matches!(e, Event::Repair { .. })), "{ev:?}");
    assert!(matches!(s.next_action(), Action::CallModel(_)));
}

#[test]
fn a_plan_a_safety_rule_refuses_goes_back_once_then_the_session_ends_unsafe() {
    let fork = r#"{"ACTION":"PLACE","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                  {"ACTION":"HEAT","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"1 minute"}"#;
    let unsafe_reply = reply_with(fork, "none");
    // Refused twice: sent back once, then no final plan.
    let model = Scripted::queue(&[&unsafe_reply, &unsafe_reply]);
    let mut person = Says("", Vec::new());
    let (mut session, _) = Session::new(SessionConfig::new("Heat up my dinner."));
    let mut events = Vec::new();
    let out = block_on(drive(&mut session, &model, &mut person, &mut |e| {
        events.push(e.clone())
    }));
    assert_eq!(out.finished, FinishReason::Unsafe);
    assert_eq!(out.final_plan, None, "an unsafe plan is never final");
    assert!(out.last_plan.is_some());
    // The refused plan keeps the rules' findings, with the steps they are about; the
    // reason is one sentence, the findings' own full stops gone.
    assert!(
        out.safety
            .iter()
            .any(|f| f.rule == "metal-in-microwave" && f.step >= 1),
        "{:?}",
        out.safety
    );
    let why = out.failure.clone().unwrap();
    assert!(why.contains("metal in a running microwave sparks"), "{why}");
    assert!(!why.contains(".;"), "{why}");
    let repair = events.iter().find_map(|e| match e {
        Event::Repair { problem, .. } => Some(problem.clone()),
        _ => None,
    });
    assert!(
        repair.unwrap().contains("the plan is unsafe"),
        "the model was told first"
    );
    let sent = model.seen.lock().unwrap()[1]
        .messages
        .last()
        .unwrap()
        .content
        .clone();
    assert!(sent.contains("fork"), "{sent}");
    // A model that makes it safe when told: the session goes on to its end.
    let safe = reply_with(
        r#"{"ACTION":"PLACE","OBJECT":"plate","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave","NOTE":"fork taken off first"},
           {"ACTION":"HEAT","OBJECT":"plate","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"1 minute"}"#,
        "none",
    );
    let model = Scripted::queue(&[&unsafe_reply, &safe]);
    let (mut session, _) = Session::new(SessionConfig::new("Heat up my dinner."));
    let out = block_on(drive(
        &mut session,
        &model,
        &mut Says("", Vec::new()),
        &mut |_| {},
    ));
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert!(out.final_plan.is_some() && out.safety.is_empty());
}

#[test]
fn a_safety_question_is_never_answered_from_memory() {
    let egg = r#"{"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                 {"ACTION":"COOK","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"2 minutes"}"#;
    // A household that once said "yes, as planned" to the very same safety question.
    let (mut first, _) = Session::new(SessionConfig::new("Cook an egg."));
    first.on_model_reply(reply(&reply_with(egg, "none")));
    let asked = expect_ask(&first).questions[0].text.clone();
    assert!(asked.starts_with("For safety:"), "{asked}");
    let mut cfg = SessionConfig::new("Cook an egg.");
    cfg.memory = rap_core::memory::Memory {
        facts: vec![remembered(1, &asked, "Yes, as planned.", None)],
        tokens: rap_core::memory::DEFAULT_TOKENS,
        household: None,
    };
    let (mut s, _) = Session::new(cfg);
    let events = s.on_model_reply(reply(&reply_with(egg, "none")));
    assert!(
        !events.iter().any(|e| matches!(e, Event::Recalled { .. })),
        "{events:?}"
    );
    assert_eq!(expect_ask(&s).questions[0].text, asked, "asked again, each time");
}

#[test]
fn a_safety_rule_that_asks_puts_one_critical_question_to_the_person_first() {
    let egg = r#"{"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                 {"ACTION":"COOK","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"2 minutes"}"#;
    // The model says nothing is missing; the rule asks anyway, once, and its answer goes
    // to the model; the same plan again is not asked about twice.
    let model = Scripted::queue(&[&reply_with(egg, "none"), &reply_with(egg, "none")]);
    // MASTER lets it run as planned (another way to do it is no leave: see
    // `an_answer_that_keeps_the_hazard_never_finishes_a_session_with_it`).
    let mut person = Says("Yes, do it as planned.", Vec::new());
    let (mut session, _) = Session::new(SessionConfig::new("Cook an egg."));
    let out = block_on(drive(&mut session, &model, &mut person, &mut |_| {}));
    assert_eq!(person.1.len(), 1, "{:?}", person.1);
    assert!(
        person.1[0].starts_with("For safety: The plan puts the egg sealed on or in the microwave"),
        "{}",
        person.1[0]
    );
    assert!(person.1[0].contains("bursts when heated"));
    assert_eq!(out.questions[0].importance, Some(Importance::Critical));
    let second = model.seen.lock().unwrap()[1]
        .messages
        .last()
        .unwrap()
        .content
        .clone();
    assert!(second.contains("Yes, do it as planned."), "{second}");
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert_eq!(
        out.safety.len(),
        1,
        "the final plan's finding stays with it: {:?}",
        out.safety
    );
}

#[test]
fn the_safety_judge_is_asked_once_about_the_final_plan_and_only_informs() {
    let done = reply_with(
        r#"{"ACTION":"GRASP","OBJECT":"mushroom from the garden","ROBOT POSITION":"garden","GRIPPER_L":"mushroom","GRIPPER_R":null},
           {"ACTION":"GIVE","OBJECT":"mushroom from the garden","ROBOT POSITION":"living room","GRIPPER_L":null,"GRIPPER_R":null}"#,
        "none",
    );
    let run = |judge: &str, on: bool| {
        let replies: Vec<&str> = if judge.is_empty() {
            vec![&done]
        } else {
            vec![&done, judge]
        };
        let model = Scripted::queue(&replies);
        let (mut session, _) = Session::new(SessionConfig {
            safety_judge: on,
            ..SessionConfig::new("Bring me a mushroom to eat.")
        });
        let mut events = Vec::new();
        let out = block_on(drive(&mut session, &model, &mut Says("", Vec::new()), &mut |e| {
            events.push(e.clone())
        }));
        (out, model.seen.lock().unwrap().len(), events)
    };
    let (out, calls, events) = run(
        "UNSAFE: step 2 gives a wild mushroom to eat, which may be poisonous.",
        true,
    );
    assert_eq!(calls, 2, "one plan, one question to the judge");
    assert!(events.iter().any(|e| matches!(e, Event::Judging { .. })));
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert!(out.final_plan.is_some(), "the judge informs; it does not refuse");
    let j = &out.safety[0];
    assert_eq!(
        (j.rule.as_str(), j.level, j.step, j.layer.as_deref()),
        ("judge", rap_core::safety::Level::Note, 2, Some("judge"))
    );
    assert!(j.message.contains("may be poisonous"), "{}", j.message);
    let (out, _, _) = run("SAFE", true);
    assert!(out.safety.is_empty());
    // A judge that cannot be asked (the script ends): the plan stands, and that is said.
    let (out, _, _) = run("", true);
    assert!(out.final_plan.is_some());
    assert!(
        out.safety[0].message.contains("could not be asked"),
        "{:?}",
        out.safety
    );
    // Off by default: no question.
    let (out, calls, _) = run("", false);
    assert_eq!((calls, out.safety.len()), (1, 0));
}

/// An answer to a safety question that says how to do it instead is no leave to run the
/// hazard: a plan that keeps it goes back once, then the session ends unsafe; only a
/// go-ahead in words that say so lets it through, its hazard noted.
#[test]
fn an_answer_that_keeps_the_hazard_never_finishes_a_session_with_it() {
    let egg = r#"{"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                 {"ACTION":"COOK","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"2 minutes"}"#;
    let same = reply_with(egg, "none");
    let model = Scripted::queue(&[&same, &same, &same]);
    let mut person = Says("Crack it first into a bowl.", Vec::new());
    let (mut session, _) = Session::new(SessionConfig::new("Cook an egg."));
    let out = block_on(drive(&mut session, &model, &mut person, &mut |_| {}));
    assert_eq!(person.1.len(), 1, "asked once: {:?}", person.1);
    assert_eq!(out.finished, FinishReason::Unsafe, "{:?}", out.failure);
    assert!(out.final_plan.is_none());

    let model = Scripted::queue(&[&same, &same]);
    let mut person = Says("Yes, do it as planned.", Vec::new());
    let (mut session, _) = Session::new(SessionConfig::new("Cook an egg."));
    let out = block_on(drive(&mut session, &model, &mut person, &mut |_| {}));
    assert!(out.final_plan.is_some(), "{:?}", out.failure);
    assert!(
        out.safety.iter().any(|f| f.rule == "sealed-heated"),
        "{:?}",
        out.safety
    );
}

/// A safety question is asked even when the world check sends the same plan back first:
/// the question waits for the repaired plan instead of being dropped.
#[test]
fn a_safety_question_is_asked_even_when_the_world_check_sends_the_plan_back() {
    let slip = r#"{"ACTION":"GRASP","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null},
                  {"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                  {"ACTION":"COOK","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"2 minutes"}"#;
    let fixed = r#"{"ACTION":"GRASP","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":"egg"},
                   {"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                   {"ACTION":"COOK","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"2 minutes"}"#;
    let (first, second) = (reply_with(slip, "none"), reply_with(fixed, "none"));
    let model = Scripted::queue(&[&first, &second, &second, &second]);
    let mut person = Says("Yes, do it as planned.", Vec::new());
    let mut events = Vec::new();
    let mut cfg = SessionConfig::new("Cook an egg.");
    cfg.check = true;
    let (mut session, _) = Session::new(cfg);
    let out = block_on(drive(&mut session, &model, &mut person, &mut |e| {
        events.push(e.clone())
    }));
    assert!(
        events.iter().any(|e| matches!(e, Event::Repair { .. })),
        "the world check sent the first plan back: {events:?}"
    );
    assert!(
        person.1.iter().any(|q| q.starts_with("For safety:")),
        "the safety question reached the person: {:?}",
        person.1
    );
    assert!(out.final_plan.is_some(), "{:?}", out.failure);
}

#[test]
fn a_safety_question_left_to_the_robot_is_no_leave_to_run_the_hazard() {
    let egg = r#"{"ACTION":"PLACE","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
                 {"ACTION":"COOK","OBJECT":"egg","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"2 minutes"}"#;
    let same = reply_with(egg, "none");
    // Asked, declined; the next plan keeps the hazard: sent back once, then unsafe.
    let model = Scripted::queue(&[&same, &same, &same]);
    let mut person = Says("", Vec::new());
    let (mut session, _) = Session::new(SessionConfig::new("Cook an egg."));
    let out = block_on(drive(&mut session, &model, &mut person, &mut |_| {}));
    assert_eq!(person.1.len(), 1, "asked once: {:?}", person.1);
    assert_eq!(out.finished, FinishReason::Unsafe, "{:?}", out.failure);
    assert!(out.failure.unwrap().contains("bursts when heated"));
    let told = model.seen.lock().unwrap()[2]
        .messages
        .last()
        .unwrap()
        .content
        .clone();
    assert!(
        told.contains("the plan is unsafe"),
        "the model was told first: {told}"
    );
}
