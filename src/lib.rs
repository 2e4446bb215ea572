//! earshot: a robot that follows its leader by ear, and learns its own follow controller.
//!
//! The daemon crate, in rooms whose arrows run one way (ARCHITECTURE.md):
//! [`cli`] (flags and the config file → settings) → [`commands`] (side by side, never
//! using each other) → [`daemon`] (events, the one loop, trainer, rig, sinks) and
//! [`store`] (files) → [`config`] and [`core`] (pure: no tokio, no files, no clock), on
//! the driver crates `earshot-base`, `earshot-ears` and `earshot-sim`. Only this crate
//! knows files, the command line and systemd.

pub mod cli;
pub mod commands;
pub mod config;
pub mod core;
pub mod daemon;
pub mod store;
