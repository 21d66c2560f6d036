//! gradcal: calibration of a towed airborne fluxgate magnetic tensor gradiometer.
//!
//! The domain lives here and never depends on a GUI: [`log`] reads and writes flight and ground
//! logs, [`sim`] simulates them, [`solve`] fits the two correction stages, [`coefficients`] is the
//! file the survey logger reads and the one correction formula, [`link`] is the instrument's
//! serial link (codec, port, emulator, recorder), [`coverage`] judges a ground rotation, and
//! [`cli`] / [`terminal`] are the command line and its live views; [`report`] is the calibration
//! report page (with [`series`], the envelope every plot is cut to); [`logfile`] keeps what went
//! wrong where the desktop app's operator has no terminal; [`error`] is how every module says
//! what went wrong.

#![forbid(unsafe_code)]

pub mod cli;
pub mod coefficients;
pub mod coverage;
pub mod decimal;
pub mod error;
pub mod fsutil;
pub mod geometry;
#[cfg(feature = "gui")]
pub mod gui;
pub mod link;
pub mod log;
pub mod logfile;
pub mod parallel;
pub mod progress;
pub mod report;
pub mod series;
pub mod sim;
pub mod solve;
pub mod terminal;
