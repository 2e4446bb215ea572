//! earshot-ears: stereo capture (cpal) and per-ear band intensity (real FFT).
//!
//! - [`band`]: the sans-IO band meter — Hann window, real FFT, band power per ear, smoothing;
//! - [`cues`]: direction cues that survive a room — GCC-PHAT time differences and the
//!   precedence effect's onset cues of a pulsed beacon;
//! - [`source`]: the PCM seam ([`PcmSource`]), free of any audio backend;
//! - `capture` (feature `cpal`, on by default): its real side, a cpal input stream into a
//!   lock-free ring;
//! - `playback` (feature `cpal`): a cpal output stream fed by a signal generator (the
//!   leader's beacon);
//! - [`Ears`]: a source and a meter together, polled once per control tick.
//!
//! The crate knows nothing of robots.

pub mod band;
#[cfg(feature = "cpal")]
pub mod capture;
pub mod cues;
pub mod error;
#[cfg(feature = "cpal")]
pub mod playback;
pub mod source;

pub use band::{power_db, BandConfig, BandMeter, EarFrame};
#[cfg(feature = "cpal")]
pub use capture::{list_input_devices, Capture, CaptureConfig, DeviceInfo};
/// The audio backend, re-exported so callers pick hosts without a direct dependency.
#[cfg(feature = "cpal")]
pub use cpal;
pub use cues::{GccPhat, Itd, Onset, OnsetConfig, OnsetCues};
pub use error::EarsError;
#[cfg(feature = "cpal")]
pub use playback::{list_output_devices, Playback, PlaybackConfig};
pub use source::PcmSource;

/// A PCM source feeding a band meter: whatever produced the samples, the same FFT path runs.
pub struct Ears {
    source: Box<dyn PcmSource>,
    meter: BandMeter,
    block: Vec<f32>,
    frames: Vec<EarFrame>,
}

impl Ears {
    /// Ears on `source` with `band` (whose rate must be the source's).
    pub fn new(source: Box<dyn PcmSource>, band: BandConfig) -> Result<Self, EarsError> {
        if band.sample_rate_hz != source.sample_rate_hz() {
            return Err(EarsError::Config(format!(
                "band meter set for {} Hz but {} delivers {} Hz",
                band.sample_rate_hz,
                source.name(),
                source.sample_rate_hz()
            )));
        }
        Ok(Self {
            source,
            meter: BandMeter::new(band)?,
            block: Vec::with_capacity(1 << 15),
            frames: Vec::new(),
        })
    }

    /// The meter (for spectra and settings).
    pub fn meter(&self) -> &BandMeter {
        &self.meter
    }

    /// Mutable meter (to keep spectra).
    pub fn meter_mut(&mut self) -> &mut BandMeter {
        &mut self.meter
    }

    /// The source's name.
    pub fn source_name(&self) -> String {
        self.source.name()
    }

    /// Takes what the source has now through the meter, at most one second of audio per
    /// call (a source faster than real time must not hold up the control loop); returns the
    /// frames produced (possibly none).
    pub fn poll(&mut self) -> Result<&[EarFrame], EarsError> {
        self.frames.clear();
        let budget = self.source.sample_rate_hz() as usize;
        let mut taken = 0;
        while taken < budget {
            self.block.clear();
            let n = self
                .source
                .pull(8192.min(budget - taken), &mut self.block)?;
            if n == 0 {
                break;
            }
            taken += n;
            self.meter.process(&self.block, &mut self.frames);
        }
        Ok(&self.frames)
    }
}
