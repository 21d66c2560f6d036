//! Any file content must import as a log or give an error, never panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("gradcal-fuzz-{}.log", std::process::id()));
    if std::fs::write(&path, data).is_ok() {
        let _ = gradcal::log::import(&path);
    }
});
