//! The `holdfast` command line binary.

use clap::Parser;

fn main() {
    let cli = holdfast::cli::Cli::parse();
    std::process::exit(holdfast::cli::run(cli));
}
