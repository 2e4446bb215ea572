//! `[ros2]`: the daemon on a ROS 2 network, its topics and DDS Security.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::super::keys;
use super::{check, or_default, ConfigError};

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
    pub(super) fn from_env(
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

    pub(super) fn from_raw(
        r: crate::config::raw::RawRos2Security,
        path: &Path,
        check_files: bool,
    ) -> Result<Self, ConfigError> {
        let range = |key: &'static str, value: String, allowed: &str| {
            super::range_error(path, key, value, allowed)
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
    /// The tf topic as configured (relative names resolve under each robot's namespace:
    /// a convoy's other robots publish theirs there).
    pub tf_as_given: String,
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

/// A node namespace: `/`, or `/name[/name…]`.
pub(super) fn valid_namespace(ns: &str) -> bool {
    ns == "/" || (ns.starts_with('/') && !ns.ends_with('/') && ns[1..].split('/').all(ros_token))
}

/// The frame prefix a namespace gives by default: `robot1/` for `/robot1`, none for `/`.
pub fn default_frame_prefix(ns: &str) -> String {
    if ns == "/" {
        String::new()
    } else {
        format!("{}/", &ns[1..])
    }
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
    pub(super) fn from_raw(
        r: Option<crate::config::raw::RawRos2>,
        path: &Path,
    ) -> Result<Self, ConfigError> {
        let range = |key: &'static str, value: String, allowed: &str| {
            super::range_error(path, key, value, allowed)
        };
        let r = r.unwrap_or_default();
        let enabled = r.enabled.unwrap_or(keys::key("ros2.enabled").flag());
        if enabled && !cfg!(feature = "ros2") {
            return Err(range(
                "ros2.enabled",
                "true".into(),
                "false in this build: it was built without ROS 2; build with \
                 `cargo build --release --features ros2`",
            ));
        }
        let namespace = r
            .namespace
            .unwrap_or_else(|| keys::key("ros2.namespace").text().into());
        if !valid_namespace(&namespace) {
            return Err(range(
                "ros2.namespace",
                format!("{namespace:?}"),
                "\"/\" or \"/name[/name…]\", each name a letter or _ then letters, digits, _",
            ));
        }
        let node_name = r
            .node_name
            .unwrap_or_else(|| keys::key("ros2.node_name").text().into());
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
            None => default_frame_prefix(&namespace),
        };
        let topic = |key: &'static str, v: Option<String>| {
            let v = v.unwrap_or_else(|| keys::key(key).text().into());
            resolve_ros_name(&namespace, &v).ok_or_else(|| {
                range(
                    key,
                    format!("{v:?}"),
                    "a ROS name: \"name[/name…]\" (under the namespace) or \"/name[/name…]\"",
                )
            })
        };
        let topics = Ros2Topics {
            odom: topic("ros2.odom_topic", r.odom_topic)?,
            tf: topic("ros2.tf_topic", r.tf_topic.clone())?,
            tf_as_given: r
                .tf_topic
                .unwrap_or_else(|| keys::key("ros2.tf_topic").text().into()),
            ears: topic("ros2.ears_topic", r.ears_topic)?,
            state: topic("ros2.state_topic", r.state_topic)?,
            cmd_vel: topic("ros2.cmd_vel_topic", r.cmd_vel_topic)?,
        };
        Ok(Ros2Config {
            topics,
            enabled,
            domain_id: or_default(path, "ros2.domain_id", r.domain_id)?,
            namespace,
            node_name,
            frame_prefix,
            localhost_only: r
                .localhost_only
                .unwrap_or(keys::key("ros2.localhost_only").flag()),
            cmd_vel_timeout: Duration::from_millis(or_default(
                path,
                "ros2.cmd_vel_timeout_ms",
                r.cmd_vel_timeout_ms,
            )?),
            teleop: r.teleop.unwrap_or(keys::key("ros2.teleop").flag()),
            teleop_max_speed_m_s: check(path, "ros2.teleop_max_speed_m_s", r.teleop_max_speed_m_s)?,
            teleop_max_turn_deg_s: check(
                path,
                "ros2.teleop_max_turn_deg_s",
                r.teleop_max_turn_deg_s,
            )?,
            allow_insecure_teleop: r
                .allow_insecure_teleop
                .unwrap_or(keys::key("ros2.allow_insecure_teleop").flag()),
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
