//! Configuration, in three steps: the file as written ([`raw`]), validated per table and
//! across tables ([`validate`]), and the run's [`Settings`] derived from it once (the
//! calibration applied, the band and scale actually heard, the loop's parts). Every key's
//! range, unit, default and doc is defined once, in [`keys`].

pub mod keys;
pub mod raw;
pub mod settings;
pub mod sources;
pub mod validate;

pub use raw::{RawConfig, RawLeader, RawRoom};
pub use settings::{apply_world_knobs, Settings};
pub use validate::{
    default_frame_prefix, parse_port, resolve_ros_name, space_needed, BaseConfig, BasePort, Config,
    ConfigError, ConvoyConfig, EarsConfig, EarsSource, EmulatorConfig, LearnConfig, Ros2Config,
    Ros2Topics, RunConfig, SimWorldConfig, SIM_TOML,
};
