//! `[convoy]`: a convoy of daemons over ROS 2. Each robot plays its own code from its
//! speaker for the one behind and follows the one ahead by its code, the robots' poses
//! shared in one `map` frame through their transforms.

use std::path::Path;
use std::time::Duration;

use super::ears::EarsSource;
use super::ros2::{resolve_ros_name, valid_namespace, Ros2Config};
use super::{check, or_default, range_error, ConfigError};
use crate::config::raw::{RawConvoy, RawLeader};

/// The most robots a convoy over ROS 2 holds: the head and five followers (as `course
/// --convoy`).
pub const MAX_ROBOTS: usize = earshot_sim::world::MAX_CONVOY + 1;

/// The validated `[convoy]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvoyConfig {
    /// The robots' namespaces, the head first.
    pub chain: Vec<String>,
    /// This robot's place in the chain (0: the head).
    pub own: usize,
    /// The code the head plays.
    pub code: u16,
    /// The speakers' level, dB at 1 m on axis (`None`: the world's source level).
    pub speaker_level_db: Option<f64>,
    /// This robot's start in `map`: x m, y m, heading deg.
    pub start_in_map: (f64, f64, f64),
    /// How long a follower waits for the robot ahead's first pose.
    pub wait: Duration,
    /// A follower may run unattended on a shared network without DDS Security.
    pub allow_insecure: bool,
}

impl ConvoyConfig {
    /// The code robot `j` of the chain plays.
    pub fn code_of(&self, j: usize) -> u16 {
        self.code + j as u16
    }

    /// The robot this one follows (its predecessor), `None` for the head.
    pub fn ahead(&self) -> Option<usize> {
        self.own.checked_sub(1)
    }

    /// This robot's start in `map`.
    pub fn start_pose(&self) -> earshot_base::Pose2 {
        let (x_m, y_m, deg) = self.start_in_map;
        earshot_base::Pose2 {
            x_m,
            y_m,
            yaw_rad: deg.to_radians(),
        }
    }

    /// Puts a run's world in `map`: the robot at its start there, a room with its corner at
    /// map's origin; the head's course moved with its start frame into `map`, a follower's
    /// leader (the robot ahead, until it is heard) standing one formation distance ahead.
    pub fn place(&self, w: &mut earshot_sim::WorldConfig, room: Option<earshot_sim::RoomConfig>) {
        use earshot_sim::{compose, relative};
        let start = self.start_pose();
        match self.ahead() {
            Some(_) => {
                let l = compose(
                    start,
                    earshot_base::Pose2 {
                        x_m: w.formation_distance_m,
                        ..Default::default()
                    },
                );
                w.leader = earshot_sim::LeaderPath::Stationary {
                    x_m: l.x_m,
                    y_m: l.y_m,
                    yaw_deg: l.yaw_rad.to_degrees(),
                };
            }
            None => {
                let robot = earshot_sim::Leader::new(w.leader.clone())
                    .map(|l| earshot_sim::world::follower_start(w, &l))
                    .unwrap_or_default();
                let at = compose(start, relative(robot, earshot_base::Pose2::default()));
                w.leader = w.leader.moved(at);
            }
        }
        w.follower_start = Some(self.start_in_map);
        w.acoustics.room = room.map(|r| earshot_sim::RoomConfig {
            origin_m: (0.0, 0.0),
            ..r
        });
    }

    /// Whether anyone on the network could lead this robot: a follower on a network other
    /// than loopback with no DDS Security, so any participant may publish the robot
    /// ahead's transforms.
    pub fn open_to_the_network(&self, ros2: &Ros2Config) -> bool {
        self.ahead().is_some() && ros2.enabled && !ros2.localhost_only && ros2.security.is_none()
    }

    /// The tf topic robot `j` publishes on, when the robots name it as `tf_as_given`.
    pub fn tf_topic_of(&self, j: usize, tf_as_given: &str) -> String {
        resolve_ros_name(&self.chain[j], tf_as_given).unwrap_or_else(|| "/tf".into())
    }
}

/// The parts of the rest of the config `[convoy]` is checked against.
pub(super) struct Context<'a> {
    pub ros2: &'a Ros2Config,
    pub source: &'a EarsSource,
    pub signal: &'a earshot_sim::Signal,
    pub listen_for: Option<u16>,
    pub leader: &'a RawLeader,
    pub room: Option<earshot_sim::RoomConfig>,
}

/// Validates `[convoy]` (absent: no convoy, and then `leader.follow` is refused).
pub(super) fn convoy(
    raw: Option<&RawConvoy>,
    cx: Context<'_>,
    path: &Path,
) -> Result<Option<ConvoyConfig>, ConfigError> {
    let range =
        |key: &'static str, value: String, allowed: &str| range_error(path, key, value, allowed);
    let Some(raw) = raw else {
        if let Some(f) = &cx.leader.follow {
            return Err(range(
                "leader.follow",
                format!("{f:?}"),
                "only in a convoy: give [convoy] chain (the robots' namespaces, the head \
                 first) with this robot's namespace after the one it follows",
            ));
        }
        return Ok(None);
    };
    let chain = raw.chain.clone().unwrap_or_default();
    let shown = format!("{chain:?}");
    if chain.is_empty() || chain.len() > MAX_ROBOTS {
        return Err(range(
            "convoy.chain",
            shown,
            &format!("1 to {MAX_ROBOTS} namespaces, the head first"),
        ));
    }
    if let Some(bad) = chain.iter().find(|n| !valid_namespace(n) || *n == "/") {
        return Err(range(
            "convoy.chain",
            format!("{bad:?}"),
            "namespaces \"/name[/name…]\", one per robot (each robot's [ros2] namespace)",
        ));
    }
    for (i, n) in chain.iter().enumerate() {
        if chain[..i].contains(n) {
            return Err(range(
                "convoy.chain",
                shown,
                &format!(
                    "each robot once: {n:?} is listed twice, so two robots would play one code"
                ),
            ));
        }
    }
    if !cx.ros2.enabled {
        return Err(range(
            "ros2.enabled",
            "false".into(),
            "true with [convoy]: the robots share their poses over ROS 2",
        ));
    }
    let Some(own) = chain.iter().position(|n| *n == cx.ros2.namespace) else {
        return Err(range(
            "ros2.namespace",
            format!("{:?}", cx.ros2.namespace),
            &format!("one of convoy.chain {shown}: the robot's own place in the convoy"),
        ));
    };
    if *cx.source != EarsSource::Virtual {
        return Err(range(
            "ears.source",
            format!("{:?}", cx.source),
            "\"virtual\" in a convoy over ROS 2 (each robot hears the others' codes from \
             their published poses)",
        ));
    }
    let code = or_default(path, "convoy.code", raw.code)?;
    let last = u32::from(code) + chain.len() as u32 - 1;
    if last > u32::from(earshot_ears::code::MAX_CODE) {
        return Err(range(
            "convoy.code",
            code.to_string(),
            &format!(
                "at most {} for {} robots (the last plays code + {})",
                earshot_ears::code::MAX_CODE + 1 - chain.len() as u16,
                chain.len(),
                chain.len() - 1
            ),
        ));
    }
    let start = raw.start_in_map.ok_or_else(|| {
        range(
            "convoy.start_in_map",
            "absent".into(),
            "[x m, y m, heading deg]: where this robot stands in the shared map frame",
        )
    })?;
    if start.iter().any(|v| !v.is_finite() || v.abs() > 1e4) {
        return Err(range(
            "convoy.start_in_map",
            format!("{start:?}"),
            "[x m, y m, heading deg], each finite and within ±10000",
        ));
    }
    if let Some(room) = cx.room {
        let ((x0, x1), (y0, y1)) = room.extent();
        let m = earshot_sim::robot::BODY_RADIUS_M;
        if start[0] < x0 + m || start[0] > x1 - m || start[1] < y0 + m || start[1] > y1 - m {
            return Err(range(
                "convoy.start_in_map",
                format!("{start:?}"),
                &format!(
                    "inside the room ({x0:.2}…{x1:.2}, {y0:.2}…{y1:.2}) m by {m} m: the \
                     start line does not fit the room"
                ),
            ));
        }
    }
    let leader_path = super::leader::path_and_space(cx.leader, path)?.0;
    let cfg = ConvoyConfig {
        code,
        speaker_level_db: check(path, "convoy.speaker_level_db", raw.speaker_level_db)?,
        start_in_map: (start[0], start[1], start[2]),
        wait: Duration::from_secs_f64(or_default(path, "convoy.wait_s", raw.wait_s)?),
        allow_insecure: raw
            .allow_insecure
            .unwrap_or(super::super::keys::key("convoy.allow_insecure").flag()),
        own,
        chain,
    };
    if let (Some(room), None) = (cx.room, cfg.ahead()) {
        // The head's course, in map, inside the room.
        let mut w = earshot_sim::WorldConfig::default();
        if let Some(p) = leader_path {
            w.leader = p;
            w.follower_start = Some((0.0, 0.0, 0.0));
        }
        cfg.place(&mut w, Some(room));
        let ((x0, x1), (y0, y1)) = room.extent();
        let m = earshot_sim::robot::BODY_RADIUS_M;
        let points: Vec<(f64, f64)> = match &w.leader {
            earshot_sim::LeaderPath::Course { waypoints, .. } => waypoints.clone(),
            earshot_sim::LeaderPath::Stationary { x_m, y_m, .. } => vec![(*x_m, *y_m)],
            earshot_sim::LeaderPath::Script { start, .. } => vec![(start.0, start.1)],
        };
        if let Some((x, y)) = points
            .into_iter()
            .find(|&(x, y)| x < x0 + m || x > x1 - m || y < y0 + m || y > y1 - m)
        {
            return Err(range(
                "convoy.start_in_map",
                format!("{start:?}"),
                &format!(
                    "a start from which the head's course stays in the room ({x0:.2}…{x1:.2}, {y0:.2}…{y1:.2}) m: it passes ({x:.2}, {y:.2}) m"
                ),
            ));
        }
    }
    let mine = cfg.code_of(own);
    match cfg.ahead() {
        None => {
            if let Some(f) = &cx.leader.follow {
                return Err(range(
                    "leader.follow",
                    format!("{f:?}"),
                    "absent on the convoy's head (it follows its virtual course)",
                ));
            }
            if let earshot_sim::Signal::Code { code: c } = cx.signal {
                if (cfg.code..=last as u16).contains(c) {
                    return Err(range(
                        "leader.code",
                        c.to_string(),
                        &format!(
                            "a code no robot of the convoy plays (they play {}…{last})",
                            cfg.code
                        ),
                    ));
                }
            }
        }
        Some(a) => {
            let theirs = cfg.code_of(a);
            let ahead = &cfg.chain[a];
            if let Some(f) = cx.leader.follow.as_ref().filter(|f| *f != ahead) {
                return Err(range(
                    "leader.follow",
                    format!("{f:?}"),
                    &format!("{ahead:?}, the robot ahead of this one in convoy.chain"),
                ));
            }
            let l = cx.leader;
            if l.waypoints_m.is_some() || l.stand.is_some() || l.script.is_some() {
                return Err(range(
                    "leader.waypoints_m",
                    "a course".into(),
                    &format!(
                        "none on a convoy follower: its leader is the robot ahead, {ahead:?}, \
                         where it publishes its pose (remove leader.waypoints_m, stand, script)"
                    ),
                ));
            }
            if *cx.signal != (earshot_sim::Signal::Code { code: theirs }) {
                return Err(range(
                    "leader.signal",
                    format!("{:?}", cx.signal),
                    &format!(
                        "\"code\" with leader.code = {theirs}: what the robot ahead, {ahead:?}, \
                         plays"
                    ),
                ));
            }
            match cx.listen_for {
                Some(n) if n == theirs => {}
                Some(n) if n == mine => {
                    return Err(range(
                        "ears.listen_for",
                        n.to_string(),
                        &format!(
                            "{theirs}, the code of the robot ahead ({ahead:?}): {n} is this \
                             robot's own"
                        ),
                    ))
                }
                other => {
                    return Err(range(
                        "ears.listen_for",
                        other.map_or("absent".into(), |n| n.to_string()),
                        &format!("{theirs}, the code of the robot ahead ({ahead:?})"),
                    ))
                }
            }
        }
    }
    Ok(Some(cfg))
}
