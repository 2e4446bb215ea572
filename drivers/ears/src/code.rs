//! A leader's signature, sans-IO: pseudo-random codes spread over the band, and the
//! matched filter that finds a code's earliest strong arrival at each ear.
//!
//! Code N is a random-phase multisine: every bin of a [`CODE_PERIOD`]-point spectrum inside
//! [`CODE_BAND_HZ`] at unit magnitude, its phase drawn from a ChaCha stream seeded by N, made
//! real by an inverse FFT and scaled to unit mean square, played period after period
//! without gaps. Its spectrum is flat over the band (the whole band carries it), its
//! periodic autocorrelation is the band's own pulse (no sidelobes but the band-limit's),
//! and two codes' phases are independent, so their cross-correlation is a sum of K unit
//! phasors of random phase: about 1/√K of the peak at any lag (K = 385 bins: −26 dB; the
//! largest over all lags is measured by the tests).
//!
//! The matched filter ([`CodeListener`]) correlates the last periods heard at each ear with
//! the code by FFT. Because the code is periodic, any period-long window of its steady
//! sound is a circular shift of it, and the circular correlation is the exact matched
//! filter: the analytic correlation's magnitude at the arrival's lag is the arrival's
//! amplitude, with a processing gain of K (bandwidth × period) over sounds uncorrelated
//! with the code. The direct sound arrives first (the precedence effect), so the listener
//! takes the earliest arrival within [`EARLY_DB`] of the strongest.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use rustfft::{Fft, FftPlanner};

use crate::band::power_db;
use crate::error::EarsError;

/// A code's period, samples (at [`CODE_RATE_HZ`]: 128 ms, 44 m of sound). A periodic
/// code's matched filter cannot tell an arrival from one a whole period later: the room's
/// late field a period after the direct sound folds onto it. At 85.3 ms that fold stood
/// ~10 dB under the direct sound at 3 m in the lab, and took the sign of a 15° bearing on
/// up to 17 % of ticks beside a fan and a voice; 128 ms later the late field has decayed
/// half as far again (RT60 0.4 s: 19 dB, not 13).
pub const CODE_PERIOD: usize = 6144;

/// The rate codes are defined at, Hz: a player and a listener must both run at it.
pub const CODE_RATE_HZ: u32 = 48_000;

/// How far over the correlation's floor an arrival must stand where the leader was just
/// heard, dB: within [`TRACK_WINDOW_S`] of where the last tick's direct arrival now falls.
/// Searching 49 lags instead of 6144, noise alone (both ears' power, a χ² of 4 degrees)
/// stands 8 dB over its median on 1.4 % of ticks; the leader's code does so at −6 dB of
/// interference on 96 % where the whole-period search at 12 dB takes 26 % (measured with
/// the earlier 4096-sample period).
pub const TRACK_OVER_FLOOR_DB: f64 = 8.0;

/// Half the window the track searches, s: the direct sound moves under 0.1 m (0.3 ms) a
/// tick at a metre a second between the robots.
pub const TRACK_WINDOW_S: f64 = 0.000_5;

/// How long without the code before the track is dropped, s (and only the whole-period
/// search at [`ARRIVAL_OVER_FLOOR_DB`] can find it again): counted in the samples fed, so
/// it means the same at any tick.
pub const TRACK_LOST_S: f64 = 1.0;

/// Periods the matched filter integrates over: the last ones heard, summed sample by sample
/// before the correlation (the code is periodic, so this is the matched filter over all of
/// them). Each doubling gains 3 dB over sounds that are not the code; two periods, 256 ms,
/// keep the leader's arrival still to within a sample or two while a follower follows, and
/// leave the weighing ([`WEIGH_BLOCK_S`]) a second period to prefer.
pub const CODE_PERIODS: usize = 2;

/// The stretch over which the loudness of everything heard is measured to weigh the periods
/// folded, s: a voice's syllables (3–6 Hz) rise and fall within a period, so each 10 ms of a
/// period is weighed on its own.
pub const WEIGH_BLOCK_S: f64 = 0.01;

/// The band a code fills, Hz.
pub const CODE_BAND_HZ: (f64, f64) = (1000.0, 4000.0);

/// Code numbers: 1 ..= this.
pub const MAX_CODE: u16 = 999;

/// The earliest arrival within this many dB of the strongest is the direct sound's. A
/// reflection rarely beats the direct sound by more (a cardioid's back, −12 dB at 180°,
/// against a wall's path loss and absorption); another code's worst cross-correlation
/// (−16.7 dB, measured in the tests) must stay below it, so a louder code up to 6 dB above
/// the one listened for is not taken for its direct sound.
pub const EARLY_DB: f64 = 10.0;

/// An arrival counts only this far above the correlation's median, dB: the median is the
/// floor of every other sound after the processing gain. Another code's correlation peaks
/// about 10 dB over its own median (measured: 10.1 dB, `tests/ears_cli.rs`, with the
/// 4096-sample period; a period's largest lag over its median grows only as the log of its
/// lags), so 12 dB keeps another leader from being heard as ours; at 13 dB a learner near
/// a fan lost its leader in stretches of "not heard" (seed 1 of the lab course with a fan
/// and a voice).
pub const ARRIVAL_OVER_FLOOR_DB: f64 = 12.0;

/// The direct sound's level is the correlation's energy from this long before each ear's
/// peak to [`DIRECT_AFTER_S`] after it, s: the band-limited pulse's main lobe (±1/B).
pub const DIRECT_BEFORE_S: f64 = 0.000_35;

/// ... to this long after it, s: the floor's reflection (0.3 ms behind the direct sound at
/// 3 m with speaker and ears 0.4 m up, from the same direction) is taken with it, so that
/// their interference — a comb over the band that moves with every centimetre — averages
/// out of the level instead of making it jump; a wall's reflection (several ms) is not.
pub const DIRECT_AFTER_S: f64 = 0.001;

/// How far before the strongest arrival the direct sound is looked for, s: a reflection
/// stronger than the direct sound (the leader behind the robot, its cardioids' backs
/// −12 dB, a wall ahead) comes from a wall within ~1.7 m. At 30 ms the simulated room's
/// late field (its delay network's first echoes are copies of the signal, 30–85 ms late,
/// wrapped by the period to before the direct sound) once passed for the direct sound:
/// code 4 in the lab at 3 m, +15°, heard at −42 / −40 dB instead of −29 / −32.
pub const EARLY_WINDOW_S: f64 = 0.01;

/// The band's bins in a period's spectrum.
fn bins() -> (usize, usize) {
    let df = f64::from(CODE_RATE_HZ) / CODE_PERIOD as f64;
    (
        (CODE_BAND_HZ.0 / df).ceil() as usize,
        (CODE_BAND_HZ.1 / df).floor() as usize,
    )
}

/// Checks a code number.
pub fn check_code(code: u16) -> Result<(), EarsError> {
    if (1..=MAX_CODE).contains(&code) {
        Ok(())
    } else {
        Err(EarsError::Config(format!(
            "code {code} is out of range; allowed: 1..={MAX_CODE}"
        )))
    }
}

/// Code `code`'s one-sided spectrum over a period: unit magnitude in the band's bins,
/// zero elsewhere (scaled so that the period has unit mean square).
pub fn code_spectrum(code: u16) -> Vec<Complex<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0xc0de_0000_0000_0000 ^ u64::from(code));
    let (lo, hi) = bins();
    let mut spec = vec![Complex::new(0.0, 0.0); CODE_PERIOD / 2 + 1];
    // Mean square of the inverse FFT (unnormalized) of unit bins k in lo..=hi:
    // (2/N²)·Σ|X_k|²·N²/N... = 2K/N² per sample times N² → scale so it is 1.
    let k = (hi - lo + 1) as f64;
    let amp = (CODE_PERIOD as f64) / (2.0 * k).sqrt();
    for s in &mut spec[lo..=hi] {
        let phase: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        *s = Complex::from_polar(amp, phase);
    }
    spec
}

/// One period of code `code`, unit mean square, at [`CODE_RATE_HZ`].
pub fn code_period(code: u16) -> Vec<f64> {
    let mut spec = code_spectrum(code);
    let inv = RealFftPlanner::<f64>::new().plan_fft_inverse(CODE_PERIOD);
    let mut out = inv.make_output_vec();
    // Fixed lengths; DC and Nyquist are zero, so the inverse cannot fail.
    let _ = inv.process(&mut spec, &mut out);
    // The unnormalized inverse sums N terms: divide by N.
    for v in &mut out {
        *v /= CODE_PERIOD as f64;
    }
    out
}

/// A band-pass over [`CODE_BAND_HZ`] (RBJ's biquad, centred at the band's geometric mean,
/// its bandwidth the band's): it measures how loud the ears are where the code is.
#[derive(Debug, Clone, Copy)]
struct BandPass {
    b: [f32; 3],
    a: [f32; 2],
    x: [f32; 2],
    y: [f32; 2],
}

impl BandPass {
    fn new(sample_rate_hz: u32) -> Self {
        let (lo, hi) = CODE_BAND_HZ;
        let f0 = (lo * hi).sqrt();
        let q = f0 / (hi - lo);
        let w0 = std::f64::consts::TAU * f0 / f64::from(sample_rate_hz);
        let alpha = w0.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        Self {
            b: [(alpha / a0) as f32, 0.0, (-alpha / a0) as f32],
            a: [(-2.0 * w0.cos() / a0) as f32, ((1.0 - alpha) / a0) as f32],
            x: [0.0; 2],
            y: [0.0; 2],
        }
    }

    fn step(&mut self, x: f32) -> f32 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// What the matched filter heard of the code in a tick.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CodeHeard {
    /// The direct arrival's level at the left ear (its mean square, dB): the leader's
    /// own sound, nothing else's.
    pub left_db: f64,
    /// At the right ear, dB.
    pub right_db: f64,
    /// The right ear's lag behind the left, s (positive: the leader to the left).
    pub itd_s: f64,
    /// The direct arrival's power over the correlation's median, dB: how clearly the code
    /// stands out of everything else heard.
    pub snr_db: f64,
    /// How much earlier than the strongest arrival the direct one came, s (0: it was the
    /// strongest).
    pub early_s: f64,
}

/// The matched filter for one code, fed both ears' samples.
pub struct CodeListener {
    code: u16,
    /// conj(C_k) over the band's bins, scaled so that an arrival of amplitude a reads a.
    reference: Vec<Complex<f32>>,
    bins: (usize, usize),
    fwd: Arc<dyn RealToComplex<f32>>,
    inv: Arc<dyn Fft<f32>>,
    /// The last [`CODE_PERIODS`] periods of each ear, a ring.
    ring: [Vec<f32>; 2],
    /// Each ear's band power, sample by sample, beside `ring`: what weighs its periods.
    loud: [Vec<f32>; 2],
    /// The band-pass that measures `loud`, one per ear.
    band: [BandPass; 2],
    /// Each ear's folded samples' weights, oldest first (computed once per
    /// [`CodeListener::hear`]).
    weights: [Vec<f32>; 2],
    /// The periods to be folded, oldest first: the ears' samples, then their band power.
    ordered: [Vec<f32>; 4],
    at: usize,
    filled: usize,
    frame: Vec<f32>,
    /// Lags' powers as their bits, for the medians (kept to spare an allocation per tick):
    /// a power is never negative, and non-negative floats' bits sort as their values do
    /// ([`f32::total_cmp`]'s order), so an integer selection finds the same median, faster.
    powers: Vec<u32>,
    /// The weights' sum at each sample of the folded period.
    norm: Vec<f32>,
    spec: Vec<Complex<f32>>,
    corr: [Vec<Complex<f32>>; 2],
    scratch: Vec<Complex<f32>>,
    max_lag: usize,
    early: usize,
    /// The direct sound's window, samples before and after each ear's peak.
    window: (usize, usize),
    /// The energy of a unit arrival's correlation over that window.
    unit_energy: f64,
    /// Samples fed since the start (or a restart).
    fed: u64,
    /// Where the direct arrival was last heard: its phase in the code's period relative to
    /// the stream (sample index mod the period), and the samples fed when it was.
    track: Option<(usize, u64)>,
}

impl CodeListener {
    /// Listens for `code` at `sample_rate_hz` (which must be [`CODE_RATE_HZ`]), the ears'
    /// time difference searched up to `max_itd_s`.
    pub fn new(code: u16, sample_rate_hz: u32, max_itd_s: f64) -> Result<Self, EarsError> {
        check_code(code)?;
        if sample_rate_hz != CODE_RATE_HZ {
            return Err(EarsError::Config(format!(
                "listening for a code needs ears at {CODE_RATE_HZ} Hz (the codes' rate), not \
                 {sample_rate_hz} Hz: set [ears] sample_rate_hz = {CODE_RATE_HZ}"
            )));
        }
        let n = CODE_PERIOD;
        let (lo, hi) = bins();
        // Y_k = X_k·conj(C_k); with X = a·C·shift, Σ_k |C_k|² = N²/2 (unit mean square), and
        // the complex inverse's N-term sum at the arrival's lag is a·N²/2: scale by 2/N².
        let scale = 2.0 / (n as f64 * n as f64);
        let reference = code_spectrum(code)
            .iter()
            .map(|c| {
                let r = c.conj() * scale;
                Complex::new(r.re as f32, r.im as f32)
            })
            .collect();
        let fwd = RealFftPlanner::<f32>::new().plan_fft_forward(n);
        let inv = FftPlanner::<f32>::new().plan_fft_inverse(n);
        Ok(Self {
            code,
            reference,
            bins: (lo, hi),
            frame: fwd.make_input_vec(),
            powers: Vec::with_capacity(n),
            norm: vec![0.0; n],
            spec: fwd.make_output_vec(),
            scratch: vec![Complex::default(); inv.get_inplace_scratch_len()],
            fwd,
            inv,
            ring: [vec![0.0; n * CODE_PERIODS], vec![0.0; n * CODE_PERIODS]],
            loud: [vec![0.0; n * CODE_PERIODS], vec![0.0; n * CODE_PERIODS]],
            band: [BandPass::new(sample_rate_hz), BandPass::new(sample_rate_hz)],
            weights: [vec![1.0; n * CODE_PERIODS], vec![1.0; n * CODE_PERIODS]],
            ordered: [
                vec![0.0; n * CODE_PERIODS],
                vec![0.0; n * CODE_PERIODS],
                vec![0.0; n * CODE_PERIODS],
                vec![0.0; n * CODE_PERIODS],
            ],
            at: 0,
            filled: 0,
            corr: [vec![Complex::default(); n], vec![Complex::default(); n]],
            max_lag: (max_itd_s * f64::from(sample_rate_hz)).ceil() as usize + 1,
            early: (EARLY_WINDOW_S * f64::from(sample_rate_hz)).round() as usize,
            window: (
                (DIRECT_BEFORE_S * f64::from(sample_rate_hz)).round() as usize,
                (DIRECT_AFTER_S * f64::from(sample_rate_hz)).round() as usize,
            ),
            unit_energy: 1.0,
            fed: 0,
            track: None,
        }
        .calibrated())
    }

    /// Measures the window's energy for the code itself at unit amplitude, peak at lag 0.
    fn calibrated(mut self) -> Self {
        let x: Vec<f32> = code_period(self.code).iter().map(|&v| v as f32).collect();
        let n = CODE_PERIOD;
        self.ring[0][..n].copy_from_slice(&x);
        self.at = n;
        self.filled = n;
        self.order();
        self.weigh();
        self.correlate(0);
        let (b, a) = (self.window.0 as isize, self.window.1 as isize);
        self.unit_energy = (-b..=a)
            .map(|d| f64::from(self.corr[0][d.rem_euclid(n as isize) as usize].norm_sqr()))
            .sum();
        self.ring[0].fill(0.0);
        self.restart();
        self
    }

    /// The code listened for.
    pub fn code(&self) -> u16 {
        self.code
    }

    /// Whether a whole period has been heard since the start or the last restart: before
    /// that [`CodeListener::hear`] says nothing, heard or not.
    pub fn ready(&self) -> bool {
        self.filled >= CODE_PERIOD
    }

    /// Forgets what was heard (after a gap: no period may join audio across it).
    pub fn restart(&mut self) {
        self.filled = 0;
        self.at = 0;
        self.fed = 0;
        self.track = None;
        self.loud.iter_mut().for_each(|l| l.fill(0.0));
        self.band = [BandPass::new(CODE_RATE_HZ), BandPass::new(CODE_RATE_HZ)];
    }

    /// Takes interleaved stereo samples.
    pub fn feed(&mut self, interleaved: &[f32]) {
        let m = self.ring[0].len();
        // The filters' state in locals over the loop: through the struct, each sample's
        // recursion waited on the last one's stores.
        let [mut bl, mut br] = self.band;
        let mut at = self.at;
        for f in interleaved.chunks_exact(2) {
            self.ring[0][at] = f[0];
            self.ring[1][at] = f[1];
            let (l, r) = (bl.step(f[0]), br.step(f[1]));
            self.loud[0][at] = l * l;
            self.loud[1][at] = r * r;
            at += 1;
            if at == m {
                at = 0;
            }
        }
        self.band = [bl, br];
        self.at = at;
        self.filled = (self.filled + interleaved.len() / 2).min(m);
        self.fed += (interleaved.len() / 2) as u64;
    }

    /// The periods folded ([`CODE_PERIODS`] at most, the whole ones heard).
    fn periods(&self) -> usize {
        (self.filled / CODE_PERIOD).clamp(1, CODE_PERIODS)
    }

    /// Copies the periods to be folded out of the rings, oldest first (two slices each, so
    /// the passes over them need no index arithmetic).
    fn order(&mut self) {
        let m = self.ring[0].len();
        let len = self.periods() * CODE_PERIOD;
        let start = (self.at + m - len) % m;
        let first = (m - start).min(len);
        for (out, ring) in self.ordered.iter_mut().zip([
            &self.ring[0],
            &self.ring[1],
            &self.loud[0],
            &self.loud[1],
        ]) {
            out[..first].copy_from_slice(&ring[start..start + first]);
            out[first..len].copy_from_slice(&ring[..len - first]);
        }
    }

    /// Weighs every sample of the periods to be folded by the inverse of how loud the ears
    /// were around it ([`WEIGH_BLOCK_S`]), so that a period the leader shares with a voice's
    /// syllable counts less than one it shares with the voice's pause. The leader's own
    /// sound is the same in every period, so any weights leave it whole; the other sounds'
    /// residue is least when each period's weight is the inverse of its noise power (the
    /// inverse-variance mean), which the band power measures where other sounds dominate and
    /// which is the same in every period (no weighing at all) where the leader does.
    ///
    /// Each ear by its own band power: a gain fault in one ear makes that ear's periods
    /// after it count as much more as they are quieter, so the fold takes the new level
    /// within a period rather than over the whole window, as the ear watch needs.
    fn weigh(&mut self) {
        let len = self.periods() * CODE_PERIOD;
        let block = (WEIGH_BLOCK_S * f64::from(CODE_RATE_HZ)).round() as usize;
        let (ll, lr) = (&self.ordered[2], &self.ordered[3]);
        let mut i = 0;
        while i < len {
            let end = (i + block).min(len);
            // Both ears' sums side by side (each in its own order): two chains, not one.
            let (mut pl, mut pr) = (0.0f64, 0.0f64);
            for (&a, &b) in ll[i..end].iter().zip(&lr[i..end]) {
                pl += f64::from(a);
                pr += f64::from(b);
            }
            let k = (end - i) as f64;
            for (ear, power) in [(0, pl / k), (1, pr / k)] {
                let w = (1.0 / power.max(1e-20)) as f32;
                self.weights[ear][i..end].fill(w);
            }
            i = end;
        }
    }

    /// The analytic correlation of ear `ear`'s last whole periods (up to
    /// [`CODE_PERIODS`]) with the code, into `corr`: the periods' weighted mean, sample by
    /// sample ([`CodeListener::weigh`]), correlated once.
    fn correlate(&mut self, ear: usize) {
        let n = CODE_PERIOD;
        let periods = self.periods();
        self.frame.fill(0.0);
        self.norm.fill(0.0);
        for k in 0..periods {
            let w = &self.weights[ear][k * n..(k + 1) * n];
            let x = &self.ordered[ear][k * n..(k + 1) * n];
            for (((o, s), w), x) in self
                .frame
                .iter_mut()
                .zip(self.norm.iter_mut())
                .zip(w)
                .zip(x)
            {
                *o += w * x;
                *s += w;
            }
        }
        for (o, s) in self.frame.iter_mut().zip(&self.norm) {
            *o /= s.max(f32::MIN_POSITIVE);
        }
        // Fixed lengths: the FFTs cannot fail.
        let _ = self.fwd.process(&mut self.frame, &mut self.spec);
        let corr = &mut self.corr[ear];
        corr.fill(Complex::default());
        // Positive frequencies only: the inverse is the analytic correlation, whose
        // magnitude is the envelope.
        let (lo, hi) = self.bins;
        for ((c, x), r) in corr[lo..=hi]
            .iter_mut()
            .zip(&self.spec[lo..=hi])
            .zip(&self.reference[lo..=hi])
        {
            *c = x * r;
        }
        self.inv.process_with_scratch(corr, &mut self.scratch);
    }

    /// What the last period says of the code; `None` until a whole period is heard, or
    /// when no arrival stands [`ARRIVAL_OVER_FLOOR_DB`] over the floor (the leader is not
    /// heard: its levels would be another sound's).
    pub fn hear(&mut self) -> Option<CodeHeard> {
        if self.filled < CODE_PERIOD {
            return None;
        }
        self.order();
        self.weigh();
        self.correlate(0);
        self.correlate(1);
        let n = CODE_PERIOD;
        let [l, r] = &self.corr;
        let power = |i: usize| l[i].norm_sqr() + r[i].norm_sqr();
        let (strongest, top) = (0..n)
            .map(|i| (i, power(i)))
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        // One buffer for the three medians of a tick, kept between ticks.
        let mut all = std::mem::take(&mut self.powers);
        all.clear();
        all.extend((0..n).map(|i| power(i).to_bits()));
        let median = f32::from_bits(*all.select_nth_unstable(n / 2).1).max(1e-30);
        let over = 10f32.powf(ARRIVAL_OVER_FLOOR_DB as f32 / 10.0);
        let wrap = |i: isize| i.rem_euclid(n as isize) as usize;
        // Lag 0 of the correlation is the stream's sample `fed − N` (mod N): the periods are
        // folded onto the last one.
        let origin = (self.fed % n as u64) as usize;
        let tracked = self.track.and_then(|(phase, _)| {
            let expect = wrap(phase as isize - origin as isize);
            let w = (TRACK_WINDOW_S * f64::from(CODE_RATE_HZ)).round() as isize;
            let (at, p) = (-w..=w)
                .map(|d| {
                    let i = wrap(expect as isize + d);
                    (i, power(i))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))?;
            (p > median * 10f32.powf(TRACK_OVER_FLOOR_DB as f32 / 10.0)).then_some(at)
        });
        // Not heard: the strongest lag is no arrival, only the floor's largest, and nothing
        // stands out where the leader just was.
        let searched = top > median * over;
        if !searched && tracked.is_none() {
            let lost = (TRACK_LOST_S * f64::from(CODE_RATE_HZ)).round() as u64;
            self.track = self
                .track
                .filter(|&(_, heard_at)| self.fed.saturating_sub(heard_at) < lost);
            self.powers = all;
            return None;
        }
        // The whole period's strongest when it stands clear; else the tracked arrival's.
        let (strongest, top) = match (searched, tracked) {
            (true, _) | (false, None) => (strongest, top),
            (false, Some(at)) => (at, power(at)),
        };
        // The earliest local peak within EARLY_DB of the strongest and clear of the floor,
        // up to `early` before it (lags wrap: the code is periodic).
        let floor = (top * 10f32.powf(-(EARLY_DB as f32) / 10.0)).max(median * over);
        let mut direct = strongest;
        for back in (1..=self.early as isize).rev() {
            let i = wrap(strongest as isize - back);
            let p = power(i);
            if p >= floor && p >= power(wrap(i as isize - 1)) && p >= power(wrap(i as isize + 1)) {
                direct = i;
                break;
            }
        }
        // Each ear's own peak near the direct arrival, its lag refined by a parabola.
        let peak = |c: &[Complex<f32>]| -> f64 {
            let lim = self.max_lag as isize;
            let at = |d: isize| f64::from(c[wrap(direct as isize + d)].norm());
            let best = (-lim..=lim)
                .max_by(|&p, &q| at(p).total_cmp(&at(q)))
                .unwrap_or(0);
            let (y0, y1, y2) = (at(best - 1), at(best), at(best + 1));
            let den = y0 - 2.0 * y1 + y2;
            let frac = if den.abs() > 1e-20 {
                (0.5 * (y0 - y2) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            best as f64 + frac
        };
        // Each ear's direct sound: its correlation's energy over the window at its peak.
        let (b, a) = (self.window.0 as f64, self.window.1 as f64);
        let energy = |c: &[Complex<f32>], lag: f64| -> f64 {
            let from = (direct as f64 + lag - b).round() as isize;
            let to = (direct as f64 + lag + a).round() as isize;
            (from..=to)
                .map(|i| f64::from(c[wrap(i)].norm_sqr()))
                .sum::<f64>()
        };
        // Every other sound leaves a floor in the correlation, the same at every lag: its
        // mean (an exponential's: the median over ln 2) over the window is taken off, so a
        // voice or a fan does not raise the leader's level.
        let mut noise = |c: &[Complex<f32>]| -> f64 {
            all.clear();
            all.extend(c.iter().map(|z| z.norm_sqr().to_bits()));
            f64::from(f32::from_bits(*all.select_nth_unstable(n / 2).1)) / std::f64::consts::LN_2
        };
        let (floor_l, floor_r) = (noise(l), noise(r));
        let width = (b + a + 1.0).round();
        let (lag_l, lag_r) = (peak(l), peak(r));
        let direct_energy = |c: &[Complex<f32>], lag: f64, floor: f64| {
            let e = energy(c, lag);
            (e - width * floor).max(e * 1e-3)
        };
        let amp_l = (direct_energy(l, lag_l, floor_l) / self.unit_energy).sqrt();
        let amp_r = (direct_energy(r, lag_r, floor_r) / self.unit_energy).sqrt();
        self.powers = all;
        let median = f64::from(median);
        let fs = f64::from(CODE_RATE_HZ);
        let back = (strongest + n - direct) % n;
        self.track = Some(((direct + origin) % n, self.fed));
        Some(CodeHeard {
            left_db: power_db(amp_l * amp_l),
            right_db: power_db(amp_r * amp_r),
            itd_s: (lag_r - lag_l) / fs,
            snr_db: power_db(f64::from(power(direct)) / median),
            early_s: back as f64 / fs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The envelope of the periodic correlation of code `a` with code `b` at every lag,
    /// relative to a code's own peak, by the definition: r[τ] = (1/N)·Σ x[i]·y[i+τ] and
    /// the same with y's Hilbert pair (its phases turned by 90°, synthesized bin by bin),
    /// no FFT.
    fn envelope(a: u16, b: u16) -> Vec<f64> {
        let (x, y) = (code_period(a), code_period(b));
        let n = x.len();
        let spec = code_spectrum(b);
        let (lo, hi) = bins();
        let yh: Vec<f64> = (0..n)
            .map(|i| {
                (lo..=hi)
                    .map(|k| {
                        let w = std::f64::consts::TAU * (k * i % n) as f64 / n as f64;
                        let c = spec[k];
                        // Re(c·e^{iw}) turned by −90°: Im(c·e^{iw}).
                        2.0 * (c.re * w.sin() + c.im * w.cos()) / n as f64
                    })
                    .sum()
            })
            .collect();
        (0..n)
            .map(|lag| {
                let (mut re, mut im) = (0.0, 0.0);
                for i in 0..n {
                    re += x[i] * y[(i + lag) % n];
                    im += x[i] * yh[(i + lag) % n];
                }
                (re * re + im * im).sqrt() / n as f64
            })
            .collect()
    }

    /// Codes are nearly orthogonal: a code's own envelope is 1 at lag 0 and its sidelobes
    /// the band's; another code's stays below 0.25 (−12 dB) at every lag, and its typical
    /// (median) lag near 1/√K, K the band's bins.
    #[test]
    fn codes_are_nearly_orthogonal() {
        let own = envelope(1, 1);
        assert!((own[0] - 1.0).abs() < 1e-9, "{}", own[0]);
        let cross = envelope(1, 2);
        let worst = cross.iter().cloned().fold(0.0, f64::max);
        let mut sorted = cross.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        assert!(worst < 0.25, "worst cross-correlation {worst}");
        let (lo, hi) = bins();
        assert!(
            median < 2.0 / ((hi - lo + 1) as f64).sqrt(),
            "median {median}"
        );
        eprintln!(
            "codes 1 and 2: worst cross-correlation {worst:.3} ({:.1} dB), median {median:.3}",
            20.0 * worst.log10()
        );
    }

    #[test]
    fn a_code_has_unit_mean_square_and_fills_its_band() {
        for code in [1, 2, 999] {
            let x = code_period(code);
            let ms = x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
            assert!((ms - 1.0).abs() < 1e-9, "{code}: {ms}");
        }
        assert!(check_code(0).is_err() && check_code(1000).is_err() && check_code(7).is_ok());
    }

    /// x[i] of a periodic signal read `d` samples late (fractional by linear
    /// interpolation: the band is far below Nyquist).
    fn late(x: &[f64], i: usize, d: f64) -> f64 {
        let n = x.len() as f64;
        let t = (i as f64 - d).rem_euclid(n);
        let (k, f) = (t.floor() as usize, t - t.floor());
        x[k % x.len()] * (1.0 - f) + x[(k + 1) % x.len()] * f
    }

    /// The matched filter finds its own code's direct arrival — level, time difference, how
    /// far ahead of a louder reflection — among another code as loud, a later echo louder
    /// than the direct sound, and noise as loud as the code in its band.
    #[test]
    fn the_listener_hears_its_codes_direct_arrival_among_others() {
        let (me, other) = (code_period(5), code_period(6));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 3 * CODE_PERIOD;
        // Direct: left at 400.0 samples, right 12.4 later and 6 dB weaker; an echo from the
        // right 5 ms later, twice as loud at the right ear; the other code on the right.
        let (a, d) = (0.1, 400.0);
        let mut pcm = Vec::with_capacity(2 * n);
        for i in 0..n {
            let noise =
                |rng: &mut ChaCha8Rng| 0.1 * 2.0 * rng.gen_range(-1.0f64..1.0) * 3f64.sqrt() / 2.0;
            let l =
                a * late(&me, i, d) + 0.15 * late(&me, i, d + 240.0) + 0.1 * late(&other, i, 77.0);
            let r = 0.5 * a * late(&me, i, d + 12.4)
                + 0.2 * late(&me, i, d + 240.0)
                + 0.1 * late(&other, i, 70.0);
            pcm.push((l + noise(&mut rng)) as f32);
            pcm.push((r + noise(&mut rng)) as f32);
        }
        let mut c = CodeListener::new(5, 48_000, 0.001).unwrap();
        c.feed(&pcm[..2 * 1000]);
        assert!(c.hear().is_none(), "not a whole period yet");
        c.feed(&pcm[2 * 1000..]);
        let h = c.hear().unwrap();
        assert!((h.left_db - 20.0 * 0.1f64.log10()).abs() < 1.0, "{h:?}");
        // The other code, twice the right ear's direct sound, adds its cross-correlation
        // (median 0.037 of its level at a lag) to that ear's window: twice the root of their
        // energies' ratio over the window, up to ±1.5 dB (here 6.9–7.6 dB over 16 noise seeds;
        // without the other code 5.7–6.2).
        assert!((h.left_db - h.right_db - 6.02).abs() < 1.5, "{h:?}");
        assert!((h.itd_s * 48_000.0 - 12.4).abs() < 1.0, "{h:?}");
        assert!((h.early_s * 48_000.0 - 240.0).abs() < 2.0, "{h:?}");
        assert!(h.snr_db > 15.0, "{h:?}");
        // The other code's listener hears the other code, not this one.
        let mut o = CodeListener::new(6, 48_000, 0.001).unwrap();
        o.feed(&pcm);
        let h = o.hear().unwrap();
        assert!((h.left_db - 20.0 * 0.1f64.log10()).abs() < 1.0, "{h:?}");
        // Code 5's echo, twice code 6 at the right ear, perturbs that ear's peak through
        // their cross-correlation: ~0.1 of the main lobe's 16 samples.
        assert!((h.itd_s * 48_000.0 + 7.0).abs() < 1.5, "{h:?}");
        assert!(CodeListener::new(5, 44_100, 0.001).is_err());
    }

    /// Tracking: a code found once is kept where the whole-period search at 12 dB would
    /// lose it (noise 19 dB over it in its band), the time difference still its own; noise
    /// alone never starts a track, and once the code stops the track is dropped after
    /// [`TRACK_LOST_S`] and noise is not heard as it over 300 ticks.
    #[test]
    fn a_found_code_is_tracked_through_noise_that_hides_it_from_the_search() {
        let me = code_period(4);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let tick = 4800;
        let mut c = CodeListener::new(4, 48_000, 0.001).unwrap();
        let mut heard = Vec::new();
        let mut at = 0usize;
        // Ticks 0–9 clean, 10–99 the noise raised (the code at −19 dB in its band), 100 on
        // the code gone.
        for t in 0..400 {
            let sigma = if t < 10 { 0.02 } else { 1.3 };
            let a = if t < 100 { 0.05 } else { 0.0 };
            let mut pcm = Vec::with_capacity(2 * tick);
            for _ in 0..tick {
                let g = |rng: &mut ChaCha8Rng| sigma * 3f64.sqrt() * rng.gen_range(-1.0f64..1.0);
                pcm.push((a * late(&me, at, 300.0) + g(&mut rng)) as f32);
                pcm.push((a * late(&me, at, 306.0) + g(&mut rng)) as f32);
                at += 1;
            }
            c.feed(&pcm);
            heard.push(c.hear());
        }
        let tracked = heard[10..100].iter().flatten().count();
        assert!(tracked >= 80, "tracked on {tracked} of 90 ticks");
        let mut itd: Vec<f64> = heard[10..100]
            .iter()
            .flatten()
            .map(|h| h.itd_s * 48_000.0)
            .collect();
        itd.sort_by(f64::total_cmp);
        // At 10 dB over the floor each ear's peak wanders by a few samples.
        let close = itd.iter().filter(|d| (*d - 6.0).abs() < 5.0).count();
        assert!(
            (itd[itd.len() / 2] - 6.0).abs() < 1.5 && close * 10 >= itd.len() * 8,
            "{itd:?}"
        );
        // The band's own SNR: most of these ticks would not be found afresh.
        let fresh = heard[10..100]
            .iter()
            .flatten()
            .filter(|h| h.snr_db > ARRIVAL_OVER_FLOOR_DB)
            .count();
        assert!(fresh < 45, "{fresh} of them over the search's threshold");
        // The periods folded still hold the code a few ticks; then nothing.
        let after = heard[110..].iter().flatten().count();
        assert_eq!(after, 0, "noise heard as the code on {after} ticks");
        // Noise alone from the start never starts a track.
        let mut quiet = CodeListener::new(4, 48_000, 0.001).unwrap();
        let mut false_alarms = 0;
        for _ in 0..300 {
            let pcm: Vec<f32> = (0..2 * tick)
                .map(|_| (1.3 * 3f64.sqrt() * rng.gen_range(-1.0f64..1.0)) as f32)
                .collect();
            quiet.feed(&pcm);
            false_alarms += usize::from(quiet.hear().is_some());
        }
        assert_eq!(false_alarms, 0);
    }

    /// The periods are weighed by how loud they were: a code under a burst of noise 35 dB
    /// over it in the first period folded, and quiet noise in the other, is heard at the
    /// quiet period's clarity and at its own level — where their plain mean would leave it
    /// under the burst's residue (not heard).
    #[test]
    fn a_burst_in_one_period_does_not_hide_the_code_heard_in_the_others() {
        let me = code_period(7);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let a = 0.05;
        let mut pcm = Vec::with_capacity(2 * CODE_PERIODS * CODE_PERIOD);
        for i in 0..CODE_PERIODS * CODE_PERIOD {
            let sigma = if i < CODE_PERIOD { 3.0 } else { 0.05 };
            for d in [200.0, 203.0] {
                let g = sigma * 3f64.sqrt() * rng.gen_range(-1.0f64..1.0);
                pcm.push((a * late(&me, i, d) + g) as f32);
            }
        }
        let mut c = CodeListener::new(7, 48_000, 0.001).unwrap();
        c.feed(&pcm);
        let h = c.hear().expect("the code is heard");
        assert!(h.snr_db > 20.0, "{h:?}");
        assert!((h.left_db - 20.0 * a.log10()).abs() < 1.0, "{h:?}");
        assert!((h.itd_s * 48_000.0 - 3.0).abs() < 1.0, "{h:?}");
    }

    /// Each ear's periods are weighed by that ear's own loudness, so a gain step in one
    /// ear reaches its folded level within a period: two periods, the left ear 6 dB down
    /// in the second, weigh 1 and 4 (the inverse of its power), and the fold reads
    /// (1 + 4·½)/5 = 0.6 of the amplitude, −4.4 dB (one weight for both ears, 1 and 0.8,
    /// would read 0.78, −2.2 dB); the right ear, unchanged, reads its own level.
    #[test]
    fn a_gain_step_in_one_ear_reaches_its_level_within_a_period() {
        assert_eq!(CODE_PERIODS, 2, "the closed form below is for two periods");
        let me = code_period(8);
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let a = 0.1;
        let mut pcm = Vec::with_capacity(2 * CODE_PERIODS * CODE_PERIOD);
        for i in 0..CODE_PERIODS * CODE_PERIOD {
            let gain = if i < CODE_PERIOD { 1.0 } else { 0.5 };
            for (g, d) in [(gain, 300.0), (1.0, 304.0)] {
                let noise = 1e-4 * rng.gen_range(-1.0f64..1.0);
                pcm.push((g * a * late(&me, i, d) + noise) as f32);
            }
        }
        let mut c = CodeListener::new(8, 48_000, 0.001).unwrap();
        c.feed(&pcm);
        let h = c.hear().expect("the code is heard");
        let want = 20.0 * (0.6 * a).log10();
        assert!(
            (h.left_db - want).abs() < 0.3,
            "{h:?}: left {want:.2} dB wanted"
        );
        assert!((h.right_db - 20.0 * a.log10()).abs() < 0.3, "{h:?}");
    }
}
