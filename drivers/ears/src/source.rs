//! The PCM seam: whatever produces the ears' sound (a sound card through cpal, the
//! simulated world, a file) hands the band meter interleaved stereo blocks through this
//! trait. It needs no audio backend, so the simulator builds without ALSA.

use crate::error::EarsError;

/// A source of interleaved stereo PCM blocks (L, R, L, R, … as f32 in [−1, 1]): the one seam
/// between the band meter and whatever produces sound (cpal, the simulated world, a file).
pub trait PcmSource: Send {
    /// Sample rate, Hz.
    fn sample_rate_hz(&self) -> u32;
    /// A name for messages (device id, or "simulated world").
    fn name(&self) -> String;
    /// Appends to `out` up to `max_frames` frames that are available now; returns how many.
    /// Never blocks.
    fn pull(&mut self, max_frames: usize, out: &mut Vec<f32>) -> Result<usize, EarsError>;
    /// Frames lost so far because the reader fell behind (a sound card's overruns); a
    /// source that cannot lose any says 0.
    fn overruns(&self) -> u64 {
        0
    }
    /// Whether frames were lost inside (or just before) what the last `pull` returned: the
    /// offset, in frames of that pull, after which the gap lies. Analysis must not join
    /// audio across it. A source that cannot lose any says `None`.
    fn take_gap(&mut self) -> Option<usize> {
        None
    }
}
