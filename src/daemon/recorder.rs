//! A run's record, tick by tick: its folder's streams (telemetry.csv, memory.jsonl,
//! events.jsonl), the MCAP log and live view, the ROS 2 node, and the figures the summary
//! gives — so that `earshot run` only assembles the parts and reports.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Result;
use serde::Serialize;

use crate::config::Settings;
use crate::core::action::Action;
use crate::core::lifecycle::Phase;
use crate::daemon::channels::Channels;
use crate::daemon::runtime::{Runtime, TickRecord};
use crate::daemon::scene::Scene;
use crate::daemon::sinks::{Lateness, RotatingLog};

/// Rows the run's plots keep at most (the series thins itself beyond: `plots::Series`).
pub const PLOT_ROWS_MAX: usize = 20_000;

/// The ROS 2 side of a run, in the summary.
#[derive(Debug, Serialize)]
pub struct Ros2Summary {
    /// The node's namespace.
    pub namespace: String,
    /// The DDS domain.
    pub domain_id: u16,
    /// `cmd_vel` commands received.
    pub cmd_vel_received: u64,
    /// Publishes that failed (a full send window: the tick never waits).
    pub publish_errors: u64,
    /// The SROS 2 enclave the node joined with (`None`: no DDS Security).
    pub enclave: Option<String>,
    /// Remote participants DDS Security authenticated.
    pub participants_authenticated: u64,
    /// Remote participants DDS Security refused.
    pub participants_rejected: u64,
    /// A convoy's other robots as this one heard them (empty outside a convoy).
    #[cfg(feature = "ros2")]
    pub convoy: Vec<crate::daemon::ros2::PeerSummary>,
    /// Times the robot ahead's pose went stale (it stood where last heard, unheard).
    pub ahead_lost: u64,
}

/// A convoy follower's watch on the robot ahead: when it was first heard, and each time
/// its pose went stale.
#[derive(Debug, Default)]
#[cfg_attr(not(feature = "ros2"), allow(dead_code))]
struct AheadWatch {
    heard_at: Option<f64>,
    heard_now: bool,
    lost: u64,
}

/// The ROS 2 node of a run when `[ros2] enabled` (nothing without the `ros2` feature,
/// whose absence the config check already refused).
pub struct Ros {
    #[cfg(feature = "ros2")]
    node: Option<crate::daemon::ros2::Ros2>,
    namespace: String,
    domain_id: u16,
    enclave: Option<String>,
    convoy: Option<crate::config::ConvoyConfig>,
    ahead: AheadWatch,
}

impl Ros {
    pub fn start(settings: &Settings, origin_ns: u64) -> Result<Ros> {
        let c = &settings.config.ros2;
        let mut ros = Ros {
            #[cfg(feature = "ros2")]
            node: None,
            namespace: c.namespace.clone(),
            domain_id: c.domain_id,
            enclave: c.security.as_ref().map(|s| s.enclave.clone()),
            convoy: settings.config.convoy.clone(),
            ahead: AheadWatch::default(),
        };
        #[cfg(feature = "ros2")]
        if c.enabled {
            ros.node = Some(crate::daemon::ros2::Ros2::start(
                c,
                &settings.config.ears.cues,
                origin_ns,
                settings.config.convoy.as_ref(),
            )?);
            tracing::info!(
                "ROS 2: node {}{}{} on DDS domain {}: odom, tf, earshot/ears, earshot/state; {}",
                c.namespace,
                if c.namespace == "/" { "" } else { "/" },
                c.node_name,
                c.domain_id,
                if c.teleop {
                    format!("cmd_vel overrides for {} ms", c.cmd_vel_timeout.as_millis())
                } else {
                    "no teleop (ros2.teleop = false: cmd_vel is not subscribed)".to_string()
                }
            );
            match &c.security {
                Some(s) => tracing::info!(
                    "DDS Security: joined as enclave {} (keystore {}): only participants \
                     the permissions CA's documents allow are heard or answered",
                    s.enclave,
                    s.keystore.display()
                ),
                None => tracing::info!(
                    "no DDS Security (ros2.security unset): any participant on domain {} \
                     can read the topics",
                    c.domain_id
                ),
            }
            if let Some(cv) = settings
                .config
                .convoy
                .as_ref()
                .filter(|cv| cv.open_to_the_network(c))
            {
                tracing::warn!(
                    "convoy on domain {}, not localhost-only, no DDS security: anyone on this \
                     network can lead the robot by publishing {}'s tf",
                    c.domain_id,
                    cv.ahead().map_or("", |a| cv.chain[a].as_str())
                );
            }
            if c.teleop_is_open_to_the_network() {
                tracing::warn!(
                    "teleop on domain {}, not localhost-only, no DDS security: anyone on this \
                     network can drive the robot",
                    c.domain_id
                );
            }
        }
        #[cfg(not(feature = "ros2"))]
        let _ = (&mut ros, origin_ns);
        Ok(ros)
    }

    pub fn teleop_source(&self) -> Option<crate::daemon::runtime::TeleopSource> {
        #[cfg(feature = "ros2")]
        return self.node.as_ref().and_then(|n| n.teleop_source());
        #[cfg(not(feature = "ros2"))]
        None
    }

    /// A convoy robot hears the others where their transforms place them: each one's
    /// speaker, and for a follower the robot ahead as its leader. A follower whose robot
    /// ahead has placed itself nowhere `[convoy] wait_s` after the start fails the run.
    pub fn hear_convoy(&mut self, _world: &Scene, _t_s: f64) -> Result<()> {
        #[cfg(feature = "ros2")]
        {
            let (Some(n), Some(c), Scene::Virtual(w, _)) = (&mut self.node, &self.convoy, _world)
            else {
                return Ok(());
            };
            let poses = n.convoy_poses();
            for (j, p) in poses.iter().enumerate() {
                if j != c.own {
                    w.set_robot_pose(j, *p);
                }
            }
            let Some(a) = c.ahead() else {
                return Ok(());
            };
            let topic = n.convoy_topic(a).unwrap_or_default();
            match poses.get(a).copied().flatten() {
                Some(p) => {
                    w.set_leader_pose(p);
                    if self.ahead.heard_at.is_none() {
                        tracing::info!(
                            "t={_t_s:.1} s: convoy: the robot ahead, {}, is heard at ({:.2}, {:.2}) m in map (on {topic})",
                            c.chain[a],
                            p.x_m,
                            p.y_m
                        );
                        self.ahead.heard_at = Some(_t_s);
                    } else if !self.ahead.heard_now {
                        tracing::info!("t={_t_s:.1} s: convoy: {} is heard again", c.chain[a]);
                    }
                    self.ahead.heard_now = true;
                }
                None if self.ahead.heard_at.is_none() && _t_s > c.wait.as_secs_f64() => {
                    anyhow::bail!(
                        "convoy: the robot ahead, {}, published no pose on {topic} in {:.0} s ([convoy] wait_s): is its daemon running, on DDS domain {}, with [convoy] start_in_map and the same chain?",
                        c.chain[a],
                        c.wait.as_secs_f64(),
                        self.domain_id
                    );
                }
                None => {
                    if self.ahead.heard_now {
                        self.ahead.lost += 1;
                        tracing::warn!(
                            "t={_t_s:.1} s: convoy: the robot ahead, {}, has published no pose on {topic} for {} ms: it stands where last heard and plays nothing, so this robot holds ({} times so far)",
                            c.chain[a],
                            crate::daemon::ros2::PEER_STALE.as_millis(),
                            self.ahead.lost
                        );
                    }
                    self.ahead.heard_now = false;
                }
            }
        }
        Ok(())
    }

    pub fn publish(&mut self, _frame: &crate::daemon::channels::Frame) {
        #[cfg(feature = "ros2")]
        if let Some(n) = &mut self.node {
            n.publish(_frame);
        }
    }

    pub fn summary(&self) -> Option<Ros2Summary> {
        #[cfg(feature = "ros2")]
        return self.node.as_ref().map(|n| Ros2Summary {
            namespace: self.namespace.clone(),
            domain_id: self.domain_id,
            cmd_vel_received: n.teleop_received(),
            publish_errors: n.send_errors,
            enclave: self.enclave.clone(),
            participants_authenticated: n.participants_authenticated,
            participants_rejected: n.participants_rejected,
            convoy: self
                .convoy
                .as_ref()
                .map(|c| n.convoy_summary(&c.chain))
                .unwrap_or_default(),
            ahead_lost: self.ahead.lost,
        });
        #[cfg(not(feature = "ros2"))]
        {
            let _ = (
                &self.namespace,
                self.domain_id,
                &self.enclave,
                &self.convoy,
                &self.ahead,
            );
            None
        }
    }
}

/// What the loop keeps of a run while it goes.
pub struct Tally {
    pub ticks: u64,
    pub sum_distance: f64,
    pub max_distance: f64,
    pub late: Lateness,
    pub late_training: Lateness,
    pub training_before: bool,
    pub plot_rows: crate::store::plots::Series,
    pub logged_events: usize,
    pub last_phase: Phase,
    /// Capture frames lost, as last warned about.
    pub overruns: u64,
    /// Live viewers connected at the last tick, and the most at once.
    pub viewers: (usize, usize),
    /// Ticks following once the leader drove, and those in formation.
    pub following: (u64, u64),
    /// How long those ticks took to settle into formation, and their formation since.
    pub settling: crate::core::metrics::Settling,
    /// A virtual leader's guard against a base that reports no odometry.
    pub frozen: crate::daemon::sinks::FrozenOdometry,
}

/// Everything a run writes as it goes, fed once a tick ([`Recorder::tick`]).
pub struct Recorder {
    /// The run folder.
    pub dir: PathBuf,
    telemetry: RotatingLog,
    memory: RotatingLog,
    events: std::io::BufWriter<std::fs::File>,
    /// The MCAP log and the live view.
    pub channels: Channels,
    /// The ROS 2 node.
    pub ros: Ros,
    /// The figures so far.
    pub tally: Tally,
    criteria: crate::core::metrics::Criteria,
    leader_wait_s: f64,
    tick_s: f64,
    quiet: bool,
    train_load: bool,
    start: tokio::time::Instant,
}

impl Recorder {
    /// Opens the run folder's streams in `dir` beside `channels` and `ros`; `quiet` (a
    /// JSON run) prints no phase changes, `train_load` counts every tick's lateness as
    /// under training.
    pub fn open(
        settings: &Settings,
        dir: &Path,
        (channels, ros): (Channels, Ros),
        phase: Phase,
        quiet: bool,
        train_load: bool,
    ) -> Result<Recorder> {
        let cfg = &settings.config;
        Ok(Recorder {
            telemetry: RotatingLog::telemetry(
                dir,
                crate::daemon::sinks::TELEMETRY_HEADER,
                cfg.run.telemetry_file_max_bytes,
                cfg.run.rotated_files_keep,
            )?,
            memory: RotatingLog::memory(
                dir,
                cfg.run.memory_file_max_bytes,
                cfg.run.rotated_files_keep,
            )?,
            events: std::io::BufWriter::new(crate::daemon::sinks::create_new(
                &dir.join("events.jsonl"),
            )?),
            dir: dir.to_path_buf(),
            channels,
            ros,
            tally: Tally {
                ticks: 0,
                sum_distance: 0.0,
                max_distance: 0.0,
                late: Lateness::new(),
                late_training: Lateness::new(),
                training_before: false,
                plot_rows: crate::store::plots::Series::new(PLOT_ROWS_MAX),
                logged_events: 0,
                last_phase: phase,
                overruns: 0,
                viewers: (0, 0),
                following: (0, 0),
                settling: Default::default(),
                frozen: crate::daemon::sinks::FrozenOdometry::new(cfg.run.tick),
            },
            criteria: crate::core::metrics::Criteria::default(),
            leader_wait_s: cfg.world.leader_wait_s,
            tick_s: cfg.run.tick.as_secs_f64(),
            quiet,
            train_load,
            start: tokio::time::Instant::now(),
        })
    }

    /// The loop seconds since the record opened.
    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The success criteria the figures are measured by.
    pub fn criteria(&self) -> &crate::core::metrics::Criteria {
        &self.criteria
    }

    /// Records one tick: its memory sample, its frame on every channel, its telemetry row,
    /// the events since the last, the figures; and fails the run if a virtual leader's
    /// base reports no odometry.
    pub fn tick(&mut self, rt: &Runtime, rec: &TickRecord, world: &Scene) -> Result<()> {
        if self.tally.training_before || self.train_load {
            self.tally.late_training.add(rec.late_ms);
        }
        self.tally.late.add(rec.late_ms);
        self.tally.ticks += 1;
        self.ros.hear_convoy(world, rec.t)?;
        // A teleop tick hears but remembers nothing: its latest sample is the last
        // tick's, already written.
        if rec.sense.is_some() && !rec.teleop {
            if let Some(m) = rt.memory().latest() {
                self.memory.append(&serde_json::to_string(&m)?)?;
            }
        }
        // The one frame of this tick: the poses, truth and figures below are its.
        // On a teleop tick the controller did not drive: the record says who did.
        let name = if rec.teleop {
            "teleop".to_string()
        } else {
            rt.decided_by()
        };
        let frame = world.frame(rt, rec, &name);
        let poses = frame.scene;
        let k = crate::daemon::scene::metrics_tick(poses, rec);
        if let Some(k) = &k {
            let d = k.distance_m();
            self.tally.sum_distance += d;
            self.tally.max_distance = self.tally.max_distance.max(d);
            self.tally.plot_rows.push(crate::store::plots::Row::from(k));
            if rt.phase() == Phase::Following && rec.t > self.leader_wait_s {
                self.tally.following.0 += 1;
                self.tally.following.1 += u64::from(self.criteria.in_formation(k));
                self.tally.settling.observe(
                    rec.t,
                    self.criteria.in_formation(k),
                    self.criteria.settle_s,
                );
            }
        }
        let robot = rt.client().status().robot;
        if matches!(world, Scene::Virtual(..)) {
            let motion = rec.speed_m_s > 0.02 || rec.action != Action::Straight;
            if let Some(n) = self.tally.frozen.observe(robot.pose, robot.sips, motion) {
                anyhow::bail!(
                    "the base reports no odometry: its SIPs' pose has not moved in {:.0} s \
                     of motion commands, and a virtual leader is heard at the odometry; \
                     check the wheels and encoders (`earshot probe`, `earshot drive`) or \
                     use ears.source = \"sim\"",
                    n as f64 * self.tick_s
                );
            }
        }
        self.telemetry.append(&crate::daemon::sinks::telemetry_row(
            rec,
            &frame,
            k.as_ref(),
            rt.training(),
            rt.ear_losses().0,
            &robot,
        ))?;
        self.channels.tick(&frame)?;
        self.ros.publish(&frame);
        self.channels.catch_up(rec.t, &rt.events, rt.trained())?;
        let viewers = self.channels.live_clients();
        if viewers != self.tally.viewers.0 {
            tracing::info!("live view: {viewers} viewer(s) connected");
        }
        self.tally.viewers = (viewers, self.tally.viewers.1.max(viewers));
        let (lost, gaps) = rt.ear_losses();
        if lost > self.tally.overruns {
            tracing::warn!(
                "t={:.1} s: the capture lost {} frames ({} so far, {gaps} gaps): the loop \
                 fell behind the sound card; the meter restarted after the gap",
                rec.t,
                lost - self.tally.overruns,
                lost
            );
            self.tally.overruns = lost;
        }
        for e in &rt.events[self.tally.logged_events..] {
            writeln!(self.events, "{}", serde_json::to_string(e)?)?;
            tracing::info!("event: {}", serde_json::to_string(e)?);
        }
        if rt.events.len() > self.tally.logged_events {
            self.events.flush()?;
        }
        self.tally.logged_events = rt.events.len();
        if rt.phase() != self.tally.last_phase && !self.quiet {
            crate::errln!(
                "t {:6.1} s: {:?} → {:?} ({})",
                self.start.elapsed().as_secs_f64(),
                self.tally.last_phase,
                rt.phase(),
                rt.controller_name()
            );
            self.tally.last_phase = rt.phase();
        }
        self.tally.training_before = rt.training();
        Ok(())
    }

    /// After the loop (the robot stopped, the shutdown event pushed): the events not yet
    /// written, the channels caught up and closed, the events and the memory synced. The
    /// telemetry is handed back to be finished last, once the run's files are written.
    pub fn close(mut self, rt: &Runtime, end_t: f64) -> Result<Closed> {
        for e in &rt.events[self.tally.logged_events..] {
            writeln!(self.events, "{}", serde_json::to_string(e)?)?;
        }
        self.channels.catch_up(end_t, &rt.events, rt.trained())?;
        let mcap = self.channels.mcap_path().map(|p| p.display().to_string());
        let live = self.channels.live_addr().map(|a| format!("ws://{a}"));
        let live_refused = self.channels.live_refused();
        self.channels.finish()?;
        self.events.flush()?;
        self.events.get_ref().sync_all()?;
        self.memory.finish()?;
        Ok(Closed {
            mcap,
            live,
            live_refused,
            tally: self.tally,
            ros: self.ros,
            telemetry: self.telemetry,
        })
    }
}

/// A closed record: what the summary reports, and the telemetry still to finish.
pub struct Closed {
    /// The MCAP log's path.
    pub mcap: Option<String>,
    /// The live view's address.
    pub live: Option<String>,
    /// Live viewers refused.
    pub live_refused: u64,
    /// The run's figures.
    pub tally: Tally,
    /// The ROS 2 node (its summary).
    pub ros: Ros,
    /// `telemetry.csv`, finished last.
    pub telemetry: RotatingLog,
}
