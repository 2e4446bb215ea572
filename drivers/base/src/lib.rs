//! earshot-base: the P2OS/ARCOS protocol of ActivMedia/MobileRobots Pioneer-style bases.
//!
//! Layers, inside out:
//! - [`codec`]: framing, checksums, argument types, a resynchronising decoder (sans-IO);
//! - [`command`] and [`packets`]: what the client sends and what the robot sends (sans-IO);
//! - [`profile`] and [`state`]: per-model conversion factors, and the robot's state in SI
//!   units and REP-103 axes from the SIP stream (sans-IO);
//! - [`transport`]: serial (tokio-serial), TCP and in-memory pipes behind one byte seam;
//! - [`client`]: the connection — sync, session, keep-alive, safety stops, reconnection.

pub mod client;
pub mod codec;
pub mod command;
pub mod error;
pub mod packets;
pub mod profile;
pub mod safety;
pub mod state;
pub mod transport;

pub use client::{BaseEvent, Client, ClientConfig, Connected};
pub use error::BaseError;
pub use profile::Profile;
pub use state::{Pose2, RobotState};
pub use transport::Endpoint;
