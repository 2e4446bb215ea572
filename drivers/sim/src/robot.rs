//! The robot's side of P2OS, sans-IO: session state machine (sync, OPEN, CLOSE, watchdog),
//! command handling, differential-drive kinematics with the profile's limits, and SIPs.
//!
//! Time is passed in (seconds on the caller's clock); the robot never reads a clock, so the
//! same code runs against tokio's real or paused clock and inside the simulated world.

use std::collections::VecDeque;

use earshot_base::codec::Packet;
use earshot_base::command::{num, Command};
use earshot_base::packets::{
    ConfigPac, Identity, Sip, SipExtensions, FLAG_ESTOP, FLAG_MOTORS_ENABLED,
};
use earshot_base::state::wrap_pi;
use earshot_base::{Pose2, Profile};

/// Settings of an emulated robot.
#[derive(Debug, Clone)]
pub struct RobotConfig {
    /// The model: identity strings, conversion factors and limits.
    pub profile: Profile,
    /// SIP period, s (firmware default 0.1).
    pub sip_cycle_s: f64,
    /// Firmware watchdog, s (default 2): motion stops when no packet arrives for this long.
    pub watchdog_s: f64,
    /// Battery voltage reported, V.
    pub battery_v: f64,
    /// Report the heading as AMRISim does (−2048…2047) rather than as firmware (0…4095).
    pub signed_heading: bool,
    /// Where the robot stands in the world at start (its odometry starts at zero).
    pub start: Pose2,
    /// The walls of the room it drives in, ((x min, x max), (y min, y max)) m, if any: it
    /// cannot drive its centre nearer to one than [`BODY_RADIUS_M`]; pushing against one
    /// stalls both wheels (the SIP says so) and presses the front or rear bumpers.
    pub walls: Option<((f64, f64), (f64, f64))>,
    /// The other robots of its world (a convoy's), as bodies: it cannot drive its centre
    /// nearer to another's than two [`BODY_RADIUS_M`]; pushing against one stalls and bumps
    /// as a wall does.
    pub bodies: Option<Bodies>,
    /// Harder dynamics than the firmware's, for bring-up against the emulator.
    pub dynamics: Dynamics,
}

/// What a real base does that a model robot need not: acceleration a heavier robot or a
/// weaker motor cannot exceed whatever SETA/SETRA say, and a delay between a command's
/// arrival and its effect (USB-serial buffering, a busy microcontroller).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    /// Translational acceleration and deceleration at most, m/s² (None: the commands').
    pub accel_cap_m_s2: Option<f64>,
    /// Rotational acceleration and deceleration at most, deg/s² (None: the commands').
    pub rot_accel_cap_deg_s2: Option<f64>,
    /// Each packet received takes effect after a delay drawn uniformly from this range, s
    /// (in order: never before the one received before it).
    pub command_latency_s: (f64, f64),
    /// Its SIPs report no odometry: the pose fields stay at zero (a base without
    /// encoders), whatever it does.
    pub no_odometry: bool,
    /// Wheel slip (left, right): the share of each wheel's turning that does not move
    /// the robot. The encoders count it all, so odometry drifts from the truth.
    pub wheel_slip: (f64, f64),
}

impl Default for Dynamics {
    fn default() -> Self {
        Self {
            accel_cap_m_s2: None,
            rot_accel_cap_deg_s2: None,
            command_latency_s: (0.0, 0.0),
            no_odometry: false,
            wheel_slip: (0.0, 0.0),
        }
    }
}

/// The robot's footprint as a circle, m (a Pioneer 3-DX is 0.455 × 0.381 m).
pub const BODY_RADIUS_M: f64 = 0.26;

impl RobotConfig {
    /// Firmware defaults for `profile`.
    pub fn new(profile: Profile) -> Self {
        Self {
            profile,
            sip_cycle_s: 0.1,
            watchdog_s: 2.0,
            battery_v: 12.8,
            signed_heading: false,
            start: Pose2::default(),
            walls: None,
            bodies: None,
            dynamics: Dynamics::default(),
        }
    }
}

/// Where every robot of one world stands, shared by their emulators: each robot writes its
/// own centre after every integration step and reads the others' (at most one SIP cycle
/// old, as each emulator advances when its link is served).
#[derive(Debug, Clone)]
pub struct Bodies {
    centres: std::sync::Arc<std::sync::Mutex<Vec<(f64, f64)>>>,
    me: usize,
}

impl Bodies {
    /// One handle per robot for `starts.len()` robots standing at `starts` (x, y m).
    pub fn new(starts: &[(f64, f64)]) -> Vec<Bodies> {
        let centres = std::sync::Arc::new(std::sync::Mutex::new(starts.to_vec()));
        (0..starts.len())
            .map(|me| Bodies {
                centres: centres.clone(),
                me,
            })
            .collect()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<(f64, f64)>> {
        self.centres.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// How far a robot centred at (x, y) overlaps the others, m (summed): 0 when clear.
    fn overlap(&self, x: f64, y: f64) -> f64 {
        self.lock()
            .iter()
            .enumerate()
            .filter(|&(k, _)| k != self.me)
            .map(|(_, &(ox, oy))| (2.0 * BODY_RADIUS_M - (x - ox).hypot(y - oy)).max(0.0))
            .sum()
    }

    fn set(&self, x: f64, y: f64) {
        let me = self.me;
        self.lock()[me] = (x, y);
    }

    /// Every robot's centre now, in the order given.
    pub fn centres(&self) -> Vec<(f64, f64)> {
        self.lock().clone()
    }
}

/// Session state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Session {
    /// Waiting for SYNC `next` (0, 1 or 2), as after power-up or CLOSE.
    WaitSync {
        /// The sync number expected next.
        next: u8,
    },
    /// Synced, waiting for OPEN.
    Synced,
    /// Open: servers running, SIPs flowing.
    Open,
}

/// What the emulated robot is doing, for tests and for the simulated world.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSnapshot {
    /// Ground-truth pose in the world frame.
    pub truth: Pose2,
    /// The firmware's odometry pose (starts at zero, reset by SETO).
    pub odometry: Pose2,
    /// Forward speed, m/s.
    pub linear_m_s: f64,
    /// Turn rate, rad/s.
    pub angular_rad_s: f64,
    /// Session state.
    pub session: Session,
    /// Motors enabled.
    pub motors_enabled: bool,
    /// The watchdog has stopped the robot.
    pub watchdog_tripped: bool,
    /// Sessions opened so far.
    pub sessions_opened: u32,
    /// Packets received with a good checksum.
    pub packets_received: u64,
    /// Pushing against a wall now (its wheels stalled).
    pub against_wall: bool,
    /// Pushing against another robot now (its wheels stalled, its bumpers pressed).
    pub against_body: bool,
    /// Integration steps spent pushing against another robot so far.
    pub body_steps: u64,
}

/// Fault and condition knobs a test or scenario may turn at any time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    /// Multipliers on each wheel's actual speed (1.0 = healthy; 0.9 = 10 % slow).
    pub wheel_gain: (f64, f64),
    /// Wheels stalled (left, right): they do not turn and the SIP says so.
    pub stalled: (bool, bool),
    /// Front bumper bits pressed (0 = none).
    pub front_bumpers: u8,
    /// Rear bumper bits pressed (0 = none).
    pub rear_bumpers: u8,
    /// The E-stop button is pressed: no motion, flag set.
    pub estop_button: bool,
}

impl Default for Conditions {
    fn default() -> Self {
        Self {
            wheel_gain: (1.0, 1.0),
            stalled: (false, false),
            front_bumpers: 0,
            rear_bumpers: 0,
            estop_button: false,
        }
    }
}

/// Where the robot is heading to.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    /// Velocity setpoints, mm/s and deg/s.
    Velocity { v: f64, w: f64 },
    /// Absolute odometric heading setpoint, rad, with translation v mm/s.
    Heading { v: f64, th: f64 },
}

/// An emulated P2OS robot.
#[derive(Debug, Clone)]
pub struct Robot {
    cfg: RobotConfig,
    session: Session,
    motors_enabled: bool,
    target: Target,
    /// Current speeds, mm/s and deg/s.
    v: f64,
    w: f64,
    /// Limits set by SETV/SETA/SETRV/SETRA, in command units.
    max_v: f64,
    accel: f64,
    decel: f64,
    max_w: f64,
    rot_accel: f64,
    rot_decel: f64,
    truth: Pose2,
    odom: Pose2,
    /// Continuous odometric heading, for the SIP's heading field.
    now_s: f64,
    last_packet_s: f64,
    watchdog_tripped: bool,
    sessions_opened: u32,
    packets_received: u64,
    conditions: Conditions,
    wheel_speeds: (f64, f64),
    /// Pushing against a wall this step: 1 forward, −1 backing (stalls and bumpers
    /// reported in the SIP), 0 not.
    against_wall: i8,
    /// Steps spent pushing against a wall.
    wall_steps: u64,
    /// Pushing against another robot this step (one of `against_wall`'s kinds).
    against_body: bool,
    /// Steps spent pushing against another robot.
    body_steps: u64,
    /// Held still (wheels blocked, silently) until this time, s.
    held_until_s: f64,
    log: VecDeque<Command>,
}

/// Commands kept in the robot's log.
const LOG_LEN: usize = 4096;
/// Integration step, s.
const STEP_S: f64 = 0.005;

impl Robot {
    /// A robot at its starting pose, waiting for sync.
    pub fn new(cfg: RobotConfig) -> Self {
        let p = &cfg.profile;
        Self {
            max_v: p.max_speed_m_s * 1000.0,
            accel: p.accel_m_s2 * 1000.0,
            decel: p.decel_m_s2 * 1000.0,
            max_w: p.max_turn_rate_deg_s,
            rot_accel: p.rot_accel_deg_s2,
            rot_decel: p.rot_decel_deg_s2,
            truth: cfg.start,
            cfg,
            session: Session::WaitSync { next: 0 },
            motors_enabled: false,
            target: Target::Velocity { v: 0.0, w: 0.0 },
            v: 0.0,
            w: 0.0,
            odom: Pose2::default(),
            now_s: 0.0,
            last_packet_s: 0.0,
            watchdog_tripped: false,
            sessions_opened: 0,
            packets_received: 0,
            conditions: Conditions::default(),
            wheel_speeds: (0.0, 0.0),
            against_wall: 0,
            wall_steps: 0,
            against_body: false,
            body_steps: 0,
            held_until_s: 0.0,
            log: VecDeque::new(),
        }
    }

    /// Sets the SIP period, s (read when a link is served).
    pub fn set_sip_cycle_s(&mut self, s: f64) {
        self.cfg.sip_cycle_s = s;
    }

    /// Sets harder dynamics (caps apply from the next step; the latency to packets
    /// received from now on).
    pub fn set_dynamics(&mut self, d: Dynamics) {
        self.cfg.dynamics = d;
    }

    /// The configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.cfg
    }

    /// Current conditions.
    pub fn conditions(&self) -> Conditions {
        self.conditions
    }

    /// Integration steps spent pushing against a wall so far.
    pub fn wall_steps(&self) -> u64 {
        self.wall_steps
    }

    /// Changes conditions (faults) from now on.
    pub fn set_conditions(&mut self, c: Conditions) {
        self.conditions = c;
    }

    /// Puts the robot at a world pose (teleport; odometry unchanged).
    pub fn set_truth(&mut self, pose: Pose2) {
        self.truth = pose;
    }

    /// Sets the robot down at a world pose, at rest, and holds its wheels for `hold_s`
    /// whatever it is told: a start from standstill, as a hand would set it down, so that
    /// neither the speed it had nor the ticks it heard before it was moved carry over.
    pub fn set_down(&mut self, pose: Pose2, hold_s: f64) {
        self.truth = pose;
        self.v = 0.0;
        self.w = 0.0;
        self.held_until_s = self.now_s + hold_s.max(0.0);
    }

    /// The session state.
    pub fn session(&self) -> Session {
        self.session
    }

    /// Whether SIPs are due.
    pub fn is_open(&self) -> bool {
        self.session == Session::Open
    }

    /// Commands received, oldest first (bounded).
    pub fn log(&self) -> impl Iterator<Item = &Command> {
        self.log.iter()
    }

    /// A snapshot for observers.
    pub fn snapshot(&self) -> RobotSnapshot {
        RobotSnapshot {
            truth: self.truth,
            odometry: self.odom,
            linear_m_s: self.v / 1000.0,
            angular_rad_s: self.w.to_radians(),
            session: self.session,
            motors_enabled: self.motors_enabled,
            watchdog_tripped: self.watchdog_tripped,
            sessions_opened: self.sessions_opened,
            packets_received: self.packets_received,
            against_wall: self.against_wall != 0 && !self.against_body,
            against_body: self.against_body,
            body_steps: self.body_steps,
        }
    }

    /// Handles one received packet at `now_s` (after advancing to it); returns the replies.
    pub fn handle(&mut self, packet: &Packet, now_s: f64) -> Vec<Packet> {
        self.advance_to(now_s);
        self.packets_received += 1;
        self.last_packet_s = now_s;
        self.watchdog_tripped = false;
        match self.session {
            Session::WaitSync { next } => {
                // Sync numbers are answered even out of order (AMRISim does the same), so a
                // client that restarts its handshake is never stuck.
                if packet.kind <= 2 {
                    let n = packet.kind;
                    self.session = if n == 2 {
                        Session::Synced
                    } else {
                        Session::WaitSync {
                            next: (n + 1).max(next.min(2)),
                        }
                    };
                    return vec![self.sync_reply(n)];
                }
                Vec::new()
            }
            Session::Synced => match packet.kind {
                num::OPEN => {
                    self.open_session();
                    Vec::new()
                }
                n if n <= 2 => {
                    self.session = Session::WaitSync { next: 0 };
                    self.handle(packet, now_s)
                }
                _ => Vec::new(),
            },
            Session::Open => {
                let cmd = Command::from_packet(packet);
                // A bring-up tool shows what it was told (`--log debug`).
                tracing::debug!("emulator t={:.2} s received {cmd:?}", now_s);
                if self.log.len() == LOG_LEN {
                    self.log.pop_front();
                }
                self.log.push_back(cmd.clone());
                self.command(cmd)
            }
        }
    }

    fn sync_reply(&self, n: u8) -> Packet {
        if n == 2 {
            let (name, class, subclass) = self.cfg.profile.identity;
            Identity {
                name: name.into(),
                class: class.into(),
                subclass: subclass.into(),
            }
            .encode()
        } else {
            Packet::new(n, Vec::new())
        }
    }

    fn open_session(&mut self) {
        self.session = Session::Open;
        self.sessions_opened += 1;
        // Motors are disabled after every connect, whatever their state before (§3.1).
        self.motors_enabled = false;
        self.target = Target::Velocity { v: 0.0, w: 0.0 };
        let p = &self.cfg.profile;
        self.max_v = p.max_speed_m_s * 1000.0;
        self.max_w = p.max_turn_rate_deg_s;
    }

    fn close_session(&mut self) {
        self.session = Session::WaitSync { next: 0 };
        self.motors_enabled = false;
        self.target = Target::Velocity { v: 0.0, w: 0.0 };
    }

    fn set_velocity(&mut self, v: Option<f64>, w: Option<f64>) {
        let (old_v, old_w) = match self.target {
            Target::Velocity { v, w } => (v, w),
            Target::Heading { v, .. } => (v, 0.0),
        };
        self.target = Target::Velocity {
            v: v.unwrap_or(old_v),
            w: w.unwrap_or(old_w),
        };
    }

    fn command(&mut self, cmd: Command) -> Vec<Packet> {
        let top_v = self.cfg.profile.max_speed_m_s * 1000.0;
        let top_w = self.cfg.profile.max_turn_rate_deg_s;
        match cmd {
            Command::Close => self.close_session(),
            Command::Open | Command::Pulse | Command::Sync(_) => {}
            Command::Enable(on) => {
                self.motors_enabled = on && !self.conditions.estop_button;
                if !on {
                    self.target = Target::Velocity { v: 0.0, w: 0.0 };
                }
            }
            Command::Config => return vec![self.config_pac()],
            Command::Vel(v) => self.set_velocity(Some(f64::from(v)), None),
            Command::RotVel(w) => self.set_velocity(None, Some(f64::from(w))),
            Command::Vel2 { left, right } => {
                // Firmware recomposes wheel speeds into translation and rotation (§5).
                let d = self.cfg.profile.vel2_divisor_mm_s;
                let (l, r) = (f64::from(left) * d, f64::from(right) * d);
                let track_mm = self.cfg.profile.track_m() * 1000.0;
                self.target = Target::Velocity {
                    v: (l + r) / 2.0,
                    w: ((r - l) / track_mm).to_degrees(),
                };
            }
            Command::Head(deg) => {
                let v = self.target_v();
                let th = nearest_heading(self.odom.yaw_rad, f64::from(deg).to_radians());
                self.target = Target::Heading { v, th };
            }
            Command::DeltaHead(deg) => {
                let v = self.target_v();
                let base = match self.target {
                    Target::Heading { th, .. } => th,
                    Target::Velocity { .. } => self.odom.yaw_rad,
                };
                self.target = Target::Heading {
                    v,
                    th: base + f64::from(deg).to_radians(),
                };
            }
            Command::Stop => self.target = Target::Velocity { v: 0.0, w: 0.0 },
            Command::EStop => {
                self.target = Target::Velocity { v: 0.0, w: 0.0 };
                self.v = 0.0;
                self.w = 0.0;
            }
            Command::SetMaxVel(v) => self.max_v = f64::from(v.abs()).min(top_v),
            Command::SetMaxRotVel(w) => self.max_w = f64::from(w.abs()).min(top_w),
            // Negative SETA/SETRA set the deceleration (pitfall 6).
            Command::SetAccel(a) if a >= 0 => self.accel = f64::from(a),
            Command::SetAccel(a) => self.decel = f64::from(-a),
            Command::SetRotAccel(a) if a >= 0 => self.rot_accel = f64::from(a),
            Command::SetRotAccel(a) => self.rot_decel = f64::from(-a),
            Command::ResetOdometry => self.odom = Pose2::default(),
            Command::Sonar(_) | Command::BumpStall(_) | Command::Other { .. } => {}
        }
        Vec::new()
    }

    fn target_v(&self) -> f64 {
        match self.target {
            Target::Velocity { v, .. } | Target::Heading { v, .. } => v,
        }
    }

    fn config_pac(&self) -> Packet {
        let p = &self.cfg.profile;
        let (name, class, subclass) = p.identity;
        ConfigPac {
            class: class.into(),
            subclass: subclass.into(),
            serial: "EMU".into(),
            rot_vel_top: p.max_turn_rate_deg_s as u16,
            trans_vel_top: (p.max_speed_m_s * 1000.0) as u16,
            name: name.into(),
            sip_cycle_ms: (self.cfg.sip_cycle_s * 1000.0).round() as u8,
            host_baud: 0,
            watchdog_ms: (self.cfg.watchdog_s * 1000.0) as u16,
            rot_vel_max: self.max_w as u16,
            trans_vel_max: self.max_v as u16,
            rot_accel: self.rot_accel as u16,
            rot_decel: self.rot_decel as u16,
            trans_accel: self.accel as u16,
            trans_decel: self.decel as u16,
        }
        .encode()
    }

    /// Advances the kinematics and the watchdog to `now_s`.
    pub fn advance_to(&mut self, now_s: f64) {
        while now_s - self.now_s > 1e-12 {
            let dt = (now_s - self.now_s).min(STEP_S);
            self.step(dt);
            self.now_s += dt;
        }
    }

    /// The robot's own clock, s.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    fn step(&mut self, dt: f64) {
        if self.is_open() && self.now_s - self.last_packet_s > self.cfg.watchdog_s {
            self.watchdog_tripped = true;
        }
        let can_move = self.is_open()
            && self.motors_enabled
            && !self.watchdog_tripped
            && !self.conditions.estop_button;
        let (v_goal, w_goal) = if can_move {
            match self.target {
                Target::Velocity { v, w } => (v, w),
                Target::Heading { v, th } => {
                    // Turn at the highest rate from which the rotational deceleration still
                    // stops on the setpoint.
                    let err = (th - self.odom.yaw_rad).to_degrees();
                    let w = (2.0 * self.rot_decel * err.abs()).sqrt().min(self.max_w);
                    (v, w.copysign(err))
                }
            }
        } else {
            (0.0, 0.0)
        };
        let v_goal = v_goal.clamp(-self.max_v, self.max_v);
        let w_goal = w_goal.clamp(-self.max_w, self.max_w);
        let d = self.cfg.dynamics;
        let cap = |x: f64, c: Option<f64>, unit: f64| c.map_or(x, |c| x.min(c * unit));
        let (acc, dec) = (
            cap(self.accel, d.accel_cap_m_s2, 1000.0),
            cap(self.decel, d.accel_cap_m_s2, 1000.0),
        );
        let (racc, rdec) = (
            cap(self.rot_accel, d.rot_accel_cap_deg_s2, 1.0),
            cap(self.rot_decel, d.rot_accel_cap_deg_s2, 1.0),
        );
        self.v = ramp(self.v, v_goal, acc, dec, dt);
        self.w = ramp(self.w, w_goal, racc, rdec, dt);
        if self.conditions.estop_button || self.now_s < self.held_until_s {
            self.v = 0.0;
            self.w = 0.0;
        }
        // Wheels, with faults applied: what the ground and the encoders both see.
        let half_track_mm = self.cfg.profile.track_m() * 500.0;
        let w_rad = self.w.to_radians();
        let (mut l, mut r) = (
            self.v - w_rad * half_track_mm,
            self.v + w_rad * half_track_mm,
        );
        l *= self.conditions.wheel_gain.0;
        r *= self.conditions.wheel_gain.1;
        if self.conditions.stalled.0 {
            l = 0.0;
        }
        if self.conditions.stalled.1 {
            r = 0.0;
        }
        let mut v_m = (l + r) / 2000.0;
        let w = (r - l) / (2.0 * half_track_mm);
        // A wall or another robot stops the translation (the wheels stall against it;
        // turning in place is free): the ground truth and the encoders both stay put.
        self.against_wall = 0;
        self.against_body = false;
        if v_m != 0.0 && (self.cfg.walls.is_some() || self.cfg.bodies.is_some()) {
            let mid = self.truth.yaw_rad + w * dt / 2.0;
            let (nx, ny) = (
                self.truth.x_m + v_m * mid.cos() * dt,
                self.truth.y_m + v_m * mid.sin() * dt,
            );
            let rad = BODY_RADIUS_M;
            let walls = |x: f64, y: f64| match self.cfg.walls {
                Some(((x0, x1), (y0, y1))) => {
                    (x0 + rad - x).max(0.0)
                        + (x - x1 + rad).max(0.0)
                        + (y0 + rad - y).max(0.0)
                        + (y - y1 + rad).max(0.0)
                }
                None => 0.0,
            };
            let bodies = |x: f64, y: f64| self.cfg.bodies.as_ref().map_or(0.0, |b| b.overlap(x, y));
            let (tx, ty) = (self.truth.x_m, self.truth.y_m);
            let wall = walls(nx, ny) > walls(tx, ty);
            let body = bodies(nx, ny) > bodies(tx, ty);
            if wall || body {
                // The wheels do not turn: the actual speed is zero, whatever the setpoint.
                self.against_wall = if v_m > 0.0 { 1 } else { -1 };
                self.against_body = body && !wall;
                v_m = 0.0;
                self.v = 0.0;
                l = -w * half_track_mm;
                r = w * half_track_mm;
                if self.against_body {
                    self.body_steps += 1;
                } else {
                    self.wall_steps += 1;
                }
            }
        }
        self.wheel_speeds = (l, r);
        // The ground moves by what the wheels did not slip; the encoders count it all.
        let (sl, sr) = self.cfg.dynamics.wheel_slip;
        let (lg, rg) = (l * (1.0 - sl), r * (1.0 - sr));
        let ground = if self.against_wall != 0 {
            (0.0, (rg - lg) / (2.0 * half_track_mm))
        } else {
            ((lg + rg) / 2000.0, (rg - lg) / (2.0 * half_track_mm))
        };
        for (pose, (v_m, w)) in [(&mut self.truth, ground), (&mut self.odom, (v_m, w))] {
            // Midpoint integration: exact for constant v, w over a step to second order.
            let mid = pose.yaw_rad + w * dt / 2.0;
            pose.x_m += v_m * mid.cos() * dt;
            pose.y_m += v_m * mid.sin() * dt;
            pose.yaw_rad += w * dt;
        }
        if let Some(b) = &self.cfg.bodies {
            b.set(self.truth.x_m, self.truth.y_m);
        }
    }

    /// The SIP describing the robot now (platform units, 15-bit X/Y, wrapped heading).
    pub fn sip(&self) -> Sip {
        let p = &self.cfg.profile;
        let to_units =
            |m: f64| ((m * 1000.0 / p.dist_conv_mm).round() as i64).rem_euclid(32768) as u16;
        let turn = i64::from(p.angle_units_per_turn);
        let th_units = (self.odom.yaw_rad / p.angle_conv_rad()).round() as i64;
        let mut th = if self.cfg.dynamics.no_odometry {
            0
        } else {
            th_units.rem_euclid(turn)
        };
        let to_units = |m: f64| {
            if self.cfg.dynamics.no_odometry {
                0
            } else {
                to_units(m)
            }
        };
        if self.cfg.signed_heading && th >= turn / 2 {
            th -= turn;
        }
        let vel = |mm_s: f64| (mm_s / p.vel_conv_mm_s).round().clamp(-32767.0, 32767.0) as i16;
        let c = &self.conditions;
        let wall = self.against_wall != 0;
        let front = if self.against_wall > 0 {
            0x7F
        } else {
            c.front_bumpers & 0x7F
        };
        let rear = u16::from(if self.against_wall < 0 {
            0x7F
        } else {
            c.rear_bumpers & 0x7F
        });
        let stall_and_bumpers = u16::from(c.stalled.0 || wall)
            | (rear << 1)
            | (u16::from(c.stalled.1 || wall) << 8)
            | (u16::from(front) << 9);
        let mut flags = 0;
        if self.motors_enabled {
            flags |= FLAG_MOTORS_ENABLED;
        }
        if c.estop_button {
            flags |= FLAG_ESTOP;
        }
        let arcos = p.key.ends_with("-sh");
        let battery_dv = (self.cfg.battery_v * 10.0).round().clamp(0.0, 255.0) as u8;
        Sip {
            moving: self.v.abs() > 0.5 || self.w.abs() > 0.05,
            x: to_units(self.odom.x_m),
            y: to_units(self.odom.y_m),
            th: th as i16,
            left_vel: vel(self.wheel_speeds.0),
            right_vel: vel(self.wheel_speeds.1),
            battery_dv,
            stall_and_bumpers,
            control: th as i16,
            flags,
            compass: 0,
            sonars: self.sonar_readings(),
            digin: 0xFF,
            digout: 0xFF,
            ext: if arcos {
                SipExtensions {
                    battery_dv_x10: Some(u16::from(battery_dv)),
                    charge_state: Some(0),
                    rot_vel_x10: Some((self.w * 10.0).round() as i16),
                    fault_flags: Some(0),
                    lat_vel: Some(0),
                    temperature_c: Some(-127),
                    state_of_charge: Some(0),
                }
            } else {
                SipExtensions::default()
            },
            ..Sip::default()
        }
    }
}

impl Robot {
    /// New sonar readings for this SIP: four transducers a cycle, in firing order, as real
    /// firmware reports only fresh ones. The emulated world has no obstacles, so each reads
    /// the 5 m no-echo range AMRISim reports.
    fn sonar_readings(&self) -> Vec<(u8, u16)> {
        let p = &self.cfg.profile;
        let n = usize::from(p.sonars);
        if n == 0 {
            return Vec::new();
        }
        let cycle = (self.now_s / self.cfg.sip_cycle_s.max(1e-3)).round() as usize;
        let range = (5000.0 / p.range_conv_mm).round().min(f64::from(u16::MAX)) as u16;
        (0..4.min(n))
            .map(|k| (((cycle * 4 + k) % n) as u8, range))
            .collect()
    }
}

/// Moves `cur` toward `goal` by at most `accel·dt` when speeding up and `decel·dt` when
/// slowing down (including through zero).
fn ramp(cur: f64, goal: f64, accel: f64, decel: f64, dt: f64) -> f64 {
    let speeding_up = goal.abs() > cur.abs() && (cur == 0.0 || goal.signum() == cur.signum());
    let rate = if speeding_up { accel } else { decel };
    let max = rate.max(0.0) * dt;
    cur + (goal - cur).clamp(-max, max)
}

/// The continuous heading nearest `current` that has the absolute direction `target`.
fn nearest_heading(current: f64, target: f64) -> f64 {
    current + wrap_pi(target - current)
}

#[cfg(test)]
mod tests {
    use super::*;
    use earshot_base::profile;

    fn open_robot() -> Robot {
        open_robot_with(RobotConfig::new(profile::by_key("p3dx").unwrap()))
    }

    /// A robot of `cfg`, synced, open and its motors enabled.
    fn open_robot_with(cfg: RobotConfig) -> Robot {
        let mut r = Robot::new(cfg);
        for n in 0..3 {
            assert_eq!(r.handle(&Packet::new(n, vec![]), 0.0)[0].kind, n);
        }
        r.handle(&Command::Open.to_packet(), 0.0);
        r.handle(&Command::Enable(true).to_packet(), 0.0);
        r
    }

    #[test]
    fn accelerates_cruises_and_stops_by_the_profile() {
        let mut r = open_robot();
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        r.handle(&Command::Pulse.to_packet(), 1.0);
        // 300 mm/s² for 1 s: 0.15 m, at full speed.
        assert!((r.snapshot().truth.x_m - 0.15).abs() < 1e-3);
        assert!((r.snapshot().linear_m_s - 0.3).abs() < 1e-9);
        r.handle(&Command::Stop.to_packet(), 1.0);
        r.advance_to(3.0);
        assert!((r.snapshot().truth.x_m - 0.30).abs() < 1e-3);
        assert_eq!(r.snapshot().linear_m_s, 0.0);
    }

    /// Slip moves the ground less than the wheels turn, and the encoders count the
    /// turning: 2 % slip on the right wheel drifts the odometry's heading and position
    /// from the truth; none keeps them equal.
    #[test]
    fn wheel_slip_drifts_the_odometry_from_the_truth() {
        let drive = |slip: (f64, f64)| {
            let mut r = open_robot();
            r.set_dynamics(Dynamics {
                wheel_slip: slip,
                ..Default::default()
            });
            r.handle(&Command::Vel(300).to_packet(), 0.0);
            for k in 1..=10 {
                r.handle(&Command::Pulse.to_packet(), k as f64);
            }
            r.snapshot()
        };
        let clean = drive((0.0, 0.0));
        assert_eq!(clean.truth, clean.odometry);
        let s = drive((0.0, 0.02));
        // The odometry drives straight; the truth curves right (the right wheel slips) and
        // covers 1 % less ground.
        assert!(s.odometry.yaw_rad.abs() < 1e-12 && s.odometry.y_m.abs() < 1e-9);
        assert!(
            s.truth.yaw_rad < -0.01 && s.truth.y_m < -0.01,
            "{:?}",
            s.truth
        );
        assert!((s.truth.x_m - 0.99 * s.odometry.x_m).abs() < 0.02, "{s:?}");
    }

    /// An acceleration cap holds whatever SETA says: 0.1 m/s² takes 3 s to 0.3 m/s.
    #[test]
    fn an_acceleration_cap_holds_against_the_commands() {
        let mut r = open_robot();
        r.set_dynamics(Dynamics {
            accel_cap_m_s2: Some(0.1),
            rot_accel_cap_deg_s2: Some(20.0),
            ..Default::default()
        });
        r.handle(&Command::SetAccel(2000).to_packet(), 0.0);
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        r.handle(&Command::Pulse.to_packet(), 1.0);
        assert!(
            (r.snapshot().linear_m_s - 0.1).abs() < 1e-6,
            "{:?}",
            r.snapshot()
        );
        r.handle(&Command::Pulse.to_packet(), 3.0);
        assert!((r.snapshot().linear_m_s - 0.3).abs() < 1e-6);
        // ½·0.1·3² = 0.45 m.
        assert!(
            (r.snapshot().truth.x_m - 0.45).abs() < 2e-3,
            "{:?}",
            r.snapshot()
        );
        r.handle(&Command::RotVel(60).to_packet(), 3.0);
        r.handle(&Command::Pulse.to_packet(), 4.0);
        assert!((r.snapshot().angular_rad_s.to_degrees() - 20.0).abs() < 1e-6);
    }

    #[test]
    fn a_wall_stops_the_robot_stalls_its_wheels_and_lets_it_turn_away() {
        let mut cfg = RobotConfig::new(profile::by_key("p3dx").unwrap());
        cfg.walls = Some(((-5.0, 1.0), (-5.0, 5.0)));
        let mut r = open_robot_with(cfg);
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        for k in 1..=8 {
            r.handle(&Command::Pulse.to_packet(), k as f64);
        }
        // Driving +x at 0.3 m/s from 0: stopped with its centre a body radius short of x = 1.
        let s = r.snapshot();
        assert!(
            (s.truth.x_m - (1.0 - BODY_RADIUS_M)).abs() < 0.01,
            "{:?}",
            s.truth
        );
        assert_eq!(s.truth, s.odometry, "the encoders stall with the wheels");
        let sip = r.sip();
        assert_eq!(sip.stall_and_bumpers & 0x101, 0x101, "both wheels stalled");
        assert_ne!(sip.stall_and_bumpers >> 9, 0, "front bumpers pressed");
        assert!(r.wall_steps() > 0);
        // Backing off is free.
        r.handle(&Command::Vel(-200).to_packet(), 8.0);
        r.handle(&Command::Pulse.to_packet(), 10.0);
        assert!(r.snapshot().truth.x_m < 1.0 - BODY_RADIUS_M - 0.2);
        assert_eq!(r.sip().stall_and_bumpers, 0);
    }

    /// Two robots of one world: the one behind drives into the one standing 2 m ahead and
    /// stops with their centres two body radii apart, its wheels stalled and its front
    /// bumpers pressed; the one ahead is not pushed.
    #[test]
    fn a_robot_ahead_is_a_body_the_one_behind_stops_at() {
        let bodies = Bodies::new(&[(0.0, 0.0), (2.0, 0.0)]);
        let mut cfg = RobotConfig::new(profile::by_key("p3dx").unwrap());
        cfg.bodies = Some(bodies[0].clone());
        let mut r = open_robot_with(cfg);
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        for k in 1..=10 {
            r.handle(&Command::Pulse.to_packet(), k as f64);
        }
        let s = r.snapshot();
        assert!(
            (s.truth.x_m - (2.0 - 2.0 * BODY_RADIUS_M)).abs() < 0.01,
            "{:?}",
            s.truth
        );
        assert!(s.against_body && !s.against_wall);
        assert!(s.body_steps > 0);
        assert_eq!(r.wall_steps(), 0);
        let sip = r.sip();
        assert_eq!(sip.stall_and_bumpers & 0x101, 0x101, "both wheels stalled");
        assert_ne!(sip.stall_and_bumpers >> 9, 0, "front bumpers pressed");
        assert_eq!(
            bodies[1].centres()[1],
            (2.0, 0.0),
            "the one ahead stays put"
        );
        assert!((bodies[1].centres()[0].0 - s.truth.x_m).abs() < 1e-12);
        // Turning away and driving on is free.
        r.handle(&Command::Vel(0).to_packet(), 10.0);
        r.handle(&Command::RotVel(45).to_packet(), 10.0);
        r.handle(&Command::Pulse.to_packet(), 12.0);
        r.handle(&Command::RotVel(0).to_packet(), 12.0);
        r.handle(&Command::Vel(300).to_packet(), 12.0);
        r.handle(&Command::Pulse.to_packet(), 14.0);
        let s = r.snapshot();
        assert!(!s.against_body, "{:?}", s.truth);
        assert!(s.truth.y_m > 0.3, "{:?}", s.truth);
    }

    #[test]
    fn set_down_at_rest_holds_the_wheels_then_lets_go() {
        let mut r = open_robot();
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        r.handle(&Command::RotVel(20).to_packet(), 0.0);
        r.handle(&Command::Pulse.to_packet(), 1.0);
        assert!(r.snapshot().linear_m_s > 0.29);
        let there = Pose2 {
            x_m: 2.0,
            y_m: -1.0,
            yaw_rad: 0.5,
        };
        r.set_down(there, 0.5);
        assert_eq!(r.snapshot().linear_m_s, 0.0);
        // Still told to drive and turn, but held: not a millimetre, not a degree.
        r.handle(&Command::Pulse.to_packet(), 1.45);
        let held = r.snapshot().truth;
        assert!((held.x_m - 2.0).abs() < 1e-12 && (held.y_m + 1.0).abs() < 1e-12);
        assert!((held.yaw_rad - 0.5).abs() < 1e-12);
        // Let go: it accelerates from rest to the setpoint it was given.
        r.handle(&Command::Pulse.to_packet(), 2.0);
        let s = r.snapshot();
        assert!(s.truth.x_m > 2.0 && s.linear_m_s > 0.1, "{s:?}");
    }

    #[test]
    fn watchdog_stops_and_resumes() {
        let mut r = open_robot();
        r.handle(&Command::Vel(200).to_packet(), 0.0);
        r.advance_to(5.0);
        let s = r.snapshot();
        assert!(s.watchdog_tripped);
        assert_eq!(s.linear_m_s, 0.0);
        // Next command: accelerates back to the last setpoint.
        r.handle(&Command::Pulse.to_packet(), 5.0);
        r.advance_to(6.0);
        assert!((r.snapshot().linear_m_s - 0.2).abs() < 1e-9);
    }

    #[test]
    fn motors_disabled_after_every_open() {
        let mut r = open_robot();
        r.handle(&Command::Close.to_packet(), 0.0);
        assert_eq!(r.session(), Session::WaitSync { next: 0 });
        for n in 0..3 {
            r.handle(&Packet::new(n, vec![]), 0.0);
        }
        r.handle(&Command::Open.to_packet(), 0.0);
        assert!(!r.snapshot().motors_enabled);
        r.handle(&Command::Vel(300).to_packet(), 0.0);
        r.advance_to(1.0);
        assert_eq!(r.snapshot().truth.x_m, 0.0);
    }

    #[test]
    fn dhead_turns_by_the_angle() {
        let mut r = open_robot();
        r.handle(&Command::DeltaHead(90).to_packet(), 0.0);
        for t in 1..=10 {
            r.handle(&Command::Pulse.to_packet(), f64::from(t));
        }
        assert!((r.snapshot().odometry.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 0.01);
    }

    #[test]
    fn sip_encodes_odometry_in_platform_units() {
        let mut r = open_robot();
        r.odom = Pose2 {
            x_m: 20.0,
            y_m: -1.0,
            yaw_rad: -0.5 * std::f64::consts::PI,
        };
        let sip = r.sip();
        // 20 m / 0.485 mm = 41237 units → 15-bit wrap.
        assert_eq!(sip.x, (41237 % 32768) as u16);
        assert_eq!(sip.y, (32768 - 2062) as u16);
        assert_eq!(sip.th, 3072);
    }

    #[test]
    fn vel2_recomposes_into_translation_and_rotation() {
        let mut r = open_robot();
        r.handle(
            &Command::Vel2 {
                left: 10,
                right: 10,
            }
            .to_packet(),
            0.0,
        );
        r.advance_to(1.5);
        assert!((r.snapshot().linear_m_s - 0.2).abs() < 1e-9);
        assert!(r.snapshot().angular_rad_s.abs() < 1e-9);
    }
}

#[cfg(test)]
mod sip_tests {
    use super::*;
    use earshot_base::profile;

    #[test]
    fn sips_rotate_through_every_sonar_in_platform_units() {
        let mut r = Robot::new(RobotConfig::new(profile::by_key("p2dx").unwrap()));
        let mut seen = std::collections::BTreeSet::new();
        for i in 0..4 {
            r.advance_to(f64::from(i) * 0.1);
            for (n, range) in r.sip().sonars {
                seen.insert(n);
                // 5000 mm / 0.268 mm per unit on P2OS-era firmware.
                assert_eq!(range, 18657);
            }
        }
        assert_eq!(seen.len(), 16);
        let decoded = Sip::decode(&r.sip().encode()).unwrap();
        assert_eq!(decoded.sonars.len(), 4);
    }
}
