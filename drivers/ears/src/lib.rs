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
pub use capture::{
    is_sample_format, list_input_devices, Capture, CaptureConfig, DeviceInfo, SAMPLE_FORMATS,
};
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
    gaps: u64,
    /// Keep each poll's samples for cues that need the waveform (`None`: not kept).
    pcm: Option<Vec<f32>>,
    pcm_gapped: bool,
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
            gaps: 0,
            pcm: None,
            pcm_gapped: false,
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

    /// Keeps every poll's samples (interleaved stereo) for [`Ears::pcm`]: the cues beside
    /// the band levels (time differences, onsets) need the waveform itself.
    pub fn keep_pcm(&mut self, on: bool) {
        self.pcm = on.then(Vec::new);
    }

    /// The last poll's samples after its latest gap (empty unless [`Ears::keep_pcm`]).
    pub fn pcm(&self) -> &[f32] {
        self.pcm.as_deref().unwrap_or(&[])
    }

    /// The last poll's stream had a gap: whatever follows [`Ears::pcm`] must not join
    /// audio across it (the samples before the gap were dropped).
    pub fn pcm_gapped(&self) -> bool {
        self.pcm_gapped
    }

    /// Frames the source lost (its overruns).
    pub fn overruns(&self) -> u64 {
        self.source.overruns()
    }

    /// Gaps in the stream the meter restarted at.
    pub fn gaps(&self) -> u64 {
        self.gaps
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
        self.pcm_gapped = false;
        if let Some(p) = &mut self.pcm {
            p.clear();
        }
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
            // Frames were lost at each gap: the window restarts there, so no frame spans one.
            let mut from = 0;
            while let Some(at) = self.source.take_gap() {
                let at = (2 * at).clamp(from, self.block.len());
                self.meter.process(&self.block[from..at], &mut self.frames);
                self.meter.restart();
                self.gaps += 1;
                from = at;
                if let Some(p) = &mut self.pcm {
                    p.clear();
                    self.pcm_gapped = true;
                }
            }
            self.meter.process(&self.block[from..], &mut self.frames);
            if let Some(p) = &mut self.pcm {
                p.extend_from_slice(&self.block[from..]);
            }
        }
        Ok(&self.frames)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 kHz tone at 48 kHz that loses `lost` frames after frame `gap` (as an overrun
    /// does), saying so through `take_gap` when `tell` is set.
    struct Gappy {
        next: u64,
        gap: u64,
        lost: u64,
        tell: bool,
        told: Option<usize>,
        end: u64,
    }

    impl PcmSource for Gappy {
        fn sample_rate_hz(&self) -> u32 {
            48_000
        }
        fn name(&self) -> String {
            "gappy".into()
        }
        fn pull(&mut self, max_frames: usize, out: &mut Vec<f32>) -> Result<usize, EarsError> {
            let mut n = 0;
            while n < max_frames && self.next < self.end {
                if self.next == self.gap {
                    self.next += self.lost;
                    if self.tell {
                        self.told = Some(n);
                    }
                }
                let x = 0.5 * (std::f64::consts::TAU * 2000.0 * self.next as f64 / 48_000.0).sin();
                out.extend_from_slice(&[x as f32, x as f32]);
                self.next += 1;
                n += 1;
            }
            Ok(n)
        }
        fn take_gap(&mut self) -> Option<usize> {
            self.told.take()
        }
    }

    fn worst_db(tell: bool) -> (f64, u64) {
        // 300 frames lost — 12.5 of the tone's 24-sample periods, so the two sides are half
        // a period apart — at the middle of a window (frames every 1024 samples, 2048 long).
        let src = Gappy {
            next: 0,
            gap: 21 * 1024,
            lost: 300,
            tell,
            told: None,
            end: 48_000,
        };
        let mut ears = Ears::new(Box::new(src), BandConfig::around(48_000, 2000.0)).unwrap();
        let frames = ears.poll().unwrap().to_vec();
        // A sine of peak 0.5: mean square 0.125, −9.03 dB.
        let want = power_db(0.125);
        let worst = frames
            .iter()
            .map(|f| (f.left_db - want).abs())
            .fold(0.0, f64::max);
        (worst, ears.gaps())
    }

    /// Issue 15.3: a frame is never built across a gap the source reports; without the
    /// report one such frame reads the tone low.
    #[test]
    fn no_frame_spans_a_reported_gap() {
        let (told, gaps) = worst_db(true);
        assert!(
            told < 0.01,
            "worst frame {told} dB off with the gap reported"
        );
        assert_eq!(gaps, 1);
        let (silent, _) = worst_db(false);
        assert!(silent > 0.2, "a spliced frame is only {silent} dB off");
    }

    /// Kept samples are the poll's after its latest gap, so a waveform cue never joins
    /// audio across one; without a gap they are all the poll took.
    #[test]
    fn kept_pcm_starts_after_the_latest_gap() {
        let src = |tell| Gappy {
            next: 0,
            gap: 1000,
            lost: 300,
            tell,
            told: None,
            end: 5000,
        };
        let mut ears = Ears::new(Box::new(src(true)), BandConfig::around(48_000, 2000.0)).unwrap();
        assert!(!ears.poll().unwrap().is_empty());
        assert!(ears.pcm().is_empty(), "not kept unless asked");
        let mut ears = Ears::new(Box::new(src(true)), BandConfig::around(48_000, 2000.0)).unwrap();
        ears.keep_pcm(true);
        ears.poll().unwrap();
        assert!(ears.pcm_gapped());
        // 5000 source frames, 300 lost at frame 1000: 4700 pulled, 1000 before the gap.
        assert_eq!(ears.pcm().len(), 2 * 3700);
        let mut ears = Ears::new(Box::new(src(false)), BandConfig::around(48_000, 2000.0)).unwrap();
        ears.keep_pcm(true);
        ears.poll().unwrap();
        assert!(!ears.pcm_gapped());
        assert_eq!(ears.pcm().len(), 2 * 4700);
    }
}
