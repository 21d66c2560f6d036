//! The instrument link (SPEC.md section 3): the pure frame codec, the serial port (the only
//! module that touches `serialport`), the instrument emulator, the crash-safe recorder, the
//! session that turns the reader's events into what the operator sees and the file, and the
//! thread that runs a session apart from any window.

pub mod emulator;
pub mod frame;
pub mod live;
pub mod recorder;
pub mod serial;
pub mod session;
