//! Subcommands of the `probelight` binary.

mod args;
mod bench;
mod board;
mod commands;
mod relight;
mod route;
mod sweep;
mod web;

pub type CliResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

pub fn run() -> CliResult {
    let cli = args::Cli::parse_checked();
    commands::dispatch(cli.command)
}
