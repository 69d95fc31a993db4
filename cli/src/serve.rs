//! `mpg serve`: the HTTP server.

use std::net::SocketAddr;
use std::path::PathBuf;

use crate::{CliError, CliResult};

/// Arguments of `mpg serve`.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on; a non-loopback address requires a token.
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// Directory for models and checkpoints.
    #[arg(long, default_value = "mpg-data")]
    data_dir: PathBuf,
    /// Bearer token clients must send (also read from MPG_TOKEN).
    #[arg(long, env = "MPG_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Close env sessions idle for this many seconds.
    #[arg(long, default_value_t = 600)]
    session_ttl: u64,
    /// Log as JSON lines.
    #[arg(long)]
    json_logs: bool,
}

/// Run the server until SIGINT/SIGTERM.
pub fn run(a: Args) -> CliResult {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let sub = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if a.json_logs {
        let _ = sub.json().try_init();
    } else {
        let _ = sub.try_init();
    }
    let config = mpg_server::ServerConfig {
        token: a.token.filter(|t| !t.is_empty()),
        data_dir: a.data_dir,
        session_ttl: std::time::Duration::from_secs(a.session_ttl.max(1)),
        ..Default::default()
    };
    mpg_server::tune_malloc();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(CliError::Io)?;
    rt.block_on(mpg_server::serve(a.addr, config))
        .map_err(|e| CliError::Usage(e.to_string()))
}
