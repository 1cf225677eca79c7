//! The VirtualHome bridge against the real executor (`rap sim setup` makes it): every
//! reference script survives the trip through a RAP, plans run as the executor says,
//! and a dead or missing executor is one sentence.

use rap_core::Plan;
use rap_eval::virtualhome::script_plan;
use rap_sim::{SimError, Simulator, VirtualHome};

fn sim() -> VirtualHome {
    VirtualHome::start().unwrap_or_else(|e| panic!("{e} (the tests use the real executor)"))
}

fn ids(sim: &mut VirtualHome) -> Vec<String> {
    sim.tasks().unwrap().into_iter().map(|(id, _)| id).collect()
}

#[test]
fn every_reference_script_becomes_a_rap_and_back_unchanged() {
    let mut sim = sim();
    let ids = ids(&mut sim);
    assert_eq!(ids.len(), 342);
    for id in &ids {
        let task = sim.task(id).unwrap().clone();
        assert!(!task.reference.is_empty(), "{id}");
        let plan = task.reference_plan();
        assert_eq!(task.to_script(&plan).unwrap(), task.reference, "{id}");
        // The scene a session is told names every object the goal is about (but the
        // robot itself).
        let scene = task.scene_text();
        for g in task.goal.nodes.iter().filter(|g| g.name != "character") {
            assert!(
                scene.contains(&format!("{} ({})", g.name, g.id)),
                "{id}: {}",
                g.name
            );
        }
    }
}

#[test]
fn plans_run_as_the_executor_runs_their_lines() {
    let mut sim = sim();
    let ids = ids(&mut sim);
    let mut reached = 0;
    let sample: Vec<&String> = ids.iter().step_by(9).collect();
    for id in &sample {
        let task = sim.task(id).unwrap().clone();
        let run = sim.execute(id, &task.reference_plan()).unwrap();
        let direct = sim.run_script(id, &task.reference).unwrap();
        assert_eq!(run.executable, direct.executable, "{id}");
        assert_eq!(run.goal_success, direct.goal_success, "{id}");
        assert_eq!(run.checks.get("eai"), Some(&direct.eai_goal_success), "{id}");
        assert!(run.executable, "{id}: {:?}", run.error);
        reached += run.goal_success as usize;
        // Without its first step that the executor needs, the plan fails at the step
        // the executor names, and says what it lacked.
        for skip in 0..task.reference.len() {
            let mut lines = task.reference.clone();
            lines.remove(skip);
            let direct = sim.run_script(id, &lines).unwrap();
            if direct.executable {
                continue;
            }
            let run = sim.execute(id, &script_plan(&lines)).unwrap();
            let failed = direct.failed_step.unwrap();
            assert_eq!(
                run.failed_step,
                Some(failed + 1),
                "{id} without step {}",
                skip + 1
            );
            assert!(!run.executable && !run.goal_success, "{id}");
            let error = run.error.clone().unwrap();
            assert!(
                direct.steps[failed]
                    .message
                    .as_deref()
                    .unwrap()
                    .starts_with(&error),
                "{id}: {error}"
            );
            assert!(!run.state.is_empty(), "{id}: the world around the failure");
            break;
        }
    }
    assert!(reached * 10 >= sample.len() * 9, "{reached} of {}", sample.len());
}

#[test]
fn what_the_executor_cannot_run_is_said_in_one_sentence() {
    let mut sim = sim();
    let task = sim.task("27_2").unwrap().clone();
    let step = |action: &str, object: &str| {
        format!(
            r#"{{"ACTION": "{action}", "OBJECT": "{object}", "ROBOT POSITION": null, "GRIPPER_L": null, "GRIPPER_R": null}}"#
        )
    };
    let plan =
        |steps: &[String]| -> Plan { serde_json::from_str(&format!("[{}]", steps.join(","))).unwrap() };
    // A verb the executor does not know, an object the scene lacks, an ambiguous name.
    let run = sim
        .execute(
            "27_2",
            &plan(&[step("WALK", "dining_room (201)"), step("TELEPORT", "soap (1002)")]),
        )
        .unwrap();
    assert_eq!(
        (run.failed_step, run.error_kind.as_deref()),
        (Some(2), Some("unknown_action"))
    );
    assert!(run.error.unwrap().contains("knows no action \"TELEPORT\""));
    let run = sim
        .execute("27_2", &plan(&[step("GRAB", "unicorn (424242)")]))
        .unwrap();
    assert_eq!(run.error_kind.as_deref(), Some("hallucination"));
    assert!(run.error.unwrap().contains("no object 424242"));
    let run = sim.execute("27_2", &plan(&[step("WALK", "the soap")])).unwrap();
    assert!(
        run.error_kind.is_none(),
        "a name the scene holds once is grounded: {:?}",
        run.error
    );
    let lights = task.objects.iter().filter(|o| o.name == "light").count();
    assert!(lights > 1);
    let run = sim.execute("27_2", &plan(&[step("WALK", "light")])).unwrap();
    assert_eq!(
        (run.error_kind.as_deref(), run.settle_by.as_deref()),
        (Some("ambiguous"), Some("person"))
    );
    // Only MASTER can say which: the question names each one with its id and room.
    let question = run.question.unwrap();
    assert!(
        question.starts_with("Which light do you mean: light ("),
        "{question}"
    );
    for o in task.objects.iter().filter(|o| o.name == "light") {
        assert!(question.contains(&format!("light ({})", o.id)), "{question}");
    }
    assert!(
        question.contains(" in the ") && question.ends_with('?'),
        "{question}"
    );
    let run = sim
        .execute("27_2", &plan(&[step("PUTBACK", "soap (1002)")]))
        .unwrap();
    assert_eq!(run.error_kind.as_deref(), Some("parameters"), "{:?}", run.error);
    let err = sim.task("no_such_task").unwrap_err();
    assert!(
        err.is_bad_input() && err.to_string().contains("no VirtualHome task"),
        "{err}"
    );
}

#[test]
fn a_dead_or_missing_executor_is_one_sentence() {
    // A "python" that answers the greeting, then dies saying why.
    let dir = rap_testkit::files::temp_dir("sim", "dead");
    let fake = dir.join("python");
    std::fs::write(
        &fake,
        "#!/bin/sh\nread line\necho '{\"ok\": true, \"version\": \"fake\", \"tasks\": 1}'\nread line\necho 'MemoryError: the executor ran out' >&2\nexit 3\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut sim = VirtualHome::start_with(&fake).unwrap();
    assert_eq!(sim.hello().unwrap(), "fake, 1 tasks");
    let err = sim.task("27_2").unwrap_err();
    assert!(matches!(err, SimError::Died(_)), "{err:?}");
    assert_eq!(
        err.to_string(),
        "the simulator process ended: MemoryError: the executor ran out"
    );
    let Err(err) = VirtualHome::start_with(&dir.join("nothing-here")) else {
        panic!("a Python that does not exist started");
    };
    assert!(
        err.to_string()
            .starts_with("the simulator process could not start"),
        "{err}"
    );
    let err = rap_sim::setup::installed(&dir.join("not-set-up")).unwrap_err();
    assert!(err.to_string().ends_with("run `rap sim setup` first"), "{err}");
}
