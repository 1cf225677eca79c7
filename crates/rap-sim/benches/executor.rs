//! What running plans in VirtualHome costs: the executor's start-up (once a run), reading
//! a task (once a task), and running a plan (once a run of a plan), beside the baseline of
//! a session's own cost in the same run (the world check of the same plan and the
//! script it becomes), so that whether execution dominates a session can be read off.
//! Uses the environment `rap sim setup` made.
//!
//! `cargo bench -p rap-sim --bench executor`

use rap_core::check::{Known, check};
use rap_sim::{Simulator, VirtualHome};
use std::time::{Duration, Instant};

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

fn main() {
    let t = Instant::now();
    let mut sim = VirtualHome::start().expect("run `rap sim setup` first");
    let start = t.elapsed();
    let ids: Vec<String> = sim.tasks().unwrap().into_iter().map(|(id, _)| id).collect();
    // Every 17th task: 21 tasks of most activities.
    let sample: Vec<&String> = ids.iter().step_by(17).collect();
    let profile = rap_eval::virtualhome::profile();
    let (mut load, mut run, mut again, mut core) =
        (Duration::ZERO, Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let mut steps = 0usize;
    for id in &sample {
        let t = Instant::now();
        let task = sim.task(id).unwrap().clone();
        load += t.elapsed();
        let plan = task.reference_plan();
        steps += plan.steps.len();
        let t = Instant::now();
        let first = sim.execute(id, &plan).unwrap();
        run += t.elapsed();
        let t = Instant::now();
        let second = sim.execute(id, &plan).unwrap();
        again += t.elapsed();
        assert_eq!(first, second, "{id}: the same plan runs the same way twice");
        let scene = task.scene_text();
        let command = format!("{}.", task.name);
        let t = Instant::now();
        for _ in 0..100 {
            let known = Known {
                command: Some(&command),
                scene: Some(&scene),
                initial_state: &profile.initial_state,
                answers: &[],
            };
            std::hint::black_box(check(&plan, &profile.vocabulary, known));
            std::hint::black_box(task.to_script(&plan).unwrap());
        }
        core += t.elapsed() / 100;
    }
    let n = sample.len() as f64;
    println!(
        "VirtualHome executor (eai-eval 1.0.5), {} tasks, {:.1} steps a plan on average",
        sample.len(),
        steps as f64 / n
    );
    println!("  start-up (once a run)               {:>9.1} ms", ms(start));
    println!("  read a task (once a task)           {:>9.1} ms", ms(load) / n);
    println!("  run a plan, first time              {:>9.1} ms", ms(run) / n);
    println!("  run a plan, again                   {:>9.1} ms", ms(again) / n);
    println!("  baseline: world check + script      {:>9.3} ms", ms(core) / n);
    println!(
        "  a rap run task (read, 2 settings x 1 run) {:>6.1} ms",
        ms(load) / n + ms(run) / n + ms(again) / n
    );
}
