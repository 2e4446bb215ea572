//! The daemon: the closed [`event::Event`] set and its ticker, the one loop driver
//! ([`runtime::Runtime::drive`], for real and virtual time alike), the trainer that runs
//! jobs on a worker or in the tick by policy, the rig that assembles the simulated world's
//! or the robot's parts, and the sinks a run writes to.

pub mod channels;
pub mod event;
pub mod live_gate;
pub mod recorder;
pub mod rig;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod runtime;
pub mod scene;
pub mod sinks;
pub mod trainer;
