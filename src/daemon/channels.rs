//! The run in the robotics ecosystem's formats: an MCAP log (`run.mcap`, opened in Foxglove
//! or PlotJuggler with no set-up) and, on request, a live view over the Foxglove WebSocket
//! protocol. Both are sinks of one Foxglove SDK context, so the live view serves exactly the
//! channels the file records.
//!
//! Channels (docs/robot.md, "Runs in Foxglove"):
//! - `/tf` (`foxglove.FrameTransforms`): `odom` → `base_link` from the base's odometry every
//!   tick; `odom` → `leader` where the leader is known; in the simulator `map` → `odom`
//!   (where the odometry started).
//! - `/earshot/odom`, `/earshot/leader`, `/earshot/follower`, `/earshot/truth`
//!   (`foxglove.PoseInFrame`): the poses telemetry.csv holds, in its frames.
//! - `/earshot/ears`, `/earshot/state` (JSON): the ears and every cue; the action, speed,
//!   controller, phase and the observer's score.
//! - `/earshot/events` (`foxglove.Log`): the lifecycle's events.
//! - `/earshot/trails` (`foxglove.SceneUpdate`): both robots' paths, a new line entity per
//!   second of each (entities persist, so the 3D panel draws the whole course from a few
//!   bytes a second).
//! - Attachments: each trained controller; metadata `earshot`: what the run was.

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use anyhow::{Context as _, Result};
use earshot_base::Pose2;
use foxglove::messages::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, Log, Point3, Pose, PoseInFrame,
    Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};
use foxglove::{Channel, Context, Encode, McapWriteOptions, McapWriter, McapWriterHandle, Schema};
use serde::Serialize;

use crate::core::action::{Action, Cue, Sense};
use crate::core::lifecycle::{LifeEvent, Phase};

/// The frame of the base's odometry (REP-105).
pub const ODOM_FRAME: &str = "odom";
/// The robot's body frame (REP-105).
pub const BASE_FRAME: &str = "base_link";
/// The leader's frame.
pub const LEADER_FRAME: &str = "leader";
/// The simulator's fixed frame: REP-105's `map`, the name a convoy's daemons give the frame
/// they share on ROS 2.
pub const WORLD_FRAME: &str = "map";

/// Everything one tick tells the channels.
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    /// Loop time, s.
    pub t_s: f64,
    /// The base's odometric pose (its latest SIP), `odom` frame.
    pub odom: Pose2,
    /// The base's forward speed, m/s, and turn rate, rad/s (its latest SIP).
    pub odom_twist: (f64, f64),
    /// SIPs received.
    pub sips: u64,
    /// The leader in the `odom` frame, where known.
    pub leader_odom: Option<Pose2>,
    /// Where the `odom` frame lies in the world (the simulator).
    pub odom_in_world: Option<Pose2>,
    /// Leader and follower in [`Frame::scene_frame`] (telemetry's leader_* and follower_*).
    pub scene: Option<(Pose2, Pose2)>,
    /// The frame of `scene`: `map` in the simulator, `odom` for a virtual leader.
    pub scene_frame: &'static str,
    /// The robot's true pose in the `odom` frame, where the base reports one (the emulator).
    pub truth: Option<Pose2>,
    /// The ears, if fresh.
    pub sense: Option<&'a Sense>,
    /// The action decided.
    pub action: Action,
    /// Forward speed commanded, m/s.
    pub speed_m_s: f64,
    /// The controller driving.
    pub controller: &'a str,
    /// The lifecycle's phase.
    pub phase: Phase,
    /// A training job is running.
    pub training: bool,
    /// The goal observer's score.
    pub observer: f64,
    /// The robot was held stopped this tick.
    pub stopped: bool,
    /// Leader–follower distance, m, where known.
    pub distance_m: Option<f64>,
    /// Heading difference, degrees, where known.
    pub heading_diff_deg: Option<f64>,
    /// Capture frames lost so far.
    pub overruns: u64,
    /// How late the tick came, ms.
    pub late_ms: f64,
    /// The leader's code as the matched filter heard it (listening for a code).
    pub code: Option<earshot_ears::code::CodeHeard>,
}

/// What `/earshot/ears` carries.
#[derive(Debug, Serialize)]
struct EarsMsg {
    t_s: f64,
    fresh: bool,
    left: Option<f64>,
    right: Option<f64>,
    cues: BTreeMap<&'static str, f64>,
    code: Option<CodeMsg>,
}

/// The leader's code as `/earshot/ears` carries it: its direct arrival at each ear.
#[derive(Debug, Serialize)]
struct CodeMsg {
    left_db: f64,
    right_db: f64,
    balance_db: f64,
    itd_ms: f64,
    snr_db: f64,
}

impl CodeMsg {
    fn of(c: &earshot_ears::code::CodeHeard) -> CodeMsg {
        CodeMsg {
            left_db: c.left_db,
            right_db: c.right_db,
            balance_db: c.left_db - c.right_db,
            itd_ms: c.itd_s * 1e3,
            snr_db: c.snr_db,
        }
    }
}

/// What `/earshot/state` carries.
#[derive(Debug, Serialize)]
struct StateMsg {
    t_s: f64,
    action: &'static str,
    speed_m_s: f64,
    controller: String,
    phase: &'static str,
    training: bool,
    observer_score: f64,
    stopped: bool,
    distance_m: Option<f64>,
    heading_diff_deg: Option<f64>,
    overruns: u64,
    sips: u64,
    late_ms: f64,
}

impl StateMsg {
    fn of(f: &Frame) -> StateMsg {
        StateMsg {
            t_s: f.t_s,
            action: f.action.name(),
            speed_m_s: f.speed_m_s,
            controller: f.controller.to_string(),
            phase: f.phase.name(),
            training: f.training,
            observer_score: f.observer,
            stopped: f.stopped,
            distance_m: f.distance_m,
            heading_diff_deg: f.heading_diff_deg,
            overruns: f.overruns,
            sips: f.sips,
            late_ms: f.late_ms,
        }
    }
}

/// The tick's state as the JSON `/earshot/state` carries (also on ROS 2).
pub fn state_json(f: &Frame) -> String {
    serde_json::to_string(&StateMsg::of(f)).unwrap_or_default()
}

/// A message sent as JSON with a JSON Schema, which Foxglove plots field by field.
struct Json<T>(T);

/// A JSON message's schema.
trait JsonSchema {
    /// Schema name.
    const NAME: &'static str;
    /// JSON Schema text.
    const SCHEMA: &'static str;
}

impl JsonSchema for EarsMsg {
    const NAME: &'static str = "earshot.Ears";
    const SCHEMA: &'static str = r#"{"type":"object","title":"earshot.Ears","properties":{"t_s":{"type":"number","description":"loop time, s"},"fresh":{"type":"boolean","description":"the ears were fresh this tick"},"left":{"type":["number","null"],"description":"left ear level, normalized"},"right":{"type":["number","null"],"description":"right ear level, normalized"},"cues":{"type":"object","description":"each cue on [0, 1], 0.5 balanced, above it the leader to the left","additionalProperties":{"type":"number"}},"code":{"type":["object","null"],"description":"the leader's code's direct arrival (listening for a code and heard; else null)","properties":{"left_db":{"type":"number","description":"its level at the left ear, dB"},"right_db":{"type":"number","description":"at the right ear, dB"},"balance_db":{"type":"number","description":"left − right, dB"},"itd_ms":{"type":"number","description":"the right ear's lag behind the left, ms"},"snr_db":{"type":"number","description":"its power over the correlation's median, dB"}}}}}"#;
}

impl JsonSchema for StateMsg {
    const NAME: &'static str = "earshot.State";
    const SCHEMA: &'static str = r#"{"type":"object","title":"earshot.State","properties":{"t_s":{"type":"number"},"action":{"type":"string","description":"straight, left or right"},"speed_m_s":{"type":"number"},"controller":{"type":"string"},"phase":{"type":"string","description":"fixed, exploring or following"},"training":{"type":"boolean"},"observer_score":{"type":"number"},"stopped":{"type":"boolean","description":"held stopped (stale ears, link)"},"distance_m":{"type":["number","null"]},"heading_diff_deg":{"type":["number","null"]},"overruns":{"type":"integer","description":"capture frames lost so far"},"sips":{"type":"integer"},"late_ms":{"type":"number","description":"tick lateness"}}}"#;
}

impl<T: Serialize + JsonSchema> Encode for Json<T> {
    type Error = serde_json::Error;

    fn get_schema() -> Option<Schema> {
        Some(Schema::new(T::NAME, "jsonschema", T::SCHEMA.as_bytes()))
    }

    fn get_message_encoding() -> String {
        "json".into()
    }

    fn encode(&self, buf: &mut impl foxglove::bytes::BufMut) -> Result<(), Self::Error> {
        let v = serde_json::to_vec(&self.0)?;
        buf.put_slice(&v);
        Ok(())
    }
}

/// A file writer that counts how far the file reaches, for rotation by size.
struct Counted {
    inner: BufWriter<std::fs::File>,
    pos: u64,
    len: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.len.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

/// The MCAP file being written, rotated at a size.
struct McapLog {
    dir: PathBuf,
    stem: String,
    handle: Option<McapWriterHandle<Counted>>,
    len: Arc<AtomicU64>,
    max_bytes: u64,
    /// Rotation age, s of loop time, and the loop time the file was opened at.
    max_s: f64,
    opened_s: f64,
    keep: u32,
    rotations: usize,
    metadata: BTreeMap<String, String>,
}

/// Each chunk is closed (and the file flushed to the OS) once a loop second at least, so a
/// crash loses at most the last second: a chunk is the unit `mcap recover` restores.
const FLUSH_EVERY_S: f64 = 1.0;

impl McapLog {
    fn path(&self) -> PathBuf {
        self.dir.join(format!("{}.mcap", self.stem))
    }

    fn open(&mut self, ctx: &Arc<Context>) -> Result<()> {
        let path = self.path();
        let file = crate::daemon::sinks::create_new(&path)?;
        self.len.store(0, Ordering::Relaxed);
        let writer = Counted {
            inner: BufWriter::new(file),
            pos: 0,
            len: self.len.clone(),
        };
        // No compression: it would build C code, and a run's record is small.
        let options = McapWriteOptions::new()
            .compression(None)
            .chunk_size(Some(1 << 20));
        let handle = McapWriter::with_options(options)
            .context(ctx)
            .create(writer)
            .with_context(|| format!("cannot start the MCAP log {}", path.display()))?;
        handle
            .write_metadata("earshot", self.metadata.clone())
            .with_context(|| format!("cannot write to {}", path.display()))?;
        self.handle = Some(handle);
        Ok(())
    }

    /// Closes the file (its summary and footer written) and syncs it.
    fn close(&mut self) -> Result<()> {
        if let Some(h) = self.handle.take() {
            let path = self.path();
            let w = h
                .close()
                .with_context(|| format!("cannot finish {}", path.display()))?;
            let file = w
                .inner
                .into_inner()
                .map_err(|e| e.into_error())
                .with_context(|| format!("cannot finish {}", path.display()))?;
            file.sync_all()
                .with_context(|| format!("cannot sync {}", path.display()))?;
        }
        Ok(())
    }

    fn rotate_if_full(&mut self, ctx: &Arc<Context>, t_s: f64) -> Result<()> {
        if self.opened_s.is_nan() {
            self.opened_s = t_s;
        }
        let full = self.len.load(Ordering::Relaxed) >= self.max_bytes;
        // 0 (a config built by hand): no rotation by age.
        let old = self.max_s > 0.0 && t_s - self.opened_s >= self.max_s;
        if !full && !old {
            return Ok(());
        }
        self.opened_s = t_s;
        self.close()?;
        self.rotations += 1;
        let to = self
            .dir
            .join(format!("{}.{}.mcap", self.stem, self.rotations));
        let from = self.path();
        std::fs::rename(&from, &to)
            .with_context(|| format!("cannot rotate {} to {}", from.display(), to.display()))?;
        if let Some(old) = self.rotations.checked_sub(self.keep as usize + 1) {
            let gone = self.dir.join(format!("{}.{}.mcap", self.stem, old + 1));
            if let Err(e) = std::fs::remove_file(&gone) {
                tracing::warn!("cannot prune {}: {e}", gone.display());
            }
        }
        self.open(ctx)
    }
}

/// The live view's server and the runtime its connections run on, apart from the loop's:
/// a viewer's traffic never shares a thread with the tick.
struct Live {
    handle: Option<foxglove::WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    addr: std::net::SocketAddr,
    gate: Arc<super::live_gate::Counts>,
}

impl Drop for Live {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            drop(h.stop());
        }
        // Not a plain drop: that blocks, and may not run inside the loop's runtime.
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_background();
        }
    }
}

/// Messages queued per viewer before the oldest are dropped: a viewer that reads slowly
/// loses messages, the loop never waits for it.
const LIVE_BACKLOG: usize = 256;

/// Where the run's channels go: the MCAP log, the live view, or both.
pub struct Channels {
    ctx: Arc<Context>,
    tf: Channel<FrameTransforms>,
    odom: Channel<PoseInFrame>,
    leader: Channel<PoseInFrame>,
    follower: Channel<PoseInFrame>,
    truth: Channel<PoseInFrame>,
    ears: Channel<Json<EarsMsg>>,
    state: Channel<Json<StateMsg>>,
    log: Channel<Log>,
    trails: Channel<SceneUpdate>,
    trail: Trail,
    /// This robot's frames: odom, base_link, leader (each `NS/…` under a namespace).
    frames: [String; 3],
    mcap: Option<McapLog>,
    live: Option<Live>,
    origin_ns: u64,
    cue_names: Vec<&'static str>,
    last_flush_s: f64,
    attachments: usize,
    events_logged: usize,
}

/// Both robots' paths since the last trail entity, drawn as one line entity each a second.
#[derive(Debug, Default)]
struct Trail {
    /// The segment's number (entity ids `leader-N`, `follower-N`).
    seg: u64,
    /// Loop time the segment started, s.
    start_s: f64,
    leader: Vec<Point3>,
    follower: Vec<Point3>,
}

/// Seconds of path each trail entity holds.
const TRAIL_SEGMENT_S: f64 = 1.0;

impl Trail {
    /// Adds a tick's poses; a segment's update once it spans a second. Each segment starts
    /// at the previous one's last point, so the lines join.
    fn push(
        &mut self,
        t_s: f64,
        stamp: Timestamp,
        frame: &str,
        leader: Pose2,
        follower: Pose2,
    ) -> Option<SceneUpdate> {
        let pt = |p: Pose2| Point3 {
            x: p.x_m,
            y: p.y_m,
            z: 0.0,
        };
        if self.leader.is_empty() {
            self.start_s = t_s;
        }
        self.leader.push(pt(leader));
        self.follower.push(pt(follower));
        if t_s - self.start_s < TRAIL_SEGMENT_S || self.leader.len() < 2 {
            return None;
        }
        let entity = |who: &str, pts: Vec<Point3>, c: Color| SceneEntity {
            timestamp: Some(stamp),
            frame_id: frame.into(),
            id: format!("{who}-{}", self.seg),
            lines: vec![LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                pose: Some(pose(Pose2::default())),
                thickness: 0.03,
                points: pts,
                color: Some(c),
                ..Default::default()
            }],
            ..Default::default()
        };
        let keep = |v: &mut Vec<Point3>| {
            let last = v.last().cloned();
            std::mem::replace(v, last.into_iter().collect())
        };
        let (l, f) = (keep(&mut self.leader), keep(&mut self.follower));
        let update = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![
                entity(
                    "leader",
                    l,
                    Color {
                        r: 0.86,
                        g: 0.43,
                        b: 0.08,
                        a: 1.0,
                    },
                ),
                entity(
                    "follower",
                    f,
                    Color {
                        r: 0.12,
                        g: 0.35,
                        b: 0.71,
                        a: 1.0,
                    },
                ),
            ],
        };
        self.seg += 1;
        self.start_s = t_s;
        Some(update)
    }
}

/// Where [`Channels`] write, and what they say of the run.
#[derive(Debug, Clone, Default)]
pub struct ChannelsConfig {
    /// The MCAP log's folder and file stem (`run` → `run.mcap`), if one is written.
    pub mcap: Option<(PathBuf, String)>,
    /// MCAP rotation size, bytes.
    pub mcap_max_bytes: u64,
    /// MCAP rotation age, s of loop time (0: none).
    pub mcap_max_s: f64,
    /// Rotated MCAP files kept.
    pub rotated_keep: u32,
    /// Serve the live view here.
    pub live: Option<std::net::SocketAddr>,
    /// Who may watch it.
    pub live_policy: super::live_gate::Policy,
    /// Unix time of loop time 0, ns (0 for the simulator: its time is its own).
    pub origin_ns: u64,
    /// The cues the ears give, in their order in [`Sense::cues`].
    pub cues: Vec<Cue>,
    /// Written as the MCAP metadata record `earshot`.
    pub metadata: BTreeMap<String, String>,
    /// A robot's namespace among several (a convoy's `robot1`): its topics are
    /// `/NS/earshot/…` and its frames `NS/odom`, `NS/base_link`, `NS/leader` (the tf
    /// prefix), so that several robots' logs open together in one Foxglove view; `/tf`
    /// and the world frame are shared.
    pub namespace: Option<String>,
}

impl ChannelsConfig {
    /// A run's channels into `dir/STEM.mcap`, with the run's settings as its metadata.
    /// `origin_ns` 0 means loop time (virtual time: the run's own clock).
    pub fn for_run(
        settings: &crate::config::Settings,
        (dir, stem): (&std::path::Path, &str),
        (robot, controller): (&str, &str),
        scene_frame: &str,
        origin_ns: u64,
    ) -> ChannelsConfig {
        let cfg = &settings.config;
        let ears = match cfg.ears.source {
            crate::config::EarsSource::Sim => "sim",
            crate::config::EarsSource::Virtual => "virtual",
            crate::config::EarsSource::Cpal(_) => "cpal",
        };
        let cues: Vec<&str> = cfg.ears.cues.iter().map(|c| c.name()).collect();
        let metadata = [
            ("version", env!("CARGO_PKG_VERSION").to_string()),
            ("robot", robot.to_string()),
            ("controller", controller.to_string()),
            ("seed", cfg.learning.seed.to_string()),
            ("tick_s", format!("{}", cfg.run.tick.as_secs_f64())),
            ("ears", ears.to_string()),
            ("cues", cues.join(",")),
            ("scene_frame", scene_frame.to_string()),
            (
                "time",
                if origin_ns == 0 { "loop" } else { "unix" }.to_string(),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        ChannelsConfig {
            mcap: Some((dir.to_path_buf(), stem.to_string())),
            mcap_max_bytes: cfg.run.mcap_file_max_bytes,
            mcap_max_s: cfg.run.mcap_file_max_s,
            rotated_keep: cfg.run.rotated_files_keep,
            live: None,
            live_policy: super::live_gate::Policy {
                max_viewers: cfg.live.max_viewers,
                allowed_origins: cfg.live.allowed_origins.clone(),
            },
            origin_ns,
            cues: cfg.ears.cues.clone(),
            metadata,
            namespace: None,
        }
    }
}

fn ts(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn yaw_quaternion(yaw_rad: f64) -> Quaternion {
    let (s, c) = (yaw_rad / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn pose(p: Pose2) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: p.x_m,
            y: p.y_m,
            z: 0.0,
        }),
        orientation: Some(yaw_quaternion(p.yaw_rad)),
    }
}

fn transform(stamp: Timestamp, parent: &str, child: &str, p: Pose2) -> FrameTransform {
    FrameTransform {
        timestamp: Some(stamp),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 {
            x: p.x_m,
            y: p.y_m,
            z: 0.0,
        }),
        rotation: Some(yaw_quaternion(p.yaw_rad)),
    }
}

impl Channels {
    /// Opens the MCAP log and starts the live view, as `cfg` asks.
    pub fn open(cfg: ChannelsConfig) -> Result<Channels> {
        let ctx = Context::new();
        let ns = cfg.namespace.as_deref();
        let topic = |t: &str| ns.map_or_else(|| t.to_string(), |n| format!("/{n}{t}"));
        let frame = |f: &str| ns.map_or_else(|| f.to_string(), |n| format!("{n}/{f}"));
        let b = |t: &str| ctx.channel_builder(topic(t));
        let mut ch = Channels {
            tf: ctx.channel_builder("/tf").build(),
            odom: b("/earshot/odom").build(),
            leader: b("/earshot/leader").build(),
            follower: b("/earshot/follower").build(),
            truth: b("/earshot/truth").build(),
            ears: b("/earshot/ears").build(),
            state: b("/earshot/state").build(),
            log: b("/earshot/events").build(),
            trails: b("/earshot/trails").build(),
            trail: Trail::default(),
            frames: [frame(ODOM_FRAME), frame(BASE_FRAME), frame(LEADER_FRAME)],
            ctx: ctx.clone(),
            mcap: None,
            live: None,
            origin_ns: cfg.origin_ns,
            cue_names: cfg.cues.iter().map(|c| c.name()).collect(),
            last_flush_s: f64::NEG_INFINITY,
            attachments: 0,
            events_logged: 0,
        };
        if let Some((dir, stem)) = cfg.mcap {
            let mut m = McapLog {
                dir,
                stem,
                handle: None,
                len: Arc::new(AtomicU64::new(0)),
                max_bytes: cfg.mcap_max_bytes.max(1),
                max_s: cfg.mcap_max_s,
                opened_s: f64::NAN,
                keep: cfg.rotated_keep,
                rotations: 0,
                metadata: cfg.metadata,
            };
            m.open(&ctx)?;
            ch.mcap = Some(m);
        }
        if let Some(addr) = cfg.live {
            ch.live = Some(start_live(&ctx, addr, cfg.live_policy.clone())?);
        }
        Ok(ch)
    }

    /// Where the live view listens (its port resolved), if it runs.
    pub fn live_addr(&self) -> Option<std::net::SocketAddr> {
        self.live.as_ref().map(|l| l.addr)
    }

    /// The MCAP log's live path, if one is written.
    pub fn mcap_path(&self) -> Option<PathBuf> {
        self.mcap.as_ref().map(McapLog::path)
    }

    /// Viewers the live view's gate refused so far: too many at once, a web origin not
    /// allowed, not a WebSocket request.
    pub fn live_refused(&self) -> u64 {
        self.live.as_ref().map_or(0, |l| {
            use std::sync::atomic::Ordering::Relaxed;
            l.gate.refused_full.load(Relaxed)
                + l.gate.refused_origin.load(Relaxed)
                + l.gate.refused_malformed.load(Relaxed)
        })
    }

    /// Viewers connected now.
    pub fn live_clients(&self) -> usize {
        self.live
            .as_ref()
            .and_then(|l| l.handle.as_ref())
            .map_or(0, |h| h.client_count())
    }

    fn ns(&self, t_s: f64) -> u64 {
        self.origin_ns + (t_s.max(0.0) * 1e9).round() as u64
    }

    /// Records one tick on every channel.
    pub fn tick(&mut self, f: &Frame) -> Result<()> {
        // Before the tick is written, not after: a file rotated after the run's last tick
        // would be left holding none.
        if let Some(m) = &mut self.mcap {
            m.rotate_if_full(&self.ctx, f.t_s)?;
        }
        let ns = self.ns(f.t_s);
        let stamp = ts(ns);
        let meta = foxglove::PartialMetadata::with_log_time(ns);
        let [odom, base, leader] = &self.frames;
        let mut tf = vec![transform(stamp, odom, base, f.odom)];
        if let Some(l) = f.leader_odom {
            tf.push(transform(stamp, odom, leader, l));
        }
        if let Some(o) = f.odom_in_world {
            tf.push(transform(stamp, WORLD_FRAME, odom, o));
        }
        self.tf
            .log_with_meta(&FrameTransforms { transforms: tf }, meta);
        let in_frame = |frame: &str, p: Pose2| PoseInFrame {
            timestamp: Some(stamp),
            frame_id: frame.into(),
            pose: Some(pose(p)),
        };
        self.odom.log_with_meta(&in_frame(odom, f.odom), meta);
        if let Some((l, fo)) = f.scene {
            self.leader.log_with_meta(&in_frame(f.scene_frame, l), meta);
            self.follower
                .log_with_meta(&in_frame(f.scene_frame, fo), meta);
        }
        if let Some(t) = f.truth {
            self.truth.log_with_meta(&in_frame(odom, t), meta);
        }
        if let Some((l, fo)) = f.scene {
            if let Some(update) = self.trail.push(f.t_s, stamp, f.scene_frame, l, fo) {
                self.trails.log_with_meta(&update, meta);
            }
        }
        let cues = f
            .sense
            .map(|s| {
                self.cue_names
                    .iter()
                    .copied()
                    .zip(s.cues.values().iter().map(|&v| f64::from(v)))
                    .collect()
            })
            .unwrap_or_default();
        let ears = EarsMsg {
            t_s: f.t_s,
            fresh: f.sense.is_some(),
            left: f.sense.map(|s| s.left),
            right: f.sense.map(|s| s.right),
            cues,
            code: f.code.as_ref().map(CodeMsg::of),
        };
        self.ears.log_with_meta(&Json(ears), meta);
        self.state.log_with_meta(&Json(StateMsg::of(f)), meta);
        if f.t_s - self.last_flush_s >= FLUSH_EVERY_S {
            self.last_flush_s = f.t_s;
            self.flush()?;
        }
        Ok(())
    }

    /// Records the loop's events and trained controllers not recorded yet (both lists only
    /// grow).
    pub fn catch_up(
        &mut self,
        t_s: f64,
        events: &[LifeEvent],
        trained: &[crate::core::learn::train::ControllerFile],
    ) -> Result<()> {
        for e in events.get(self.events_logged..).unwrap_or_default() {
            self.event(e)?;
        }
        self.events_logged = self.events_logged.max(events.len());
        for c in trained.get(self.attachments..).unwrap_or_default() {
            self.attach_controller(t_s, c)?;
        }
        Ok(())
    }

    /// Records a lifecycle event as a log message.
    fn event(&self, e: &LifeEvent) -> Result<()> {
        let ns = self.ns(e.t());
        let level = if e.is_warning() {
            foxglove::messages::log::Level::Warning
        } else {
            foxglove::messages::log::Level::Info
        };
        self.log.log_with_meta(
            &Log {
                timestamp: Some(ts(ns)),
                level: level as i32,
                message: serde_json::to_string(e)?,
                name: "earshot".into(),
                file: String::new(),
                line: 0,
            },
            foxglove::PartialMetadata::with_log_time(ns),
        );
        Ok(())
    }

    /// Attaches a trained controller's file to the MCAP log.
    fn attach_controller(
        &mut self,
        t_s: f64,
        c: &crate::core::learn::train::ControllerFile,
    ) -> Result<()> {
        self.attachments += 1;
        let ns = self.ns(t_s);
        let Some(h) = self.mcap.as_ref().and_then(|m| m.handle.as_ref()) else {
            return Ok(());
        };
        let data = serde_json::to_vec_pretty(c)?;
        h.attach(&foxglove::McapAttachment {
            log_time: ns,
            create_time: ns,
            name: format!("controller-{}.json", self.attachments),
            media_type: "application/json".into(),
            data: std::borrow::Cow::Owned(data),
        })
        .context("cannot attach a controller to the MCAP log")?;
        Ok(())
    }

    /// Closes the chunk in progress and hands the file to the OS.
    pub fn flush(&self) -> Result<()> {
        if let Some(h) = self.mcap.as_ref().and_then(|m| m.handle.as_ref()) {
            h.flush().context("cannot flush the MCAP log")?;
        }
        Ok(())
    }

    /// Stops the live view and completes the MCAP log (summary, footer, synced).
    pub fn finish(mut self) -> Result<()> {
        drop(self.live.take());
        if let Some(m) = &mut self.mcap {
            m.close()?;
        }
        Ok(())
    }
}

/// Starts the Foxglove WebSocket server on its own runtime, on a loopback port of its
/// own, behind the gate that takes `addr` ([`super::live_gate`]).
fn start_live(
    ctx: &Arc<Context>,
    addr: std::net::SocketAddr,
    policy: super::live_gate::Policy,
) -> Result<Live> {
    let taken = |why: String| {
        anyhow::anyhow!(
            "cannot serve the live view on {addr}: {why}; is the port in use? pass another \
             address to --live (HOST:PORT)"
        )
    };
    let public = std::net::TcpListener::bind(addr).map_err(|e| taken(e.to_string()))?;
    public
        .set_nonblocking(true)
        .map_err(|e| taken(e.to_string()))?;
    let public_addr = public.local_addr().map_err(|e| taken(e.to_string()))?;
    if !addr.ip().is_loopback() {
        tracing::warn!(
            "live view on {public_addr}, not loopback: anyone who can reach it sees the run \
             (at most {} viewers; web pages only from {:?})",
            policy.max_viewers,
            policy.allowed_origins
        );
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("earshot-live")
        .enable_all()
        .build()
        .context("cannot start the live view's runtime")?;
    let server = foxglove::WebSocketServer::new()
        .name("earshot")
        .context(ctx)
        .bind("127.0.0.1", 0)
        .message_backlog_size(LIVE_BACKLOG)
        .tokio_runtime(runtime.handle());
    // `block_on` may not run on a thread inside a runtime (the loop's): start it on one
    // that is not.
    let started = std::thread::scope(|s| s.spawn(|| runtime.block_on(server.start())).join());
    let handle = match started {
        Ok(Ok(h)) => h,
        failed => {
            runtime.shutdown_background();
            let why = match failed {
                Ok(Err(e)) => e.to_string(),
                _ => "its start panicked".into(),
            };
            return Err(taken(why));
        }
    };
    let inner = std::net::SocketAddr::from(([127, 0, 0, 1], handle.port()));
    let gate = Arc::new(super::live_gate::Counts::default());
    let listener = {
        let _in = runtime.enter();
        tokio::net::TcpListener::from_std(public).map_err(|e| taken(e.to_string()))?
    };
    runtime.spawn(super::live_gate::serve(
        listener,
        inner,
        policy,
        gate.clone(),
    ));
    Ok(Live {
        handle: Some(handle),
        runtime: Some(runtime),
        addr: public_addr,
        gate,
    })
}
