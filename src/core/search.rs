//! How a follower that hears frames but not its leader's code looks for it.
//!
//! Standing still for good never changes what a robot hears. Turning in place finds a leader
//! whose sound the robot's own body or a cardioid ear hid; it cannot find one whose sound
//! does not reach the spot at all: in a convoy, a robot that has come round in front of the
//! robot ahead stands in the null of that robot's backward speaker (about −20 dB at 40° off
//! its nose), and there every heading is silent. So after the first revolution the search
//! moves: an expanding square (the search-and-rescue pattern), a quarter turn and a short
//! leg before each further revolution, the legs lengthening one unit every second leg, a
//! bounded number of them; then it stands and turns, as at first, so a leader that is gone
//! (a convoy's robot ahead whose daemon ended) does not send the robot wandering.
//!
//! The plan is a function of the time since the code went, nothing else: a tick recomputes
//! it, a code heard again ends it, and the next loss starts it afresh.

/// How the search goes, in seconds and metres (the caller asks once a tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchConfig {
    /// Standing before each revolution, s (a code masked a moment, by a voice's syllable,
    /// is back before the robot has turned away from it).
    pub wait_s: f64,
    /// The turn rate of a revolution and of a quarter turn, rad/s (> 0).
    pub turn_rate_rad_s: f64,
    /// The first legs' length, m; the k-th leg is `leg_m · ⌈k/2⌉` (0: no legs, turning
    /// in place only).
    pub leg_m: f64,
    /// Legs at most; after them it stands and turns only.
    pub legs: usize,
    /// Forward speed of a leg, m/s (> 0).
    pub speed_m_s: f64,
}

/// How long a follower that does not hear its leader's code stands before it turns in place
/// to find it, and before each later revolution, s.
pub const UNHEARD_WAIT_S: f64 = 10.0;

/// Forward speed of a search leg, m/s: slow, for a robot that drives where it cannot hear
/// (its bumpers and stall stop it, as everywhere).
pub const SEARCH_SPEED_M_S: f64 = 0.2;

/// What the search commands at a moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchStep {
    /// Forward speed, m/s.
    pub forward_m_s: f64,
    /// Turn rate, rad/s, in the direction asked for (positive: that way).
    pub turn_rad_s: f64,
    /// The leg being driven (from 1), if one is.
    pub leg: Option<usize>,
}

impl SearchConfig {
    /// Length of leg `k` (from 1), m.
    pub fn leg_length_m(&self, k: usize) -> f64 {
        self.leg_m * k.div_ceil(2) as f64
    }

    /// The legs the search drives at all (none without a length or a speed).
    pub fn legs_driven(&self) -> usize {
        if self.leg_m > 0.0 && self.speed_m_s > 0.0 {
            self.legs
        } else {
            0
        }
    }

    /// The command `since_s` after the code went unheard: cycle 0 stands and makes a
    /// revolution; cycle k = 1…legs stands, makes a quarter turn, drives leg k and makes a
    /// revolution; every later cycle stands and makes a revolution. The turns all go one
    /// way, so the legs draw a square spiral round the spot where the code went.
    pub fn step(&self, since_s: f64) -> SearchStep {
        let rate = self.turn_rate_rad_s;
        let sweep = std::f64::consts::TAU / rate;
        let quarter = sweep / 4.0;
        let stand = SearchStep {
            forward_m_s: 0.0,
            turn_rad_s: 0.0,
            leg: None,
        };
        let turn = SearchStep {
            turn_rad_s: rate,
            ..stand
        };
        if !since_s.is_finite() || since_s < 0.0 || rate.is_nan() || rate <= 0.0 {
            return stand;
        }
        let mut t = since_s;
        for k in 0..=self.legs_driven() {
            let leg_s = if k == 0 {
                0.0
            } else {
                self.leg_length_m(k) / self.speed_m_s
            };
            let moves = if k == 0 { 0.0 } else { quarter };
            let phases = [
                (self.wait_s, stand),
                (moves, turn),
                (
                    leg_s,
                    SearchStep {
                        forward_m_s: self.speed_m_s,
                        turn_rad_s: 0.0,
                        leg: Some(k),
                    },
                ),
                (sweep, turn),
            ];
            for (length, what) in phases {
                if t < length {
                    return what;
                }
                t -= length;
            }
        }
        // Past the legs: stand, a revolution, and again.
        if t % (self.wait_s + sweep) < self.wait_s {
            stand
        } else {
            turn
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> SearchConfig {
        SearchConfig {
            wait_s: 10.0,
            turn_rate_rad_s: 30f64.to_radians(),
            leg_m: 0.5,
            legs: 6,
            speed_m_s: 0.2,
        }
    }

    /// A leg's start and end points, m.
    type Leg = ((f64, f64), (f64, f64));

    /// Integrates the plan as a unicycle from the origin facing +x, every `dt`, and returns
    /// each leg's start and end points and the final heading.
    fn drive(c: &SearchConfig, until_s: f64, dt: f64) -> (Vec<Leg>, f64) {
        let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
        let mut legs: Vec<Leg> = Vec::new();
        let mut on: Option<usize> = None;
        let mut t = 0.0;
        while t < until_s {
            let s = c.step(t + dt / 2.0);
            if s.leg != on {
                if s.leg.is_some() {
                    legs.push(((x, y), (x, y)));
                }
                on = s.leg;
            }
            x += s.forward_m_s * yaw.cos() * dt;
            y += s.forward_m_s * yaw.sin() * dt;
            yaw += s.turn_rad_s * dt;
            if s.leg.is_some() {
                legs.last_mut().unwrap().1 = (x, y);
            }
            t += dt;
        }
        (legs, yaw)
    }

    /// The first cycle stands the wait, then turns one revolution without moving: what a
    /// follower did before there were legs, so a code back within it changes nothing.
    #[test]
    fn the_first_cycle_stands_then_turns_in_place() {
        let c = cfg();
        let sweep = 12.0;
        for t in [0.0, 5.0, 9.99] {
            assert_eq!(c.step(t).turn_rad_s, 0.0, "at {t}");
            assert_eq!(c.step(t).forward_m_s, 0.0);
        }
        for t in [10.01, 15.0, 10.0 + sweep - 0.01] {
            assert!(
                (c.step(t).turn_rad_s - c.turn_rate_rad_s).abs() < 1e-12,
                "at {t}"
            );
            assert_eq!(c.step(t).forward_m_s, 0.0);
        }
        // The second cycle stands again first.
        assert_eq!(c.step(10.0 + sweep + 5.0).turn_rad_s, 0.0);
        assert_eq!(c.step(10.0 + sweep + 5.0).leg, None);
    }

    /// The legs, integrated: each as long as the rule says (0.5, 0.5, 1, 1, 1.5, 1.5 m),
    /// each a quarter turn from the one before (a square spiral: consecutive legs at right
    /// angles, every other one opposite), none after the last, and the whole search within
    /// the spiral's own reach of where it began.
    #[test]
    fn the_legs_draw_an_expanding_square_and_stop() {
        let c = cfg();
        let (legs, _) = drive(&c, 2000.0, 1e-3);
        assert_eq!(legs.len(), 6, "{legs:?}");
        let mut dirs = Vec::new();
        for (k, (a, b)) in legs.iter().enumerate() {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let len = dx.hypot(dy);
            let want = c.leg_length_m(k + 1);
            assert!(
                (len - want).abs() < 2e-3,
                "leg {}: {len} m, want {want}",
                k + 1
            );
            dirs.push(dy.atan2(dx));
        }
        for w in dirs.windows(2) {
            let mut d = (w[1] - w[0]).to_degrees();
            d = (d + 540.0) % 360.0 - 180.0;
            assert!((d - 90.0).abs() < 0.5, "turned {d}° between legs");
        }
        // The spiral's corners are at most 1 m out on each axis (0.5, 0.5, -0.5, -0.5, 1, 1).
        let far = legs
            .iter()
            .flat_map(|(a, b)| [a, b])
            .map(|p| p.0.abs().max(p.1.abs()))
            .fold(0.0, f64::max);
        assert!(far < 1.0 + 2e-3 && far > 1.0 - 2e-3, "reached {far} m");
    }

    /// No leg length or speed: turning in place only, stand and revolution forever.
    #[test]
    fn without_legs_it_only_turns() {
        let c = SearchConfig {
            leg_m: 0.0,
            ..cfg()
        };
        let (legs, _) = drive(&c, 500.0, 1e-2);
        assert!(legs.is_empty());
        assert_eq!(c.step(10.0 + 12.0 + 10.0 + 1.0).forward_m_s, 0.0);
        // Bad times stand.
        assert_eq!(c.step(f64::NAN).turn_rad_s, 0.0);
        assert_eq!(c.step(-1.0).turn_rad_s, 0.0);
    }
}
