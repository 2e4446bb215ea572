//! Per-ear band intensity, sans-IO: interleaved stereo samples in, one [`EarFrame`] per hop
//! out. Per channel: a Hann window over the last `fft_size` samples, a real FFT, the power
//! of the bins inside `[low, high]` Hz (edge bins weighted by their overlap with the band),
//! and optional exponential smoothing.
//!
//! Scale: band power is the mean-square signal power in the band, with samples in [−1, 1].
//! So white noise of variance σ² reads σ²·(band width)/(fs/2), and a sine of peak amplitude
//! A inside the band reads A²/2 (a full-scale sine is −3.01 dB).

use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};

use crate::error::EarsError;

/// Settings of the band meter.
#[derive(Debug, Clone, PartialEq)]
pub struct BandConfig {
    /// Sample rate, Hz.
    pub sample_rate_hz: u32,
    /// FFT window length, samples (a power of two, 64…65536).
    pub fft_size: usize,
    /// Samples between frames (1…fft_size).
    pub hop: usize,
    /// Lower band edge, Hz.
    pub band_low_hz: f64,
    /// Upper band edge, Hz.
    pub band_high_hz: f64,
    /// Exponential smoothing time constant, s (`None`: none).
    pub smoothing_tau_s: Option<f64>,
}

impl BandConfig {
    /// The defaults around a tone at `f0` Hz: 2048-point window, hop 1024, band f0 ± 10 %.
    pub fn around(sample_rate_hz: u32, f0_hz: f64) -> Self {
        Self {
            sample_rate_hz,
            fft_size: 2048,
            hop: 1024,
            band_low_hz: f0_hz * 0.9,
            band_high_hz: f0_hz * 1.1,
            smoothing_tau_s: None,
        }
    }

    /// The defaults with the band `band_hz` (low, high) instead of ±10 % around a tone:
    /// the window and hop of [`BandConfig::around`] its centre.
    pub fn for_band(sample_rate_hz: u32, band_hz: (f64, f64)) -> Self {
        Self {
            band_low_hz: band_hz.0,
            band_high_hz: band_hz.1,
            ..Self::around(sample_rate_hz, (band_hz.0 + band_hz.1) / 2.0)
        }
    }

    /// Checks the settings against each other and against Nyquist.
    pub fn validate(&self) -> Result<(), EarsError> {
        let nyquist = f64::from(self.sample_rate_hz) / 2.0;
        if !self.fft_size.is_power_of_two() || !(64..=65536).contains(&self.fft_size) {
            return Err(EarsError::Config(format!(
                "fft_size {} must be a power of two in 64..=65536",
                self.fft_size
            )));
        }
        if self.hop == 0 || self.hop > self.fft_size {
            return Err(EarsError::Config(format!(
                "hop {} must be in 1..={} (the fft_size)",
                self.hop, self.fft_size
            )));
        }
        let (lo, hi) = (self.band_low_hz, self.band_high_hz);
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi && hi <= nyquist) {
            return Err(EarsError::BandOutsideNyquist {
                low_hz: lo,
                high_hz: hi,
                nyquist_hz: nyquist,
            });
        }
        if let Some(tau) = self.smoothing_tau_s {
            if !(tau.is_finite() && tau > 0.0) {
                return Err(EarsError::Config(format!(
                    "smoothing time constant {tau} s must be positive"
                )));
            }
        }
        Ok(())
    }

    /// Frame period, s.
    pub fn frame_period_s(&self) -> f64 {
        self.hop as f64 / f64::from(self.sample_rate_hz)
    }
}

/// One frame of what the two ears heard.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EarFrame {
    /// Left band power (mean square, linear).
    pub left: f64,
    /// Right band power (mean square, linear).
    pub right: f64,
    /// Left band power, dB re a mean square of 1.
    pub left_db: f64,
    /// Right band power, dB.
    pub right_db: f64,
    /// Time of the window's last sample, s since the stream's first sample.
    pub at_s: f64,
}

/// Power to dB with a floor, so silence reads a finite −200 dB.
pub fn power_db(p: f64) -> f64 {
    10.0 * p.max(1e-20).log10()
}

/// One channel's state.
struct Channel {
    /// The newest samples, oldest first; a frame is due when it holds `fft_size`.
    hist: Vec<f32>,
    smoothed: Option<f64>,
    spectrum: Vec<f32>,
    /// The kept spectra summed since the last [`BandMeter::take_mean_spectrum`].
    spectrum_sum: Vec<f32>,
}

/// The band meter for two channels.
pub struct BandMeter {
    cfg: BandConfig,
    fft: Arc<dyn RealToComplex<f32>>,
    window: Vec<f32>,
    /// Bins touching the band, with their weights (overlap of the bin with the band).
    bins: Vec<(usize, f64)>,
    /// Scale turning Σ|X|² into mean-square power: 2 / (N·Σw²).
    scale: f64,
    alpha: Option<f64>,
    ch: [Channel; 2],
    /// Valid samples in each channel's `hist`.
    len: usize,
    samples: u64,
    input: Vec<f32>,
    output: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    keep_spectrum: bool,
    /// Sum the kept spectra for [`BandMeter::take_mean_spectrum`].
    sum_spectrum: bool,
    /// Frames in the channels' `spectrum_sum`.
    summed: usize,
    /// Sum conj(L)·R per bin over frames, for a time difference from the same FFTs.
    cross: bool,
    /// The left channel's complex spectrum of the frame in progress.
    left_spec: Vec<Complex<f32>>,
    /// conj(L)·R summed since the last [`BandMeter::take_cross_spectrum`].
    cross_sum: Vec<Complex<f64>>,
    /// Frames in `cross_sum`.
    crossed: usize,
}

impl BandMeter {
    /// A meter for `cfg` (validated).
    pub fn new(cfg: BandConfig) -> Result<Self, EarsError> {
        cfg.validate()?;
        let n = cfg.fft_size;
        let fft = RealFftPlanner::<f32>::new().plan_fft_forward(n);
        // Periodic Hann: the windows of hop N/2 sum to a constant.
        let window: Vec<f32> = (0..n)
            .map(|i| {
                let x = std::f64::consts::TAU * i as f64 / n as f64;
                (0.5 - 0.5 * x.cos()) as f32
            })
            .collect();
        let sum_w2: f64 = window.iter().map(|&w| f64::from(w) * f64::from(w)).sum();
        let df = f64::from(cfg.sample_rate_hz) / n as f64;
        let bins = (0..=n / 2)
            .filter_map(|k| {
                let lo = (k as f64 - 0.5).max(0.0) * df;
                let hi = ((k as f64 + 0.5) * df).min(f64::from(cfg.sample_rate_hz) / 2.0);
                let overlap = (hi.min(cfg.band_high_hz) - lo.max(cfg.band_low_hz)).max(0.0);
                let width = hi - lo;
                // DC and Nyquist appear once in the one-sided spectrum: half weight.
                let edge = if k == 0 || k == n / 2 { 0.5 } else { 1.0 };
                (overlap > 0.0 && width > 0.0).then(|| (k, overlap / width * edge))
            })
            .collect();
        let alpha = cfg
            .smoothing_tau_s
            .map(|tau| 1.0 - (-cfg.frame_period_s() / tau).exp());
        let channel = || Channel {
            hist: vec![0.0; n],
            smoothed: None,
            spectrum: vec![0.0; n / 2 + 1],
            spectrum_sum: vec![0.0; n / 2 + 1],
        };
        Ok(Self {
            input: fft.make_input_vec(),
            output: fft.make_output_vec(),
            scratch: fft.make_scratch_vec(),
            fft,
            window,
            bins,
            scale: 2.0 / (n as f64 * sum_w2),
            alpha,
            ch: [channel(), channel()],
            len: 0,
            samples: 0,
            keep_spectrum: false,
            sum_spectrum: false,
            summed: 0,
            cross: false,
            left_spec: Vec::new(),
            cross_sum: Vec::new(),
            crossed: 0,
            cfg,
        })
    }

    /// The settings.
    pub fn config(&self) -> &BandConfig {
        &self.cfg
    }

    /// Forgets the samples gathered toward the next frame (after a gap in the stream: no
    /// frame may join audio from either side of it); the next frame comes a full window
    /// after the gap.
    pub fn restart(&mut self) {
        self.len = 0;
    }

    /// Keep each frame's full power spectrum for [`BandMeter::spectrum`] (costs a little).
    pub fn keep_spectrum(&mut self, on: bool) {
        self.keep_spectrum = on;
    }

    /// Keep each frame's spectrum and sum them for [`BandMeter::take_mean_spectrum`] (a
    /// meter that only reads the last frame's does not pay for the sum).
    pub fn keep_spectrum_mean(&mut self, on: bool) {
        self.keep_spectrum |= on;
        self.sum_spectrum = on;
    }

    /// Sum every frame's cross-spectrum conj(L)·R (unscaled, windowed) for
    /// [`BandMeter::take_cross_spectrum`]: the interaural time difference then comes from
    /// the FFTs the levels already paid for.
    pub fn keep_cross_spectrum(&mut self, on: bool) {
        self.cross = on;
        let bins = self.cfg.fft_size / 2 + 1;
        self.left_spec = if on {
            vec![Complex::default(); bins]
        } else {
            Vec::new()
        };
        self.cross_sum = if on {
            vec![Complex::default(); bins]
        } else {
            Vec::new()
        };
        self.crossed = 0;
    }

    /// The cross-spectrum conj(L)·R summed over the frames since the last call (bin k at
    /// k·fs/N Hz), with how many frames it sums; `None` when none came or it is not kept.
    /// The next sum starts empty.
    pub fn take_cross_spectrum(&mut self) -> Option<(&[Complex<f64>], usize)> {
        let n = std::mem::take(&mut self.crossed);
        if !self.cross || n == 0 {
            return None;
        }
        Some((&self.cross_sum[..], n))
    }

    /// The last frame's one-sided power spectrum per channel (mean-square per bin), when
    /// kept; bin k is at k·fs/N Hz.
    pub fn spectrum(&self) -> Option<(&[f32], &[f32])> {
        self.keep_spectrum
            .then(|| (&self.ch[0].spectrum[..], &self.ch[1].spectrum[..]))
    }

    /// The mean of the kept spectra of every frame since the last call, per channel, with
    /// how many frames it averages (`None`: none came, or the sum is not kept: see
    /// [`BandMeter::keep_spectrum_mean`]); the next
    /// mean starts empty. A signal that comes and goes (a beacon's bursts) is measured
    /// whole this way, where the last frame alone samples it at one phase.
    pub fn take_mean_spectrum(&mut self) -> Option<(Vec<f32>, Vec<f32>, usize)> {
        let n = std::mem::take(&mut self.summed);
        if !self.sum_spectrum || n == 0 {
            return None;
        }
        let mut mean = |c: usize| -> Vec<f32> {
            let v = self.ch[c]
                .spectrum_sum
                .iter()
                .map(|x| x / n as f32)
                .collect();
            self.ch[c].spectrum_sum.fill(0.0);
            v
        };
        let (l, r) = (mean(0), mean(1));
        Some((l, r, n))
    }

    /// Frequency of bin `k`, Hz.
    pub fn bin_hz(&self, k: usize) -> f64 {
        k as f64 * f64::from(self.cfg.sample_rate_hz) / self.cfg.fft_size as f64
    }

    /// Feeds interleaved stereo samples (L, R, L, R, …); appends a frame to `out` at every
    /// hop once the first window is full. A trailing odd sample is ignored.
    pub fn process(&mut self, interleaved: &[f32], out: &mut Vec<EarFrame>) {
        let n = self.cfg.fft_size;
        let mut rest = &interleaved[..interleaved.len() & !1];
        while !rest.is_empty() {
            // Deinterleave straight into the two histories, up to the next frame.
            let take = (n - self.len).min(rest.len() / 2);
            let (now, later) = rest.split_at(2 * take);
            let [c0, c1] = &mut self.ch;
            let span = self.len..self.len + take;
            let (l, r) = (&mut c0.hist[span.clone()], &mut c1.hist[span]);
            for ((frame, dl), dr) in now.chunks_exact(2).zip(l).zip(r) {
                *dl = frame[0];
                *dr = frame[1];
            }
            rest = later;
            self.len += take;
            self.samples += take as u64;
            if self.len == n {
                let left = self.channel_power(0);
                if self.cross {
                    self.left_spec.copy_from_slice(&self.output);
                }
                let right = self.channel_power(1);
                if self.cross {
                    if self.crossed == 0 {
                        self.cross_sum.fill(Complex::default());
                    }
                    for ((acc, l), r) in self
                        .cross_sum
                        .iter_mut()
                        .zip(&self.left_spec)
                        .zip(&self.output)
                    {
                        let g = l.conj() * r;
                        acc.re += f64::from(g.re);
                        acc.im += f64::from(g.im);
                    }
                    self.crossed += 1;
                }
                if self.sum_spectrum {
                    self.summed += 1;
                }
                out.push(EarFrame {
                    left,
                    right,
                    left_db: power_db(left),
                    right_db: power_db(right),
                    at_s: self.samples as f64 / f64::from(self.cfg.sample_rate_hz),
                });
                // Keep the overlap for the next window.
                let hop = self.cfg.hop;
                for ch in &mut self.ch {
                    ch.hist.copy_within(hop..n, 0);
                }
                self.len = n - hop;
            }
        }
    }

    fn channel_power(&mut self, c: usize) -> f64 {
        let n = self.cfg.fft_size;
        let ch = &mut self.ch[c];
        for ((dst, &s), &w) in self.input.iter_mut().zip(&ch.hist).zip(&self.window) {
            *dst = s * w;
        }
        // Lengths are fixed at construction, so the FFT cannot fail.
        let _ = self
            .fft
            .process_with_scratch(&mut self.input, &mut self.output, &mut self.scratch);
        let mut p = 0.0;
        for &(k, w) in &self.bins {
            p += f64::from(self.output[k].norm_sqr()) * w;
        }
        p *= self.scale;
        if self.keep_spectrum {
            let scale = self.scale as f32;
            for (k, (dst, x)) in ch.spectrum.iter_mut().zip(&self.output).enumerate() {
                let edge = if k == 0 || k == n / 2 { 0.5 } else { 1.0 };
                *dst = x.norm_sqr() * scale * edge;
            }
            if self.sum_spectrum {
                for (sum, v) in ch.spectrum_sum.iter_mut().zip(&ch.spectrum) {
                    *sum += v;
                }
            }
        }
        match (self.alpha, ch.smoothed) {
            (Some(a), Some(prev)) => {
                let s = prev + a * (p - prev);
                ch.smoothed = Some(s);
                s
            }
            (Some(_), None) => {
                ch.smoothed = Some(p);
                p
            }
            (None, _) => p,
        }
    }
}

/// The frequency of the strongest bin within `[lo, hi]` Hz of a spectrum, refined by
/// parabolic interpolation of the log power over its neighbours.
pub fn peak_hz(spectrum: &[f32], bin_hz: f64, lo_hz: f64, hi_hz: f64) -> Option<f64> {
    let lo = (lo_hz / bin_hz).ceil().max(1.0) as usize;
    let hi = ((hi_hz / bin_hz).floor() as usize).min(spectrum.len().saturating_sub(2));
    if lo > hi {
        return None;
    }
    let k = (lo..=hi).max_by(|&a, &b| spectrum[a].total_cmp(&spectrum[b]))?;
    let l = |i: usize| f64::from(spectrum[i].max(1e-30)).ln();
    let (a, b, c) = (l(k - 1), l(k), l(k + 1));
    let denom = a - 2.0 * b + c;
    let delta = if denom.abs() > 1e-12 {
        (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some((k as f64 + delta) * bin_hz)
}

/// How [`occupied_band`] looks for the band a band-filling signal occupies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandSearch {
    /// Where to look, Hz.
    pub within_hz: (f64, f64),
    /// How far the signal must stand above the noise, dB.
    pub margin_db: f64,
    /// How far below its own median level (noise taken off) a bin may fall and still be
    /// the band's, dB: the window's skirts and a burst's splatter stand above the noise
    /// too, but far below the band.
    pub edge_db: f64,
    /// Both spectra are smoothed over this first, Hz (a room's standing waves notch a
    /// band signal's spectrum bin by bin).
    pub smooth_hz: f64,
    /// The band grows across dips this wide, Hz.
    pub gap_hz: f64,
}

/// The band a band-filling signal occupies: where its mean power spectrum `signal`
/// stands as `search` asks above the noise's `noise` (both the same bins, `bin_hz` apart)
/// and near its own level, grown each way from its strongest bin. Returns the outer edges
/// of its first and last bins, Hz: a flat band's edges widened by at most half of
/// `smooth_hz` (the box smoother straddling the step) and half a bin.
pub fn occupied_band(
    signal: &[f32],
    noise: &[f32],
    bin_hz: f64,
    search: &BandSearch,
) -> Option<(f64, f64)> {
    let BandSearch {
        within_hz: (lo_hz, hi_hz),
        margin_db,
        edge_db,
        smooth_hz,
        gap_hz,
    } = *search;
    let n = signal.len().min(noise.len());
    let lo = (lo_hz / bin_hz).ceil().max(1.0) as usize;
    let hi = ((hi_hz / bin_hz).floor() as usize).min(n.checked_sub(1)?);
    if lo >= hi {
        return None;
    }
    let half = (smooth_hz / bin_hz / 2.0).round() as usize;
    // Prefix sums: each bin's mean over ±half bins within the search range.
    let smooth = |x: &[f32]| -> Vec<f64> {
        let mut pre = vec![0.0f64; hi - lo + 2];
        for k in lo..=hi {
            pre[k - lo + 1] = pre[k - lo] + f64::from(x[k]);
        }
        (lo..=hi)
            .map(|k| {
                let (a, b) = (k.saturating_sub(half).max(lo), (k + half).min(hi));
                (pre[b - lo + 1] - pre[a - lo]) / (b - a + 1) as f64
            })
            .collect()
    };
    let (s, z) = (smooth(signal), smooth(noise));
    let above = |k: usize| 10.0 * (s[k].max(1e-30) / z[k].max(1e-30)).log10() >= margin_db;
    // The signal's own power, and its typical level where it stands above the noise.
    let own: Vec<f64> = s.iter().zip(&z).map(|(a, b)| (a - b).max(0.0)).collect();
    let mut levels: Vec<f64> = (0..own.len())
        .filter(|&k| above(k))
        .map(|k| own[k])
        .collect();
    if levels.is_empty() {
        return None;
    }
    levels.sort_by(f64::total_cmp);
    let floor = levels[levels.len() / 2] * 10f64.powf(-edge_db / 10.0);
    let inside = |k: usize| above(k) && own[k] >= floor;
    let top = (0..own.len())
        .filter(|&k| inside(k))
        .max_by(|&a, &b| own[a].total_cmp(&own[b]))?;
    let gap = (gap_hz / bin_hz).round().max(0.0) as usize;
    let grow = |step: isize| -> usize {
        let (mut edge, mut k, mut out) = (top, top as isize, 0usize);
        loop {
            k += step;
            if k < 0 || k as usize >= own.len() {
                return edge;
            }
            if inside(k as usize) {
                edge = k as usize;
                out = 0;
            } else {
                out += 1;
                if out > gap {
                    return edge;
                }
            }
        }
    };
    let (a, b) = (grow(-1), grow(1));
    Some((
        ((lo + a) as f64 - 0.5) * bin_hz,
        ((lo + b) as f64 + 0.5) * bin_hz,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A flat band 1–4 kHz 30 dB over a flat floor, notched every 300 Hz for 60 Hz (a room's
    /// standing waves), with skirts 15 dB over the floor for 200 Hz each side (a window's
    /// leakage, a burst's splatter) and the floor 20 dB up below 500 Hz (hum): found at its
    /// edges, within the smoothing's stated widening; a margin above what it stands gives
    /// nothing.
    #[test]
    fn the_occupied_band_is_found_across_notches_skirts_and_hum() {
        let bin = 1.0f64;
        let n = 8000usize;
        let mut noise = vec![1e-6f32; n];
        for v in noise.iter_mut().take(500) {
            *v = 1e-4;
        }
        let signal: Vec<f32> = (0..n)
            .map(|k| {
                let f = k as f64 * bin;
                let notch = (f % 300.0) < 60.0;
                if (1000.0..4000.0).contains(&f) && !notch {
                    1e-3
                } else if (800.0..4200.0).contains(&f) {
                    noise[k] * 31.6
                } else {
                    noise[k]
                }
            })
            .collect();
        let band = |margin_db: f64| {
            let search = BandSearch {
                within_hz: (300.0, 7000.0),
                margin_db,
                edge_db: 10.0,
                smooth_hz: 20.0,
                gap_hz: 100.0,
            };
            occupied_band(&signal, &noise, bin, &search)
        };
        let (lo, hi) = band(10.0).unwrap();
        // Half the 20 Hz smoothing, and half a bin.
        assert!((989.5..=1000.5).contains(&lo), "{lo}");
        assert!((3999.5..=4010.5).contains(&hi), "{hi}");
        assert!(band(40.0).is_none());
    }

    fn tone(rate: u32, secs: f64, f: f64, amp_l: f64, amp_r: f64) -> Vec<f32> {
        let n = (f64::from(rate) * secs) as usize;
        let mut v = Vec::with_capacity(2 * n);
        for i in 0..n {
            let s = (std::f64::consts::TAU * f * i as f64 / f64::from(rate)).sin();
            v.push((amp_l * s) as f32);
            v.push((amp_r * s) as f32);
        }
        v
    }

    fn mean_db(frames: &[EarFrame]) -> (f64, f64) {
        let n = frames.len() as f64;
        let l = frames.iter().map(|f| f.left).sum::<f64>() / n;
        let r = frames.iter().map(|f| f.right).sum::<f64>() / n;
        (power_db(l), power_db(r))
    }

    fn run(cfg: BandConfig, samples: &[f32]) -> Vec<EarFrame> {
        let mut m = BandMeter::new(cfg).unwrap();
        let mut out = Vec::new();
        m.process(samples, &mut out);
        out
    }

    #[test]
    fn balance_of_a_minus_6_and_minus_12_dbfs_tone_is_6_db() {
        for rate in [48_000, 44_100, 16_000] {
            let cfg = BandConfig {
                band_low_hz: 1800.0,
                band_high_hz: 2200.0,
                ..BandConfig::around(rate, 2000.0)
            };
            let a_l = 10f64.powf(-6.0 / 20.0);
            let a_r = 10f64.powf(-12.0 / 20.0);
            let frames = run(cfg, &tone(rate, 1.0, 2000.0, a_l, a_r));
            let (l, r) = mean_db(&frames);
            assert!((l - r - 6.0).abs() < 0.2, "{rate}: balance {}", l - r);
            // A −6 dBFS sine is −9.03 dB of mean-square power.
            assert!((l + 9.03).abs() < 0.2, "{rate}: left {l}");
        }
    }

    #[test]
    fn out_of_band_tone_is_attenuated_by_more_than_40_db() {
        let cfg = BandConfig {
            band_low_hz: 1800.0,
            band_high_hz: 2200.0,
            ..BandConfig::around(48_000, 2000.0)
        };
        let inside = mean_db(&run(cfg.clone(), &tone(48_000, 1.0, 2000.0, 0.5, 0.5))).0;
        let outside = mean_db(&run(cfg, &tone(48_000, 1.0, 5000.0, 0.5, 0.5))).0;
        assert!(inside - outside >= 40.0, "only {} dB", inside - outside);
    }

    #[test]
    fn white_noise_reads_its_band_share() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let sigma = 0.1f64;
        // Uniform noise of variance σ²: ±σ√3.
        let a = sigma * 3f64.sqrt();
        let samples: Vec<f32> = (0..2 * 48_000 * 4)
            .map(|_| rng.gen_range(-a..a) as f32)
            .collect();
        let cfg = BandConfig {
            band_low_hz: 1800.0,
            band_high_hz: 2200.0,
            ..BandConfig::around(48_000, 2000.0)
        };
        let (l, r) = mean_db(&run(cfg, &samples));
        let expect = power_db(sigma * sigma * 400.0 / 24_000.0);
        assert!(
            (l - expect).abs() < 0.5 && (r - expect).abs() < 0.5,
            "{l} {r} vs {expect}"
        );
    }

    #[test]
    fn frames_come_every_hop_with_times() {
        let cfg = BandConfig::around(48_000, 2000.0);
        let frames = run(cfg, &tone(48_000, 1.0, 2000.0, 0.1, 0.1));
        // First frame when 2048 samples are in, then every 1024.
        assert_eq!(frames.len(), 1 + (48_000 - 2048) / 1024);
        assert!((frames[0].at_s - 2048.0 / 48_000.0).abs() < 1e-12);
        assert!((frames[1].at_s - frames[0].at_s - 1024.0 / 48_000.0).abs() < 1e-12);
    }

    #[test]
    fn smoothing_follows_a_step_with_its_time_constant() {
        let mut cfg = BandConfig::around(48_000, 2000.0);
        cfg.smoothing_tau_s = Some(0.2);
        let mut m = BandMeter::new(cfg).unwrap();
        let mut out = Vec::new();
        m.process(&tone(48_000, 1.0, 2000.0, 0.1, 0.1), &mut out);
        let low = out.last().unwrap().left;
        out.clear();
        m.process(&tone(48_000, 0.2, 2000.0, 0.2, 0.2), &mut out);
        // After one time constant, 1 − 1/e of a 4× step (window lag aside).
        let frac = (out.last().unwrap().left - low) / (4.0 * low - low);
        assert!((0.5..0.75).contains(&frac), "{frac}");
    }

    /// The mean spectrum is the mean of every frame's spectrum (read frame by frame here),
    /// a tone that comes and goes included; without the sum kept there is none.
    #[test]
    fn the_mean_spectrum_is_the_mean_of_every_frames() {
        let cfg = BandConfig::around(48_000, 2000.0);
        let hop = cfg.hop;
        let mut m = BandMeter::new(cfg).unwrap();
        m.keep_spectrum_mean(true);
        // 20 ms on, 80 ms off, 0.5 s.
        let mut pcm = tone(48_000, 0.5, 2000.0, 0.3, 0.1);
        for (i, s) in pcm.chunks_mut(2).enumerate() {
            if (i % 4800) >= 960 {
                s[0] = 0.0;
                s[1] = 0.0;
            }
        }
        let (mut sum, mut frames) = (Vec::<f64>::new(), 0usize);
        let mut out = Vec::new();
        for chunk in pcm.chunks(2 * hop) {
            out.clear();
            m.process(chunk, &mut out);
            if !out.is_empty() {
                let (l, _) = m.spectrum().unwrap();
                if sum.is_empty() {
                    sum = vec![0.0; l.len()];
                }
                for (a, v) in sum.iter_mut().zip(l) {
                    *a += f64::from(*v);
                }
                frames += out.len();
            }
        }
        let (l, r, n) = m.take_mean_spectrum().unwrap();
        assert_eq!(n, frames);
        for (k, (a, b)) in sum.iter().zip(&l).enumerate() {
            let want = a / frames as f64;
            assert!(
                (want - f64::from(*b)).abs() <= 1e-6 * want.max(1e-12),
                "bin {k}"
            );
        }
        assert!(l[(2000.0 / m.bin_hz(1)) as usize] > 5.0 * r[(2000.0 / m.bin_hz(1)) as usize]);
        assert!(m.take_mean_spectrum().is_none(), "a new mean starts empty");
        let mut plain = BandMeter::new(BandConfig::around(48_000, 2000.0)).unwrap();
        plain.keep_spectrum(true);
        plain.process(&pcm, &mut out);
        assert!(plain.take_mean_spectrum().is_none());
    }

    #[test]
    fn peak_is_found_between_bins() {
        let cfg = BandConfig::around(48_000, 2000.0);
        let mut m = BandMeter::new(cfg).unwrap();
        m.keep_spectrum(true);
        let mut out = Vec::new();
        m.process(&tone(48_000, 0.5, 2311.0, 0.3, 0.3), &mut out);
        let (l, _) = m.spectrum().unwrap();
        let f = peak_hz(l, m.bin_hz(1), 1000.0, 4000.0).unwrap();
        assert!((f - 2311.0).abs() < 3.0, "{f}");
    }

    #[test]
    fn bad_settings_are_named() {
        let mut cfg = BandConfig::around(16_000, 2000.0);
        cfg.band_high_hz = 9000.0;
        assert!(matches!(
            cfg.validate(),
            Err(EarsError::BandOutsideNyquist { .. })
        ));
        let msg = cfg.validate().unwrap_err().to_string();
        assert!(msg.contains("8000"), "{msg}");
        let mut cfg = BandConfig::around(48_000, 2000.0);
        cfg.fft_size = 1000;
        assert!(cfg.validate().is_err());
        cfg.fft_size = 1024;
        cfg.hop = 2048;
        assert!(cfg.validate().is_err());
    }
}
