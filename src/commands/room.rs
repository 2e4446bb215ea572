//! `earshot room`: what the robot hears in a room. The robot stands at a pose; the leader's
//! speaker stands at each bearing in turn at a distance; the world is synthesized (image
//! sources, diffuse tail) and heard through the real FFT path — the band meter, the
//! sub-band balance, GCC-PHAT and the onset cues — tick by tick.

use std::path::PathBuf;

use anyhow::Result;
use earshot_base::Pose2;
use earshot_sim::{AcousticConfig, Acoustics, RoomConfig, Signal};

pub use earshot_ears::{median, TickCues};
use earshot_ears::{power_db, BandConfig, Cue, Hearing, READINGS};
use serde::Serialize;
use std::collections::BTreeMap;

/// Nearest a robot or the leader may stand to a wall, m.
pub const WALL_MARGIN_M: f64 = 0.25;

/// What `earshot room` measures.
#[derive(Debug, Clone)]
pub struct RoomOptions {
    /// The acoustics (ears, tone, level, noise, seed) with the room and signal set.
    pub acoustics: AcousticConfig,
    /// The room's name (a preset's, or "custom").
    pub room_name: String,
    /// The leader's signal's name.
    pub signal_name: String,
    /// Where the robot stands.
    pub robot: Pose2,
    /// The leader's distance, m.
    pub distance_m: f64,
    /// The leader's bearings, deg (positive: to the robot's left).
    pub bearings_deg: Vec<f64>,
    /// Listening time per bearing, s.
    pub seconds: f64,
    /// One JSON object per bearing.
    pub json: bool,
    /// A map of the wrong-side cue over the room.
    pub plot: Option<PathBuf>,
    /// The leader's code the hearing listens for (the leader plays `code`).
    pub code: Option<u16>,
    /// The control tick the cues are judged on (the config's `[run] tick_ms`).
    pub tick: std::time::Duration,
}

/// The leader's position at `bearing_deg` and `distance_m` from the robot.
pub fn leader_at(robot: &Pose2, bearing_deg: f64, distance_m: f64) -> (f64, f64) {
    let a = robot.yaw_rad + bearing_deg.to_radians();
    (
        robot.x_m + distance_m * a.cos(),
        robot.y_m + distance_m * a.sin(),
    )
}

/// Heard before a bearing's count starts, s: the hearing's longest integration (the
/// code's [`earshot_ears::code::CODE_PERIODS`] periods, 256 ms) filled and the code found,
/// as a running robot's long have been. The shares are the steady state's.
pub const WARMUP_S: f64 = 1.0;

/// The cues of `seconds` of the leader standing at `leader`, heard by the robot at
/// `robot`, tick by tick of `tick` (after [`WARMUP_S`]).
pub fn hear(
    acoustics: &AcousticConfig,
    robot: Pose2,
    leader: (f64, f64),
    seconds: f64,
    tick_len: std::time::Duration,
) -> Result<Vec<TickCues>> {
    let fs = acoustics.sample_rate_hz;
    let band = acoustics.signal.band_hz(acoustics.tone_hz);
    let tick = (tick_len.as_secs_f64() * f64::from(fs)).round() as usize;
    let warmup = crate::core::ticks(WARMUP_S, tick_len);
    let mut cues = Hearing::new(BandConfig::for_band(fs, band), acoustics.ear_spacing_m)?;
    let code = match acoustics.signal {
        Signal::Code { code } => Some(code),
        _ => None,
    };
    cues.listen_for_code(code)?;
    let all: Vec<Cue> = Cue::ALL
        .into_iter()
        .filter(|c| code.is_some() || !c.needs_code())
        .collect();
    cues.listen_for(&all)?;
    let mut world = Acoustics::new(acoustics.clone());
    let lp = Pose2 {
        x_m: leader.0,
        y_m: leader.1,
        yaw_rad: 0.0,
    };
    let ticks = crate::core::ticks(seconds, tick_len).max(1);
    let mut pcm = Vec::with_capacity(2 * tick);
    let mut out = Vec::with_capacity(ticks);
    for k in 0..warmup + ticks {
        pcm.clear();
        world.synthesize(lp, lp, robot, robot, tick, &mut pcm);
        let heard = cues.tick(&pcm);
        if k >= warmup {
            out.push(heard);
        }
    }
    Ok(out)
}

/// One bearing's figures.
#[derive(Debug, Clone, Serialize)]
pub struct BearingRow {
    /// The room.
    pub room: String,
    /// The leader's signal.
    pub signal: String,
    /// Robot pose: x, y (m), heading (deg).
    pub robot: (f64, f64, f64),
    /// Leader bearing, deg (positive: left).
    pub bearing_deg: f64,
    /// Leader distance, m.
    pub distance_m: f64,
    /// Median left band level, dB.
    pub left_db: f64,
    /// Median right band level, dB.
    pub right_db: f64,
    /// The band's mean power over the ticks and both ears, dB: a pulsed sound's (a voice's,
    /// with its pauses) level in energy, which the median tick's level understates.
    pub band_power_db: f64,
    /// Median level of the leader's code's direct arrival at the left ear, dB (listening
    /// for a code; else null).
    pub code_left_db: Option<f64>,
    /// ... at the right ear, dB.
    pub code_right_db: Option<f64>,
    /// Onsets heard per tick.
    pub onsets_per_tick: f64,
    /// Share of ticks whose default cue — the band balance the controllers hear — points
    /// to the leader's side; null at 0°.
    pub right_sign_share: Option<f64>,
    /// Every reading of the hearing ([`READINGS`]): its median over the ticks under its
    /// field (`balance_db`, `itd_ms`, …), and the share of ticks pointing to the leader's
    /// side under its share's field (`itd_sign_share`, …; null at 0°).
    #[serde(flatten)]
    pub readings: BTreeMap<&'static str, Option<f64>>,
    /// Ticks heard.
    pub ticks: usize,
}

/// The share of `values` on the side of `bearing_deg` (`None` counts as wrong); `None` at 0°.
fn share(bearing_deg: f64, values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    if bearing_deg.abs() < 1e-9 {
        return None;
    }
    let (mut right, mut n) = (0usize, 0usize);
    for v in values {
        n += 1;
        if v.is_some_and(|v| v.signum() == bearing_deg.signum() && v != 0.0) {
            right += 1;
        }
    }
    Some(right as f64 / n.max(1) as f64)
}

/// Figures of one bearing from its ticks.
pub fn summarize(opts: &RoomOptions, bearing_deg: f64, ticks: &[TickCues]) -> BearingRow {
    let med = |f: &dyn Fn(&TickCues) -> Option<f64>| {
        let v: Vec<f64> = ticks.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| median(v.into_iter()))
    };
    let mut readings = BTreeMap::new();
    for r in READINGS {
        readings.insert(r.field, med(&|t| (r.get)(t)));
        readings.insert(r.share_field, share(bearing_deg, ticks.iter().map(r.get)));
    }
    BearingRow {
        room: opts.room_name.clone(),
        signal: opts.signal_name.clone(),
        robot: (
            opts.robot.x_m,
            opts.robot.y_m,
            opts.robot.yaw_rad.to_degrees(),
        ),
        bearing_deg,
        distance_m: opts.distance_m,
        left_db: med(&|t| Some(t.left_db)).unwrap_or(f64::NAN),
        right_db: med(&|t| Some(t.right_db)).unwrap_or(f64::NAN),
        band_power_db: power_db(
            ticks
                .iter()
                .map(|t| (10f64.powf(t.left_db / 10.0) + 10f64.powf(t.right_db / 10.0)) / 2.0)
                .sum::<f64>()
                / ticks.len().max(1) as f64,
        ),
        code_left_db: med(&|t| t.code.map(|c| c.left_db)),
        code_right_db: med(&|t| t.code.map(|c| c.right_db)),
        onsets_per_tick: ticks.iter().map(|t| t.onsets).sum::<usize>() as f64
            / ticks.len().max(1) as f64,
        // Listening for a code, ML − MR is its balance.
        right_sign_share: share(
            bearing_deg,
            ticks.iter().map(|t| match &t.code {
                Some(c) => Some(c.left_db - c.right_db),
                None if opts.code.is_some() => None,
                None => Some(t.balance_db),
            }),
        ),
        readings,
        ticks: ticks.len(),
    }
}

impl BearingRow {
    /// A reading's median or share by its field (`itd_ms`, `itd_sign_share`).
    pub fn reading(&self, field: &str) -> Option<f64> {
        self.readings.get(field).copied().flatten()
    }
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{v:.digits$}"))
}

/// Runs `earshot room`.
pub fn room(opts: &RoomOptions) -> Result<()> {
    if !opts.json {
        let r = &opts.robot;
        crate::outln!(
            "room {} · signal {} · robot at ({:.2}, {:.2}) m heading {:.0}° · leader {:.2} m away · {} s per bearing",
            opts.room_name,
            opts.signal_name,
            r.x_m,
            r.y_m,
            r.yaw_rad.to_degrees(),
            opts.distance_m,
            opts.seconds
        )?;
        let labels: Vec<String> = READINGS.iter().map(|r| format!("{:>8}", r.label)).collect();
        let shares: Vec<String> = READINGS
            .iter()
            .map(|r| format!("{:>8}", r.label.split(' ').next().unwrap_or("")))
            .collect();
        crate::outln!(
            "{:>8} {:>8} {:>8} {} | right-sign share: {}",
            "bearing",
            "left dB",
            "right dB",
            labels.join(" "),
            shares.join(" ")
        )?;
    }
    if let Some(path) = &opts.plot {
        write_map(opts, path)?;
    }
    for &b in &opts.bearings_deg {
        let leader = leader_at(&opts.robot, b, opts.distance_m);
        let ticks = hear(&opts.acoustics, opts.robot, leader, opts.seconds, opts.tick)?;
        let row = summarize(opts, b, &ticks);
        if opts.json {
            crate::outln!("{}", serde_json::to_string(&row)?)?;
        } else {
            let values: Vec<String> = READINGS
                .iter()
                .map(|r| format!("{:>8}", fmt_opt(row.reading(r.field), r.digits)))
                .collect();
            let shares: Vec<String> = READINGS
                .iter()
                .map(|r| format!("{:>8}", fmt_opt(row.reading(r.share_field), 2)))
                .collect();
            crate::outln!(
                "{:>8.1} {:>8.1} {:>8.1} {} | {:>17} {}",
                b,
                row.left_db,
                row.right_db,
                values.join(" "),
                "",
                shares.join(" ")
            )?;
        }
    }
    Ok(())
}

/// Seconds heard per map cell.
const MAP_SECONDS: f64 = 1.0;

/// The map: a leader at the centre of every cell of a grid over the room (≥ 0.25 m from
/// the walls and ≥ 0.5 m from the robot), heard for [`MAP_SECONDS`].
fn write_map(opts: &RoomOptions, path: &std::path::Path) -> Result<()> {
    let extent = match &opts.acoustics.room {
        Some(r) => r.extent(),
        None => {
            let (x, y) = (opts.robot.x_m, opts.robot.y_m);
            ((x - 5.0, x + 5.0), (y - 4.0, y + 4.0))
        }
    };
    let ((x0, x1), (y0, y1)) = extent;
    let cell = ((x1 - x0).max(y1 - y0) / 30.0).max(0.1);
    let mut cells = Vec::new();
    let mut y = y0 + WALL_MARGIN_M + cell / 2.0;
    while y <= y1 - WALL_MARGIN_M {
        let mut x = x0 + WALL_MARGIN_M + cell / 2.0;
        while x <= x1 - WALL_MARGIN_M {
            let (dx, dy) = (x - opts.robot.x_m, y - opts.robot.y_m);
            if dx.hypot(dy) >= 0.5 {
                let bearing =
                    earshot_base::state::wrap_pi(dy.atan2(dx) - opts.robot.yaw_rad).to_degrees();
                let ticks = hear(&opts.acoustics, opts.robot, (x, y), MAP_SECONDS, opts.tick)?;
                // Within 5° of the nose or the tail there is no side to point to.
                let sided = bearing.abs() > 5.0 && bearing.abs() < 175.0;
                cells.push(crate::store::plots::MapCell {
                    x_m: x,
                    y_m: y,
                    share: if sided {
                        share(bearing, ticks.iter().map(|t| Some(t.balance_db)))
                    } else {
                        None
                    },
                });
            }
            x += cell;
        }
        y += cell;
    }
    let title = format!(
        "{} / {}: where the balance points to the leader's side (green) or the wrong side (red)",
        opts.room_name, opts.signal_name
    );
    crate::store::plots::write_room_map(
        path,
        &title,
        extent,
        cell,
        (
            opts.robot.x_m,
            opts.robot.y_m,
            opts.robot.yaw_rad.to_degrees(),
        ),
        &cells,
    )?;
    let wrong = cells
        .iter()
        .filter(|c| c.share.is_some_and(|s| s < 0.5))
        .count();
    let sided = cells.iter().filter(|c| c.share.is_some()).count();
    crate::errln!(
        "map written to {} ({} of {} leader positions heard on the wrong side)",
        path.display(),
        wrong,
        sided
    );
    Ok(())
}

/// Checks that the robot and every leader position stand inside the room; the message
/// names the one that does not.
pub fn check_placement(
    room: Option<&RoomConfig>,
    robot: &Pose2,
    distance_m: f64,
    bearings_deg: &[f64],
) -> Result<(), String> {
    let Some(room) = room else {
        return Ok(());
    };
    let ((x0, x1), (y0, y1)) = room.extent();
    let inside = |x: f64, y: f64| room.contains(x, y, WALL_MARGIN_M);
    if !inside(robot.x_m, robot.y_m) {
        return Err(format!(
            "--robot ({}, {}) is outside the room (x {x0}..{x1} m, y {y0}..{y1} m, at least \
             {WALL_MARGIN_M} m from the walls)",
            robot.x_m, robot.y_m
        ));
    }
    for &b in bearings_deg {
        let (x, y) = leader_at(robot, b, distance_m);
        if !inside(x, y) {
            return Err(format!(
                "the leader at bearing {b}° and --distance {distance_m} m stands at ({x:.2}, \
                 {y:.2}), outside the room (x {x0}..{x1} m, y {y0}..{y1} m, at least \
                 {WALL_MARGIN_M} m from the walls); move --robot or shorten --distance"
            ));
        }
    }
    Ok(())
}

/// Parses `FROM:TO:STEP` (deg) into bearings.
pub fn parse_bearings(text: &str) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let bad = || format!("`{text}` is not FROM:TO:STEP in degrees (e.g. -90:90:15)");
    if parts.len() != 3 {
        return Err(bad());
    }
    let v: Vec<f64> = parts
        .iter()
        .map(|p| p.trim().parse::<f64>().map_err(|_| bad()))
        .collect::<Result<_, _>>()?;
    let (from, to, step) = (v[0], v[1], v[2]);
    if !(from.is_finite() && to.is_finite() && step.is_finite() && step > 0.0 && from <= to) {
        return Err(format!("{}; STEP must be > 0 and FROM <= TO", bad()));
    }
    if !(-180.0..=180.0).contains(&from) || !(-180.0..=180.0).contains(&to) {
        return Err(format!("bearings {from}..{to} must lie in -180..=180 deg"));
    }
    let n = ((to - from) / step + 1e-9).floor() as usize;
    if n > 360 {
        return Err(format!("{n} bearings are too many; allowed: at most 361"));
    }
    Ok((0..=n).map(|i| from + step * i as f64).collect())
}

/// Parses `A,B,C` into three numbers.
pub fn parse_triple(text: &str, what: &str) -> Result<(f64, f64, f64), String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{text}` is not {what}"))?;
    match v[..] {
        [a, b, c] if a.is_finite() && b.is_finite() && c.is_finite() => Ok((a, b, c)),
        _ => Err(format!("`{text}` is not {what}")),
    }
}

/// The signal named `name` around `tone_hz`, or the message listing the names.
pub fn signal_named(name: &str, tone_hz: f64) -> Result<Signal, String> {
    Signal::named(name, tone_hz).ok_or_else(|| {
        format!(
            "`{name}` is not a signal; allowed: {}",
            Signal::NAMES.join(", ")
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bearings_parse_and_refuse() {
        assert_eq!(
            parse_bearings("-90:90:45").unwrap(),
            vec![-90.0, -45.0, 0.0, 45.0, 90.0]
        );
        assert!(parse_bearings("0:90").is_err());
        assert!(parse_bearings("0:90:0").is_err());
        assert!(parse_bearings("90:0:15").is_err());
    }

    #[test]
    fn the_open_world_points_every_cue_the_right_way() {
        let acoustics = AcousticConfig {
            signal: Signal::named("beacon", 2000.0).unwrap(),
            ..AcousticConfig::default()
        };
        let robot = Pose2::default();
        for b in [-60.0, -15.0, 30.0, 90.0] {
            let ticks = hear(
                &acoustics,
                robot,
                leader_at(&robot, b, 2.0),
                2.0,
                std::time::Duration::from_millis(100),
            )
            .unwrap();
            let opts = RoomOptions {
                acoustics: acoustics.clone(),
                room_name: "anechoic".into(),
                signal_name: "beacon".into(),
                robot,
                distance_m: 2.0,
                bearings_deg: vec![b],
                seconds: 1.0,
                json: true,
                plot: None,
                code: None,
                tick: std::time::Duration::from_millis(100),
            };
            let row = summarize(&opts, b, &ticks);
            // Onset cues start with the first onset; the first tick may precede it.
            for name in ["balance_sign_share", "subband_sign_share", "itd_sign_share"] {
                assert_eq!(row.reading(name), Some(1.0), "{name} at {b}°: {row:?}");
            }
            // The onset window's time difference is noisy (a 3 ms segment holds few of the
            // band's periods); at 90° it sits at the edge of the ears' ±0.87 ms, where a
            // noisy peak falls outside on 15–20 % of the ticks after the first second.
            let least = if b.abs() < 80.0 { 0.9 } else { 0.75 };
            assert!(
                row.reading("onset_itd_sign_share").unwrap() >= least,
                "{row:?}"
            );
            // ITD against the far-field closed form d·sin(θ)/c.
            let want = 0.3 * b.to_radians().sin() / 343.0 * 1e3;
            let got = row.reading("itd_ms").unwrap();
            assert!(
                (got - want).abs() < 0.05,
                "{b}°: ITD {got} ms, d·sinθ/c {want} ms"
            );
        }
    }
}
