//! Peak memory of this process or of a child, shared by the tests and the benchmarks that bound
//! it.

/// The process's peak resident memory so far (Linux `VmHWM`), kB; 0 where it cannot be read.
#[allow(dead_code)]
pub fn peak_kb() -> u64 {
    hwm_kb("/proc/self/status")
}

/// The same of a running child process.
#[allow(dead_code)]
pub fn peak_kb_of(pid: u32) -> u64 {
    hwm_kb(&format!("/proc/{pid}/status"))
}

fn hwm_kb(status: &str) -> u64 {
    std::fs::read_to_string(status)
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}
