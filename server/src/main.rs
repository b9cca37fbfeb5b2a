//! `viswarp-server`: serves the viswarp gRPC API on its built-in assets.
use anyhow::Context;
use clap::Parser;
use std::net::SocketAddr;
use tracing_subscriber::EnvFilter;
use viswarp_server::{serve, ServerConfig};

#[derive(Parser, Debug)]
#[command(
    name = "viswarp-server",
    version,
    about = "viswarp gRPC service: visual motion features and animation warping"
)]
struct Args {
    /// Address to listen on (use port 0 for an ephemeral port; the bound address is
    /// printed as `listening on ADDR`).
    #[arg(long, env = "VISWARP_LISTEN", default_value = "127.0.0.1:50051")]
    listen: SocketAddr,
    /// Evaluations (EstimateFeatures / Render) allowed to run at once; further requests wait.
    #[arg(long, default_value_t = 4)]
    max_concurrent_evaluations: usize,
    /// Log filter (tracing EnvFilter syntax), e.g. `info` or `viswarp_server=debug`.
    #[arg(long, env = "VISWARP_LOG", default_value = "info")]
    log: String,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::try_new(&args.log).context("--log")?)
        .with_writer(std::io::stderr)
        .init();
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("binding {}", args.listen))?;
    let addr = listener.local_addr()?;
    let config = ServerConfig {
        max_concurrent_evaluations: args.max_concurrent_evaluations.max(1),
    };
    let shutdown = async {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .expect("install SIGTERM handler");
            tokio::select! { _ = ctrl_c => {}, _ = term.recv() => {} }
        }
        #[cfg(not(unix))]
        let _ = ctrl_c.await;
    };
    serve(listener, shutdown, config, move || {
        // Printed on stdout so scripts and tests can read the bound port.
        println!("listening on {addr}");
    })
    .await?;
    Ok(())
}
