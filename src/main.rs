//! The gradcal binary: parse the command line, run it, print any error on one line.

#![forbid(unsafe_code)]

use std::io::Write as _;
use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = match gradcal::cli::Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print and succeed; a usage error is a failure like any other.
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        // A usage error is one line, like every other error.
        Err(e) => {
            let text = e.to_string();
            let first = text
                .split("\n\n")
                .next()
                .unwrap_or("error: bad command line");
            let line: Vec<&str> = first.split_whitespace().collect();
            let _ = writeln!(std::io::stderr(), "{} (see gradcal --help)", line.join(" "));
            return ExitCode::FAILURE;
        }
    };
    match gradcal::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(
                std::io::stderr(),
                "error: {}",
                gradcal::error::printable(&gradcal::error::chain(e.as_ref()))
            );
            ExitCode::FAILURE
        }
    }
}
