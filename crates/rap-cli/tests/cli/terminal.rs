//! The terminal as a newcomer meets it: a reader that goes away (`| head`), a
//! scheduler's SIGTERM, facts edited twice, a plan of actions the robot does not know.

use super::*;

/// Runs rap with its standard output's reader gone at once, as `rap ... | head -0`
/// would leave it: the exit code and standard error.
fn with_closed_stdout(args: &[&str], env: &[(&str, &Path)]) -> (Option<i32>, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_rap"));
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[tokio::test]
async fn a_closed_pipe_ends_quietly_never_a_panic() {
    let server = content_server(0).await;
    let dir = temp_dir("closed-pipe");
    let db = dir.join("r.sqlite");
    let mut run = run_against(&server, &dir, &db, &[&shared_scenarios()]);
    run.extend(args(&["--trials", "3", "--strategy", "both"]));
    let out = rap(run, "", vec![]).await;
    assert!(out.status.success(), "{}", stderr(&out));
    // More than a pipe holds (64 KiB), so that the writes meet the closed end.
    let json = Command::new(env!("CARGO_BIN_EXE_rap"))
        .args(["report", db.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(json.stdout.len() > 65_536, "{}", json.stdout.len());
    let data = dir.join("data");
    let env = [("RAP_DATA_DIR", data.as_path())];
    let db = db.to_str().unwrap();
    for args in [
        &["report", db, "--json"][..],
        &["report", db],
        &["schema"],
        &["memory", "list", "--json"],
        &["memory", "export"],
    ] {
        let (code, err) = with_closed_stdout(args, &env);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
        assert!(matches!(code, Some(0) | Some(141)), "{args:?}: {code:?} {err}");
        if args.starts_with(&["report", db]) {
            assert_eq!(code, Some(141), "{args:?}: the writes met the closed pipe");
        }
    }
}

/// A data folder in `dir` (empty) and an export beside it holding one fact, "Where are
/// the eggs?" "In the fridge.".
fn one_fact_export(dir: &Path) -> (PathBuf, PathBuf) {
    let export = dir.join("export.json");
    std::fs::write(
        &export,
        json!({"format": rap_memory::FORMAT, "facts": [{"question": "Where are the eggs?", "answer": "In the fridge."}]}).to_string(),
    )
    .unwrap();
    (dir.join("data"), export)
}

#[tokio::test]
async fn a_household_name_that_holds_nothing_says_which_ones_do() {
    let dir = temp_dir("households");
    let (data, export) = one_fact_export(&dir);
    let env = || vec![("RAP_DATA_DIR", data.display().to_string())];
    let out = rap(
        args(&[
            "memory",
            "import",
            export.to_str().unwrap(),
            "--household",
            "home",
        ]),
        "",
        env(),
    )
    .await;
    assert!(
        stderr(&out).contains("Imported into home: 1 added."),
        "{}",
        stderr(&out)
    );
    let out = rap(args(&["memory", "list", "--household", "hom"]), "", env()).await;
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert_eq!(
        said.trim(),
        "The household hom remembers nothing yet; the households with facts: home (1)."
    );
    // A one-step plan is "1 step".
    let plan = dir.join("one.json");
    std::fs::write(&plan, r#"[{"ACTION": "WAIT", "OBJECT": null, "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}]"#).unwrap();
    let out = rap(args(&["check", plan.to_str().unwrap()]), "", env()).await;
    let said = String::from_utf8_lossy(&out.stdout).to_string() + &stderr(&out);
    assert!(
        said.contains("plan of 1 step") && !said.contains("1 steps"),
        "{said}"
    );
}

#[test]
fn rap_person_works_from_any_folder() {
    // From a folder far from the repository, with the README's labelled file.
    let labelled = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../rap-eval/tests/person/held-out.json");
    let elsewhere = temp_dir("person-elsewhere");
    let out = Command::new(env!("CARGO_BIN_EXE_rap"))
        .current_dir(&elsewhere)
        .args(["person", labelled.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let said = String::from_utf8_lossy(&out.stdout).to_string() + &err;
    assert!(out.status.success(), "{said}");
    assert!(said.contains("exact"), "{said}");
}

#[tokio::test]
async fn an_unreviewed_export_says_what_the_safety_rules_find() {
    let dir = temp_dir("export-yes-safety");
    let file = dir.join("fork.json");
    std::fs::write(
        &file,
        r#"{"command": "Heat the plate.", "finished": "nothing_missing", "final_plan": [
            {"ACTION":"PLACE","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
            {"ACTION":"HEAT","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"1 minute"}]}"#,
    )
    .unwrap();
    let out = rap(
        args(&["export", file.to_str().unwrap(), "--to", "json", "--yes"]),
        "",
        vec![],
    )
    .await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("warning: nobody reviewed what the safety rules find in it (1): step 1: it puts the plate with a fork into the microwave"), "{err}");
}

#[test]
fn forgetting_everything_at_a_terminal_asks_first() {
    // `script` gives rap a terminal, as a person at a shell has one.
    let dir = temp_dir("forget-all");
    let data = dir.join("data");
    let export = dir.join("e.json");
    std::fs::write(&export, json!({"format": rap_memory::FORMAT, "facts": [{"question": "Where are the eggs?", "answer": "In the fridge."}]}).to_string()).unwrap();
    let rap_bin = env!("CARGO_BIN_EXE_rap");
    let status = Command::new(rap_bin)
        .env("RAP_DATA_DIR", &data)
        .args(["memory", "import", export.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let at_terminal = |answer: &str| {
        let mut child = Command::new("script")
            .args(["-qec", &format!("{rap_bin} memory forget --all"), "/dev/null"])
            .env("RAP_DATA_DIR", &data)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("util-linux's script");
        child.stdin.take().unwrap().write_all(answer.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
        )
    };
    let facts = || {
        let out = Command::new(rap_bin)
            .env("RAP_DATA_DIR", &data)
            .args(["memory", "list", "--json"])
            .output()
            .unwrap();
        serde_json::from_slice::<Vec<Value>>(&out.stdout).unwrap().len()
    };
    let (code, said) = at_terminal("n\n");
    assert_eq!(code, Some(1), "{said}");
    assert!(
        said.contains("Forget all 1 fact(s) of home, with their history? [y/N]")
            && said.contains("Nothing forgotten."),
        "{said}"
    );
    assert_eq!(facts(), 1);
    let (code, said) = at_terminal("y\n");
    assert_eq!(code, Some(0), "{said}");
    assert_eq!(facts(), 0);
}

/// `rap memory edit 1` twice works: the fact keeps its id, and `show 1` lists the
/// answers it had before.
#[tokio::test]
async fn a_fact_edited_twice_keeps_its_id() {
    let dir = temp_dir("fact-ids");
    let (data, export) = one_fact_export(&dir);
    let env = || vec![("RAP_DATA_DIR", data.display().to_string())];
    let out = rap(args(&["memory", "import", export.to_str().unwrap()]), "", env()).await;
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    for answer in ["In the pantry.", "On the counter."] {
        let out = rap(args(&["memory", "edit", "1", answer]), "", env()).await;
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        assert!(
            stderr(&out).contains(&format!("Fact 1 now says {answer:?}")),
            "{}",
            stderr(&out)
        );
    }
    let out = rap(args(&["memory", "show", "1"]), "", env()).await;
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(said.contains("Fact 1 of home (current)"), "{said}");
    assert!(said.contains("answer:   On the counter."), "{said}");
    assert!(
        said.contains("before:   In the pantry.") && said.contains("before:   In the fridge."),
        "{said}"
    );
}

/// A final plan of actions the robot does not know (a small model's MUSCLE and SALAD
/// steps) is said plainly to be no plan for this robot, with what to do about it; a plan
/// with one such step among known ones is not.
#[tokio::test]
async fn a_plan_of_unknown_actions_is_said_to_be_unusable() {
    let muscle = r#"a) RAP
```json
[
  {"ACTION": "MUSCLE", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "SALAD", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "MUSCLE", "OBJECT": "pan", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
]
```
b) Analysis
none
c) Questions
none
"#;
    let sessions = temp_dir("unusable");
    let plan = |server: String| {
        args(&[
            "plan",
            "Make scrambled egg.",
            "--no-stream",
            "--base-url",
            &format!("{server}/v1"),
            "--sessions",
            sessions.to_str().unwrap(),
            "--memory",
            "off",
        ])
    };
    let (server, _) = fake_server(&[muscle], false).await;
    let out = rap(plan(server.uri()), "", vec![]).await;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        text.contains("This plan is not usable as it is: 3 of 3 steps use actions the robot does not know (MUSCLE, SALAD)."),
        "{text}"
    );
    let (server, _) = fake_server(&[ROUND2], false).await;
    let out = rap(plan(server.uri()), "", vec![]).await;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        text.contains("Final plan") && !text.contains("not usable"),
        "{text}"
    );
}
