//! The JSON Schema of the structured reply, with the bounds a constrained model needs.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// Size limits for the structured reply's JSON Schema. Constrained decoding needs them:
/// without `maxItems` and `maxLength` a small model never closes a list or a string. The
/// default is for servers: bounds real plans never reach (a capable model's run to 75
/// steps and 300-character notes) and any step key the model adds, as the paper's RAP
/// allows; the embedded model sets tight ones of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplyBounds {
    /// Most steps in the plan.
    pub max_steps: u32,
    /// Most questions.
    pub max_questions: u32,
    /// Longest string value.
    pub max_len: u32,
    /// Whether a step may hold keys beyond the listed ones (text or null): on for
    /// servers, off for a grammar that must stay small.
    #[serde(default)]
    pub open_steps: bool,
}

impl Default for ReplyBounds {
    fn default() -> Self {
        ReplyBounds {
            max_steps: 200,
            max_questions: 20,
            max_len: 2000,
            open_steps: true,
        }
    }
}

/// The reply schema with ACTION held to these names (a robot that can do only its
/// listed actions): a constrained model, even a small one, then writes only actions the
/// robot has. No names: the schema as it is.
pub fn with_actions(mut schema: Value, actions: &[String]) -> Value {
    if !actions.is_empty()
        && let Some(action) = schema.pointer_mut("/properties/plan/items/properties/ACTION")
    {
        *action = serde_json::json!({"enum": actions});
    }
    schema
}

/// The ACTION names a reply schema holds plans to, when it holds them to some (what
/// [`with_actions`] put there).
pub fn schema_actions(schema: &Value) -> Vec<String> {
    schema
        .pointer("/properties/plan/items/properties/ACTION/enum")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect())
        .unwrap_or_default()
}

/// Step keys the structured reply may add beyond the five, each optional text.
pub const EXTRA_STEP_KEYS: [&str; 5] = ["TIME", "LOCATION", "AMOUNT", "NOTE", "ASSUMED"];

/// More step keys a server's schema lists (strict schema modes, which close every
/// object, keep at least these), as real plans use them.
pub const MORE_STEP_KEYS: [&str; 8] = [
    "CUT_SIZE",
    "SIZE",
    "CONTENT",
    "DURATION",
    "UNTIL",
    "TEMPERATURE",
    "HEAT",
    "TOOL",
];

/// The JSON Schema of the structured reply `{plan, analysis, missing, questions}`. Every
/// object is closed (`additionalProperties: false`), as strict schema modes require, but
/// a step when `open_steps` lets it hold keys of the model's own.
pub fn reply_schema(b: ReplyBounds) -> Value {
    let text = || serde_json::json!({"type": "string", "maxLength": b.max_len});
    let nullable = || serde_json::json!({"type": ["string", "null"], "maxLength": b.max_len});
    let mut step_props = Map::new();
    step_props.insert(
        "ACTION".into(),
        serde_json::json!({"type": "string", "maxLength": 40}),
    );
    for k in ["OBJECT", "ROBOT POSITION", "GRIPPER_L", "GRIPPER_R"] {
        step_props.insert(k.into(), nullable());
    }
    for k in EXTRA_STEP_KEYS {
        step_props.insert(k.into(), text());
    }
    if b.open_steps {
        for k in MORE_STEP_KEYS {
            step_props.insert(k.into(), text());
        }
    }
    let more_keys = if b.open_steps {
        nullable()
    } else {
        Value::Bool(false)
    };
    serde_json::json!({
        "type": "object",
        "properties": {
            "plan": {
                "type": "array",
                "minItems": 1,
                "maxItems": b.max_steps,
                "items": {
                    "type": "object",
                    "properties": step_props,
                    "required": crate::plan::CORE_KEYS,
                    "additionalProperties": more_keys
                }
            },
            "analysis": text(),
            "missing": {"type": "array", "maxItems": b.max_questions, "items": text()},
            "questions": {
                "type": "array",
                "maxItems": b.max_questions,
                "items": {
                    "type": "object",
                    "properties": {
                        "question": text(),
                        "importance": {"type": "string", "enum": ["critical", "useful", "optional"]},
                        "reason": text(),
                        "default": text()
                    },
                    "required": ["question", "importance", "reason", "default"],
                    "additionalProperties": false
                }
            }
        },
        "required": ["plan", "analysis", "missing", "questions"],
        "additionalProperties": false
    })
}
