//! rap and ROS through a fake rosbridge on 127.0.0.1 that speaks the v2 protocol: it
//! records every op, publishes commands, answers and reviews to its subscribers, and
//! drops the connection once in the middle of a session.

use rap_core::{Outcome, SessionConfig};
use rap_ros::{BridgeConfig, Topics};
use rap_testkit::rosbridge::FakeRosbridge;
use rap_testkit::{Calibrated, Scripted};
use serde_json::Value;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;

const ROUND1: &str = r#"a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
]
```
b) Analysis
Where the eggs are, how many and how long to cook them is not known.
c) Questions
1. Where are the eggs kept?
2. How many eggs should I use?
3. How long should I cook the eggs?
"#;

const ROUND2: &str = r#"a) RAP
```json
[
  {"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "OPEN", "OBJECT": "refrigerator", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null},
  {"ACTION": "FIND", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null}
]
```
b) Analysis
none
c) Questions
none
"#;

/// Replies by round: the first reply of a session asks, any later one is final.
fn scripted() -> Scripted {
    Scripted::by_round(vec![ROUND1.to_string(), ROUND2.to_string()]).usage(0, 0)
}

fn statuses(fake: &FakeRosbridge) -> Vec<Value> {
    fake.published("/rap/status")
        .iter()
        .map(|s| serde_json::from_str(s).unwrap())
        .collect()
}

fn config(url: &str, name: &str, yes: bool) -> BridgeConfig {
    let dir = std::env::temp_dir().join(format!("rap-ros-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    BridgeConfig {
        url: url.to_string(),
        topics: Topics::default(),
        sessions_dir: dir,
        session: SessionConfig::new(""),
        yes,
        memory: None,
        calibration: None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_whole_session_over_rosbridge_survives_a_dropped_connection() {
    let fake = FakeRosbridge::start().await;
    let (done_tx, mut done) = mpsc::unbounded_channel::<Outcome>();
    let cfg = config(&fake.url, "session", false);
    let dir = cfg.sessions_dir.clone();
    let bridge = tokio::spawn(rap_ros::bridge::run(Arc::new(scripted()), cfg, move |o| {
        let _ = done_tx.send(o.clone());
    }));
    fake.until("advertised and subscribed", |f| f.ops(1).len() >= 7)
        .await;
    let first = fake.ops(1);
    for topic in ["/rap/question", "/rap/status", "/rap/plan", "/rap/plan/envelope"] {
        assert!(first.contains(&("advertise".into(), topic.into())), "{first:?}");
    }
    for topic in ["/rap/command", "/rap/answer", "/rap/review"] {
        assert!(first.contains(&("subscribe".into(), topic.into())), "{first:?}");
    }
    let types: Vec<Value> = fake
        .seen
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, v)| v["op"] == "advertise")
        .map(|(_, v)| v["type"].clone())
        .collect();
    assert!(types.iter().all(|t| t == "std_msgs/msg/String"));

    fake.publish("/rap/command", "Make scrambled egg.");
    fake.until("three questions", |f| f.published("/rap/question").len() == 3)
        .await;
    let questions: Vec<Value> = fake
        .published("/rap/question")
        .iter()
        .map(|q| serde_json::from_str(q).unwrap())
        .collect();
    assert_eq!(questions[0]["id"], "r1q1");
    assert_eq!(questions[1]["text"], "How many eggs should I use?");
    assert!(questions[0]["session"].as_str().unwrap().len() > 10);

    // rosbridge restarts: the bridge comes back, subscribes again, and the session goes on.
    fake.drop_connection();
    fake.until("a second connection that subscribed again", |f| {
        f.ops(2).contains(&("subscribe".into(), "/rap/answer".into()))
    })
    .await;
    fake.publish("/rap/answer", r#"{"question_id": "r1q2", "answer": "Two."}"#);
    fake.publish("/rap/answer", r#"{"question_id": "r7q7", "answer": "?"}"#);
    fake.publish("/rap/answer", "In the refrigerator.");
    fake.publish("/rap/answer", r#"{"question_id": "r1q3", "answer": null}"#);
    fake.until("the review is asked for", |f| {
        statuses(f).iter().any(|s| s["state"] == "review")
    })
    .await;
    assert!(
        fake.published("/rap/plan").is_empty(),
        "nothing before the approval"
    );
    fake.publish("/rap/review", "reject");
    fake.publish("/rap/review", "approve");
    fake.until("the plan", |f| !f.published("/rap/plan").is_empty())
        .await;

    let plan: Value = serde_json::from_str(&fake.published("/rap/plan")[0]).unwrap();
    assert_eq!(plan[1]["ACTION"], "OPEN");
    let envelope: Value = serde_json::from_str(&fake.published("/rap/plan/envelope")[0]).unwrap();
    assert_eq!(envelope["command"], "Make scrambled egg.");
    assert_eq!(
        envelope["answers"][0]["answer"], "In the refrigerator.",
        "plain text answers the first open question"
    );
    assert_eq!(envelope["answers"][1]["answer"], "Two.");
    assert_eq!(envelope["answers"][2]["answer"], Value::Null);
    let outcome = tokio::time::timeout(Duration::from_secs(5), done.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        outcome.review.unwrap().decision,
        rap_core::ReviewDecision::Approved
    );

    let st = statuses(&fake);
    assert_eq!(st[0]["state"], "queued");
    assert!(st.iter().any(|s| s["state"] == "waiting" && s["questions"] == 3));
    assert!(
        st.iter()
            .any(|s| s["state"] == "error" && s["message"].as_str().unwrap().contains("r7q7"))
    );
    assert!(
        st.iter()
            .any(|s| s["state"] == "error" && s["message"].as_str().unwrap().contains("reason"))
    );
    assert!(st.iter().any(|s| s["state"] == "finished"));
    // The session log on disk, as rap plan writes it.
    let logs: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(logs.len(), 1);
    let log = std::fs::read_to_string(logs[0].as_ref().unwrap().path()).unwrap();
    assert!(log.contains(r#""type":"reviewed""#));
    bridge.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_wait_their_turn_and_yes_publishes_each_plan() {
    let fake = FakeRosbridge::start().await;
    let (done_tx, mut done) = mpsc::unbounded_channel::<Outcome>();
    let bridge = tokio::spawn(rap_ros::bridge::run(
        Arc::new(scripted()),
        config(&fake.url, "queue", true),
        move |o| {
            let _ = done_tx.send(o.clone());
        },
    ));
    fake.until("subscribed", |f| f.ops(1).len() >= 7).await;
    fake.publish("/rap/command", "Make scrambled egg.");
    fake.publish("/rap/command", "   ");
    fake.publish("/rap/command", "Make tea.");
    fake.until("the first session's questions", |f| {
        f.published("/rap/question").len() == 3
    })
    .await;
    let st = statuses(&fake);
    assert!(
        st.iter()
            .any(|s| s["state"] == "queued" && s["number"] == 2 && s["command"] == "Make tea.")
    );
    assert!(
        st.iter()
            .any(|s| s["state"] == "error" && s["message"].as_str().unwrap().contains("empty"))
    );
    // The second session has not started: only the first asked.
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(fake.published("/rap/question").len(), 3);
    for _ in 0..3 {
        fake.publish("/rap/answer", "");
    }
    let first = tokio::time::timeout(Duration::from_secs(5), done.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(first.command, "Make scrambled egg.");
    fake.until("the second session's questions", |f| {
        f.published("/rap/question").len() == 6
    })
    .await;
    for _ in 0..3 {
        fake.publish("/rap/answer", "");
    }
    let second = tokio::time::timeout(Duration::from_secs(5), done.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(second.command, "Make tea.");
    fake.until("both plans", |f| f.published("/rap/plan").len() == 2)
        .await;
    bridge.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publish_once_advertises_publishes_and_says_when_rosbridge_is_not_there() {
    let fake = FakeRosbridge::start().await;
    let msgs = vec![
        ("/rap/plan".to_string(), "[1]".to_string()),
        ("/rap/plan/envelope".to_string(), "{}".to_string()),
    ];
    rap_ros::publish_once(&fake.url, &msgs).await.unwrap();
    fake.until("all of it", |f| f.ops(1).len() == 6).await;
    assert_eq!(
        fake.ops(1),
        [
            ("advertise", "/rap/plan"),
            ("advertise", "/rap/plan/envelope"),
            ("publish", "/rap/plan"),
            ("publish", "/rap/plan/envelope"),
            ("unadvertise", "/rap/plan"),
            ("unadvertise", "/rap/plan/envelope"),
        ]
        .map(|(a, b)| (a.to_string(), b.to_string()))
    );
    assert_eq!(fake.published("/rap/plan"), ["[1]"]);
    let dead = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("ws://{}", l.local_addr().unwrap())
    };
    let err = rap_ros::publish_once(&dead, &msgs).await.unwrap_err();
    assert!(err.contains("cannot be reached"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_remembers_what_the_household_said_across_commands() {
    let fake = FakeRosbridge::start().await;
    let (done_tx, mut done) = mpsc::unbounded_channel::<Outcome>();
    let mut cfg = config(&fake.url, "memory", true);
    let store = rap_memory::Store::open(&cfg.sessions_dir.join("data").join("memory.sqlite")).unwrap();
    let memory = rap_memory::Shared {
        store: Arc::new(Mutex::new(store)),
        household: "home".into(),
        max_age: None,
        tokens: 400,
    };
    cfg.memory = Some(memory.clone());
    let bridge = tokio::spawn(rap_ros::bridge::run(Arc::new(scripted()), cfg, move |o| {
        let _ = done_tx.send(o.clone());
    }));
    fake.until("subscribed", |f| f.ops(1).len() >= 7).await;
    fake.publish("/rap/command", "Make scrambled egg.");
    fake.until("three questions", |f| f.published("/rap/question").len() == 3)
        .await;
    for a in ["In the refrigerator.", "Two.", "Blue."] {
        fake.publish("/rap/answer", a);
    }
    let first = tokio::time::timeout(Duration::from_secs(5), done.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(first.questions.len(), 3);
    let kept = memory.store.lock().unwrap().facts("home").unwrap();
    assert_eq!(kept.len(), 3, "{kept:?}");

    // The next command of the household: its questions are answered from memory.
    fake.publish("/rap/command", "Make scrambled egg.");
    let second = tokio::time::timeout(Duration::from_secs(5), done.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(fake.published("/rap/question").len(), 3, "nothing more was asked");
    assert_eq!(second.questions.len(), 0);
    assert_eq!(second.recalled.len(), 3);
    assert!(
        memory
            .store
            .lock()
            .unwrap()
            .facts("home")
            .unwrap()
            .iter()
            .all(|f| f.uses == 1)
    );
    bridge.abort();
}

/// Scores "the Coke or the Sprite" for scoring requests; plans as [`scripted`] otherwise.
fn calibrated() -> Calibrated {
    Calibrated::new(Arc::new(scripted()), &[("A", 0.48), ("B", 0.48)], &[("A", 0.99)])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibrated_bridge_asks_which_is_meant_before_the_first_plan() {
    let fake = FakeRosbridge::start().await;
    let mut cfg = config(&fake.url, "calibrated", true);
    cfg.session.scene = Some("a Coke, a Sprite, and an apple".into());
    cfg.calibration = Some(rap_core::clarify::Calibration {
        format: rap_core::clarify::FORMAT.into(),
        model: "fake-llm".into(),
        backend: "openai".into(),
        prompt_hash: rap_core::clarify::prompt_hash(),
        method: "logprobs".into(),
        temperature: 0.0,
        epsilon: 0.15,
        qhat: 0.6,
        n: 200,
        options: "scene".into(),
        tasks: "test".into(),
        made: "now".into(),
    });
    let bridge = tokio::spawn(rap_ros::bridge::run(Arc::new(calibrated()), cfg, |_| {}));
    fake.until("subscribed", |f| f.ops(1).len() >= 7).await;
    fake.publish("/rap/command", "Bring me a soda.");
    fake.until("the question before planning", |f| {
        !f.published("/rap/question").is_empty()
    })
    .await;
    let q: Value = serde_json::from_str(&fake.published("/rap/question")[0]).unwrap();
    assert_eq!(q["id"], "r0q1");
    assert_eq!(q["round"], 0);
    assert!(
        q["text"]
            .as_str()
            .unwrap()
            .starts_with("Which do you mean: A) the Coke: bring it to MASTER; B) the Sprite"),
        "{q}"
    );
    bridge.abort();
}
