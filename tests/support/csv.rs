//! Writing an imported log back out as a SPEC 2.2 CSV, with a change, for tests of one bad value
//! in an otherwise real log.
#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Writes `log` as CSV to `dir/name`, after `edit` has seen every sample (its index and its
/// readings, nT). Attitude, the status bit and the head temperatures go with it; temperatures
/// on the rows of their housekeeping records.
pub fn log_as_csv(
    log: &gradcal::log::Log,
    dir: &Path,
    name: &str,
    mut edit: impl FnMut(usize, &mut gradcal::geometry::Fluxgates),
) -> PathBuf {
    let mut text = String::from("t_s,b0x,b0y,b0z,b1x,b1y,b1z,b2x,b2y,b2z,b3x,b3y,b3z");
    let att = log.attitude_deg.as_ref();
    if att.is_some() {
        text.push_str(",roll_deg,pitch_deg,yaw_deg,status");
    }
    let temps = log.temperature.as_ref();
    if temps.is_some() {
        text.push_str(",temp0_C,temp1_C,temp2_C,temp3_C");
    }
    text.push('\n');
    let mut record = 0;
    for (i, t) in log.t_s.iter().enumerate() {
        let mut b = log.b_nt[i];
        edit(i, &mut b);
        let _ = write!(text, "{t:.6}");
        for v in b.as_flattened() {
            let _ = write!(text, ",{v}");
        }
        if let Some(att) = att {
            match att[i] {
                Some([r, p, y]) => {
                    let _ = write!(text, ",{r},{p},{y},1");
                }
                None => text.push_str(",,,,0"),
            }
        }
        if let Some(h) = temps {
            // Each housekeeping record on the first sample at or after its time.
            if record < h.records.len() && h.records[record].0 <= *t {
                for c in h.records[record].1 {
                    let _ = write!(text, ",{c}");
                }
                while record < h.records.len() && h.records[record].0 <= *t {
                    record += 1;
                }
            } else {
                text.push_str(",,,,");
            }
        }
        text.push('\n');
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}
