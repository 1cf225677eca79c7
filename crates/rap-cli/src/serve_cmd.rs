//! `rap serve`: the flags of `rap plan` for every session, the token from the
//! environment, and the server of `rap-serve` until Ctrl-C.

use crate::model_args::{BudgetArgs, ModelArgs};
use crate::plan_cmd::WorldArgs;
use crate::{Fail, read_profile};
use clap::Args;
use rap_serve::{ServeOptions, Server};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `rap serve`.
#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Where to listen: an address or a host name with a port (`localhost:8620`). Any
    /// address but a loopback one needs a token (--token-env).
    #[arg(long, default_value = "127.0.0.1:8620", value_name = "HOST:PORT", value_parser = parse_listen)]
    pub listen: SocketAddr,
    /// The environment variable that holds the token every API call must carry
    /// (`Authorization: Bearer ...`); used when it is set, required away from 127.0.0.1.
    #[arg(long, default_value = "RAP_TOKEN", value_name = "VAR")]
    pub token_env: String,
    /// Most sessions under way at once.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_sessions: u32,
    /// Folder for the server's session logs; sessions there are listed and those not over
    /// resumed when the server starts.
    #[arg(long, default_value = "sessions/serve", value_name = "DIR")]
    pub sessions: PathBuf,
    /// The robot and its world (a request may give its own scene and strategy).
    #[command(flatten)]
    pub world: WorldArgs,
    /// Limits (a request may set max_rounds and max_questions).
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// The model and how to reach it.
    #[command(flatten)]
    pub model: ModelArgs,
    /// The household memory the sessions share (a request may name its household).
    #[command(flatten)]
    pub memory: crate::memory_cmd::MemoryArgs,
    /// Calibrated clarification for every session.
    #[command(flatten)]
    pub clarify: crate::calibrate_cmd::ClarifyArgs,
    /// Park a session that has waited this long for answers: its task ends and its log
    /// stays; answering it resumes it (30m, 1h, 2d). Only sessions the model works on
    /// count against --max-sessions.
    #[arg(long, default_value = "1h", value_name = "AGE", value_parser = rap_memory::parse_age)]
    pub idle_timeout: std::time::Duration,
    /// Offer VirtualHome's tasks (`rap sim setup`): a session may name one
    /// (`"virtualhome": "432_1"`, or the page's task field); its approved plan runs in the
    /// executor and a failure goes back to the model.
    #[arg(long)]
    pub virtualhome: bool,
    /// How many times a plan that failed when run goes back to the model (0: run once).
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub execute_feedback: u32,
}

/// `HOST:PORT` of `--listen`: an address as it is, a host name resolved (its IPv4
/// address first, as `localhost` is usually meant).
fn parse_listen(s: &str) -> Result<SocketAddr, String> {
    if let Ok(addr) = s.parse() {
        return Ok(addr);
    }
    use std::net::ToSocketAddrs;
    let addrs: Vec<SocketAddr> = s
        .to_socket_addrs()
        .map_err(|e| format!("{s:?} is not HOST:PORT with a host this machine resolves ({e})"))?
        .collect();
    addrs
        .iter()
        .find(|a| a.is_ipv4())
        .or(addrs.first())
        .copied()
        .ok_or_else(|| format!("{s:?} resolves to no address"))
}

/// Runs the server until Ctrl-C. Exit 2 when it may not start as asked (no token away
/// from the loopback address, a short token).
pub async fn serve(args: ServeArgs) -> Result<i32, Fail> {
    let token = std::env::var(&args.token_env).ok().filter(|t| !t.is_empty());
    rap_serve::check_options(&args.listen, token.as_deref()).map_err(|m| Fail(2, m))?;
    let profile = read_profile(args.world.profile.as_deref())?;
    let memory = match args.memory.open()? {
        Some(store) => Some(rap_serve::live::MemoryOptions {
            store: Arc::new(std::sync::Mutex::new(store)),
            household: args.memory.household()?,
            max_age: args.memory.memory_max_age,
            tokens: args.memory.memory_tokens,
        }),
        None => None,
    };
    // Started before the model: a simulator that is not set up is said first.
    let simulator = match args.virtualhome {
        true => Some(rap_serve::world::SharedSimulator::new(Box::new(
            crate::sim_cmd::start()?,
        ))),
        false => None,
    };
    let model: Arc<dyn rap_core::Model> = Arc::from(args.model.build().await?);
    let calibration = args.clarify.load(model.as_ref(), &args.model)?;
    let options = ServeOptions {
        listen: args.listen,
        token: token.clone(),
        sessions_dir: args.sessions.clone(),
        max_sessions: args.max_sessions as usize,
        template: rap_core::SessionConfig {
            execute_feedback: args.execute_feedback,
            ..crate::plan_cmd::session_template(
                &args.world,
                &args.budget,
                &args.model,
                profile,
                model.supports_json_schema(),
            )
        },
        call_limit: rap_serve::CALL_LIMIT,
        memory,
        calibration,
        idle_timeout: args.idle_timeout,
        simulator,
    };
    let described = model.describe();
    let server = Server::start(model, options).await.map_err(|m| Fail(1, m))?;
    let shown = if server.addr.ip().is_unspecified() {
        format!("http://127.0.0.1:{}/", server.addr.port())
    } else {
        format!("http://{}/", server.addr)
    };
    eprintln!("Planning with {described}.");
    eprintln!(
        "rap serve: open {shown}{} (sessions in {}; Ctrl-C stops).",
        if token.is_some() {
            format!(" (the page asks for the token in ${})", args.token_env)
        } else {
            String::new()
        },
        args.sessions.display()
    );
    crate::stop_requested().await;
    eprintln!(
        "Stopping; sessions not over are resumed by the next rap serve on {}.",
        args.sessions.display()
    );
    server.shutdown().await;
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listen_takes_addresses_and_host_names() {
        assert_eq!(
            parse_listen("127.0.0.1:8620"),
            Ok("127.0.0.1:8620".parse().unwrap())
        );
        assert_eq!(parse_listen("[::1]:9"), Ok("[::1]:9".parse().unwrap()));
        let local = parse_listen("localhost:8620").unwrap();
        assert!(local.ip().is_loopback() && local.port() == 8620, "{local}");
        assert!(parse_listen("localhost").unwrap_err().contains("HOST:PORT"));
    }
}
