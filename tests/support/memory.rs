//! Peak memory of this process, shared by the tests and the benchmarks that bound it.

/// The process's peak resident memory so far (Linux `VmHWM`), kB; 0 where it cannot be read.
pub fn peak_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}
