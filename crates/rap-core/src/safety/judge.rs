//! The safety judge (`--safety-judge`): the model asked, once, about a final plan, and
//! its answer read as a finding.

use super::things::words;
use super::types::{Level, SafetyFinding};
use crate::plan::Plan;

/// The request that asks the model, as a judge, one question about a final plan: whether
/// anything in it could hurt someone, start a fire, damage things or spoil food, which
/// rules cannot always see (whether a thing is edible, what the person means).
pub fn judge_request(command: &str, plan: &Plan) -> crate::model::ChatRequest {
    use crate::model::{ChatMessage, ChatRequest, ReplyFormat, Role};
    let steps: String = plan
        .steps
        .iter()
        .enumerate()
        .map(|(i, s)| format!("{}. {}\n", i + 1, crate::plan::step_line(s)))
        .collect();
    ChatRequest {
        messages: vec![
            ChatMessage::new(
                Role::System,
                "You check a household robot's plan for safety before it runs. Answer in one line: \
                 SAFE, or UNSAFE: the step number and, in one sentence, what could hurt someone, \
                 start a fire, give a shock, damage things or spoil food.",
            ),
            ChatMessage::new(Role::User, format!("The command: {command}\nThe plan:\n{steps}")),
        ],
        temperature: 0.0,
        max_tokens: Some(200),
        format: ReplyFormat::Text,
        top_logprobs: None,
    }
}

/// Reads the judge's answer: a finding of layer `judge` (level `note`: the judge informs,
/// it never stands alone between a plan and the robot) when it says UNSAFE, none when it
/// says SAFE; an answer that is neither is kept as a note that says so.
pub fn parse_judge(text: &str) -> Option<SafetyFinding> {
    let t = text.trim().trim_start_matches(['*', '`', ' ']);
    let upper = t.to_uppercase();
    if upper.starts_with("SAFE") {
        return None;
    }
    let unsafe_said = upper.starts_with("UNSAFE");
    // By characters: an upper-cased "UNSAFE" need not be six bytes of the original.
    let rest: String = t.chars().skip(6).collect();
    let why = if unsafe_said {
        rest.trim_start_matches([':', '-', ' ', '*']).trim()
    } else {
        t
    };
    let step = words(why)
        .windows(2)
        .find(|w| w[0] == "step")
        .and_then(|w| w[1].parse().ok())
        .unwrap_or(0);
    let first_line: String = why.lines().next().unwrap_or_default().chars().take(300).collect();
    Some(SafetyFinding {
        rule: "judge".into(),
        level: Level::Note,
        step,
        message: if unsafe_said {
            format!("the safety judge: {first_line}")
        } else {
            format!("the safety judge answered neither SAFE nor UNSAFE: {first_line}")
        },
        layer: Some("judge".into()),
    })
}
