//! The command line: thin wrappers that parse arguments, call the library and print JSON.

use clap::{Parser, Subcommand};

/// holdfast: grasp synthesis and physics validation for any hand on any object.
#[derive(Debug, Parser)]
#[command(name = "holdfast", version, about)]
pub struct Cli {
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {}

/// Runs the CLI; returns the process exit code (0 success, 2 bad input).
pub fn run(cli: Cli) -> i32 {
    match cli.command {}
}
