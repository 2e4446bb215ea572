//! The robot's state in SI units and REP-103 axes, built from the SIP stream: continuous
//! odometry from the firmware's wrapping counters, wheel speeds, battery, stall, bumpers.
//!
//! Sans-IO: the caller passes the receive time of each SIP in seconds on its own clock.

use crate::packets::{Sip, FLAG_ESTOP, FLAG_MOTORS_ENABLED};
use crate::profile::Profile;

/// A planar pose in the `odom` frame: x forward at start, y left, yaw counter-clockwise.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Pose2 {
    /// m.
    pub x_m: f64,
    /// m.
    pub y_m: f64,
    /// rad, continuous (not wrapped), so a robot that turned twice reads 4π.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// Yaw wrapped into (−π, π].
    pub fn yaw_wrapped_rad(&self) -> f64 {
        wrap_pi(self.yaw_rad)
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a.rem_euclid(t);
    if w > std::f64::consts::PI {
        w - t
    } else {
        w
    }
}

/// Unwraps the SIP's 15-bit X/Y and heading counters into continuous counts.
///
/// Each step takes the difference modulo the counter's range, read as the shorter way round
/// (ARIA's rule, reference §7): X/Y mod 32768, heading mod units-per-turn. So it tolerates
/// real firmware's 0…4095 heading and AMRISim's signed −2048…2047 alike (pitfall 9), and
/// never loses a roll-over as long as a robot moves less than half a range between SIPs.
#[derive(Debug, Clone)]
pub struct OdometryUnwrap {
    units_per_turn: i64,
    last: Option<(u16, u16, i16)>,
    x: i64,
    y: i64,
    th: i64,
}

fn shortest(delta: i64, range: i64) -> i64 {
    let d = delta.rem_euclid(range);
    if d >= range / 2 {
        d - range
    } else {
        d
    }
}

impl OdometryUnwrap {
    /// A fresh unwrapper; `units_per_turn` is the profile's heading resolution.
    pub fn new(units_per_turn: u16) -> Self {
        Self {
            units_per_turn: i64::from(units_per_turn.max(1)),
            last: None,
            x: 0,
            y: 0,
            th: 0,
        }
    }

    /// Takes one SIP's raw counters, returns continuous (x, y, th) counts. The first SIP
    /// defines the starting counts as they are (so the pose starts at the robot's odometry).
    pub fn update(&mut self, x: u16, y: u16, th: i16) -> (i64, i64, i64) {
        let (x, y) = (x & 0x7FFF, y & 0x7FFF);
        match self.last {
            None => {
                self.x = i64::from(x);
                self.y = i64::from(y);
                self.th = i64::from(th).rem_euclid(self.units_per_turn);
                if self.th >= self.units_per_turn / 2 {
                    self.th -= self.units_per_turn;
                }
            }
            Some((lx, ly, lth)) => {
                self.x += shortest(i64::from(x) - i64::from(lx), 32768);
                self.y += shortest(i64::from(y) - i64::from(ly), 32768);
                self.th += shortest(i64::from(th) - i64::from(lth), self.units_per_turn);
            }
        }
        self.last = Some((x, y, th));
        (self.x, self.y, self.th)
    }

    /// Forgets history, e.g. after a reconnect or SETO: the next SIP starts afresh.
    pub fn reset(&mut self) {
        self.last = None;
    }
}

/// The robot as the client last saw it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RobotState {
    /// Odometric pose.
    pub pose: Pose2,
    /// Left wheel speed, m/s.
    pub left_wheel_m_s: f64,
    /// Right wheel speed, m/s.
    pub right_wheel_m_s: f64,
    /// Forward speed, m/s (mean of the wheels).
    pub linear_m_s: f64,
    /// Turn rate, rad/s, counter-clockwise positive (from ROTVEL when sent).
    pub angular_rad_s: f64,
    /// Battery, V.
    pub battery_v: f64,
    /// Left wheel stalled.
    pub left_stalled: bool,
    /// Right wheel stalled.
    pub right_stalled: bool,
    /// Front bumper bits (SIP bits 9–15).
    pub front_bumpers: u8,
    /// Rear bumper bits (SIP bits 1–7).
    pub rear_bumpers: u8,
    /// Motors enabled.
    pub motors_enabled: bool,
    /// E-stop button pressed.
    pub estop_pressed: bool,
    /// The firmware reported the robot moving (SIP type 0x33).
    pub moving: bool,
    /// SIPs received this session.
    pub sips: u64,
    /// SIP rate over the recent window, Hz.
    pub sip_hz: f64,
    /// Packets dropped for a bad checksum this session.
    pub checksum_errors: u64,
    /// Well-framed packets that were not valid SIPs (short, malformed).
    pub malformed: u64,
    /// Receive time of the last SIP, seconds on the caller's clock.
    pub last_sip_s: Option<f64>,
}

impl RobotState {
    /// True when a bumper is pressed or a wheel stalls: reasons to stop.
    pub fn blocked(&self) -> bool {
        self.left_stalled || self.right_stalled || self.front_bumpers != 0 || self.rear_bumpers != 0
    }
}

/// Turns SIPs into [`RobotState`] for one profile.
#[derive(Debug, Clone)]
pub struct StateTracker {
    profile: Profile,
    unwrap: OdometryUnwrap,
    state: RobotState,
    recent: std::collections::VecDeque<f64>,
}

/// Window over which the SIP rate is measured, s.
const RATE_WINDOW_S: f64 = 2.0;

impl StateTracker {
    /// A tracker for `profile`.
    pub fn new(profile: Profile) -> Self {
        Self {
            unwrap: OdometryUnwrap::new(profile.angle_units_per_turn),
            profile,
            state: RobotState::default(),
            recent: Default::default(),
        }
    }

    /// The profile in use.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The current state.
    pub fn state(&self) -> &RobotState {
        &self.state
    }

    /// Mutable access for counters kept outside (checksum errors from the decoder).
    pub fn state_mut(&mut self) -> &mut RobotState {
        &mut self.state
    }

    /// Starts a new session: odometry history and SIP timing are forgotten, so no motion
    /// decision can rest on a SIP from before a reconnect.
    pub fn new_session(&mut self) {
        self.unwrap.reset();
        self.recent.clear();
        self.state.last_sip_s = None;
        self.state.sip_hz = 0.0;
    }

    /// Applies one SIP received at `now_s`.
    pub fn on_sip(&mut self, sip: &Sip, now_s: f64) -> &RobotState {
        let p = &self.profile;
        let (x, y, th) = self.unwrap.update(sip.x, sip.y, sip.th);
        let s = &mut self.state;
        s.pose = Pose2 {
            x_m: x as f64 * p.dist_conv_mm / 1000.0,
            y_m: y as f64 * p.dist_conv_mm / 1000.0,
            yaw_rad: th as f64 * p.angle_conv_rad(),
        };
        s.left_wheel_m_s = f64::from(sip.left_vel) * p.vel_conv_mm_s / 1000.0;
        s.right_wheel_m_s = f64::from(sip.right_vel) * p.vel_conv_mm_s / 1000.0;
        s.linear_m_s = (s.left_wheel_m_s + s.right_wheel_m_s) / 2.0;
        s.angular_rad_s = match sip.ext.rot_vel_x10 {
            Some(v) => (f64::from(v) / 10.0).to_radians(),
            // ARIA's derivation when ROTVEL is absent: (R − L)/2 × DiffConv.
            None => f64::from(sip.right_vel - sip.left_vel) * p.vel_conv_mm_s / 2.0 * p.diff_conv,
        };
        s.battery_v = match sip.ext.battery_dv_x10 {
            Some(dv) if dv > 0 => f64::from(dv) / 10.0,
            _ => f64::from(sip.battery_dv) / 10.0,
        };
        let sb = sip.stall_and_bumpers;
        s.left_stalled = sb & 0x0001 != 0;
        s.right_stalled = sb & 0x0100 != 0;
        s.rear_bumpers = ((sb >> 1) & 0x7F) as u8;
        s.front_bumpers = ((sb >> 9) & 0x7F) as u8;
        s.motors_enabled = sip.flags & FLAG_MOTORS_ENABLED != 0;
        s.estop_pressed = sip.flags & FLAG_ESTOP != 0;
        s.moving = sip.moving;
        s.sips += 1;
        s.last_sip_s = Some(now_s);
        self.recent.push_back(now_s);
        while self
            .recent
            .front()
            .is_some_and(|&t| now_s - t > RATE_WINDOW_S)
        {
            self.recent.pop_front();
        }
        if let (Some(first), n) = (self.recent.front(), self.recent.len()) {
            let span = now_s - first;
            s.sip_hz = if n > 1 && span > 0.0 {
                (n - 1) as f64 / span
            } else {
                0.0
            };
        }
        &self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile;
    use proptest::prelude::*;

    #[test]
    fn x_rollover_forward_is_continuous() {
        let mut u = OdometryUnwrap::new(4096);
        u.update(32700, 0, 0);
        let (x, _, _) = u.update(100, 0, 0);
        assert_eq!(x, 32768 + 100);
    }

    #[test]
    fn heading_wraps_both_conventions() {
        // Real firmware 0…4095, crossing 0 counter-clockwise.
        let mut u = OdometryUnwrap::new(4096);
        u.update(0, 0, 4090);
        assert_eq!(u.update(0, 0, 10).2, -6 + 16);
        // AMRISim −2048…2047, crossing ±π clockwise.
        let mut u = OdometryUnwrap::new(4096);
        u.update(0, 0, -2040);
        assert_eq!(u.update(0, 0, 2040).2, -2040 - 16);
    }

    #[test]
    fn state_in_si_units() {
        let p = profile::by_key("p3dx").unwrap();
        let mut t = StateTracker::new(p);
        let sip = Sip {
            x: 2062, // × 0.485 mm = 1.000 m
            th: 1024,
            left_vel: 100,
            right_vel: 300,
            battery_dv: 125,
            stall_and_bumpers: 0x0100 | (0b101 << 9),
            flags: FLAG_MOTORS_ENABLED,
            ..Sip::default()
        };
        let s = t.on_sip(&sip, 0.0).clone();
        assert!((s.pose.x_m - 1.000_07).abs() < 1e-4);
        assert!((s.pose.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!((s.linear_m_s - 0.2).abs() < 1e-12);
        assert!((s.angular_rad_s - 100.0 * 0.0056).abs() < 1e-9);
        assert_eq!(s.battery_v, 12.5);
        assert!(s.right_stalled && !s.left_stalled);
        assert_eq!(s.front_bumpers, 0b101);
        assert!(s.blocked());
        assert!(s.motors_enabled);
    }

    #[test]
    fn sip_rate_from_receive_times() {
        let mut t = StateTracker::new(profile::by_key("p3dx").unwrap());
        for i in 0..11 {
            t.on_sip(&Sip::default(), f64::from(i) * 0.1);
        }
        assert!((t.state().sip_hz - 10.0).abs() < 1e-9);
    }

    proptest! {
        /// Any path with less than half a counter range per SIP unwraps exactly, whatever the
        /// start and whichever heading convention the firmware uses.
        #[test]
        fn unwrap_recovers_any_path(
            x0 in 0i64..32768, th0 in -2048i64..2048,
            steps in proptest::collection::vec((-4000i64..4000, -2000i64..2000), 1..200),
            signed_heading in any::<bool>(),
        ) {
            let mut u = OdometryUnwrap::new(4096);
            let enc_th = |th: i64| -> i16 {
                let w = th.rem_euclid(4096);
                (if signed_heading && w >= 2048 { w - 4096 } else { w }) as i16
            };
            let (mut x, mut th) = (x0, th0);
            let (sx, _, sth) = u.update(x.rem_euclid(32768) as u16, 0, enc_th(th));
            for (dx, dth) in steps {
                x += dx;
                th += dth;
                let (ux, _, uth) = u.update(x.rem_euclid(32768) as u16, 0, enc_th(th));
                prop_assert_eq!(ux - sx, x - x0);
                prop_assert_eq!(uth - sth, th - th0);
            }
        }

        #[test]
        fn wrap_pi_range(a in -100.0f64..100.0) {
            let w = wrap_pi(a);
            prop_assert!(w > -std::f64::consts::PI - 1e-12 && w <= std::f64::consts::PI + 1e-12);
            prop_assert!(((a - w) / std::f64::consts::TAU).fract().abs() < 1e-9
                || (1.0 - ((a - w) / std::f64::consts::TAU).fract().abs()) < 1e-9);
        }
    }
}
