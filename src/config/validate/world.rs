//! `[world]`, `[world.room]` and `[[world.sources]]`: the simulated world.

use std::path::Path;

use super::super::keys;
use super::super::raw::RawWorld;
use super::{check, or_default, ConfigError};

/// The validated `[world]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimWorldConfig {
    /// Leader's wait, s.
    pub leader_wait_s: f64,
    /// World seed.
    pub seed: u64,
    /// Ear gain errors (left, right), dB.
    pub ear_gain_db: (f64, f64),
    /// The leader's tone, Hz.
    pub tone_hz: f64,
    /// The leader makes no sound.
    pub leader_silent: bool,
    /// The leader plays this instead of `[leader] signal` (`None`: what it says).
    pub leader_plays: Option<earshot_sim::Signal>,
    /// The ears are wired the other way round.
    pub swap_channels: bool,
    /// The leader's source level, dB at 1 m (None: the world's).
    pub source_level_db: Option<f64>,
    /// The follower's E-stop is pressed.
    pub estop_pressed: bool,
    /// The room (`None`: the open world); its corner at the origin until a course is
    /// placed in it.
    pub room: Option<earshot_sim::RoomConfig>,
    /// The room's name (a preset's, `custom`, or `anechoic`).
    pub room_name: String,
    /// Other sounds, in the room's frame (its corner at the origin) until a course is
    /// placed in it.
    pub sources: Vec<earshot_sim::WorldSource>,
    /// The follower's own drive (`None`: silent).
    pub ego_noise: Option<earshot_sim::EgoNoise>,
}

/// `[world.room]`: the room and its name (`anechoic`: none).
pub(super) fn room(
    w: Option<&RawWorld>,
    path: &Path,
) -> Result<(Option<earshot_sim::RoomConfig>, String), ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    // The room and the leader's signal first: the signal sets the ears' default band.
    let (room, room_name) = match w.and_then(|w| w.room.as_ref()) {
        None => (None, "anechoic".to_string()),
        Some(r) => {
            let materials = r.walls.is_some() || r.floor.is_some() || r.ceiling.is_some();
            if materials && r.rt60_s.is_some() {
                return Err(range(
                    "world.room.rt60_s",
                    format!("{}", r.rt60_s.unwrap_or_default()),
                    "nothing beside `walls`, `floor` or `ceiling`: the materials set the \
                     reverberation time; give one or the other",
                ));
            }
            // With materials a custom room's reverberation time is theirs.
            let rt60 = if materials { Some(0.5) } else { r.rt60_s };
            let (room, name) = match (&r.preset, r.size_m, rt60) {
                (Some(p), None, _) if r.rt60_s.is_none() => (
                    earshot_sim::RoomConfig::preset(p).ok_or_else(|| {
                        range(
                            "world.room.preset",
                            format!("{p:?}"),
                            &earshot_sim::room::PRESETS.join(", "),
                        )
                    })?,
                    p.clone(),
                ),
                (None, Some(size_m), Some(rt60_s)) => (
                    Some(earshot_sim::RoomConfig {
                        size_m,
                        rt60_s,
                        ..earshot_sim::RoomConfig::preset("lab")
                            .flatten()
                            .expect("lab is a preset")
                    }),
                    "custom".to_string(),
                ),
                _ => {
                    return Err(range(
                        "world.room",
                        "that table".into(),
                        "either `preset` alone, or `size_m` and `rt60_s` together",
                    ))
                }
            };
            let room = match (room, r.image_order) {
                (Some(room), Some(k)) => Some(earshot_sim::RoomConfig {
                    image_order: k,
                    ..room
                }),
                (room, _) => room,
            };
            let room = match (room, materials) {
                (Some(room), true) => {
                    let (walls, floor, ceiling) = (
                        r.walls.as_deref().unwrap_or("plaster"),
                        r.floor.as_deref().unwrap_or("concrete"),
                        r.ceiling.as_deref().unwrap_or("plaster"),
                    );
                    let octaves = earshot_sim::room::octaves_of(walls, floor, ceiling)
                        .map_err(|m| range("world.room.walls", "the materials".into(), &m))?;
                    Some(room.with_materials(octaves))
                }
                (None, true) => {
                    return Err(range(
                        "world.room.walls",
                        "materials".into(),
                        "a room (not `anechoic`)",
                    ))
                }
                (room, false) => room,
            };
            if let Some(room) = &room {
                room.validate()
                    .map_err(|m| range("world.room", "that room".into(), &m))?;
                // The simulated leader drives the paper's course: it must fit.
                room.place_course(
                    &earshot_sim::LeaderPath::paper_course(),
                    1.5,
                    earshot_sim::room::COURSE_WALL_MARGIN_M,
                )
                .map_err(|m| range("world.room", "that room".into(), &m))?;
            }
            (room, name)
        }
    };
    Ok((room, room_name))
}

/// `[world]`, its sources placed in `room`.
pub(super) fn world(
    w: RawWorld,
    room: Option<earshot_sim::RoomConfig>,
    room_name: String,
    path: &Path,
) -> Result<SimWorldConfig, ConfigError> {
    let world = SimWorldConfig {
        leader_wait_s: or_default(path, "world.leader_wait_s", w.leader_wait_s)?,
        seed: or_default(path, "world.seed", w.seed)?,
        ear_gain_db: (
            or_default(path, "world.left_ear_gain_db", w.left_ear_gain_db)?,
            or_default(path, "world.right_ear_gain_db", w.right_ear_gain_db)?,
        ),
        tone_hz: or_default(path, "world.tone_hz", w.tone_hz)?,
        leader_silent: w
            .leader_silent
            .unwrap_or(keys::key("world.leader_silent").flag()),
        leader_plays: match &w.leader_plays {
            None => None,
            Some(name) => Some(
                earshot_sim::Signal::named(name, or_default(path, "world.tone_hz", w.tone_hz)?)
                    .ok_or_else(|| ConfigError::Range {
                        path: path.to_path_buf(),
                        key: "world.leader_plays",
                        value: format!("{name:?}"),
                        allowed: earshot_sim::Signal::NAMES.join(", "),
                    })?,
            ),
        },
        swap_channels: w
            .swap_channels
            .unwrap_or(keys::key("world.swap_channels").flag()),
        source_level_db: check(path, "world.source_level_db", w.source_level_db)?,
        estop_pressed: w
            .estop_pressed
            .unwrap_or(keys::key("world.estop_pressed").flag()),
        sources: super::super::sources::world_sources(
            &w,
            room.as_ref(),
            or_default(path, "world.tone_hz", w.tone_hz)?,
            or_default(path, "world.seed", w.seed)?,
            path,
        )?,
        ego_noise: super::super::sources::ego_noise(
            &w,
            or_default(path, "world.tone_hz", w.tone_hz)?,
            or_default(path, "world.seed", w.seed)?,
            path,
        )?,
        room,
        room_name,
    };
    Ok(world)
}
