//! earshot-ears: stereo capture (cpal) and per-ear band intensity (real FFT).
//!
//! The crate is laid out by the workspace issue and filled by the ears issue; it knows nothing
//! of robots. Until then it only fixes the unit the rest of the workspace will see.

/// One frame of what the two ears heard, in linear band power (arbitrary but consistent units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarFrame {
    /// Band power in the left ear.
    pub left: f64,
    /// Band power in the right ear.
    pub right: f64,
    /// Capture time of the block's last sample, seconds on the source's clock.
    pub at_s: f64,
}
