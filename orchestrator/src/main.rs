//! `telestudy`: parse the command line (`commands::Cli`), dispatch to one function per
//! subcommand (`commands`), print any error with its whole chain and exit non-zero.
#![forbid(unsafe_code)]

mod cli;
mod commands;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = commands::Cli::parse();
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        // `telestudy sql … | head`: the reader has what it wanted.
        Err(e) if e.chain().any(|c| c.is::<commands::StdoutClosed>()) => ExitCode::SUCCESS,
        Err(e) => {
            // The whole chain: what failed, and why, down to the root cause (not eprintln!,
            // which panics when stderr is a terminal that hung up).
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "telestudy: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
