//! Direction cues that survive a room, sans-IO.
//!
//! - [`GccPhat`]: the interaural time difference by the generalized cross-correlation with
//!   phase transform (Knapp & Carter, IEEE TASSP 1976) over a band: the cross-spectrum is
//!   whitened, so the direct path's peak stands out of the reflections' smear. It needs
//!   bandwidth: a pure tone above c/(2d) is phase-ambiguous.
//! - [`OnsetCues`]: the precedence effect (Litovsky et al., JASA 1999). The direct sound
//!   arrives before any reflection, so the level difference and the time difference taken in
//!   the first milliseconds after an onset (a beacon's burst) are the direct sound's. An
//!   onset is a rise of the band energy in 1 ms bins over the 10 ms before it.
//!
//! Sign convention (REP-103): positive means the source is to the left — the left ear
//! louder (`ild_db` = left − right) or earlier (`itd_s`, the right ear's lag).

use std::collections::VecDeque;
use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

use crate::band::power_db;
use crate::error::EarsError;

/// The whitened correlation's peak from a cross-spectrum conj(L)·R of `n` points (bins
/// 0..=n/2): the part of GCC-PHAT after the forward FFTs, shared by a segment's
/// ([`GccPhat`]) and a tick's frames' summed cross-spectrum ([`CrossItd`]).
struct PhatPeak {
    n: usize,
    inv: Arc<dyn ComplexToReal<f32>>,
    bins: (usize, usize),
    max_lag: usize,
    fs: f64,
    spec: Vec<Complex<f32>>,
    corr: Vec<f32>,
}

impl PhatPeak {
    fn new(n: usize, fs: f64, band_hz: (f64, f64), max_lag: usize) -> Self {
        let inv = RealFftPlanner::<f32>::new().plan_fft_inverse(n);
        let bin = |hz: f64| ((hz * n as f64 / fs).round() as usize).min(n / 2);
        Self {
            spec: inv.make_input_vec(),
            corr: inv.make_output_vec(),
            bins: (bin(band_hz.0).max(1), bin(band_hz.1)),
            n,
            inv,
            max_lag: max_lag.min(n / 2 - 1),
            fs,
        }
    }

    /// The lag of the whitened correlation's peak over the band; `None` for silence. A bin
    /// weaker than `floor` times the band's strongest is whitened as if it were that
    /// strong (0: full whitening).
    fn peak(&mut self, cross: impl Iterator<Item = Complex<f32>>, floor: f32) -> Option<Itd> {
        let mut used = 0usize;
        let mut top = 0.0f32;
        for (k, (x, g)) in self.spec.iter_mut().zip(cross).enumerate() {
            *x = if k < self.bins.0 || k > self.bins.1 {
                Complex::new(0.0, 0.0)
            } else {
                top = top.max(g.norm());
                g
            };
        }
        let least = (top * floor).max(1e-30);
        for x in self.spec.iter_mut() {
            let m = x.norm();
            if m > 1e-30 {
                *x /= m.max(least);
                used += 1;
            } else {
                *x = Complex::new(0.0, 0.0);
            }
        }
        if used == 0 {
            return None;
        }
        self.finish(used)
    }

    fn finish(&mut self, used: usize) -> Option<Itd> {
        if let Some(dc) = self.spec.first_mut() {
            dc.im = 0.0;
        }
        if let Some(ny) = self.spec.last_mut() {
            ny.im = 0.0;
        }
        // Lengths are fixed at construction, so the FFT cannot fail.
        let _ = self.inv.process(&mut self.spec, &mut self.corr);
        let n = self.n;
        let at = |m: i64| self.corr[m.rem_euclid(n as i64) as usize];
        let lim = self.max_lag as i64;
        let best = (-lim..=lim).max_by(|&p, &q| at(p).total_cmp(&at(q)))?;
        // Parabolic interpolation between the neighbours.
        let (y0, y1, y2) = (at(best - 1), at(best), at(best + 1));
        let den = y0 - 2.0 * y1 + y2;
        let frac = if den.abs() > 1e-12 && best.abs() < lim {
            (0.5 * (y0 - y2) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Some(Itd {
            itd_s: (best as f64 + f64::from(frac)) / self.fs,
            // A single clean path gives 2·used at its lag (both spectrum halves).
            peak: (f64::from(y1) / (2.0 * used as f64)).clamp(0.0, 1.0),
        })
    }
}

/// The interaural time difference of two equal-length segments, by GCC-PHAT over a band.
pub struct GccPhat {
    n: usize,
    fwd: Arc<dyn RealToComplex<f32>>,
    a: Vec<f32>,
    b: Vec<f32>,
    sa: Vec<Complex<f32>>,
    sb: Vec<Complex<f32>>,
    phat: PhatPeak,
}

/// What GCC-PHAT found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Itd {
    /// The right ear's lag behind the left, s (positive: the source is to the left).
    pub itd_s: f64,
    /// Height of the whitened correlation peak, 0…1 (1: one clean path).
    pub peak: f64,
}

fn check_band(fs: f64, band_hz: (f64, f64)) -> bool {
    band_hz.0 >= 0.0 && band_hz.0 < band_hz.1 && band_hz.1 <= fs / 2.0
}

impl GccPhat {
    /// For segments up to `len` samples at `sample_rate_hz`, over `band_hz`, searching lags
    /// up to `max_lag_s`.
    pub fn new(
        len: usize,
        sample_rate_hz: u32,
        band_hz: (f64, f64),
        max_lag_s: f64,
    ) -> Result<Self, EarsError> {
        let fs = f64::from(sample_rate_hz);
        let max_lag = (max_lag_s * fs).ceil() as usize;
        if len < 8 || !check_band(fs, band_hz) {
            return Err(EarsError::Config(format!(
                "GCC-PHAT needs a segment of at least 8 samples and a band inside 0..{} Hz \
                 (got {len} samples, {:?} Hz)",
                fs / 2.0,
                band_hz
            )));
        }
        // Zero-padded to twice the segment: the correlation is linear, not circular.
        let n = (2 * len.max(max_lag + 1)).next_power_of_two();
        let fwd = RealFftPlanner::<f32>::new().plan_fft_forward(n);
        Ok(Self {
            a: fwd.make_input_vec(),
            b: fwd.make_input_vec(),
            sa: fwd.make_output_vec(),
            sb: fwd.make_output_vec(),
            phat: PhatPeak::new(n, fs, band_hz, max_lag),
            n,
            fwd,
        })
    }

    /// The ITD of `left` and `right` (the same length, at most the planned one); `None` for
    /// silence.
    pub fn itd(&mut self, left: &[f32], right: &[f32]) -> Option<Itd> {
        let len = left.len().min(right.len()).min(self.n / 2);
        self.a.fill(0.0);
        self.b.fill(0.0);
        self.a[..len].copy_from_slice(&left[..len]);
        self.b[..len].copy_from_slice(&right[..len]);
        // Lengths are fixed at construction, so the FFTs cannot fail.
        let _ = self.fwd.process(&mut self.a, &mut self.sa);
        let _ = self.fwd.process(&mut self.b, &mut self.sb);
        // conj(L)·R peaks at the right ear's lag.
        let cross = self.sa.iter().zip(&self.sb).map(|(x, y)| x.conj() * y);
        self.phat.peak(cross, 0.0)
    }
}

/// Bins this far below the band's strongest (in cross-power, 30 dB) are not whitened up to
/// full weight: full whitening of a frame's Hann-windowed spectrum would give a tone's
/// empty bins — noise only — the weight of the tone's own, and the lag would be the noise's.
const CROSS_FLOOR: f32 = 1e-3;

/// GCC-PHAT from a cross-spectrum summed over a band meter's frames
/// ([`crate::BandMeter::take_cross_spectrum`]): the same whitening, over the FFTs the band
/// levels already took. Summing before whitening averages the frames' phase (Welch's
/// estimate of the cross-power spectrum, Knapp & Carter §II), so a tick of several
/// frames weighs each by its energy. The correlation is circular over the frame, which
/// is harmless while the lags searched are far below the window (±42 of 2048 samples).
pub struct CrossItd {
    phat: PhatPeak,
}

impl CrossItd {
    /// For a meter of `fft_size` points at `sample_rate_hz`, over `band_hz`, lags up to
    /// `max_lag_s`.
    pub fn new(
        fft_size: usize,
        sample_rate_hz: u32,
        band_hz: (f64, f64),
        max_lag_s: f64,
    ) -> Result<Self, EarsError> {
        let fs = f64::from(sample_rate_hz);
        let max_lag = (max_lag_s * fs).ceil() as usize;
        if fft_size < 4 * (max_lag + 1) || !check_band(fs, band_hz) {
            return Err(EarsError::Config(format!(
                "a time difference from {fft_size}-point frames needs lags ({max_lag} \
                 samples) below a quarter of the frame and a band inside 0..{} Hz (got {:?} Hz)",
                fs / 2.0,
                band_hz
            )));
        }
        Ok(Self {
            phat: PhatPeak::new(fft_size, fs, band_hz, max_lag),
        })
    }

    /// The ITD of a summed cross-spectrum conj(L)·R (bins 0..=N/2); `None` for silence.
    pub fn itd(&mut self, cross: &[Complex<f64>]) -> Option<Itd> {
        let cross = cross.iter().map(|c| Complex::new(c.re as f32, c.im as f32));
        self.phat.peak(cross, CROSS_FLOOR)
    }
}

/// A second-order section (direct form I), for the onset detector's band-pass.
#[derive(Debug, Clone, Copy, Default)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl Biquad {
    /// RBJ cookbook low- or high-pass at `f0` with quality `q`.
    fn pass(fs: f64, f0: f64, q: f64, high: bool) -> Self {
        let w0 = std::f64::consts::TAU * f0 / fs;
        let (s, c) = w0.sin_cos();
        let alpha = s / (2.0 * q);
        let a0 = 1.0 + alpha;
        let b = if high {
            [(1.0 + c) / 2.0, -(1.0 + c), (1.0 + c) / 2.0]
        } else {
            [(1.0 - c) / 2.0, 1.0 - c, (1.0 - c) / 2.0]
        };
        Biquad {
            b: [b[0] / a0, b[1] / a0, b[2] / a0],
            a: [-2.0 * c / a0, (1.0 - alpha) / a0],
            ..Biquad::default()
        }
    }

    fn run(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// Settings of the onset cues.
#[derive(Debug, Clone, PartialEq)]
pub struct OnsetConfig {
    /// Sample rate, Hz.
    pub sample_rate_hz: u32,
    /// The beacon's band, Hz.
    pub band_hz: (f64, f64),
    /// Largest ITD searched, s (the ears' spacing over the speed of sound, plus a margin).
    pub max_itd_s: f64,
    /// A 1 ms bin this far above the mean of the 10 ms before it is an onset, dB.
    pub rise_db: f64,
    /// The cue window after the onset's bin begins, ms (one bin before it is included).
    pub window_ms: f64,
    /// No onset within this long of the last one, ms.
    pub refractory_ms: f64,
}

impl OnsetConfig {
    /// Defaults for a beacon in `band_hz` heard by ears `spacing_m` apart: 9 dB rise, a
    /// 2 ms window (the direct sound and the floor's reflection, which shares its
    /// azimuth; a wall 1 m away reflects ≥ 2 ms later at 3 m), 50 ms refractory.
    pub fn beacon(sample_rate_hz: u32, band_hz: (f64, f64), spacing_m: f64) -> Self {
        Self {
            sample_rate_hz,
            band_hz,
            max_itd_s: 1.1 * spacing_m / 343.0,
            rise_db: 9.0,
            window_ms: 2.0,
            refractory_ms: 50.0,
        }
    }
}

/// One onset's cues.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Onset {
    /// When the onset's bin began, s since the stream's first sample.
    pub at_s: f64,
    /// Level difference in the window, left − right, dB.
    pub ild_db: f64,
    /// Time difference in the window (GCC-PHAT), s; `None` if it found no peak.
    pub itd: Option<Itd>,
    /// Mean band power of the two ears in the window, dB.
    pub level_db: f64,
}

/// Bins kept before the current one: the 10 ms reference and a 2-bin gap.
const BIN_HISTORY: usize = 12;

/// The precedence cues of a pulsed beacon, streaming.
pub struct OnsetCues {
    cfg: OnsetConfig,
    filters: [Vec<Biquad>; 2],
    bin_len: usize,
    /// Band-passed samples per ear, newest last (the last `keep` of them).
    hist: [VecDeque<f32>; 2],
    keep: usize,
    bins: VecDeque<f64>,
    acc: f64,
    in_bin: usize,
    samples: u64,
    /// Sample index of a detected onset's window start and when its window is complete.
    pending: Option<(u64, u64)>,
    last_onset: Option<u64>,
    gcc: GccPhat,
    window: usize,
}

/// Quality factors of a 4th-order Butterworth as two sections.
const BUTTERWORTH4_Q: [f64; 2] = [0.541_196_100_146_197, 1.306_562_964_876_376_7];

impl OnsetCues {
    /// Onset cues for `cfg`.
    pub fn new(cfg: OnsetConfig) -> Result<Self, EarsError> {
        let fs = f64::from(cfg.sample_rate_hz);
        let (lo, hi) = cfg.band_hz;
        if !(lo > 0.0 && lo < hi && hi < fs / 2.0) {
            return Err(EarsError::BandOutsideNyquist {
                low_hz: lo,
                high_hz: hi,
                nyquist_hz: fs / 2.0,
            });
        }
        let chain = || {
            let mut v = Vec::new();
            for q in BUTTERWORTH4_Q {
                v.push(Biquad::pass(fs, lo, q, true));
                v.push(Biquad::pass(fs, hi, q, false));
            }
            v
        };
        let bin_len = (fs * 1e-3).round() as usize;
        let window = bin_len + (cfg.window_ms * 1e-3 * fs).round() as usize;
        let keep = window + 4 * bin_len;
        Ok(Self {
            gcc: GccPhat::new(window, cfg.sample_rate_hz, cfg.band_hz, cfg.max_itd_s)?,
            filters: [chain(), chain()],
            bin_len,
            hist: [VecDeque::with_capacity(keep), VecDeque::with_capacity(keep)],
            keep,
            bins: VecDeque::with_capacity(BIN_HISTORY + 1),
            acc: 0.0,
            in_bin: 0,
            samples: 0,
            pending: None,
            last_onset: None,
            window,
            cfg,
        })
    }

    /// Feeds interleaved stereo samples; appends each completed onset to `out`.
    pub fn process(&mut self, interleaved: &[f32], out: &mut Vec<Onset>) {
        let fs = f64::from(self.cfg.sample_rate_hz);
        let rise = 10f64.powf(self.cfg.rise_db / 10.0);
        let refractory = (self.cfg.refractory_ms * 1e-3 * fs) as u64;
        for frame in interleaved.chunks_exact(2) {
            let mut e = 0.0;
            for (ear, &x) in frame.iter().enumerate() {
                let mut v = f64::from(x);
                for f in &mut self.filters[ear] {
                    v = f.run(v);
                }
                e += v * v;
                if self.hist[ear].len() == self.keep {
                    self.hist[ear].pop_front();
                }
                self.hist[ear].push_back(v as f32);
            }
            self.samples += 1;
            self.acc += e;
            self.in_bin += 1;
            if self.in_bin == self.bin_len {
                let bin = self.acc;
                self.acc = 0.0;
                self.in_bin = 0;
                if self.bins.len() == BIN_HISTORY {
                    let reference = self.bins.iter().take(BIN_HISTORY - 2).sum::<f64>()
                        / (BIN_HISTORY - 2) as f64;
                    let start = self.samples - self.bin_len as u64;
                    let free = self
                        .last_onset
                        .is_none_or(|last| start >= last + refractory);
                    if self.pending.is_none() && free && bin > rise * reference && bin > 1e-18 {
                        // The window opens one bin before the rising one.
                        let open = start.saturating_sub(self.bin_len as u64);
                        self.pending = Some((open, open + self.window as u64));
                        self.last_onset = Some(start);
                    }
                    self.bins.pop_front();
                }
                self.bins.push_back(bin);
            }
            if let Some((open, due)) = self.pending {
                if self.samples >= due {
                    self.pending = None;
                    out.push(self.cues(open));
                }
            }
        }
    }

    fn cues(&mut self, open: u64) -> Onset {
        // The window is the newest `window` samples of each history.
        let n = self.window;
        let seg = |h: &VecDeque<f32>| -> Vec<f32> { h.iter().skip(h.len() - n).copied().collect() };
        let (l, r) = (seg(&self.hist[0]), seg(&self.hist[1]));
        let el = l.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / n as f64;
        let er = r.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / n as f64;
        Onset {
            at_s: open as f64 / f64::from(self.cfg.sample_rate_hz),
            ild_db: power_db(el) - power_db(er),
            itd: self.gcc.itd(&l, &r),
            level_db: power_db((el + er) / 2.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn noise(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect()
    }

    #[test]
    fn gcc_phat_finds_a_fractional_delay_and_its_sign() {
        // Right = left delayed by 17 samples (source to the left) plus an echo.
        let x = noise(4000, 1);
        let l: Vec<f32> = x[100..2100].to_vec();
        let r: Vec<f32> = (0..2000)
            .map(|i| x[100 + i - 17] + 0.5 * x[100 + i - 60])
            .collect();
        let mut g = GccPhat::new(2000, 48_000, (500.0, 8000.0), 1e-3).unwrap();
        let itd = g.itd(&l, &r).unwrap();
        assert!((itd.itd_s * 48_000.0 - 17.0).abs() < 0.2, "{itd:?}");
        let back = g.itd(&r, &l).unwrap();
        assert!((back.itd_s * 48_000.0 + 17.0).abs() < 0.2, "{back:?}");
        assert!(g.itd(&[0.0; 2000], &[0.0; 2000]).is_none());
    }

    /// The frames' summed cross-spectrum gives the delay a whole segment's GCC-PHAT
    /// gives, to a fraction of a sample, echo and sign included: the band meter's FFTs
    /// serve the time difference as well.
    #[test]
    fn frame_cross_spectra_find_the_delay_a_segment_finds() {
        let x = noise(12_000, 4);
        for delay in [-23i64, -5, 0, 9, 31] {
            let at = |i: usize, d: i64| x[(1000 + i as i64 - d) as usize];
            let l: Vec<f32> = (0..9600).map(|i| at(i, 0)).collect();
            let r: Vec<f32> = (0..9600)
                .map(|i| at(i, delay) + 0.5 * at(i, delay + 60))
                .collect();
            let mut seg = GccPhat::new(9600, 48_000, (1000.0, 4000.0), 1e-3).unwrap();
            let whole = seg.itd(&l, &r).unwrap().itd_s * 48_000.0;
            let mut meter = crate::BandMeter::new(crate::BandConfig {
                band_low_hz: 1000.0,
                band_high_hz: 4000.0,
                ..crate::BandConfig::around(48_000, 2500.0)
            })
            .unwrap();
            meter.keep_cross_spectrum(true);
            let pcm: Vec<f32> = l.iter().zip(&r).flat_map(|(&a, &b)| [a, b]).collect();
            let mut frames = Vec::new();
            meter.process(&pcm, &mut frames);
            let (cross, n) = meter.take_cross_spectrum().unwrap();
            assert_eq!(n, frames.len());
            let mut g = CrossItd::new(2048, 48_000, (1000.0, 4000.0), 1e-3).unwrap();
            let framed = g.itd(cross).unwrap().itd_s * 48_000.0;
            assert!((framed - delay as f64).abs() < 0.25, "{delay}: {framed}");
            assert!(
                (framed - whole).abs() < 0.25,
                "{delay}: {framed} vs {whole}"
            );
            // Taken: the next sum starts empty.
            assert!(meter.take_cross_spectrum().is_none());
        }
    }

    #[test]
    fn an_onset_gives_the_direct_sounds_cues_not_the_echos() {
        // A burst reaching the left ear first and louder; 6 ms later a louder echo from
        // the right. The window sees only the direct sound.
        let fs = 48_000;
        let burst = noise(960, 2);
        let mut pcm = vec![0.0f32; 2 * 9600];
        for (i, &b) in burst.iter().enumerate() {
            let t = 2400 + i;
            pcm[2 * t] += b; // left, direct
            pcm[2 * (t + 20) + 1] += 0.5 * b; // right, direct: 20 samples later, −6 dB
            pcm[2 * (t + 288)] += 0.5 * b; // echo from the right: left quieter
            pcm[2 * (t + 280) + 1] += 1.5 * b;
        }
        let mut c = OnsetCues::new(OnsetConfig::beacon(fs, (1000.0, 4000.0), 0.3)).unwrap();
        let mut out = Vec::new();
        c.process(&pcm, &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        let o = out[0];
        assert!((o.at_s - 2400.0 / 48_000.0).abs() < 2e-3, "{o:?}");
        assert!(o.ild_db > 4.0, "{o:?}");
        let itd = o.itd.unwrap().itd_s * 48_000.0;
        assert!((itd - 20.0).abs() < 1.0, "{o:?}");
    }

    #[test]
    fn steady_sound_has_no_onsets() {
        let pcm = noise(2 * 48_000, 3);
        let mut c = OnsetCues::new(OnsetConfig::beacon(48_000, (1000.0, 4000.0), 0.3)).unwrap();
        let mut out = Vec::new();
        c.process(&pcm, &mut out);
        assert!(out.len() <= 1, "{}", out.len());
    }
}
