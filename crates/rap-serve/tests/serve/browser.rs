//! The page in a real headless Chromium, driven through chromedriver: a person plans
//! "Make scrambled egg.", answers two questions and leaves one to the robot, the server
//! restarts in between, and the final plan shows the steps it added; a person plans in a
//! VirtualHome task and sees its approved plan fail, the repair, and the goal reached;
//! Enter in the answers never loses one, and an unknown session id says so; a person
//! sets the question budget, sees a question's default and corrects the robot's own
//! choices before the plan is final; a multiple choice has buttons; an unsafe plan has a
//! view of its own; an unsent answer survives a reload.
//! Chromium and chromedriver are Debian's `chromium` and `chromium-driver` (`.ci/run` installs them);
//! `CHROMIUM` and `CHROMEDRIVER` name others.

use super::*;
use fantoccini::{Client, ClientBuilder, Locator};
use std::process::{Child, Command, Stdio};

/// A program from its environment variable or the PATH, or a failure that says how to
/// get it.
fn program(var: &str, names: &[&str]) -> PathBuf {
    if let Some(p) = std::env::var_os(var) {
        return PathBuf::from(p);
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        for name in names {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!(
        "{} is not installed: run `bash .ci/run` (it installs Debian's chromium and chromium-driver) or set {var}",
        names[0]
    );
}

/// chromedriver, killed when dropped.
struct Driver {
    child: Child,
    port: u16,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn browser(profile_dir: &Path) -> (Client, Driver) {
    let chromium = program("CHROMIUM", &["chromium", "chromium-browser", "google-chrome"]);
    let driver = program("CHROMEDRIVER", &["chromedriver"]);
    let port = free_port();
    let child = Command::new(driver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver starts");
    let driver = Driver { child, port };
    let status = format!("http://127.0.0.1:{}/status", driver.port);
    for _ in 0..100 {
        if reqwest::get(&status).await.is_ok() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let mut caps = serde_json::Map::new();
    caps.insert("browserName".into(), json!("chrome"));
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": chromium,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--window-size=1200,1500",
                format!("--user-data-dir={}", profile_dir.display()),
            ],
        }),
    );
    let client = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{}", driver.port))
        .await
        .expect("a Chromium session");
    (client, driver)
}

/// Waits until a script's condition holds in the page.
async fn until(client: &Client, condition: &str) {
    let script = format!("return !!({condition});");
    for _ in 0..300 {
        if client
            .execute(&script, vec![])
            .await
            .ok()
            .and_then(|v| v.as_bool())
            == Some(true)
        {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let status = client
        .execute("return document.getElementById('status').textContent", vec![])
        .await
        .unwrap_or_default();
    panic!("the page never showed {condition} (status: {status})");
}

/// With `RAP_SCREENSHOTS` set to a folder, the page as it is now, 1280 px wide, saved
/// there as `name.png` (`RAP_SCREENSHOTS=docs/screenshots cargo test -p rap-serve --test
/// serve browser` makes the ones under `docs/screenshots`); nothing otherwise.
async fn screenshot(client: &Client, name: &str) {
    let Some(dir) = std::env::var_os("RAP_SCREENSHOTS") else {
        return;
    };
    client.set_window_size(1280, 1000).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let png = client.screenshot().await.unwrap();
    std::fs::write(PathBuf::from(dir).join(format!("{name}.png")), png).unwrap();
}

/// Opens the page and asks for a plan for this command, as a person types it.
async fn plan_in_page(client: &Client, addr: SocketAddr, command: &str) {
    client.goto(&format!("http://{addr}/")).await.unwrap();
    until(
        client,
        "document.getElementById('command') && !document.getElementById('start').hidden",
    )
    .await;
    client
        .find(Locator::Css("#command"))
        .await
        .unwrap()
        .send_keys(&format!("{command}\u{E007}"))
        .await
        .unwrap();
}

async fn eval(client: &Client, expr: &str) -> Value {
    client.execute(&format!("return {expr};"), vec![]).await.unwrap()
}

/// `has_browser` of `scripts/detect.sh`, which decides whether `.ci/run` installs them.
#[test]
fn the_set_up_finds_chromium_and_its_driver_as_the_tests_do() {
    use std::os::unix::fs::PermissionsExt;
    let root = temp_dir("has-browser");
    let lib = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/detect.sh");
    let bash = program("BASH", &["bash"]);
    let detect = |path: &Path, env: &[(&str, &Path)]| -> bool {
        let mut c = Command::new(&bash);
        c.args(["-c", &format!(". '{lib}' && has_browser")])
            .env_clear()
            .env("PATH", path);
        for (k, v) in env {
            c.env(k, v);
        }
        c.status().unwrap().success()
    };
    let tool = |dir: &Path, name: &str| {
        std::fs::create_dir_all(dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, "#!/bin/sh\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        p
    };
    let none = root.join("none");
    std::fs::create_dir_all(&none).unwrap();
    assert!(!detect(&none, &[]), "a fresh machine has neither");
    let only_browser = root.join("only-browser");
    tool(&only_browser, "chromium");
    assert!(!detect(&only_browser, &[]), "chromium without chromium-driver");
    let both = root.join("both");
    tool(&both, "chromium");
    tool(&both, "chromedriver");
    assert!(detect(&both, &[]));
    let ubuntu = root.join("ubuntu");
    tool(&ubuntu, "chromium-browser");
    tool(&ubuntu, "chromedriver");
    assert!(detect(&ubuntu, &[]), "the other name of the browser");
    let elsewhere = root.join("elsewhere");
    let b = tool(&elsewhere, "my-chrome");
    let d = tool(&elsewhere, "my-driver");
    assert!(
        detect(&none, &[("CHROMIUM", &b), ("CHROMEDRIVER", &d)]),
        "the variables name them"
    );
    assert!(!detect(
        &none,
        &[("CHROMIUM", &b), ("CHROMEDRIVER", &none.join("missing"))]
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_person_plans_in_the_browser_across_a_server_restart() {
    let dir = temp_dir("browser");
    let replies = egg_replies();
    // The final reply names a step with markup in it: it must show as text.
    let last = replies[2].replacen(
        r#""NOTE": "keep the plate level""#,
        r#""NOTE": "keep the plate <b id=\"injected\">level</b>""#,
        1,
    );
    assert_ne!(last, replies[2]);
    let model = scripted(vec![replies[0].clone(), last]);
    let server = start(model.clone(), &dir, "127.0.0.1:0", None, 4).await;
    let addr = server.addr;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;

    client.goto(&format!("http://{addr}/")).await.unwrap();
    // The keyboard alone: the command box has the focus, Enter submits.
    until(
        &client,
        "document.activeElement && document.activeElement.id === 'command'",
    )
    .await;
    // The robot in words, not the profile's file name; and the tab has an icon.
    let profile = eval(&client, "document.querySelector('.profile-name').textContent").await;
    assert_eq!(profile, RobotProfile::paper().title());
    let about = eval(&client, "document.getElementById('about').textContent").await;
    assert!(
        about
            .as_str()
            .unwrap()
            .starts_with("Robot: the paper's two-armed robot"),
        "{about}"
    );
    let icon = eval(&client, "document.querySelector('link[rel=icon]').href").await;
    assert!(icon.as_str().unwrap().starts_with("data:image/svg+xml"), "{icon}");
    let input = client.active_element().await.unwrap();
    input.send_keys("Make scrambled egg.\u{E007}").await.unwrap();

    until(&client, "document.querySelectorAll('#questions li').length === 3 && !document.getElementById('questions-box').hidden").await;
    let rows = eval(&client, "document.querySelectorAll('#plan tbody tr').length").await;
    assert!(rows.as_u64().unwrap() > 3, "the first plan is shown: {rows}");
    assert_eq!(
        eval(&client, "document.getElementById('status').getAttribute('role')").await,
        "status"
    );
    client
        .find(Locator::Css("#answer-r1q1"))
        .await
        .unwrap()
        .send_keys("Two eggs.")
        .await
        .unwrap();
    client
        .find(Locator::Css("#answer-r1q2"))
        .await
        .unwrap()
        .send_keys("In the refrigerator.")
        .await
        .unwrap();
    client
        .find(Locator::Css("li[data-id='r1q3'] button.leave"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();

    // The server goes down and comes back on the same address; the page finds it again
    // and keeps what was typed.
    server.shutdown().await;
    until(
        &client,
        "document.getElementById('status').textContent.includes('reconnecting')",
    )
    .await;
    let server = start(model, &dir, &addr.to_string(), None, 4).await;
    until(
        &client,
        "document.getElementById('status').textContent.includes('question(s) for you')",
    )
    .await;
    assert_eq!(
        eval(&client, "document.getElementById('answer-r1q1').value").await,
        "Two eggs."
    );
    client
        .find(Locator::Css("#send-answers"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();

    until(&client, "!document.getElementById('final-box').hidden && document.querySelectorAll('#final-plan tr.added').length > 0").await;
    let status = eval(&client, "document.getElementById('status').textContent").await;
    assert!(status.as_str().unwrap().starts_with("Finished"), "{status}");
    // What the check still finds in the final plan is said, as the API says it.
    let listed: Value = serde_json::from_slice(
        &reqwest::get(format!("http://{addr}/api/sessions"))
            .await
            .unwrap()
            .bytes()
            .await
            .unwrap(),
    )
    .unwrap();
    let outcome = listed
        .as_array()
        .unwrap()
        .iter()
        .map(|s| &s["outcome"])
        .find(|o| !o.is_null())
        .expect("the finished session");
    let shown = eval(
        &client,
        "document.getElementById('still-open').hidden ? null : document.getElementById('still-open').textContent",
    )
    .await;
    match outcome["still_open"].as_str() {
        Some(open) => {
            let shown = shown.as_str().unwrap_or_default();
            assert!(shown.starts_with(&format!("Still open: {open}.")), "{shown}");
            let first = outcome["findings"][0]["message"].as_str().unwrap();
            assert!(shown.contains(first), "{shown}");
        }
        None => assert_eq!(shown, Value::Null, "{outcome}"),
    }
    let convo = eval(&client, "document.getElementById('conversation').textContent").await;
    let convo = convo.as_str().unwrap();
    assert!(
        convo.contains("You: Two eggs.") && convo.contains("(left to the robot)"),
        "{convo}"
    );
    let first = eval(
        &client,
        "document.querySelectorAll('#first-plan tbody tr').length",
    )
    .await;
    assert!(first.as_u64().unwrap() > 3, "the first plan beside the final one");
    assert_eq!(
        eval(&client, "document.getElementById('injected')").await,
        Value::Null,
        "no markup from the model"
    );
    let cells = eval(&client, "document.getElementById('final-plan').textContent").await;
    assert!(cells.as_str().unwrap().contains("<b id=\"injected\">level</b>"));

    // What the page sent is what the log holds.
    let list = Api::new(server.addr, None).get("/api/sessions").await.1;
    let id = list[0]["id"].as_str().unwrap().to_string();
    let answered = log_lines(&dir, &id)
        .into_iter()
        .map(|l| serde_json::from_str::<Value>(&l).unwrap())
        .find(|e| e["type"] == "answered")
        .unwrap();
    assert_eq!(answered["answers"][0]["answer"], "Two eggs.");
    assert_eq!(answered["answers"][2]["answer"], Value::Null);

    let png = client.screenshot().await.unwrap();
    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("rap-serve-final.png");
    std::fs::write(&shot, &png).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "a screenshot in {}", shot.display());

    // On a phone's width the page fits; wide tables scroll in their own box.
    client.set_window_size(390, 844).await.unwrap();
    until(&client, "window.innerWidth <= 400").await;
    let fits = eval(
        &client,
        "document.documentElement.scrollWidth <= window.innerWidth",
    )
    .await;
    assert_eq!(fits, true, "no sideways scrolling of the page on a phone");
    client.set_window_size(1200, 1500).await.unwrap();

    // Approving from the page; only then are the downloads offered.
    assert_eq!(
        eval(&client, "document.getElementById('download-bt').hidden").await,
        true
    );
    client
        .find(Locator::Css("#approve"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &client,
        "document.getElementById('review-note').textContent.includes('approved')",
    )
    .await;
    until(&client, "!document.getElementById('download-bt').hidden").await;
    server.shutdown().await;

    // With the world check on, what the final plan still leaves open is on the page: a
    // plan that assumes something says so, never a bare "nothing missing".
    let assumes = "a) RAP\n```json\n[{\"ACTION\": \"MOVE\", \"OBJECT\": \"kitchen\", \"ROBOT POSITION\": \"living room\", \"GRIPPER_L\": null, \"GRIPPER_R\": null, \"ASSUMED\": \"the kitchen door is open\"}]\n```\nb) Analysis\nnone\nc) Questions\nnone\n";
    let checked_dir = dir.join("checked");
    let checked = start_with(
        scripted(vec![assumes.to_string()]),
        &checked_dir,
        "127.0.0.1:0",
        None,
        4,
        SessionConfig {
            check: true,
            ..settings()
        },
    )
    .await;
    let api = Api::new(checked.addr, None);
    let id = api.new_session("Go to the kitchen.").await;
    client
        .goto(&format!("http://{}/#{id}", checked.addr))
        .await
        .unwrap();
    until(&client, "!document.getElementById('still-open').hidden").await;
    let open = eval(&client, "document.getElementById('still-open').textContent").await;
    let open = open.as_str().unwrap();
    assert!(
        open.starts_with("Still open: 1 fact assumed.") && open.contains("the kitchen door is open"),
        "{open}"
    );
    drop(checked);

    // A server with a token: the page asks once and keeps it for the tab only.
    let token = "page-token-0123456789abcdef";
    let server = start(scripted(egg_replies()), &dir, "127.0.0.1:0", Some(token), 4).await;
    client.goto(&format!("http://{}/", server.addr)).await.unwrap();
    until(&client, "!document.getElementById('token-form').hidden").await;
    client
        .find(Locator::Css("#token"))
        .await
        .unwrap()
        .send_keys(&format!("{token}\u{E007}"))
        .await
        .unwrap();
    until(
        &client,
        "!document.getElementById('start').hidden && document.querySelectorAll('#sessions li').length >= 1",
    )
    .await;
    assert_eq!(eval(&client, "sessionStorage.getItem('rap-token')").await, token);
    assert_eq!(
        eval(&client, "localStorage.length + document.cookie.length").await,
        0
    );
    server.shutdown().await;

    // A server with a household memory: the start page lists what the household has
    // told before; the person corrects one fact and forgets another.
    let mut store = rap_memory::Store::open(&dir.join("data").join("memory.sqlite")).unwrap();
    for (q, a) in [
        ("Where are the eggs?", "In the fridge."),
        ("How many eggs?", "Two."),
    ] {
        let fact = rap_core::facts::fact_of(q);
        store
            .apply(
                "home",
                "s1",
                1_000,
                &rap_core::learn::Change::Learn(rap_core::learn::Learned {
                    question: q.into(),
                    answer: a.into(),
                    fact,
                    source: rap_core::learn::Source::Answer,
                }),
            )
            .unwrap();
    }
    let memory = MemoryOptions {
        store: Arc::new(std::sync::Mutex::new(store)),
        household: "home".into(),
        max_age: None,
        tokens: 400,
    };
    let server = start_remembering(
        scripted(egg_replies()),
        &dir.join("memory-sessions"),
        4,
        Some(memory.clone()),
        rap_serve::IDLE_TIMEOUT,
    )
    .await;
    client.goto(&format!("http://{}/", server.addr)).await.unwrap();
    until(
        &client,
        "document.querySelectorAll('#memory tr[data-fact]').length === 2",
    )
    .await;
    assert_eq!(
        eval(&client, "document.getElementById('household').textContent").await,
        "home"
    );
    // When a fact was said reads as a time in the reader's zone, not an HTTP date.
    let said = eval(
        &client,
        "document.querySelector('#memory td.memory-said').textContent",
    )
    .await;
    assert!(
        !said.as_str().unwrap().contains("GMT") && !said.as_str().unwrap().is_empty(),
        "{said}"
    );
    let answer = client
        .find(Locator::Css("#memory tr[data-fact] input.memory-answer"))
        .await
        .unwrap();
    answer.clear().await.unwrap();
    answer.send_keys("On the counter.").await.unwrap();
    client
        .find(Locator::Css("#memory tr[data-fact] button.memory-correct"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(&client, "[...document.querySelectorAll('#memory input.memory-answer')].some(i => i.value === 'On the counter.') && document.getElementById('status').textContent === 'Corrected.'").await;
    // Forget the other one (the corrected fact is a new fact, listed last).
    for row in client
        .find_all(Locator::Css("#memory tr[data-fact]"))
        .await
        .unwrap()
    {
        let input = row.find(Locator::Css("input.memory-answer")).await.unwrap();
        if input.prop("value").await.unwrap().as_deref() == Some("Two.") {
            // Forget asks first: said no, nothing is forgotten; said yes, it is.
            let forget = row.find(Locator::Css("button.memory-forget")).await.unwrap();
            forget.click().await.unwrap();
            assert!(
                client
                    .get_alert_text()
                    .await
                    .unwrap()
                    .starts_with("Forget what this household said")
            );
            client.dismiss_alert().await.unwrap();
            assert_eq!(
                eval(
                    &client,
                    "document.querySelectorAll('#memory tr[data-fact]').length"
                )
                .await,
                2
            );
            forget.click().await.unwrap();
            client.accept_alert().await.unwrap();
            break;
        }
    }
    until(
        &client,
        "document.querySelectorAll('#memory tr[data-fact]').length === 1",
    )
    .await;
    let left = memory.store.lock().unwrap().facts("home").unwrap();
    assert_eq!(left.len(), 1, "{left:?}");
    assert_eq!(
        left[0].answer, "On the counter.",
        "the corrected one stays; the other is forgotten"
    );
    server.shutdown().await;
    client.close().await.unwrap();
}

/// A blank or over-long command says why it is not planned. Enter in an answer goes on
/// to the next question and, in the last, sends only what is filled in: a blank field is
/// never sent as "leave it to the robot", the session waits for it (the answers sent
/// stay after a reload); the list says a finished plan awaits its review, and when the
/// session began; a session id the server does not know says so instead of showing the
/// session before it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_never_drops_what_a_person_typed_and_says_what_it_cannot_do() {
    let dir = temp_dir("browser-enter");
    let replies = egg_replies();
    let model = scripted(vec![replies[0].clone(), replies[2].clone(), replies[2].clone()]);
    let server = start(model, &dir, "127.0.0.1:0", None, 4).await;
    let addr = server.addr;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;
    client.goto(&format!("http://{addr}/")).await.unwrap();
    until(
        &client,
        "document.activeElement && document.activeElement.id === 'command'",
    )
    .await;
    let input = client.active_element().await.unwrap();
    // A command of spaces is said to be none; one over the server's limit is not cut by
    // the field, and the server's reason shows.
    input.send_keys("   \u{E007}").await.unwrap();
    until(
        &client,
        "document.getElementById('status').textContent.includes('Type what the robot should do')",
    )
    .await;
    input.clear().await.unwrap();
    input
        .send_keys(&format!("{}\u{E007}", "x".repeat(2_100)))
        .await
        .unwrap();
    until(
        &client,
        "document.getElementById('status').textContent.includes('longer than 2000 characters')",
    )
    .await;
    assert_eq!(
        eval(&client, "document.getElementById('command').value.length").await,
        2_100,
        "nothing cut without a word"
    );
    input.clear().await.unwrap();
    input.send_keys("Make scrambled egg.\u{E007}").await.unwrap();
    until(&client, "document.querySelectorAll('#questions li').length === 3 && !document.getElementById('questions-box').hidden").await;
    until(
        &client,
        "document.activeElement && document.activeElement.id === 'answer-r1q1'",
    )
    .await;
    let first = client.active_element().await.unwrap();
    first.send_keys("Two eggs.\u{E007}").await.unwrap();
    until(
        &client,
        "document.activeElement && document.activeElement.id === 'answer-r1q2'",
    )
    .await;
    // The second left blank: Enter goes on to the third, which Enter then sends.
    client
        .active_element()
        .await
        .unwrap()
        .send_keys("\u{E007}")
        .await
        .unwrap();
    until(
        &client,
        "document.activeElement && document.activeElement.id === 'answer-r1q3'",
    )
    .await;
    client
        .active_element()
        .await
        .unwrap()
        .send_keys("A pinch of salt.\u{E007}")
        .await
        .unwrap();
    until(
        &client,
        "document.getElementById('status').textContent.includes('still wait')",
    )
    .await;
    let api = Api::new(addr, None);
    let id = api.get("/api/sessions").await.1[0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    let (_, v) = api.get(&format!("/api/sessions/{id}")).await;
    assert_eq!(v["state"], "waiting", "a blank answer is no answer: {v}");
    let answered: Vec<bool> = v["questions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| q["answered"].as_bool().unwrap())
        .collect();
    assert_eq!(answered, [true, false, true], "{v}");
    // Reloaded, the page shows what was sent; the open one is left to the robot and sent.
    client.refresh().await.unwrap();
    until(&client, "document.getElementById('answer-r1q1') && document.getElementById('answer-r1q1').value === 'Two eggs.'").await;
    client
        .find(Locator::Css("li[data-id='r1q2'] button.leave"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    client
        .find(Locator::Css("#send-answers"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(&client, "!document.getElementById('final-box').hidden").await;
    let answers = log_lines(&dir, &id)
        .into_iter()
        .map(|l| serde_json::from_str::<Value>(&l).unwrap())
        .find(|e| e["type"] == "answered")
        .unwrap();
    assert_eq!(answers["answers"][0]["answer"], "Two eggs.");
    assert_eq!(answers["answers"][1]["answer"], Value::Null);
    assert_eq!(answers["answers"][2]["answer"], "A pinch of salt.");

    // Rejected, saying why: the reason is in the conversation, the field is empty again.
    client
        .find(Locator::Css("#reject-reason"))
        .await
        .unwrap()
        .send_keys("Use the small pan.")
        .await
        .unwrap();
    client
        .find(Locator::Css("#reject"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &client,
        "document.getElementById('conversation').textContent.includes('You rejected it: Use the small pan.')",
    )
    .await;
    assert_eq!(
        eval(&client, "document.getElementById('reject-reason').value").await,
        ""
    );
    until(
        &client,
        "!document.getElementById('final-box').hidden && !document.getElementById('review-form').hidden",
    )
    .await;
    // The new final plan is shown against the one rejected, not against the first.
    until(
        &client,
        "document.getElementById('first-caption').textContent === 'The plan you rejected'",
    )
    .await;
    let note = eval(&client, "document.getElementById('finish-note').textContent").await;
    assert!(
        note.as_str()
            .unwrap()
            .ends_with("what changed from the plan you rejected."),
        "{note}"
    );

    // The list says a finished plan awaits its review, and when the session began.
    client.goto(&format!("http://{addr}/#")).await.unwrap();
    until(&client, "document.querySelectorAll('#sessions li').length === 1").await;
    let item = eval(&client, "document.querySelector('#sessions li').textContent").await;
    let item = item.as_str().unwrap();
    assert!(
        item.starts_with("Make scrambled egg. (awaiting your review · started "),
        "{item}"
    );

    // A session id that is not there: said, the list shown, no old session under it.
    client
        .goto(&format!("http://{addr}/#no-such-session"))
        .await
        .unwrap();
    until(
        &client,
        "document.getElementById('status').textContent.includes('There is no session')",
    )
    .await;
    assert_eq!(
        eval(&client, "document.getElementById('session').hidden").await,
        true
    );
    assert_eq!(
        eval(&client, "document.getElementById('start').hidden").await,
        false
    );
    let status = eval(&client, "document.getElementById('status').textContent").await;
    assert!(
        status.as_str().unwrap().contains("\"no-such-session\""),
        "{status}"
    );
    server.shutdown().await;
}

/// The question budget is a field beside the command; a question shows the robot's
/// default; before the plan is final the robot's own choices are listed, and one answer
/// corrects them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_person_sets_the_budget_sees_the_defaults_and_corrects_the_robots_choices() {
    let dir = temp_dir("browser-glance");
    let steps = |time: &str| {
        format!(
            r#"{{"ACTION": "MOVE", "OBJECT": "kitchen", "ROBOT POSITION": "living room", "GRIPPER_L": null, "GRIPPER_R": null}},
            {{"ACTION": "COOK", "OBJECT": "egg", "ROBOT POSITION": "kitchen", "GRIPPER_L": null, "GRIPPER_R": null, "TIME": "{time}", "ASSUMED": "{time}"}}"#
        )
    };
    let reply = |time: &str, questions: &str| {
        format!(
            r#"{{"plan": [{}], "analysis": "The eggs.", "missing": [], "questions": [{questions}]}}"#,
            steps(time)
        )
    };
    let model = scripted(vec![
        reply(
            "5 minutes",
            r#"{"question": "Where are the eggs?", "importance": "critical", "reason": "to find them", "default": "I will look in the refrigerator."},
               {"question": "Which pan should I use?", "importance": "useful", "reason": "tool", "default": "I will use the frying pan."}"#,
        ),
        reply("5 minutes", ""),
        reply("3 minutes", ""),
    ]);
    let mut template = settings();
    template.confirm_defaults = true;
    template.budget.max_questions = Some(rap_core::DEFAULT_QUESTION_BUDGET);
    let server = start_with(model, &dir, "127.0.0.1:0", None, 4, template).await;
    let addr = server.addr;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;
    client.goto(&format!("http://{addr}/")).await.unwrap();
    until(&client, "document.getElementById('max-questions').value === '2'").await;
    let budget = client.find(Locator::Css("#max-questions")).await.unwrap();
    budget.clear().await.unwrap();
    budget.send_keys("1").await.unwrap();
    let command = client.find(Locator::Css("#command")).await.unwrap();
    command.send_keys("Make scrambled egg.\u{E007}").await.unwrap();
    until(&client, "document.querySelectorAll('#questions li').length === 1").await;
    let otherwise = eval(
        &client,
        "document.querySelector('#questions li .otherwise').textContent",
    )
    .await;
    assert_eq!(otherwise, "If you leave it: I will look in the refrigerator.");
    client
        .find(Locator::Css("#answer-r1q1"))
        .await
        .unwrap()
        .send_keys("In the fridge.\u{E007}")
        .await
        .unwrap();
    // The glance: the choices listed, one answer.
    until(
        &client,
        "document.querySelectorAll('#questions li.chosen ol.choices li').length === 1",
    )
    .await;
    let choice = eval(
        &client,
        "document.querySelector('#questions ol.choices li').textContent",
    )
    .await;
    // The question the robot's default settled is in the conversation, said so.
    let convo = eval(&client, "document.getElementById('conversation').textContent").await;
    assert!(
        convo
            .as_str()
            .unwrap()
            .contains("Not asked: Which pan should I use?(the model's default stands"),
        "{convo}"
    );
    assert_eq!(choice, "step 2 (COOK egg): 5 minutes");
    screenshot(&client, "glance").await;
    client
        .find(Locator::Css("#questions li.chosen input"))
        .await
        .unwrap()
        .send_keys("1: three minutes\u{E007}")
        .await
        .unwrap();
    until(&client, "!document.getElementById('final-box').hidden").await;
    let api = Api::new(addr, None);
    let id = api.get("/api/sessions").await.1[0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    let events: Vec<Value> = log_lines(&dir, &id)
        .into_iter()
        .map(|l| serde_json::from_str::<Value>(&l).unwrap())
        .collect();
    assert_eq!(events[0]["budget"]["max_questions"], 1, "the field's budget");
    let confirmed = events
        .iter()
        .find(|e| e["type"] == "confirmed")
        .expect("a glance");
    assert_eq!(confirmed["confirmation"]["corrected"], 1, "{confirmed}");
    let (_, v) = api.get(&format!("/api/sessions/{id}")).await;
    assert_eq!(v["state"], "finished", "{v}");
    assert!(
        v["outcome"]["final_plan"].to_string().contains("3 minutes"),
        "{v}"
    );
    // The review shows which values changed, not only which step: the time and what the
    // robot assumed.
    let changed = eval(
        &client,
        "[...document.querySelectorAll('#final-plan td.changed-cell')].map((c) => c.textContent).join(',')",
    )
    .await;
    assert_eq!(changed, "3 minutes,3 minutes");
    screenshot(&client, "review-changed-cells").await;
    server.shutdown().await;
}

/// An answer typed and not sent survives a reload, and shows in a second tab of the same
/// browser; once sent, the draft is gone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unsent_answer_survives_a_reload_and_shows_in_a_second_tab() {
    let dir = temp_dir("browser-draft");
    let replies = egg_replies();
    let model = scripted(vec![replies[0].clone(), replies[2].clone()]);
    let server = start(model, &dir, "127.0.0.1:0", None, 4).await;
    let addr = server.addr;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;
    plan_in_page(&client, addr, "Make scrambled egg.").await;
    until(&client, "document.getElementById('answer-r1q1') !== null").await;
    client
        .find(Locator::Css("#answer-r1q1"))
        .await
        .unwrap()
        .send_keys("Two eggs.")
        .await
        .unwrap();
    client.refresh().await.unwrap();
    until(&client, "document.getElementById('answer-r1q1') && document.getElementById('answer-r1q1').value === 'Two eggs.'").await;
    // A second tab of the same browser: the draft is there too.
    let first = client.window().await.unwrap();
    let second = client.new_window(true).await.unwrap();
    client.switch_to_window(second.handle).await.unwrap();
    let id = Api::new(addr, None).get("/api/sessions").await.1[0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    client.goto(&format!("http://{addr}/#{id}")).await.unwrap();
    until(&client, "document.getElementById('answer-r1q1') && document.getElementById('answer-r1q1').value === 'Two eggs.'").await;
    client.close_window().await.unwrap();
    client.switch_to_window(first).await.unwrap();
    // Stop asks first: said no, the session goes on waiting.
    client
        .find(Locator::Css("#stop"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    assert!(
        client
            .get_alert_text()
            .await
            .unwrap()
            .starts_with("Stop this session?")
    );
    client.dismiss_alert().await.unwrap();
    let (_, v) = Api::new(addr, None).get(&format!("/api/sessions/{id}")).await;
    assert_eq!(v["state"], "waiting", "{v}");
    // Sent: the draft is gone from the browser's storage.
    client
        .find(Locator::Css("#send-answers"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &client,
        &format!("localStorage.getItem('rap-draft:{id}:r1q1') === null"),
    )
    .await;
    server.shutdown().await;
}

/// The calibrated options' multiple choice offers a button for each choice; the one
/// clicked is sent as its words, not its letter, and the page says the question comes
/// before the first plan.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_multiple_choice_has_a_button_for_each_choice_and_sends_its_meaning() {
    let dir = temp_dir("browser-choice");
    let mut template = settings();
    template.scene = Some("a Coke, a Sprite, and an apple".into());
    let server = start_calibrated(&dir, template).await;
    let addr = server.addr;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;
    plan_in_page(&client, addr, "Bring me a soda.").await;
    until(
        &client,
        "document.querySelectorAll('#questions .options button').length === 2",
    )
    .await;
    let status = eval(&client, "document.getElementById('status').textContent").await;
    assert!(
        status.as_str().unwrap().starts_with("Before the first plan"),
        "{status}"
    );
    let buttons = client
        .find_all(Locator::Css("#questions .options button"))
        .await
        .unwrap();
    assert_eq!(buttons[1].text().await.unwrap(), "the Sprite: bring it to MASTER");
    screenshot(&client, "multiple-choice").await;
    buttons[1].click().await.unwrap();
    assert_eq!(
        eval(&client, "document.getElementById('answer-r0q1').value").await,
        "the Sprite: bring it to MASTER"
    );
    client
        .find(Locator::Css("#send-answers"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let api = Api::new(addr, None);
    let id = api.get("/api/sessions").await.1[0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    // The session waited before the answer too: wait for the answer in its log.
    let mut answered = None;
    for _ in 0..200 {
        answered = log_lines(&dir, &id)
            .into_iter()
            .map(|l| serde_json::from_str::<Value>(&l).unwrap())
            .find(|e| e["type"] == "answered");
        if answered.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let answered = answered.expect("the answer is logged");
    assert_eq!(answered["answers"][0]["answer"], "the Sprite: bring it to MASTER");
    server.shutdown().await;
}

/// A plan the safety rules refuse, twice: the page says the robot will not run it and
/// why, marks the steps refused, shows no empty first plan, and the list says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unsafe_plan_has_a_view_of_its_own() {
    let dir = temp_dir("browser-unsafe");
    let fork = r#"a) RAP
[{"ACTION":"MOVE","OBJECT":"kitchen","ROBOT POSITION":"living room","GRIPPER_L":null,"GRIPPER_R":null},
 {"ACTION":"PLACE","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"in the microwave"},
 {"ACTION":"HEAT","OBJECT":"plate with a fork","ROBOT POSITION":"kitchen","GRIPPER_L":null,"GRIPPER_R":null,"LOCATION":"microwave","TIME":"1 minute"}]
b) Analysis
none
c) Questions
none
"#;
    let model = Arc::new(Scripted::queue(&[fork, fork]));
    let server = start(model, &dir, "127.0.0.1:0", None, 4).await;
    let addr = server.addr;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;
    plan_in_page(&client, addr, "Heat up my dinner.").await;
    until(&client, "!document.getElementById('final-box').hidden").await;
    let title = eval(&client, "document.getElementById('final-title').textContent").await;
    assert_eq!(title, "The robot will not run this plan: it is unsafe");
    let why = eval(&client, "document.getElementById('still-open').textContent").await;
    assert!(
        why.as_str()
            .unwrap()
            .contains("metal in a running microwave sparks"),
        "{why}"
    );
    assert_eq!(
        eval(&client, "document.getElementById('first-figure').hidden").await,
        true
    );
    let marked = eval(
        &client,
        "[...document.querySelectorAll('#final-plan tr.unsafe td:first-child')].map((c) => c.textContent).join(',')",
    )
    .await;
    assert_eq!(marked, "2", "the refused step is marked");
    let status = eval(&client, "document.getElementById('status').textContent").await;
    assert_eq!(status, "The plan was refused as unsafe; nothing was run.");
    assert_eq!(
        eval(&client, "document.getElementById('review-form').hidden").await,
        true
    );
    screenshot(&client, "unsafe-view").await;
    client.goto(&format!("http://{addr}/#")).await.unwrap();
    until(&client, "document.querySelectorAll('#sessions li').length === 1").await;
    let item = eval(&client, "document.querySelector('#sessions li').textContent").await;
    assert!(item.as_str().unwrap().contains("(refused as unsafe"), "{item}");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_person_plans_in_a_virtualhome_task_and_sees_how_the_plan_ran() {
    let dir = temp_dir("browser-virtualhome");
    let (server, _) = start_simulated(&dir).await;
    let (client, _driver) = browser(&dir.join("chromium-profile")).await;
    client.goto(&format!("http://{}/", server.addr)).await.unwrap();
    // The server offers its tasks: a task alone is enough, its name is the command.
    until(&client, "!document.getElementById('task').hidden").await;
    client
        .find(Locator::Css("#task"))
        .await
        .unwrap()
        .send_keys("432_1")
        .await
        .unwrap();
    client
        .find(Locator::Css("#plan-button"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(&client, "!document.getElementById('review-form').hidden").await;
    assert_eq!(
        eval(&client, "document.getElementById('session-title').textContent").await,
        "Turn on light."
    );
    client
        .find(Locator::Css("#approve"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    // The run fails, the model repairs, and the repaired plan is reviewed again.
    until(&client, "!document.getElementById('review-form').hidden && document.getElementById('finish-note').textContent.includes('2 round')").await;
    client
        .find(Locator::Css("#approve"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &client,
        "document.getElementById('execution-note').textContent.includes('the goal is reached')",
    )
    .await;
    let note = eval(&client, "document.getElementById('execution-note').textContent").await;
    assert!(
        note.as_str().unwrap().contains("Ran in virtualhome 432_1")
            && note.as_str().unwrap().contains("run 2 time(s)"),
        "{note}"
    );
    client.close().await.unwrap();
    server.shutdown().await;
}
