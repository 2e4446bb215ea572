//! earshot-sim: the simulated world earshot runs against with no hardware.
//!
//! - [`robot`]: the robot's side of P2OS, sans-IO — sync, session, watchdog, kinematics
//!   with the profile's limits, SIPs;
//! - [`emulator`]: that robot served over a pseudo-terminal, TCP or an in-memory pipe, with
//!   fault injection; its pose is the ground truth the acoustic world shares;
//! - [`course`]: the leader and its course (the paper's two-lap rectangle by default);
//! - [`signal`]: what the leader's speaker plays (tone, band noise, chirped beacon);
//! - [`room`]: a shoebox room — image sources and a diffuse tail at the room's RT60;
//! - [`acoustics`]: the leader heard by two ears, in the open or in the room, as PCM;
//! - [`world`]: all of it on one clock, and the mock ears that feed the real FFT path.

pub mod acoustics;
pub mod course;
pub mod emulator;
pub mod robot;
pub mod room;
pub mod signal;
pub mod world;

/// The kernels' paths a test compares with the plain code: the generic one, each vector path
/// this CPU can run, and the run-time dispatch.
#[cfg(test)]
pub(crate) fn kernel_paths() -> Vec<&'static str> {
    let mut paths = vec!["generic"];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            paths.push("avx2");
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            paths.push("avx512");
        }
    }
    paths.push("dispatch");
    paths
}

pub use acoustics::{AcousticConfig, Acoustics, Directivity, Distractor, EgoNoise, WorldSource};
pub use course::{bounds, Leader, LeaderPath};
pub use emulator::{Emulator, Faults, LinkStats, PtyServer, TcpServer};
pub use robot::{Conditions, Robot, RobotConfig, RobotSnapshot, Session};
pub use room::{RoomConfig, Tail};
pub use signal::{Signal, SignalGen};
pub use world::{
    compose, relative, Change, ConvoySpec, Scheduled, SimEars, VirtualEars, VirtualWorld, World,
    WorldConfig, MAX_CONVOY, SIM_EARS_NAME, VIRTUAL_EARS_NAME,
};
