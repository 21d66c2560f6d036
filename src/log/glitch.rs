//! Readings no fluxgate in the instrument can have given: a channel that reads 0 or 1e5 nT for a
//! sample or a few, or a frame of zeros. Such a reading is finite and in range, so it would
//! reach every consumer; in a ground log one of them is enough to make the solver refuse for
//! the wrong cause, and in a survey it is a spike of thousands of nT/m.
//!
//! Two checks, both on what the instrument cannot do rather than on what a log usually holds:
//! - **Magnitude.** A head's field magnitude more than [`MAGNITUDE_SHARE`] from its median
//!   over the log and from the other heads' at that sample (a strong anomaly moves them all),
//!   or under 1 % of it (a frame of zeros: the Earth's field is never nothing).
//! - **Against the other heads.** The four heads are 10 cm apart and see nearly the same field:
//!   each axis's reading minus the median of the other three heads' same axis changes slowly (it
//!   is gradient times baseline plus the heads' different errors times the field). A reading
//!   whose difference departs from that difference's course around it by more than
//!   [`LOCAL_NT`] (or 20 times the log's own sample-to-sample scatter of it, if that is larger),
//!   or from its level over the log by more than [`LEVEL_NT`], is a glitch.
//!
//! A glitch makes its sample a gap, as a reading over range does (SPEC.md section 2.1).

use std::ops::Range;

use crate::geometry::Fluxgates;

/// How far a head's field magnitude may be from its median over the log, as a share of it.
pub const MAGNITUDE_SHARE: f64 = 0.25;
/// How far a reading's difference to the other heads may depart from its course over the
/// neighbouring samples, nT.
pub const LOCAL_NT: f64 = 500.0;
/// How far a reading's difference to the other heads may depart from its median over the log
/// (beyond 10 times its spread), nT.
pub const LEVEL_NT: f64 = 5000.0;
/// Samples on each side of the course a reading is compared with: up to this many glitches in
/// a row are found.
const HALF_WINDOW: usize = 5;

/// Samples on each side of a reading that its judgement looks at (the window, and one more).
pub const CONTEXT: usize = HALF_WINDOW + 1;
/// How many samples, at most, the log's typical levels and scatter are taken from.
const STATISTICS_SAMPLES: usize = 20_000;

/// One reading that is a glitch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Glitch {
    pub sample: usize,
    pub head: usize,
    /// 0, 1, 2 for x, y, z.
    pub axis: usize,
    pub value_nt: f64,
    /// What the neighbouring samples and the other heads say it should have been about.
    pub expected_nt: f64,
}

/// The glitches among the samples of `segments` (every sample in them has finite readings),
/// in sample order, at most one per sample (its largest departure).
pub fn find(b_nt: &[Fluxgates], segments: &[Range<usize>]) -> Vec<Glitch> {
    let count: usize = segments.iter().map(|s| s.len()).sum();
    if count < 3 {
        return Vec::new();
    }
    // The log's typical levels and scatter from an even subset: as robust, and the cost of
    // the whole check stays a few passes over the samples.
    let stride = count.div_ceil(STATISTICS_SAMPLES);
    let samples: Vec<usize> = segments
        .iter()
        .flat_map(|s| s.clone())
        .step_by(stride)
        .collect();
    // Two heads on each of two threads (the check is a pass over the log per head and axis),
    // merged as one thread would have noted them: the earlier head's on a tie.
    let (mut worst, later) = crate::parallel::join(
        || worst_of(b_nt, segments, &samples, 0..2),
        || worst_of(b_nt, segments, &samples, 2..4),
    );
    for (size, g) in later.into_values() {
        keep_larger(&mut worst, size, g);
    }
    worst.into_values().map(|(_, g)| g).collect()
}

/// Per sample, the largest departure and its glitch.
type Worst = std::collections::BTreeMap<usize, (f64, Glitch)>;

/// `g` of departure `size` in place of its sample's glitch, if larger (the first on a tie).
fn keep_larger(worst: &mut Worst, size: f64, g: Glitch) {
    let slot = worst.entry(g.sample).or_insert((size, g));
    if size > slot.0 {
        *slot = (size, g);
    }
}

/// `heads`' glitches, per sample its largest departure.
fn worst_of(
    b_nt: &[Fluxgates],
    segments: &[Range<usize>],
    samples: &[usize],
    heads: Range<usize>,
) -> Worst {
    let mut worst = Worst::default();
    let mut note = |g: Glitch| keep_larger(&mut worst, (g.value_nt - g.expected_nt).abs(), g);
    let mut r = vec![0.0; b_nt.len()];
    for head in heads {
        let typical = median(
            &mut samples
                .iter()
                .map(|&i| norm(b_nt[i][head]))
                .collect::<Vec<_>>(),
        );
        for seg in segments {
            for i in seg.clone() {
                let m = norm(b_nt[i][head]);
                if (m - typical).abs() <= MAGNITUDE_SHARE * typical {
                    continue;
                }
                // A field that changes that much (a strong anomaly) changes for every head:
                // a glitch is one head apart from the others, or a frame of nothing.
                let others = {
                    let mut o = [0.0; 3];
                    for (k, h) in (0..4).filter(|h| *h != head).enumerate() {
                        o[k] = norm(b_nt[i][h]);
                    }
                    o.sort_by(f64::total_cmp);
                    o[1]
                };
                let dead = m < 0.01 * typical;
                if !dead && (m - others).abs() <= MAGNITUDE_SHARE * typical {
                    continue;
                }
                // Named by the axis that departs most from its own course.
                let (axis, expected) = (0..3)
                    .map(|axis| (axis, window_median(seg, i, |k| b_nt[k][head][axis])))
                    .max_by(|a, b| {
                        let d = |(axis, c): (usize, f64)| (b_nt[i][head][axis] - c).abs();
                        d(*a).total_cmp(&d(*b))
                    })
                    .unwrap_or((0, 0.0));
                note(Glitch {
                    sample: i,
                    head,
                    axis,
                    value_nt: b_nt[i][head][axis],
                    expected_nt: expected,
                });
            }
        }
        for axis in 0..3 {
            for (ri, b) in r.iter_mut().zip(b_nt) {
                *ri = b[head][axis] - others_median(b, head, axis);
            }
            let mut level: Vec<f64> = samples.iter().map(|&i| r[i]).collect();
            let centre = median(&mut level);
            let mut spread: Vec<f64> = samples.iter().map(|&i| (r[i] - centre).abs()).collect();
            let level_bound = LEVEL_NT + 10.0 * 1.4826 * median(&mut spread);
            let scatter = sample_scatter(&r, segments, samples);
            let local_bound = LOCAL_NT.max(20.0 * scatter);
            for seg in segments {
                // The window's median only near a jump: the cheap test first.
                let mut near = vec![false; seg.len()];
                for i in seg
                    .clone()
                    .filter(|&i| jumps(&r, seg, i, local_bound / 2.0))
                {
                    let from = i.saturating_sub(HALF_WINDOW).max(seg.start);
                    let to = (i + HALF_WINDOW + 1).min(seg.end);
                    near[from - seg.start..to - seg.start].fill(true);
                }
                for i in seg.clone() {
                    let off_level = (r[i] - centre).abs() > level_bound;
                    let course = if off_level || near[i - seg.start] {
                        // The course around it says best what was due, unless the window is
                        // as far off as the reading (a channel stuck for long).
                        let c = window_median(seg, i, |k| r[k]);
                        match (r[i] - c).abs() > local_bound {
                            true => Some(c),
                            false => off_level.then_some(centre),
                        }
                    } else {
                        None
                    };
                    if let Some(c) = course {
                        note(Glitch {
                            sample: i,
                            head,
                            axis,
                            value_nt: b_nt[i][head][axis],
                            expected_nt: b_nt[i][head][axis] - (r[i] - c),
                        });
                    }
                }
            }
        }
    }
    worst
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The median of the other three heads' reading on `axis`.
fn others_median(b: &Fluxgates, head: usize, axis: usize) -> f64 {
    let [a, b, c] = match head {
        0 => [b[1][axis], b[2][axis], b[3][axis]],
        1 => [b[0][axis], b[2][axis], b[3][axis]],
        2 => [b[0][axis], b[1][axis], b[3][axis]],
        _ => [b[0][axis], b[1][axis], b[2][axis]],
    };
    a.min(b).max(a.max(b).min(c))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The robust sd of `r`'s departure from the mean of its two neighbours, at those of `at`
/// whose neighbours are in the same segment.
fn sample_scatter(r: &[f64], segments: &[Range<usize>], at: &[usize]) -> f64 {
    let mut seg = segments.iter().peekable();
    let mut d = Vec::with_capacity(at.len());
    for &i in at {
        while seg.peek().is_some_and(|s| s.end <= i) {
            seg.next();
        }
        if let Some(s) = seg.peek()
            && i > s.start
            && i + 1 < s.end
        {
            d.push((r[i] - 0.5 * (r[i - 1] + r[i + 1])).abs());
        }
    }
    1.4826 * median(&mut d)
}

/// Whether `r[i]` departs from a neighbour inside `seg` by more than `bound`: the cheap test
/// before the window's median.
fn jumps(r: &[f64], seg: &Range<usize>, i: usize, bound: f64) -> bool {
    (i > seg.start && (r[i] - r[i - 1]).abs() > bound)
        || (i + 1 < seg.end && (r[i] - r[i + 1]).abs() > bound)
}

/// The median of `value` over the `2 HALF_WINDOW + 1` samples around `i`, the window shifted
/// to stay inside `seg` (all of it when shorter).
fn window_median(seg: &Range<usize>, i: usize, value: impl Fn(usize) -> f64) -> f64 {
    let width = (2 * HALF_WINDOW + 1).min(seg.len());
    let start = i
        .saturating_sub(HALF_WINDOW)
        .clamp(seg.start, seg.end - width);
    let mut w = [0.0; 2 * HALF_WINDOW + 1];
    for (k, v) in w[..width].iter_mut().enumerate() {
        *v = value(start + k);
    }
    median(&mut w[..width])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rotation-like log: every head sees the same field turning at 90 degrees a second, with its own small errors.
    fn turning(n: usize) -> Vec<Fluxgates> {
        (0..n)
            .map(|i| {
                let (theta, phi) = (i as f64 * 0.04, i as f64 * 0.013);
                let f = [
                    56_000.0 * theta.sin() * phi.cos(),
                    56_000.0 * theta.sin() * phi.sin(),
                    56_000.0 * theta.cos(),
                ];
                let mut b = [[0.0; 3]; 4];
                for (h, head) in b.iter_mut().enumerate() {
                    for (u, v) in head.iter_mut().enumerate() {
                        *v = f[u] * (1.0 + 0.004 * (h as f64 - 1.5)) + 40.0 * h as f64
                            - 10.0 * u as f64;
                    }
                }
                b
            })
            .collect()
    }

    #[test]
    fn a_clean_log_has_no_glitch() {
        let b = turning(2000);
        assert!(find(&b, &[0..1000, 1000..2000]).is_empty());
    }

    #[test]
    fn one_reading_of_zero_or_1e5_and_a_frame_of_zeros_are_found() {
        let mut b = turning(2000);
        b[300][1][2] = 0.0;
        b[700][3][0] = 1e5;
        b[1200] = [[0.0; 3]; 4];
        // Five in a row on one channel.
        for row in b.iter_mut().skip(1500).take(5) {
            row[2][1] += 3000.0;
        }
        let found = find(&b, std::slice::from_ref(&(0..2000)));
        let samples: Vec<usize> = found.iter().map(|g| g.sample).collect();
        assert_eq!(samples, vec![300, 700, 1200, 1500, 1501, 1502, 1503, 1504]);
        assert_eq!(
            (found[0].head, found[0].axis, found[0].value_nt),
            (1, 2, 0.0)
        );
        let clean = turning(2000)[300][1][2];
        assert!((found[0].expected_nt - clean).abs() < 50.0, "{found:?}");
        assert_eq!((found[1].head, found[1].axis), (3, 0));
    }

    #[test]
    fn a_field_that_changes_for_every_head_is_no_glitch() {
        // Over a strong anomaly the field itself moves by more than a quarter: all heads
        // together, slowly.
        let mut b = turning(2000);
        for (i, row) in b.iter_mut().enumerate().skip(600).take(400) {
            let bump = 1.0 + 0.4 * (std::f64::consts::PI * (i - 600) as f64 / 400.0).sin();
            for head in row.iter_mut() {
                for v in head.iter_mut() {
                    *v *= bump;
                }
            }
        }
        assert_eq!(find(&b, std::slice::from_ref(&(0..2000))), vec![]);
    }

    #[test]
    fn a_channel_stuck_for_seconds_departs_from_its_level() {
        let mut b = turning(2000);
        for row in b.iter_mut().skip(400).take(200) {
            row[0][0] = 0.0;
        }
        let found = find(&b, std::slice::from_ref(&(0..2000)));
        // Where the x field is small the stuck reading is no departure: the rest is found.
        assert!(found.len() > 150, "{}", found.len());
        assert!(
            found
                .iter()
                .all(|g| (400..600).contains(&g.sample) && g.head == 0)
        );
    }
}
