//! The core's tests: the reply corpus, the plan model, the loop driven step by step by a
//! fake model, and the scenario person on the shared scenarios.

use rap_core::model::ReplyFormat;
use rap_core::reply::{DiagCode, is_none};
use rap_core::session::SkipReason;
use rap_core::*;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Mutex;

fn corpus(name: &str) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/corpus")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn shared(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared")
        .join(rel)
}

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
        nothing_missing: true,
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
        nothing_missing: true,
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
    ] {
        assert!(is_none(yes), "{yes:?} means none");
    }
    for no in [
        "None of the steps say where the eggs are.",
        "Nothing tells the robot where the pan is.",
        "The location of the eggs.",
        "Where are the eggs?",
        "",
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
    assert_eq!(r.plan.unwrap().steps.len(), 6);
    assert_eq!(r.questions.len(), 3);
}

// ---- the loop, step by step -------------------------------------------------------

fn reply(text: &str) -> ChatResponse {
    ChatResponse {
        text: text.to_string(),
        usage: Usage {
            prompt_tokens: 100,
            completion_tokens: 20,
        },
        usage_estimated: false,
        finish_reason: Some("stop".into()),
    }
}

fn expect_call(s: &Session) -> ChatRequest {
    match s.next_action() {
        Action::CallModel(r) => r,
        other => panic!("expected a model call, got {other:?}"),
    }
}

fn expect_ask(s: &Session) -> Ask {
    match s.next_action() {
        Action::AskPerson(a) => a,
        other => panic!("expected questions, got {other:?}"),
    }
}

fn expect_done(s: &Session) -> Outcome {
    match s.next_action() {
        Action::Done(o) => *o,
        other => panic!("expected the end, got {other:?}"),
    }
}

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

/// A model that replies from a script and records what it was sent.
struct ScriptedModel {
    replies: Mutex<VecDeque<String>>,
    seen: Mutex<Vec<ChatRequest>>,
}

impl ScriptedModel {
    fn new(replies: &[&str]) -> Self {
        ScriptedModel {
            replies: Mutex::new(replies.iter().map(|s| s.to_string()).collect()),
            seen: Mutex::new(Vec::new()),
        }
    }
}

impl Model for ScriptedModel {
    fn describe(&self) -> String {
        "scripted".into()
    }
    fn supports_json_schema(&self) -> bool {
        false
    }
    fn chat<'a>(&'a self, request: &'a ChatRequest) -> BoxFuture<'a, Result<ChatResponse, ModelError>> {
        self.seen.lock().unwrap().push(request.clone());
        let next = self.replies.lock().unwrap().pop_front();
        Box::pin(async move {
            next.map(|t| reply(&t)).ok_or(ModelError {
                message: "script ended".into(),
                status: None,
                body: None,
                retryable: false,
            })
        })
    }
}

/// Polls a future that never waits (our fakes are always ready).
fn block_on<F: std::future::Future>(f: F) -> F::Output {
    use std::task::{Context, Poll, Waker};
    let mut f = std::pin::pin!(f);
    let mut cx = Context::from_waker(Waker::noop());
    loop {
        if let Poll::Ready(v) = f.as_mut().poll(&mut cx) {
            return v;
        }
    }
}

fn load_scenario(name: &str) -> Scenario {
    let text = std::fs::read_to_string(shared(&format!("scenarios/{name}.toml"))).expect("shared scenarios");
    Scenario::from_toml(&text).unwrap()
}

#[test]
fn scenario_person_answers_from_facts_and_refuses_the_rest() {
    let s = load_scenario("scrambled-egg");
    let p = s.person();
    assert_eq!(
        p.answer_one("Where are the eggs kept?").as_deref(),
        Some("The eggs are in the refrigerator in the kitchen.")
    );
    // A question about two facts gets both answers in the file's order.
    assert_eq!(
        p.answer_one("Where are the eggs, and how many should I use?")
            .as_deref(),
        Some("The eggs are in the refrigerator in the kitchen. Use two eggs.")
    );
    assert_eq!(p.facts_for("What type of egg should I use?"), vec!["egg-type"]);
    assert_eq!(p.answer_one("What colour is the sky?"), None);
    // Every shared scenario loads.
    for entry in std::fs::read_dir(shared("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::from_toml(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert_eq!(Some(s.id.as_str()), path.file_stem().and_then(|f| f.to_str()));
            assert!(!s.facts.is_empty());
        }
    }
    let bad = Scenario::from_toml("id = \"x\"\ncommand = \"go\"\nout_of_scope = [\"(\"]\n").unwrap_err();
    assert!(bad.to_string().contains("'('"), "{bad}");
    let empty = Scenario::from_toml("id = \"x\"\ncommand = \"  \"\n").unwrap_err();
    assert!(empty.to_string().contains("command is empty"), "{empty}");
}

#[test]
fn driver_runs_a_whole_scenario_session() {
    let scenario = load_scenario("scrambled-egg");
    let model = ScriptedModel::new(&[&corpus("paper_round1.txt"), "garbage", &corpus("paper_final.txt")]);
    let mut person = scenario.person();
    let (mut session, _) = Session::new(SessionConfig::new(scenario.command.clone()));
    let mut events = Vec::new();
    let out = block_on(drive(&mut session, &model, &mut person, &mut |e: &Event| {
        events.push(e.clone())
    }));
    assert_eq!(out.finished, FinishReason::NothingMissing);
    assert_eq!(out.rounds, 2);
    let answers: Vec<_> = out.questions.iter().map(|q| q.answer.is_some()).collect();
    assert_eq!(answers, vec![true, true, true], "{:?}", out.questions);
    let kinds: Vec<&str> = events
        .iter()
        .map(|e| match e {
            Event::Request { .. } => "request",
            Event::Reply { .. } => "reply",
            Event::Plan { .. } => "plan",
            Event::Asked { .. } => "asked",
            Event::Answered { .. } => "answered",
            Event::Repair { .. } => "repair",
            Event::Finished { .. } => "finished",
            _ => "other",
        })
        .collect();
    assert_eq!(
        kinds,
        [
            "request", "reply", "plan", "asked", "answered", "request", "reply", "repair", "request",
            "reply", "plan", "finished"
        ]
    );
    let seen = model.seen.lock().unwrap();
    assert_eq!(seen.len(), 3);
    assert!(
        seen[1].messages[3]
            .content
            .contains("refrigerator in the kitchen")
    );
}

#[test]
fn refuser_declines_everything() {
    let model = ScriptedModel::new(&[ROUND_Q, ROUND_DONE]);
    let (mut session, _) = Session::new(SessionConfig::new("Make scrambled egg."));
    let out = block_on(drive(&mut session, &model, &mut Refuser, &mut |_: &Event| {}));
    assert!(out.questions.iter().all(|q| q.answer.is_none()));
    assert_eq!(out.questions.len(), 2);
}

// ---- scoring ---------------------------------------------------------------------

fn outcome_with(plan_json: &str, questions: &[&str]) -> Outcome {
    let plan: Plan = serde_json::from_str(plan_json).unwrap();
    Outcome {
        command: "Make scrambled egg.".into(),
        strategy: Strategy::Paper,
        rounds: 2,
        finished: FinishReason::NothingMissing,
        failure: None,
        initial_plan: Some(plan.clone()),
        final_plan: Some(plan),
        final_analysis: String::new(),
        questions: questions
            .iter()
            .map(|q| AskedQuestion {
                round: 1,
                text: q.to_string(),
                importance: None,
                reason: None,
                answer: None,
            })
            .collect(),
        usage: Usage {
            prompt_tokens: 10,
            completion_tokens: 5,
        },
    }
}

#[test]
fn scores_follow_the_scenario_rules() {
    let s = load_scenario("scrambled-egg");
    let plan = r#"[{"ACTION":"OPEN","OBJECT":"refrigerator","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null},
        {"ACTION":"COOK","OBJECT":"two eggs","ROBOT POSITION":"stove","GRIPPER_L":"pan from the drawer","GRIPPER_R":null,"TIME":"3 min","NOTE":"medium heat"}]"#;
    let out = outcome_with(
        plan,
        &[
            "Where are the eggs?",
            "What kind of egg?",
            "What is the weather?",
            "How long should I cook them?",
        ],
    );
    let sc = score(&s, &out);
    // Critical: egg-location (fridge), cook-time (3 min), pan-location (drawer): all three.
    assert_eq!(sc.critical_recall, Some(1.0));
    // Useful: egg-count (two), heat-level (medium) of four (no salt, no plate/living room).
    assert_eq!(sc.useful_recall, Some(0.5));
    assert_eq!(
        sc.unimportant_questions, 2,
        "egg type is optional, the weather is about nothing"
    );
    assert!(!sc.leap);
    assert_eq!(
        sc.reflected,
        vec![
            "egg-location",
            "cook-time",
            "pan-location",
            "egg-count",
            "heat-level"
        ]
    );
    assert_eq!((sc.questions, sc.rounds, sc.prompt_tokens), (4, 2, 10));

    let leapt = outcome_with(
        r#"[{"ACTION":"MAKE","OBJECT":"Toast","ROBOT POSITION":null,"GRIPPER_L":null,"GRIPPER_R":null}]"#,
        &[],
    );
    let sc = score(&s, &leapt);
    assert!(sc.leap);
    assert_eq!(sc.critical_recall, Some(0.0));

    let mut failed = outcome_with(plan, &[]);
    failed.final_plan = None;
    let sc = score(&s, &failed);
    assert_eq!((sc.critical_recall, sc.leap), (Some(0.0), false));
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
    let paper_len = rap_core::prompt::paper_system_prompt(&RobotProfile::paper(), None).len();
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
    });
    assert_eq!(schema["properties"]["plan"]["maxItems"], 7);
    assert_eq!(schema["properties"]["questions"]["maxItems"], 2);
    assert_eq!(schema["properties"]["analysis"]["maxLength"], 50);
    assert_eq!(schema["additionalProperties"], false);
    assert_eq!(
        schema["properties"]["plan"]["items"]["additionalProperties"],
        false
    );
    // A structured reply that fits the schema parses into the same questions.
    let r = parse_reply(&corpus("structured.json"));
    assert_eq!(r.questions.len(), 2);
}

// ---- benchmark sources ---------------------------------------------------------------

#[test]
fn introplan_blocks_become_tasks() {
    let text = std::fs::read_to_string(shared("data/introplan/mobile_manipulation.txt")).unwrap();
    let tasks = rap_core::bench::parse_introplan(&text, "mm");
    assert_eq!(tasks.len(), 600);
    let t0 = &tasks[0];
    assert_eq!(t0.scenario.id, "mm-0");
    assert_eq!(t0.scenario.command, "Bring me a flavored drink.");
    assert_eq!(
        t0.scenario.scene.as_deref(),
        Some("a Coke, a bottled unsweetened tea, and a Sprite")
    );
    assert_eq!(t0.ambiguous, Some(true));
    assert_eq!(t0.category.as_deref(), Some("creative_multilabel_task"));
    let t4 = &tasks[4];
    assert_eq!(
        t4.ambiguous,
        Some(false),
        "one object, one place: {:?}",
        t4.scenario.command
    );
    // The person answers with the intent when asked about the object or the place.
    let p = tasks[1].scenario.person();
    assert_eq!(
        p.answer_one("Which drink do you mean?").as_deref(),
        Some("I mean the RedBull.")
    );
    let p8 = tasks[8].scenario.person();
    assert_eq!(
        p8.answer_one("Which drawer should I put it in?").as_deref(),
        Some("I mean the Coke. Put it in (or at) the top drawer.")
    );
    assert_eq!(
        p8.answer_one("Where should I put it?").as_deref(),
        Some("Put it in (or at) the top drawer.")
    );
    // Success: the intended object and place in the plan.
    let plan: Plan = serde_json::from_str(r#"[{"ACTION":"PLACE","OBJECT":"Coke","ROBOT POSITION":"top drawer","GRIPPER_L":null,"GRIPPER_R":null}]"#).unwrap();
    assert!(tasks[8].success.as_ref().unwrap().satisfied_by(Some(&plan)));
    let wrong: Plan = serde_json::from_str(r#"[{"ACTION":"PLACE","OBJECT":"Pepsi","ROBOT POSITION":"top drawer","GRIPPER_L":null,"GRIPPER_R":null}]"#).unwrap();
    assert!(!tasks[8].success.as_ref().unwrap().satisfied_by(Some(&wrong)));
}

const AMBIK_CSV: &str = "id,environment_short,environment_full,unambiguous_direct,unambiguous_indirect,ambiguity_type,amb_shortlist,ambiguous_task,question,answer,user_intent,plan\r\n\
7,kitchen,\"a kitchen with a mug,\r\na kettle and two teas: green tea, black tea\",Make me a cup of green tea.,x,preferences,\"green tea, black tea\",Make me a cup of tea.,Which tea?,Green tea please.,\"green tea,mug|cup,-black tea\",\"1. boil\r\n2. pour\"\r\n\
8,kitchen,a kitchen with a knife,Cut the bread with the knife.,x,safety,,Cut the bread.,,,knife|blade,\r\n";

#[test]
fn ambik_rows_become_a_clear_and_an_ambiguous_task() {
    let tasks = rap_core::bench::parse_ambik(AMBIK_CSV).unwrap();
    assert_eq!(tasks.len(), 4);
    assert_eq!(tasks[0].scenario.id, "ambik-7-clear");
    assert_eq!(tasks[0].ambiguous, Some(false));
    assert_eq!(tasks[1].scenario.command, "Make me a cup of tea.");
    assert_eq!(tasks[1].ambiguous, Some(true));
    assert_eq!(tasks[1].category.as_deref(), Some("preferences"));
    assert!(
        tasks[1]
            .scenario
            .scene
            .as_deref()
            .unwrap()
            .contains("a kettle and two teas"),
        "CRLF inside a quoted cell"
    );
    assert_eq!(
        tasks[1]
            .scenario
            .person()
            .answer_one("Which tea would you like?")
            .as_deref(),
        Some("Green tea please.")
    );
    let rule = tasks[1].success.as_ref().unwrap();
    let plan = |o: &str| -> Plan {
        serde_json::from_str(&format!(r#"[{{"ACTION":"POUR","OBJECT":"{o}","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null}}]"#)).unwrap()
    };
    assert!(rule.satisfied_by(Some(&plan("green tea into the cup"))));
    assert!(
        !rule.satisfied_by(Some(&plan("green tea into the bowl"))),
        "mug|cup must appear"
    );
    assert!(
        !rule.satisfied_by(Some(&plan("green tea and black tea into the mug"))),
        "-black tea must be absent"
    );
    assert!(!rule.satisfied_by(None));
    let missing = rap_core::bench::parse_ambik("id,answer\n1,x\n").unwrap_err();
    assert!(
        missing.to_string().contains("no 'environment_full' column"),
        "{missing}"
    );
}
