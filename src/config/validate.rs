//! The validated configuration: units and ranges checked per table, then across tables
//! (what one table needs of another), before anything is opened. Errors name the file (or
//! the flag), the key and the allowed range.

use std::path::{Path, PathBuf};
use std::time::Duration;

use earshot_base::{profile, ClientConfig, Endpoint};

use super::raw::RawConfig;
use crate::core::action::{Cue, NetKind};
use crate::core::learn::trainset::Rules;

/// Where the ears listen.
#[derive(Debug, Clone, PartialEq)]
pub enum EarsSource {
    /// The simulated world's microphones (needs the emulator as the base).
    Sim,
    /// A sound card through cpal; `None` is the default input device.
    Cpal(Option<String>),
    /// The simulated world heard at the pose the base's odometry gives: a virtual leader
    /// for a real base (hardware in the loop).
    Virtual,
}

/// The validated `[ears]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EarsConfig {
    /// Where.
    pub source: EarsSource,
    /// Capture rate, Hz.
    pub sample_rate_hz: u32,
    /// Left and right channels.
    pub channels: (u16, u16),
    /// Band edges, Hz.
    pub band_hz: (f64, f64),
    /// Calibration profile, resolved against the config's folder.
    pub calibration: Option<PathBuf>,
    /// Level that reads 1.0, dB (else from the calibration, or the world in simulation).
    pub ref_db: Option<f64>,
    /// dB below it that reads 0.0.
    pub span_db: f64,
    /// Stale-ears limit.
    pub stale: Duration,
    /// Direction cues the controllers take beside ML, MR, in order (none: the paper's).
    pub cues: Vec<Cue>,
    /// The leader's code listened for (`None`: the band levels are ML, MR).
    pub listen_for: Option<u16>,
}

/// The validated `[learning]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnConfig {
    /// Network kind.
    pub kind: NetKind,
    /// The explorer's and the training sets' rules: robust, or the paper's as written.
    pub rules: Rules,
    /// Least exploration, s.
    pub explore_s: f64,
    /// Retrain on alarm.
    pub retrain: bool,
    /// Retrain window, s.
    pub recent_s: f64,
    /// Brief exploration, s.
    pub retrain_explore_s: f64,
    /// Library folder.
    pub library: PathBuf,
    /// Start from the library.
    pub start_from_library: bool,
    /// Robot name in the library.
    pub robot: Option<String>,
    /// Seed.
    pub seed: u64,
}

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
}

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

/// The validated `[emulator]` table: the built-in emulator's harder dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorConfig {
    /// Caps, latency.
    pub dynamics: earshot_sim::robot::Dynamics,
    /// Wheel speed multipliers (left, right).
    pub wheel_gain: (f64, f64),
    /// SIP period, s.
    pub sip_s: f64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            dynamics: Default::default(),
            wheel_gain: (1.0, 1.0),
            sip_s: 0.1,
        }
    }
}

impl EmulatorConfig {
    /// Applies these dynamics to an emulator (before it serves a link).
    pub fn apply(&self, emu: &earshot_sim::Emulator) {
        emu.with_robot(|r| {
            r.set_dynamics(self.dynamics);
            r.set_sip_cycle_s(self.sip_s);
        });
        let mut c = emu.with_robot(|r| r.conditions());
        c.wheel_gain = self.wheel_gain;
        emu.set_conditions(c);
    }
}

/// Where the base is.
#[derive(Debug, Clone, PartialEq)]
pub enum BasePort {
    /// A real link: serial device or TCP.
    Link(String),
    /// The built-in emulator of this profile, served on a pseudo-terminal so the real
    /// serial path runs.
    Emulator(String),
}

/// The validated `[base]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseConfig {
    /// Where the base is.
    pub port: BasePort,
    /// Fixed baud, or autobaud.
    pub baud: Option<u32>,
    /// Forced profile key.
    pub profile: Option<String>,
    /// Forward-speed cap, m/s.
    pub max_speed_m_s: Option<f64>,
    /// Turn-rate cap, deg/s.
    pub max_turn_rate_deg_s: Option<f64>,
    /// SIP staleness limit.
    pub sip_stale: Duration,
    /// Link silence limit.
    pub link_timeout: Duration,
    /// Host-side motion watchdog.
    pub command_timeout: Option<Duration>,
    /// Reconnect after a lost link.
    pub reconnect: bool,
    /// Enable motors after connect.
    pub enable_motors: bool,
}

impl Default for BaseConfig {
    fn default() -> Self {
        Self {
            port: BasePort::Emulator("p3dx".into()),
            baud: None,
            profile: None,
            max_speed_m_s: None,
            max_turn_rate_deg_s: None,
            sip_stale: Duration::from_millis(500),
            link_timeout: Duration::from_millis(2000),
            command_timeout: Some(Duration::from_millis(600)),
            reconnect: true,
            enable_motors: true,
        }
    }
}

/// The validated configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The robot base.
    pub base: BaseConfig,
    /// The ears.
    pub ears: EarsConfig,
    /// The learning lifecycle.
    pub learning: LearnConfig,
    /// The loop.
    pub run: RunConfig,
    /// The simulated world.
    pub world: SimWorldConfig,
    /// The leader.
    pub leader: LeaderConfig,
    /// The built-in emulator's dynamics.
    pub emulator: EmulatorConfig,
    /// ROS 2.
    pub ros2: Ros2Config,
    /// The live view.
    pub live: LiveConfig,
}

/// The validated `[live]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Viewers at once.
    pub max_viewers: usize,
    /// Web origins let in (clients without an `Origin` header always are).
    pub allowed_origins: Vec<String>,
}

impl LiveConfig {
    fn from_raw(r: Option<crate::config::raw::RawLive>, path: &Path) -> Result<Self, ConfigError> {
        let r = r.unwrap_or_default();
        let allowed_origins = r
            .allowed_origins
            .unwrap_or_else(|| vec!["https://app.foxglove.dev".into()]);
        for o in &allowed_origins {
            let ok = (o.starts_with("https://") || o.starts_with("http://"))
                && !o.ends_with('/')
                && !o.contains(char::is_whitespace);
            if !ok {
                return Err(ConfigError::Range {
                    path: path.to_path_buf(),
                    key: "live.allowed_origins",
                    value: format!("{o:?}"),
                    allowed: "web origins, scheme and host without a path: \
                              \"https://app.foxglove.dev\""
                        .into(),
                });
            }
        }
        Ok(LiveConfig {
            max_viewers: check(path, "live.max_viewers", r.max_viewers, 1, 1000, "")?.unwrap_or(8)
                as usize,
            allowed_origins,
        })
    }
}

/// The validated `[ros2]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Config {
    /// Publish and subscribe over DDS.
    pub enabled: bool,
    /// The DDS domain (ROS_DOMAIN_ID), 0–232.
    pub domain_id: u16,
    /// The node's namespace, absolute (`/` or `/a/b`).
    pub namespace: String,
    /// The node's name.
    pub node_name: String,
    /// Prefix of every frame id (empty, or ending in `/`).
    pub frame_prefix: String,
    /// Loopback only.
    pub localhost_only: bool,
    /// How long a teleop command holds.
    pub cmd_vel_timeout: Duration,
    /// Subscribe to `cmd_vel` (teleop) at all.
    pub teleop: bool,
    /// Teleop's top speed, forward and backward, m/s (`None`: the run's top speed).
    pub teleop_max_speed_m_s: Option<f64>,
    /// Teleop's top turn rate, deg/s (`None`: the run's turn rate).
    pub teleop_max_turn_deg_s: Option<f64>,
    /// Teleop may run unattended on a shared network without DDS security.
    pub allow_insecure_teleop: bool,
    /// DDS Security (SROS 2): the enclave the node joins the domain with.
    pub security: Option<Ros2Security>,
    /// Topic names, resolved: absolute, under the namespace unless given absolute.
    pub topics: Ros2Topics,
}

/// An SROS 2 enclave: where its credentials are, checked to be all there.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Security {
    /// The keystore (resolved against the config file's folder).
    pub keystore: PathBuf,
    /// The enclave's ROS name (`/earshot`).
    pub enclave: String,
    /// `keystore/enclaves/<enclave>`: the files DDS Security reads.
    pub dir: PathBuf,
}

/// The files an SROS 2 enclave holds that DDS Security's builtin plugins read (the names
/// `rmw_dds_common` gives them).
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

impl Ros2Security {
    /// ROS 2's own switches, as rcl reads them, when the file has no `[ros2] security`:
    /// `ROS_SECURITY_ENABLE=true` with `ROS_SECURITY_KEYSTORE` and
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE` join with that enclave. Under
    /// `ROS_SECURITY_STRATEGY=Enforce` a keystore or enclave that is not there is a
    /// configuration mistake (rcl refuses to start such a node); otherwise (`Permissive`)
    /// the node joins without security, and says so.
    fn from_env(
        path: &Path,
        var: impl Fn(&str) -> Option<String>,
    ) -> Result<Option<Self>, ConfigError> {
        if var("ROS_SECURITY_ENABLE").as_deref() != Some("true") {
            return Ok(None);
        }
        let enforce = var("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce");
        let found = match (
            var("ROS_SECURITY_KEYSTORE"),
            var("ROS_SECURITY_ENCLAVE_OVERRIDE"),
        ) {
            (Some(k), Some(e)) if !k.is_empty() => {
                // Relative to where earshot was started, as for any ROS 2 node.
                let keystore = std::env::current_dir()
                    .map(|d| d.join(&k))
                    .unwrap_or_else(|_| k.clone().into());
                Self::from_raw(
                    crate::config::raw::RawRos2Security {
                        keystore: Some(keystore.display().to_string()),
                        enclave: Some(e),
                    },
                    path,
                    true,
                )
            }
            (k, _) => Err(ConfigError::Usage(format!(
                "ROS_SECURITY_ENABLE=true but {} is not set: set it (and \
                 ROS_SECURITY_ENCLAVE_OVERRIDE=/earshot), or `[ros2] security = {{ keystore \
                 = \"DIR\", enclave = \"/earshot\" }}` in {}",
                if k.is_none_or(|k| k.is_empty()) {
                    "ROS_SECURITY_KEYSTORE"
                } else {
                    "ROS_SECURITY_ENCLAVE_OVERRIDE"
                },
                path.display()
            ))),
        };
        match found {
            Ok(s) => Ok(Some(s)),
            Err(e) if enforce => Err(e),
            Err(e) => {
                tracing::warn!(
                    "ROS_SECURITY_STRATEGY is not Enforce: joining without DDS Security ({e})"
                );
                Ok(None)
            }
        }
    }

    fn from_raw(
        r: crate::config::raw::RawRos2Security,
        path: &Path,
        check_files: bool,
    ) -> Result<Self, ConfigError> {
        let range = |key: &'static str, value: String, allowed: &str| ConfigError::Range {
            path: path.to_path_buf(),
            key,
            value,
            allowed: allowed.into(),
        };
        let keystore = match r.keystore {
            Some(k) if !k.is_empty() => k,
            _ => {
                return Err(range(
                    "ros2.security.keystore",
                    "missing".into(),
                    "the SROS 2 keystore's folder (`ros2 security create_keystore DIR`)",
                ))
            }
        };
        let enclave = r.enclave.unwrap_or_default();
        if resolve_ros_name("/", &enclave).as_deref() != Some(enclave.as_str()) {
            return Err(range(
                "ros2.security.enclave",
                format!("{enclave:?}"),
                "an absolute ROS name, \"/earshot\" or \"/fleet/follower1\"",
            ));
        }
        let keystore = path.parent().unwrap_or(Path::new(".")).join(keystore);
        let dir = keystore.join("enclaves").join(&enclave[1..]);
        if check_files {
            for f in ENCLAVE_FILES {
                let file = dir.join(f);
                if !file.is_file() {
                    return Err(ConfigError::Keystore {
                        path: path.to_path_buf(),
                        file,
                        fix: format!(
                            "make the enclave with `ros2 security create_enclave {} {enclave}` \
                             (or fix ros2.security.keystore / ros2.security.enclave)",
                            keystore.display()
                        ),
                    });
                }
            }
        }
        Ok(Ros2Security {
            keystore,
            enclave,
            dir,
        })
    }
}

/// The ROS 2 topics, each an absolute ROS name.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Topics {
    /// `nav_msgs/Odometry`.
    pub odom: String,
    /// `tf2_msgs/TFMessage`.
    pub tf: String,
    /// `std_msgs/Float64MultiArray`.
    pub ears: String,
    /// `std_msgs/String` (JSON).
    pub state: String,
    /// `geometry_msgs/Twist`, subscribed.
    pub cmd_vel: String,
}

/// A ROS name resolved against `namespace`: `/a/b` as it is, `a/b` under the namespace.
/// `None` when it is not a ROS name (tokens of letters, digits and `_`, a letter or `_`
/// first, no `__`, no empty token).
pub fn resolve_ros_name(namespace: &str, name: &str) -> Option<String> {
    let (abs, rel) = match name.strip_prefix('/') {
        Some(r) => (true, r),
        None => (false, name),
    };
    if rel.is_empty() || !rel.split('/').all(ros_token) {
        return None;
    }
    Some(if abs || namespace == "/" {
        format!("/{rel}")
    } else {
        format!("{namespace}/{rel}")
    })
}

/// A ROS name token: a letter or `_` first, then letters, digits, `_`, no `__`.
fn ros_token(t: &str) -> bool {
    t.chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !t.contains("__")
}

impl Ros2Config {
    fn from_raw(r: Option<crate::config::raw::RawRos2>, path: &Path) -> Result<Self, ConfigError> {
        let range = |key: &'static str, value: String, allowed: &str| ConfigError::Range {
            path: path.to_path_buf(),
            key,
            value,
            allowed: allowed.into(),
        };
        let r = r.unwrap_or_default();
        let enabled = r.enabled.unwrap_or(false);
        if enabled && !cfg!(feature = "ros2") {
            return Err(range(
                "ros2.enabled",
                "true".into(),
                "false in this build: it was built without ROS 2; build with \
                 `cargo build --release --features ros2`",
            ));
        }
        let namespace = r.namespace.unwrap_or_else(|| "/".into());
        let ok = namespace == "/"
            || (namespace.starts_with('/')
                && !namespace.ends_with('/')
                && namespace[1..].split('/').all(ros_token));
        if !ok {
            return Err(range(
                "ros2.namespace",
                format!("{namespace:?}"),
                "\"/\" or \"/name[/name…]\", each name a letter or _ then letters, digits, _",
            ));
        }
        let node_name = r.node_name.unwrap_or_else(|| "earshot".into());
        if !ros_token(&node_name) {
            return Err(range(
                "ros2.node_name",
                format!("{node_name:?}"),
                "a letter or _ then letters, digits, _",
            ));
        }
        let frame_prefix = match r.frame_prefix {
            Some(p)
                if p.is_empty()
                    || (p.ends_with('/') && p[..p.len() - 1].split('/').all(ros_token)) =>
            {
                p
            }
            Some(p) => {
                return Err(range(
                    "ros2.frame_prefix",
                    format!("{p:?}"),
                    "\"\" or names ending in \"/\" (\"follower1/\")",
                ))
            }
            None if namespace == "/" => String::new(),
            None => format!("{}/", &namespace[1..]),
        };
        let topic = |key: &'static str, v: Option<String>, default: &str| {
            let v = v.unwrap_or_else(|| default.into());
            resolve_ros_name(&namespace, &v).ok_or_else(|| {
                range(
                    key,
                    format!("{v:?}"),
                    "a ROS name: \"name[/name…]\" (under the namespace) or \"/name[/name…]\"",
                )
            })
        };
        let topics = Ros2Topics {
            odom: topic("ros2.odom_topic", r.odom_topic, "odom")?,
            tf: topic("ros2.tf_topic", r.tf_topic, "tf")?,
            ears: topic("ros2.ears_topic", r.ears_topic, "earshot/ears")?,
            state: topic("ros2.state_topic", r.state_topic, "earshot/state")?,
            cmd_vel: topic("ros2.cmd_vel_topic", r.cmd_vel_topic, "cmd_vel")?,
        };
        Ok(Ros2Config {
            topics,
            enabled,
            domain_id: check(path, "ros2.domain_id", r.domain_id, 0, 232, "")?.unwrap_or(0),
            namespace,
            node_name,
            frame_prefix,
            localhost_only: r.localhost_only.unwrap_or(false),
            cmd_vel_timeout: Duration::from_millis(
                check(
                    path,
                    "ros2.cmd_vel_timeout_ms",
                    r.cmd_vel_timeout_ms,
                    50,
                    10_000,
                    "ms",
                )?
                .unwrap_or(500),
            ),
            teleop: r.teleop.unwrap_or(false),
            teleop_max_speed_m_s: check(
                path,
                "ros2.teleop_max_speed_m_s",
                r.teleop_max_speed_m_s,
                0.0,
                2.0,
                "m/s",
            )?,
            teleop_max_turn_deg_s: check(
                path,
                "ros2.teleop_max_turn_deg_s",
                r.teleop_max_turn_deg_s,
                0.0,
                500.0,
                "deg/s",
            )?,
            allow_insecure_teleop: r.allow_insecure_teleop.unwrap_or(false),
            security: match r.security {
                Some(s) => Some(Ros2Security::from_raw(s, path, enabled)?),
                None if enabled => Ros2Security::from_env(path, |k| std::env::var(k).ok())?,
                None => None,
            },
        })
    }

    /// Whether anyone on the network could drive the robot: teleop on, over a network
    /// other than loopback, with no DDS security.
    pub fn teleop_is_open_to_the_network(&self) -> bool {
        self.enabled && self.teleop && !self.localhost_only && self.security.is_none()
    }
}

impl Default for Config {
    /// Every key at its default (an empty file).
    fn default() -> Self {
        Config::parse("", Path::new("<defaults>")).expect("the defaults are valid")
    }
}

/// The embedded default, `configs/sim.toml`: the simulated world over the emulator.
pub const SIM_TOML: &str = include_str!("../../configs/sim.toml");

/// A configuration error: the file, the key, and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax or an unknown/mistyped key (serde's message names it and the line).
    #[error("config file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value outside its range.
    #[error("config file {path}: key `{key}` = {value} is out of range; allowed: {allowed}")]
    Range {
        /// The file.
        path: PathBuf,
        /// The dotted key.
        key: &'static str,
        /// The value given.
        value: String,
        /// The allowed range or set.
        allowed: String,
    },
    /// A flag's value outside its key's range: the same check as the file's.
    #[error("{flag} (key `{key}`) = {value} is out of range; allowed: {allowed}")]
    Flag {
        /// The flag, as typed (`--explore-s`).
        flag: &'static str,
        /// The dotted key it overrides.
        key: &'static str,
        /// The value given.
        value: String,
        /// The allowed range or set.
        allowed: String,
    },
    /// Flags that do not fit the config or each other (`--fast` with a sound card).
    #[error("{0}")]
    Usage(String),
    /// An SROS 2 enclave that lacks a file DDS Security needs.
    #[error("config file {path}: [ros2] security: {} is missing; {fix}", file.display())]
    Keystore {
        /// The config file.
        path: PathBuf,
        /// The missing file.
        file: PathBuf,
        /// How to make it.
        fix: String,
    },
    /// The calibration profile `[ears] calibration` names cannot be used.
    #[error("[ears] calibration")]
    Calibration(#[source] crate::store::StoreError),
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
fn leader_path(
    l: &crate::config::raw::RawLeader,
    path: &Path,
) -> Result<Option<earshot_sim::LeaderPath>, ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| ConfigError::Range {
        path: path.to_path_buf(),
        key,
        value,
        allowed: allowed.into(),
    };
    let speed = check(path, "leader.speed_m_s", l.speed_m_s, 0.05, 2.0, "m/s")?;
    let turn = check(
        path,
        "leader.turn_rate_deg_s",
        l.turn_rate_deg_s,
        5.0,
        180.0,
        "deg/s",
    )?;
    let laps = check(path, "leader.laps", l.laps, 1, 100, "")?;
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

fn check<T: PartialOrd + std::fmt::Display + Copy>(
    path: &Path,
    key: &'static str,
    v: Option<T>,
    lo: T,
    hi: T,
    unit: &str,
) -> Result<Option<T>, ConfigError> {
    match v {
        Some(x) if !(x >= lo && x <= hi) => Err(ConfigError::Range {
            path: path.to_path_buf(),
            key,
            value: x.to_string(),
            allowed: format!("{lo}..={hi} {unit}"),
        }),
        v => Ok(v),
    }
}

impl Config {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates config text; `path` is used in messages.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        Self::validate(RawConfig::parse(text, path)?, path)
    }

    /// Validates a raw config: each table's ranges, then what the tables need of each
    /// other, so a mismatch is found before any port or device is opened.
    pub fn validate(raw: RawConfig, path: &Path) -> Result<Config, ConfigError> {
        let b = raw.base.unwrap_or_default();
        let d = BaseConfig::default();
        let port = match b.port.as_deref() {
            None => d.port,
            Some(p) => parse_port(p).map_err(|why| ConfigError::Range {
                path: path.to_path_buf(),
                key: "base.port",
                value: format!("{p:?}"),
                allowed: why,
            })?,
        };
        if let Some(key) = &b.profile {
            if profile::by_key(key).is_none() {
                return Err(ConfigError::Range {
                    path: path.to_path_buf(),
                    key: "base.profile",
                    value: format!("{key:?}"),
                    allowed: profile::keys(),
                });
            }
        }
        let baud = match check(path, "base.baud", b.baud, 0, 4_000_000, "baud")? {
            Some(0) | None => None,
            Some(n) if n < 300 => {
                return Err(ConfigError::Range {
                    path: path.to_path_buf(),
                    key: "base.baud",
                    value: n.to_string(),
                    allowed: "0 (autobaud) or 300..=4000000 baud".into(),
                })
            }
            b => b,
        };
        let ms = |v: Option<u64>| v.map(Duration::from_millis);
        let range = |key: &'static str, value: String, allowed: &str| ConfigError::Range {
            path: path.to_path_buf(),
            key,
            value,
            allowed: allowed.into(),
        };
        // The room and the leader's signal first: the signal sets the ears' default band.
        let (room, room_name) = match raw.world.as_ref().and_then(|w| w.room.as_ref()) {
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
                        let surfaces = earshot_sim::room::surfaces_of(walls, floor, ceiling)
                            .map_err(|m| range("world.room.walls", "the materials".into(), &m))?;
                        Some(room.with_surfaces(surfaces))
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
        let tone_hz = raw.world.as_ref().and_then(|w| w.tone_hz).unwrap_or(2000.0);
        let signal_name = raw
            .leader
            .as_ref()
            .and_then(|l| l.signal.clone())
            .unwrap_or_else(|| if room.is_some() { "wide-noise" } else { "tone" }.into());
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
        // Heard in its own band unless `[ears]` says otherwise (the tone: ±10 %, 1800–2200).
        let band_default = match signal {
            earshot_sim::Signal::Tone => (1800.0, 2200.0),
            s => s.band_hz(tone_hz),
        };
        let e = raw.ears.unwrap_or_default();
        let source = match e.source.as_deref() {
            None | Some("sim") => EarsSource::Sim,
            Some("cpal") => EarsSource::Cpal(e.device.clone()),
            Some("virtual") => EarsSource::Virtual,
            Some(other) => {
                return Err(range(
                    "ears.source",
                    format!("{other:?}"),
                    "\"sim\", \"cpal\" or \"virtual\"",
                ))
            }
        };
        let low = check(
            path,
            "ears.band_low_hz",
            e.band_low_hz,
            20.0,
            20_000.0,
            "Hz",
        )?
        .unwrap_or(band_default.0);
        let high = check(
            path,
            "ears.band_high_hz",
            e.band_high_hz,
            20.0,
            20_000.0,
            "Hz",
        )?
        .unwrap_or(band_default.1);
        if high <= low {
            return Err(range(
                "ears.band_high_hz",
                high.to_string(),
                &format!("above ears.band_low_hz = {low} Hz"),
            ));
        }
        let rate = check(
            path,
            "ears.sample_rate_hz",
            e.sample_rate_hz,
            8000,
            192_000,
            "Hz",
        )?
        .unwrap_or(48_000);
        if high >= f64::from(rate) / 2.0 {
            return Err(range(
                "ears.band_high_hz",
                high.to_string(),
                &format!("below half of ears.sample_rate_hz ({} Hz)", rate / 2),
            ));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let ears = EarsConfig {
            source: source.clone(),
            sample_rate_hz: rate,
            channels: (
                check(path, "ears.left_channel", e.left_channel, 0, 63, "")?.unwrap_or(0),
                check(path, "ears.right_channel", e.right_channel, 0, 63, "")?.unwrap_or(1),
            ),
            band_hz: (low, high),
            calibration: e
                .calibration
                .as_ref()
                .filter(|c| !c.is_empty())
                .map(|c| dir.join(c)),
            ref_db: check(path, "ears.ref_db", e.ref_db, -200.0, 50.0, "dB")?,
            span_db: check(path, "ears.span_db", e.span_db, 10.0, 150.0, "dB")?.unwrap_or(60.0),
            stale: ms(check(path, "ears.stale_ms", e.stale_ms, 50, 2000, "ms")?)
                .unwrap_or(Duration::from_millis(300)),
            // A signal with a band to split gets the sub-band balance beside ML, MR (what
            // kept the learners in formation in the rooms, docs/experiments.md, "Following in a room");
            // the paper's tone, and the paper's rules, keep the paper's inputs.
            listen_for: e.listen_for,
            cues: e.cues.clone().unwrap_or_else(|| {
                let paper = raw.learning.as_ref().and_then(|l| l.rules) == Some(Rules::Paper);
                // Listening for a code, ML and MR are the leader's own: the band's
                // sub-band balance would bring every other sound back in.
                if signal == earshot_sim::Signal::Tone || paper || e.listen_for.is_some() {
                    Vec::new()
                } else {
                    vec![Cue::Subband]
                }
            }),
        };
        for (i, c) in ears.cues.iter().enumerate() {
            if ears.cues[..i].contains(c) {
                return Err(range(
                    "ears.cues",
                    format!(
                        "{:?}",
                        ears.cues.iter().map(|c| c.name()).collect::<Vec<_>>()
                    ),
                    &format!("each cue once: {}", Cue::names()),
                ));
            }
        }
        if let Some(n) = ears.listen_for {
            earshot_ears::code::check_code(n).map_err(|_| {
                range(
                    "ears.listen_for",
                    n.to_string(),
                    &format!("a code number, 1..={}", earshot_ears::code::MAX_CODE),
                )
            })?;
            if ears.sample_rate_hz != earshot_ears::code::CODE_RATE_HZ {
                return Err(range(
                    "ears.sample_rate_hz",
                    ears.sample_rate_hz.to_string(),
                    &format!(
                        "{} Hz with ears.listen_for (the codes' rate)",
                        earshot_ears::code::CODE_RATE_HZ
                    ),
                ));
            }
            if matches!(source, EarsSource::Sim | EarsSource::Virtual)
                && signal != (earshot_sim::Signal::Code { code: n })
            {
                return Err(range(
                    "ears.listen_for",
                    n.to_string(),
                    &format!(
                        "the code the simulated leader plays: set [leader] signal = \"code\" \
                         and code = {n}"
                    ),
                ));
            }
        }
        if let Some(c) = ears.cues.iter().find(|c| c.needs_code()) {
            if ears.listen_for.is_none() {
                return Err(range(
                    "ears.cues",
                    format!("{:?}", c.name()),
                    "code cues only with ears.listen_for = N",
                ));
            }
        }
        if matches!(source, EarsSource::Cpal(_))
            && ears.ref_db.is_none()
            && ears.calibration.is_none()
        {
            return Err(range(
                "ears.calibration",
                "absent".into(),
                "a calibration profile (run `earshot calibrate`) or ears.ref_db for a sound card",
            ));
        }
        let l = raw.learning.unwrap_or_default();
        let kind = l.kind.unwrap_or(NetKind::Reactive);
        let rules = l.rules.unwrap_or(Rules::Robust);
        if rules == Rules::Paper && !ears.cues.is_empty() {
            return Err(range(
                "ears.cues",
                format!(
                    "{:?}",
                    ears.cues.iter().map(|c| c.name()).collect::<Vec<_>>()
                ),
                "none with learning.rules = \"paper\" (the paper's networks take ML, MR alone): \
                 remove ears.cues or set learning.rules = \"robust\"",
            ));
        }
        let learning = LearnConfig {
            kind,
            rules,
            explore_s: check(path, "learning.explore_s", l.explore_s, 1.0, 3600.0, "s")?
                .unwrap_or(180.0),
            retrain: l.retrain.unwrap_or(true),
            recent_s: check(path, "learning.recent_s", l.recent_s, 10.0, 3600.0, "s")?
                .unwrap_or(120.0),
            retrain_explore_s: check(
                path,
                "learning.retrain_explore_s",
                l.retrain_explore_s,
                0.0,
                600.0,
                "s",
            )?
            .unwrap_or(10.0),
            library: PathBuf::from(l.library.unwrap_or_else(|| "library".into())),
            start_from_library: l.start_from_library.unwrap_or(true),
            robot: l.robot,
            seed: l.seed.unwrap_or(1),
        };
        let r = raw.run.unwrap_or_default();
        let unit =
            |key: &'static str, v: Option<f64>| check(path, key, v, 0.0, 1.0, "(normalized level)");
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
        if matches!(source, EarsSource::Cpal(_))
            && (governor_levels.is_none() || observer_band.is_none())
        {
            return Err(range("run.far_level", "absent".into(), "run.far_level, run.stop_level and run.observer_band for real ears (the calibration's range step gives them)"));
        }
        let run = RunConfig {
            tick: ms(check(path, "run.tick_ms", r.tick_ms, 20, 1000, "ms")?)
                .unwrap_or(Duration::from_millis(100)),
            turn_rate_deg_s: check(
                path,
                "run.turn_rate_deg_s",
                r.turn_rate_deg_s,
                1.0,
                180.0,
                "deg/s",
            )?
            .unwrap_or(30.0),
            max_forward_m_s: check(
                path,
                "run.max_forward_m_s",
                r.max_forward_m_s,
                0.0,
                2.0,
                "m/s",
            )?
            .unwrap_or(0.45),
            governor_levels,
            observer_band,
            balance_tolerance: check(
                path,
                "run.balance_tolerance",
                r.balance_tolerance,
                0.0,
                1.0,
                "(normalized)",
            )?
            .unwrap_or(0.04),
            out_dir: PathBuf::from(r.out_dir.unwrap_or_else(|| "runs".into())),
            memory_file_max_bytes: (check(
                path,
                "run.memory_file_max_mb",
                r.memory_file_max_mb,
                0.01,
                10_000.0,
                "MB",
            )?
            .unwrap_or(64.0)
                * 1e6) as u64,
            telemetry_file_max_bytes: (check(
                path,
                "run.telemetry_file_max_mb",
                r.telemetry_file_max_mb,
                0.01,
                10_000.0,
                "MB",
            )?
            .unwrap_or(64.0)
                * 1e6) as u64,
            mcap_file_max_bytes: (check(
                path,
                "run.mcap_file_max_mb",
                r.mcap_file_max_mb,
                0.01,
                100_000.0,
                "MB",
            )?
            .unwrap_or(256.0)
                * 1e6) as u64,
            // An hour: the writer keeps every chunk's index (a chunk a second) in memory
            // until the file closes, so a file's age bounds the daemon's memory.
            mcap_file_max_s: check(
                path,
                "run.mcap_file_max_s",
                r.mcap_file_max_s,
                10.0,
                86_400.0,
                "s",
            )?
            .unwrap_or(3600.0),
            rotated_files_keep: check(
                path,
                "run.rotated_files_keep",
                r.rotated_files_keep,
                1,
                100_000,
                "files",
            )?
            .unwrap_or(16),
            // Listening for a code, the watch looks for steps in the total field's band
            // levels, not in the direct sound's (see `EarWatch::observe`).
            ear_step_db: check(path, "run.ear_step_db", r.ear_step_db, 0.0, 20.0, "dB")?
                .unwrap_or(3.0),
            inaudible_below_band_db: check(
                path,
                "run.inaudible_below_band_db",
                r.inaudible_below_band_db,
                0.0,
                40.0,
                "dB",
            )?
            .unwrap_or(20.0),
            inaudible_hold: ms(check(
                path,
                "run.inaudible_hold_ms",
                r.inaudible_hold_ms,
                100,
                60_000,
                "ms",
            )?)
            .unwrap_or(Duration::from_secs(2)),
        };
        let w = raw.world.unwrap_or_default();
        let world = SimWorldConfig {
            leader_wait_s: check(
                path,
                "world.leader_wait_s",
                w.leader_wait_s,
                0.0,
                3600.0,
                "s",
            )?
            .unwrap_or(200.0),
            seed: w.seed.unwrap_or(1),
            ear_gain_db: (
                check(
                    path,
                    "world.left_ear_gain_db",
                    w.left_ear_gain_db,
                    -40.0,
                    40.0,
                    "dB",
                )?
                .unwrap_or(0.0),
                check(
                    path,
                    "world.right_ear_gain_db",
                    w.right_ear_gain_db,
                    -40.0,
                    40.0,
                    "dB",
                )?
                .unwrap_or(0.0),
            ),
            tone_hz: check(path, "world.tone_hz", w.tone_hz, 100.0, 10_000.0, "Hz")?
                .unwrap_or(2000.0),
            leader_silent: w.leader_silent.unwrap_or(false),
            leader_plays: match &w.leader_plays {
                None => None,
                Some(name) => Some(
                    earshot_sim::Signal::named(name, w.tone_hz.unwrap_or(2000.0)).ok_or_else(
                        || ConfigError::Range {
                            path: path.to_path_buf(),
                            key: "world.leader_plays",
                            value: format!("{name:?}"),
                            allowed: earshot_sim::Signal::NAMES.join(", "),
                        },
                    )?,
                ),
            },
            swap_channels: w.swap_channels.unwrap_or(false),
            source_level_db: check(
                path,
                "world.source_level_db",
                w.source_level_db,
                -120.0,
                40.0,
                "dB at 1 m",
            )?,
            estop_pressed: w.estop_pressed.unwrap_or(false),
            sources: super::sources::world_sources(
                &w,
                room.as_ref(),
                w.tone_hz.unwrap_or(2000.0),
                w.seed.unwrap_or(1),
                path,
            )?,
            ego_noise: super::sources::ego_noise(
                &w,
                w.tone_hz.unwrap_or(2000.0),
                w.seed.unwrap_or(1),
                path,
            )?,
            room,
            room_name,
        };
        if let (EarsSource::Sim, BasePort::Link(p)) = (&ears.source, &port) {
            return Err(range(
                "ears.source",
                "\"sim\"".into(),
                &format!(
                    "\"cpal\" with base.port = {p:?} (a real robot), or base.port = \"emulator:p3dx\" \
                     for the simulated world's ears"
                ),
            ));
        }
        let lr = raw.leader.clone().unwrap_or_default();
        let leader_path = leader_path(&lr, path)?;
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
        if ears.source == EarsSource::Virtual {
            let p = leader_path
                .clone()
                .unwrap_or_else(earshot_sim::LeaderPath::paper_course);
            let (need_x, need_y) = space_needed(&p);
            match space_m {
                Some((x, y)) if need_x > x || need_y > y => {
                    return Err(range(
                        "leader.space_m",
                        format!("[{x}, {y}]"),
                        &format!(
                            "at least [{need_x:.2}, {need_y:.2}] m for this course (its corners, \
                             the robot's start and the robot's footprint): shrink \
                             leader.waypoints_m or give the robot more room"
                        ),
                    ))
                }
                None if matches!(port, BasePort::Link(_)) => {
                    return Err(range(
                        "leader.space_m",
                        "absent".into(),
                        &format!(
                            "the free space around the robot, [x, y] m, for a virtual leader on \
                             a real robot (this course needs [{need_x:.2}, {need_y:.2}])"
                        ),
                    ))
                }
                _ => {}
            }
        }
        let em = raw.emulator.clone().unwrap_or_default();
        if raw.emulator.is_some() && !matches!(port, BasePort::Emulator(_)) {
            return Err(range(
                "emulator",
                "a table".into(),
                "only with base.port = \"emulator…\" (it sets the built-in emulator's dynamics)",
            ));
        }
        let latency = match em.command_latency_ms {
            Some([lo, hi]) if (0.0..=2000.0).contains(&lo) && lo <= hi && hi <= 2000.0 => {
                (lo / 1e3, hi / 1e3)
            }
            Some([lo, hi]) => {
                return Err(range(
                    "emulator.command_latency_ms",
                    format!("[{lo}, {hi}]"),
                    "[low, high] with 0 <= low <= high <= 2000 ms",
                ))
            }
            None => (0.0, 0.0),
        };
        let wheel_gain = match em.wheel_gain {
            Some([l, r]) if (0.5..=1.5).contains(&l) && (0.5..=1.5).contains(&r) => (l, r),
            Some([l, r]) => {
                return Err(range(
                    "emulator.wheel_gain",
                    format!("[{l}, {r}]"),
                    "[left, right], each 0.5–1.5",
                ))
            }
            None => (1.0, 1.0),
        };
        let wheel_slip = match em.wheel_slip {
            Some([l, r]) if (0.0..=0.5).contains(&l) && (0.0..=0.5).contains(&r) => (l, r),
            Some([l, r]) => {
                return Err(range(
                    "emulator.wheel_slip",
                    format!("[{l}, {r}]"),
                    "[left, right], each 0–0.5",
                ))
            }
            None => (0.0, 0.0),
        };
        let emulator = EmulatorConfig {
            dynamics: earshot_sim::robot::Dynamics {
                accel_cap_m_s2: check(
                    path,
                    "emulator.accel_cap_m_s2",
                    em.accel_cap_m_s2,
                    0.02,
                    10.0,
                    "m/s²",
                )?,
                rot_accel_cap_deg_s2: check(
                    path,
                    "emulator.rot_accel_cap_deg_s2",
                    em.rot_accel_cap_deg_s2,
                    5.0,
                    2000.0,
                    "deg/s²",
                )?,
                command_latency_s: latency,
                no_odometry: em.odometry == Some(false),
                wheel_slip,
            },
            wheel_gain,
            sip_s: check(path, "emulator.sip_ms", em.sip_ms, 20, 1000, "ms")?.unwrap_or(100) as f64
                / 1e3,
        };
        Ok(Config {
            emulator,
            ros2: Ros2Config::from_raw(raw.ros2.clone(), path)?,
            live: LiveConfig::from_raw(raw.live.clone(), path)?,
            leader: LeaderConfig {
                signal,
                signal_name,
                path: leader_path,
                space_m,
            },
            ears,
            learning,
            run,
            world,
            base: BaseConfig {
                port,
                baud,
                profile: b.profile,
                max_speed_m_s: check(path, "base.max_speed_m_s", b.max_speed_m_s, 0.0, 3.0, "m/s")?,
                max_turn_rate_deg_s: check(
                    path,
                    "base.max_turn_rate_deg_s",
                    b.max_turn_rate_deg_s,
                    0.0,
                    720.0,
                    "deg/s",
                )?,
                sip_stale: ms(check(
                    path,
                    "base.sip_stale_ms",
                    b.sip_stale_ms,
                    150,
                    5000,
                    "ms",
                )?)
                .unwrap_or(d.sip_stale),
                link_timeout: ms(check(
                    path,
                    "base.link_timeout_ms",
                    b.link_timeout_ms,
                    300,
                    60_000,
                    "ms",
                )?)
                .unwrap_or(d.link_timeout),
                command_timeout: match check(
                    path,
                    "base.command_timeout_ms",
                    b.command_timeout_ms,
                    0,
                    10_000,
                    "ms (0 = off)",
                )? {
                    Some(0) => None,
                    Some(n) => Some(Duration::from_millis(n)),
                    None => d.command_timeout,
                },
                reconnect: b.reconnect.unwrap_or(d.reconnect),
                enable_motors: b.enable_motors.unwrap_or(d.enable_motors),
            },
        })
    }
}

/// Parses a port: `emulator[:PROFILE]`, `tcp://HOST:PORT` or a serial device path.
pub fn parse_port(text: &str) -> Result<BasePort, String> {
    if let Some(rest) = text.strip_prefix("emulator") {
        let key = rest
            .strip_prefix(':')
            .unwrap_or(if rest.is_empty() { "p3dx" } else { rest });
        if !rest.is_empty() && !rest.starts_with(':') {
            return Err("emulator, emulator:PROFILE, tcp://HOST:PORT or a device path".into());
        }
        return match profile::by_key(key) {
            Some(_) => Ok(BasePort::Emulator(key.to_string())),
            None => Err(format!(
                "emulator:PROFILE with PROFILE one of {}",
                profile::keys()
            )),
        };
    }
    Endpoint::parse(text, None)
        .map(|_| BasePort::Link(text.to_string()))
        .map_err(|e| match e {
            // The endpoint's own words say what is wrong with it; the allowed forms follow.
            earshot_base::BaseError::BadEndpoint { why, .. } => format!(
                "a serial device (/dev/ttyUSB0), tcp://HOST:PORT (e.g. tcp://localhost:8101) \
                 or emulator[:PROFILE] ({why})"
            ),
            other => other.to_string(),
        })
}

impl BaseConfig {
    /// The client settings for `endpoint`.
    pub fn client_config(&self, endpoint: Endpoint) -> ClientConfig {
        let mut c = ClientConfig::new(endpoint);
        c.profile = self.profile.clone();
        c.max_speed_m_s = self.max_speed_m_s;
        c.max_turn_rate_deg_s = self.max_turn_rate_deg_s;
        c.sip_stale = self.sip_stale;
        c.link_timeout = self.link_timeout;
        c.command_timeout = self.command_timeout;
        c.reconnect = self.reconnect;
        c.enable_motors = self.enable_motors;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("test.toml"))
    }

    /// The `[ears]` and `[run]` a real robot's config needs.
    const ROBOT: &str = "[ears]\nsource = \"cpal\"\nref_db = -20.0\n[run]\nfar_level = 0.3\nstop_level = 0.6\nobserver_band = [0.3, 0.7]\n";

    #[test]
    fn the_simulated_ears_need_the_simulated_robot() {
        let msg = parse("[base]\nport = \"/dev/ttyUSB0\"")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("ears.source") && msg.contains("emulator:p3dx"),
            "{msg}"
        );
        assert!(parse(&format!("{ROBOT}[base]\nport = \"tcp://localhost:8101\"")).is_ok());
    }

    #[test]
    fn defaults_and_values() {
        let c = parse("").unwrap();
        assert_eq!(c.base.port, BasePort::Emulator("p3dx".into()));
        let c = parse(&format!("{ROBOT}[base]\nport = \"/dev/ttyUSB0\"\nbaud = 38400\nprofile = \"amigobot\"\ncommand_timeout_ms = 0\n")).unwrap();
        assert_eq!(c.base.port, BasePort::Link("/dev/ttyUSB0".into()));
        assert_eq!(c.base.baud, Some(38400));
        assert_eq!(c.base.command_timeout, None);
        assert_eq!(parse("[base]\nbaud = 0").unwrap().base.baud, None);
    }

    #[test]
    fn learning_rules_the_ear_watch_and_out_of_earshot() {
        let d = parse("").unwrap();
        assert_eq!(d.learning.rules, Rules::Robust);
        assert_eq!(d.run.ear_step_db, 3.0);
        let c = parse("[learning]\nrules = \"paper\"\n[run]\near_step_db = 0.0").unwrap();
        assert_eq!(c.learning.rules, Rules::Paper);
        assert_eq!(c.run.ear_step_db, 0.0);
        let c = parse("[run]\ninaudible_below_band_db = 0.0\ninaudible_hold_ms = 500").unwrap();
        assert_eq!(c.run.inaudible_below_band_db, 0.0);
        assert_eq!(c.run.inaudible_hold, Duration::from_millis(500));
        assert_eq!(d.run.inaudible_below_band_db, 20.0);
        assert_eq!(d.run.inaudible_hold, Duration::from_secs(2));
    }

    /// `[leader]` paths (in the robot's start frame) and `[emulator]` dynamics, each value
    /// checked; a virtual leader's course must fit `space_m`.
    #[test]
    fn the_leaders_path_and_the_emulators_dynamics() {
        let c = parse(
            "[leader]\nwaypoints_m = [[1.5, 0.0], [4.5, 0.0], [4.5, -2.5], [1.5, -2.5]]\n\
             speed_m_s = 0.2\nlaps = 1\n[emulator]\ncommand_latency_ms = [100.0, 200.0]\n\
             wheel_gain = [1.0, 0.97]\naccel_cap_m_s2 = 0.3\nsip_ms = 50",
        )
        .unwrap();
        let Some(earshot_sim::LeaderPath::Course {
            laps, speed_m_s, ..
        }) = c.leader.path
        else {
            panic!("{:?}", c.leader.path)
        };
        assert_eq!((laps, speed_m_s), (1, 0.2));
        assert_eq!(c.emulator.dynamics.command_latency_s, (0.1, 0.2));
        assert_eq!(c.emulator.dynamics.accel_cap_m_s2, Some(0.3));
        assert_eq!(c.emulator.wheel_gain, (1.0, 0.97));
        assert!((c.emulator.sip_s - 0.05).abs() < 1e-12);
        let s = parse("[leader]\nscript = [[10.0, 0.2, 0.0], [5.0, 0.2, -20.0]]").unwrap();
        assert!(matches!(
            s.leader.path,
            Some(earshot_sim::LeaderPath::Script { .. })
        ));
        let stand = parse("[leader]\nstand = true").unwrap();
        assert!(matches!(
            stand.leader.path,
            Some(earshot_sim::LeaderPath::Stationary { .. })
        ));
        assert_eq!(parse("").unwrap().leader.path, None);
        let err = |text: &str| parse(text).unwrap_err().to_string();
        for (text, needles) in [
            ("[leader]\nscript = [[0.0, 0.2, 0.0]]", &["leader.script", "0 < seconds"][..]),
            (
                "[leader]\nstand = true\nwaypoints_m = [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]]",
                &["leader.stand"],
            ),
            (
                "[leader]\nwaypoints_m = [[0.0, 0.0], [0.3, 0.0], [0.3, 0.3]]",
                &["leader.waypoints_m", "turning radius"],
            ),
            ("[leader]\nspeed_m_s = 0.2", &["leader.waypoints_m", "absent"]),
            ("[emulator]\ncommand_latency_ms = [200.0, 100.0]", &["emulator.command_latency_ms"]),
            ("[emulator]\nwheel_gain = [0.1, 1.0]", &["emulator.wheel_gain", "0.5–1.5"]),
            (
                "[base]\nport = \"/dev/ttyUSB0\"\n[ears]\nsource = \"virtual\"\n[leader]\nspace_m = [20.0, 10.0]\n[emulator]\nsip_ms = 100",
                &["emulator", "only with base.port"],
            ),
            (
                "[ears]\nsource = \"virtual\"\n[leader]\nspace_m = [10.0, 10.0]",
                &["leader.space_m", "at least [14.02, 6.52]"],
            ),
        ] {
            let e = err(text);
            for n in needles {
                assert!(e.contains(n), "{text}: {e:?} lacks {n:?}");
            }
        }
    }

    /// `[ears] cues`: the paper's inputs with the tone (the default signal), the sub-band
    /// balance with a band-filling signal, as written otherwise; each cue once; none under
    /// the paper's rules; an unknown name is refused with the names.
    #[test]
    fn the_cues_follow_the_signal_unless_written() {
        assert!(parse("").unwrap().ears.cues.is_empty());
        let wide = parse("[leader]\nsignal = \"wide-noise\"").unwrap();
        assert_eq!(wide.ears.cues, vec![Cue::Subband]);
        let paper = parse("[leader]\nsignal = \"beacon\"\n[learning]\nrules = \"paper\"").unwrap();
        assert!(paper.ears.cues.is_empty());
        let none = parse("[leader]\nsignal = \"beacon\"\n[ears]\ncues = []").unwrap();
        assert!(none.ears.cues.is_empty());
        let two = parse("[leader]\nsignal = \"beacon\"\n[ears]\ncues = [\"onset\", \"subband\"]")
            .unwrap();
        assert_eq!(two.ears.cues, vec![Cue::Onset, Cue::Subband]);
        let err = |text: &str| parse(text).unwrap_err().to_string();
        let e = err("[ears]\ncues = [\"itd\", \"itd\"]");
        assert!(
            e.contains("ears.cues") && e.contains("each cue once"),
            "{e}"
        );
        let e = err("[ears]\ncues = [\"subband\"]\n[learning]\nrules = \"paper\"");
        assert!(
            e.contains("ears.cues") && e.contains("remove ears.cues"),
            "{e}"
        );
        let e = err("[ears]\ncues = [\"ild\"]");
        assert!(e.contains("ild") && e.contains("subband"), "{e}");
    }

    /// A leader's code and the hearing that listens for it. Listening for a code
    /// drops the default sub-band cue (ML, MR are the code's own); a code out of range, a
    /// `code` without the code signal, `listen_for` while the simulated leader plays
    /// another code or none, a rate other than the codes', and a code cue without
    /// `listen_for` each exit 2 naming the key.
    #[test]
    fn a_leader_code_and_the_hearing_that_listens_for_it() {
        let ok = parse("[leader]\nsignal = \"code\"\ncode = 7\n[ears]\nlisten_for = 7\ncues = [\"code_itd\"]\n").unwrap();
        assert_eq!(ok.leader.signal, earshot_sim::Signal::Code { code: 7 });
        assert_eq!(ok.ears.listen_for, Some(7));
        assert_eq!(ok.ears.band_hz, (1000.0, 4000.0));
        let plain = parse("[world.room]\npreset = \"lab\"\n[leader]\nsignal = \"code\"\ncode = 7\n[ears]\nlisten_for = 7\n").unwrap();
        assert!(plain.ears.cues.is_empty(), "{:?}", plain.ears.cues);
        let check_err = |text: &str, needles: &[&str]| {
            let msg = parse(text).unwrap_err().to_string();
            for n in needles {
                assert!(msg.contains(n), "{msg:?} lacks {n:?}");
            }
        };
        check_err(
            "[leader]\nsignal = \"code\"\ncode = 1000\n",
            &["leader.code", "1..=999"],
        );
        check_err(
            "[leader]\nsignal = \"tone\"\ncode = 3\n",
            &["leader.code", "signal = \"code\""],
        );
        check_err(
            "[leader]\nsignal = \"code\"\ncode = 3\n[ears]\nlisten_for = 4\n",
            &["ears.listen_for", "code = 4"],
        );
        check_err(
            "[ears]\nlisten_for = 4\n",
            &["ears.listen_for", "signal = \"code\""],
        );
        check_err("[ears]\nlisten_for = 0\n", &["ears.listen_for", "1..=999"]);
        check_err(
            "[leader]\nsignal = \"code\"\n[ears]\nlisten_for = 1\nsample_rate_hz = 44100\n",
            &["ears.sample_rate_hz", "48000"],
        );
        check_err(
            "[leader]\nsignal = \"code\"\n[ears]\ncues = [\"code_itd\"]\n",
            &["ears.cues", "listen_for"],
        );
    }

    /// `[[world.sources]]` and the ego-noise are read in the room's frame; a bad
    /// signal, a source at a wall or outside, a level out of range, and a table naming
    /// neither a position nor a path each name the key, the value and the range.
    #[test]
    fn world_sources_are_checked_and_kept() {
        let room = "[world.room]\npreset = \"lab\"\n";
        let ok = parse(&format!(
            "{room}[world]\nego_noise_db = -40\n[[world.sources]]\nsignal = \"fan\"\nlevel_db = -20\nposition_m = [2.0, 1.0]\n[[world.sources]]\nsignal = \"voice\"\nlevel_db = -25\npath_m = [[1.0, 1.0], [8.0, 5.0]]\n"
        ))
        .unwrap();
        let s = &ok.world.sources;
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].signal, earshot_sim::Signal::Fan);
        assert_eq!(s[0].path_m, vec![(2.0, 1.0)]);
        assert_eq!(s[1].speed_m_s, 1.0, "a path is walked at 1 m/s by default");
        assert_ne!(s[0].seed, s[1].seed);
        assert_eq!(ok.world.ego_noise.map(|e| e.level_db), Some(-40.0));
        let check_err = |text: &str, needles: &[&str]| {
            let msg = parse(&format!("{room}{text}")).unwrap_err().to_string();
            for n in needles {
                assert!(msg.contains(n), "{msg:?} lacks {n:?}");
            }
        };
        let src = |body: &str| format!("[[world.sources]]\n{body}\n");
        check_err(
            &src("signal = \"hum\"\nlevel_db = -20\nposition_m = [2, 1]"),
            &["world.sources", "hum", "fan, voice, radio"],
        );
        check_err(
            &src("level_db = -20\nposition_m = [0.1, 1]"),
            &["sources[0]", "0.25 m from each wall"],
        );
        check_err(
            &src("level_db = -20\nposition_m = [12, 1]"),
            &["(12, 1)", "x in 0.25..=9.75 m"],
        );
        check_err(
            &src("level_db = 60\nposition_m = [2, 1]"),
            &["sources[0].level_db = 60", "-120..=40 dB"],
        );
        check_err(&src("level_db = -20"), &["position_m", "exactly one of"]);
        check_err(
            &src("level_db = -20\nposition_m = [2, 1]\ncolour = 3"),
            &["colour"],
        );
        check_err(
            "[world]\nego_noise_db = 5\n",
            &["world.ego_noise_db", "..=0 dB"],
        );
        check_err(
            "[world]\nego_noise_db = -40\nego_noise_signal = \"hum\"\n",
            &["world.ego_noise_signal", "fan"],
        );
    }

    #[test]
    fn errors_name_file_key_and_range() {
        let check_err = |text: &str, needles: &[&str]| {
            let msg = parse(text).unwrap_err().to_string();
            for n in needles {
                assert!(msg.contains(n), "{msg:?} lacks {n:?}");
            }
        };
        check_err("[base]\nspeed = 1", &["test.toml", "speed"]);
        check_err(
            "[base]\nmax_speed_m_s = 9.0",
            &["base.max_speed_m_s", "0..=3 m/s"],
        );
        check_err("[base]\nprofile = \"roomba\"", &["base.profile", "p3dx"]);
        check_err(
            "[base]\nport = \"emulator:roomba\"",
            &["base.port", "amigobot"],
        );
        check_err(
            "[base]\nport = \"tcp://nohost\"",
            &["base.port", "tcp://HOST:PORT"],
        );
        check_err("[base]\nbaud = 12", &["base.baud", "autobaud"]);
        check_err(
            "[base]\nsip_stale_ms = \"fast\"",
            &["test.toml", "sip_stale_ms"],
        );
        check_err("[bsae]\n", &["bsae"]);
        check_err(
            "[learning]\nrules = \"fancy\"",
            &["rules", "paper", "line 2"],
        );
        check_err("[run]\near_step_db = 40.0", &["run.ear_step_db", "dB"]);
        check_err(
            "[run]\ninaudible_hold_ms = 10",
            &["run.inaudible_hold_ms", "ms"],
        );
    }
}

#[cfg(test)]
mod shipped {
    use super::*;

    /// Every config the project ships parses and validates.
    #[test]
    fn shipped_configs_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 3);
    }
}

#[cfg(test)]
mod ros_names {
    use super::resolve_ros_name as r;

    #[test]
    fn relative_names_resolve_under_the_namespace_and_absolute_ones_stay() {
        assert_eq!(r("/", "odom").as_deref(), Some("/odom"));
        assert_eq!(r("/follower1", "odom").as_deref(), Some("/follower1/odom"));
        assert_eq!(
            r("/fleet/f1", "earshot/ears").as_deref(),
            Some("/fleet/f1/earshot/ears")
        );
        assert_eq!(r("/follower1", "/tf").as_deref(), Some("/tf"));
        for bad in ["", "/", "a//b", "a/", "9a", "a__b", "cmd vel", "a-b"] {
            assert_eq!(r("/x", bad), None, "{bad:?}");
        }
    }
}

#[cfg(test)]
mod ros_security_env {
    use super::*;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    /// rcl's switches: off unless ROS_SECURITY_ENABLE=true; under Enforce a keystore or
    /// enclave that is not there is refused (naming the variable, or the missing file);
    /// Permissive goes on without; a complete enclave is joined with.
    #[test]
    fn ros_security_variables_stand_for_the_table_and_enforce_refuses_what_is_missing() {
        let cfg = Path::new("/etc/earshot/earshot.toml");
        let from = |pairs: &[(&str, &str)]| Ros2Security::from_env(cfg, env(pairs));
        assert!(from(&[]).unwrap().is_none());
        assert!(from(&[("ROS_SECURITY_ENABLE", "false")]).unwrap().is_none());
        let on = ("ROS_SECURITY_ENABLE", "true");
        let enforce = ("ROS_SECURITY_STRATEGY", "Enforce");
        let e = from(&[on, enforce]).unwrap_err().to_string();
        assert!(e.contains("ROS_SECURITY_KEYSTORE is not set"), "{e}");
        assert!(from(&[on]).unwrap().is_none(), "Permissive goes on");
        let dir = std::env::temp_dir().join(format!("earshot-ros-env-{}", std::process::id()));
        let enclave = dir.join("enclaves/fleet/follower1");
        std::fs::create_dir_all(&enclave).unwrap();
        let ks = dir.display().to_string();
        let named = [
            on,
            enforce,
            ("ROS_SECURITY_KEYSTORE", ks.as_str()),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/fleet/follower1"),
        ];
        let e = from(&named).unwrap_err().to_string();
        assert!(e.contains("identity_ca.cert.pem is missing"), "{e}");
        let e = from(&named[..3]).unwrap_err().to_string();
        assert!(
            e.contains("ROS_SECURITY_ENCLAVE_OVERRIDE is not set"),
            "{e}"
        );
        for f in ENCLAVE_FILES {
            std::fs::write(enclave.join(f), "").unwrap();
        }
        let s = from(&named).unwrap().unwrap();
        assert_eq!(s.enclave, "/fleet/follower1");
        assert_eq!(s.dir, enclave);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
