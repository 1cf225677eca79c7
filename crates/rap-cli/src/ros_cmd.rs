//! `rap ros`: the bridge of `rap-ros` with the settings of `rap plan`, until Ctrl-C.

use crate::model_args::{BudgetArgs, ModelArgs};
use crate::plan_cmd::WorldArgs;
use crate::{Fail, read_profile};
use clap::Args;
use rap_ros::{BridgeConfig, Topics};
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `rap ros`.
#[derive(Debug, Clone, Args)]
pub struct RosArgs {
    /// rosbridge's WebSocket (`roslaunch rosbridge_server rosbridge_websocket.launch` or
    /// `ros2 launch rosbridge_server rosbridge_websocket_launch.xml`; port 9090).
    #[arg(long, value_name = "ws://HOST:9090")]
    pub rosbridge: String,
    /// The topics' prefix: PREFIX/command, /question, /answer, /status, /plan, /review.
    #[arg(long, default_value = "/rap", value_name = "PREFIX")]
    pub prefix: String,
    /// Approve every final plan without a message on PREFIX/review.
    #[arg(long)]
    pub yes: bool,
    /// Folder for the session logs.
    #[arg(long, default_value = "sessions/ros", value_name = "DIR")]
    pub sessions: PathBuf,
    /// The robot and its world.
    #[command(flatten)]
    pub world: WorldArgs,
    /// Limits.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// The model and how to reach it.
    #[command(flatten)]
    pub model: ModelArgs,
    /// The household memory the sessions share.
    #[command(flatten)]
    pub memory: crate::memory_cmd::MemoryArgs,
    /// Calibrated clarification for every session.
    #[command(flatten)]
    pub clarify: crate::calibrate_cmd::ClarifyArgs,
}

/// Runs the bridge until Ctrl-C.
pub async fn ros(args: RosArgs) -> Result<i32, Fail> {
    rap_ros::check_url(&args.rosbridge).map_err(|e| Fail(2, e))?;
    let prefix = args.prefix.trim_end_matches('/');
    if !prefix.starts_with('/') {
        return Err(Fail(
            2,
            format!("The topic prefix {prefix:?} must start with '/'."),
        ));
    }
    let profile = read_profile(args.world.profile.as_deref())?;
    let memory = match args.memory.open()? {
        Some(store) => Some(rap_memory::Shared {
            store: Arc::new(std::sync::Mutex::new(store)),
            household: args.memory.household()?,
            max_age: args.memory.memory_max_age,
            tokens: args.memory.memory_tokens,
        }),
        None => None,
    };
    let model: Arc<dyn rap_core::Model> = Arc::from(args.model.build().await?);
    let calibration = args.clarify.load(model.as_ref(), &args.model)?;
    let topic = |name: &str| format!("{prefix}/{name}");
    let cfg = BridgeConfig {
        url: args.rosbridge.clone(),
        topics: Topics {
            command: topic("command"),
            question: topic("question"),
            answer: topic("answer"),
            status: topic("status"),
            plan: topic("plan"),
            review: topic("review"),
        },
        sessions_dir: args.sessions.clone(),
        session: crate::plan_cmd::session_template(
            &args.world,
            &args.budget,
            &args.model,
            profile,
            model.supports_json_schema(),
        ),
        yes: args.yes,
        memory,
        calibration,
    };
    eprintln!("Planning with {}.", model.describe());
    eprintln!(
        "rap ros: commands on {prefix}/command, answers on {prefix}/answer, reviews on {prefix}/review{}; via {} (Ctrl-C stops).",
        if args.yes {
            " (plans approved without one)"
        } else {
            ""
        },
        args.rosbridge
    );
    let bridge = rap_ros::bridge::run(model, cfg, |o| {
        eprintln!("Session done: {:?} ({}).", o.command, o.finished.as_str())
    });
    tokio::select! {
        _ = bridge => {}
        _ = crate::stop_requested() => eprintln!("Stopping."),
    }
    Ok(0)
}
