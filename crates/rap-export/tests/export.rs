//! The exports: the BehaviorTree.CPP tree visits the plan's steps in order with the plan's
//! values and declares every action it uses; reading RAPs, results and session logs.

use quick_xml::Reader;
use quick_xml::events::Event;
use rap_core::Plan;
use rap_export::{Approval, bt_name, envelope_schema, plan_from_text, to_behavior_tree};
use std::collections::BTreeMap;

const PLAN: &str = r#"[
 {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
 {"ACTION": "OPEN", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
 {"ACTION": "GRASP", "OBJECT": "eggs <2> & \"fresh\"", "ROBOT POSITION": "kitchen", "GRIPPER_L": "eggs", "GRIPPER_R": null, "AMOUNT": 2},
 {"ACTION": "put in", "OBJECT": "eggs", "ROBOT POSITION": "stove", "GRIPPER_L": null, "GRIPPER_R": null, "LOCATION": "pan", "name": "x", "2nd try": true},
 {"ACTION": "OPEN", "OBJECT": "drawer", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "3 minutes"}
]"#;

/// A node of the parsed XML: its tag, attributes and children.
#[derive(Debug, Default)]
struct Node {
    tag: String,
    attrs: BTreeMap<String, String>,
    children: Vec<Node>,
}

fn node(e: &quick_xml::events::BytesStart) -> Node {
    Node {
        tag: String::from_utf8(e.name().as_ref().to_vec()).unwrap(),
        attrs: e
            .attributes()
            .map(|a| {
                let a = a.unwrap();
                (
                    String::from_utf8(a.key.as_ref().to_vec()).unwrap(),
                    a.unescape_value().unwrap().into_owned(),
                )
            })
            .collect(),
        children: Vec::new(),
    }
}

fn parse(xml: &str) -> Node {
    let mut reader = Reader::from_str(xml);
    let mut stack = vec![Node::default()];
    loop {
        match reader.read_event().expect("well-formed XML") {
            Event::Start(e) => stack.push(node(&e)),
            Event::Empty(e) => stack.last_mut().unwrap().children.push(node(&e)),
            Event::End(_) => {
                let done = stack.pop().unwrap();
                stack.last_mut().unwrap().children.push(done);
            }
            Event::Eof => break,
            _ => {}
        }
    }
    assert_eq!(stack.len(), 1, "every element is closed");
    stack.pop().unwrap().children.pop().expect("a root element")
}

/// Ticks the main tree as BehaviorTree.CPP would with every action succeeding: the
/// actions a Sequence visits, in order, with their ports.
fn tick(root: &Node) -> Vec<(String, BTreeMap<String, String>)> {
    let main = &root.attrs["main_tree_to_execute"];
    let tree = root
        .children
        .iter()
        .find(|c| c.tag == "BehaviorTree" && &c.attrs["ID"] == main)
        .expect("the main tree");
    fn visit(n: &Node, out: &mut Vec<(String, BTreeMap<String, String>)>) {
        match n.tag.as_str() {
            "Sequence" => n.children.iter().for_each(|c| visit(c, out)),
            _ => {
                let mut ports = n.attrs.clone();
                ports.remove("name");
                out.push((n.tag.clone(), ports));
            }
        }
    }
    let mut out = Vec::new();
    tree.children.iter().for_each(|c| visit(c, &mut out));
    out
}

#[test]
fn the_tree_visits_every_step_in_order_with_its_values() {
    let plan: Plan = serde_json::from_str(PLAN).unwrap();
    let xml = to_behavior_tree(&plan, "Rap Plan");
    insta::assert_snapshot!("behavior_tree", xml);
    let root = parse(&xml);
    assert_eq!(root.tag, "root");
    assert_eq!(root.attrs["BTCPP_format"], "4");
    let visited = tick(&root);
    assert_eq!(visited.len(), plan.steps.len());
    for (step, (id, ports)) in plan.steps.iter().zip(&visited) {
        assert_eq!(id, &bt_name(&step.action));
        let v = serde_json::to_value(step).unwrap();
        for (key, value) in v.as_object().unwrap() {
            if key == "ACTION" {
                continue;
            }
            let want = match value {
                serde_json::Value::Null => String::new(),
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            assert_eq!(ports.get(&bt_name(key)), Some(&want), "{key} of {step:?}");
        }
        assert_eq!(ports.len(), v.as_object().unwrap().len() - 1, "no other ports");
    }
    // Every action used is declared once, with every port any of its steps uses.
    let model = root
        .children
        .iter()
        .find(|c| c.tag == "TreeNodesModel")
        .expect("a TreeNodesModel");
    for (id, ports) in &visited {
        let decl: Vec<&Node> = model
            .children
            .iter()
            .filter(|a| a.tag == "Action" && &a.attrs["ID"] == id)
            .collect();
        assert_eq!(decl.len(), 1, "{id}");
        for p in ports.keys() {
            assert!(
                decl[0]
                    .children
                    .iter()
                    .any(|c| c.tag == "input_port" && &c.attrs["name"] == p),
                "{id} declares {p}"
            );
        }
    }
    // Names BehaviorTree.CPP accepts.
    assert_eq!(bt_name("ROBOT POSITION"), "ROBOT_POSITION");
    assert_eq!(bt_name("2nd try"), "P_2nd_try");
    assert_eq!(bt_name("name"), "name_");
    assert_eq!(bt_name("put in"), "put_in");
    // Keys that make the same name stay apart, and the XML stays well-formed.
    let clash: Plan = serde_json::from_str(
        r#"[{"ACTION": "MOVE", "OBJECT": "a", "ROBOT POSITION": "b", "GRIPPER_L": null, "GRIPPER_R": null, "ROBOT_POSITION": "c"}]"#,
    )
    .unwrap();
    let visited = tick(&parse(&to_behavior_tree(&clash, "t")));
    assert_eq!(visited[0].1["ROBOT_POSITION"], "b");
    assert_eq!(visited[0].1["ROBOT_POSITION_2"], "c");
}

#[test]
fn plans_are_read_from_raps_results_and_session_logs() {
    let rap = plan_from_text(PLAN).unwrap();
    assert_eq!(rap.plan.steps.len(), 5);
    let result = format!(
        r#"{{"command": "Make scrambled egg.", "final_plan": {PLAN}, "model": "m", "questions": [{{"round": 1, "text": "Where?", "answer": "Fridge."}}, {{"round": 1, "text": "Salt?", "answer": null}}]}}"#
    );
    let r = plan_from_text(&result).unwrap();
    assert_eq!(r.command.as_deref(), Some("Make scrambled egg."));
    assert_eq!(r.model.as_deref(), Some("m"));
    assert_eq!(r.answers.len(), 2);
    assert_eq!(r.answers[1].answer, None);
    let log = format!(
        "{{\"ts_ms\": 1, \"type\": \"started\"}}\n{{\"ts_ms\": 1797190736817, \"type\": \"finished\", \"outcome\": {{\"command\": \"c\", \"final_plan\": {}}}}}\n",
        PLAN.replace('\n', "")
    );
    let l = plan_from_text(&log).unwrap();
    assert_eq!(l.plan.steps.len(), 5);
    assert_eq!(l.approval, Approval::NotReviewed, "a log without a review");
    assert_eq!(
        rap.approval,
        Approval::NotApplicable,
        "a bare RAP is the user's own"
    );
    for (decision, approval) in [
        ("approved", Approval::Approved),
        ("edited", Approval::Approved),
        ("rejected", Approval::Rejected),
    ] {
        let reviewed = result.replacen('{', &format!(r#"{{"review": {{"decision": "{decision}"}}, "#), 1);
        assert_eq!(
            plan_from_text(&reviewed).unwrap().approval,
            approval,
            "{decision}"
        );
    }
    assert_eq!(l.time.as_deref(), Some("Sun, 13 Dec 2026 19:38:56 GMT"));
    // A session that ended without a final plan is not exported.
    let failed = r#"{"ts_ms": 1, "type": "finished", "outcome": {"command": "c", "final_plan": null, "last_plan": []}}"#;
    let e = plan_from_text(failed).unwrap_err();
    assert!(e.contains("no final plan"), "{e}");
    // An unsafe one says so, with the rules' reason.
    let unsafe_log = r#"{"ts_ms": 1, "type": "finished", "outcome": {"command": "c", "finished": "unsafe", "failure": "step 3 puts a fork in the microwave that is on.", "final_plan": null}}"#;
    let e = plan_from_text(unsafe_log).unwrap_err();
    assert_eq!(
        e,
        "it holds no final plan: the safety rules refused it (step 3 puts a fork in the microwave that is on)"
    );
    assert!(plan_from_text("garbage").unwrap_err().contains("neither a RAP"));
    // The envelope's schema names its fields.
    let schema = envelope_schema();
    assert!(schema["properties"]["plan"].is_object(), "{schema}");
    assert!(
        schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r == "command")
    );
}

// ---- PDDL ----------------------------------------------------------------------------

/// The folder test-deps.sh installs the PDDL validator into (`RAP_PYVAL_DIR` names
/// another), or a failure that says how to get it.
fn pyval_dir() -> std::path::PathBuf {
    if let Some(d) = std::env::var_os("RAP_PYVAL_DIR") {
        return d.into();
    }
    let cache = std::env::var_os("RAP_CACHE_DIR")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("XDG_CACHE_HOME").map(|x| std::path::PathBuf::from(x).join("rap")))
        .unwrap_or_else(|| std::path::PathBuf::from(std::env::var_os("HOME").unwrap()).join(".cache/rap"));
    let dir = cache.join("pyval");
    assert!(
        dir.join("pyval").is_dir(),
        "the PDDL validator is not in {}: run `bash scripts/test-deps.sh` (or `bash .ci/run`)",
        dir.display()
    );
    dir
}

/// Writes the three files and runs the validator on them: whether the plan is valid,
/// and what it said.
fn validate(plan: &Plan, name: &str) -> (bool, String) {
    let files = rap_export::to_pddl(plan, &rap_core::check::Vocabulary::default(), name);
    let dir = std::env::temp_dir().join(format!("rap-pddl-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (f, text) in [
        ("domain.pddl", &files.domain),
        ("problem.pddl", &files.problem),
        ("plan.pddl", &files.plan),
    ] {
        std::fs::write(dir.join(f), text).unwrap();
    }
    let out = std::process::Command::new("python3")
        .args(["-m", "pyval.cli"])
        .args(["domain.pddl", "problem.pddl", "plan.pddl"].map(|f| dir.join(f)))
        .env("PYTHONPATH", pyval_dir())
        .output()
        .expect("python3 runs");
    let said = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(!said.contains("SYNTAX_ERROR"), "the files parse:\n{said}");
    (out.status.success(), said)
}

/// The last plan of the capable model's scrambled-egg session (48 steps).
fn capable_final_plan() -> Plan {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/replies/capable-model-replies.jsonl"
    );
    let mut rounds: Vec<(usize, String)> = std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["scenario"] == "scrambled-egg" && v["experiment"] == 1 && v["strategy"] == "paper")
        .map(|v| {
            (
                v["messages"].as_array().unwrap().len(),
                v["reply"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    rounds.sort();
    rap_core::parse_reply(&rounds.last().unwrap().1).plan.unwrap()
}

#[test]
fn pddl_of_a_real_plan_validates_and_a_broken_one_does_not() {
    let plan = capable_final_plan();
    assert!(plan.steps.len() > 40);
    let (valid, said) = validate(&plan, "scrambled-egg");
    assert!(valid, "{said}");
    assert!(
        said.contains(&format!("Plan length: {} actions", plan.steps.len())),
        "{said}"
    );

    // Putting down what no hand holds.
    let mut broken = plan.clone();
    let first_place = broken.steps.iter().position(|s| s.action == "PLACE").unwrap();
    broken.steps[first_place].object = Some("teapot".into());
    let (valid, said) = validate(&broken, "not-held");
    assert!(!valid && said.contains("PRECONDITION FAILURE"), "{said}");

    // Taking a third thing with both hands full.
    let small: Plan = serde_json::from_str(
        r#"[{"ACTION":"GRASP","OBJECT":"cup","ROBOT POSITION":"kitchen","GRIPPER_L":"cup","GRIPPER_R":null},
            {"ACTION":"GRASP","OBJECT":"plate","ROBOT POSITION":"kitchen","GRIPPER_L":"cup","GRIPPER_R":"plate"},
            {"ACTION":"GRASP","OBJECT":"spoon","ROBOT POSITION":"kitchen","GRIPPER_L":"cup","GRIPPER_R":"spoon"}]"#,
    )
    .unwrap();
    let (valid, said) = validate(&small, "full-hands");
    assert!(!valid && said.contains("hand-free"), "{said}");
    let (valid, said) = validate(
        &Plan {
            steps: small.steps[..2].to_vec(),
        },
        "two-hands",
    );
    assert!(valid, "{said}");
}

#[test]
fn pddl_files_name_every_thing_once_and_keep_the_plan_order() {
    let plan: Plan = serde_json::from_str(PLAN).unwrap();
    let files = rap_export::to_pddl(&plan, &rap_core::check::Vocabulary::default(), "Eggs & more");
    insta::assert_snapshot!("pddl_domain", files.domain);
    insta::assert_snapshot!("pddl_problem", files.problem);
    insta::assert_snapshot!("pddl_plan", files.plan);
    assert_eq!(files.plan.lines().count(), plan.steps.len(), "one line a step");
    let (valid, said) = validate(&plan, "snapshot-plan");
    assert!(valid, "{said}");
    for (text, name) in [
        ("eggs <2> & \"fresh\"", "eggs-2-fresh"),
        ("2 eggs", "x-2-eggs"),
        ("  ", "none"),
        ("and", "and-thing"),
        ("ROBOT POSITION", "robot-position"),
    ] {
        assert_eq!(rap_export::pddl::pddl_name(text), name);
    }
}

/// `has_pyval` of `scripts/detect.sh`, which decides whether test-deps.sh installs it.
#[test]
fn the_set_up_finds_the_validator_where_it_installs_it() {
    let lib = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/detect.sh");
    let detect = |dir: &std::path::Path| {
        std::process::Command::new("bash")
            .args(["-c", &format!(". '{lib}' && has_pyval '{}'", dir.display())])
            .status()
            .unwrap()
            .success()
    };
    let empty = std::env::temp_dir().join(format!("rap-no-pyval-{}", std::process::id()));
    std::fs::create_dir_all(empty.join("pyval")).unwrap();
    assert!(!detect(&empty), "a folder named pyval is not the validator");
    assert!(!detect(&empty.join("missing")));
    assert!(detect(&pyval_dir()));
}
