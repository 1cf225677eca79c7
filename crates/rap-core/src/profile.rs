//! The robot profile: what the robot can do and where things start, for the prompt's
//! Prerequisites part.

use serde::{Deserialize, Serialize};

/// A robot and its initial state, read from TOML.
///
/// ```toml
/// name = "two-arm helper"
/// capabilities = ["The robot has two robotic arms.", "..."]
/// initial_state = ["The robot is currently in the living room.", "..."]
/// ```
///
/// A file that names no robot (no `name`, no `capabilities`) is the paper's robot with
/// the file's other settings: `[safety]` alone is a profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotProfile {
    /// A short name, shown in session logs.
    #[serde(default)]
    pub name: String,
    /// What the robot is and can do, one sentence each.
    #[serde(default)]
    pub capabilities: Vec<String>,
    /// Where the robot, the person and things are when the command is given.
    #[serde(default)]
    pub initial_state: Vec<String>,
    /// Action names and containers for the world check, added to its defaults
    /// (`[vocabulary]` with `actions = { SAUTE = "cook" }`, `containers = ["bread bin"]`,
    /// and `closed = true` when the robot can do only those actions).
    #[serde(default)]
    pub vocabulary: crate::check::Vocabulary,
    /// What the robot is, in a few words, for people ("the paper's two-armed robot");
    /// the page and the terminal show it, else the name.
    #[serde(default)]
    pub description: Option<String>,
    /// Whether the robot can search the home for a thing by itself (it has a map and a
    /// camera): a question that only such a search answers (where a thing the scene lists
    /// is) is left to the robot unless `--ask all`.
    #[serde(default)]
    pub can_search: bool,
    /// The safety rules' settings (`[safety]`: `attended`, `household`, `off`, `level`,
    /// `[[safety.attribute]]`); `crate::safety` lists the rules.
    #[serde(default)]
    pub safety: crate::safety::SafetyConfig,
    /// Most questions a session asks the person, for this robot's users
    /// (`max_questions = 3`); absent: [`crate::DEFAULT_QUESTION_BUDGET`]. The command
    /// line's `--max-questions` overrides it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_questions: Option<u32>,
}

/// A profile file that could not be read as a profile.
#[derive(Debug, thiserror::Error)]
#[error("the robot profile is not valid: {0}")]
pub struct ProfileError(String);

impl RobotProfile {
    /// The paper's robot: two 7-DoF arms, a camera, a mapped home, in the living room with
    /// MASTER.
    pub fn paper() -> Self {
        let s = |x: &str| x.to_string();
        RobotProfile {
            name: s("paper"),
            capabilities: vec![
                s("The robot has two arms, a left one and a right one."),
                s("Each arm has seven degrees of freedom."),
                s("The robot can grasp and release objects with either hand whenever it needs to."),
                s("The robot has a camera and can see what objects look like."),
                s("The robot has a map of the whole home made in advance."),
            ],
            initial_state: vec![
                s("The robot is in the living room."),
                s("The person who gives the commands, called MASTER, sits on a chair in the living room."),
            ],
            vocabulary: crate::check::Vocabulary::default(),
            description: Some(s("the paper's two-armed robot")),
            can_search: true,
            safety: Default::default(),
            max_questions: None,
        }
    }

    /// What the robot is, for people: its description, else its name.
    pub fn title(&self) -> &str {
        self.description.as_deref().unwrap_or(&self.name)
    }

    /// Reads a profile from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ProfileError> {
        let mut profile: RobotProfile =
            toml::from_str(text).map_err(|e| ProfileError(e.message().to_string()))?;
        if profile.name.trim().is_empty() && profile.capabilities.is_empty() {
            let paper = RobotProfile::paper();
            // It parsed as a profile above, so it parses as a table: read once.
            let table = text.parse::<toml::Table>().unwrap_or_default();
            let said = |key: &str| table.contains_key(key);
            profile.name = paper.name;
            profile.capabilities = paper.capabilities;
            if !said("initial_state") {
                profile.initial_state = paper.initial_state;
            }
            if !said("description") {
                profile.description = paper.description;
            }
            if !said("can_search") {
                profile.can_search = paper.can_search;
            }
        }
        if profile.capabilities.is_empty() {
            return Err(ProfileError("it lists no capabilities".into()));
        }
        if profile.name.trim().is_empty() {
            return Err(ProfileError("it has no name".into()));
        }
        profile.check_rule_ids()?;
        Ok(profile)
    }

    /// Every rule id the profile names is a rule: a misspelt id in `off` or `level`
    /// would switch nothing off, without a word.
    fn check_rule_ids(&self) -> Result<(), ProfileError> {
        let own: Vec<&str> = self.safety.rule.iter().map(|r| r.id.as_str()).collect();
        let safety: Vec<&str> = crate::safety::rules()
            .iter()
            .map(|r| r.id.as_str())
            .chain(own.iter().copied())
            .collect();
        let named = self.safety.off.iter().chain(self.safety.level.keys());
        if let Some(id) = named.into_iter().find(|id| !safety.contains(&id.as_str())) {
            return Err(ProfileError(format!(
                "[safety] names no rule {id:?} (the rules: {})",
                safety.join(", ")
            )));
        }
        let check: Vec<&str> = crate::check::Rule::ALL.iter().map(|r| r.as_str()).collect();
        if let Some(id) = self
            .vocabulary
            .off
            .iter()
            .find(|id| !check.contains(&id.as_str()))
        {
            return Err(ProfileError(format!(
                "[vocabulary] off names no world check rule {id:?} (the rules: {})",
                check.join(", ")
            )));
        }
        Ok(())
    }

    /// The numbered Prerequisites list, with the scene text last when there is one.
    pub fn prerequisites(&self, scene: Option<&str>) -> String {
        let mut lines: Vec<String> = self
            .capabilities
            .iter()
            .chain(&self.initial_state)
            .cloned()
            .collect();
        if self.vocabulary.closed {
            lines.push(format!(
                "The robot can do only these actions (ACTION values): {}.",
                self.vocabulary.action_names().join(", ")
            ));
        }
        if let Some(scene) = scene.map(str::trim).filter(|s| !s.is_empty()) {
            lines.push(format!("What the robot knows is there: {scene}"));
        }
        lines
            .iter()
            .enumerate()
            .map(|(i, l)| format!("{}. {l}", i + 1))
            .collect::<Vec<_>>()
            .join("\n")
    }
}
