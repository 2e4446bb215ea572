//! earshot-ears: stereo capture (cpal) and per-ear band intensity (real FFT).
//!
//! - [`band`]: the sans-IO band meter — Hann window, real FFT, band power per ear, smoothing;
//! - [`cues`]: direction cues that survive a room — GCC-PHAT time differences and the
//!   precedence effect's onset cues of a pulsed beacon;
//! - [`hearing`]: the front end — every cue of a tick from one FFT per frame, and the
//!   [`Cue`] type that names them;
//! - [`source`]: the PCM seam ([`PcmSource`]), free of any audio backend;
//! - `capture` (feature `cpal`, on by default): its real side, a cpal input stream into a
//!   lock-free ring;
//! - `playback` (feature `cpal`): a cpal output stream fed by a signal generator (the
//!   leader's beacon);
//! - [`Ears`]: a source and the hearing together, polled once per control tick.
//!
//! The crate knows nothing of robots.

pub mod band;
#[cfg(feature = "cpal")]
pub mod capture;
pub mod code;
pub mod cues;
pub mod error;
pub mod hearing;
#[cfg(feature = "cpal")]
pub mod playback;
pub mod source;

pub use band::{power_db, BandConfig, BandMeter, EarFrame};
#[cfg(feature = "cpal")]
pub use capture::{
    is_sample_format, list_input_devices, Capture, CaptureConfig, DeviceInfo, SAMPLE_FORMATS,
};
pub use code::{CodeHeard, CodeListener};
/// The audio backend, re-exported so callers pick hosts without a direct dependency.
#[cfg(feature = "cpal")]
pub use cpal;
pub use cues::{CrossItd, GccPhat, Itd, Onset, OnsetConfig, OnsetCues};
pub use error::EarsError;
pub use hearing::{
    median, Cue, CueScale, Hearing, Measure, Reading, TickCues, EAR_SPACING_M, READINGS,
    SPEED_OF_SOUND_M_S,
};
#[cfg(feature = "cpal")]
pub use playback::{list_output_devices, Playback, PlaybackConfig};
pub use source::PcmSource;

/// A band meter must run at its source's rate.
fn same_rate(band: &BandConfig, source: &dyn PcmSource) -> Result<(), EarsError> {
    if band.sample_rate_hz == source.sample_rate_hz() {
        return Ok(());
    }
    Err(EarsError::Config(format!(
        "band meter set for {} Hz but {} delivers {} Hz",
        band.sample_rate_hz,
        source.name(),
        source.sample_rate_hz()
    )))
}

/// A PCM source feeding the hearing: whatever produced the samples, the same FFT path runs.
pub struct Ears {
    source: Box<dyn PcmSource>,
    hearing: Hearing,
    block: Vec<f32>,
    gaps: u64,
}

/// What one poll heard: the band meter's frames and the tick's cues from them.
#[derive(Debug, Clone, Copy)]
pub struct Heard<'a> {
    /// The frames, oldest first (none: the source had too little).
    pub frames: &'a [EarFrame],
    /// Every cue of the poll's samples ([`Hearing::listen_for`] says which beyond the
    /// levels and the sub-band balance).
    pub cues: TickCues,
}

impl Ears {
    /// Ears on `source` with `band` (whose rate must be the source's), for earshot's ear
    /// spacing ([`EAR_SPACING_M`]).
    pub fn new(source: Box<dyn PcmSource>, band: BandConfig) -> Result<Self, EarsError> {
        same_rate(&band, source.as_ref())?;
        Ok(Self {
            source,
            hearing: Hearing::new(band, EAR_SPACING_M)?,
            block: Vec::with_capacity(1 << 15),
            gaps: 0,
        })
    }

    /// Listens for the leader's code (`None`: for none) from the next poll on.
    pub fn listen_for_code(&mut self, code: Option<u16>) -> Result<(), EarsError> {
        self.hearing.listen_for_code(code)
    }

    /// Hears `cues` beside the levels and the sub-band balance from the next poll on.
    pub fn listen_for(&mut self, cues: &[Cue]) -> Result<(), EarsError> {
        self.hearing.listen_for(cues)
    }

    /// Hears in another band from the next poll on (the calibration, once it has found
    /// the leader's): a fresh front end on the same source, levels and sub-band balance
    /// only until [`Ears::listen_for`], spectra not kept.
    pub fn retune(&mut self, band: BandConfig) -> Result<(), EarsError> {
        same_rate(&band, self.source.as_ref())?;
        self.hearing = Hearing::new(band, EAR_SPACING_M)?;
        Ok(())
    }

    /// The front end.
    pub fn hearing(&self) -> &Hearing {
        &self.hearing
    }

    /// The band meter (for spectra and settings).
    pub fn meter(&self) -> &BandMeter {
        self.hearing.meter()
    }

    /// Mutable meter (to keep spectra).
    pub fn meter_mut(&mut self) -> &mut BandMeter {
        self.hearing.meter_mut()
    }

    /// Frames the source lost (its overruns).
    pub fn overruns(&self) -> u64 {
        self.source.overruns()
    }

    /// Gaps in the stream the hearing restarted at.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// The source's name.
    pub fn source_name(&self) -> String {
        self.source.name()
    }

    /// Takes what the source has now through the hearing, at most one second of audio per
    /// call (a source faster than real time must not hold up the control loop): one tick.
    pub fn poll(&mut self) -> Result<Heard<'_>, EarsError> {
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
            // Frames were lost at each gap: the hearing restarts there, so no frame and no
            // onset window spans one.
            let mut from = 0;
            while let Some(at) = self.source.take_gap() {
                let at = (2 * at).clamp(from, self.block.len());
                self.hearing.feed(&self.block[from..at]);
                self.hearing.restart();
                self.gaps += 1;
                from = at;
            }
            self.hearing.feed(&self.block[from..]);
        }
        let cues = self.hearing.finish();
        Ok(Heard {
            frames: self.hearing.frames(),
            cues,
        })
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
        let frames = ears.poll().unwrap().frames.to_vec();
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

    /// A poll's cues come from its own frames (one FFT per frame serves both), and the
    /// hearing restarts at a reported gap: no frame joins audio across it.
    #[test]
    fn a_polls_cues_are_its_frames_and_restart_at_a_gap() {
        let src = |tell| Gappy {
            next: 0,
            gap: 1000,
            lost: 300,
            tell,
            told: None,
            end: 5000,
        };
        let frames_and_cues = |tell| {
            let mut ears =
                Ears::new(Box::new(src(tell)), BandConfig::around(48_000, 2000.0)).unwrap();
            ears.listen_for(&[Cue::Itd]).unwrap();
            let heard = ears.poll().unwrap();
            (heard.frames.to_vec(), heard.cues)
        };
        // 4700 frames pulled; with the gap reported the 1000 before it make no frame and
        // 3700 after it make frames at 2048 and 3072; without, at 2048, 3072 and 4096.
        for (tell, want) in [(true, 2), (false, 3)] {
            let (frames, cues) = frames_and_cues(tell);
            assert_eq!(frames.len(), want, "gap reported: {tell}");
            assert_eq!(cues.frames, want);
            let mean = frames.iter().map(|f| f.left).sum::<f64>() / want as f64;
            assert!((cues.left_db - power_db(mean)).abs() < 1e-9);
            // The same tone in both ears: no time difference.
            assert!(cues.itd_s.unwrap().abs() < 1e-5, "{:?}", cues.itd_s);
        }
    }
}
