//! The leader's signal: what its speaker plays, as a stream of samples of unit mean square
//! (so `source_level_db` alone sets how loud it is). The same generator feeds the
//! simulated room and `earshot beacon`'s sound card.

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner};
use serde::{Deserialize, Serialize};

/// What the leader's speaker plays.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Signal {
    /// A steady sine at the acoustics' `tone_hz`: the paper's signal.
    Tone,
    /// Steady band-limited Gaussian noise, flat inside the band.
    Noise {
        /// Lower edge, Hz.
        low_hz: f64,
        /// Upper edge, Hz.
        high_hz: f64,
    },
    /// A beacon: bursts of band noise (flat in the band from their first millisecond, so
    /// every onset carries the whole band) lasting `burst_ms`, with 1 ms raised-cosine
    /// ramps, once every `period_ms`. Its onsets are what the precedence cues listen for:
    /// the direct sound arrives before any reflection.
    Burst {
        /// Lower edge, Hz.
        low_hz: f64,
        /// Upper edge, Hz.
        high_hz: f64,
        /// Burst length, ms.
        burst_ms: f64,
        /// Repetition period, ms.
        period_ms: f64,
    },
    /// A linear up-chirp from `low_hz` to `high_hz` lasting `sweep_ms`, with
    /// 1 ms raised-cosine ramps, once every `period_ms`.
    Chirp {
        /// Start frequency, Hz.
        low_hz: f64,
        /// End frequency, Hz.
        high_hz: f64,
        /// Sweep length, ms.
        sweep_ms: f64,
        /// Repetition period, ms.
        period_ms: f64,
    },
    /// One unit sample at t = 0, then silence: for measuring a room's impulse response.
    Impulse,
    /// A ventilation fan: steady pink noise (−3 dB per octave), 100 Hz–8 kHz.
    Fan,
    /// A person talking: band noise 200 Hz–4 kHz (pink), its level modulated at a
    /// syllable rate (3–6 Hz, drawn per phrase), phrases of 1.5–3 s whose levels differ by
    /// up to ±3 dB, and pauses of 0.3–1 s between them. Unit mean square over the long run.
    Voice,
    /// A radio: pink noise 150 Hz–6 kHz whose level drifts slowly (two sines of 3 dB at
    /// 0.07 and 0.17 Hz, random phases).
    Radio,
    /// The leader's signature: pseudo-random code `code` (`earshot_ears::code`), a
    /// random-phase multisine over 1–4 kHz repeated every 128 ms without gaps. Codes of
    /// other numbers are nearly orthogonal to it, so a follower can hear its own leader.
    Code {
        /// The code's number, 1..=999.
        code: u16,
    },
}

impl Signal {
    /// The names `[leader] signal` and `--signal` accept.
    pub const NAMES: [&'static str; 6] = ["tone", "noise", "wide-noise", "chirp", "beacon", "code"];

    /// The names another source in the world may play (`[[world.sources]] signal`): the
    /// leader's, and the room's own sounds.
    pub const SOURCE_NAMES: [&'static str; 9] = [
        "fan",
        "voice",
        "radio",
        "tone",
        "noise",
        "wide-noise",
        "chirp",
        "beacon",
        "code",
    ];

    /// A source's signal by name ([`Signal::SOURCE_NAMES`]; `code:N` for code N).
    pub fn source_named(name: &str, tone_hz: f64) -> Option<Signal> {
        if let Some(n) = name.strip_prefix("code:") {
            let code = n.parse().ok()?;
            return earshot_ears::code::check_code(code)
                .is_ok()
                .then_some(Signal::Code { code });
        }
        match name {
            "fan" => Some(Signal::Fan),
            "voice" => Some(Signal::Voice),
            "radio" => Some(Signal::Radio),
            _ => Signal::named(name, tone_hz),
        }
    }

    /// Its name, as [`Signal::source_named`] takes it (`None`: a band or timing no name
    /// gives, or the impulse).
    pub fn name(&self, tone_hz: f64) -> Option<&'static str> {
        if let Signal::Code { .. } = self {
            return Some("code");
        }
        Signal::SOURCE_NAMES
            .into_iter()
            .find(|n| Signal::source_named(n, tone_hz).as_ref() == Some(self))
    }

    /// A named signal around the tone frequency `tone_hz`: `tone` (the paper's), `noise`
    /// (±10 % band noise), `wide-noise` (1–4 kHz), `chirp` (1–4 kHz sweeps of 20 ms every
    /// 100 ms) and `beacon` (1–4 kHz noise bursts of 20 ms every 100 ms).
    pub fn named(name: &str, tone_hz: f64) -> Option<Signal> {
        Some(match name {
            "tone" => Signal::Tone,
            "noise" => Signal::Noise {
                low_hz: 0.9 * tone_hz,
                high_hz: 1.1 * tone_hz,
            },
            "wide-noise" => Signal::Noise {
                low_hz: 1000.0,
                high_hz: 4000.0,
            },
            "chirp" => Signal::Chirp {
                low_hz: 1000.0,
                high_hz: 4000.0,
                sweep_ms: 20.0,
                period_ms: 100.0,
            },
            "beacon" => Signal::Burst {
                low_hz: 1000.0,
                high_hz: 4000.0,
                burst_ms: 20.0,
                period_ms: 100.0,
            },
            // Code 1 unless a `code` key or flag says which.
            "code" => Signal::Code { code: 1 },
            _ => return None,
        })
    }

    /// The band the signal occupies, Hz (the tone's: ±10 %, as the ears' default band).
    pub fn band_hz(&self, tone_hz: f64) -> (f64, f64) {
        match *self {
            Signal::Tone | Signal::Impulse => (0.9 * tone_hz, 1.1 * tone_hz),
            Signal::Fan => (100.0, 8000.0),
            Signal::Voice => (200.0, 4000.0),
            Signal::Radio => (150.0, 6000.0),
            Signal::Code { .. } => earshot_ears::code::CODE_BAND_HZ,
            Signal::Noise { low_hz, high_hz }
            | Signal::Chirp {
                low_hz, high_hz, ..
            }
            | Signal::Burst {
                low_hz, high_hz, ..
            } => (low_hz, high_hz),
        }
    }

    /// Checks the settings against the sample rate; the message names the bad field.
    pub fn validate(&self, sample_rate_hz: u32) -> Result<(), String> {
        let nyquist = f64::from(sample_rate_hz) / 2.0;
        let band = |lo: f64, hi: f64| {
            if lo.is_finite() && hi.is_finite() && 20.0 <= lo && lo < hi && hi < nyquist {
                Ok(())
            } else {
                Err(format!(
                    "band {lo}..{hi} Hz must satisfy 20 <= low < high < {nyquist} Hz (Nyquist)"
                ))
            }
        };
        match *self {
            Signal::Tone | Signal::Impulse => Ok(()),
            Signal::Fan | Signal::Voice | Signal::Radio => {
                let (lo, hi) = self.band_hz(0.0);
                band(lo, hi)
            }
            Signal::Code { code } => {
                earshot_ears::code::check_code(code).map_err(|e| e.to_string())
            }
            Signal::Noise { low_hz, high_hz } => band(low_hz, high_hz),
            Signal::Chirp {
                low_hz,
                high_hz,
                sweep_ms,
                period_ms,
            }
            | Signal::Burst {
                low_hz,
                high_hz,
                burst_ms: sweep_ms,
                period_ms,
            } => {
                band(low_hz, high_hz)?;
                if !(sweep_ms.is_finite() && (3.0..=period_ms).contains(&sweep_ms)) {
                    return Err(format!(
                        "its length ({sweep_ms} ms) must be in 3..=period_ms ({period_ms})"
                    ));
                }
                if !(period_ms.is_finite() && (10.0..=2000.0).contains(&period_ms)) {
                    return Err(format!("period_ms = {period_ms} must be in 10..=2000"));
                }
                Ok(())
            }
        }
    }
}

/// Length of a noise frame, samples (overlap-added at half a frame).
const NOISE_FRAME: usize = 4096;

/// Band noise by overlap-add: each frame is a random spectrum (complex Gaussian in the band's
/// bins, zero elsewhere) made real by an inverse FFT, windowed by a sine window; frames half
/// a frame apart sum to stationary noise (the sine window's squares sum to one) whose
/// spectrum is the band's, its edges blurred by the window's resolution (~12 Hz at 48 kHz).
#[derive(Clone)]
struct BandNoise {
    ifft: Arc<dyn ComplexToReal<f64>>,
    bins: (usize, usize),
    window: Vec<f64>,
    /// The previous frame's second half, windowed.
    carry: Vec<f64>,
    /// The hop being played, and the next sample's index in it.
    hop: Vec<f64>,
    at: usize,
    scale: f64,
    /// Each bin's amplitude (none: flat).
    shape: Option<Vec<f64>>,
    spectrum: Vec<Complex<f64>>,
    frame: Vec<f64>,
    /// The inverse FFT's workspace, kept (its `process` allocates one per frame).
    scratch: Vec<Complex<f64>>,
}

impl BandNoise {
    /// A generator already in its steady state (one frame overlap-added before the first
    /// sample, so the start is not a fade-in).
    fn new(fs: f64, low_hz: f64, high_hz: f64, rng: &mut ChaCha8Rng) -> Self {
        Self::shaped(fs, low_hz, high_hz, false, rng)
    }

    /// Band noise, pink (power ∝ 1/f: −3 dB per octave) when `pink`, else flat.
    fn shaped(fs: f64, low_hz: f64, high_hz: f64, pink: bool, rng: &mut ChaCha8Rng) -> Self {
        let n = NOISE_FRAME;
        let ifft = RealFftPlanner::<f64>::new().plan_fft_inverse(n);
        let bin = |hz: f64| ((hz * n as f64 / fs).round() as usize).clamp(1, n / 2 - 1);
        let bins = (bin(low_hz), bin(high_hz).max(bin(low_hz)));
        let shape: Option<Vec<f64>> = pink.then(|| {
            (0..=n / 2)
                .map(|k| 1.0 / (k.max(1) as f64).sqrt())
                .collect()
        });
        // Σ of the bins' squared amplitudes (each 1 when flat).
        let k = match &shape {
            None => (bins.1 - bins.0 + 1) as f64,
            Some(a) => a[bins.0..=bins.1].iter().map(|x| x * x).sum(),
        };
        let mut noise = Self {
            spectrum: ifft.make_input_vec(),
            frame: ifft.make_output_vec(),
            scratch: ifft.make_scratch_vec(),
            ifft,
            bins,
            window: (0..n)
                .map(|i| (std::f64::consts::PI * i as f64 / n as f64).sin())
                .collect(),
            carry: vec![0.0; n / 2],
            hop: vec![0.0; n / 2],
            at: n / 2,
            // Each bin's unit-variance real and imaginary parts give a sample variance of 4
            // per bin after the (unnormalized) inverse: scale to unit mean square.
            scale: 1.0 / (4.0 * k).sqrt(),
            shape,
        };
        for _ in 0..n / 2 {
            let _ = noise.next(rng);
        }
        noise
    }

    fn next(&mut self, rng: &mut ChaCha8Rng) -> f64 {
        if self.at == self.hop.len() {
            self.refill(rng);
        }
        let v = self.hop[self.at];
        self.at += 1;
        v
    }

    /// The next `out.len()` samples, each `scale`d: what as many [`BandNoise::next`] calls
    /// give, a hop at a time.
    fn fill(&mut self, rng: &mut ChaCha8Rng, scale: f64, out: &mut [f64]) {
        let mut done = 0;
        while done < out.len() {
            if self.at == self.hop.len() {
                self.refill(rng);
            }
            let n = (self.hop.len() - self.at).min(out.len() - done);
            for (o, &v) in out[done..done + n].iter_mut().zip(&self.hop[self.at..]) {
                *o = v * scale;
            }
            self.at += n;
            done += n;
        }
    }

    /// Draws the next frame and overlap-adds it into the hop.
    fn refill(&mut self, rng: &mut ChaCha8Rng) {
        for c in self.spectrum.iter_mut() {
            *c = Complex::new(0.0, 0.0);
        }
        for k in self.bins.0..=self.bins.1 {
            let re: f64 = StandardNormal.sample(rng);
            let im: f64 = StandardNormal.sample(rng);
            self.spectrum[k] = match &self.shape {
                None => Complex::new(re, im),
                Some(a) => Complex::new(re * a[k], im * a[k]),
            };
        }
        self.ifft
            .process_with_scratch(&mut self.spectrum, &mut self.frame, &mut self.scratch)
            .expect("lengths from the plan");
        let half = self.hop.len();
        for i in 0..half {
            self.hop[i] = self.carry[i] + self.frame[i] * self.window[i] * self.scale;
            self.carry[i] = self.frame[half + i] * self.window[half + i] * self.scale;
        }
        self.at = 0;
    }
}

/// Plays a [`Signal`] sample by sample, deterministic for a seed.
#[derive(Clone)]
pub struct SignalGen {
    signal: Signal,
    fs: f64,
    /// Samples produced so far.
    n: u64,
    /// Tone phase, rad.
    phase: f64,
    rng: ChaCha8Rng,
    noise: Option<BandNoise>,
    /// Scale that gives unit mean square (the chirp's duty).
    scale: f64,
    /// A voice's or a radio's level over time.
    envelope: Option<Envelope>,
    /// A code's period at the codes' own rate.
    code: Option<Vec<f64>>,
}

/// A voice's phrases and syllables, or a radio's slow drift: the level a room sound's
/// noise is played at, sample by sample, from its own seeded draws.
#[derive(Clone)]
enum Envelope {
    Voice {
        rng: Box<ChaCha8Rng>,
        /// Samples left in the current phrase (speaking) or pause.
        left: u64,
        speaking: bool,
        /// The phrase's syllable rate, rad per sample, its phase, and its level.
        rate: f64,
        phase: f64,
        gain: f64,
    },
    Radio {
        /// Phases of the two drifts at sample 0.
        phases: (f64, f64),
    },
}

/// The radio's drift: two sines, 3 dB each, at these rates, Hz.
const RADIO_DRIFT_HZ: (f64, f64) = (0.07, 0.17);

impl Envelope {
    fn radio_db(phases: (f64, f64), t: f64) -> f64 {
        let tau = std::f64::consts::TAU;
        3.0 * ((tau * RADIO_DRIFT_HZ.0 * t + phases.0).sin()
            + (tau * RADIO_DRIFT_HZ.1 * t + phases.1).sin())
    }

    /// The voice's expected mean square: speaking 2.25 s of every 2.9 s on average, a
    /// raised cosine's 3/8, and phrase levels of ±3 dB uniform in dB
    /// (E[10^(u/10)] = (10^0.3 − 10^−0.3)/(0.6·ln 10)).
    fn voice_mean_square() -> f64 {
        let speaking = 2.25 / (2.25 + 0.65);
        let levels = (10f64.powf(0.3) - 10f64.powf(-0.3)) / (0.6 * std::f64::consts::LN_10);
        speaking * 3.0 / 8.0 * levels
    }

    /// The radio's mean square over a long run (the two drifts' incommensurate rates fill
    /// their torus): the mean of 10^(dB/10) over both phases.
    fn radio_mean_square() -> f64 {
        let n = 256;
        let tau = std::f64::consts::TAU;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let db =
                    3.0 * ((tau * i as f64 / n as f64).sin() + (tau * j as f64 / n as f64).sin());
                sum += 10f64.powf(db / 10.0);
            }
        }
        sum / (n * n) as f64
    }

    /// The amplitude at sample `n` (rate `fs`).
    fn next(&mut self, fs: f64, n: u64) -> f64 {
        match self {
            Envelope::Voice {
                rng,
                left,
                speaking,
                rate,
                phase,
                gain,
            } => {
                use rand::Rng;
                if *left == 0 {
                    *speaking = !*speaking;
                    if *speaking {
                        *left = (rng.gen_range(1.5..3.0) * fs) as u64;
                        *rate = std::f64::consts::TAU * rng.gen_range(3.0..6.0) / fs;
                        *phase = 0.0;
                        *gain = 10f64.powf(rng.gen_range(-3.0..3.0) / 20.0);
                    } else {
                        *left = (rng.gen_range(0.3..1.0) * fs) as u64;
                    }
                }
                *left -= 1;
                if !*speaking {
                    return 0.0;
                }
                let v = 0.5 - 0.5 * phase.cos();
                *phase += *rate;
                *gain * v
            }
            Envelope::Radio { phases } => 10f64.powf(Self::radio_db(*phases, n as f64 / fs) / 20.0),
        }
    }
}

impl SignalGen {
    /// A generator at sample 0.
    pub fn new(signal: Signal, sample_rate_hz: u32, seed: u64) -> Self {
        let fs = f64::from(sample_rate_hz);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5167_4e41_4c00_0000);
        let mut noise = None;
        let mut scale = 1.0;
        let mut envelope = None;
        let mut code = None;
        match signal {
            Signal::Noise { low_hz, high_hz } => {
                noise = Some(BandNoise::new(fs, low_hz, high_hz, &mut rng))
            }
            Signal::Burst {
                low_hz, high_hz, ..
            } => {
                noise = Some(BandNoise::new(fs, low_hz, high_hz, &mut rng));
                // The noise has unit mean square; the gate's mean square is its duty.
                let period = Self::period(&signal, fs);
                let duty: f64 = (0..period)
                    .map(|i| Self::gate(&signal, fs, i as u64).powi(2))
                    .sum::<f64>()
                    / period as f64;
                scale = 1.0 / duty.sqrt();
            }
            Signal::Chirp { .. } => {
                let period = Self::period(&signal, fs);
                let ms: f64 = (0..period)
                    .map(|i| Self::chirp_at(&signal, fs, i as u64).powi(2))
                    .sum::<f64>()
                    / period as f64;
                scale = 1.0 / ms.sqrt();
            }
            Signal::Fan => noise = Some(BandNoise::shaped(fs, 100.0, 8000.0, true, &mut rng)),
            Signal::Voice => {
                noise = Some(BandNoise::shaped(fs, 200.0, 4000.0, true, &mut rng));
                envelope = Some(Envelope::Voice {
                    rng: Box::new(ChaCha8Rng::seed_from_u64(seed ^ 0x766f_6963_6500_0000)),
                    left: 0,
                    speaking: false,
                    rate: 0.0,
                    phase: 0.0,
                    gain: 1.0,
                });
                scale = 1.0 / Envelope::voice_mean_square().sqrt();
            }
            Signal::Radio => {
                use rand::Rng;
                noise = Some(BandNoise::shaped(fs, 150.0, 6000.0, true, &mut rng));
                let tau = std::f64::consts::TAU;
                envelope = Some(Envelope::Radio {
                    phases: (rng.gen_range(0.0..tau), rng.gen_range(0.0..tau)),
                });
                scale = 1.0 / Envelope::radio_mean_square().sqrt();
            }
            Signal::Code { code: n } => {
                code = earshot_ears::code::check_code(n)
                    .is_ok()
                    .then(|| earshot_ears::code::code_period(n));
            }
            Signal::Tone | Signal::Impulse => {}
        }
        Self {
            signal,
            fs,
            n: 0,
            phase: 0.0,
            rng,
            noise,
            scale,
            envelope,
            code,
        }
    }

    /// The signal played.
    pub fn signal(&self) -> Signal {
        self.signal
    }

    fn period(signal: &Signal, fs: f64) -> usize {
        match *signal {
            Signal::Chirp { period_ms, .. } | Signal::Burst { period_ms, .. } => {
                ((period_ms * 1e-3 * fs).round() as usize).max(1)
            }
            _ => 1,
        }
    }

    /// A raised-cosine gate of `len` s with 1 ms ramps, at `t` s into it.
    fn ramp(t: f64, len: f64) -> f64 {
        if t >= len || t < 0.0 {
            return 0.0;
        }
        let ramp = 1e-3f64.min(len / 2.0);
        if t < ramp {
            0.5 * (1.0 - (std::f64::consts::PI * t / ramp).cos())
        } else if t > len - ramp {
            0.5 * (1.0 - (std::f64::consts::PI * (len - t) / ramp).cos())
        } else {
            1.0
        }
    }

    /// The burst's gate at sample `n`.
    fn gate(signal: &Signal, fs: f64, n: u64) -> f64 {
        let Signal::Burst { burst_ms, .. } = *signal else {
            return 0.0;
        };
        let period = Self::period(signal, fs) as u64;
        Self::ramp((n % period) as f64 / fs, burst_ms * 1e-3)
    }

    /// The unscaled chirp at sample `n`.
    fn chirp_at(signal: &Signal, fs: f64, n: u64) -> f64 {
        let Signal::Chirp {
            low_hz,
            high_hz,
            sweep_ms,
            ..
        } = *signal
        else {
            return 0.0;
        };
        let period = Self::period(signal, fs) as u64;
        let t = (n % period) as f64 / fs;
        let len = sweep_ms * 1e-3;
        let env = Self::ramp(t, len);
        if env == 0.0 {
            return 0.0;
        }
        let phase = std::f64::consts::TAU * (low_hz * t + (high_hz - low_hz) * t * t / (2.0 * len));
        env * phase.sin()
    }

    /// The next `out.len()` samples: exactly what as many [`SignalGen::next`] calls give, a
    /// noise's hop or a code's period at a time (the world's synthesis plays every source
    /// a piece at a time, and per-sample dispatch was a tenth of its cost).
    pub fn fill(&mut self, tone_hz: f64, out: &mut [f64]) {
        let rate = f64::from(earshot_ears::code::CODE_RATE_HZ);
        match (self.signal, &mut self.noise, &self.code) {
            (Signal::Noise { .. }, Some(noise), _) => noise.fill(&mut self.rng, 1.0, out),
            (Signal::Fan | Signal::Voice | Signal::Radio, Some(noise), _) => {
                match &mut self.envelope {
                    None => noise.fill(&mut self.rng, self.scale, out),
                    Some(env) => {
                        noise.fill(&mut self.rng, 1.0, out);
                        for (k, o) in out.iter_mut().enumerate() {
                            *o = *o * env.next(self.fs, self.n + k as u64) * self.scale;
                        }
                    }
                }
            }
            (Signal::Code { .. }, _, Some(p)) if (self.fs - rate).abs() < 1e-9 => {
                let mut at = (self.n % p.len() as u64) as usize;
                let mut done = 0;
                while done < out.len() {
                    let n = (p.len() - at).min(out.len() - done);
                    out[done..done + n].copy_from_slice(&p[at..at + n]);
                    done += n;
                    at = 0;
                }
            }
            _ => {
                for o in out.iter_mut() {
                    *o = self.next(tone_hz);
                }
                return;
            }
        }
        self.n += out.len() as u64;
    }

    /// The next sample; a tone plays at `tone_hz` now (phase-continuous when it changes).
    pub fn next(&mut self, tone_hz: f64) -> f64 {
        let n = self.n;
        self.n += 1;
        match self.signal {
            Signal::Tone => {
                let v = std::f64::consts::SQRT_2 * self.phase.sin();
                self.phase = (self.phase + std::f64::consts::TAU * tone_hz / self.fs)
                    .rem_euclid(std::f64::consts::TAU);
                v
            }
            Signal::Noise { .. } => match &mut self.noise {
                Some(noise) => noise.next(&mut self.rng),
                None => 0.0,
            },
            Signal::Chirp { .. } => Self::chirp_at(&self.signal, self.fs, n) * self.scale,
            Signal::Burst { .. } => {
                // The noise runs on between bursts, so every burst is fresh noise.
                let v = match &mut self.noise {
                    Some(noise) => noise.next(&mut self.rng),
                    None => 0.0,
                };
                v * Self::gate(&self.signal, self.fs, n) * self.scale
            }
            Signal::Impulse => {
                if n == 0 {
                    1.0
                } else {
                    0.0
                }
            }
            Signal::Code { .. } => match &self.code {
                // At the codes' own rate, sample by sample; at another, read between its
                // samples (the band is far below either Nyquist).
                Some(p) => {
                    let rate = f64::from(earshot_ears::code::CODE_RATE_HZ);
                    if (self.fs - rate).abs() < 1e-9 {
                        p[(n % p.len() as u64) as usize]
                    } else {
                        let t = (n as f64 * rate / self.fs) % p.len() as f64;
                        let (k, f) = (t.floor() as usize, t - t.floor());
                        p[k % p.len()] * (1.0 - f) + p[(k + 1) % p.len()] * f
                    }
                }
                None => 0.0,
            },
            Signal::Fan | Signal::Voice | Signal::Radio => {
                let v = match &mut self.noise {
                    Some(noise) => noise.next(&mut self.rng),
                    None => 0.0,
                };
                let env = self.envelope.as_mut().map_or(1.0, |e| e.next(self.fs, n));
                v * env * self.scale
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_square(signal: Signal, n: usize) -> f64 {
        let mut g = SignalGen::new(signal, 48_000, 3);
        (0..n).map(|_| g.next(2000.0).powi(2)).sum::<f64>() / n as f64
    }

    /// `fill` is `next` a piece at a time, bit for bit, whatever the pieces' sizes (they
    /// straddle noise hops, a code's period and a voice's pauses).
    #[test]
    fn fill_gives_exactly_what_next_gives() {
        let mut signals: Vec<Signal> = Signal::NAMES
            .iter()
            .map(|n| Signal::named(n, 2000.0).unwrap())
            .collect();
        signals.extend([
            Signal::Fan,
            Signal::Voice,
            Signal::Radio,
            Signal::Code { code: 3 },
            Signal::Impulse,
        ]);
        for s in signals {
            for rate in [48_000, 44_100] {
                let mut one = SignalGen::new(s, rate, 9);
                let want: Vec<f64> = (0..100_000).map(|_| one.next(2000.0)).collect();
                let mut piece = SignalGen::new(s, rate, 9);
                let mut got = Vec::new();
                let mut buf = vec![0.0; 4801];
                for len in [1usize, 4800, 4801, 77, 2048, 2049].iter().cycle() {
                    let n = (*len).min(want.len() - got.len());
                    piece.fill(2000.0, &mut buf[..n]);
                    got.extend_from_slice(&buf[..n]);
                    if got.len() == want.len() {
                        break;
                    }
                }
                let same = want
                    .iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{s:?} at {rate} Hz");
            }
        }
    }

    #[test]
    fn every_signal_but_the_impulse_has_unit_mean_square() {
        for name in Signal::NAMES {
            let s = Signal::named(name, 2000.0).unwrap();
            let ms = mean_square(s, 96_000);
            assert!((ms - 1.0).abs() < 0.05, "{name}: {ms}");
        }
        // The room's sounds: the fan steady; the voice and the radio over a long run
        // (60 s: ~20 phrases, and most of the radio's slower drift).
        assert!((mean_square(Signal::Fan, 96_000) - 1.0).abs() < 0.05);
        for s in [Signal::Voice, Signal::Radio] {
            let ms = mean_square(s, 48_000 * 60);
            assert!((ms - 1.0).abs() < 0.2, "{s:?}: {ms}");
        }
    }

    /// A fan's noise is pink: each octave holds the same power (power ∝ 1/f), measured by
    /// a naive DFT, not the generator's own FFT.
    #[test]
    fn a_fan_is_pink_in_its_band() {
        let mut g = SignalGen::new(Signal::Fan, 48_000, 5);
        let x: Vec<f64> = (0..8192).map(|_| g.next(2000.0)).collect();
        let band = |lo: f64, hi: f64| -> f64 {
            let df = 48_000.0 / x.len() as f64;
            let (a, b) = ((lo / df).ceil() as usize, (hi / df).floor() as usize);
            (a..=b)
                .map(|k| {
                    let w = std::f64::consts::TAU * k as f64 / x.len() as f64;
                    let (mut re, mut im) = (0.0, 0.0);
                    for (i, v) in x.iter().enumerate() {
                        re += v * (w * i as f64).cos();
                        im -= v * (w * i as f64).sin();
                    }
                    re * re + im * im
                })
                .sum()
        };
        let (low, high) = (band(500.0, 1000.0), band(2000.0, 4000.0));
        let db = 10.0 * (low / high).log10();
        assert!(db.abs() < 1.5, "octaves differ by {db} dB");
        // Above the band, next to nothing.
        assert!(band(9000.0, 10_000.0) < 1e-3 * high);
    }

    /// A voice pauses: some 100 ms stretches are silent, and while it speaks its level
    /// swings at a syllable rate.
    #[test]
    fn a_voice_speaks_in_phrases_with_pauses() {
        let mut g = SignalGen::new(Signal::Voice, 48_000, 7);
        let blocks: Vec<f64> = (0..300)
            .map(|_| (0..4800).map(|_| g.next(2000.0).powi(2)).sum::<f64>() / 4800.0)
            .collect();
        let silent = blocks.iter().filter(|&&p| p < 1e-6).count();
        assert!((10..150).contains(&silent), "{silent} of 300 blocks silent");
        let loud = blocks.iter().filter(|&&p| p > 1.0).count();
        assert!(loud > 50, "{loud}");
    }

    #[test]
    fn band_noise_stays_in_its_band() {
        // A naive DFT of 1 s: the power inside 1.8–2.2 kHz against the whole.
        let s = Signal::named("noise", 2000.0).unwrap();
        let mut g = SignalGen::new(s, 8000, 1);
        let x: Vec<f64> = (0..8000).map(|_| g.next(2000.0)).collect();
        let mut inside = 0.0;
        let mut total = 0.0;
        for k in 1..4000 {
            let w = std::f64::consts::TAU * k as f64 / 8000.0;
            let (re, im) = x.iter().enumerate().fold((0.0, 0.0), |(re, im), (n, v)| {
                (re + v * (w * n as f64).cos(), im - v * (w * n as f64).sin())
            });
            let p = re * re + im * im;
            total += p;
            if (1800..=2200).contains(&k) {
                inside += p;
            }
        }
        assert!(inside / total > 0.97, "{}", inside / total);
    }

    #[test]
    fn the_chirp_is_silent_between_sweeps_and_repeats() {
        let s = Signal::named("chirp", 2000.0).unwrap();
        let mut g = SignalGen::new(s, 48_000, 1);
        let x: Vec<f64> = (0..9600).map(|_| g.next(2000.0)).collect();
        // 20 ms on, 80 ms off, period 4800 samples.
        assert!(x[960..4800].iter().all(|v| *v == 0.0));
        assert!(x[100..900].iter().any(|v| v.abs() > 1.0));
        assert_eq!(&x[..4800], &x[4800..]);
    }

    #[test]
    fn the_beacon_bursts_and_is_silent_between() {
        let s = Signal::named("beacon", 2000.0).unwrap();
        let mut g = SignalGen::new(s, 48_000, 1);
        let x: Vec<f64> = (0..9600).map(|_| g.next(2000.0)).collect();
        assert!(x[960..4800].iter().all(|v| *v == 0.0));
        let ms = |r: std::ops::Range<usize>| {
            x[r.clone()].iter().map(|v| v * v).sum::<f64>() / r.len() as f64
        };
        // 20 % duty at unit mean square: 5 inside a burst.
        assert!((ms(48..912) - 5.0).abs() < 1.0, "{}", ms(48..912));
        assert_ne!(&x[..960], &x[4800..5760], "fresh noise every burst");
    }

    #[test]
    fn names_and_validation() {
        assert!(Signal::named("sine", 2000.0).is_none());
        assert!(Signal::Noise {
            low_hz: 3000.0,
            high_hz: 1000.0
        }
        .validate(48_000)
        .is_err());
        assert!(Signal::named("beacon", 2000.0)
            .unwrap()
            .validate(48_000)
            .is_ok());
        assert!(Signal::Chirp {
            low_hz: 1000.0,
            high_hz: 4000.0,
            sweep_ms: 200.0,
            period_ms: 100.0
        }
        .validate(48_000)
        .is_err());
    }
}
