//! The daemon on a ROS 2 network (the `ros2` feature), over RustDDS — a pure-Rust DDS, so
//! no ROS install is needed to build: it publishes `odom` (`nav_msgs/Odometry`), `tf`
//! (`tf2_msgs/TFMessage`), `earshot/ears` (`std_msgs/Float64MultiArray`) and
//! `earshot/state` (`std_msgs/String`, JSON), all under `[ros2] namespace`, and takes
//! `cmd_vel` (`geometry_msgs/Twist`) as a teleop override (docs/robot.md, "ROS 2").
//!
//! The messages are the ROS interface definitions field for field, in their order, so the
//! CDR that serde writes is the bytes a ROS node expects.

use std::sync::Arc;

use anyhow::{Context as _, Result};
use ros2_client::dds::rustdds;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use serde::{Deserialize, Serialize};

use crate::config::Ros2Config;
use crate::daemon::channels::{Frame, BASE_FRAME, LEADER_FRAME, ODOM_FRAME};
use crate::daemon::event::Teleop;
use crate::daemon::runtime::TeleopSource;

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `geometry_msgs/Vector3` (also `Point`: the same three doubles).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// m (or m/s, rad/s).
    pub x: f64,
    /// m.
    pub y: f64,
    /// m.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Where.
    pub position: Vector3,
    /// Which way.
    pub orientation: Quaternion,
}

/// `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// `float64[36]`: a fixed array, written without a length as CDR wants (serde's arrays
/// stop at 32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 doubles")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = a
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major (x, y, z, roll, pitch, yaw).
    pub covariance: Covariance,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major (x, y, z, roll, pitch, yaw).
    pub covariance: Covariance,
}

/// `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp, and the pose's frame (`odom`).
    pub header: Header,
    /// The twist's frame (`base_link`).
    pub child_frame_id: String,
    /// In `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// In `child_frame_id`.
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// m.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Child in parent.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `std_msgs/MultiArrayDimension`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// What the dimension holds.
    pub label: String,
    /// Its size.
    pub size: u32,
    /// Its stride.
    pub stride: u32,
}

/// `std_msgs/MultiArrayLayout`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// The dimensions.
    pub dim: Vec<MultiArrayDimension>,
    /// Padding before the data.
    pub data_offset: u32,
}

/// `std_msgs/Float64MultiArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// The layout.
    pub layout: MultiArrayLayout,
    /// The values.
    pub data: Vec<f64>,
}

/// `std_msgs/String`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// The shared frame a convoy's robots place their odometry in.
pub const MAP_FRAME: &str = "map";

/// A convoy robot's pose is no longer known once its transform is this old.
pub const PEER_STALE: std::time::Duration = std::time::Duration::from_secs(1);

/// Another robot of the convoy as its published transforms give it.
struct Peer {
    /// Its `odom` and `base_link` frame ids (its namespace's default prefix), made once:
    /// every transform that comes is matched against them.
    odom_frame: String,
    base_frame: String,
    /// Its tf topic.
    topic: String,
    /// `map → <prefix>odom`.
    map_odom: Option<earshot_base::Pose2>,
    /// `<prefix>odom → <prefix>base_link`, and when it came.
    odom_base: Option<(earshot_base::Pose2, std::time::Instant)>,
    /// Transforms of it received.
    received: u64,
}

/// The convoy's other robots, heard on their tf topics.
struct Peers {
    subs: Vec<Subscription<TfMessage>>,
    /// In chain order; `None` at this robot's own place.
    robots: Vec<Option<Peer>>,
    unreadable: u64,
}

/// What a convoy robot's daemon heard of another, for the summary.
#[derive(Debug, Clone, Serialize)]
pub struct PeerSummary {
    /// Its namespace.
    pub namespace: String,
    /// Its tf topic.
    pub topic: String,
    /// Its transforms received.
    pub transforms: u64,
    /// Its pose in `map`, last known.
    pub last_in_map: Option<[f64; 3]>,
}

fn pose_of(t: &Transform) -> earshot_base::Pose2 {
    let q = &t.rotation;
    earshot_base::Pose2 {
        x_m: t.translation.x,
        y_m: t.translation.y,
        yaw_rad: (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z)),
    }
}

impl Peers {
    /// Takes every transform that came; keeps the ones that place a convoy robot.
    fn poll(&mut self) {
        let now = std::time::Instant::now();
        for sub in &self.subs {
            loop {
                match sub.take() {
                    Ok(Some((m, _))) => {
                        for t in &m.transforms {
                            for p in self.robots.iter_mut().flatten() {
                                if t.header.frame_id == MAP_FRAME
                                    && t.child_frame_id == p.odom_frame
                                {
                                    p.map_odom = Some(pose_of(&t.transform));
                                    p.received += 1;
                                } else if t.header.frame_id == p.odom_frame
                                    && t.child_frame_id == p.base_frame
                                {
                                    p.odom_base = Some((pose_of(&t.transform), now));
                                    p.received += 1;
                                }
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        self.unreadable += 1;
                        if self.unreadable <= 3 {
                            tracing::warn!("ROS 2 tf: a sample was unreadable: {e:?}");
                        }
                    }
                }
            }
        }
    }

    /// Robot `j`'s pose in `map`, when both its transforms are known and the latest is
    /// fresh.
    fn in_map(&self, j: usize) -> Option<earshot_base::Pose2> {
        let p = self.robots.get(j)?.as_ref()?;
        let (base, at) = p.odom_base?;
        (at.elapsed() <= PEER_STALE).then_some(earshot_sim::compose(p.map_odom?, base))
    }

    fn last_in_map(&self, j: usize) -> Option<earshot_base::Pose2> {
        let p = self.robots.get(j)?.as_ref()?;
        Some(earshot_sim::compose(p.map_odom?, p.odom_base?.0))
    }
}

/// The node, its publishers, and the `cmd_vel` subscription.
pub struct Ros2 {
    _node: Node,
    odom: Publisher<Odometry>,
    tf: Publisher<TfMessage>,
    ears: Publisher<Float64MultiArray>,
    state: Publisher<StringMsg>,
    cmd_vel: Option<Arc<Subscription<Twist>>>,
    prefix: String,
    origin_ns: u64,
    cue_names: Vec<&'static str>,
    /// Publishes that failed (counted, warned about once).
    pub send_errors: u64,
    /// Teleop commands received.
    received: Arc<std::sync::atomic::AtomicU64>,
    /// The participant's status events (discovery, and DDS Security's verdicts on each
    /// remote participant), drained every tick: unread, its bounded queue fills and the
    /// stack logs an error for every event after.
    status: rustdds::DomainParticipantStatusListener,
    /// Remote participants DDS Security authenticated (and whose permissions verified).
    pub participants_authenticated: u64,
    /// Remote participants DDS Security refused: no credentials, or not from this
    /// keystore's CAs.
    pub participants_rejected: u64,
    /// A convoy's other robots, heard on their tf topics.
    peers: Option<Peers>,
}

fn yaw_q(yaw: f64) -> Quaternion {
    let (s, c) = (yaw / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

/// Joins `cfg`'s DDS domain as a participant (with DDS Security when `[ros2] security`
/// names an enclave).
fn participant(cfg: &Ros2Config) -> Result<rustdds::DomainParticipant> {
    let mut b = rustdds::DomainParticipantBuilder::new(cfg.domain_id);
    if cfg.localhost_only {
        b = b.with_only_networks([std::net::IpAddr::from([127, 0, 0, 1])]);
    }
    if let Some(sec) = &cfg.security {
        // SROS 2 writes the enclave's key unencrypted (the keystore's folder is what
        // is kept private), so there is no password to give.
        b = b.builtin_security(
            rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
                &sec.dir,
                String::new(),
            ),
        );
    }
    b.build().with_context(|| match &cfg.security {
        // The plugins' own message (which check failed) is the error's cause.
        Some(sec) => format!(
            "cannot join DDS domain {} with DDS Security: enclave {} in keystore {} \
             was refused (a certificate or signed document that does not verify, \
             is out of date, or does not grant this domain)",
            cfg.domain_id,
            sec.enclave,
            sec.keystore.display()
        ),
        None => format!(
            "cannot join DDS domain {} (ROS 2): are its UDP ports (7400 + 250 × domain) \
             free and the network up?",
            cfg.domain_id
        ),
    })
}

/// The other participants DDS discovery finds on `cfg`'s domain within `wait` (ROS 2 nodes,
/// the `ros2` daemon, bridges), as their entity names where they give one: `earshot
/// doctor`'s view of who else is there.
pub fn others_on_domain(cfg: &Ros2Config, wait: std::time::Duration) -> Result<Vec<String>> {
    use rustdds::{DomainParticipantStatusEvent as E, RTPSEntity, StatusEvented};
    let dp = participant(cfg)?;
    let status = dp.status_listener();
    let mine = dp.guid().prefix;
    let mut seen = std::collections::BTreeMap::new();
    let until = std::time::Instant::now() + wait;
    while std::time::Instant::now() < until {
        while let Some(ev) = status.try_recv_status() {
            if let E::ParticipantDiscovered { dpd } = ev {
                if dpd.guid.prefix != mine {
                    let name = dpd
                        .entity_name
                        .clone()
                        .unwrap_or_else(|| format!("{:?}", dpd.guid.prefix));
                    seen.insert(format!("{:?}", dpd.guid.prefix), name);
                }
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Ok(seen.into_values().collect())
}

impl Ros2 {
    /// Joins the DDS domain as node `[ros2] namespace/node_name` and creates its topics.
    /// `origin_ns` is the Unix time of loop time 0 (stamps are origin + loop time).
    pub fn start(
        cfg: &Ros2Config,
        cues: &[crate::core::action::Cue],
        origin_ns: u64,
        convoy: Option<&crate::config::ConvoyConfig>,
    ) -> Result<Ros2> {
        let dp = participant(cfg)?;
        // Held here until the node is made: when the context or the node is refused (a
        // topic the permissions do not grant), the participant is dropped on this thread,
        // not last on RustDDS's discovery thread, which cannot join itself.
        let _held = dp.clone();
        let status = dp.status_listener();
        let ctx = Context::from_domain_participant(dp).context("ROS 2 context")?;
        let mut node = ctx
            .new_node(
                NodeName::new(&cfg.namespace, &cfg.node_name)
                    .map_err(|e| anyhow::anyhow!("[ros2] node name: {e:?}"))?,
                NodeOptions::new(),
            )
            .context("ROS 2 node")?;
        // The config resolved every name to an absolute one (ROS's rules for relative
        // names, without relying on the client library's).
        let name = |full: &str| -> Result<Name> {
            let (ns, base) = full.rsplit_once('/').unwrap_or(("", full));
            Name::new(if ns.is_empty() { "/" } else { ns }, base)
                .map_err(|e| anyhow::anyhow!("ROS 2 name {full}: {e:?}"))
        };
        // ROS's defaults: reliable, volatile, keep last 10; tf keeps 100 (tf2's own);
        // sensor data best effort, as rclcpp's SensorDataQoS. A full send window fails the
        // publish at once (counted): the tick never waits for a subscriber.
        let reliable = |depth: usize| {
            QosProfile::publisher_default()
                .reliability(Reliability::Reliable {
                    when_full: WhenFull::Fail,
                })
                .durability(Durability::Volatile)
                .history(History::KeepLast { depth })
        };
        let sensor = QosProfile::subscription_default()
            .reliability(Reliability::BestEffort)
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 5 });
        let topic = |node: &mut Node, rel: &str, pkg: &str, ty: &str, q: &QosProfile| {
            node.create_topic(&name(rel)?, MessageTypeName::new(pkg, ty), q)
                .with_context(|| format!("ROS 2 topic {rel}"))
        };
        let t = &cfg.topics;
        let t_odom = topic(&mut node, &t.odom, "nav_msgs", "Odometry", &reliable(10))?;
        let t_tf = topic(&mut node, &t.tf, "tf2_msgs", "TFMessage", &reliable(100))?;
        let t_ears = topic(&mut node, &t.ears, "std_msgs", "Float64MultiArray", &sensor)?;
        let t_state = topic(&mut node, &t.state, "std_msgs", "String", &reliable(10))?;

        let odom = node
            .create_publisher(&t_odom, None)
            .context("publisher odom")?;
        let tf = node.create_publisher(&t_tf, None).context("publisher tf")?;
        let ears = node
            .create_publisher(&t_ears, None)
            .context("publisher ears")?;
        let state = node
            .create_publisher(&t_state, None)
            .context("publisher state")?;
        // Teleop is opt-in: without it there is no cmd_vel subscription for anyone to
        // drive through. Best effort takes every publisher: a reliable one
        // (teleop_twist_keyboard) too.
        let cmd_vel = if cfg.teleop {
            let t_cmd = topic(&mut node, &t.cmd_vel, "geometry_msgs", "Twist", &sensor)?;
            Some(Arc::new(
                node.create_subscription(&t_cmd, None)
                    .context("subscription cmd_vel")?,
            ))
        } else {
            None
        };
        // A convoy's robots publish their transforms on their own tf topics: one
        // subscription per topic (one for all when they share `/tf`), tf2's own QoS.
        let peers = match convoy {
            Some(c) => {
                let tf_sub = QosProfile::subscription_default()
                    .reliability(Reliability::Reliable {
                        when_full: WhenFull::Fail,
                    })
                    .durability(Durability::Volatile)
                    .history(History::KeepLast { depth: 100 });
                let mut topics: Vec<String> = Vec::new();
                let mut robots = Vec::new();
                for (j, ns) in c.chain.iter().enumerate() {
                    if j == c.own {
                        robots.push(None);
                        continue;
                    }
                    let topic = c.tf_topic_of(j, &t.tf_as_given);
                    if !topics.contains(&topic) {
                        topics.push(topic.clone());
                    }
                    robots.push(Some(Peer {
                        odom_frame: format!(
                            "{}{ODOM_FRAME}",
                            crate::config::default_frame_prefix(ns)
                        ),
                        base_frame: format!(
                            "{}{BASE_FRAME}",
                            crate::config::default_frame_prefix(ns)
                        ),
                        topic,
                        map_odom: None,
                        odom_base: None,
                        received: 0,
                    }));
                }
                let mut subs = Vec::new();
                for topic in &topics {
                    let tt = node
                        .create_topic(
                            &name(topic)?,
                            MessageTypeName::new("tf2_msgs", "TFMessage"),
                            &tf_sub,
                        )
                        .with_context(|| format!("ROS 2 topic {topic}"))?;
                    subs.push(
                        node.create_subscription(&tt, None)
                            .with_context(|| format!("subscription {topic}"))?,
                    );
                }
                Some(Peers {
                    subs,
                    robots,
                    unreadable: 0,
                })
            }
            None => None,
        };
        Ok(Ros2 {
            peers,
            _node: node,
            odom,
            tf,
            ears,
            state,
            cmd_vel,
            prefix: cfg.frame_prefix.clone(),
            origin_ns,
            cue_names: cues.iter().map(|c| c.name()).collect(),
            send_errors: 0,
            received: Arc::new(std::sync::atomic::AtomicU64::new(0)),
            status,
            participants_authenticated: 0,
            participants_rejected: 0,
        })
    }

    /// Takes the participant's pending status events; counts and logs DDS Security's
    /// verdicts (a refused participant is warned about, the first few by name).
    fn drain_status(&mut self) {
        use rustdds::{DomainParticipantStatusEvent as E, StatusEvented};
        while let Some(ev) = self.status.try_recv_status() {
            if let E::Authentication {
                participant,
                status,
            } = ev
            {
                // The status type is not exported by name; its variants are stable words.
                match format!("{status:?}").as_str() {
                    "Authenticated" => {
                        self.participants_authenticated += 1;
                        tracing::info!("DDS Security: participant {participant:?} authenticated");
                    }
                    "Rejected" => {
                        self.participants_rejected += 1;
                        if self.participants_rejected <= 10 {
                            tracing::warn!(
                                "DDS Security: refused participant {participant:?}: no \
                                 credentials, or not from this keystore's CAs \
                                 ({} refused so far; counted in the summary)",
                                self.participants_rejected
                            );
                        }
                    }
                    _ => {}
                }
            }
        }
    }

    /// Teleop commands received so far.
    pub fn teleop_received(&self) -> u64 {
        self.received.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The `cmd_vel` commands that came since the last call, for the loop's teleop
    /// (`None` when teleop is off: nothing is subscribed).
    pub fn teleop_source(&self) -> Option<TeleopSource> {
        let sub = self.cmd_vel.clone()?;
        let received = self.received.clone();
        Some(Box::new(move || loop {
            match sub.take() {
                Ok(Some((m, _))) => {
                    received.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    return Some(Teleop {
                        linear_m_s: m.linear.x,
                        angular_rad_s: m.angular.z,
                    });
                }
                Ok(None) => return None,
                // A sample that does not decode is skipped (and said), the next one tried.
                Err(e) => tracing::warn!("ROS 2 cmd_vel: a sample was unreadable: {e:?}"),
            }
        }))
    }

    /// Takes the convoy's transforms that came, and gives each other robot's pose in `map`
    /// (`None` where not known or no longer fresh), in chain order (`None` at its own).
    pub fn convoy_poses(&mut self) -> Vec<Option<earshot_base::Pose2>> {
        let Some(p) = &mut self.peers else {
            return Vec::new();
        };
        p.poll();
        (0..p.robots.len()).map(|j| p.in_map(j)).collect()
    }

    /// The tf topic robot `j` of the convoy publishes on (`None` for this robot).
    pub fn convoy_topic(&self, j: usize) -> Option<&str> {
        Some(&self.peers.as_ref()?.robots.get(j)?.as_ref()?.topic)
    }

    /// What was heard of each other robot, for the summary.
    pub fn convoy_summary(&self, chain: &[String]) -> Vec<PeerSummary> {
        let Some(p) = &self.peers else {
            return Vec::new();
        };
        p.robots
            .iter()
            .enumerate()
            .filter_map(|(j, r)| {
                let r = r.as_ref()?;
                Some(PeerSummary {
                    namespace: chain.get(j).cloned().unwrap_or_default(),
                    topic: r.topic.clone(),
                    transforms: r.received,
                    last_in_map: p
                        .last_in_map(j)
                        .map(|q| [q.x_m, q.y_m, q.yaw_rad.to_degrees()]),
                })
            })
            .collect()
    }

    fn frame(&self, name: &str) -> String {
        format!("{}{name}", self.prefix)
    }

    /// Publishes one tick.
    pub fn publish(&mut self, f: &Frame) {
        self.drain_status();
        let ns = self.origin_ns + (f.t_s.max(0.0) * 1e9).round() as u64;
        let stamp = Time {
            sec: (ns / 1_000_000_000) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        };
        let header = |frame: &str| Header {
            stamp,
            frame_id: self.frame(frame),
        };
        let pose = |p: earshot_base::Pose2| Pose {
            position: Vector3 {
                x: p.x_m,
                y: p.y_m,
                z: 0.0,
            },
            orientation: yaw_q(p.yaw_rad),
        };
        let odom = Odometry {
            header: header(ODOM_FRAME),
            child_frame_id: self.frame(BASE_FRAME),
            pose: PoseWithCovariance {
                pose: pose(f.odom),
                covariance: Covariance([0.0; 36]),
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3 {
                        x: f.odom_twist.0,
                        y: 0.0,
                        z: 0.0,
                    },
                    angular: Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: f.odom_twist.1,
                    },
                },
                covariance: Covariance([0.0; 36]),
            },
        };
        let tf = |child: &str, p: earshot_base::Pose2| TransformStamped {
            header: header(ODOM_FRAME),
            child_frame_id: self.frame(child),
            transform: Transform {
                translation: pose(p).position,
                rotation: yaw_q(p.yaw_rad),
            },
        };
        let mut transforms = vec![tf(BASE_FRAME, f.odom)];
        // Where the odometry lies in the shared map (a convoy's robots place themselves).
        if let Some(o) = f.odom_in_world.filter(|_| self.peers.is_some()) {
            transforms.push(TransformStamped {
                header: Header {
                    stamp,
                    frame_id: MAP_FRAME.into(),
                },
                child_frame_id: self.frame(ODOM_FRAME),
                transform: Transform {
                    translation: pose(o).position,
                    rotation: yaw_q(o.yaw_rad),
                },
            });
        }
        if let Some(l) = f.leader_odom {
            transforms.push(tf(LEADER_FRAME, l));
        }
        let mut labels = vec!["left", "right"];
        labels.extend(self.cue_names.iter().copied());
        let data: Vec<f64> = match f.sense {
            Some(s) => [s.left, s.right]
                .into_iter()
                .chain(s.cues.values().iter().map(|&v| f64::from(v)))
                .collect(),
            None => Vec::new(),
        };
        let ears = Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: labels.join(","),
                    size: data.len() as u32,
                    stride: data.len() as u32,
                }],
                data_offset: 0,
            },
            data,
        };
        let state = StringMsg {
            data: crate::daemon::channels::state_json(f),
        };
        let results = [
            self.odom.publish(odom).map_err(|e| format!("{e:?}")),
            self.tf
                .publish(TfMessage { transforms })
                .map_err(|e| format!("{e:?}")),
            self.ears.publish(ears).map_err(|e| format!("{e:?}")),
            self.state.publish(state).map_err(|e| format!("{e:?}")),
        ];
        for r in results {
            if let Err(e) = r {
                self.send_errors += 1;
                if self.send_errors == 1 {
                    tracing::warn!("ROS 2: a publish failed ({e}); counted in the summary");
                }
            }
        }
    }
}
