//! The validated configuration: units and ranges checked per table (a file each), then
//! across tables here (what one table needs of another), before anything is opened. Errors
//! name the file (or the flag), the key and the allowed range; every key's range, unit and
//! default comes from [`super::keys`].

use std::path::{Path, PathBuf};

use super::raw::RawConfig;
use crate::core::learn::trainset::Rules;

mod base;
mod convoy;
mod ears;
mod leader;
mod learning;
mod live;
mod ros2;
mod run;
mod world;

pub use base::{parse_port, BaseConfig, BasePort, EmulatorConfig};
pub use convoy::{ConvoyConfig, MAX_ROBOTS};
pub use ears::{EarsConfig, EarsSource};
pub use leader::{space_needed, LeaderConfig};
pub use learning::LearnConfig;
pub use live::LiveConfig;
pub use ros2::{
    default_frame_prefix, resolve_ros_name, Ros2Config, Ros2Security, Ros2Topics, ENCLAVE_FILES,
};
pub use run::RunConfig;
pub use world::SimWorldConfig;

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
    /// A convoy over ROS 2, when `[convoy]` is given.
    pub convoy: Option<ConvoyConfig>,
}

impl Default for Config {
    /// Every key at its default (an empty file).
    fn default() -> Self {
        Config::parse("", Path::new("<defaults>")).expect("the defaults are valid")
    }
}

/// The embedded default, `configs/sim.toml`: the simulated world over the emulator.
pub const SIM_TOML: &str = include_str!("../../../configs/sim.toml");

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

/// A value outside what its key allows.
fn range_error(path: &Path, key: &'static str, value: String, allowed: &str) -> ConfigError {
    ConfigError::Range {
        path: path.to_path_buf(),
        key,
        value,
        allowed: allowed.into(),
    }
}

/// A number a key holds: compared against the key's range, and made from its default.
pub(crate) trait Num: Copy + std::fmt::Display {
    /// As a real number.
    fn real(self) -> f64;
    /// From the key table's default.
    fn of(v: f64) -> Self;
}

macro_rules! num {
    ($($t:ty),*) => {$(
        impl Num for $t {
            fn real(self) -> f64 {
                self as f64
            }
            fn of(v: f64) -> Self {
                v as $t
            }
        }
    )*};
}
num!(f64, u64, u32, u16, usize);

/// `v` checked against the range of `key` ([`super::keys::KEYS`]); absent stays absent.
pub(crate) fn check<T: Num>(
    path: &Path,
    key: &'static str,
    v: Option<T>,
) -> Result<Option<T>, ConfigError> {
    let k = super::keys::key(key);
    let (lo, hi) = k.range.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    match v {
        Some(x) if !(x.real() >= lo && x.real() <= hi) => Err(ConfigError::Range {
            path: path.to_path_buf(),
            key,
            value: x.to_string(),
            allowed: k.allowed(),
        }),
        v => Ok(v),
    }
}

/// `v` checked, else the key's default.
pub(crate) fn or_default<T: Num>(
    path: &Path,
    key: &'static str,
    v: Option<T>,
) -> Result<T, ConfigError> {
    Ok(check(path, key, v)?.unwrap_or_else(|| T::of(super::keys::key(key).num())))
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
        let range = |key: &'static str, value: String, allowed: &str| {
            range_error(path, key, value, allowed)
        };
        let base = base::base(raw.base.clone().unwrap_or_default(), path)?;
        // The room and the leader's signal first: the signal sets the ears' default band.
        let (room, room_name) = world::room(raw.world.as_ref(), path)?;
        let (signal, signal_name, tone_hz) = leader::signal(&raw, room.is_some(), path)?;
        let ears = ears::ears(&raw, &signal, tone_hz, path)?;
        let source = ears.source.clone();
        let learning = learning::learning(raw.learning.clone().unwrap_or_default(), path)?;
        if learning.rules == Rules::Paper && !ears.cues.is_empty() {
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
        let run = run::run(raw.run.clone().unwrap_or_default(), path)?;
        if matches!(source, EarsSource::Cpal(_))
            && (run.governor_levels.is_none() || run.observer_band.is_none())
        {
            return Err(range("run.far_level", "absent".into(), "run.far_level, run.stop_level and run.observer_band for real ears (the calibration's range step gives them)"));
        }
        let world = world::world(raw.world.clone().unwrap_or_default(), room, room_name, path)?;
        if let (EarsSource::Sim, BasePort::Link(p)) = (&ears.source, &base.port) {
            return Err(range(
                "ears.source",
                "\"sim\"".into(),
                &format!(
                    "\"cpal\" with base.port = {p:?} (a real robot), or base.port = \"emulator:p3dx\" \
                     for the simulated world's ears"
                ),
            ));
        }
        let (leader_path, space_m) =
            leader::path_and_space(&raw.leader.clone().unwrap_or_default(), path)?;
        // A convoy follower's leader is the robot ahead, not a course to make room for.
        let follower = raw
            .convoy
            .as_ref()
            .and_then(|c| c.chain.as_ref())
            .is_some_and(|ch| {
                let ns = raw.ros2.as_ref().and_then(|r| r.namespace.as_deref());
                ch.iter()
                    .position(|n| Some(n.as_str()) == ns)
                    .is_some_and(|k| k > 0)
            });
        if ears.source == EarsSource::Virtual && !follower {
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
                None if matches!(base.port, BasePort::Link(_)) => {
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
        let emulator = base::emulator(raw.emulator.as_ref(), &base.port, path)?;
        let ros2 = Ros2Config::from_raw(raw.ros2.clone(), path)?;
        let convoy = convoy::convoy(
            raw.convoy.as_ref(),
            convoy::Context {
                ros2: &ros2,
                source: &ears.source,
                signal: &signal,
                listen_for: ears.listen_for,
                leader: &raw.leader.clone().unwrap_or_default(),
                room: world.room,
            },
            path,
        )?;
        Ok(Config {
            emulator,
            ros2,
            convoy,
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
            base,
        })
    }
}

#[cfg(test)]
mod tests;
