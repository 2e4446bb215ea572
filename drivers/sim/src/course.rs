//! The leader and its course. A course is a closed polyline whose corners are rounded into
//! arcs of radius v/ω, so the leader drives it at constant speed `v` and turns at its turn
//! rate `ω` — the same limits the follower has (the paper's test, its Fig. 8.6).

use earshot_base::state::wrap_pi;
use earshot_base::Pose2;
use serde::{Deserialize, Serialize};

/// How the leader moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LeaderPath {
    /// A closed course through waypoints (m, world frame), driven `laps` times.
    Course {
        /// Corner points, in driving order; the course closes back to the first.
        waypoints: Vec<(f64, f64)>,
        /// Forward speed, m/s.
        speed_m_s: f64,
        /// Turn rate in the corners, deg/s.
        turn_rate_deg_s: f64,
        /// Laps to drive, then stop.
        laps: u32,
    },
    /// Standing at a pose.
    Stationary {
        /// x, m.
        x_m: f64,
        /// y, m.
        y_m: f64,
        /// Heading, deg.
        yaw_deg: f64,
    },
    /// Timed segments of constant speed and turn rate from a start pose.
    Script {
        /// Start pose: x, y (m), heading (deg).
        start: (f64, f64, f64),
        /// (duration s, speed m/s, turn rate deg/s), in order; then it stops.
        segments: Vec<(f64, f64, f64)>,
    },
}

impl LeaderPath {
    /// The same path seen from a frame in which its own frame's origin lies at `at`
    /// (every point and heading moved rigidly by `at`).
    pub fn moved(&self, at: earshot_base::Pose2) -> LeaderPath {
        let (s, c) = at.yaw_rad.sin_cos();
        let point = |x: f64, y: f64| (at.x_m + c * x - s * y, at.y_m + s * x + c * y);
        let turn = at.yaw_rad.to_degrees();
        match self {
            LeaderPath::Course {
                waypoints,
                speed_m_s,
                turn_rate_deg_s,
                laps,
            } => LeaderPath::Course {
                waypoints: waypoints.iter().map(|&(x, y)| point(x, y)).collect(),
                speed_m_s: *speed_m_s,
                turn_rate_deg_s: *turn_rate_deg_s,
                laps: *laps,
            },
            LeaderPath::Stationary { x_m, y_m, yaw_deg } => {
                let (x, y) = point(*x_m, *y_m);
                LeaderPath::Stationary {
                    x_m: x,
                    y_m: y,
                    yaw_deg: yaw_deg + turn,
                }
            }
            LeaderPath::Script { start, segments } => {
                let (x, y) = point(start.0, start.1);
                LeaderPath::Script {
                    start: (x, y, start.2 + turn),
                    segments: segments.clone(),
                }
            }
        }
    }

    /// The paper's test: a 12 m × 6 m rectangle driven clockwise twice at 0.3 m/s with
    /// 30 °/s corners, starting at its upper-left corner heading along +x.
    pub fn paper_course() -> Self {
        LeaderPath::Course {
            waypoints: vec![(0.0, 0.0), (12.0, 0.0), (12.0, -6.0), (0.0, -6.0)],
            speed_m_s: 0.3,
            turn_rate_deg_s: 30.0,
            laps: 2,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Piece {
    Line {
        from: (f64, f64),
        yaw: f64,
        len: f64,
    },
    Arc {
        center: (f64, f64),
        radius: f64,
        /// Heading at the start of the arc.
        yaw0: f64,
        /// Signed turn, rad (negative = clockwise).
        sweep: f64,
    },
}

impl Piece {
    fn len(&self) -> f64 {
        match self {
            Piece::Line { len, .. } => *len,
            Piece::Arc { radius, sweep, .. } => radius * sweep.abs(),
        }
    }

    fn pose_at(&self, s: f64) -> Pose2 {
        match *self {
            Piece::Line { from, yaw, .. } => Pose2 {
                x_m: from.0 + s * yaw.cos(),
                y_m: from.1 + s * yaw.sin(),
                yaw_rad: yaw,
            },
            Piece::Arc {
                center,
                radius,
                yaw0,
                sweep,
            } => {
                let dir = sweep.signum();
                let turned = dir * s / radius;
                let yaw = yaw0 + turned;
                // The center lies to the left of the heading for a left turn.
                let normal = yaw - dir * std::f64::consts::FRAC_PI_2;
                Pose2 {
                    x_m: center.0 + radius * normal.cos(),
                    y_m: center.1 + radius * normal.sin(),
                    yaw_rad: yaw,
                }
            }
        }
    }
}

/// An error in a course definition.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CourseError {
    /// Fewer than three corners, or a zero-length side.
    #[error("a course needs at least 3 distinct waypoints with no two equal in a row")]
    TooFewPoints,
    /// Speed or turn rate not positive and finite.
    #[error("course speed_m_s and turn_rate_deg_s must be positive")]
    BadLimits,
    /// Corners too tight for the arcs the turn rate implies.
    #[error(
        "the corner at waypoint {index} needs {need_m:.2} m of straight on each side for a \
         {radius_m:.2} m turning radius; lengthen the sides or raise turn_rate_deg_s"
    )]
    CornerTooTight {
        /// Waypoint index.
        index: usize,
        /// Straight needed, m.
        need_m: f64,
        /// Turning radius, m.
        radius_m: f64,
    },
    /// A world that cannot be built around a real robot.
    #[error("{0}")]
    NotForARealRobot(String),
    /// A convoy that cannot be built (its size, its start line).
    #[error("{0}")]
    Convoy(String),
}

/// The leader: where it is on its path at any time.
#[derive(Debug, Clone)]
pub struct Leader {
    path: LeaderPath,
    pieces: Vec<Piece>,
    lap_len: f64,
    /// Distance travelled along the course, m.
    s: f64,
    /// Current speed, m/s (scenarios may change it).
    speed: f64,
    laps: u32,
    t: f64,
    pose: Pose2,
    script_elapsed: f64,
}

fn build(waypoints: &[(f64, f64)], radius: f64) -> Result<Vec<Piece>, CourseError> {
    let n = waypoints.len();
    if n < 3 {
        return Err(CourseError::TooFewPoints);
    }
    let at = |i: usize| waypoints[i % n];
    let dir = |a: (f64, f64), b: (f64, f64)| (b.1 - a.1).atan2(b.0 - a.0);
    let dist = |a: (f64, f64), b: (f64, f64)| ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    if (0..n).any(|i| dist(at(i), at(i + 1)) < 1e-9) {
        return Err(CourseError::TooFewPoints);
    }
    // Tangent length at each corner i: r·tan(|turn|/2).
    let turn = |i: usize| wrap_pi(dir(at(i), at(i + 1)) - dir(at(i + n - 1), at(i)));
    let cut = |i: usize| radius * (turn(i).abs() / 2.0).tan();
    for i in 0..n {
        let side = dist(at(i), at(i + 1));
        if cut(i) + cut(i + 1) > side + 1e-9 {
            return Err(CourseError::CornerTooTight {
                index: i,
                need_m: cut(i).max(cut(i + 1)),
                radius_m: radius,
            });
        }
    }
    let mut pieces = Vec::new();
    // The lap starts on side 0 at the tangent point just past corner 0 and ends with
    // corner 0's arc.
    // Headings are accumulated, not re-derived per side, so they stay continuous.
    let mut yaw = dir(at(0), at(1));
    for i in 0..n {
        let (a, b) = (at(i), at(i + 1));
        if i > 0 {
            yaw += turn(i);
        }
        let side = dist(a, b);
        let start_cut = cut(i);
        let end_cut = cut(i + 1);
        let from = (a.0 + start_cut * yaw.cos(), a.1 + start_cut * yaw.sin());
        pieces.push(Piece::Line {
            from,
            yaw,
            len: side - start_cut - end_cut,
        });
        let sweep = turn(i + 1);
        if sweep.abs() > 1e-9 {
            let dirn = sweep.signum();
            let tangent = (b.0 - end_cut * yaw.cos(), b.1 - end_cut * yaw.sin());
            let left_normal = yaw + dirn * std::f64::consts::FRAC_PI_2;
            pieces.push(Piece::Arc {
                center: (
                    tangent.0 + radius * left_normal.cos(),
                    tangent.1 + radius * left_normal.sin(),
                ),
                radius,
                yaw0: yaw,
                sweep,
            });
        }
    }
    Ok(pieces)
}

impl Leader {
    /// A leader on `path` at time 0 (it may wait first: see [`Leader::advance`]).
    pub fn new(path: LeaderPath) -> Result<Self, CourseError> {
        let (pieces, speed) = match &path {
            LeaderPath::Course {
                waypoints,
                speed_m_s,
                turn_rate_deg_s,
                ..
            } => {
                let ok = |v: f64| v.is_finite() && v > 0.0;
                if !ok(*speed_m_s) || !ok(*turn_rate_deg_s) {
                    return Err(CourseError::BadLimits);
                }
                let radius = speed_m_s / turn_rate_deg_s.to_radians();
                (build(waypoints, radius)?, *speed_m_s)
            }
            _ => (Vec::new(), 0.0),
        };
        let lap_len = pieces.iter().map(Piece::len).sum();
        let mut leader = Self {
            path,
            pieces,
            lap_len,
            s: 0.0,
            speed,
            laps: 0,
            t: 0.0,
            pose: Pose2::default(),
            script_elapsed: 0.0,
        };
        leader.pose = leader.pose_at_s(0.0);
        if let LeaderPath::Stationary { x_m, y_m, yaw_deg } = leader.path {
            leader.pose = Pose2 {
                x_m,
                y_m,
                yaw_rad: yaw_deg.to_radians(),
            };
        }
        if let LeaderPath::Script { start, .. } = &leader.path {
            leader.pose = Pose2 {
                x_m: start.0,
                y_m: start.1,
                yaw_rad: start.2.to_radians(),
            };
        }
        Ok(leader)
    }

    fn pose_at_s(&self, s: f64) -> Pose2 {
        if self.pieces.is_empty() {
            return self.pose;
        }
        let laps = (s / self.lap_len).floor();
        let mut rest = s - laps * self.lap_len;
        for p in &self.pieces {
            if rest <= p.len() {
                let mut pose = p.pose_at(rest);
                // Continuous heading across laps: clockwise laps accumulate −2π each.
                pose.yaw_rad += laps * self.turn_per_lap();
                return pose;
            }
            rest -= p.len();
        }
        self.pieces[0].pose_at(0.0)
    }

    /// Where a robot `d_m` behind the leader's start along its path stands, facing along
    /// it: on a course, back along the lap's closing leg (a convoy lines up on the path the
    /// leader will drive); otherwise straight back from its start.
    pub fn pose_behind(&self, d_m: f64) -> Pose2 {
        let start = self.pose_at_s(0.0);
        if self.pieces.is_empty() || d_m >= self.lap_len {
            return Pose2 {
                x_m: start.x_m - d_m * start.yaw_rad.cos(),
                y_m: start.y_m - d_m * start.yaw_rad.sin(),
                yaw_rad: start.yaw_rad,
            };
        }
        let mut p = self.pose_at_s(self.lap_len - d_m);
        // The lap before the first: its heading one lap's turn back.
        p.yaw_rad -= self.turn_per_lap();
        p
    }

    fn turn_per_lap(&self) -> f64 {
        self.pieces
            .iter()
            .map(|p| match p {
                Piece::Arc { sweep, .. } => *sweep,
                Piece::Line { .. } => 0.0,
            })
            .sum()
    }

    /// Length of one lap, m (0 for paths that are not courses).
    pub fn lap_length_m(&self) -> f64 {
        self.lap_len
    }

    /// How long its whole path takes at its cruise speed, s: all laps of a course, all
    /// segments of a script, nothing for a leader that stands.
    pub fn course_time_s(&self) -> f64 {
        match &self.path {
            LeaderPath::Course {
                laps, speed_m_s, ..
            } => f64::from(*laps) * self.lap_len / speed_m_s,
            LeaderPath::Stationary { .. } => 0.0,
            LeaderPath::Script { segments, .. } => segments.iter().map(|s| s.0).sum(),
        }
    }

    /// The leader's pose now (world frame, continuous heading).
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Its forward speed now, m/s.
    pub fn speed_m_s(&self) -> f64 {
        if self.finished() {
            0.0
        } else {
            self.speed
        }
    }

    /// Changes the cruise speed from now on (scenarios).
    pub fn set_speed(&mut self, v: f64) {
        if v.is_finite() && v >= 0.0 {
            self.speed = v;
        }
    }

    /// Whole laps completed.
    pub fn laps_completed(&self) -> u32 {
        if self.lap_len > 0.0 {
            (self.s / self.lap_len + 1e-9).floor() as u32
        } else {
            0
        }
    }

    /// Distance driven along the course, m.
    pub fn distance_m(&self) -> f64 {
        self.s
    }

    /// Whether it has driven all its laps or segments.
    pub fn finished(&self) -> bool {
        match &self.path {
            LeaderPath::Course { laps, .. } => self.laps_completed() >= *laps,
            LeaderPath::Stationary { .. } => true,
            LeaderPath::Script { segments, .. } => {
                self.script_elapsed >= segments.iter().map(|s| s.0).sum::<f64>()
            }
        }
    }

    /// Drives for `dt` seconds.
    pub fn advance(&mut self, dt: f64) {
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        self.t += dt;
        match &self.path {
            LeaderPath::Course { laps, .. } => {
                let end = f64::from(*laps) * self.lap_len;
                self.s = (self.s + self.speed * dt).min(end);
                self.pose = self.pose_at_s(self.s);
                self.laps = self.laps_completed();
            }
            LeaderPath::Stationary { .. } => {}
            LeaderPath::Script { segments, .. } => {
                let mut left = dt;
                let mut elapsed = self.script_elapsed;
                let mut pose = self.pose;
                let mut begin = 0.0;
                for &(dur, v, w) in segments {
                    let end = begin + dur;
                    if elapsed < end && left > 0.0 {
                        let step = (end - elapsed).min(left);
                        let w = w.to_radians();
                        // Exact unicycle integration over the step.
                        if w.abs() < 1e-12 {
                            pose.x_m += v * step * pose.yaw_rad.cos();
                            pose.y_m += v * step * pose.yaw_rad.sin();
                        } else {
                            let y1 = pose.yaw_rad + w * step;
                            pose.x_m += v / w * (y1.sin() - pose.yaw_rad.sin());
                            pose.y_m -= v / w * (y1.cos() - pose.yaw_rad.cos());
                            pose.yaw_rad = y1;
                        }
                        elapsed += step;
                        left -= step;
                    }
                    begin = end;
                }
                self.script_elapsed = elapsed.max(self.script_elapsed);
                self.pose = pose;
            }
        }
    }

    /// Time driven so far, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }
}

/// The box around `pts`, m: (lowest x, highest x, lowest y, highest y); infinities for
/// none.
pub fn bounds(pts: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    pts.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |a, p| (a.0.min(p.0), a.1.max(p.0), a.2.min(p.1), a.3.max(p.1)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_course_is_a_rounded_rectangle_driven_twice() {
        let mut l = Leader::new(LeaderPath::paper_course()).unwrap();
        let r = 0.3 / 30f64.to_radians();
        let expect = 2.0 * (12.0 + 6.0) - 8.0 * r + std::f64::consts::TAU * r;
        assert!((l.lap_length_m() - expect).abs() < 1e-9);
        // Starts on the top side heading +x.
        assert!(l.pose().yaw_rad.abs() < 1e-12);
        let mut max_y: f64 = 0.0;
        let mut min_y: f64 = 0.0;
        let mut max_x: f64 = 0.0;
        for _ in 0..(2.0 * expect / 0.3 / 0.1) as usize + 20 {
            l.advance(0.1);
            let p = l.pose();
            max_y = max_y.max(p.y_m);
            min_y = min_y.min(p.y_m);
            max_x = max_x.max(p.x_m);
        }
        assert!(l.finished());
        assert_eq!(l.laps_completed(), 2);
        assert!(max_y < 1e-9 && (min_y + 6.0).abs() < 1e-6 && (max_x - 12.0).abs() < 1e-6);
        // Back where it started, having turned clockwise twice round.
        let start = Leader::new(LeaderPath::paper_course()).unwrap().pose();
        assert!((l.pose().x_m - start.x_m).abs() < 1e-6 && (l.pose().y_m - start.y_m).abs() < 1e-6);
        assert!(
            (start.x_m - r).abs() < 1e-9,
            "starts just past the upper-left corner"
        );
        assert!((l.pose().yaw_rad + 2.0 * std::f64::consts::TAU).abs() < 1e-6);
        assert_eq!(l.speed_m_s(), 0.0);
    }

    #[test]
    fn pose_is_continuous_along_the_course() {
        let mut l = Leader::new(LeaderPath::paper_course()).unwrap();
        let mut prev = l.pose();
        for _ in 0..3000 {
            l.advance(0.1);
            let p = l.pose();
            let step = ((p.x_m - prev.x_m).powi(2) + (p.y_m - prev.y_m).powi(2)).sqrt();
            assert!(step <= 0.03 + 1e-9, "jump of {step} m");
            // Never turns faster than 30°/s.
            assert!((p.yaw_rad - prev.yaw_rad).abs() <= 3f64.to_radians() + 1e-9);
            prev = p;
        }
    }

    #[test]
    fn script_and_stationary() {
        let mut l = Leader::new(LeaderPath::Script {
            start: (1.0, 2.0, 90.0),
            segments: vec![(2.0, 0.5, 0.0), (3.0, 0.0, 30.0)],
        })
        .unwrap();
        l.advance(1.0);
        l.advance(1.0);
        assert!((l.pose().y_m - 3.0).abs() < 1e-9);
        l.advance(10.0);
        assert!((l.pose().yaw_rad.to_degrees() - 180.0).abs() < 1e-9);
        assert!(l.finished());
        let s = Leader::new(LeaderPath::Stationary {
            x_m: 3.0,
            y_m: 0.0,
            yaw_deg: 180.0,
        })
        .unwrap();
        assert_eq!(s.pose().x_m, 3.0);
    }

    #[test]
    fn bad_courses_are_refused() {
        assert!(Leader::new(LeaderPath::Course {
            waypoints: vec![(0.0, 0.0), (1.0, 0.0)],
            speed_m_s: 0.3,
            turn_rate_deg_s: 30.0,
            laps: 1
        })
        .is_err());
        let tight = Leader::new(LeaderPath::Course {
            waypoints: vec![(0.0, 0.0), (0.5, 0.0), (0.5, -0.5), (0.0, -0.5)],
            speed_m_s: 0.3,
            turn_rate_deg_s: 10.0,
            laps: 1,
        });
        assert!(matches!(tight, Err(CourseError::CornerTooTight { .. })));
    }
}
