//! The config file as written: a serde mirror with `deny_unknown_fields`, so a misspelt
//! key is an error that names it. Every value is optional; [`super::Config::parse`]
//! supplies defaults and checks ranges. CLI flags are written into this raw form before
//! validation, so a flag and the same key in a file pass the same checks.

use serde::Deserialize;

/// The `[base]` table as written in the file.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBase {
    /// Serial device, `tcp://HOST:PORT`, or `emulator[:PROFILE]` for the built-in emulator.
    pub port: Option<String>,
    /// Baud rate; 0 or absent tries the common rates.
    pub baud: Option<u32>,
    /// Robot profile key; absent: chosen from the robot's identity.
    pub profile: Option<String>,
    /// earshot's own forward-speed cap, m/s (never above the profile's).
    pub max_speed_m_s: Option<f64>,
    /// earshot's own turn-rate cap, deg/s (never above the profile's).
    pub max_turn_rate_deg_s: Option<f64>,
    /// SIPs older than this stop the robot, ms.
    pub sip_stale_ms: Option<u64>,
    /// No bytes for this long is a lost link, ms.
    pub link_timeout_ms: Option<u64>,
    /// Host-side motion watchdog, ms; 0 disables it (the firmware watchdog remains).
    pub command_timeout_ms: Option<u64>,
    /// Reconnect after a lost link.
    pub reconnect: Option<bool>,
    /// Enable the motors after connecting.
    pub enable_motors: Option<bool>,
}

/// The `[ears]` table as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEars {
    /// `sim` (the simulated world's microphones) or `cpal` (a sound card).
    pub source: Option<String>,
    /// cpal input device name (`earshot devices` lists them); absent: the default device.
    pub device: Option<String>,
    /// Capture rate, Hz.
    pub sample_rate_hz: Option<u32>,
    /// Channel of the left ear (from 0).
    pub left_channel: Option<u16>,
    /// Channel of the right ear (from 0).
    pub right_channel: Option<u16>,
    /// Lower band edge, Hz.
    pub band_low_hz: Option<f64>,
    /// Upper band edge, Hz.
    pub band_high_hz: Option<f64>,
    /// Calibration profile (TOML from `earshot calibrate`), relative to this file.
    pub calibration: Option<String>,
    /// Band level that reads 1.0, dB (from the calibration when absent).
    pub ref_db: Option<f64>,
    /// dB below `ref_db` that reads 0.0.
    pub span_db: Option<f64>,
    /// No fresh frame for this long stops the robot, ms.
    pub stale_ms: Option<u64>,
    /// Direction cues the controllers take beside ML, MR: `subband`, `itd`, `onset`,
    /// `code_itd`.
    pub cues: Option<Vec<crate::core::action::Cue>>,
    /// Listen for the leader's code N: ML and MR become its direct arrival's levels.
    pub listen_for: Option<u16>,
}

/// The `[learning]` table as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLearning {
    /// `reactive` or `memory`.
    pub kind: Option<crate::core::action::NetKind>,
    /// Least exploration before the first training, s.
    pub explore_s: Option<f64>,
    /// Retrain when the goal observer fires.
    pub retrain: Option<bool>,
    /// A retrain learns from this many of the latest seconds.
    pub recent_s: Option<f64>,
    /// Exploration when the recent memory does not suffice, s.
    pub retrain_explore_s: Option<f64>,
    /// A retrain's least training accuracy, as a share of the driving network's.
    pub retrain_min_accuracy_ratio: Option<f64>,
    /// Controller library folder, relative to the working directory.
    pub library: Option<String>,
    /// Start from the library's best controller for this robot.
    pub start_from_library: Option<bool>,
    /// The robot's name in the library (default: the profile key).
    pub robot: Option<String>,
    /// Seed of the explorer and the GA.
    pub seed: Option<u64>,
    /// `robust` or `paper`: the explorer's and the training sets' rules.
    pub rules: Option<crate::core::learn::trainset::Rules>,
}

/// The `[run]` table as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRun {
    /// Tick period, ms.
    pub tick_ms: Option<u64>,
    /// Turn rate of a left/right action, deg/s.
    pub turn_rate_deg_s: Option<f64>,
    /// Forward speed far from the leader, m/s.
    pub max_forward_m_s: Option<f64>,
    /// Normalized level below which the governor drives at full speed.
    pub far_level: Option<f64>,
    /// Normalized level at which it stops.
    pub stop_level: Option<f64>,
    /// Observer band, normalized levels [low, high].
    pub observer_band: Option<[f64; 2]>,
    /// Observer balance tolerance |left − right|, normalized.
    pub balance_tolerance: Option<f64>,
    /// Run folders go under this folder.
    pub out_dir: Option<String>,
    /// The streamed memory file is rotated at this size, MB.
    pub memory_file_max_mb: Option<f64>,
    /// The telemetry file is rotated at this size, MB.
    pub telemetry_file_max_mb: Option<f64>,
    /// The run's MCAP log is rotated at this size, MB.
    pub mcap_file_max_mb: Option<f64>,
    /// MCAP log rotation age, s of loop time: a file holds at most this long (its index,
    /// kept in memory until the file closes, stays bounded).
    pub mcap_file_max_s: Option<f64>,
    /// Rotated memory and telemetry files kept per run (the oldest are deleted).
    pub rotated_files_keep: Option<u32>,
    /// A one-ear level step at least this large is an ear fault and is corrected, dB; 0
    /// turns the watch off.
    pub ear_step_db: Option<f64>,
    /// The leader is out of earshot, and the robot stands, while the louder ear stays this
    /// far below the observer band's floor, dB; 0 never.
    pub inaudible_below_band_db: Option<f64>,
    /// ... for this long, ms.
    pub inaudible_hold_ms: Option<u64>,
    /// Length of the code search's first legs, m; 0 turns in place only.
    pub search_leg_m: Option<f64>,
    /// The code search's legs at most.
    pub search_legs: Option<usize>,
}

/// The `[world]` table (simulated runs only).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWorld {
    /// Seconds the leader waits at the start.
    pub leader_wait_s: Option<f64>,
    /// Seed of the world.
    pub seed: Option<u64>,
    /// The left ear's gain error, dB (a mismatched microphone).
    pub left_ear_gain_db: Option<f64>,
    /// The right ear's gain error, dB.
    pub right_ear_gain_db: Option<f64>,
    /// The leader's tone, Hz.
    pub tone_hz: Option<f64>,
    /// The leader makes no sound.
    pub leader_silent: Option<bool>,
    /// The simulated leader plays this signal instead of `[leader] signal` (a leader
    /// that plays something else than the config says).
    pub leader_plays: Option<String>,
    /// The ears are wired the other way round.
    pub swap_channels: Option<bool>,
    /// The leader's source level, dB at 1 m.
    pub source_level_db: Option<f64>,
    /// The follower's E-stop is pressed (it cannot move).
    pub estop_pressed: Option<bool>,
    /// The room around the world (absent: the open, anechoic world).
    pub room: Option<RawRoom>,
    /// Other sounds in the world (`[[world.sources]]`).
    pub sources: Option<Vec<RawSource>>,
    /// The follower's own drive at the wheels' full speed, dB (absent: silent).
    pub ego_noise_db: Option<f64>,
    /// The ego-noise's spectrum, a source signal's name (default `fan`: pink noise).
    pub ego_noise_signal: Option<String>,
}

/// One `[[world.sources]]` table: another sound in the world.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSource {
    /// `fan`, `voice`, `radio`, or a leader's signal.
    pub signal: Option<String>,
    /// Level at 1 m, dB (mean square re full scale, as `source_level_db`).
    pub level_db: Option<f64>,
    /// Where it stands, m (in the room's frame: its corner at the origin).
    pub position_m: Option<(f64, f64)>,
    /// The path it walks there and back, m (instead of `position_m`).
    pub path_m: Option<Vec<(f64, f64)>>,
    /// Its walking speed along `path_m`, m/s.
    pub speed_m_s: Option<f64>,
    /// Seed of its signal (default: the world's seed plus its number).
    pub seed: Option<u64>,
}

/// The `[world.room]` table: a preset, or a size and a reverberation time.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRoom {
    /// `anechoic`, `lab` or `hall`.
    pub preset: Option<String>,
    /// Length, width, height, m (a custom room, with `rt60_s`).
    pub size_m: Option<(f64, f64, f64)>,
    /// Reverberation time, s.
    pub rt60_s: Option<f64>,
    /// Image-source order (default: the preset's).
    pub image_order: Option<u32>,
    /// The walls' material (see `earshot_sim::room::MATERIALS`): with `floor` and
    /// `ceiling`, sets each surface's absorption and the reverberation time.
    pub walls: Option<String>,
    /// The floor's material.
    pub floor: Option<String>,
    /// The ceiling's material.
    pub ceiling: Option<String>,
}

/// The `[leader]` table: what the leader plays (the simulated leader, and `earshot beacon`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLeader {
    /// `tone`, `noise`, `wide-noise`, `chirp`, `beacon` or `code` (default: tone in the
    /// open, wide-noise in a room).
    pub signal: Option<String>,
    /// With `signal = "code"`: which code, 1..=999 (default 1).
    pub code: Option<u16>,
    /// Its course's corners, m, in the frame the robot starts in: the robot at the
    /// origin facing +x, the leader starting `formation` ahead (default: the paper's).
    pub waypoints_m: Option<Vec<[f64; 2]>>,
    /// Its cruise speed, m/s.
    pub speed_m_s: Option<f64>,
    /// Its turn rate in the corners, deg/s.
    pub turn_rate_deg_s: Option<f64>,
    /// Laps it drives, then stands.
    pub laps: Option<u32>,
    /// Stand where it starts instead of driving a course.
    pub stand: Option<bool>,
    /// Or drive timed segments from 1.5 m ahead of the robot: [[seconds, m/s, deg/s], …].
    pub script: Option<Vec<[f64; 3]>>,
    /// The free space around the robot's start, m (x along its heading, y across): a
    /// course that does not fit is refused.
    pub space_m: Option<[f64; 2]>,
    /// A convoy follower's leader: the robot ahead, by its `[ros2] namespace`.
    pub follow: Option<String>,
}

/// The `[convoy]` table: a convoy of daemons over ROS 2, each robot playing its code for
/// the one behind.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConvoy {
    /// The robots by their `[ros2] namespace`, the head first.
    pub chain: Option<Vec<String>>,
    /// The code the head plays (robot k plays code + k).
    pub code: Option<u16>,
    /// Each robot's speaker level, dB at 1 m on its axis.
    pub speaker_level_db: Option<f64>,
    /// Where this robot starts in `map`: [x m, y m, heading deg].
    pub start_in_map: Option<[f64; 3]>,
    /// How long a follower waits for the robot ahead's first transform, s.
    pub wait_s: Option<f64>,
    /// Let a follower run unattended on a shared network without DDS Security.
    pub allow_insecure: Option<bool>,
}

/// The `[emulator]` table: harder dynamics for the built-in emulator (bring-up tests).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEmulator {
    /// Translational acceleration cap, m/s².
    pub accel_cap_m_s2: Option<f64>,
    /// Rotational acceleration cap, deg/s².
    pub rot_accel_cap_deg_s2: Option<f64>,
    /// Command latency range [low, high], ms.
    pub command_latency_ms: Option<[f64; 2]>,
    /// Wheel speed multipliers [left, right] (a wheel bias).
    pub wheel_gain: Option<[f64; 2]>,
    /// SIP period, ms.
    pub sip_ms: Option<u64>,
    /// Wheel slip [left, right]: the share of each wheel's turning that does not move
    /// the robot (odometry drifts).
    pub wheel_slip: Option<[f64; 2]>,
    /// The SIPs report odometry (false: their pose stays at zero).
    pub odometry: Option<bool>,
}

/// The `[ros2]` table: the daemon on a ROS 2 network (the `ros2` cargo feature).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRos2 {
    /// Publish and subscribe over DDS.
    pub enabled: Option<bool>,
    /// The DDS domain (ROS_DOMAIN_ID).
    pub domain_id: Option<u16>,
    /// The node's namespace: `/` or `/name[/name…]` (one per robot in a fleet).
    pub namespace: Option<String>,
    /// The node's name.
    pub node_name: Option<String>,
    /// Prefix of the frame ids (default: the namespace's, `follower1/` for `/follower1`).
    pub frame_prefix: Option<String>,
    /// Discovery and traffic on the loopback interface only (ROS_LOCALHOST_ONLY).
    pub localhost_only: Option<bool>,
    /// A `cmd_vel` teleop command holds this long; then control returns, ms.
    pub cmd_vel_timeout_ms: Option<u64>,
    /// Topic names: relative ones resolve under the namespace, `/…` ones are absolute.
    pub odom_topic: Option<String>,
    /// The tf topic (`/tf` to share one tree across a fleet, the frames prefixed).
    pub tf_topic: Option<String>,
    /// The ears' topic.
    pub ears_topic: Option<String>,
    /// The state's topic.
    pub state_topic: Option<String>,
    /// The teleop topic.
    pub cmd_vel_topic: Option<String>,
    /// Subscribe to `cmd_vel` at all (off by default: nobody drives the robot uninvited).
    pub teleop: Option<bool>,
    /// Teleop's top speed, forward and backward, m/s (default: run.max_forward_m_s).
    pub teleop_max_speed_m_s: Option<f64>,
    /// Teleop's top turn rate, deg/s (default: run.turn_rate_deg_s).
    pub teleop_max_turn_deg_s: Option<f64>,
    /// Let teleop run unattended (`--yes`, no terminal) on a shared network without DDS
    /// security: the operator says they mean it.
    pub allow_insecure_teleop: Option<bool>,
    /// DDS Security: join the domain only with this SROS 2 enclave's credentials.
    pub security: Option<RawRos2Security>,
}

/// `[ros2] security = { keystore = "...", enclave = "/earshot" }`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRos2Security {
    /// The SROS 2 keystore (`ros2 security create_keystore`), relative to the config file.
    pub keystore: Option<String>,
    /// The enclave inside it (`ros2 security create_enclave`), an absolute ROS name.
    pub enclave: Option<String>,
}

/// The `[live]` table: who may watch `run --live`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLive {
    /// Viewers connected at once; the next is refused (and counted).
    pub max_viewers: Option<u32>,
    /// Web origins whose pages may connect (a client sending no `Origin`, such as the
    /// Foxglove desktop app or a script, is always let in).
    pub allowed_origins: Option<Vec<String>>,
}

/// The whole file as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// The robot base.
    pub base: Option<RawBase>,
    /// The ears.
    pub ears: Option<RawEars>,
    /// The learning lifecycle.
    pub learning: Option<RawLearning>,
    /// The loop.
    pub run: Option<RawRun>,
    /// The simulated world.
    pub world: Option<RawWorld>,
    /// The leader.
    pub leader: Option<RawLeader>,
    /// The built-in emulator's dynamics.
    pub emulator: Option<RawEmulator>,
    /// ROS 2.
    pub ros2: Option<RawRos2>,
    /// The live view.
    pub live: Option<RawLive>,
    /// A convoy over ROS 2.
    pub convoy: Option<RawConvoy>,
}

impl RawConfig {
    /// Parses TOML text; `path` names it in messages.
    pub fn parse(text: &str, path: &std::path::Path) -> Result<RawConfig, super::ConfigError> {
        toml::from_str(text).map_err(|e| super::ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}
