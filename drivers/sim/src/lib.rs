//! earshot-sim: the simulated world earshot runs against with no hardware.
//!
//! - [`robot`]: the robot's side of P2OS, sans-IO — sync, session, watchdog, kinematics
//!   with the profile's limits, SIPs;
//! - [`emulator`]: that robot served over a pseudo-terminal, TCP or an in-memory pipe, with
//!   fault injection; its pose is the ground truth the acoustic world shares;
//! - [`course`]: the leader and its course (the paper's two-lap rectangle by default);
//! - [`acoustics`]: the leader as a tone source heard by two ears, synthesized as PCM;
//! - [`world`]: all of it on one clock, and the mock ears that feed the real FFT path.

pub mod acoustics;
pub mod course;
pub mod emulator;
pub mod robot;
pub mod world;

pub use acoustics::{AcousticConfig, Acoustics, Directivity, Distractor};
pub use course::{Leader, LeaderPath};
pub use emulator::{Emulator, Faults, LinkStats, PtyServer, TcpServer};
pub use robot::{Conditions, Robot, RobotConfig, RobotSnapshot, Session};
pub use world::{Change, Scheduled, SimEars, World, WorldConfig, SIM_EARS_NAME};
