//! Choosing and configuring the model: `--backend openai|anthropic|local` and its settings,
//! shared by every command that talks to a model.

use crate::Fail;
use clap::{Args, ValueEnum};
use rap_backends::http::{RetryPolicy, Secret};
use rap_backends::{AnthropicBackend, AnthropicConfig, OpenAiBackend, OpenAiConfig};
use rap_core::Model;
use rap_local::{LocalBackend, LocalConfig};
use std::path::PathBuf;
use std::time::Duration;

/// Which kind of model to talk to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendKind {
    /// An OpenAI-compatible server (OpenAI, Azure, Ollama, vLLM, llama.cpp server, LM Studio).
    Openai,
    /// Anthropic's Messages API.
    Anthropic,
    /// A GGUF model run in this process; no server, no network.
    Local,
}

/// Settings for the model.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// Which backend; default: a configured base URL or API key wins, else the embedded model.
    #[arg(long, env = "RAP_BACKEND", value_enum)]
    pub backend: Option<BackendKind>,
    /// The API root of the server. Repeat it (or separate URLs by commas in
    /// RAP_BASE_URL) for several servers of one model: each request goes to the least
    /// busy, and moves on when one does not answer.
    #[arg(long, env = "RAP_BASE_URL", value_name = "URL", value_delimiter = ',')]
    pub base_url: Vec<String>,
    /// The model name; default: the server's first model (OpenAI: gpt-4o; Anthropic:
    /// claude-sonnet-4-5).
    #[arg(long, env = "RAP_MODEL")]
    pub model: Option<String>,
    /// The environment variable holding the API key (default OPENAI_API_KEY, or
    /// ANTHROPIC_API_KEY for Anthropic).
    #[arg(long, value_name = "VAR")]
    pub api_key_env: Option<String>,
    /// Sampling temperature.
    #[arg(long, default_value_t = 0.0)]
    pub temperature: f32,
    /// Most tokens per reply.
    #[arg(long)]
    pub max_tokens: Option<u32>,
    /// Ask for whole replies instead of streamed ones.
    #[arg(long)]
    pub no_stream: bool,
    /// Seconds to wait for a connection or for the next bytes of a reply.
    #[arg(long, default_value_t = 120)]
    pub timeout: u64,
    /// Retries on 429, 5xx and dropped connections.
    #[arg(long, default_value_t = 3)]
    pub retries: u32,
    /// A GGUF model file for the embedded backend (default: the bundled SmolLM2-135M).
    #[arg(long, env = "RAP_GGUF", value_name = "PATH")]
    pub gguf: Option<PathBuf>,
    /// CPU threads for the embedded model (default: all cores).
    #[arg(long)]
    pub threads: Option<u32>,
    /// Context size in tokens for the embedded model.
    #[arg(long, default_value_t = 8192)]
    pub ctx_size: u32,
    /// The embedded model keeps what it has read between requests and decodes only what
    /// is new (the next round's prompt starts with this one's), and keeps each system
    /// prompt's state in ~/.cache/rap/prompt-state for the next process; off decodes
    /// every prompt whole, for comparison.
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub prompt_cache: String,
    /// llama.cpp's flash attention for the embedded model: off writes replies faster on
    /// CPUs once the context is long (1.5 × at 2,560 tokens here); on needs less memory
    /// for long contexts and large models. Replies differ slightly between the two.
    #[arg(long, default_value = "off", value_parser = ["on", "off"])]
    pub flash_attn: String,
}

/// The limits of a session and its world check, shared by `rap plan` and `rap run`.
#[derive(Debug, Clone, Args)]
pub struct BudgetArgs {
    /// Most plans the model may make per session.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_rounds: u32,
    /// Most questions the person is asked in all per session; the model is told, and
    /// settles the rest itself, marked ASSUMED. `none`: no limit (the paper's way). The
    /// default is the profile's `max_questions`, else 2.
    #[arg(long, value_name = "N|none", value_parser = parse_question_limit)]
    pub max_questions: Option<QuestionLimit>,
    /// How often to send a reply back to the model (no usable plan, cut off, no analysis,
    /// or steps the world check finds cannot work).
    #[arg(long, default_value_t = 2)]
    pub max_repairs: u32,
    /// The world check on every plan: steps that cannot work go back to the model, and
    /// facts the plan leaves unstated are told to the model, which asks or assumes them.
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub check: String,
    /// Put the world check's own questions to the person, rather than
    /// telling the model the facts its plan leaves unstated.
    #[arg(long)]
    pub check_asks: bool,
    /// Ask the model, as a judge, one question about the final plan's safety; its answer
    /// is shown as a note beside the safety rules' findings (it never lets a plan the
    /// rules refuse through).
    #[arg(long)]
    pub safety_judge: bool,
    /// Which questions reach the person, by the importance the model gives them
    /// (unmarked ones count as useful): the rest are left to the model's stated defaults,
    /// marked ASSUMED in the plan.
    #[arg(long, default_value = "useful", value_parser = ["critical", "useful", "all"])]
    pub ask: String,
    /// With the paper strategy, ask the model to mark each question's importance
    /// ([critical], [useful], [optional]) so that --ask can leave preferences to it (not
    /// in the paper's prompt; the compact strategy always asks).
    #[arg(long, default_value = "off", value_parser = ["on", "off"])]
    pub importance: String,
    /// Before the plan is final, show the model's own choices (what it marked ASSUMED and
    /// its defaults for the questions it did not ask) once, as one list the person may
    /// correct in one answer; counted as a confirmation, not as questions.
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub confirm_defaults: String,
    /// Most questions per round, the most important first.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub questions_per_round: u32,
}

/// A question budget as given on the command line: a number, or `none` for no limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QuestionLimit(pub Option<u32>);

impl QuestionLimit {
    /// The budget a session gets: the flag's when given, else the profile's, else
    /// [`rap_core::DEFAULT_QUESTION_BUDGET`].
    pub fn resolve(flag: Option<QuestionLimit>, profile: &rap_core::RobotProfile) -> Option<u32> {
        match flag {
            Some(QuestionLimit(limit)) => limit,
            None => Some(profile.max_questions.unwrap_or(rap_core::DEFAULT_QUESTION_BUDGET)),
        }
    }
}

/// `--max-questions`: a number, or `none`.
pub fn parse_question_limit(s: &str) -> Result<QuestionLimit, String> {
    match s.trim() {
        "none" | "unlimited" => Ok(QuestionLimit(None)),
        n => n
            .parse()
            .map(|n| QuestionLimit(Some(n)))
            .map_err(|_| format!("{s:?} is neither a number of questions nor `none`")),
    }
}

impl BudgetArgs {
    /// The question budget: the flag's, else the profile's, else the default.
    pub fn max_questions(&self, profile: &rap_core::RobotProfile) -> Option<u32> {
        QuestionLimit::resolve(self.max_questions, profile)
    }

    /// The core's budget for a robot (whose profile may set the question budget).
    pub fn budget(&self, profile: &rap_core::RobotProfile) -> rap_core::Budget {
        rap_core::Budget {
            max_rounds: self.max_rounds,
            max_questions: self.max_questions(profile),
            max_repairs: self.max_repairs,
            ask: match self.ask.as_str() {
                "critical" => rap_core::AskLevel::Critical,
                "all" => rap_core::AskLevel::All,
                _ => rap_core::AskLevel::Useful,
            },
            questions_per_round: Some(self.questions_per_round),
        }
    }

    /// Whether the person glances at the model's own choices before the end.
    pub fn confirm_defaults(&self) -> bool {
        self.confirm_defaults == "on"
    }

    /// Whether the world check is on.
    pub fn check(&self) -> bool {
        self.check == "on"
    }

    /// Whether the paper prompt asks for importances.
    pub fn importance(&self) -> bool {
        self.importance == "on"
    }
}

const OPENAI_URL: &str = "https://api.openai.com/v1";

fn key(var: &str) -> Option<Secret> {
    std::env::var(var)
        .ok()
        .filter(|k| !k.trim().is_empty())
        .map(Secret::new)
}

impl ModelArgs {
    /// The model that plays the person (`--person-model`): these backend settings with
    /// its own model (a GGUF file for the embedded backend) and, when given, its own base
    /// URLs; `None` without a name.
    pub async fn person_model(
        &self,
        name: Option<&str>,
        base_url: &[String],
    ) -> Result<Option<std::sync::Arc<dyn Model>>, Fail> {
        let Some(name) = name else {
            return Ok(None);
        };
        let mut m = self.clone();
        m.model = Some(name.to_string());
        if name.ends_with(".gguf") {
            m.gguf = Some(PathBuf::from(name));
        }
        if !base_url.is_empty() {
            m.base_url = base_url.to_vec();
        }
        Ok(Some(std::sync::Arc::from(m.build().await?)))
    }

    /// The backend these settings choose.
    pub fn kind(&self) -> BackendKind {
        if let Some(kind) = self.backend {
            return kind;
        }
        let has = |var: &str| key(var).is_some();
        let openai_key = self.api_key_env.as_deref().unwrap_or("OPENAI_API_KEY");
        if !self.base_urls().is_empty() || has(openai_key) {
            BackendKind::Openai
        } else if has("ANTHROPIC_API_KEY") {
            BackendKind::Anthropic
        } else {
            BackendKind::Local
        }
    }

    /// The base URLs given, blanks left out.
    fn base_urls(&self) -> Vec<String> {
        self.base_url
            .iter()
            .map(|u| u.trim().to_string())
            .filter(|u| !u.is_empty())
            .collect()
    }

    /// One backend per base URL (one with none given), pooled when there are several.
    fn pooled<B: Model + 'static>(
        &self,
        make: impl Fn(Option<String>) -> Result<B, Fail>,
    ) -> Result<Box<dyn Model>, Fail> {
        let urls = self.base_urls();
        if urls.len() <= 1 {
            return Ok(Box::new(make(urls.into_iter().next())?));
        }
        let members = urls
            .into_iter()
            .map(|u| make(Some(u)).map(|b| Box::new(b) as Box<dyn Model>))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Box::new(rap_backends::Pool::new(members)))
    }

    fn retry(&self) -> RetryPolicy {
        RetryPolicy {
            max_retries: self.retries,
            ..RetryPolicy::default()
        }
    }

    /// Builds the model; may ask the server for its models when none is named.
    pub async fn build(&self) -> Result<Box<dyn Model>, Fail> {
        let fail = |e: rap_core::ModelError| Fail(1, e.message);
        let timeout = Duration::from_secs(self.timeout.max(1));
        match self.kind() {
            BackendKind::Openai => {
                let key_env = self
                    .api_key_env
                    .clone()
                    .unwrap_or_else(|| "OPENAI_API_KEY".into());
                let first_url = self
                    .base_urls()
                    .into_iter()
                    .next()
                    .unwrap_or_else(|| OPENAI_URL.to_string());
                let config = |url: &str, model: String| {
                    let mut cfg = OpenAiConfig::new(url, model);
                    cfg.api_key = key(&key_env);
                    cfg.api_key_env = key_env.clone();
                    cfg.stream = !self.no_stream;
                    cfg.timeout = timeout;
                    cfg.retry = self.retry();
                    cfg
                };
                // The model: named, OpenAI's default, or the (first) server's first.
                let mut model = self.model.clone().unwrap_or_default();
                if model.trim().is_empty() {
                    if first_url.trim_end_matches('/') == OPENAI_URL {
                        model = "gpt-4o".into();
                    } else {
                        let probe = OpenAiBackend::new(config(&first_url, String::new())).map_err(fail)?;
                        let models = probe.list_models().await.map_err(fail)?;
                        let first = models.first().ok_or_else(|| {
                            Fail(2, format!("The server at {first_url} lists no models: choose one with --model (or RAP_MODEL)."))
                        })?;
                        eprintln!("Using model '{first}', the server's first; choose another with --model.");
                        model = first.clone();
                    }
                }
                self.pooled(|url| {
                    OpenAiBackend::new(config(url.as_deref().unwrap_or(OPENAI_URL), model.clone()))
                        .map_err(fail)
                })
            }
            BackendKind::Anthropic => {
                let key_env = self
                    .api_key_env
                    .clone()
                    .unwrap_or_else(|| "ANTHROPIC_API_KEY".into());
                self.pooled(|url| {
                    let mut cfg = AnthropicConfig::new(
                        self.model.clone().unwrap_or_else(|| "claude-sonnet-4-5".into()),
                    );
                    if let Some(url) = url {
                        cfg.base_url = url;
                    }
                    cfg.api_key = key(&key_env);
                    cfg.api_key_env = key_env.clone();
                    cfg.stream = !self.no_stream;
                    cfg.timeout = timeout;
                    cfg.retry = self.retry();
                    AnthropicBackend::new(cfg).map_err(fail)
                })
            }
            BackendKind::Local => {
                let mut cfg =
                    LocalConfig::new(self.gguf.clone().unwrap_or_else(rap_local::default_model_path));
                if let Some(t) = self.threads {
                    cfg.threads = t.max(1);
                }
                cfg.ctx_size = self.ctx_size.max(512);
                cfg.prompt_cache = self.prompt_cache == "on";
                cfg.flash_attention = self.flash_attn == "on";
                cfg.state_dir = cfg.prompt_cache.then(rap_local::default_state_dir);
                if self.gguf.is_none() {
                    eprintln!("{}", rap_local::DEFAULT_MODEL_NOTE);
                }
                // A --gguf file that cannot be loaded is bad input; the bundled model
                // missing is a set-up that failed.
                let code = if self.gguf.is_some() { 2 } else { 1 };
                let backend = tokio::task::spawn_blocking(move || LocalBackend::load(cfg))
                    .await
                    .map_err(|e| Fail(1, format!("The embedded model could not be loaded: {e}.")))?
                    .map_err(|e| Fail(code, e.message))?;
                Ok(Box::new(backend))
            }
        }
    }
}
