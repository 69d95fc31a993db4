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
    /// Directory of training runs to show on the dashboard at `/dashboard` (read-only).
    #[arg(long)]
    runs: Option<PathBuf>,
}

/// Arguments of `mpg dashboard`.
#[derive(clap::Args)]
pub struct DashboardArgs {
    /// Directory of training runs (`mpg train --out`, `mpg experiment --out`, or a folder of
    /// them).
    dir: PathBuf,
    /// Port on 127.0.0.1 (0: a free one).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Directory for models and checkpoints of the rest of the server.
    #[arg(long, default_value = "mpg-data")]
    data_dir: PathBuf,
    /// Bearer token clients must send (also read from MPG_TOKEN); the page asks for it.
    #[arg(long, env = "MPG_TOKEN", hide_env_values = true)]
    token: Option<String>,
}

/// `mpg dashboard DIR`: `mpg serve --runs DIR` on 127.0.0.1, printing the page's address
/// once it listens (it opens nothing).
pub fn dashboard(a: DashboardArgs) -> CliResult {
    run(Args {
        addr: SocketAddr::from(([127, 0, 0, 1], a.port)),
        data_dir: a.data_dir,
        token: a.token,
        session_ttl: 600,
        json_logs: false,
        runs: Some(a.dir),
    })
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
        runs_dir: a.runs,
        ..Default::default()
    };
    if let Some(dir) = &config.runs_dir
        && !dir.is_dir()
    {
        return Err(CliError::Usage(format!(
            "--runs {}: not a directory",
            dir.display()
        )));
    }
    mpg_server::tune_malloc();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(CliError::Io)?;
    rt.block_on(mpg_server::serve(a.addr, config))
        .map_err(|e| CliError::Usage(e.to_string()))
}
