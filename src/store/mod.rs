//! Everything earshot keeps on disk: atomic writes, the controller library, calibration
//! profiles, controller and memory files, and the rendered plots. Errors are
//! [`StoreError`]s that name the file and keep their cause.

pub mod atomic;
pub mod calibration;
pub mod controller;
pub mod error;
pub mod library;
pub mod memory;
pub mod plots;
pub mod recording;

pub use atomic::{check_writable_file, read_regular, write_atomic, write_new_atomic};
pub use error::StoreError;

/// Seconds since the Unix epoch, for the files' `created_unix_s` (0 if the clock is
/// before 1970).
pub fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
