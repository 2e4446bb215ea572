//! earshot-sim: the simulated world earshot runs against with no hardware.
//!
//! - [`robot`]: the robot's side of P2OS, sans-IO — sync, session, watchdog, kinematics
//!   with the profile's limits, SIPs;
//! - [`emulator`]: that robot served over a pseudo-terminal, TCP or an in-memory pipe, with
//!   fault injection. Its pose is the ground truth the acoustic world will share.

pub mod emulator;
pub mod robot;

pub use emulator::{Emulator, Faults, LinkStats, PtyServer, TcpServer};
pub use robot::{Conditions, Robot, RobotConfig, RobotSnapshot, Session};
