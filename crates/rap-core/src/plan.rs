//! The Robot Action Plan (RAP): an ordered list of steps.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// The names of the five keys every step has, in the order the paper gives them.
pub const CORE_KEYS: [&str; 5] = ["ACTION", "OBJECT", "ROBOT POSITION", "GRIPPER_L", "GRIPPER_R"];

/// One step of a plan.
///
/// `GRIPPER_L`/`GRIPPER_R` are `null` when that hand is empty. Any further keys
/// (`TIME`, `LOCATION`, `CUT_SIZE`, ...) are ones the model added, in its order.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Step {
    /// The motion class, e.g. `MOVE`, `GRASP`, `OPEN`.
    #[serde(rename = "ACTION")]
    pub action: String,
    /// The target of the motion, `null` when the action has none.
    #[serde(rename = "OBJECT")]
    #[schemars(required)]
    pub object: Option<String>,
    /// Where the robot is while it does this step.
    #[serde(rename = "ROBOT POSITION")]
    #[schemars(required)]
    pub robot_position: Option<String>,
    /// What the left hand holds after the step, `null` when empty.
    #[serde(rename = "GRIPPER_L")]
    #[schemars(required)]
    pub gripper_l: Option<String>,
    /// What the right hand holds after the step, `null` when empty.
    #[serde(rename = "GRIPPER_R")]
    #[schemars(required)]
    pub gripper_r: Option<String>,
    /// Further keys the model added, in its order.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl Step {
    /// The value of a key by its RAP name, as display text (`None` for null or absent).
    pub fn get(&self, key: &str) -> Option<String> {
        match key {
            "ACTION" => Some(self.action.clone()),
            "OBJECT" => self.object.clone(),
            "ROBOT POSITION" => self.robot_position.clone(),
            "GRIPPER_L" => self.gripper_l.clone(),
            "GRIPPER_R" => self.gripper_r.clone(),
            other => self.extra.get(other).and_then(value_text),
        }
    }

    /// Sets a key by its RAP name; `None` makes a core key `null` and removes an extra
    /// key. A new extra key goes after the others. `ACTION` cannot be emptied.
    pub fn set(&mut self, key: &str, value: Option<String>) -> Result<(), String> {
        let value = value.map(|v| v.trim().to_string()).filter(|v| !v.is_empty());
        match key {
            "ACTION" => match value {
                Some(v) => self.action = v,
                None => return Err("ACTION cannot be empty".into()),
            },
            "OBJECT" => self.object = value,
            "ROBOT POSITION" => self.robot_position = value,
            "GRIPPER_L" => self.gripper_l = value,
            "GRIPPER_R" => self.gripper_r = value,
            "" => return Err("a key is missing before '='".into()),
            other => match value {
                Some(v) => {
                    self.extra.insert(other.to_string(), Value::String(v));
                }
                None => {
                    self.extra.shift_remove(other);
                }
            },
        }
        Ok(())
    }

    /// Every key of the step with its value as text (`None` for null), core keys first.
    pub fn pairs(&self) -> Vec<(String, Option<String>)> {
        CORE_KEYS
            .iter()
            .map(|k| k.to_string())
            .chain(self.extra.keys().cloned())
            .map(|k| {
                let v = self.get(&k);
                (k, v)
            })
            .collect()
    }
}

/// A whole plan: the steps in order. Serialises as a bare JSON array, as the paper's RAP.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(transparent)]
pub struct Plan {
    /// The steps, first to last.
    pub steps: Vec<Step>,
}

impl Plan {
    /// Every key used by any step: the five core keys, then extras in first-seen order.
    pub fn columns(&self) -> Vec<String> {
        let mut cols: Vec<String> = CORE_KEYS.iter().map(|k| k.to_string()).collect();
        for step in &self.steps {
            for key in step.extra.keys() {
                if !cols.iter().any(|c| c == key) {
                    cols.push(key.clone());
                }
            }
        }
        cols
    }

    /// The plan as compact JSON text, as a scorer matches it.
    pub fn to_json_text(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// A JSON value as display text: strings bare, null as `None`, anything else as JSON.
pub fn value_text(v: &Value) -> Option<String> {
    match v {
        Value::Null => None,
        Value::String(s) => Some(s.clone()),
        other => Some(other.to_string()),
    }
}

/// The JSON Schema of a plan, as `rap schema` prints it. `OBJECT`, `ROBOT POSITION` and
/// the grippers are required but may be `null` (an empty hand, an action without object),
/// as the prompts ask; schemars marks a required `Option` as a plain string, so the types
/// are set here.
pub fn plan_schema() -> Value {
    let schema = schemars::schema_for!(Plan);
    let mut v = serde_json::to_value(schema).unwrap_or(Value::Null);
    if let Some(props) = v
        .pointer_mut("/$defs/Step/properties")
        .and_then(Value::as_object_mut)
    {
        for key in &CORE_KEYS[1..] {
            if let Some(Value::Object(p)) = props.get_mut(*key) {
                p.insert("type".into(), serde_json::json!(["string", "null"]));
            }
        }
    }
    v
}

/// How a step of one plan relates to the other plan, for showing two plans side by side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mark {
    /// The same step is in both plans.
    Same,
    /// The step is matched in the other plan but some values differ.
    Changed,
    /// The step is only in the later plan.
    Added,
    /// The step is only in the earlier plan.
    Removed,
}

/// The result of comparing two plans step by step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlanDiff {
    /// One mark per step of the earlier plan.
    pub before: Vec<Mark>,
    /// One mark per step of the later plan.
    pub after: Vec<Mark>,
}

/// Compares two plans: steps are aligned by their `ACTION` and `OBJECT` (longest common
/// subsequence), then aligned steps whose other values differ are marked changed.
pub fn diff_plans(before: &Plan, after: &Plan) -> PlanDiff {
    let key = |s: &Step| {
        (
            s.action.to_lowercase(),
            s.object.clone().map(|o| o.to_lowercase()),
        )
    };
    let a: Vec<_> = before.steps.iter().map(key).collect();
    let b: Vec<_> = after.steps.iter().map(key).collect();
    // Classic LCS table; plans are tens of steps, so quadratic is fine.
    let mut lcs = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for i in (0..a.len()).rev() {
        for j in (0..b.len()).rev() {
            lcs[i][j] = if a[i] == b[j] {
                lcs[i + 1][j + 1] + 1
            } else {
                lcs[i + 1][j].max(lcs[i][j + 1])
            };
        }
    }
    let mut marks_a = vec![Mark::Removed; a.len()];
    let mut marks_b = vec![Mark::Added; b.len()];
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if a[i] == b[j] {
            let mark = if before.steps[i] == after.steps[j] {
                Mark::Same
            } else {
                Mark::Changed
            };
            marks_a[i] = mark;
            marks_b[j] = mark;
            i += 1;
            j += 1;
        } else if lcs[i + 1][j] >= lcs[i][j + 1] {
            i += 1;
        } else {
            j += 1;
        }
    }
    PlanDiff {
        before: marks_a,
        after: marks_b,
    }
}

/// Two plans as aligned rows for showing them side by side: matched steps share a row,
/// removed steps have only a left side, added ones only a right side.
pub fn align_plans(before: &Plan, after: &Plan) -> Vec<(Option<usize>, Option<usize>, Mark)> {
    let diff = diff_plans(before, after);
    let (mut i, mut j) = (0, 0);
    let mut rows = Vec::new();
    while i < diff.before.len() || j < diff.after.len() {
        if i < diff.before.len() && diff.before[i] == Mark::Removed {
            rows.push((Some(i), None, Mark::Removed));
            i += 1;
        } else if j < diff.after.len() && (diff.after[j] == Mark::Added || i >= diff.before.len()) {
            rows.push((None, Some(j), Mark::Added));
            j += 1;
        } else if j < diff.after.len() {
            rows.push((Some(i), Some(j), diff.after[j]));
            i += 1;
            j += 1;
        } else {
            rows.push((Some(i), None, Mark::Removed));
            i += 1;
        }
    }
    rows
}

/// For each step of `after`, the keys whose values differ from the step it is aligned
/// with in `before` (none for a step that is the same or added): what a reader should
/// see changed in a changed step.
pub fn changed_keys(before: &Plan, after: &Plan) -> Vec<Vec<String>> {
    let fields = |s: &Step| match serde_json::to_value(s) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    };
    let mut out = vec![Vec::new(); after.steps.len()];
    for (b, a, mark) in align_plans(before, after) {
        let (Some(b), Some(a), Mark::Changed) = (b, a, mark) else {
            continue;
        };
        let (old, new) = (fields(&before.steps[b]), fields(&after.steps[a]));
        let mut keys: Vec<String> = new
            .iter()
            .filter(|(k, v)| old.get(*k) != Some(v))
            .map(|(k, _)| k.clone())
            .collect();
        keys.extend(old.keys().filter(|k| !new.contains_key(*k)).cloned());
        out[a] = keys;
    }
    out
}

/// A step in one line: `ACTION object @ position [L: x] [R: y] KEY=value ...`.
pub fn step_line(step: &Step) -> String {
    let mut s = step.action.clone();
    if let Some(o) = &step.object {
        s.push(' ');
        s.push_str(o);
    }
    if let Some(p) = &step.robot_position {
        s.push_str(" @ ");
        s.push_str(p);
    }
    if let Some(l) = &step.gripper_l {
        s.push_str(&format!(" [L: {l}]"));
    }
    if let Some(r) = &step.gripper_r {
        s.push_str(&format!(" [R: {r}]"));
    }
    for (k, v) in &step.extra {
        if let Some(t) = value_text(v) {
            s.push_str(&format!(" {k}={t}"));
        }
    }
    s
}
