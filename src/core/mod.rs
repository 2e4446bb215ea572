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
