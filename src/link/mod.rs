//! The instrument link (SPEC.md section 3): the pure frame codec, the serial port (the only
//! module that touches `serialport`), the instrument emulator, and the crash-safe recorder.

pub mod emulator;
pub mod frame;
pub mod recorder;
pub mod serial;
pub mod session;
