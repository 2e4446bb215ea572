//! `[leader]`: what the leader plays and where it drives.

use std::path::Path;

use super::super::raw::{RawConfig, RawLeader};
use super::{check, or_default, ConfigError};

/// The validated `[leader]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderConfig {
    /// What it plays.
    pub signal: earshot_sim::Signal,
    /// Its name, as `leader.signal` spells it.
    pub signal_name: String,
    /// Its path, when `[leader]` gives one (else the paper's course), in the robot's
    /// start frame.
    pub path: Option<earshot_sim::LeaderPath>,
    /// The free space around the robot's start, m.
    pub space_m: Option<(f64, f64)>,
}

/// The free space a virtual leader's course needs, m (x along the robot's start heading,
/// y across): its corners (or where it stands), the robot's start at the origin (or, for
/// the paper's course, 1.5 m behind its start), and the robot's footprint on every side.
pub fn space_needed(path: &earshot_sim::LeaderPath) -> (f64, f64) {
    let mut pts: Vec<(f64, f64)> = match path {
        earshot_sim::LeaderPath::Course { waypoints, .. } => waypoints.clone(),
        earshot_sim::LeaderPath::Stationary { x_m, y_m, .. } => vec![(*x_m, *y_m)],
        // Where the script takes it, driven in tenths of a second.
        earshot_sim::LeaderPath::Script { start, .. } => {
            let mut v = vec![(start.0, start.1)];
            if let Ok(mut l) = earshot_sim::Leader::new(path.clone()) {
                for _ in 0..200_000 {
                    if l.finished() {
                        break;
                    }
                    l.advance(0.1);
                    v.push((l.pose().x_m, l.pose().y_m));
                }
            }
            v
        }
    };
    if *path == earshot_sim::LeaderPath::paper_course() {
        pts.push((-1.5, 0.0));
    } else {
        pts.push((0.0, 0.0));
    }
    let (lo_x, hi_x, lo_y, hi_y) = earshot_sim::bounds(&pts);
    let body = 2.0 * earshot_sim::robot::BODY_RADIUS_M;
    (hi_x - lo_x + body, hi_y - lo_y + body)
}

/// The leader's path `[leader]` gives (None: the paper's course), checked.
pub(super) fn leader_path(
    l: &crate::config::raw::RawLeader,
    path: &Path,
) -> Result<Option<earshot_sim::LeaderPath>, ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    let speed = check(path, "leader.speed_m_s", l.speed_m_s)?;
    let turn = check(path, "leader.turn_rate_deg_s", l.turn_rate_deg_s)?;
    let laps = check(path, "leader.laps", l.laps)?;
    if let Some(segments) = &l.script {
        if l.waypoints_m.is_some() || l.stand == Some(true) {
            return Err(range(
                "leader.script",
                format!("{segments:?}"),
                "one of leader.waypoints_m, leader.script or leader.stand",
            ));
        }
        let ok = !segments.is_empty()
            && segments.iter().all(|&[d, v, w]| {
                (0.0..=3600.0).contains(&d)
                    && d > 0.0
                    && (0.0..=2.0).contains(&v)
                    && w.abs() <= 180.0
            });
        if !ok {
            return Err(range(
                "leader.script",
                format!("{segments:?}"),
                "[[seconds, m/s, deg/s], …]: 0 < seconds <= 3600, 0 <= m/s <= 2, |deg/s| <= 180",
            ));
        }
        // From 1.5 m ahead of the robot, facing its way.
        return Ok(Some(earshot_sim::LeaderPath::Script {
            start: (1.5, 0.0, 0.0),
            segments: segments.iter().map(|&[d, v, w]| (d, v, w)).collect(),
        }));
    }
    if l.stand == Some(true) {
        if l.waypoints_m.is_some() {
            return Err(range(
                "leader.stand",
                "true".into(),
                "false with leader.waypoints_m (a leader stands or drives its course)",
            ));
        }
        // 1.5 m ahead of the robot, facing its way.
        return Ok(Some(earshot_sim::LeaderPath::Stationary {
            x_m: 1.5,
            y_m: 0.0,
            yaw_deg: 0.0,
        }));
    }
    let Some(w) = &l.waypoints_m else {
        if speed.is_some() || turn.is_some() || laps.is_some() {
            return Err(range(
                "leader.waypoints_m",
                "absent".into(),
                "the course's corners, m, when leader.speed_m_s, turn_rate_deg_s or laps are given",
            ));
        }
        return Ok(None);
    };
    let p = earshot_sim::LeaderPath::Course {
        waypoints: w.iter().map(|p| (p[0], p[1])).collect(),
        speed_m_s: speed.unwrap_or(0.3),
        turn_rate_deg_s: turn.unwrap_or(30.0),
        laps: laps.unwrap_or(2),
    };
    earshot_sim::Leader::new(p.clone()).map_err(|e| {
        range(
            "leader.waypoints_m",
            format!("{w:?}"),
            &format!("a course the leader can drive: {e}"),
        )
    })?;
    Ok(Some(p))
}

/// `[leader] signal` and `code`: what the leader plays, its name, and the world's tone.
pub(super) fn signal(
    raw: &RawConfig,
    in_room: bool,
    path: &Path,
) -> Result<(earshot_sim::Signal, String, f64), ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    let tone_hz = or_default(
        path,
        "world.tone_hz",
        raw.world.as_ref().and_then(|w| w.tone_hz),
    )?;
    let signal_name = raw
        .leader
        .as_ref()
        .and_then(|l| l.signal.clone())
        .unwrap_or_else(|| if in_room { "wide-noise" } else { "tone" }.into());
    let mut signal = earshot_sim::Signal::named(&signal_name, tone_hz).ok_or_else(|| {
        range(
            "leader.signal",
            format!("{signal_name:?}"),
            &earshot_sim::Signal::NAMES.join(", "),
        )
    })?;
    if let Some(code) = raw.leader.as_ref().and_then(|l| l.code) {
        if !matches!(signal, earshot_sim::Signal::Code { .. }) {
            return Err(range(
                "leader.code",
                code.to_string(),
                "only with leader.signal = \"code\"",
            ));
        }
        earshot_ears::code::check_code(code).map_err(|_| {
            range(
                "leader.code",
                code.to_string(),
                &format!("1..={}", earshot_ears::code::MAX_CODE),
            )
        })?;
        signal = earshot_sim::Signal::Code { code };
    }
    Ok((signal, signal_name, tone_hz))
}

/// A leader's course (`None`: the paper's) and the free space it is given, m.
type Course = (Option<earshot_sim::LeaderPath>, Option<(f64, f64)>);

/// `[leader]`'s course and the free space it is given.
pub(super) fn path_and_space(lr: &RawLeader, path: &Path) -> Result<Course, ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    let leader_path = leader_path(lr, path)?;
    let space_m = match lr.space_m {
        Some([x, y]) if x > 0.5 && y > 0.5 && x <= 1000.0 && y <= 1000.0 => Some((x, y)),
        Some([x, y]) => {
            return Err(range(
                "leader.space_m",
                format!("[{x}, {y}]"),
                "[x, y] in metres, each 0.5–1000",
            ))
        }
        None => None,
    };
    Ok((leader_path, space_m))
}
