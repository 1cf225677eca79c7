//! VirtualHome through the real executor (`rap sim setup` makes it): `rap execute`
//! against the executor read directly, and `rap plan --virtualhome --execute`, whose
//! failed steps go back to the model.

use super::*;
use rap_eval::virtualhome::{VhTask, script_plan};
use rap_sim::VirtualHome;

/// A model's compact reply with this plan and nothing missing.
fn compact(plan: &rap_core::Plan) -> String {
    json!({"plan": plan.steps, "analysis": "Every object is in the scene; nothing is missing.", "missing": [], "questions": []})
        .to_string()
}

/// Ten tasks of ten activities whose reference reaches the goal and fails without one of
/// its WALKs (found by trying every task), each with its reference less the first WALK
/// the executor needs, as the executor itself says.
fn tasks_missing_a_walk() -> Vec<(VhTask, Vec<String>)> {
    let mut sim = VirtualHome::start().expect("the tests use the real executor: run rap sim setup");
    let mut out = Vec::new();
    for id in [
        "432_1", "1004_2", "803_2", "234_1", "190_1", "1027_2", "292_1", "71_2", "503_2", "329_1",
    ] {
        let task = sim.task(id).unwrap().clone();
        assert!(sim.run_script(id, &task.reference).unwrap().goal_success, "{id}");
        let missing = (0..task.reference.len())
            .filter(|&i| task.reference[i].starts_with("[WALK]"))
            .map(|i| {
                let mut lines = task.reference.clone();
                lines.remove(i);
                lines
            })
            .find(|lines| !sim.run_script(id, lines).unwrap().goal_success)
            .unwrap_or_else(|| panic!("{id} reaches its goal without any one of its WALKs"));
        out.push((task, missing));
    }
    out
}

fn write_plan(dir: &Path, name: &str, plan: &rap_core::Plan) -> String {
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_string(&plan.steps).unwrap()).unwrap();
    path.display().to_string()
}

#[tokio::test]
async fn rap_execute_agrees_with_the_executor_and_names_the_failing_step() {
    let dir = temp_dir("vh-execute");
    let mut sim = VirtualHome::start().unwrap();
    for (task, missing) in tasks_missing_a_walk().into_iter().take(4) {
        let id = task.id.as_str();
        let reference = write_plan(&dir, &format!("{id}-ref.json"), &task.reference_plan());
        let out = rap(
            args(&["execute", &reference, "--virtualhome", id, "--json"]),
            "",
            vec![],
        )
        .await;
        assert_eq!(out.status.code(), Some(0), "{id}: {}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(
            (v["executable"].as_bool(), v["goal_success"].as_bool()),
            (Some(true), Some(true)),
            "{v}"
        );
        assert_eq!(v["failed_step"], Value::Null);
        assert_eq!(v["steps"].as_array().unwrap().len(), task.reference.len());
        assert_eq!(v["goal"]["met"], v["goal"]["total"]);

        let direct = sim.run_script(id, &missing).unwrap();
        let plan = write_plan(&dir, &format!("{id}-missing.json"), &script_plan(&missing));
        let out = rap(
            args(&["execute", &plan, "--virtualhome", id, "--json"]),
            "",
            vec![],
        )
        .await;
        assert_eq!(out.status.code(), Some(1), "{id}: {}", stderr(&out));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["executable"].as_bool(), Some(direct.executable), "{id}");
        assert_eq!(v["goal_success"], false);
        assert_eq!(
            v["failed_step"].as_u64(),
            direct.failed_step.map(|i| i as u64 + 1),
            "{id}"
        );
        assert_eq!(v["goal"]["met"].as_u64(), Some(direct.goal.met as u64), "{id}");
        if let Some(i) = direct.failed_step {
            let said = v["error"].as_str().unwrap();
            assert!(
                direct.steps[i].message.as_deref().unwrap().starts_with(said),
                "{id}: {said}"
            );
            // The text names the step that failed.
            let out = rap(args(&["execute", &plan, "--virtualhome", id]), "", vec![]).await;
            let text = String::from_utf8_lossy(&out.stdout).to_string();
            assert!(
                text.contains(&format!("{:>3} FAILED {}", i + 1, missing[i])),
                "{text}"
            );
            assert!(text.contains("Executable: no. Goal: not reached"), "{text}");
        }
    }
}

#[tokio::test]
async fn rap_execute_refuses_what_is_no_plan_and_unknown_tasks() {
    let dir = temp_dir("vh-bad");
    let empty = dir.join("empty.json");
    std::fs::write(&empty, "[]").unwrap();
    let prose = dir.join("prose.txt");
    std::fs::write(&prose, "walk to the kitchen").unwrap();
    let good = dir.join("good.json");
    std::fs::write(&good, r#"[{"ACTION": "WALK", "OBJECT": "dining_room (201)", "ROBOT POSITION": null, "GRIPPER_L": null, "GRIPPER_R": null}]"#).unwrap();
    for (file, task, code, says) in [
        (&empty, "27_2", 2, "holds no plan to run: its plan has no steps"),
        (&prose, "27_2", 2, "holds no plan to run"),
        (&dir.join("absent.json"), "27_2", 2, "cannot be read"),
        (
            &good,
            "no_such_task",
            2,
            "There is no VirtualHome task 'no_such_task'",
        ),
    ] {
        let out = rap(
            args(&["execute", file.to_str().unwrap(), "--virtualhome", task, "--json"]),
            "",
            vec![],
        )
        .await;
        assert_eq!(out.status.code(), Some(code), "{}", stderr(&out));
        let err = stderr(&out);
        assert!(err.contains(says) && err.lines().count() == 1, "{err}");
        let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
        assert_eq!(v["goal_success"], false);
    }
    // Without the simulator, the command says how to get it.
    let out = rap(
        args(&["execute", good.to_str().unwrap(), "--virtualhome", "27_2"]),
        "",
        vec![("RAP_CACHE_DIR", dir.join("no-cache").display().to_string())],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("run `rap sim setup` first"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn a_failed_step_goes_back_to_the_model_and_the_repair_reaches_the_goal() {
    let cases = tasks_missing_a_walk();
    let mut reached = [0, 0];
    for (task, missing) in &cases {
        let id = task.id.as_str();
        for (i, feedback) in ["2", "0"].iter().enumerate() {
            // The model misses the WALK until the executor's words tell it (a world
            // check's repair gets the same plan again).
            let first = compact(&script_plan(missing));
            let repair = compact(&task.reference_plan());
            let fake = FakeOpenAi::responding(move |body| {
                let told = body["messages"]
                    .to_string()
                    .contains("The robot ran your final RAP");
                if told { repair.clone() } else { first.clone() }
            })
            .await;
            let sessions = temp_dir(&format!("vh-loop-{id}-{feedback}"));
            let out = rap(
                args(&[
                    "plan",
                    "--virtualhome",
                    id,
                    "--execute",
                    "--execute-feedback",
                    feedback,
                    "--json",
                    "--sessions",
                    sessions.to_str().unwrap(),
                    "--model",
                    "m",
                ]),
                "",
                vec![("RAP_BASE_URL", fake.base_url())],
            )
            .await;
            let v: Value =
                serde_json::from_slice(&out.stdout).unwrap_or_else(|_| panic!("{id}: {}", stderr(&out)));
            let goal = v["execution"]["goal_success"].as_bool().unwrap_or(false);
            assert_eq!(
                out.status.code(),
                Some(if goal { 0 } else { 1 }),
                "{id}: {}",
                stderr(&out)
            );
            assert_eq!(
                v["command"],
                format!("{}.", task.name),
                "the task's name is the command"
            );
            reached[i] += goal as usize;
            let kinds: Vec<String> = log_lines(&sessions)
                .iter()
                .map(|l| l["type"].as_str().unwrap().to_string())
                .collect();
            let runs = kinds.iter().filter(|k| *k == "executed").count();
            assert_eq!(
                kinds.last().map(String::as_str),
                Some("finished"),
                "{id}: {kinds:?}"
            );
            if *feedback == "0" {
                assert_eq!(runs, 1, "{id}: run once, no repair: {kinds:?}");
                assert_eq!(v["execution"]["attempts"], 1);
                let bodies = fake.bodies.lock().unwrap();
                assert!(
                    !bodies.iter().any(|b| b.to_string().contains("The robot ran")),
                    "{id}"
                );
            } else if goal {
                assert_eq!(v["execution"]["attempts"], 2, "{id}");
                assert_eq!(runs, 2, "{id}: {kinds:?}");
                // The repair request carried the executor's words.
                let bodies = fake.bodies.lock().unwrap();
                let last = bodies.last().unwrap()["messages"].to_string();
                assert!(
                    last.contains("The robot ran your final RAP in virtualhome"),
                    "{id}: {last}"
                );
            }
        }
    }
    eprintln!(
        "goal reached on {} of 10 tasks with --execute-feedback 2, on {} of 10 with 0",
        reached[0], reached[1]
    );
    assert!(
        reached[0] >= 9,
        "with feedback {} of 10 reach the goal",
        reached[0]
    );
    assert!(
        reached[1] <= 1,
        "without feedback {} of 10 reach the goal",
        reached[1]
    );
}

#[tokio::test]
async fn rap_sim_setup_is_idempotent_and_fails_in_one_sentence() {
    let out = rap(args(&["sim", "setup"]), "", vec![]).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).contains("set up already"), "{}", stderr(&out));
    // No network: one sentence, exit 1, nothing half made left behind.
    let cache = temp_dir("vh-setup-nonet");
    let out = rap(
        args(&["sim", "setup"]),
        "",
        vec![
            ("RAP_CACHE_DIR", cache.display().to_string()),
            ("PIP_INDEX_URL", "http://127.0.0.1:9/simple".into()),
            ("PIP_RETRIES", "0".into()),
            ("PIP_TIMEOUT", "2".into()),
        ],
    )
    .await;
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    let last = err.lines().last().unwrap();
    assert!(
        last.starts_with("error: could not install the executor: ")
            && last.ends_with("run rap sim setup again."),
        "{err}"
    );
    assert!(
        !cache.join("sim/virtualhome-eai-1.0.5").exists()
            && !cache.join("sim/virtualhome-eai-1.0.5.part").exists()
    );
    // A Python that is not there.
    let out = rap(
        args(&["sim", "setup"]),
        "",
        vec![
            ("RAP_CACHE_DIR", cache.display().to_string()),
            ("RAP_PYTHON", "/nonexistent/python3".into()),
        ],
    )
    .await;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("/nonexistent/python3 cannot be run: install Python 3.10 to 3.13"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn rap_run_virtualhome_runs_both_settings_and_reports_them_beside_eai() {
    // A model that replays each task's reference script (it reads the task's id from the
    // scene it is given).
    let mut sim = VirtualHome::start().unwrap();
    let ids = ["27_2", "432_1", "1004_2", "803_2", "234_1"];
    let mut references = std::collections::BTreeMap::new();
    for id in ids {
        let task = sim.task(id).unwrap().clone();
        references.insert(format!("VirtualHome task {id} "), compact(&task.reference_plan()));
    }
    let fake = FakeOpenAi::responding(move |body| {
        let text = body["messages"].to_string();
        references
            .iter()
            .find(|(key, _)| text.contains(key.as_str()))
            .map(|(_, reply)| reply.clone())
            .unwrap_or_else(|| "no task in the prompt".into())
    })
    .await;
    let dir = temp_dir("vh-run");
    let db = dir.join("vh.sqlite");
    let run = || {
        rap(
            args(&[
                "run",
                "--virtualhome",
                &ids.join(","),
                "--strategy",
                "compact",
                "--db",
                db.to_str().unwrap(),
                "--sessions",
                dir.join("sessions").to_str().unwrap(),
                "--model",
                "m",
            ]),
            "",
            vec![("RAP_BASE_URL", fake.base_url())],
        )
    };
    let out = run().await;
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("10 runs to do"), "{}", stderr(&out));
    let runs = report_json(&db);
    assert_eq!(runs.len(), 10);
    for r in &runs {
        let id = r["scenario"].as_str().unwrap();
        let execution = &r["execution"];
        assert_eq!(execution["goal_success"], true, "{id}: {execution}");
        assert_eq!(execution["attempts"], 1, "{id}");
        assert_eq!(r["source"], "virtualhome");
        if r["experiment"] == 4 {
            assert!(
                r["command"].as_str().unwrap().contains("Reach exactly this goal"),
                "{r}"
            );
            assert_eq!(r["questions"], 0);
        } else {
            assert_eq!(r["experiment"], 1);
        }
        // A task with two relation goals (27_2) EAI's own check never counts as met,
        // nor scores: its reference fails that check too.
        let scored = r["eai"]["scored"].as_bool().unwrap();
        assert_eq!(execution["checks"]["eai"].as_bool(), Some(scored), "{id}");
        if id == "virtualhome-27_2" {
            assert!(!scored);
        }
    }
    let scored = runs
        .iter()
        .filter(|r| r["experiment"] == 4 && r["eai"]["scored"] == true)
        .count();
    assert!((1..5).contains(&scored), "{scored}");
    let md = report_md(&db);
    assert!(md.contains("VirtualHome: plans run in EAI's executor"), "{md}");
    assert!(md.contains("Mistral Large (published, not rerun)"), "{md}");
    let row = md
        .lines()
        .find(|l| l.contains("rap (compact)") && l.contains("EAI's"))
        .unwrap_or_else(|| panic!("{md}"));
    assert!(
        row.contains(&format!("| {scored} | 100.0 | 100.0 | 100.0 | 100.0 (5 of 5)")),
        "{row}"
    );
    assert!(md.contains("VirtualHome per activity"), "{md}");
    // Resumed: nothing more to do, no request made.
    let before = fake.bodies.lock().unwrap().len();
    let out = run().await;
    assert!(stderr(&out).contains("nothing to do"), "{}", stderr(&out));
    assert_eq!(fake.bodies.lock().unwrap().len(), before);
    // An unknown task is bad input, before any request.
    let out = rap(
        args(&[
            "run",
            "--virtualhome",
            "27_2,nope",
            "--db",
            dir.join("x.sqlite").to_str().unwrap(),
        ]),
        "",
        vec![("RAP_BASE_URL", fake.base_url())],
    )
    .await;
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("There is no VirtualHome task 'nope'"),
        "{}",
        stderr(&out)
    );
}

#[tokio::test]
async fn a_name_only_master_can_settle_becomes_a_question_then_the_repair_runs() {
    // Turn on light (120_1): the first plan walks to "light", which the apartment has
    // several of; the executor is not asked, MASTER is.
    let mut sim = VirtualHome::start().unwrap();
    let task = sim.task("120_1").unwrap().clone();
    let reference = task.reference_plan();
    let mut first = reference.clone();
    let walk = first
        .steps
        .iter()
        .position(|s| s.object.as_deref().is_some_and(|o| o.starts_with("light (")))
        .unwrap();
    first.steps[walk].object = Some("light".into());
    let (first, repair) = (compact(&first), compact(&reference));
    let fake = FakeOpenAi::responding(move |body| {
        let answered = body["messages"]
            .to_string()
            .contains("MASTER answered: The one in the dining room.");
        if answered { repair.clone() } else { first.clone() }
    })
    .await;
    let sessions = temp_dir("vh-which");
    let out = rap(
        args(&[
            "plan",
            "--virtualhome",
            "120_1",
            "--execute",
            "--json",
            "--sessions",
            sessions.to_str().unwrap(),
            "--model",
            "m",
        ]),
        "The one in the dining room.\n",
        vec![("RAP_BASE_URL", fake.base_url())],
    )
    .await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let asked = v["questions"].as_array().unwrap().last().unwrap().clone();
    assert!(
        asked["text"]
            .as_str()
            .unwrap()
            .starts_with("Which light do you mean: light ("),
        "{asked}"
    );
    assert_eq!(asked["answer"], "The one in the dining room.");
    assert_eq!(v["execution"]["attempts"], 2);
    assert_eq!(v["execution"]["goal_success"], true);
    let kinds: Vec<String> = log_lines(&sessions)
        .iter()
        .map(|l| l["type"].as_str().unwrap().to_string())
        .collect();
    let run = kinds.iter().position(|k| k == "executed").unwrap();
    assert_eq!(
        &kinds[run..run + 3],
        ["executed", "asked", "answered"],
        "{kinds:?}"
    );
}

#[tokio::test]
async fn rap_run_sends_a_failed_run_back_in_raps_setting_only() {
    // A model whose plan uses a verb the executor lacks until the executor's words come.
    let mut sim = VirtualHome::start().unwrap();
    let repair = compact(&sim.task("432_1").unwrap().reference_plan());
    let bad = json!({"plan": [{"ACTION": "TELEPORT", "OBJECT": "floor_lamp (1000)", "ROBOT POSITION": null, "GRIPPER_L": null, "GRIPPER_R": null}],
        "analysis": "Nothing is missing.", "missing": [], "questions": []})
    .to_string();
    let fake = FakeOpenAi::responding(move |body| {
        let told = body["messages"]
            .to_string()
            .contains("The robot ran your final RAP");
        if told { repair.clone() } else { bad.clone() }
    })
    .await;
    let dir = temp_dir("vh-run-feedback");
    let db = dir.join("f.sqlite");
    let out = rap(
        args(&[
            "run",
            "--virtualhome",
            "432_1",
            "--strategy",
            "compact",
            "--check",
            "off",
            "--db",
            db.to_str().unwrap(),
            "--sessions",
            dir.join("s").to_str().unwrap(),
            "--model",
            "m",
        ]),
        "",
        vec![("RAP_BASE_URL", fake.base_url())],
    )
    .await;
    assert!(out.status.success(), "{}", stderr(&out));
    let runs = report_json(&db);
    let of = |e: u64| runs.iter().find(|r| r["experiment"] == e).unwrap()["execution"].clone();
    assert_eq!(
        (of(1)["attempts"].as_u64(), of(1)["goal_success"].as_bool()),
        (Some(2), Some(true)),
        "rap's setting repairs"
    );
    assert_eq!(
        (of(4)["attempts"].as_u64(), of(4)["goal_success"].as_bool()),
        (Some(1), Some(false)),
        "EAI's runs once"
    );
    assert_eq!(of(4)["error_kind"], "unknown_action");
}
