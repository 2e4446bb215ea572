//! What a run knows of the world beyond the robot's own sensors — the simulated world, a
//! virtual leader heard at the odometry, or nothing (a robot and a sound card) — and the
//! per-tick record of it the run's channels carry.

use crate::daemon::channels::{Frame, ODOM_FRAME, WORLD_FRAME};
use crate::daemon::runtime::{Runtime, TickRecord};

/// What the run knows of the world beyond the robot's own sensors.
pub enum Scene {
    /// The simulated world (its emulated robot, the leader, the ears).
    Sim(earshot_sim::World),
    /// A virtual leader heard at the base's odometry; the built-in emulator when it is
    /// the base (its true pose).
    Virtual(earshot_sim::VirtualWorld, Option<earshot_sim::Emulator>),
    /// A robot and a sound card: nothing beyond them.
    Robot,
}

impl Scene {
    /// The leader and the follower, in the frame the figures and plots use: the world's
    /// in simulation; for a virtual leader the base's `odom` frame, the follower where the
    /// acoustic world hears it (its odometry).
    pub fn poses(&self) -> Option<(earshot_base::Pose2, earshot_base::Pose2)> {
        match self {
            Scene::Sim(w) => Some((w.leader_pose(), w.follower_pose())),
            Scene::Virtual(w, _) => {
                Some((w.to_odom(w.leader_pose())?, w.to_odom(w.follower_pose())?))
            }
            Scene::Robot => None,
        }
    }

    /// The robot's true pose, where the base reports one (the emulator's), in the frame
    /// its odometry started in: so odometry minus truth is the drift.
    pub fn truth(&self) -> Option<earshot_base::Pose2> {
        let e = self.emulator()?;
        let start = e.with_robot(|r| r.config().start);
        Some(earshot_sim::relative(start, e.snapshot().truth))
    }

    /// The leader, when there is one to know.
    pub fn leader(&self) -> Option<earshot_sim::Leader> {
        match self {
            Scene::Sim(w) => Some(w.leader()),
            Scene::Virtual(w, _) => Some(w.leader()),
            Scene::Robot => None,
        }
    }

    /// The leader in the base's `odom` frame, where there is a leader to know.
    pub fn leader_odom(&self) -> Option<earshot_base::Pose2> {
        match self {
            Scene::Sim(w) => Some(earshot_sim::relative(
                w.emulator().with_robot(|r| r.config().start),
                w.leader_pose(),
            )),
            Scene::Virtual(w, _) => w.to_odom(w.leader_pose()),
            Scene::Robot => None,
        }
    }

    /// Where the `odom` frame lies in the simulator's world: the follower's start.
    pub fn odom_in_world(&self) -> Option<earshot_base::Pose2> {
        match self {
            Scene::Sim(w) => Some(w.emulator().with_robot(|r| r.config().start)),
            // A convoy's robot: where its odometry lies in the shared map.
            Scene::Virtual(w, _) if w.in_convoy() => w.odom_in_world(),
            _ => None,
        }
    }

    /// The frame [`Scene::poses`] are in.
    pub fn frame_id(&self) -> &'static str {
        match self {
            Scene::Sim(_) => WORLD_FRAME,
            _ => ODOM_FRAME,
        }
    }

    /// The built-in emulator, when it is the base.
    pub fn emulator(&self) -> Option<&earshot_sim::Emulator> {
        match self {
            Scene::Sim(w) => Some(w.emulator()),
            Scene::Virtual(_, e) => e.as_ref(),
            Scene::Robot => None,
        }
    }
}

/// The tick as the course's figures see it, from the leader's and the follower's poses
/// where there is a leader to know ([`Scene::poses`]).
pub fn metrics_tick(
    poses: Option<(earshot_base::Pose2, earshot_base::Pose2)>,
    rec: &TickRecord,
) -> Option<crate::core::metrics::Tick> {
    poses.map(|(l, f)| crate::core::metrics::Tick {
        t: rec.t,
        leader: (l.x_m, l.y_m, l.yaw_rad),
        follower: (f.x_m, f.y_m, f.yaw_rad),
        action: rec.action,
    })
}

impl Scene {
    /// One tick as the channels record it: the odometry, the poses the scene knows, what
    /// the loop heard and did.
    pub fn frame<'a>(&self, rt: &Runtime, rec: &'a TickRecord, controller: &'a str) -> Frame<'a> {
        let robot = rt.client().status().robot;
        let poses = self.poses();
        let k = metrics_tick(poses, rec);
        Frame {
            t_s: rec.t,
            odom: robot.pose,
            odom_twist: (robot.linear_m_s, robot.angular_rad_s),
            sips: robot.sips,
            leader_odom: self.leader_odom(),
            odom_in_world: self.odom_in_world(),
            scene: poses,
            scene_frame: self.frame_id(),
            truth: self.truth(),
            sense: rec.sense.as_ref(),
            action: rec.action,
            speed_m_s: rec.speed_m_s,
            controller,
            phase: rt.phase(),
            training: rt.training(),
            observer: rec.observer,
            stopped: rec.stopped,
            distance_m: k.map(|k| k.distance_m()),
            heading_diff_deg: k.map(|k| k.heading_diff_deg()),
            overruns: rt.ear_losses().0,
            late_ms: rec.late_ms,
            code: rec.code,
        }
    }
}
