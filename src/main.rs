//! The gradcal binary: parse the command line, run it, print any error on one line.

// One call into the C library (`bounded_heap`) and nothing else.
#![deny(unsafe_code)]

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
    if matches!(cli.command, Some(gradcal::cli::Command::Apply { .. })) {
        bounded_heap();
    }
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

/// `apply` streams a log of any length through pieces of a few MB each, allocated on the
/// reader's threads and freed on others. glibc's malloc raises its mmap threshold to the largest
/// mmapped block freed so far, after which such blocks come from its arenas, fragment them, and
/// the process's memory creeps with the log (sampled through a 4 M-sample run: 36 -> 42 MB).
/// A fixed threshold of 1 MiB gives each large block back when it is freed: 25-28 MB all
/// through, 23-31 MB at the peak from 0.25 to 4 M samples, for 12-20 % more time
/// (docs/ACCURACY.md, "A survey day").
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn bounded_heap() {
    // SAFETY: mallopt only sets a parameter of the allocator, under the allocator's own lock;
    // it takes no pointer. Its result (0 where the parameter is refused) changes nothing here.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}

/// Other allocators return large blocks by themselves.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn bounded_heap() {}
