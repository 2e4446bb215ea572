//! Run configuration, in two stages: a raw serde mirror of the TOML file
//! (`deny_unknown_fields`, so a misspelt key is an error that names it), then a validated
//! config with units and ranges checked. Errors name the file, the key and the allowed range.

use std::path::{Path, PathBuf};
use std::time::Duration;

use earshot_base::{profile, ClientConfig, Endpoint};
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

/// The whole file as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// The robot base.
    pub base: Option<RawBase>,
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
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Config {
    /// The robot base.
    pub base: BaseConfig,
}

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
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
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
        Ok(Config {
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
        .map_err(|e| e.to_string())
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

    #[test]
    fn defaults_and_values() {
        let c = parse("").unwrap();
        assert_eq!(c.base.port, BasePort::Emulator("p3dx".into()));
        let c = parse("[base]\nport = \"/dev/ttyUSB0\"\nbaud = 38400\nprofile = \"amigobot\"\ncommand_timeout_ms = 0\n").unwrap();
        assert_eq!(c.base.port, BasePort::Link("/dev/ttyUSB0".into()));
        assert_eq!(c.base.baud, Some(38400));
        assert_eq!(c.base.command_timeout, None);
        assert_eq!(parse("[base]\nbaud = 0").unwrap().base.baud, None);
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
