//! earshot: a robot that follows its leader by ear, and learns its own follow controller.
//!
//! The daemon crate: CLI, configuration, and the commands built on the driver crates
//! (`earshot-base` for the P2OS robot, `earshot-ears` for hearing, `earshot-sim` for the
//! simulated world). Only this crate knows files, the command line and systemd.

pub mod basecmd;
pub mod calibcmd;
pub mod calibration;
pub mod config;
pub mod control;
pub mod coursecmd;
pub mod earscmd;
pub mod earwatch;
pub mod hearing;
pub mod learn;
pub mod learncmd;
pub mod library;
pub mod metrics;
pub mod observer;
pub mod plots;
pub mod runcmd;
pub mod runtime;
