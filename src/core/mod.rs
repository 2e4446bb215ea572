//! The pure core: no tokio, no files, no clock. Everything here takes samples and
//! timestamps and returns decisions, so it runs the same under a paused clock, in a test
//! or on the robot, and a seed repeats exactly.

pub mod action;
pub mod control;
pub mod hearing;
pub mod learn;
pub mod lifecycle;
pub mod metrics;
pub mod observer;
pub mod search;

/// Whole ticks of a loop ticking every `tick` in `seconds` (rounded): the one conversion
/// from the settings' seconds to the loop's ticks, so a window or horizon means the same
/// time at any tick rate.
pub fn ticks(seconds: f64, tick: std::time::Duration) -> usize {
    let t = tick.as_secs_f64();
    if t <= 0.0 || !seconds.is_finite() || seconds <= 0.0 {
        return 0;
    }
    (seconds / t).round() as usize
}

/// The spacing of the readings the training sets judge and a memory-based network reads,
/// s: the paper's 10 Hz. At a faster tick they are every [`reading_stride`]-th tick, so
/// the horizons of the training rules (in readings) and the network's window (four
/// readings, 0.3 s from first to last) mean the same seconds, and a network keeps its shape.
pub const READING_S: f64 = 0.1;

/// Ticks between readings at a loop ticking every `tick`: 1 at 100 ms (and at slower
/// ticks, whose every tick is a reading), 2 at 50 ms, 5 at 20 ms.
pub fn reading_stride(tick: std::time::Duration) -> usize {
    ticks(READING_S, tick).max(1)
}

/// The tick a record was made at, from its ticks' times (s): their most common spacing, to
/// the millisecond. `None` for fewer than two ticks.
pub fn tick_of(times: impl Iterator<Item = f64>) -> Option<std::time::Duration> {
    let mut counts: std::collections::BTreeMap<u64, usize> = Default::default();
    let mut last: Option<f64> = None;
    for t in times {
        if let Some(l) = last {
            let ms = ((t - l) * 1000.0).round();
            if ms >= 1.0 && ms.is_finite() {
                *counts.entry(ms as u64).or_default() += 1;
            }
        }
        last = Some(t);
    }
    counts
        .into_iter()
        .max_by_key(|&(_, n)| n)
        .map(|(ms, _)| std::time::Duration::from_millis(ms))
}
