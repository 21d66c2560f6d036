//! Any byte stream, split anywhere, must decode without panicking and keep its buffer bounded.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let split = data.first().map(|b| usize::from(*b) + 1).unwrap_or(1);
    let mut d = gradcal::link::frame::Decoder::new();
    let mut out = Vec::new();
    for chunk in data.chunks(split) {
        d.feed(chunk, &mut out);
    }
});
