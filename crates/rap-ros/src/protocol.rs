//! The part of rosbridge's v2 protocol rap speaks, as pure functions: JSON `op` messages
//! to advertise, subscribe to and publish `std_msgs/msg/String` topics, and the
//! messages that come back.

use serde_json::{Value, json};

/// The message type of every topic rap uses: the text is JSON where it carries data.
pub const STRING_TYPE: &str = "std_msgs/msg/String";

/// `advertise`: this client will publish on `topic`.
pub fn advertise(topic: &str) -> String {
    json!({"op": "advertise", "topic": topic, "type": STRING_TYPE}).to_string()
}

/// `subscribe`: send this client what is published on `topic`.
pub fn subscribe(topic: &str) -> String {
    json!({"op": "subscribe", "topic": topic, "type": STRING_TYPE}).to_string()
}

/// `publish`: a `std_msgs/msg/String` with `data` on `topic`.
pub fn publish(topic: &str, data: &str) -> String {
    json!({"op": "publish", "topic": topic, "msg": {"data": data}}).to_string()
}

/// `unadvertise`: this client is done publishing on `topic`.
pub fn unadvertise(topic: &str) -> String {
    json!({"op": "unadvertise", "topic": topic}).to_string()
}

/// What a message from rosbridge says, when it is a String published on a topic:
/// `(topic, data)`. Leniently: `msg` may be the text itself, and anything else
/// (status messages, other ops, garbage) is `None`.
pub fn incoming(text: &str) -> Option<(String, String)> {
    let v: Value = serde_json::from_str(text).ok()?;
    if v.get("op")?.as_str()? != "publish" {
        return None;
    }
    let topic = v.get("topic")?.as_str()?.to_string();
    let data = match v.get("msg")? {
        Value::Object(m) => m.get("data")?.as_str()?.to_string(),
        Value::String(s) => s.clone(),
        _ => return None,
    };
    Some((topic, data))
}

/// An answer as the person's side sends it on the answer topic: `{"question_id": "r1q2",
/// "answer": "..."}` (null or "" leaves it to the robot), `{"answers": [...]}` of those,
/// or plain text, which answers the first question still open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AnswerMsg {
    /// Answers by question id.
    ById(Vec<(String, Option<String>)>),
    /// Plain text for the next open question.
    Next(Option<String>),
}

/// Reads an answer message.
pub fn answer_msg(data: &str) -> AnswerMsg {
    let one = |v: &Value| -> Option<(String, Option<String>)> {
        let id = v.get("question_id")?.as_str()?.to_string();
        let answer = v
            .get("answer")
            .and_then(Value::as_str)
            .map(str::trim)
            .filter(|a| !a.is_empty())
            .map(str::to_string);
        Some((id, answer))
    };
    match serde_json::from_str::<Value>(data) {
        Ok(v @ Value::Object(_)) => {
            if let Some(items) = v.get("answers").and_then(Value::as_array) {
                return AnswerMsg::ById(items.iter().filter_map(one).collect());
            }
            match one(&v) {
                Some(a) => AnswerMsg::ById(vec![a]),
                None => AnswerMsg::Next(None),
            }
        }
        _ => {
            let t = data.trim();
            AnswerMsg::Next((!t.is_empty()).then(|| t.to_string()))
        }
    }
}

/// A review as it comes on the review topic: `{"decision": "approve"}`,
/// `{"decision": "reject", "reason": "..."}`, or the plain words `approve` / `reject
/// REASON`.
pub fn review_msg(data: &str) -> Result<rap_core::Review, String> {
    let (decision, reason) = match serde_json::from_str::<Value>(data) {
        Ok(Value::Object(m)) => (
            m.get("decision")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_string(),
            m.get("reason")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_string(),
        ),
        _ => {
            let t = data.trim();
            let (w, rest) = t.split_once(char::is_whitespace).unwrap_or((t, ""));
            (w.trim_end_matches(':').to_string(), rest.trim().to_string())
        }
    };
    match decision.to_lowercase().as_str() {
        "approve" | "approved" | "yes" => Ok(rap_core::Review::Approve),
        "reject" | "rejected" | "no" if !reason.trim().is_empty() => Ok(rap_core::Review::Reject { reason }),
        "reject" | "rejected" | "no" => Err("a rejection needs a reason".into()),
        other => Err(format!(
            "unknown decision {other:?}: send approve or reject with a reason"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_rosbridge_v2() {
        let p: Value = serde_json::from_str(&publish("/rap/plan", "[1]")).unwrap();
        assert_eq!(
            p,
            json!({"op": "publish", "topic": "/rap/plan", "msg": {"data": "[1]"}})
        );
        let a: Value = serde_json::from_str(&advertise("/rap/plan")).unwrap();
        assert_eq!(a["type"], "std_msgs/msg/String");
        assert_eq!(
            incoming(r#"{"op":"publish","topic":"/rap/command","msg":{"data":"Make tea."}}"#),
            Some(("/rap/command".into(), "Make tea.".into()))
        );
        assert_eq!(incoming(r#"{"op":"status","level":"error","msg":"x"}"#), None);
        assert_eq!(incoming("not json"), None);
        assert_eq!(
            incoming(r#"{"op":"publish","topic":"/t","msg":{"data":5}}"#),
            None
        );
    }

    #[test]
    fn answers_and_reviews_read_leniently() {
        assert_eq!(
            answer_msg(r#"{"question_id":"r1q2","answer":" two "}"#),
            AnswerMsg::ById(vec![("r1q2".into(), Some("two".into()))])
        );
        assert_eq!(
            answer_msg(
                r#"{"answers":[{"question_id":"r1q1","answer":null},{"question_id":"r1q2","answer":"x"}]}"#
            ),
            AnswerMsg::ById(vec![("r1q1".into(), None), ("r1q2".into(), Some("x".into()))])
        );
        assert_eq!(
            answer_msg("In the fridge."),
            AnswerMsg::Next(Some("In the fridge.".into()))
        );
        assert_eq!(answer_msg("  "), AnswerMsg::Next(None));
        assert_eq!(review_msg("approve"), Ok(rap_core::Review::Approve));
        assert_eq!(
            review_msg("reject: use the small pan"),
            Ok(rap_core::Review::Reject {
                reason: "use the small pan".into()
            })
        );
        assert!(review_msg(r#"{"decision":"reject"}"#).is_err());
        assert!(review_msg("launch").is_err());
    }
}
