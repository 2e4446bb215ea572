//! `[[world.sources]]` and the ego-noise: the other sounds of the simulated world,
//! checked before anything opens (each bad value exits 2 naming the key, the value and the
//! range).

use std::path::Path;

use earshot_sim::{EgoNoise, RoomConfig, Signal, WorldSource};

use super::raw::RawWorld;
use super::ConfigError;

/// Nearest a source may stand to a wall, m (the room's image model places it inside).
pub const SOURCE_WALL_MARGIN_M: f64 = 0.25;

/// The range `key` allows (a sources' or the ego-noise's number key of [`super::keys`]).
fn range_of(key: &str) -> (f64, f64) {
    super::keys::key(key)
        .range
        .unwrap_or((f64::NEG_INFINITY, f64::INFINITY))
}

/// The ego-noise `course --room` hears unless its config sets `[world] ego_noise_db`, dB at
/// each ear at full wheel speed. With the leader's speaker at −20 dB re full scale at 1 m
/// standing for ~80 dB SPL, a Pioneer-class base's drive (~60 dB SPL at its own body at
/// full speed) is −40 dB; its pink spectrum puts −45 dB in the 1–4 kHz band, 16.5 dB under
/// the direct sound of a leader 2 m ahead (−28.5 dB through the cardioid) at full speed,
/// 21 dB at a follower's usual 0.3 m/s.
pub const ROOM_COURSE_EGO_NOISE_DB: f64 = -40.0;

/// The wheels' mean speed at which the ego-noise reads `ego_noise_db`, m/s.
pub const EGO_FULL_SPEED_M_S: f64 = 0.5;

/// A Pioneer's wheel track, m (a turn in place turns the wheels at ω·track/2).
pub const EGO_TRACK_M: f64 = 0.33;

/// The other sources of `[world]`, in the room's frame (corner at the origin) when there
/// is a room, else in the world's.
pub fn world_sources(
    w: &RawWorld,
    room: Option<&RoomConfig>,
    tone_hz: f64,
    seed: u64,
    path: &Path,
) -> Result<Vec<WorldSource>, ConfigError> {
    let range = |value: String, allowed: String| ConfigError::Range {
        path: path.to_path_buf(),
        key: "world.sources",
        value,
        allowed,
    };
    let mut out = Vec::new();
    for (i, s) in w.sources.iter().flatten().enumerate() {
        let at = |key: &str| format!("sources[{i}].{key}");
        let name = s.signal.as_deref().unwrap_or("fan");
        let signal = Signal::source_named(name, tone_hz).ok_or_else(|| {
            range(
                format!("{} = {name:?}", at("signal")),
                Signal::SOURCE_NAMES.join(", "),
            )
        })?;
        let level_db = s.level_db.ok_or_else(|| {
            range(
                format!("{} missing", at("level_db")),
                "a level at 1 m in dB".into(),
            )
        })?;
        let (lo, hi) = range_of("world.sources[].level_db");
        if !(lo..=hi).contains(&level_db) {
            return Err(range(
                format!("{} = {level_db}", at("level_db")),
                super::keys::key("world.sources[].level_db").allowed(),
            ));
        }
        let path_m = match (s.position_m, &s.path_m) {
            (Some(p), None) => vec![p],
            (None, Some(p)) if !p.is_empty() => p.clone(),
            _ => {
                return Err(range(
                    format!("{} / {}", at("position_m"), at("path_m")),
                    "exactly one of position_m = [x, y] and path_m = [[x, y], …]".into(),
                ))
            }
        };
        for &(x, y) in &path_m {
            let inside = match room {
                Some(r) => {
                    let (sx, sy, _) = r.size_m;
                    x.is_finite()
                        && y.is_finite()
                        && x >= SOURCE_WALL_MARGIN_M
                        && y >= SOURCE_WALL_MARGIN_M
                        && x <= sx - SOURCE_WALL_MARGIN_M
                        && y <= sy - SOURCE_WALL_MARGIN_M
                }
                None => x.is_finite() && y.is_finite() && x.abs() <= 1000.0 && y.abs() <= 1000.0,
            };
            if !inside {
                return Err(range(
                    format!("{} point ({x}, {y})", at("position")),
                    match room {
                        Some(r) => format!(
                            "inside the room, at least {SOURCE_WALL_MARGIN_M} m from each wall: \
                             x in {SOURCE_WALL_MARGIN_M}..={} m, y in {SOURCE_WALL_MARGIN_M}..={} m",
                            r.size_m.0 - SOURCE_WALL_MARGIN_M,
                            r.size_m.1 - SOURCE_WALL_MARGIN_M
                        ),
                        None => "finite, within 1000 m of the origin".into(),
                    },
                ));
            }
        }
        // A path is walked at the key's default; a source standing still does not walk.
        let speed = super::keys::key("world.sources[].speed_m_s");
        let speed_m_s = s
            .speed_m_s
            .unwrap_or(if path_m.len() > 1 { speed.num() } else { 0.0 });
        let (lo, hi) = range_of("world.sources[].speed_m_s");
        if !(lo..=hi).contains(&speed_m_s) {
            return Err(range(
                format!("{} = {speed_m_s}", at("speed_m_s")),
                speed.allowed(),
            ));
        }
        out.push(WorldSource {
            signal,
            level_db,
            path_m,
            speed_m_s,
            seed: s.seed.unwrap_or(seed.wrapping_add(1 + i as u64)),
            carried_by: None,
        });
    }
    Ok(out)
}

/// The ego-noise `[world] ego_noise_db` asks for (`None`: silent).
pub fn ego_noise(
    w: &RawWorld,
    tone_hz: f64,
    seed: u64,
    path: &Path,
) -> Result<Option<EgoNoise>, ConfigError> {
    let Some(level_db) = w.ego_noise_db else {
        return Ok(None);
    };
    super::validate::check(path, "world.ego_noise_db", Some(level_db))?;
    let name = w
        .ego_noise_signal
        .as_deref()
        .unwrap_or(super::keys::key("world.ego_noise_signal").text());
    let signal = Signal::source_named(name, tone_hz).ok_or_else(|| ConfigError::Range {
        path: path.to_path_buf(),
        key: "world.ego_noise_signal",
        value: format!("{name:?}"),
        allowed: Signal::SOURCE_NAMES.join(", "),
    })?;
    Ok(Some(EgoNoise {
        level_db,
        signal,
        full_speed_m_s: EGO_FULL_SPEED_M_S,
        track_m: EGO_TRACK_M,
        at_speed_m_s: None,
        seed: seed ^ 0x6567_6f00,
    }))
}
