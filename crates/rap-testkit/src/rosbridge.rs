//! A rosbridge on 127.0.0.1 that speaks the v2 protocol: it records every op, publishes
//! to the client as rosbridge does for topics it subscribed to, and can drop the
//! connection as a crash does.

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;

/// A rosbridge on 127.0.0.1: records `(connection, op)`, sends to the current
/// connection, and can drop it.
#[derive(Clone)]
pub struct FakeRosbridge {
    /// Its address (`ws://127.0.0.1:PORT`).
    pub url: String,
    /// Every op received: the connection (counted from 1) and the message.
    pub seen: Arc<Mutex<Vec<(usize, Value)>>>,
    current: Arc<Mutex<Option<mpsc::UnboundedSender<Option<String>>>>>,
}

impl FakeRosbridge {
    /// Starts one on a free port.
    pub async fn start() -> FakeRosbridge {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let fake = FakeRosbridge {
            url: format!("ws://{}", listener.local_addr().unwrap()),
            seen: Arc::default(),
            current: Arc::default(),
        };
        let f = fake.clone();
        tokio::spawn(async move {
            let mut n = 0;
            while let Ok((tcp, _)) = listener.accept().await {
                n += 1;
                let Ok(ws) = tokio_tungstenite::accept_async(tcp).await else {
                    continue;
                };
                let (mut sink, mut stream) = ws.split();
                let (tx, mut rx) = mpsc::unbounded_channel::<Option<String>>();
                *f.current.lock().unwrap() = Some(tx);
                let seen = f.seen.clone();
                let conn = n;
                tokio::spawn(async move {
                    loop {
                        tokio::select! {
                            m = stream.next() => match m {
                                Some(Ok(Message::Text(t))) => {
                                    seen.lock().unwrap().push((conn, serde_json::from_str(&t).unwrap()));
                                }
                                Some(Ok(_)) => {}
                                _ => return,
                            },
                            out = rx.recv() => match out {
                                Some(Some(text)) => { let _ = sink.send(Message::text(text)).await; }
                                // Dropped without a close handshake, as a crash does.
                                _ => return,
                            },
                        }
                    }
                });
            }
        });
        fake
    }

    /// Publishes to the client, as rosbridge does for a topic it subscribed to.
    pub fn publish(&self, topic: &str, data: &str) {
        let subscribed = self
            .seen
            .lock()
            .unwrap()
            .iter()
            .any(|(_, v)| v["op"] == "subscribe" && v["topic"] == topic);
        assert!(subscribed, "the client subscribed to {topic}");
        let msg = json!({"op": "publish", "topic": topic, "msg": {"data": data}}).to_string();
        let tx = self.current.lock().unwrap().clone().unwrap();
        tx.send(Some(msg)).unwrap();
    }

    /// Drops the current connection without a close handshake, as a crash does.
    pub fn drop_connection(&self) {
        if let Some(tx) = self.current.lock().unwrap().take() {
            let _ = tx.send(None);
        }
    }

    /// What was published on a topic so far, as data.
    pub fn published(&self, topic: &str) -> Vec<String> {
        self.seen
            .lock()
            .unwrap()
            .iter()
            .filter(|(_, v)| v["op"] == "publish" && v["topic"] == topic)
            .map(|(_, v)| v["msg"]["data"].as_str().unwrap().to_string())
            .collect()
    }

    /// The ops of one connection, as (op, topic).
    /// Every op received, on any connection, in order.
    pub fn all_ops(&self) -> Vec<Value> {
        self.seen.lock().unwrap().iter().map(|(_, v)| v.clone()).collect()
    }

    /// The ops of one connection, as (op, topic).
    pub fn ops(&self, conn: usize) -> Vec<(String, String)> {
        self.seen
            .lock()
            .unwrap()
            .iter()
            .filter(|(c, _)| *c == conn)
            .map(|(_, v)| {
                (
                    v["op"].as_str().unwrap().to_string(),
                    v["topic"].as_str().unwrap_or("").to_string(),
                )
            })
            .collect()
    }

    /// Waits until `cond` holds (10 s at most), then panics naming `what`.
    pub async fn until(&self, what: &str, cond: impl Fn(&FakeRosbridge) -> bool) {
        for _ in 0..400 {
            if cond(self) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        panic!("never: {what}; seen {:?}", self.seen.lock().unwrap());
    }
}
