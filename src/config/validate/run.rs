//! `[run]`: the loop's tick, speeds, levels, record sizes and watches.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::super::keys;
use super::super::raw::RawRun;
use super::{check, or_default, ConfigError};

/// The validated `[run]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Tick period.
    pub tick: Duration,
    /// Turn rate of an action, deg/s.
    pub turn_rate_deg_s: f64,
    /// Top forward speed, m/s.
    pub max_forward_m_s: f64,
    /// Governor levels (far, stop), normalized; absent in simulation: from the world.
    pub governor_levels: Option<(f64, f64)>,
    /// Observer band, normalized; absent in simulation: from the world.
    pub observer_band: Option<(f64, f64)>,
    /// Observer balance tolerance.
    pub balance_tolerance: f64,
    /// Run folders' parent.
    pub out_dir: PathBuf,
    /// Memory file rotation size, bytes.
    pub memory_file_max_bytes: u64,
    /// Telemetry file rotation size, bytes.
    pub telemetry_file_max_bytes: u64,
    /// MCAP log rotation size, bytes.
    pub mcap_file_max_bytes: u64,
    /// MCAP log rotation age, s of loop time.
    pub mcap_file_max_s: f64,
    /// Rotated files of each stream kept per run.
    pub rotated_files_keep: u32,
    /// Smallest one-ear step taken as an ear fault, dB (0: off).
    pub ear_step_db: f64,
    /// Out of earshot this far below the observer band's floor, dB (0: never).
    pub inaudible_below_band_db: f64,
    /// ... held this long.
    pub inaudible_hold: Duration,
    /// The code search's first legs, m (0: turning in place only).
    pub search_leg_m: f64,
    /// The code search's legs at most.
    pub search_legs: usize,
}

/// `[run]`.
pub(super) fn run(r: RawRun, path: &Path) -> Result<RunConfig, ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    let unit = |key: &'static str, v: Option<f64>| check(path, key, v);
    let governor_levels = match (
        unit("run.far_level", r.far_level)?,
        unit("run.stop_level", r.stop_level)?,
    ) {
        (Some(f), Some(s)) if s > f => Some((f, s)),
        (Some(f), Some(s)) => {
            return Err(range(
                "run.stop_level",
                s.to_string(),
                &format!("above run.far_level = {f}"),
            ))
        }
        (None, None) => None,
        _ => {
            return Err(range(
                "run.far_level",
                "one of two".into(),
                "both run.far_level and run.stop_level, or neither",
            ))
        }
    };
    let observer_band = match r.observer_band {
        Some([a, b]) if (0.0..=1.0).contains(&a) && a < b && b <= 1.0 => Some((a, b)),
        Some([a, b]) => {
            return Err(range(
                "run.observer_band",
                format!("[{a}, {b}]"),
                "[low, high] with 0 <= low < high <= 1",
            ))
        }
        None => None,
    };
    let run = RunConfig {
        tick: Duration::from_millis(or_default(path, "run.tick_ms", r.tick_ms)?),
        turn_rate_deg_s: or_default(path, "run.turn_rate_deg_s", r.turn_rate_deg_s)?,
        max_forward_m_s: or_default(path, "run.max_forward_m_s", r.max_forward_m_s)?,
        governor_levels,
        observer_band,
        balance_tolerance: or_default(path, "run.balance_tolerance", r.balance_tolerance)?,
        out_dir: PathBuf::from(
            r.out_dir
                .unwrap_or_else(|| keys::key("run.out_dir").text().into()),
        ),
        memory_file_max_bytes: (or_default(path, "run.memory_file_max_mb", r.memory_file_max_mb)?
            * 1e6) as u64,
        telemetry_file_max_bytes: (or_default(
            path,
            "run.telemetry_file_max_mb",
            r.telemetry_file_max_mb,
        )? * 1e6) as u64,
        mcap_file_max_bytes: (or_default(path, "run.mcap_file_max_mb", r.mcap_file_max_mb)? * 1e6)
            as u64,
        // An hour: the writer keeps every chunk's index (a chunk a second) in memory
        // until the file closes, so a file's age bounds the daemon's memory.
        mcap_file_max_s: or_default(path, "run.mcap_file_max_s", r.mcap_file_max_s)?,
        rotated_files_keep: or_default(path, "run.rotated_files_keep", r.rotated_files_keep)?,
        // Listening for a code, the watch looks for steps in the total field's band
        // levels, not in the direct sound's (see `EarWatch::observe`).
        ear_step_db: or_default(path, "run.ear_step_db", r.ear_step_db)?,
        inaudible_below_band_db: or_default(
            path,
            "run.inaudible_below_band_db",
            r.inaudible_below_band_db,
        )?,
        inaudible_hold: Duration::from_millis(or_default(
            path,
            "run.inaudible_hold_ms",
            r.inaudible_hold_ms,
        )?),
        search_leg_m: or_default(path, "run.search_leg_m", r.search_leg_m)?,
        search_legs: or_default(path, "run.search_legs", r.search_legs)?,
    };
    Ok(run)
}
