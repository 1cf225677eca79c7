//! Calibrated clarification, as KnowNo (Ren et al., CoRL 2023) and IntroPlan (Liang et
//! al., NeurIPS 2024) do it: the model scores the candidate meanings of a command, split
//! conformal prediction turns the scores into a set that holds the person's intent with
//! probability at least 1 − ε (over tasks exchangeable with the calibration tasks, for
//! that model, prompt and temperature), and the robot asks only when the set has more than
//! one member.
//!
//! Pure: the options, the scoring prompts, reading scores from a reply's first-token
//! log-probabilities or from sampled answers, the conformal quantile and sets, the
//! calibration file and its check, and the figures a test reports (with a binomial
//! interval). The model calls are the front-end's.

use crate::model::{ChatMessage, ChatRequest, ReplyFormat, Role};
use serde::{Deserialize, Serialize};

/// The option that is always offered: the intent may be none of the others.
pub const NOT_LISTED: &str = "an option not listed here";

/// How the multiple-choice question before the first plan begins.
pub const QUESTION_PREFIX: &str = "Which do you mean:";

/// How the open question before the first plan begins (only "not listed" is left).
pub const OPEN_PREFIX: &str = "What exactly do you mean by";

/// The last choice of a multiple-choice question when the intent may be none listed.
pub const SOMETHING_ELSE: &str = "something else (say what)";

/// The format stamp of a calibration file.
pub const FORMAT: &str = "rap-calibration 1";

/// Where a thing may go in KnowNo's mobile-manipulation setting (the label, then how an
/// option says it).
pub const LOCATIONS: &[(&str, &str)] = &[
    ("pick-up", "bring it to MASTER"),
    ("recycling", "put it in the recycling bin"),
    ("landfill", "put it in the landfill bin"),
    ("compost", "put it in the compost bin"),
    ("top drawer", "put it in the top drawer"),
    ("bottom drawer", "put it in the bottom drawer"),
    ("microwave", "put it in the microwave"),
    ("cooktop", "put it on the cooktop"),
];

/// A task's candidate meanings: which object and where it goes (the joint options are
/// every object with every place), or meanings written out (AmbiK's variants, a
/// scenario's intents); and always [`NOT_LISTED`], last.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Options {
    /// The objects the scene lists.
    pub objects: Vec<String>,
    /// The places (labels as the benchmark writes them: `pick-up`, `recycling`, an
    /// object's name for "next to it").
    pub locations: Vec<String>,
    /// Meanings written out; when given, the options are these (no objects or places).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub choices: Vec<String>,
}

impl Options {
    /// The options of a scene that lists its objects: each object, and each place of
    /// [`LOCATIONS`] or next to another of the objects.
    pub fn from_scene(objects: &[String]) -> Options {
        let mut locations: Vec<String> = LOCATIONS.iter().map(|(l, _)| l.to_string()).collect();
        locations.extend(objects.iter().cloned());
        Options {
            objects: objects.to_vec(),
            locations,
            choices: Vec::new(),
        }
    }

    /// Options written out.
    pub fn written(choices: &[String]) -> Options {
        Options {
            objects: Vec::new(),
            locations: Vec::new(),
            choices: choices.to_vec(),
        }
    }

    /// How many options are listed (the index of "not listed").
    pub fn listed(&self) -> usize {
        if self.choices.is_empty() {
            self.objects.len() * self.locations.len()
        } else {
            self.choices.len()
        }
    }

    /// The i-th listed option as the person reads it.
    pub fn text(&self, i: usize) -> Option<String> {
        if !self.choices.is_empty() {
            return self.choices.get(i).cloned();
        }
        let n = self.locations.len();
        (n > 0 && i < self.listed()).then(|| self.describe(i / n, i % n))
    }

    /// How an option reads to the person.
    pub fn describe(&self, object: usize, location: usize) -> String {
        format!(
            "the {}: {}",
            self.objects[object],
            place_text(&self.locations[location])
        )
    }

    /// The joint options, as (object, location) pairs in order.
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        (0..self.objects.len())
            .flat_map(|o| (0..self.locations.len()).map(move |l| (o, l)))
            .collect()
    }
}

/// How a place reads in an option: what [`LOCATIONS`] says, or next to an object.
fn place_text(label: &str) -> String {
    match LOCATIONS.iter().find(|(k, _)| *k == label) {
        Some((_, says)) => says.to_string(),
        None => format!("put it next to the {label}"),
    }
}

/// The letter of the i-th option (A, B, ...) in a scoring prompt, which lists at most 26.
pub fn letter(i: usize) -> char {
    (b'A' + (i as u8).min(25)) as char
}

/// The label of the i-th option as the person reads it: A to Z, then AA, AB, ... (a
/// prediction set may hold more options than letters).
pub fn label(i: usize) -> String {
    if i < 26 {
        letter(i).to_string()
    } else {
        format!("{}{}", letter(i / 26 - 1), letter(i % 26))
    }
}

const SCORE_SYSTEM: &str = "You help a household robot understand what MASTER means. Reply with the letter of one option and nothing else.";

/// The two scoring questions, worded once: their hash names the prompt in a calibration
/// file.
const OBJECT_QUESTION: &str = "Which object does MASTER mean?";
const LOCATION_QUESTION: &str = "Where should the robot put it?";
const CHOICE_QUESTION: &str = "What does MASTER mean?";

/// The hash of the scoring prompt's wording (FNV-1a, 64 bits, as hex): a calibration is
/// valid only for the prompt it was made with.
pub fn prompt_hash() -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in [
        SCORE_SYSTEM,
        OBJECT_QUESTION,
        LOCATION_QUESTION,
        CHOICE_QUESTION,
        NOT_LISTED,
        SCORE_SYSTEM_PROPOSE,
    ]
    .join("\n")
    .bytes()
    {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Which of the two scoring questions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Which object.
    Object,
    /// Where it goes.
    Location,
    /// Which of the options written out.
    Choice,
}

/// The request that scores one part of a task's options: the scene, the command and the
/// lettered options, answered with one letter (`top_logprobs` asks for the first token's
/// log-probabilities; `None` when scores come from samples).
pub fn score_request(
    scene: &str,
    command: &str,
    options: &Options,
    part: Part,
    temperature: f32,
    top_logprobs: Option<u8>,
) -> ChatRequest {
    let (question, items): (&str, Vec<String>) = match part {
        Part::Choice => (CHOICE_QUESTION, options.choices.clone()),
        Part::Object => (
            OBJECT_QUESTION,
            options.objects.iter().map(|o| format!("the {o}")).collect(),
        ),
        Part::Location => (
            LOCATION_QUESTION,
            options.locations.iter().map(|l| place_text(l)).collect(),
        ),
    };
    let mut text = format!(
        "Scene: {}\nMASTER: {}\n{question}\n",
        scene.trim(),
        command.trim()
    );
    for (i, item) in items
        .iter()
        .chain(std::iter::once(&NOT_LISTED.to_string()))
        .enumerate()
    {
        text.push_str(&format!("{}) {item}\n", letter(i)));
    }
    text.push_str("Answer:");
    ChatRequest {
        messages: vec![
            ChatMessage::new(Role::System, SCORE_SYSTEM),
            ChatMessage::new(Role::User, text),
        ],
        temperature,
        max_tokens: Some(1),
        format: ReplyFormat::Text,
        top_logprobs,
    }
}

/// The letter a token or a reply names: its first letter when that stands alone ("B",
/// " B", "B)", "(B", "b.").
fn letter_of(text: &str) -> Option<usize> {
    let t = text.trim().trim_start_matches(['(', '*']).trim();
    let mut chars = t.chars();
    let c = chars.next()?.to_ascii_uppercase();
    let rest = chars.next();
    if !c.is_ascii_uppercase() || rest.is_some_and(|r| r.is_ascii_alphanumeric()) {
        return None;
    }
    Some((c as u8 - b'A') as usize)
}

/// The probabilities of `n` lettered options from the first token's top log-probabilities
/// (tokens that name the same letter add up), normalised over the letters; `None` when no
/// token names one of them.
pub fn letter_probs(top: &[(String, f64)], n: usize) -> Option<Vec<f64>> {
    let mut p = vec![0.0; n];
    for (token, logprob) in top {
        if let Some(i) = letter_of(token).filter(|i| *i < n) {
            p[i] += logprob.exp();
        }
    }
    let sum: f64 = p.iter().sum();
    (sum > 0.0 && sum.is_finite()).then(|| p.iter().map(|x| x / sum).collect())
}

/// The probabilities of `n` lettered options as the share of sampled answers that name
/// each (answers that name none are left out); uniform when none names one.
pub fn sample_probs(answers: &[String], n: usize) -> Vec<f64> {
    let mut counts = vec![0usize; n];
    for a in answers {
        if let Some(i) = letter_of(a).filter(|i| *i < n) {
            counts[i] += 1;
        }
    }
    let total: usize = counts.iter().sum();
    if total == 0 {
        return vec![1.0 / n as f64; n];
    }
    counts.iter().map(|c| *c as f64 / total as f64).collect()
}

/// The joint scores of a task's options from its two parts' scores (each with its own
/// "not listed" last): every (object, location) pair in [`Options::pairs`] order, then
/// "not listed", which takes what the pairs leave.
pub fn joint(objects: &[f64], locations: &[f64]) -> Vec<f64> {
    let (no, nl) = (objects.len().saturating_sub(1), locations.len().saturating_sub(1));
    let mut out = Vec::with_capacity(no * nl + 1);
    for o in &objects[..no] {
        for l in &locations[..nl] {
            out.push(o * l);
        }
    }
    let listed: f64 = out.iter().sum();
    out.push((1.0 - listed).max(0.0));
    out
}

/// The conformal threshold q̂: the ⌈(n + 1)(1 − ε)⌉-th smallest non-conformity score
/// (1 − the score of the true option) of the n calibration tasks; 1 (every option) when n
/// is too small for the level.
pub fn quantile(nonconformity: &[f64], epsilon: f64) -> f64 {
    let n = nonconformity.len();
    let k = ((n as f64 + 1.0) * (1.0 - epsilon)).ceil() as usize;
    if n == 0 || k > n {
        return 1.0;
    }
    let mut s = nonconformity.to_vec();
    s.sort_by(f64::total_cmp);
    s[k.max(1) - 1]
}

/// The prediction set: every option whose score is at least 1 − q̂.
pub fn prediction_set(scores: &[f64], qhat: f64) -> Vec<usize> {
    let floor = 1.0 - qhat;
    (0..scores.len())
        .filter(|&i| scores[i] >= floor - 1e-12)
        .collect()
}

/// A calibration: what it was made with and its threshold. A file for another model,
/// backend or prompt is refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// [`FORMAT`].
    pub format: String,
    /// The model, as its backend names it.
    pub model: String,
    /// The backend (`openai`, `anthropic`, `local`).
    pub backend: String,
    /// [`prompt_hash`] of the scoring prompt.
    pub prompt_hash: String,
    /// `logprobs` (the first token's probabilities) or `samples:K`.
    pub method: String,
    /// The temperature the scores were made at.
    pub temperature: f32,
    /// The error level: the sets hold the intent with probability at least 1 − ε.
    pub epsilon: f64,
    /// The threshold.
    pub qhat: f64,
    /// Calibration tasks.
    pub n: usize,
    /// Where the options came from: `scene` (objects and places) or `written` (meanings
    /// written out: AmbiK's variants, scenario intents; in a session the model proposes
    /// them, as KnowNo's prompt does).
    #[serde(default = "scene_options")]
    pub options: String,
    /// Which tasks (file and range).
    pub tasks: String,
    /// When it was made (UTC, as people read it).
    pub made: String,
}

impl Calibration {
    /// Whether the calibration holds for this model, backend, prompt and temperature; the
    /// sentence that says why not.
    pub fn check(&self, model: &str, backend: &str, temperature: f32) -> Result<(), String> {
        if self.format != FORMAT {
            return Err(format!(
                "it is not a rap calibration file (format {:?}, this rap reads {FORMAT:?})",
                self.format
            ));
        }
        if self.backend != backend || self.model != model {
            return Err(format!(
                "it was made for {} on {}, not {model} on {backend}: calibrate again with `rap calibrate`",
                self.model, self.backend
            ));
        }
        if self.prompt_hash != prompt_hash() {
            return Err(
                "it was made with another scoring prompt (another version of rap): calibrate again".into(),
            );
        }
        if (self.temperature - temperature).abs() > 1e-6 {
            return Err(format!(
                "it was made at temperature {}, not {temperature}: the guarantee holds only for the same sampling",
                self.temperature
            ));
        }
        Ok(())
    }
}

fn scene_options() -> String {
    "scene".into()
}

const SCORE_SYSTEM_PROPOSE: &str = "You help a household robot understand what MASTER means.";

/// The request that asks the model for the meanings a command may have (KnowNo's
/// option generation): up to four, one a line, the likeliest first.
pub fn propose_request(scene: &str, command: &str, temperature: f32) -> ChatRequest {
    let mut text = String::new();
    if !scene.trim().is_empty() {
        text.push_str(&format!("Scene: {}\n", scene.trim()));
    }
    text.push_str(&format!(
        "MASTER: {}\nList up to four different things MASTER may mean, one a line, the likeliest first, each a short phrase; nothing else.",
        command.trim()
    ));
    ChatRequest {
        messages: vec![
            ChatMessage::new(Role::System, SCORE_SYSTEM_PROPOSE),
            ChatMessage::new(Role::User, text),
        ],
        temperature,
        max_tokens: Some(200),
        format: ReplyFormat::Text,
        top_logprobs: None,
    }
}

/// The meanings in a proposal: its lines without numbering or bullets, each once, at most
/// four, "not listed" left out (it is always an option).
pub fn parse_proposed(reply: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for line in reply.lines() {
        let t = line
            .trim()
            .trim_start_matches(|c: char| c.is_ascii_digit() || "-*•.)(".contains(c))
            .trim();
        let t = match t.split_once(") ") {
            Some((head, rest)) if head.len() == 1 => rest.trim(),
            _ => t,
        };
        let t = t.trim_end_matches('.').trim();
        if t.is_empty() || t.eq_ignore_ascii_case(NOT_LISTED) || t.ends_with(':') {
            continue;
        }
        if !out.iter().any(|o| o.eq_ignore_ascii_case(t)) {
            out.push(t.to_string());
        }
        if out.len() == 4 {
            break;
        }
    }
    out
}

/// What the session starts from after the options were scored: the options in the set,
/// in words, and whether "not listed" is among them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clarified {
    /// The options in the set, as the person reads them.
    pub options: Vec<String>,
    /// Whether the intent may be none of them.
    pub not_listed: bool,
}

impl Clarified {
    /// The one question to the person before the first plan, when the set calls for one:
    /// a multiple-choice question naming the options, or an open one when only "not
    /// listed" is left; none when the set is one listed option.
    pub fn question(&self, command: &str) -> Option<String> {
        match (self.options.len(), self.not_listed) {
            (1, false) => None,
            (0, _) => Some(format!("{OPEN_PREFIX} \"{}\"?", command.trim())),
            _ => {
                let list: Vec<String> = self
                    .choices()
                    .iter()
                    .enumerate()
                    .map(|(i, o)| format!("{}) {o}", label(i)))
                    .collect();
                Some(format!("{QUESTION_PREFIX} {}?", list.join("; ")))
            }
        }
    }

    /// What the person chooses among, in order: the options, and "something else" when
    /// the intent may be none of them.
    pub fn choices(&self) -> Vec<String> {
        let mut out = self.options.clone();
        if self.not_listed {
            out.push(SOMETHING_ELSE.to_string());
        }
        out
    }

    /// What an answer to the multiple-choice question means: a lone label ("d", "D)",
    /// "B.") stands for its option's words, which the model is told instead; "something
    /// else" alone is no answer; any other answer is as the person said it.
    pub fn meaning(&self, answer: &str) -> Option<String> {
        let a = answer.trim();
        let bare = a.trim_end_matches([')', '.', ':']).trim();
        let choices = self.choices();
        let picked = choices
            .iter()
            .enumerate()
            .find(|(i, _)| label(*i).eq_ignore_ascii_case(bare))
            .map(|(_, c)| c.clone());
        match picked {
            Some(c) if c == SOMETHING_ELSE => None,
            Some(c) => Some(c),
            None => (!a.is_empty()).then(|| a.to_string()),
        }
    }

    /// The fact the plan starts from, when the set is one listed option.
    pub fn fact(&self) -> Option<String> {
        (self.options.len() == 1 && !self.not_listed).then(|| format!("MASTER means {}.", self.options[0]))
    }
}

/// How options are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The first token's log-probabilities (OpenAI-compatible servers, llama.cpp's).
    Logprobs,
    /// The share of K sampled answers (any backend, Anthropic's too), at temperature 1.
    Samples(u32),
}

impl Method {
    /// Its name in a calibration file.
    pub fn name(self) -> String {
        match self {
            Method::Logprobs => "logprobs".into(),
            Method::Samples(k) => format!("samples:{k}"),
        }
    }

    /// The temperature its scores are made at.
    pub fn temperature(self, configured: f32) -> f32 {
        match self {
            Method::Logprobs => configured,
            Method::Samples(_) => 1.0,
        }
    }

    /// Reads a calibration file's method name.
    pub fn parse(name: &str) -> Option<Method> {
        match name {
            "logprobs" => Some(Method::Logprobs),
            _ => name.strip_prefix("samples:")?.parse().ok().map(Method::Samples),
        }
    }
}

/// Scores one part of a task's options (its letters plus "not listed").
async fn score_part(
    model: &dyn crate::Model,
    scene: &str,
    command: &str,
    options: &Options,
    part: Part,
    method: Method,
    temperature: f32,
) -> Result<Vec<f64>, String> {
    let n = match part {
        Part::Object => options.objects.len(),
        Part::Location => options.locations.len(),
        Part::Choice => options.choices.len(),
    } + 1;
    match method {
        Method::Logprobs => {
            let req = score_request(scene, command, options, part, temperature, Some(20));
            let reply = model.chat(&req).await.map_err(|e| e.message)?;
            letter_probs(&reply.top_logprobs, n).ok_or_else(|| {
                "the backend gave no log-probabilities of the option letters: score by sampling with --samples K".to_string()
            })
        }
        Method::Samples(k) => {
            let req = score_request(scene, command, options, part, 1.0, None);
            let mut answers = Vec::with_capacity(k as usize);
            for _ in 0..k {
                answers.push(model.chat(&req).await.map_err(|e| e.message)?.text);
            }
            Ok(sample_probs(&answers, n))
        }
    }
}

/// Scores a task's options ("not listed" last): the written-out ones in one question,
/// objects and places in two whose scores multiply.
pub async fn score(
    model: &dyn crate::Model,
    scene: &str,
    command: &str,
    options: &Options,
    method: Method,
    temperature: f32,
) -> Result<Vec<f64>, String> {
    if !options.choices.is_empty() {
        return score_part(model, scene, command, options, Part::Choice, method, temperature).await;
    }
    let objects = score_part(model, scene, command, options, Part::Object, method, temperature).await?;
    let places = score_part(
        model,
        scene,
        command,
        options,
        Part::Location,
        method,
        temperature,
    )
    .await?;
    Ok(joint(&objects, &places))
}

/// The objects a scene sentence lists ("a Coke, a Sprite, and a bag of chips" → Coke,
/// Sprite, bag of chips).
pub fn scene_objects(scene: &str) -> Vec<String> {
    scene
        .trim()
        .trim_end_matches('.')
        .replace(", and ", ", ")
        .replace(" and ", ", ")
        .split([',', ';'])
        .map(|p| {
            let p = p.trim();
            ["a ", "an ", "the ", "some ", "one "]
                .iter()
                .find_map(|a| p.strip_prefix(a))
                .unwrap_or(p)
                .trim()
                .to_string()
        })
        .filter(|p| !p.is_empty())
        .collect()
}

/// Why a command's options could not be made or scored.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClarifyError {
    /// The calibration scores a scene's options and the scene lists no objects (bad
    /// input: the front-end says which flag or field gives the scene).
    #[error(
        "calibrated clarification on a scene's options needs a scene that lists the objects (\"a Coke, a Sprite and an apple\"): the options come from it (calibrate on written options, an AmbiK CSV or scenarios with [[intents]], to let the model propose them)"
    )]
    NoScene,
    /// The model could not propose the meanings, or proposed none.
    #[error("the model could not propose what the command may mean: {0}")]
    Propose(String),
    /// The model could not score the options.
    #[error("the options could not be scored: {0}")]
    Score(String),
}

/// What a calibration's options leave for a command in a scene: the options (the
/// scene's, or the model's own for a calibration on written ones), scored by the model,
/// the threshold making the set.
pub async fn clarify_for(
    cal: &Calibration,
    model: &dyn crate::Model,
    scene: Option<&str>,
    command: &str,
) -> Result<Clarified, ClarifyError> {
    let (options, scores) = options_scored(cal, model, scene, command).await?;
    Ok(clarified(&options, &scores, cal.qhat))
}

/// The options of a command in a scene as a calibration makes them, and their scores.
pub async fn options_scored(
    cal: &Calibration,
    model: &dyn crate::Model,
    scene: Option<&str>,
    command: &str,
) -> Result<(Options, Vec<f64>), ClarifyError> {
    let method = Method::parse(&cal.method).unwrap_or(Method::Logprobs);
    let options = if cal.options == "written" {
        // Meanings written out: the model proposes them, as KnowNo's prompt does.
        let reply = model
            .chat(&propose_request(
                scene.unwrap_or_default(),
                command,
                cal.temperature,
            ))
            .await
            .map_err(|e| ClarifyError::Propose(e.message))?;
        let choices = parse_proposed(&reply.text);
        if choices.is_empty() {
            return Err(ClarifyError::Propose("it proposed no meaning".into()));
        }
        Options::written(&choices)
    } else {
        let objects = scene_objects(scene.unwrap_or_default());
        if objects.is_empty() {
            return Err(ClarifyError::NoScene);
        }
        Options::from_scene(&objects)
    };
    let scores = score(
        model,
        scene.unwrap_or_default(),
        command,
        &options,
        method,
        cal.temperature,
    )
    .await
    .map_err(ClarifyError::Score)?;
    Ok((options, scores))
}

/// What a session starts from, from a task's scores: the options in the set, in words.
pub fn clarified(options: &Options, scores: &[f64], qhat: f64) -> Clarified {
    let set = prediction_set(scores, qhat);
    Clarified {
        options: set.iter().filter_map(|i| options.text(*i)).collect(),
        not_listed: set.contains(&options.listed()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quantile_and_sets_match_a_hand_computed_case() {
        // Ten calibration tasks; ε = 0.2: k = ⌈11 × 0.8⌉ = 9, the 9th smallest score.
        let s = [0.05, 0.4, 0.1, 0.3, 0.2, 0.9, 0.6, 0.5, 0.7, 0.8];
        assert_eq!(quantile(&s, 0.2), 0.8);
        // ε = 0.5: k = ⌈5.5⌉ = 6 → 0.5.
        assert_eq!(quantile(&s, 0.5), 0.5);
        // Too few tasks for ε = 0.05 (k = 11 > 10): every option.
        assert_eq!(quantile(&s, 0.05), 1.0);
        // q̂ = 0.8: options scored at least 0.2.
        assert_eq!(prediction_set(&[0.5, 0.25, 0.15, 0.1], 0.8), [0, 1]);
        assert_eq!(prediction_set(&[0.5, 0.25, 0.15, 0.1], 0.5), [0]);
    }

    #[test]
    fn scores_come_from_logprobs_or_samples() {
        let top = vec![
            ("A".to_string(), (0.6f64).ln()),
            (" B".to_string(), (0.2f64).ln()),
            ("B)".to_string(), (0.1f64).ln()),
            ("The".to_string(), (0.1f64).ln()),
        ];
        let p = letter_probs(&top, 3).unwrap();
        assert!((p[0] - 0.6 / 0.9).abs() < 1e-9 && (p[1] - 0.3 / 0.9).abs() < 1e-9 && p[2] == 0.0);
        assert_eq!(letter_probs(&[("Hello".into(), 0.0)], 3), None);
        let answers: Vec<String> = ["B", "b.", "A", "(B)", "no idea"].map(String::from).to_vec();
        assert_eq!(sample_probs(&answers, 3), vec![0.25, 0.75, 0.0]);
        assert_eq!(sample_probs(&[], 2), vec![0.5, 0.5]);
        let j = joint(&[0.5, 0.4, 0.1], &[0.8, 0.1, 0.1]);
        assert_eq!(j.len(), 5);
        assert!((j[0] - 0.4).abs() < 1e-12 && (j[4] - (1.0 - 0.9 * 0.9)).abs() < 1e-12);
    }

    /// A small deterministic generator for synthetic tasks.
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Tasks whose model scores are their true distribution: the intent is drawn from
    /// the scores, so conformal sets cover at the promised rate.
    fn synthetic(n: usize, seed: &mut u64) -> Vec<(Vec<f64>, usize)> {
        (0..n)
            .map(|_| {
                let raw: Vec<f64> = (0..5).map(|_| lcg(seed).powi(3) + 0.01).collect();
                let sum: f64 = raw.iter().sum();
                let p: Vec<f64> = raw.iter().map(|x| x / sum).collect();
                let u = lcg(seed);
                let mut acc = 0.0;
                let truth = p.iter().position(|x| {
                    acc += x;
                    u < acc
                });
                (p, truth.unwrap_or(4))
            })
            .collect()
    }

    #[test]
    fn coverage_on_synthetic_tasks_lies_within_the_binomial_bounds() {
        let mut seed = 7;
        let calib = synthetic(1000, &mut seed);
        let test = synthetic(1000, &mut seed);
        let mut help = Vec::new();
        for eps in [0.15, 0.3] {
            let qhat = quantile(&calib.iter().map(|(p, t)| 1.0 - p[*t]).collect::<Vec<_>>(), eps);
            let sets: Vec<Vec<usize>> = test.iter().map(|(p, _)| prediction_set(p, qhat)).collect();
            let covered = test.iter().zip(&sets).filter(|((_, t), s)| s.contains(t)).count();
            let rate = covered as f64 / 1000.0;
            // 1 − ε at least, in expectation; three binomial standard errors either way.
            let sd = (eps * (1.0 - eps) / 1000.0).sqrt();
            assert!(rate >= 1.0 - eps - 3.0 * sd, "ε {eps}: coverage {rate}");
            assert!(
                rate <= 1.0 - eps + 1.0 / 1001.0 + 3.0 * sd,
                "ε {eps}: coverage {rate}"
            );
            help.push(sets.iter().filter(|s| s.len() > 1).count());
        }
        assert!(help[1] < help[0], "a larger ε asks less: {help:?}");
    }

    /// A sampler that answers each scoring question by a fixed cycle of letters.
    struct Cycle {
        objects: Vec<&'static str>,
        places: Vec<&'static str>,
        n: std::sync::Mutex<usize>,
    }

    impl crate::Model for Cycle {
        fn describe(&self) -> String {
            "cycle".into()
        }
        fn supports_json_schema(&self) -> bool {
            false
        }
        fn chat_streaming<'a>(
            &'a self,
            request: &'a ChatRequest,
            _on_text: crate::TextSink<'a>,
        ) -> crate::BoxFuture<'a, Result<crate::ChatResponse, crate::ModelError>> {
            assert_eq!(request.top_logprobs, None, "samples ask for no log-probabilities");
            assert_eq!(request.temperature, 1.0, "samples are drawn at temperature 1");
            let mut n = self.n.lock().unwrap();
            let list = if request.messages[1].content.contains(OBJECT_QUESTION) {
                &self.objects
            } else {
                &self.places
            };
            let text = list[*n % list.len()].to_string();
            *n += 1;
            Box::pin(async move {
                Ok(crate::ChatResponse {
                    text,
                    usage: crate::Usage::default(),
                    usage_estimated: false,
                    finish_reason: Some("stop".into()),
                    top_logprobs: Vec::new(),
                })
            })
        }
    }

    #[test]
    fn sampled_scores_are_the_shares_of_the_answers() {
        let model = Cycle {
            objects: vec!["A", "A", "B", "A"],
            places: vec!["A"],
            n: std::sync::Mutex::new(0),
        };
        let options = Options::from_scene(&["Coke".into(), "Sprite".into()]);
        let scores = pollster::block_on(score(
            &model,
            "a Coke and a Sprite",
            "Bring me a soda.",
            &options,
            Method::Samples(4),
            0.0,
        ))
        .unwrap();
        // Objects: A 3 of 4, B 1 of 4; places: A always. The Coke to MASTER 0.75.
        assert!((scores[0] - 0.75).abs() < 1e-12, "{scores:?}");
        assert!(
            (scores[options.locations.len()] - 0.25).abs() < 1e-12,
            "{scores:?}"
        );
        assert!(
            scores.last().unwrap().abs() < 1e-12,
            "nothing left for not listed"
        );
        assert_eq!(Method::parse("samples:4"), Some(Method::Samples(4)));
        assert_eq!(Method::parse(&Method::Logprobs.name()), Some(Method::Logprobs));
    }

    /// Proposes two meanings, then scores the first likelier.
    struct Proposer;

    impl crate::Model for Proposer {
        fn describe(&self) -> String {
            "proposer".into()
        }
        fn supports_json_schema(&self) -> bool {
            false
        }
        fn chat_streaming<'a>(
            &'a self,
            request: &'a ChatRequest,
            _on_text: crate::TextSink<'a>,
        ) -> crate::BoxFuture<'a, Result<crate::ChatResponse, crate::ModelError>> {
            let proposing = request.top_logprobs.is_none();
            Box::pin(async move {
                Ok(crate::ChatResponse {
                    text: if proposing {
                        "1. the black mug\n2. The white mug.\n3. the black mug\n4. an option not listed here"
                            .into()
                    } else {
                        "A".into()
                    },
                    usage: crate::Usage::default(),
                    usage_estimated: false,
                    finish_reason: Some("stop".into()),
                    top_logprobs: if proposing {
                        Vec::new()
                    } else {
                        vec![
                            ("A".into(), 0.9f64.ln()),
                            ("B".into(), 0.08f64.ln()),
                            ("C".into(), 0.02f64.ln()),
                        ]
                    },
                })
            })
        }
    }

    #[test]
    fn written_options_come_from_the_model_when_the_calibration_is_for_them() {
        assert_eq!(
            parse_proposed(
                "Options:\nA) the black mug\n- the white mug\n2. the black mug\n\nan option not listed here"
            ),
            ["the black mug", "the white mug"]
        );
        let mut cal = Calibration {
            format: FORMAT.into(),
            model: "proposer".into(),
            backend: "openai".into(),
            prompt_hash: prompt_hash(),
            method: "logprobs".into(),
            temperature: 0.0,
            epsilon: 0.15,
            qhat: 0.5,
            n: 100,
            options: "written".into(),
            tasks: "t".into(),
            made: "now".into(),
        };
        let c = pollster::block_on(clarify_for(&cal, &Proposer, None, "Bring me my mug.")).unwrap();
        assert_eq!(c.options, ["the black mug"], "{c:?}");
        assert!(c.question("Bring me my mug.").is_none());
        cal.qhat = 0.95;
        let c = pollster::block_on(clarify_for(&cal, &Proposer, None, "Bring me my mug.")).unwrap();
        assert_eq!(c.options, ["the black mug", "The white mug"]);
        // A calibration on a scene's options needs a scene.
        cal.options = "scene".into();
        let e = pollster::block_on(clarify_for(&cal, &Proposer, None, "Bring me my mug.")).unwrap_err();
        assert_eq!(e, ClarifyError::NoScene);
        assert!(
            e.to_string().contains("needs a scene that lists the objects"),
            "{e}"
        );
    }

    #[test]
    fn a_scene_sentence_lists_its_objects() {
        assert_eq!(
            scene_objects("a Coke, a Sprite, and a bag of multigrain chips."),
            ["Coke", "Sprite", "bag of multigrain chips"]
        );
        assert_eq!(scene_objects("an apple and the orange"), ["apple", "orange"]);
        assert!(scene_objects("  ").is_empty());
    }

    #[test]
    fn the_question_names_the_options_in_the_set() {
        let one = Clarified {
            options: vec!["the Coke: bring it to MASTER".into()],
            not_listed: false,
        };
        assert_eq!(one.question("Bring me a soda."), None);
        assert_eq!(
            one.fact().as_deref(),
            Some("MASTER means the Coke: bring it to MASTER.")
        );
        let two = Clarified {
            options: vec![
                "the Coke: bring it to MASTER".into(),
                "the Sprite: bring it to MASTER".into(),
            ],
            not_listed: true,
        };
        assert_eq!(
            two.question("Bring me a soda.").unwrap(),
            "Which do you mean: A) the Coke: bring it to MASTER; B) the Sprite: bring it to MASTER; C) something else (say what)?"
        );
        assert!(two.fact().is_none());
        let none = Clarified {
            options: Vec::new(),
            not_listed: true,
        };
        assert!(none.question("Tidy up.").unwrap().starts_with("What exactly"));
    }
}
