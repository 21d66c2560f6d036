//! The gradcal binary: parse the command line, run it, print any error on one line.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    match gradcal::cli::run(gradcal::cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
