//! `[base]` and `[emulator]`: where the robot is, its link's limits, and the built-in
//! emulator's dynamics.

use std::path::Path;
use std::time::Duration;

use super::super::keys;
use super::super::raw::{RawBase, RawEmulator};
use super::{check, or_default, ConfigError};
use earshot_base::{profile, ClientConfig, Endpoint};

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
    /// The key table's defaults (`[base]` left out of the file).
    fn default() -> Self {
        base(RawBase::default(), Path::new("the defaults"))
            .expect("the key table's [base] defaults are valid")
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

/// The `[base]` table.
pub(super) fn base(b: RawBase, path: &Path) -> Result<BaseConfig, ConfigError> {
    let p = b.port.as_deref().unwrap_or(keys::key("base.port").text());
    let port = parse_port(p)
        .map_err(|why| super::range_error(path, "base.port", format!("{p:?}"), &why))?;
    if let Some(key) = &b.profile {
        if profile::by_key(key).is_none() {
            return Err(super::range_error(
                path,
                "base.profile",
                format!("{key:?}"),
                &profile::keys(),
            ));
        }
    }
    let baud = match check(path, "base.baud", b.baud)? {
        Some(0) | None => None,
        Some(n) if n < 300 => {
            return Err(super::range_error(
                path,
                "base.baud",
                n.to_string(),
                "0 (autobaud) or 300..=4000000 baud",
            ))
        }
        b => b,
    };
    Ok(BaseConfig {
        port,
        baud,
        profile: b.profile,
        max_speed_m_s: check(path, "base.max_speed_m_s", b.max_speed_m_s)?,
        max_turn_rate_deg_s: check(path, "base.max_turn_rate_deg_s", b.max_turn_rate_deg_s)?,
        sip_stale: Duration::from_millis(or_default(path, "base.sip_stale_ms", b.sip_stale_ms)?),
        link_timeout: Duration::from_millis(or_default(
            path,
            "base.link_timeout_ms",
            b.link_timeout_ms,
        )?),
        command_timeout: match or_default(path, "base.command_timeout_ms", b.command_timeout_ms)? {
            0 => None,
            n => Some(Duration::from_millis(n)),
        },
        reconnect: b.reconnect.unwrap_or(keys::key("base.reconnect").flag()),
        enable_motors: b
            .enable_motors
            .unwrap_or(keys::key("base.enable_motors").flag()),
    })
}

/// The `[emulator]` table, which only the built-in emulator (`port`) takes.
pub(super) fn emulator(
    raw: Option<&RawEmulator>,
    port: &BasePort,
    path: &Path,
) -> Result<EmulatorConfig, ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    let em = raw.cloned().unwrap_or_default();
    if raw.is_some() && !matches!(port, BasePort::Emulator(_)) {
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
            accel_cap_m_s2: check(path, "emulator.accel_cap_m_s2", em.accel_cap_m_s2)?,
            rot_accel_cap_deg_s2: check(
                path,
                "emulator.rot_accel_cap_deg_s2",
                em.rot_accel_cap_deg_s2,
            )?,
            command_latency_s: latency,
            no_odometry: em.odometry == Some(false),
            wheel_slip,
        },
        wheel_gain,
        sip_s: or_default(path, "emulator.sip_ms", em.sip_ms)? as f64 / 1e3,
    };
    Ok(emulator)
}
