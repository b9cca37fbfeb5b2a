//! `viswarp` — command-line client of the viswarp service (see `viswarp --help`).
mod cli;

use clap::Parser;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    cli::run(cli::Cli::parse()).await
}
