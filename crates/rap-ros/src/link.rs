//! The WebSocket to rosbridge: one task that connects, advertises and subscribes, sends
//! what it is given in order and passes on what is published to it. When rosbridge
//! goes away it reconnects with backoff, advertises and subscribes again, and sends
//! what could not be sent: nothing given to it is lost.

use crate::protocol;
use backon::{BackoffBuilder, ExponentialBuilder};
use futures_util::{SinkExt, StreamExt};
use std::collections::VecDeque;
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio_tungstenite::tungstenite::Message;

/// A running link: publish through its [`LinkSender`], read what comes from
/// `incoming`. Dropping it (its guard) ends the task.
pub struct Link {
    /// Where to publish.
    pub sender: LinkSender,
    /// What is published on the subscribed topics: `(topic, data)`.
    pub incoming: mpsc::UnboundedReceiver<(String, String)>,
    /// How many times the link has connected (1 after the first connection).
    pub connections: watch::Receiver<u32>,
    /// Ends the link's task when dropped.
    pub guard: TaskGuard,
}

/// Publishes through a link; cheap to clone, never waits for the network.
#[derive(Debug, Clone)]
pub struct LinkSender(mpsc::UnboundedSender<String>);

impl LinkSender {
    /// Publishes `data` on `topic` (queued until connected).
    pub fn publish(&self, topic: &str, data: &str) {
        let _ = self.0.send(protocol::publish(topic, data));
    }
}

/// Aborts a task when dropped.
#[derive(Debug)]
pub struct TaskGuard(tokio::task::JoinHandle<()>);

impl Drop for TaskGuard {
    fn drop(&mut self) {
        self.0.abort();
    }
}

impl Link {
    /// Starts the link to `url`: it advertises `publishes` and subscribes to
    /// `subscribes` on each connection.
    pub fn spawn(url: &str, publishes: Vec<String>, subscribes: Vec<String>) -> Link {
        let (out, out_rx) = mpsc::unbounded_channel();
        let (in_tx, incoming) = mpsc::unbounded_channel();
        let (count_tx, connections) = watch::channel(0);
        let task = tokio::spawn(run(
            url.to_string(),
            publishes,
            subscribes,
            out_rx,
            in_tx,
            count_tx,
        ));
        Link {
            sender: LinkSender(out),
            incoming,
            connections,
            guard: TaskGuard(task),
        }
    }
}

/// How long to wait between tries: from 200 ms, doubling, at most 5 s, for ever.
fn backoff() -> impl Iterator<Item = Duration> {
    ExponentialBuilder::default()
        .with_min_delay(Duration::from_millis(200))
        .with_max_delay(Duration::from_secs(5))
        .with_jitter()
        .without_max_times()
        .build()
}

async fn run(
    url: String,
    publishes: Vec<String>,
    subscribes: Vec<String>,
    mut out: mpsc::UnboundedReceiver<String>,
    incoming: mpsc::UnboundedSender<(String, String)>,
    connections: watch::Sender<u32>,
) {
    let mut pending: VecDeque<String> = VecDeque::new();
    let mut delays = backoff();
    loop {
        let Ok((mut ws, _)) = tokio_tungstenite::connect_async(url.as_str()).await else {
            tokio::time::sleep(delays.next().unwrap_or(Duration::from_secs(5))).await;
            continue;
        };
        delays = backoff();
        connections.send_modify(|n| *n += 1);
        let hello = publishes
            .iter()
            .map(|t| protocol::advertise(t))
            .chain(subscribes.iter().map(|t| protocol::subscribe(t)));
        let mut greeted = true;
        for m in hello {
            if ws.send(Message::text(m)).await.is_err() {
                greeted = false;
                break;
            }
        }
        // Sends and receives until the connection breaks.
        if greeted {
            loop {
                // What could not be sent before goes first.
                if let Some(m) = pending.pop_front() {
                    if ws.send(Message::text(m.clone())).await.is_err() {
                        pending.push_front(m);
                        break;
                    }
                    continue;
                }
                tokio::select! {
                    m = out.recv() => match m {
                        Some(m) => pending.push_back(m),
                        // The link was dropped: say goodbye.
                        None => {
                            let _ = ws.close(None).await;
                            return;
                        }
                    },
                    m = ws.next() => match m {
                        Some(Ok(Message::Text(t))) => {
                            if let Some(msg) = protocol::incoming(&t) {
                                let _ = incoming.send(msg);
                            }
                        }
                        Some(Ok(Message::Ping(p))) => {
                            let _ = ws.send(Message::Pong(p)).await;
                        }
                        Some(Ok(_)) => {}
                        Some(Err(_)) | None => break,
                    },
                }
            }
        }
        tokio::time::sleep(delays.next().unwrap_or(Duration::from_secs(5))).await;
    }
}

/// Publishes messages once, for `rap plan --publish`: connects (three tries within
/// about 10 s), advertises the topics, publishes, unadvertises and closes.
pub async fn publish_once(url: &str, messages: &[(String, String)]) -> Result<(), String> {
    let mut last = String::new();
    let mut ws = None;
    for delay in [0, 500, 2000] {
        tokio::time::sleep(Duration::from_millis(delay)).await;
        match tokio::time::timeout(Duration::from_secs(3), tokio_tungstenite::connect_async(url)).await {
            Ok(Ok((s, _))) => {
                ws = Some(s);
                break;
            }
            Ok(Err(e)) => last = e.to_string(),
            Err(_) => last = "no answer within 3 s".into(),
        }
    }
    let mut ws = ws.ok_or_else(|| format!("rosbridge at {url} cannot be reached ({last})"))?;
    let mut topics: Vec<&str> = messages.iter().map(|(t, _)| t.as_str()).collect();
    topics.dedup();
    let frames = topics
        .iter()
        .map(|t| protocol::advertise(t))
        .chain(messages.iter().map(|(t, d)| protocol::publish(t, d)))
        .chain(topics.iter().map(|t| protocol::unadvertise(t)));
    for f in frames {
        ws.send(Message::text(f))
            .await
            .map_err(|e| format!("rosbridge at {url} closed the connection: {e}"))?;
    }
    let _ = ws.close(None).await;
    Ok(())
}
