//! The simulated world: a leader on its course, the acoustics, and the emulated follower,
//! on one clock. The mock ears ([`SimEars`]) pull PCM up to "now" on tokio's clock (real or
//! paused), synthesized from the follower pose the robot emulator integrated — so what the
//! ears hear is what the robot's motion implies. Scenario changes fire at stated times.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use earshot_base::{Pose2, Profile};
use earshot_ears::{EarsError, PcmSource};
use serde::{Deserialize, Serialize};
use tokio::time::Instant;

use crate::acoustics::{AcousticConfig, Acoustics};
use crate::course::{CourseError, Leader, LeaderPath};
use crate::emulator::Emulator;
use crate::robot::RobotConfig;

/// Something a scenario changes mid-run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Change {
    /// Ear gains (left, right), dB.
    EarGainDb {
        /// Left, dB.
        left_db: f64,
        /// Right, dB.
        right_db: f64,
    },
    /// Wheel speed multipliers (1.0 = healthy).
    WheelGain {
        /// Left.
        left: f64,
        /// Right.
        right: f64,
    },
    /// The leader's tone, Hz.
    ToneHz {
        /// Hz.
        hz: f64,
    },
    /// The leader's cruise speed, m/s.
    LeaderSpeed {
        /// m/s.
        m_s: f64,
    },
    /// The leader's source level, dB at 1 m.
    SourceLevelDb {
        /// dB.
        db: f64,
    },
    /// The follower is lifted and put down here, at rest (a scenario's start pose for a
    /// robot that first learned elsewhere).
    PlaceFollower {
        /// x, m.
        x_m: f64,
        /// y, m.
        y_m: f64,
        /// Heading, deg.
        yaw_deg: f64,
        /// Held still this long after, s: it starts from rest there (see
        /// [`crate::Robot::set_down`]).
        #[serde(default)]
        hold_s: f64,
    },
}

/// A change and when it happens, s of world time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scheduled {
    /// World time, s.
    pub at_s: f64,
    /// What changes.
    pub change: Change,
}

/// The world's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// How the leader moves.
    pub leader: LeaderPath,
    /// The leader waits this long at its start before driving, s.
    pub leader_wait_s: f64,
    /// The acoustics.
    pub acoustics: AcousticConfig,
    /// The follower starts this far behind the leader, facing the same way, m.
    pub formation_distance_m: f64,
    /// Or at this pose (x m, y m, heading deg), if given.
    pub follower_start: Option<(f64, f64, f64)>,
    /// Scenario changes.
    pub schedule: Vec<Scheduled>,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            leader: LeaderPath::paper_course(),
            leader_wait_s: 0.0,
            acoustics: AcousticConfig::default(),
            formation_distance_m: 1.5,
            follower_start: None,
            schedule: Vec::new(),
        }
    }
}

struct State {
    leader: Leader,
    acoustics: Acoustics,
    wait_s: f64,
    last_leader: Pose2,
    /// A leader whose pose comes from outside (a convoy's robot ahead, heard over ROS 2):
    /// its path is not driven, the world glides it to this pose over each piece.
    external_leader: Option<Pose2>,
    last_follower: Pose2,
    /// A convoy's robots where they were last heard (empty for one follower).
    last_robots: Vec<Pose2>,
    pending: VecDeque<Scheduled>,
    applied: Vec<Scheduled>,
}

impl State {
    /// The leader's pose now: the outside one when it is given, else its path's.
    fn leader_now(&self) -> Pose2 {
        self.external_leader.unwrap_or_else(|| self.leader.pose())
    }

    /// Applies a change to the world's own parts (acoustics, leader); false for a change
    /// to the robot, which is the emulator's.
    fn apply_own(&mut self, change: Change) -> bool {
        let a = self.acoustics.config_mut();
        match change {
            Change::EarGainDb { left_db, right_db } => a.ear_gain_db = (left_db, right_db),
            Change::ToneHz { hz } => a.tone_hz = hz,
            Change::SourceLevelDb { db } => a.source_level_db = db,
            Change::LeaderSpeed { m_s } => self.leader.set_speed(m_s),
            Change::WheelGain { .. } | Change::PlaceFollower { .. } => return false,
        }
        true
    }

    /// The leader at its start, the follower at `start`, the schedule in time order.
    fn new(cfg: &WorldConfig, leader: Leader, start: Pose2) -> State {
        let mut schedule = cfg.schedule.clone();
        schedule.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        State {
            last_leader: leader.pose(),
            external_leader: None,
            leader,
            acoustics: Acoustics::new(cfg.acoustics.clone()),
            wait_s: cfg.leader_wait_s.max(0.0),
            last_follower: start,
            last_robots: Vec::new(),
            pending: schedule.into(),
            applied: Vec::new(),
        }
    }

    /// `frames` frames from the current world time, the follower gliding from where it was
    /// last heard to `follower_now`, the leader waiting then driving; a scheduled change is
    /// handed to `apply` at its exact sample.
    fn synthesize(
        &mut self,
        follower_now: Pose2,
        robots_now: &[Pose2],
        frames: usize,
        out: &mut Vec<f32>,
        apply: &mut dyn FnMut(&mut State, Scheduled),
    ) {
        let fs = f64::from(self.acoustics.config().sample_rate_hz);
        let mut left = frames;
        let f0 = self.last_follower;
        let total = frames.max(1) as f64;
        let glide = |a: Pose2, b: Pose2, k: f64| Pose2 {
            x_m: a.x_m + (b.x_m - a.x_m) * k,
            y_m: a.y_m + (b.y_m - a.y_m) * k,
            yaw_rad: a.yaw_rad + (b.yaw_rad - a.yaw_rad) * k,
        };
        let lerp = |k: f64| glide(f0, follower_now, k);
        if self.last_robots.len() != robots_now.len() {
            self.last_robots = robots_now.to_vec();
        }
        let r0 = self.last_robots.clone();
        let mut robots = Vec::with_capacity(r0.len());
        let l0 = self.last_leader;
        while left > 0 {
            let t = self.acoustics.time_s();
            let mut n = left;
            if let Some(next) = self.pending.front().copied() {
                let due = ((next.at_s - t) * fs).ceil().max(0.0) as usize;
                if due == 0 {
                    self.pending.pop_front();
                    apply(self, next);
                    continue;
                }
                n = n.min(due);
            }
            let done = (frames - left) as f64;
            let fa = lerp(done / total);
            let fb = lerp((done + n as f64) / total);
            let (la, lb) = match self.external_leader {
                Some(to) => (
                    glide(l0, to, done / total),
                    glide(l0, to, (done + n as f64) / total),
                ),
                None => {
                    let la = self.leader.pose();
                    let dt = n as f64 / fs;
                    // The leader waits at its start, then drives.
                    let drive = (t + dt - self.wait_s).max(0.0) - (t - self.wait_s).max(0.0);
                    self.leader.advance(drive);
                    (la, self.leader.pose())
                }
            };
            robots.clear();
            robots.extend(r0.iter().zip(robots_now).map(|(&a, &b)| {
                // A robot newly placed stands there at once (it glides from nowhere).
                let a = if a.x_m.is_finite() { a } else { b };
                (
                    glide(a, b, done / total),
                    glide(a, b, (done + n as f64) / total),
                )
            }));
            self.acoustics
                .synthesize_among(la, lb, fa, fb, &robots, n, out);
            left -= n;
        }
        self.last_leader = self.leader_now();
        self.last_follower = follower_now;
        self.last_robots = robots_now.to_vec();
    }
}

/// The follower's start pose for `cfg`: as given, else `formation_distance_m` behind the
/// leader's start, facing its way.
pub fn follower_start(cfg: &WorldConfig, leader: &Leader) -> Pose2 {
    match cfg.follower_start {
        Some((x, y, yaw)) => Pose2 {
            x_m: x,
            y_m: y,
            yaw_rad: yaw.to_radians(),
        },
        None => {
            let p = leader.pose();
            Pose2 {
                x_m: p.x_m - cfg.formation_distance_m * p.yaw_rad.cos(),
                y_m: p.y_m - cfg.formation_distance_m * p.yaw_rad.sin(),
                yaw_rad: p.yaw_rad,
            }
        }
    }
}

/// The most followers a convoy has.
pub const MAX_CONVOY: usize = 5;

/// A convoy's line-up: how many followers, and what they play.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvoySpec {
    /// Followers, 1…[`MAX_CONVOY`].
    pub followers: usize,
    /// The code the leader plays: follower k (from 1) plays `leader_code + k` and listens
    /// for `leader_code + k − 1`.
    pub leader_code: u16,
    /// Each follower's speaker level, dB at 1 m on its axis (as `source_level_db`).
    pub speaker_level_db: f64,
}

impl ConvoySpec {
    /// The code follower `k` (from 1) plays.
    pub fn code_of(&self, k: usize) -> u16 {
        self.leader_code + k as u16
    }
}

/// The world, shared by the mock ears, the experiment and the tests.
#[derive(Clone)]
pub struct World {
    state: Arc<Mutex<State>>,
    emulator: Emulator,
    /// A convoy's robots, in line order (this one among them), whose speakers it hears.
    robots: Arc<Vec<Emulator>>,
    epoch: Instant,
    ears_stalled: Arc<std::sync::atomic::AtomicBool>,
}

impl World {
    /// Builds the world and the emulated follower (profile `profile`, at its start pose),
    /// starting the clock now.
    pub fn new(cfg: WorldConfig, profile: Profile, seed: u64) -> Result<World, CourseError> {
        let leader = Leader::new(cfg.leader.clone())?;
        let start = follower_start(&cfg, &leader);
        let mut robot = RobotConfig::new(profile);
        robot.start = start;
        // In a room the walls stop the robot: it cannot drive out of what it hears.
        robot.walls = cfg.acoustics.room.map(|r| r.extent());
        let emulator = Emulator::new(robot, seed);
        let state = State::new(&cfg, leader, start);
        Ok(World {
            ears_stalled: Arc::default(),
            state: Arc::new(Mutex::new(state)),
            emulator,
            robots: Arc::default(),
            epoch: Instant::now(),
        })
    }

    /// A convoy: `spec.followers` emulated robots in a line behind the leader's start along
    /// its path ([`Leader::pose_behind`]), each `formation_distance_m` behind the one ahead
    /// (in a room, refused when the line does not fit). One world per follower, in line order: each
    /// hears the same leader, the same other sources and every follower's speaker (its own
    /// too) at its own ears, with its own ambient noise (seeded `seed + k`) and its own
    /// drive's ego-noise; the robots are bodies for each other.
    pub fn convoy(
        cfg: WorldConfig,
        profile: Profile,
        seed: u64,
        spec: ConvoySpec,
    ) -> Result<Vec<World>, CourseError> {
        let n = spec.followers;
        if !(1..=MAX_CONVOY).contains(&n) {
            return Err(CourseError::Convoy(format!(
                "convoy.followers = {n}: a convoy has 1 to {MAX_CONVOY} followers"
            )));
        }
        let leader = Leader::new(cfg.leader.clone())?;
        let starts: Vec<Pose2> = (1..=n)
            .map(|k| leader.pose_behind(k as f64 * cfg.formation_distance_m))
            .collect();
        let walls = cfg.acoustics.room.map(|r| r.extent());
        if let Some(((x0, x1), (y0, y1))) = walls {
            let m = crate::robot::BODY_RADIUS_M;
            if let Some((k, s)) = starts
                .iter()
                .enumerate()
                .find(|(_, s)| s.x_m < x0 + m || s.x_m > x1 - m || s.y_m < y0 + m || s.y_m > y1 - m)
            {
                return Err(CourseError::Convoy(format!(
                    "convoy.followers = {n}: follower {} would start at ({:.2}, {:.2}) m, \
                     outside the room ({x0:.1}…{x1:.1}, {y0:.1}…{y1:.1}) m; fewer followers \
                     or a larger room",
                    k + 1,
                    s.x_m,
                    s.y_m
                )));
            }
        }
        let bodies =
            crate::robot::Bodies::new(&starts.iter().map(|s| (s.x_m, s.y_m)).collect::<Vec<_>>());
        let robots: Vec<Emulator> = starts
            .iter()
            .zip(bodies)
            .enumerate()
            .map(|(k, (&start, b))| {
                let mut robot = RobotConfig::new(profile.clone());
                robot.start = start;
                robot.walls = walls;
                robot.bodies = Some(b);
                Emulator::new(robot, seed.wrapping_add(k as u64))
            })
            .collect();
        let robots = Arc::new(robots);
        let epoch = Instant::now();
        let mut worlds = Vec::with_capacity(n);
        for (k, &start) in starts.iter().enumerate() {
            let mut c = cfg.clone();
            c.acoustics.seed = cfg.acoustics.seed.wrapping_add(k as u64);
            c.acoustics
                .sources
                .extend((0..n).map(|j| crate::WorldSource {
                    signal: crate::Signal::Code {
                        code: spec.code_of(j + 1),
                    },
                    level_db: spec.speaker_level_db,
                    path_m: Vec::new(),
                    speed_m_s: 0.0,
                    seed: 0,
                    carried_by: Some(j),
                }));
            worlds.push(World {
                ears_stalled: Arc::default(),
                state: Arc::new(Mutex::new(State::new(&c, leader.clone(), start))),
                emulator: robots[k].clone(),
                robots: robots.clone(),
                epoch,
            });
        }
        Ok(worlds)
    }

    /// Holds the leader at its start until `wait_s` of world time (a convoy's leader waits
    /// until every follower has learned); it has not moved yet when this is called before
    /// the old wait ran out.
    pub fn set_leader_wait_s(&self, wait_s: f64) {
        self.lock().wait_s = wait_s.max(0.0);
    }

    /// A convoy's robots in line order (empty for one follower).
    pub fn convoy_robots(&self) -> &[Emulator] {
        &self.robots
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The emulated follower robot.
    pub fn emulator(&self) -> &Emulator {
        &self.emulator
    }

    /// Seconds of world time synthesized so far.
    pub fn time_s(&self) -> f64 {
        self.lock().acoustics.time_s()
    }

    /// Seconds on the world's clock (tokio's, since the world was built).
    pub fn clock_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// The leader's pose at the current world time.
    pub fn leader_pose(&self) -> Pose2 {
        self.lock().leader.pose()
    }

    /// A copy of the leader (laps, speed, distance).
    pub fn leader(&self) -> Leader {
        self.lock().leader.clone()
    }

    /// The follower's ground-truth pose now.
    pub fn follower_pose(&self) -> Pose2 {
        self.emulator.snapshot().truth
    }

    /// The acoustic settings in force now.
    pub fn acoustics(&self) -> AcousticConfig {
        self.lock().acoustics.config().clone()
    }

    /// Changes applied so far, with their times.
    pub fn applied(&self) -> Vec<Scheduled> {
        self.lock().applied.clone()
    }

    /// Applies a change now (in addition to the schedule).
    pub fn apply(&self, change: Change) {
        let mut s = self.lock();
        let at_s = s.acoustics.time_s();
        self.apply_locked(&mut s, Scheduled { at_s, change });
    }

    fn apply_locked(&self, s: &mut State, sc: Scheduled) {
        // The acoustics' and the leader's changes are the state's own; the robot's are
        // the emulator's.
        match sc.change {
            _ if s.apply_own(sc.change) => {}
            Change::WheelGain { left, right } => {
                let mut c = self.emulator.with_robot(|r| r.conditions());
                c.wheel_gain = (left, right);
                self.emulator.set_conditions(c);
            }
            Change::PlaceFollower {
                x_m,
                y_m,
                yaw_deg,
                hold_s,
            } => self.emulator.with_robot(|r| {
                r.set_down(
                    Pose2 {
                        x_m,
                        y_m,
                        yaw_rad: yaw_deg.to_radians(),
                    },
                    hold_s,
                )
            }),
            // Every other change is the state's own (`apply_own`'s match is exhaustive).
            _ => {}
        }
        tracing::info!("world t={:.2} s: {:?}", sc.at_s, sc.change);
        s.applied.push(sc);
    }

    /// Synthesizes `frames` frames from the current world time, advancing the leader and
    /// applying scheduled changes at their exact sample.
    pub fn synthesize(&self, frames: usize, out: &mut Vec<f32>) {
        let follower_now = self.emulator.snapshot().truth;
        let robots: Vec<Pose2> = self.robots.iter().map(|e| e.snapshot().truth).collect();
        let mut s = self.lock();
        s.synthesize(follower_now, &robots, frames, out, &mut |s, sc| {
            self.apply_locked(s, sc)
        });
    }

    /// A stalled sound card: while set, the ears deliver nothing (the world's audio goes on
    /// and is lost, as a real card's would be).
    pub fn set_ears_stalled(&self, stalled: bool) {
        self.ears_stalled
            .store(stalled, std::sync::atomic::Ordering::SeqCst);
    }

    /// Mock ears fed by this world.
    pub fn ears(&self) -> SimEars {
        SimEars {
            world: self.clone(),
            name: SIM_EARS_NAME.into(),
        }
    }
}

/// `a ⊕ b`: pose `b`, given in the frame of pose `a`, in `a`'s parent frame.
pub fn compose(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a.yaw_rad.sin_cos();
    Pose2 {
        x_m: a.x_m + c * b.x_m - s * b.y_m,
        y_m: a.y_m + s * b.x_m + c * b.y_m,
        yaw_rad: a.yaw_rad + b.yaw_rad,
    }
}

/// `a⁻¹ ⊕ b`: pose `b` in the frame of pose `a` (both in one frame).
pub fn relative(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a.yaw_rad.sin_cos();
    let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
    Pose2 {
        x_m: c * dx + s * dy,
        y_m: -s * dx + c * dy,
        yaw_rad: b.yaw_rad - a.yaw_rad,
    }
}

struct Odometry {
    /// The follower's start in the world (the course's frame).
    start: Pose2,
    /// The odometry of the first pose fed: the robot stood at `start` then.
    first: Option<Pose2>,
    /// The latest pose fed, in the world.
    now: Pose2,
    /// Poses fed.
    fed: u64,
    /// The link session the anchor was made in.
    session: Option<u32>,
}

/// A virtual leader for a real base: the leader, its signal and the room as the simulated
/// world has them, heard at the follower pose the base's own odometry gives
/// ([`VirtualWorld::set_odometry`], from each SIP), on tokio's clock. Nothing here knows the
/// robot's true pose: odometry drift carries the virtual leader off, as it would a real
/// robot's idea of where its leader is. The world frame is the course's; the robot's
/// odometry at the first SIP is anchored to the follower's start pose.
#[derive(Clone)]
pub struct VirtualWorld {
    state: Arc<Mutex<State>>,
    odom: Arc<Mutex<Odometry>>,
    robots: Arc<Mutex<Robots>>,
    epoch: Instant,
}

/// A convoy's robots as a virtual world hears them: each one's pose in the world frame
/// (`None` until heard, or once no longer heard), and which of them is this robot.
#[derive(Default)]
struct Robots {
    poses: Vec<Option<Pose2>>,
    own: Option<usize>,
}

/// Where a robot not heard from stands: nowhere (its speaker plays nothing).
const NOT_PLACED: Pose2 = Pose2 {
    x_m: f64::NAN,
    y_m: f64::NAN,
    yaw_rad: f64::NAN,
};

impl VirtualWorld {
    /// The leader on `cfg`'s path and the follower's start (robot changes in the schedule
    /// are not for a real base, and are refused), starting the clock now.
    pub fn new(cfg: WorldConfig) -> Result<VirtualWorld, CourseError> {
        if let Some(sc) = cfg.schedule.iter().find(|sc| {
            matches!(
                sc.change,
                Change::WheelGain { .. } | Change::PlaceFollower { .. }
            )
        }) {
            return Err(CourseError::NotForARealRobot(format!(
                "a virtual leader's world cannot change a real robot ({:?} at {} s)",
                sc.change, sc.at_s
            )));
        }
        let leader = Leader::new(cfg.leader.clone())?;
        let start = follower_start(&cfg, &leader);
        let state = State::new(&cfg, leader, start);
        Ok(VirtualWorld {
            state: Arc::new(Mutex::new(state)),
            odom: Arc::new(Mutex::new(Odometry {
                start,
                first: None,
                now: start,
                fed: 0,
                session: None,
            })),
            robots: Arc::default(),
            epoch: Instant::now(),
        })
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn odometry(&self) -> MutexGuard<'_, Odometry> {
        self.odom.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The base's odometric pose now (its `odom` frame): the first one fed anchors the
    /// odometry to the follower's start; each later one moves the follower the world hears.
    pub fn set_odometry(&self, odom: Pose2) {
        let mut o = self.odometry();
        let first = *o.first.get_or_insert(odom);
        o.now = compose(o.start, relative(first, odom));
        o.fed += 1;
    }

    /// [`VirtualWorld::set_odometry`] from link session `session`: a new session (a
    /// reconnect, after which a base may count its odometry from zero again) re-anchors
    /// the odometry where the follower was, so the world's follower does not jump.
    pub fn set_odometry_in_session(&self, odom: Pose2, session: u32) {
        {
            let mut o = self.odometry();
            if o.session.is_some_and(|s| s != session) {
                o.start = o.now;
                o.first = None;
            }
            o.session = Some(session);
        }
        self.set_odometry(odom);
    }

    /// A convoy of `robots` whose speakers the world's sources carried by `0..robots`
    /// play (see [`crate::WorldSource::carried_by`]); this robot is number `own`, its
    /// speaker where its odometry puts it. The others stand nowhere until
    /// [`VirtualWorld::set_robot_pose`] places them.
    pub fn set_convoy(&self, robots: usize, own: usize) {
        let mut r = self.robots.lock().unwrap_or_else(|e| e.into_inner());
        r.poses = vec![None; robots];
        r.own = Some(own);
    }

    /// Whether [`VirtualWorld::set_convoy`] made it a convoy's.
    pub fn in_convoy(&self) -> bool {
        self.robots
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .own
            .is_some()
    }

    /// Convoy robot `j` is at `pose` in the world frame now (`None`: not heard from, so not
    /// heard). Out-of-range numbers are ignored.
    pub fn set_robot_pose(&self, j: usize, pose: Option<Pose2>) {
        let mut r = self.robots.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = r.poses.get_mut(j) {
            *p = pose;
        }
    }

    /// The leader is at `pose` in the world frame now: from here on its path is not driven,
    /// and the world glides it from where it was to each pose given (a convoy's robot ahead,
    /// known from its own daemon's transforms).
    pub fn set_leader_pose(&self, pose: Pose2) {
        self.lock().external_leader = Some(pose);
    }

    /// The odometry frame's origin in the world frame (`map → odom`), once the first
    /// odometry anchored it.
    pub fn odom_in_world(&self) -> Option<Pose2> {
        let o = self.odometry();
        o.first.map(|first| {
            let inv = relative(first, Pose2::default());
            compose(o.start, inv)
        })
    }

    /// Odometric poses fed so far.
    pub fn odometry_fed(&self) -> u64 {
        self.odometry().fed
    }

    /// The follower where its odometry puts it, in the world frame.
    pub fn follower_pose(&self) -> Pose2 {
        self.odometry().now
    }

    /// A world-frame pose in the robot's `odom` frame (the frame its SIPs report), once
    /// the first odometry anchored it.
    pub fn to_odom(&self, world: Pose2) -> Option<Pose2> {
        let o = self.odometry();
        o.first
            .map(|first| compose(first, relative(o.start, world)))
    }

    /// The leader's pose at the current world time, world frame.
    pub fn leader_pose(&self) -> Pose2 {
        self.lock().leader_now()
    }

    /// A copy of the leader (laps, speed, distance).
    pub fn leader(&self) -> Leader {
        self.lock().leader.clone()
    }

    /// Seconds of world time synthesized so far.
    pub fn time_s(&self) -> f64 {
        self.lock().acoustics.time_s()
    }

    /// Seconds on the world's clock (tokio's, since the world was built).
    pub fn clock_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// The acoustic settings in force now.
    pub fn acoustics(&self) -> AcousticConfig {
        self.lock().acoustics.config().clone()
    }

    /// Synthesizes `frames` frames from the current world time at the odometric follower.
    pub fn synthesize(&self, frames: usize, out: &mut Vec<f32>) {
        let follower_now = self.follower_pose();
        let robots: Vec<Pose2> = {
            let r = self.robots.lock().unwrap_or_else(|e| e.into_inner());
            r.poses
                .iter()
                .enumerate()
                .map(|(j, p)| match (r.own == Some(j), p) {
                    (true, _) => follower_now,
                    (false, Some(p)) => *p,
                    (false, None) => NOT_PLACED,
                })
                .collect()
        };
        let mut s = self.lock();
        s.synthesize(follower_now, &robots, frames, out, &mut |s, sc| {
            // The robot's changes are refused by `new`: only the world's own come here.
            s.apply_own(sc.change);
            tracing::info!("virtual world t={:.2} s: {:?}", sc.at_s, sc.change);
            s.applied.push(sc);
        });
    }

    /// The ears fed by this world.
    pub fn ears(&self) -> VirtualEars {
        VirtualEars {
            world: self.clone(),
        }
    }
}

/// The ears' device name of a virtual leader's world.
pub const VIRTUAL_EARS_NAME: &str = "virtual leader";

/// The PCM of a [`VirtualWorld`] up to now on tokio's clock.
pub struct VirtualEars {
    world: VirtualWorld,
}

impl PcmSource for VirtualEars {
    fn sample_rate_hz(&self) -> u32 {
        self.world.lock().acoustics.config().sample_rate_hz
    }

    fn name(&self) -> String {
        VIRTUAL_EARS_NAME.into()
    }

    fn pull(&mut self, max_frames: usize, out: &mut Vec<f32>) -> Result<usize, EarsError> {
        let fs = f64::from(self.sample_rate_hz());
        let due_total = (self.world.clock_s() * fs).floor() as u64;
        let done = (self.world.time_s() * fs).round() as u64;
        let n = (due_total.saturating_sub(done) as usize).min(max_frames);
        if n > 0 {
            self.world.synthesize(n, out);
        }
        Ok(n)
    }
}

/// The simulated ears' device name, as a calibration profile made on them records it.
pub const SIM_EARS_NAME: &str = "simulated world";

/// The simulated side of the PCM seam: delivers the audio of the world up to now.
pub struct SimEars {
    world: World,
    name: String,
}

impl PcmSource for SimEars {
    fn sample_rate_hz(&self) -> u32 {
        self.world.lock().acoustics.config().sample_rate_hz
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn pull(&mut self, max_frames: usize, out: &mut Vec<f32>) -> Result<usize, EarsError> {
        let fs = f64::from(self.sample_rate_hz());
        let due_total = (self.world.clock_s() * fs).floor() as u64;
        let done = (self.world.time_s() * fs).round() as u64;
        let n = (due_total.saturating_sub(done) as usize).min(max_frames);
        if n > 0 {
            if self
                .world
                .ears_stalled
                .load(std::sync::atomic::Ordering::SeqCst)
            {
                let mut lost = Vec::new();
                self.world.synthesize(n, &mut lost);
                return Ok(0);
            }
            self.world.synthesize(n, out);
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use earshot_base::profile;
    use earshot_ears::{BandConfig, Ears};

    fn world(cfg: WorldConfig) -> World {
        World::new(cfg, profile::by_key("p3dx").unwrap(), 3).unwrap()
    }

    #[tokio::test(start_paused = true)]
    async fn ears_deliver_the_audio_of_elapsed_time() {
        let w = world(WorldConfig::default());
        let mut ears = Ears::new(Box::new(w.ears()), BandConfig::around(48_000, 2000.0)).unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(500)).await;
        let n = ears.poll().unwrap().frames.len();
        // 0.5 s at 48 kHz: (24000 − 2048)/1024 + 1 frames.
        assert_eq!(n, 22);
        assert!((w.time_s() - 0.5).abs() < 1e-9);
    }

    #[tokio::test(start_paused = true)]
    async fn scheduled_changes_fire_at_their_sample() {
        let cfg = WorldConfig {
            schedule: vec![Scheduled {
                at_s: 0.25,
                change: Change::EarGainDb {
                    left_db: -6.0,
                    right_db: 0.0,
                },
            }],
            ..WorldConfig::default()
        };
        let w = world(cfg);
        let mut pcm = Vec::new();
        w.synthesize(24_000, &mut pcm);
        let applied = w.applied();
        assert_eq!(applied.len(), 1);
        assert_eq!(applied[0].at_s, 0.25);
        assert_eq!(w.acoustics().ear_gain_db, (-6.0, 0.0));
        // Left RMS over 0.1 s before vs after the change: 6 dB (the scene is near still).
        let rms = |range: std::ops::Range<usize>| {
            let ms: f64 = range
                .clone()
                .map(|i| f64::from(pcm[2 * i]).powi(2))
                .sum::<f64>()
                / range.len() as f64;
            10.0 * ms.log10()
        };
        let drop = rms(7200..12000) - rms(12000..16800);
        assert!((drop - 6.0).abs() < 0.3, "{drop}");
    }

    #[tokio::test(start_paused = true)]
    async fn follower_starts_in_formation_and_the_leader_waits() {
        let cfg = WorldConfig {
            leader_wait_s: 1.0,
            ..WorldConfig::default()
        };
        let w = world(cfg);
        let f = w.follower_pose();
        let l = w.leader_pose();
        assert!(((l.x_m - f.x_m) - 1.5).abs() < 1e-9 && (l.y_m - f.y_m).abs() < 1e-9);
        let mut pcm = Vec::new();
        w.synthesize(48_000, &mut pcm);
        assert_eq!(w.leader_pose(), l, "still waiting");
        w.synthesize(48_000, &mut pcm);
        assert!((w.leader_pose().x_m - l.x_m - 0.3).abs() < 1e-9);
    }

    #[tokio::test(start_paused = true)]
    async fn wheel_tone_and_leader_speed_change_at_their_time() {
        let at = |at_s, change| Scheduled { at_s, change };
        let cfg = WorldConfig {
            schedule: vec![
                at(
                    0.5,
                    Change::WheelGain {
                        left: 0.9,
                        right: 1.0,
                    },
                ),
                at(0.5, Change::ToneHz { hz: 2100.0 }),
                at(1.0, Change::LeaderSpeed { m_s: 0.6 }),
            ],
            ..WorldConfig::default()
        };
        let w = world(cfg);
        let x0 = w.leader_pose().x_m;
        let mut pcm = Vec::new();
        w.synthesize(24_000 - 1, &mut pcm);
        assert!(w.applied().is_empty(), "nothing before 0.5 s");
        w.synthesize(1, &mut pcm);
        w.synthesize(1, &mut pcm);
        assert_eq!(w.applied().len(), 2);
        assert_eq!(
            w.emulator().with_robot(|r| r.conditions()).wheel_gain,
            (0.9, 1.0)
        );
        assert_eq!(w.acoustics().tone_hz, 2100.0);
        w.synthesize(48_000 * 2 - 24_001, &mut pcm);
        // 1 s at 0.3 m/s, then 1 s at 0.6 m/s.
        assert!(
            (w.leader_pose().x_m - x0 - 0.9).abs() < 1e-6,
            "{}",
            w.leader_pose().x_m - x0
        );
    }

    fn pose(x_m: f64, y_m: f64, yaw_deg: f64) -> Pose2 {
        Pose2 {
            x_m,
            y_m,
            yaw_rad: yaw_deg.to_radians(),
        }
    }

    fn near(a: Pose2, b: Pose2) -> bool {
        (a.x_m - b.x_m).abs() < 1e-9
            && (a.y_m - b.y_m).abs() < 1e-9
            && (a.yaw_rad - b.yaw_rad).abs() < 1e-9
    }

    /// `relative` undoes `compose`, and a pose composed with its own relative is itself.
    #[test]
    fn compose_and_relative_are_inverse() {
        let a = pose(1.0, -2.0, 73.0);
        for b in [
            pose(0.0, 0.0, 0.0),
            pose(3.0, 1.0, -20.0),
            pose(-1.5, 0.2, 400.0),
        ] {
            assert!(near(relative(a, compose(a, b)), b));
            assert!(near(compose(a, relative(a, b)), b));
        }
        // A metre ahead of a robot facing +y is +y.
        assert!(near(
            compose(pose(0.0, 0.0, 90.0), pose(1.0, 0.0, 0.0)),
            pose(0.0, 1.0, 90.0)
        ));
    }

    /// The first odometry fed is the follower's start, whatever frame the base counts in;
    /// motion in that frame moves the follower the same way in the world; `to_odom` maps a
    /// world pose back into the base's frame.
    #[tokio::test(start_paused = true)]
    async fn odometry_anchors_at_the_start_and_moves_the_follower() {
        let w = VirtualWorld::new(WorldConfig::default()).unwrap();
        let start = w.follower_pose();
        // 1.5 m behind the leader's start (the course's first corner is rounded).
        let l0 = w.leader_pose();
        assert!(near(start, pose(l0.x_m - 1.5, l0.y_m, 0.0)), "{start:?}");
        // A base whose odometry reads (5, 5) facing −y at the start.
        let odom0 = pose(5.0, 5.0, -90.0);
        w.set_odometry(odom0);
        assert!(near(w.follower_pose(), start));
        // A metre forward and a quarter turn left, in the base's frame.
        w.set_odometry(compose(odom0, pose(1.0, 0.0, 90.0)));
        let moved = pose(start.x_m + 1.0, start.y_m, 90.0);
        assert!(near(w.follower_pose(), moved), "{:?}", w.follower_pose());
        // The leader, 1.5 m ahead of the start, in the base's frame: 1.5 m along −y from
        // (5, 5).
        let l = w.to_odom(l0).unwrap();
        assert!(near(l, pose(5.0, 3.5, -90.0)), "{l:?}");
        assert_eq!(w.odometry_fed(), 2);
    }

    /// After a reconnect the base may count from zero again: the new session's first
    /// odometry is anchored where the follower was, and it moves on from there.
    #[tokio::test(start_paused = true)]
    async fn a_new_session_re_anchors_the_odometry_where_the_follower_was() {
        let w = VirtualWorld::new(WorldConfig::default()).unwrap();
        let start = w.follower_pose();
        w.set_odometry_in_session(pose(0.0, 0.0, 0.0), 1);
        w.set_odometry_in_session(pose(1.0, 0.0, 0.0), 1);
        let was = w.follower_pose();
        assert!(near(was, pose(start.x_m + 1.0, start.y_m, 0.0)), "{was:?}");
        // Session 2 starts counting at zero again: no jump, then the motion adds on.
        w.set_odometry_in_session(pose(0.0, 0.0, 0.0), 2);
        assert!(near(w.follower_pose(), was), "{:?}", w.follower_pose());
        w.set_odometry_in_session(pose(0.5, 0.0, 0.0), 2);
        assert!(near(w.follower_pose(), pose(was.x_m + 0.5, was.y_m, 0.0)));
    }

    /// What the virtual world's ears hear is the acoustics at the odometric pose: the same
    /// samples as the acoustics synthesized directly at that pose.
    #[tokio::test(start_paused = true)]
    async fn the_virtual_ears_hear_the_acoustics_at_the_odometric_pose() {
        let cfg = WorldConfig {
            leader_wait_s: 100.0,
            ..WorldConfig::default()
        };
        let w = VirtualWorld::new(cfg.clone()).unwrap();
        let odom0 = pose(2.0, -1.0, 30.0);
        w.set_odometry(odom0);
        // Turned 40° left in place: the world follower too.
        let turned = compose(odom0, pose(0.0, 0.0, 40.0));
        w.set_odometry(turned);
        let mut got = Vec::new();
        w.synthesize(4800, &mut got);
        w.synthesize(4800, &mut got);
        let l = w.leader_pose();
        let f0 = pose(l.x_m - 1.5, l.y_m, 0.0);
        let f = pose(f0.x_m, f0.y_m, 40.0);
        let mut want = Vec::new();
        let mut a = Acoustics::new(cfg.acoustics.clone());
        a.synthesize(l, l, f0, f, 4800, &mut want);
        a.synthesize(l, l, f, f, 4800, &mut want);
        assert_eq!(got, want);
        let mut ears = w.ears();
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        let mut more = Vec::new();
        // 0.3 s on the clock, 0.2 s already synthesized: 0.1 s due.
        assert_eq!(ears.pull(48_000, &mut more).unwrap(), 4800);
        assert_eq!(ears.name(), VIRTUAL_EARS_NAME);
    }

    /// A real robot cannot be lifted or have its wheels changed by a scenario.
    #[test]
    fn a_virtual_world_refuses_robot_changes() {
        let cfg = WorldConfig {
            schedule: vec![Scheduled {
                at_s: 5.0,
                change: Change::WheelGain {
                    left: 0.9,
                    right: 1.0,
                },
            }],
            ..WorldConfig::default()
        };
        let e = VirtualWorld::new(cfg).err().unwrap().to_string();
        assert!(e.contains("real robot"), "{e}");
    }

    /// A virtual world in a convoy over ROS 2: a robot ahead is heard only once it is
    /// placed, and then exactly as a source standing at its speaker (an omni source there,
    /// in a world of its own: its speaker aims at us), at 1.5 and at 3 m; the leader is
    /// wherever it is told, and `map → odom` composes with the odometry to the world pose.
    #[tokio::test(start_paused = true)]
    async fn a_convoy_robot_is_heard_where_it_is_placed_and_nowhere_before() {
        let world = |source: crate::WorldSource| {
            let mut cfg = WorldConfig {
                leader: LeaderPath::Stationary {
                    x_m: 2.0,
                    y_m: 0.0,
                    yaw_deg: 0.0,
                },
                follower_start: Some((0.0, 0.0, 0.0)),
                ..WorldConfig::default()
            };
            cfg.acoustics.source_level_db = -300.0;
            cfg.acoustics.noise_db = -300.0;
            cfg.acoustics.sources.push(source);
            let w = VirtualWorld::new(cfg).unwrap();
            w.set_odometry(pose(10.0, 0.0, 0.0));
            w
        };
        let source = |carried_by: Option<usize>, x: f64| crate::WorldSource {
            signal: crate::Signal::Code { code: 4 },
            level_db: -20.0,
            path_m: vec![(x, 0.0)],
            speed_m_s: 0.0,
            seed: 0,
            carried_by,
        };
        let power = |w: &VirtualWorld| {
            let mut out = Vec::new();
            w.synthesize(48_000, &mut out);
            // The second half: any glide from the last pose is over.
            let tail = &out[out.len() / 2..];
            tail.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / tail.len() as f64
        };
        let w = world(source(Some(0), 0.0));
        w.set_convoy(2, 1);
        let silent = power(&w);
        assert!(silent < 1e-20, "not placed, nothing plays: {silent:e}");
        for d in [1.5, 3.0] {
            // The robot ahead faces away: its speaker, 0.2 m behind its centre, aims at us.
            w.set_robot_pose(
                0,
                Some(pose(d + crate::acoustics::SPEAKER_BEHIND_M, 0.0, 0.0)),
            );
            let _ = power(&w);
            let heard = power(&w);
            let omni = world(source(None, d));
            let _ = power(&omni);
            let db = 10.0 * (heard / power(&omni)).log10();
            // On its axis but for the ears' half-spacing: the cardioid's 0.998 at 1.5 m.
            assert!(db.abs() < 0.05, "{d} m: {db:.3} dB");
        }
        w.set_robot_pose(0, None);
        let _ = power(&w);
        assert!(power(&w) < 1e-20, "gone again when no longer heard");
        // The leader is wherever it is told.
        w.set_leader_pose(pose(4.0, 1.0, 30.0));
        assert!(near(w.leader_pose(), pose(4.0, 1.0, 30.0)));
        // The odometry started at (10, 0): map → odom puts odometry (11, 0) at x = 1.
        let o = w.odom_in_world().unwrap();
        assert!(
            near(compose(o, pose(11.0, 0.0, 0.0)), pose(1.0, 0.0, 0.0)),
            "{o:?}"
        );
    }
}
