//! The acoustic world: the leader as a point source, spherical spreading (1/r² in power),
//! two ears on the follower with a lateral spacing and a directivity, propagation delay per
//! ear, ambient noise, a gain per ear, an optional distractor tone — and, optionally, a room
//! around them ([`crate::room`]). It synthesizes interleaved stereo PCM, deterministic for a
//! seed.
//!
//! Two paths. With no room and the steady tone (the paper's world, and every figure before
//! rooms) each ear's tone is a rotating phasor, exact. Otherwise the leader's signal
//! ([`Signal`]) is played into a ring of past samples and every arrival — the direct sound
//! and each image source — reads it at its own delay (4-point Lagrange interpolation, the
//! delay moving linearly over each span, so a moving source glides without clicks), scaled
//! by its walls' reflections, 1/r, and the ear's directivity at that arrival's own
//! direction in 3-D; the diffuse tail is added per ear.
//!
//! Levels are mean-square powers in dB re a full-scale mean square of 1, the scale the band
//! meter reports (so a source of −20 dB at 1 m reads about −20 dB in its band at 1 m, omni).

use earshot_base::Pose2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::room::{Image, RoomConfig, Tail, OCTAVES, OCTAVE_SPLITS_HZ};
use crate::signal::{Signal, SignalGen};

/// How each ear's sensitivity depends on direction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Directivity {
    /// The same in every direction: only distance and spacing separate the ears.
    Omni,
    /// Cardioid, 0.5·(1 + cos θ) in amplitude, each ear aimed outward by `aim_deg`
    /// (left ear at +aim, right at −aim); gives a front/back cue.
    Cardioid {
        /// Angle off the nose of each ear's axis, deg.
        aim_deg: f64,
    },
}

impl Directivity {
    /// An ear's mean power gain over all directions: what it hears of a diffuse field
    /// (the cardioid's ∫ ¼(1 + cos θ)² dΩ / 4π = 1/3).
    pub fn diffuse_power(&self) -> f64 {
        match *self {
            Directivity::Omni => 1.0,
            Directivity::Cardioid { .. } => 1.0 / 3.0,
        }
    }

    /// An ear's amplitude gain for a source dead ahead: what the ears hear of a leader in
    /// formation, relative to the on-axis level.
    pub fn front_gain(&self) -> f64 {
        match *self {
            Directivity::Omni => 1.0,
            Directivity::Cardioid { aim_deg } => 0.5 * (1.0 + aim_deg.to_radians().cos()),
        }
    }
}

/// A second tone source fixed in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distractor {
    /// Position, m.
    pub x_m: f64,
    /// Position, m.
    pub y_m: f64,
    /// Tone frequency, Hz.
    pub tone_hz: f64,
    /// Level at 1 m, dB.
    pub level_db: f64,
}

/// Another sound in the world — a fan, a voice, a radio, another robot's leader: it passes
/// through the room exactly as the leader does (images, tail, the ears' directivity), at
/// the ears' height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSource {
    /// What it plays (unit mean square).
    pub signal: Signal,
    /// Its level at 1 m (mean square, dB re full scale), as the leader's `source_level_db`.
    pub level_db: f64,
    /// Where it stands (one point) or the path it walks (two or more), m.
    pub path_m: Vec<(f64, f64)>,
    /// Its walking speed along the path, m/s (back and forth, end to end).
    pub speed_m_s: f64,
    /// Seed of its signal.
    pub seed: u64,
    /// The convoy robot whose speaker plays it: an index into the robots' poses passed to
    /// [`Acoustics::synthesize_among`]. It then stands [`SPEAKER_BEHIND_M`] behind that
    /// robot's centre and radiates as a cardioid aimed backward, and `path_m` is not used.
    /// Not a config key: the convoy places it.
    #[serde(skip)]
    pub carried_by: Option<usize>,
}

/// A speaker's axis (cos, sin, in the plane) and each image's mirror signs.
type Emit<'a> = ((f64, f64), &'a [[f64; 3]]);

/// A convoy robot's speaker stands this far behind its centre, at the ears' height, m.
pub const SPEAKER_BEHIND_M: f64 = 0.2;

/// A robot's speaker's amplitude toward a direction `cos_off` off its axis (a cardioid aimed
/// backward, so the robot behind hears it on axis and its own ears, ahead of it, hear it
/// from near its null).
fn speaker_gain(cos_off: f64) -> f64 {
    0.5 * (1.0 + cos_off)
}

/// Where a speaker carried by a robot at `pose` stands, and the way it faces (cos, sin).
pub fn speaker_of(pose: &Pose2) -> ((f64, f64), (f64, f64)) {
    let (s, c) = pose.yaw_rad.sin_cos();
    (
        (
            pose.x_m - SPEAKER_BEHIND_M * c,
            pose.y_m - SPEAKER_BEHIND_M * s,
        ),
        (-c, -s),
    )
}

impl WorldSource {
    /// Where it is `t_s` after the start: walking the path there and back at its speed.
    pub fn position(&self, t_s: f64) -> (f64, f64) {
        let Some(&first) = self.path_m.first() else {
            return (0.0, 0.0);
        };
        let legs: Vec<f64> = self
            .path_m
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .collect();
        let total: f64 = legs.iter().sum();
        if total <= 0.0 || self.speed_m_s <= 0.0 {
            return first;
        }
        let mut d = (self.speed_m_s * t_s.max(0.0)).rem_euclid(2.0 * total);
        if d > total {
            d = 2.0 * total - d;
        }
        for (w, &len) in self.path_m.windows(2).zip(&legs) {
            if d <= len && len > 0.0 {
                let k = d / len;
                return (
                    w[0].0 + (w[1].0 - w[0].0) * k,
                    w[0].1 + (w[1].1 - w[0].1) * k,
                );
            }
            d -= len;
        }
        *self.path_m.last().unwrap_or(&first)
    }
}

/// The follower's own drive heard from its body: near-field, nearly the same at both ears,
/// its amplitude in proportion to the wheels' mean speed (so silent when the robot stands,
/// and heard when it turns in place).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgoNoise {
    /// Its level at each ear at `full_speed_m_s` (mean square, dB re full scale).
    pub level_db: f64,
    /// Its spectrum (a fan's pink noise by default: a motor's and gearbox's broadband
    /// whirr).
    pub signal: Signal,
    /// The wheels' mean speed at which it reads `level_db`, m/s.
    pub full_speed_m_s: f64,
    /// The distance between the wheels, m (turning in place turns them at ω·track/2).
    pub track_m: f64,
    /// Heard as if the wheels turned at this speed, whatever the robot does (`earshot
    /// room`, whose robot stands); `None`: the robot's own motion.
    pub at_speed_m_s: Option<f64>,
    /// Seed of its signal.
    pub seed: u64,
}

/// The part of the ego-noise's power each ear hears on its own (the rest is common to both:
/// the body carries it to both microphones alike), −13 dB.
const EGO_OWN_SHARE: f64 = 0.05;

/// The acoustic settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcousticConfig {
    /// Sample rate of the synthesized PCM, Hz.
    pub sample_rate_hz: u32,
    /// The leader's tone, Hz.
    pub tone_hz: f64,
    /// The leader's level at 1 m (mean square, dB re full scale).
    pub source_level_db: f64,
    /// Distance between the ears, m (they sit at ±spacing/2 on the follower's y axis).
    pub ear_spacing_m: f64,
    /// Ear directivity.
    pub directivity: Directivity,
    /// Ambient noise per ear over the whole band 0…fs/2 (mean square, dB); independent ears.
    pub noise_db: f64,
    /// Gain of each ear (left, right), dB: imbalance and faults.
    pub ear_gain_db: (f64, f64),
    /// Speed of sound, m/s.
    pub speed_of_sound_m_s: f64,
    /// An optional second tone (direct sound only, also in a room).
    pub distractor: Option<Distractor>,
    /// Seed of the noise.
    pub seed: u64,
    /// What the leader plays.
    pub signal: Signal,
    /// The room around the world (`None`: anechoic).
    pub room: Option<RoomConfig>,
    /// Other sounds in the world.
    pub sources: Vec<WorldSource>,
    /// The follower's own drive (`None`: silent, the paper's world).
    pub ego_noise: Option<EgoNoise>,
}

impl Default for AcousticConfig {
    fn default() -> Self {
        Self {
            sample_rate_hz: 48_000,
            tone_hz: 2000.0,
            source_level_db: -20.0,
            ear_spacing_m: 0.3,
            directivity: Directivity::Cardioid { aim_deg: 60.0 },
            noise_db: -50.0,
            ear_gain_db: (0.0, 0.0),
            speed_of_sound_m_s: 343.0,
            distractor: None,
            seed: 1,
            signal: Signal::Tone,
            room: None,
            sources: Vec::new(),
            ego_noise: None,
        }
    }
}

impl AcousticConfig {
    /// The band level (mean square, dB) an ear hears of a leader dead ahead at `r_m`: in
    /// the open the direct sound, 1/r²; in a room the direct sound plus the reverberant
    /// field, the same everywhere, 16π/R of the direct sound at 1 m heard through the
    /// ear's diffuse-field gain (Hopkins–Stryker). The governor and the observer are set
    /// from it.
    pub fn level_ahead_db(&self, r_m: f64) -> f64 {
        let front = self.directivity.front_gain();
        match &self.room {
            None => self.source_level_db - 20.0 * r_m.log10() + 20.0 * front.log10(),
            Some(room) => {
                let reverberant = 16.0 * std::f64::consts::PI / room.room_constant_m2();
                self.source_level_db
                    + 10.0
                        * ((front * front) / (r_m * r_m)
                            + reverberant * self.directivity.diffuse_power())
                        .log10()
            }
        }
    }

    /// The level of the direct sound alone of a leader dead ahead at `r_m`, dB: what a
    /// matched filter that takes the earliest arrival hears of it, in a room as in the open.
    pub fn level_ahead_direct_db(&self, r_m: f64) -> f64 {
        self.source_level_db - 20.0 * r_m.log10() + 20.0 * self.directivity.front_gain().log10()
    }

    /// Whether the exact phasor path synthesizes this world (no room, the steady tone).
    pub fn is_phasor(&self) -> bool {
        self.room.is_none() && self.signal == Signal::Tone && self.sources.is_empty()
    }
}

/// Nearest a source may come to an ear in the model, m (keeps 1/r² finite).
const MIN_RANGE_M: f64 = 0.1;

/// One ear's tone from one source as a rotating phasor: its value `im` scaled by the
/// amplitude `a`, both stepped once a sample.
#[derive(Clone, Copy)]
struct Phasor {
    ear: usize,
    re: f64,
    im: f64,
    /// cos and sin of the phase step.
    dc: f64,
    ds: f64,
    a: f64,
    da: f64,
}

impl Phasor {
    /// This sample's value, then one step on.
    #[inline(always)]
    fn next(&mut self) -> f32 {
        let v = (self.a * self.im) as f32;
        let re = self.re * self.dc - self.im * self.ds;
        self.im = self.re * self.ds + self.im * self.dc;
        self.re = re;
        self.a += self.da;
        v
    }
}

struct Source {
    x: f64,
    y: f64,
    hz: f64,
    level_db: f64,
}

/// Frames synthesized per piece on the ring path (bounds the history's headroom).
const CHUNK: usize = 4800;

/// Pieces the history slides forward over before its past is copied back to its start:
/// the copy of a hall's reach (tens of thousands of samples per source, in every band) at
/// every piece was a few per cent of a convoy's time.
const SLIDE_PIECES: usize = 8;

/// Largest delay error a sub-block may make, samples: within a sub-block an arrival's delay
/// is held at its mid-point value, and sub-blocks are as long as keeps it within this
/// (0.02 samples, 0.4 µs, is 0.01 rad of phase at 4 kHz and 1/50 of a sample of ITD).
const MAX_DELAY_ERROR: f64 = 0.02;

/// Longest sub-block, samples (a still scene).
const MAX_SUB_BLOCK: usize = 256;

/// Samples the octave bands of a room of materials come out late: half the splitter's
/// lowpasses' length (they are linear-phase). Every arrival in such a room is heard this
/// much later (2.7 ms at 48 kHz), the direct sound with it, so that they stay aligned.
const SPLIT_DELAY: usize = 128;

/// A room of materials' octave bands, split from each source's signal as it is played, and
/// each image's reflections in each band.
struct Octaves {
    /// Two linear-phase lowpasses (Hann-windowed sincs of 2·[`SPLIT_DELAY`] + 1 taps, unit
    /// gain at 0 Hz) cut at [`OCTAVE_SPLITS_HZ`]: the bands are the first's output, the
    /// second's less the first's, and the signal [`SPLIT_DELAY`] late less the second's,
    /// so they add up to the signal [`SPLIT_DELAY`] late (but for rounding) whatever the
    /// filters' ripple. At 48 kHz each hand-over is 0.6 kHz wide (Hann's main lobe).
    taps: [Vec<f32>; OCTAVES - 1],
    /// Each image's reflections' product in each band, in [`RoomConfig::images`]' order
    /// (it depends on the image's lattice index only, not on where the source stands).
    refl: Vec<[f64; OCTAVES]>,
    /// Scratch: each lowpass's output over one piece.
    low: [Vec<f32>; OCTAVES - 1],
}

impl Octaves {
    fn new(room: &RoomConfig, sample_rate_hz: u32) -> Option<Self> {
        room.octaves?;
        let fs = f64::from(sample_rate_hz);
        let n = 2 * SPLIT_DELAY + 1;
        let taps = OCTAVE_SPLITS_HZ.map(|fc| {
            let wc = 2.0 * fc / fs;
            let h: Vec<f64> = (0..n)
                .map(|k| {
                    let t = k as f64 - SPLIT_DELAY as f64;
                    let sinc = if t == 0.0 {
                        1.0
                    } else {
                        (std::f64::consts::PI * wc * t).sin() / (std::f64::consts::PI * wc * t)
                    };
                    let w = 0.5 - 0.5 * (std::f64::consts::TAU * k as f64 / (n - 1) as f64).cos();
                    wc * sinc * w
                })
                .collect();
            let dc: f64 = h.iter().sum();
            h.iter().map(|v| (v / dc) as f32).collect()
        });
        let mut refl = Vec::new();
        let mut images = Vec::new();
        for b in 0..OCTAVES {
            let band = room.octave(b)?;
            band.images(
                [room.origin_m.0, room.origin_m.1, room.height_m],
                &mut images,
            );
            refl.resize(images.len(), [0.0; OCTAVES]);
            for (r, (_, _, beta)) in refl.iter_mut().zip(&images) {
                r[b] = *beta;
            }
        }
        Some(Self {
            taps,
            refl,
            low: Default::default(),
        })
    }

    /// Splits `hist[from..from + n]` into `bands` at the same indices, each band
    /// [`SPLIT_DELAY`] late (it reads up to 2·[`SPLIT_DELAY`] samples back).
    fn split(&mut self, hist: &[f32], from: usize, n: usize, bands: &mut [Vec<f32>]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU was just checked for AVX2, the one feature the function
                // is compiled for; it is otherwise the safe generic code.
                unsafe { self.split_avx2(hist, from, n, bands) };
                return;
            }
        }
        self.split_any(hist, from, n, bands);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn split_avx2(&mut self, hist: &[f32], from: usize, n: usize, bands: &mut [Vec<f32>]) {
        self.split_any(hist, from, n, bands);
    }

    #[inline(always)]
    fn split_any(&mut self, hist: &[f32], from: usize, n: usize, bands: &mut [Vec<f32>]) {
        for (low, taps) in self.low.iter_mut().zip(&self.taps) {
            low.clear();
            low.resize(n, 0.0);
            // Tap by tap over the piece (an axpy each): long, contiguous, vectorized.
            for (k, &h) in taps.iter().enumerate() {
                let x = &hist[from - k..from - k + n];
                for (o, &v) in low.iter_mut().zip(x) {
                    *o += h * v;
                }
            }
        }
        let [l1, l2] = &self.low;
        let late = &hist[from - SPLIT_DELAY..from - SPLIT_DELAY + n];
        let [b0, b1, b2] = bands else {
            return;
        };
        for i in 0..n {
            b0[from + i] = l1[i];
            b1[from + i] = l2[i] - l1[i];
            b2[from + i] = late[i] - l2[i];
        }
    }
}

/// The diffuse tail and how it is fed.
struct TailState {
    tail: Tail,
    /// Samples the tail hears the signal late (its start less the FDN's own latency).
    pre: usize,
    /// Its amplitude relative to the direct sound at 1 m.
    amp: f64,
}

/// One sound source on the ring path: the leader (first) or another.
struct Emitter {
    gen: SignalGen,
    /// The signal as played: from [`Propagation::off`], `reach` past samples, then the
    /// piece being synthesized (f32: the output's precision, and twice the lanes).
    hist: Vec<f32>,
    /// Its images at the piece's start and end.
    images: (Vec<Image>, Vec<Image>),
    arrivals: [Vec<(f64, f64)>; 2],
    ends: [Vec<(f64, f64)>; 2],
    /// The piece as generated, before it is stored at the output's precision.
    fresh: Vec<f64>,
    /// In a room of materials, the signal's octave bands laid out as `hist` is (from the
    /// same offset), each [`SPLIT_DELAY`] late; else empty.
    bands: Vec<Vec<f32>>,
}

/// One image's arrival at an ear in a room of materials: each octave band of its
/// emitter's signal at that band's amplitude, read at one delay.
struct PendingOctaves {
    emitter: usize,
    ear: usize,
    /// Its delay at the piece's start and end, samples.
    delay: (f64, f64),
    /// Each band's amplitude at the piece's start and end.
    amp: [(f64, f64); OCTAVES],
}

/// One arrival to add to an ear over the piece.
struct Pending {
    /// Whose signal (an index into the emitters).
    emitter: usize,
    ear: usize,
    /// Its delay at the piece's start and end, samples.
    delay: (f64, f64),
    /// Its amplitude at the piece's start and end.
    amp: (f64, f64),
}

/// The ring path's state: every source's signal as played, the tail, scratch.
struct Propagation {
    /// What it was built for: rebuilt when the room, signal, rate or sources change.
    built_for: (Option<RoomConfig>, Signal, u32),
    built_sources: Vec<WorldSource>,
    /// The leader, then each other source in the config's order.
    emitters: Vec<Emitter>,
    reach: usize,
    /// Where every emitter's live history starts in its buffers: it slides forward a piece
    /// at a time, and back to 0 (the past copied with it) when the next piece would not fit.
    off: usize,
    /// The diffuse tail: none, one (a frequency-flat room), or one per octave band, each
    /// fed that band.
    tails: Vec<TailState>,
    /// A room of materials' octave bands.
    octaves: Option<Octaves>,
    acc: [Vec<f32>; 2],
    /// Scratch for the tail: its input, and each ear's output, over one piece.
    tail_scratch: [Vec<f64>; 3],
    /// The piece's arrivals, found before they are mixed.
    pending: Vec<Pending>,
    /// The piece's images in a room of materials, mixed band by band in one pass each.
    pending_octaves: Vec<PendingOctaves>,
    /// Arrival-samples dropped because their delay exceeded the history (a leader farther
    /// than the room's reach), counted.
    beyond: u64,
    /// Each image's mirror signs ([`RoomConfig::image_signs`]; one image in the open).
    signs: Vec<[f64; 3]>,
}

impl Propagation {
    fn new(cfg: &AcousticConfig) -> Self {
        let fs = f64::from(cfg.sample_rate_hz);
        let c = cfg.speed_of_sound_m_s;
        // The farthest arrival: an image of the highest order across the room, or a leader
        // 100 m away in the open.
        let reach_m = match &cfg.room {
            Some(r) => {
                let k = f64::from(r.image_order + 1);
                k * (r.size_m.0.powi(2) + r.size_m.1.powi(2) + r.size_m.2.powi(2)).sqrt()
            }
            None => 100.0,
        };
        let octaves = cfg.room.and_then(|r| Octaves::new(&r, cfg.sample_rate_hz));
        // A room of materials: a tail per octave band, at that band's reverberation time
        // and late energy (each band a frequency-flat room of its own).
        let tail_rooms: Vec<RoomConfig> = match cfg.room.filter(|r| r.diffuse_tail) {
            None => Vec::new(),
            Some(r) if octaves.is_some() => (0..OCTAVES).filter_map(|b| r.octave(b)).collect(),
            Some(r) => vec![r],
        };
        let tails: Vec<TailState> = tail_rooms
            .iter()
            .map(|r| {
                let t = Tail::new(r.rt60_s, cfg.sample_rate_hz);
                let start = (r.tail_start_s(c) * fs).round() as usize;
                let pre = start.saturating_sub(t.latency_samples()).max(1);
                TailState {
                    tail: t,
                    pre,
                    amp: r.tail_energy(c).sqrt(),
                }
            })
            .collect();
        let pre = tails.first().map_or(0, |t| t.pre);
        // The bands' splitter reads 2·SPLIT_DELAY back, and every arrival is SPLIT_DELAY
        // later.
        let split = if octaves.is_some() {
            2 * SPLIT_DELAY
        } else {
            0
        };
        let reach = ((reach_m / c * fs).ceil() as usize).max(pre).max(split) + 8 + split / 2;
        let emitter = |signal: Signal, seed: u64| Emitter {
            gen: SignalGen::new(signal, cfg.sample_rate_hz, seed),
            // Silence before the first sample played.
            hist: vec![0.0; reach + SLIDE_PIECES * CHUNK],
            images: (Vec::new(), Vec::new()),
            arrivals: [Vec::new(), Vec::new()],
            ends: [Vec::new(), Vec::new()],
            fresh: Vec::new(),
            bands: if octaves.is_some() {
                vec![vec![0.0; reach + SLIDE_PIECES * CHUNK]; OCTAVES]
            } else {
                Vec::new()
            },
        };
        let mut emitters = vec![emitter(cfg.signal, cfg.seed)];
        emitters.extend(cfg.sources.iter().map(|s| emitter(s.signal, s.seed)));
        let mut p = Self {
            built_for: (cfg.room, cfg.signal, cfg.sample_rate_hz),
            built_sources: cfg.sources.clone(),
            emitters,
            reach,
            off: 0,
            tails,
            octaves,
            acc: [Vec::new(), Vec::new()],
            tail_scratch: Default::default(),
            pending: Vec::new(),
            pending_octaves: Vec::new(),
            beyond: 0,
            signs: cfg.room.map_or_else(|| vec![[1.0; 3]], |r| r.image_signs()),
        };
        let weights = vec![1.0; cfg.sources.len()];
        // Pre-roll: the leader has been playing for a while (the history full, the tail in
        // its steady state) when the world starts — except an impulse, which plays at 0.
        if cfg.signal != Signal::Impulse {
            let roll = match &cfg.room {
                Some(r) if r.diffuse_tail => reach.max((1.5 * r.rt60_s * fs) as usize),
                _ => reach,
            };
            let mut done = 0;
            while done < roll {
                let n = CHUNK.min(roll - done);
                p.play(n, cfg.tone_hz, None, &weights);
                p.advance(n);
                done += n;
            }
        }
        p
    }

    /// Plays `n` samples of every source into its history after the past (and, in a room
    /// of materials, into its octave bands), and runs the tail over them (it hears the
    /// signals `pre` samples late; the room is linear, so one tail hears their sum, each
    /// other source at `weights` — its amplitude over the leader's), adding it to the
    /// accumulators at `gains` — the source's amplitude, the directivity's diffuse
    /// amplitude and each ear's gain, times the tail's own amplitude — or dropping it (the
    /// pre-roll).
    fn play(
        &mut self,
        n: usize,
        tone_hz: f64,
        gains: Option<(f64, f64, [f64; 2])>,
        weights: &[f64],
    ) {
        let r = self.reach;
        let off = self.off;
        for e in &mut self.emitters {
            e.fresh.resize(n, 0.0);
            e.gen.fill(tone_hz, &mut e.fresh);
            for (h, &v) in e.hist[off + r..off + r + n].iter_mut().zip(&e.fresh) {
                *h = v as f32;
            }
            if let Some(o) = &mut self.octaves {
                o.split(&e.hist, off + r, n, &mut e.bands);
            }
        }
        let banded = self.octaves.is_some();
        for (b, t) in self.tails.iter_mut().enumerate() {
            let [acc_l, acc_r] = &mut self.acc;
            let (leader, others) = self.emitters.split_at(1);
            fn heard(e: &Emitter, band: Option<usize>, off: usize) -> &[f32] {
                &band.map_or(&e.hist, |b| &e.bands[b])[off..]
            }
            let band = banded.then_some(b);
            let signal = |e| heard(e, band, off);
            let [x, l, rt] = &mut self.tail_scratch;
            x.clear();
            let at = r - t.pre;
            x.extend(signal(&leader[0])[at..at + n].iter().map(|&v| f64::from(v)));
            for (e, w) in others.iter().zip(weights) {
                for (x, &v) in x.iter_mut().zip(&signal(e)[at..at + n]) {
                    *x += w * f64::from(v);
                }
            }
            l.resize(n, 0.0);
            rt.resize(n, 0.0);
            t.tail.run_block(x, l, rt);
            if let Some((src_amp, dir, ear)) = gains {
                let (gl, gr) = (
                    src_amp * t.amp * dir * ear[0],
                    src_amp * t.amp * dir * ear[1],
                );
                for i in 0..n {
                    acc_l[i] += (gl * l[i]) as f32;
                    acc_r[i] += (gr * rt[i]) as f32;
                }
            }
        }
    }

    /// Adds every pending arrival to its ear's accumulator, in the order they were found,
    /// and clears them: with AVX-512 or AVX2 where the CPU has it (sixteen or eight lanes,
    /// not four; no fused multiply-adds, so the sums are the same bits on every CPU).
    fn mix(&mut self) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU was just checked for AVX-512F, the one feature the
                // function is compiled for; it is otherwise the safe generic code.
                unsafe { self.mix_avx512() };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU was just checked for AVX2, the one feature the function
                // is compiled for; it is otherwise the safe generic code.
                unsafe { self.mix_avx2() };
                return;
            }
        }
        self.mix_any::<false>();
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn mix_avx2(&mut self) {
        self.mix_any::<false>();
    }

    /// Sixteen lanes where the CPU has them, each sub-block's last lanes masked
    /// ([`fir4_avx512`]); the same operations in the same order per sample (Rust never
    /// fuses a multiply and an add it was not asked to), so the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn mix_avx512(&mut self) {
        self.mix_any::<true>();
    }

    /// `MASKED`: each sub-block's FIR by [`fir4_avx512`] (only from [`Self::mix_avx512`],
    /// on a CPU with AVX-512F).
    #[inline(always)]
    fn mix_any<const MASKED: bool>(&mut self) {
        for a in &self.pending {
            Self::add_arrival::<MASKED>(
                &self.emitters[a.emitter].hist[self.off..],
                self.reach,
                &mut self.acc[a.ear],
                a.delay,
                a.amp,
            );
        }
        self.pending.clear();
        for a in &self.pending_octaves {
            Self::add_arrival_octaves(
                &self.emitters[a.emitter].bands,
                self.off,
                self.reach,
                &mut self.acc[a.ear],
                a.delay,
                &a.amp,
            );
        }
        self.pending_octaves.clear();
    }

    /// Moves the piece into the past: the live history slides `n` on, and back to the
    /// buffers' start (every emitter's are as long) when the next piece would not fit.
    fn advance(&mut self, n: usize) {
        self.off += n;
        let (off, reach) = (self.off, self.reach);
        let len = self.emitters.first().map_or(0, |e| e.hist.len());
        if off + reach + CHUNK > len {
            for e in &mut self.emitters {
                e.hist.copy_within(off..off + reach, 0);
                for b in &mut e.bands {
                    b.copy_within(off..off + reach, 0);
                }
            }
            self.off = 0;
        }
    }

    /// An arrival's delay and gain slopes over a piece of `n` samples, and its sub-blocks'
    /// length: as long as keeps the held delay within [`MAX_DELAY_ERROR`].
    fn sub_blocks(n: usize, t: (f64, f64), a: (f64, f64)) -> (f64, f64, usize) {
        let slope = (t.1 - t.0) / n as f64;
        let gslope = (a.1 - a.0) / n as f64;
        let len = if slope == 0.0 {
            MAX_SUB_BLOCK
        } else {
            ((2.0 * MAX_DELAY_ERROR / slope.abs()) as usize).clamp(1, MAX_SUB_BLOCK)
        };
        (slope, gslope, len)
    }

    /// [`Propagation::add_arrival`] for the octave bands of one image: each band at its own
    /// amplitude, all read at the one delay, so that the interpolation's weights are found
    /// once for the three and each output sample is loaded and stored once.
    #[inline(always)]
    fn add_arrival_octaves(
        bands: &[Vec<f32>],
        off: usize,
        reach: usize,
        acc: &mut [f32],
        t: (f64, f64),
        a: &[(f64, f64); OCTAVES],
    ) {
        let [h0, h1, h2] = bands else {
            return;
        };
        let (h0, h1, h2) = (&h0[off..], &h1[off..], &h2[off..]);
        let n = acc.len();
        let (slope, _, len) = Self::sub_blocks(n, t, a[0]);
        let gslope = a.map(|a| (a.1 - a.0) / n as f64);
        let (nf, lenf, reachf) = (n as f64, len as f64, reach as f64);
        let mut i0 = 0;
        while i0 < n {
            let s = i0 as f64;
            let m = lenf.min(nf - s);
            let mid = s + (m - 1.0) / 2.0;
            let delay = t.0 + slope * mid;
            let at = reachf + s - delay;
            let base = at.floor();
            let mu = at - base;
            let (p, q, r) = (mu + 1.0, mu - 1.0, mu - 2.0);
            let lagrange = [
                -mu * q * r * (1.0 / 6.0),
                p * q * r * 0.5,
                -p * mu * r * 0.5,
                p * mu * q * (1.0 / 6.0),
            ];
            let c: [[f32; 4]; OCTAVES] = std::array::from_fn(|b| {
                let g = a[b].0 + gslope[b] * mid;
                lagrange.map(|w| (g * w) as f32)
            });
            let (base, m) = (base as usize, len.min(n - i0));
            let (x0, x1, x2) = (
                &h0[base - 1..base + m + 2],
                &h1[base - 1..base + m + 2],
                &h2[base - 1..base + m + 2],
            );
            let [c0, c1, c2] = c;
            for (((o, w0), w1), w2) in acc[i0..i0 + m]
                .iter_mut()
                .zip(x0.windows(4))
                .zip(x1.windows(4))
                .zip(x2.windows(4))
            {
                *o += c0[0] * w0[0]
                    + c0[1] * w0[1]
                    + c0[2] * w0[2]
                    + c0[3] * w0[3]
                    + (c1[0] * w1[0] + c1[1] * w1[1] + c1[2] * w1[2] + c1[3] * w1[3])
                    + (c2[0] * w2[0] + c2[1] * w2[1] + c2[2] * w2[2] + c2[3] * w2[3]);
            }
            i0 += m;
        }
    }

    /// Adds one arrival to `acc`: the signal read `t0` samples late at the piece's start
    /// moving linearly to `t1` at its end, scaled from `a0` to `a1`. Each sub-block holds
    /// its mid-point delay and gain, so its read is a 4-tap Lagrange FIR over contiguous
    /// samples; sub-blocks are short enough that the held delay errs by at most
    /// [`MAX_DELAY_ERROR`].
    #[inline(always)]
    fn add_arrival<const MASKED: bool>(
        hist: &[f32],
        reach: usize,
        acc: &mut [f32],
        t: (f64, f64),
        a: (f64, f64),
    ) {
        let n = acc.len();
        let (slope, gslope, len) = Self::sub_blocks(n, t, a);
        // The sub-blocks' coefficients a batch at a time, computed across sub-blocks (in
        // f64 lanes: the same arithmetic as one at a time, so the same bits), then each
        // sub-block's FIR.
        const BATCH: usize = 32;
        const INDEX: [f64; BATCH] = {
            let mut k = [0.0; BATCH];
            let mut j = 0;
            while j < BATCH {
                k[j] = j as f64;
                j += 1;
            }
            k
        };
        let (nf, lenf, reachf) = (n as f64, len as f64, reach as f64);
        let mut floors = [0.0f64; BATCH];
        let mut coef = [[0.0f32; 4]; BATCH];
        let mut i0 = 0;
        while i0 < n {
            let count = (n - i0).div_ceil(len).min(BATCH);
            let start = i0 as f64;
            for j in 0..count {
                let s = start + INDEX[j] * lenf;
                let m = lenf.min(nf - s);
                let mid = s + (m - 1.0) / 2.0;
                let delay = t.0 + slope * mid;
                let gain = a.0 + gslope * mid;
                // Output i reads position reach + i − delay = base + i + μ (positive: the
                // delay is under `reach`, so the floor is the truncation).
                let at = reachf + s - delay;
                let base = at.floor();
                let mu = at - base;
                let (p, q, r) = (mu + 1.0, mu - 1.0, mu - 2.0);
                floors[j] = base;
                coef[j] = [
                    (-gain * mu * q * r * (1.0 / 6.0)) as f32,
                    (gain * p * q * r * 0.5) as f32,
                    (-gain * p * mu * r * 0.5) as f32,
                    (gain * p * mu * q * (1.0 / 6.0)) as f32,
                ];
            }
            for (c, &base) in coef[..count].iter().zip(&floors) {
                let (base, m) = (base as usize, len.min(n - i0));
                let x = &hist[base - 1..base + m + 2];
                let out = &mut acc[i0..i0 + m];
                #[cfg(target_arch = "x86_64")]
                if MASKED {
                    // SAFETY: `MASKED` is only set by `mix_avx512`, which runs only on a
                    // CPU that was checked for AVX-512F; `x` is 3 longer than `out`.
                    unsafe { fir4_avx512(out, x, c) };
                    i0 += m;
                    continue;
                }
                for (o, w) in out.iter_mut().zip(x.windows(4)) {
                    *o += c[0] * w[0] + c[1] * w[1] + c[2] * w[2] + c[3] * w[3];
                }
                i0 += m;
            }
        }
    }
}

/// `out[i] += c[0]·x[i] + c[1]·x[i+1] + c[2]·x[i+2] + c[3]·x[i+3]`, sixteen samples at a
/// time and the last of a sub-block under a mask. A sub-block is 30–256 samples long (the
/// delay's drift sets it), so a plain loop, unrolled to 64, spent most of its time in its
/// 8-lane and scalar remainders. Each lane's sum is the plain loop's expression, multiply
/// by multiply and add by add in the same order, so the same bits.
///
/// # Safety
/// The CPU must have AVX-512F, and `x` must be at least 3 longer than `out`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn fir4_avx512(out: &mut [f32], x: &[f32], c: &[f32; 4]) {
    use std::arch::x86_64::{
        _mm512_add_ps, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_mul_ps, _mm512_set1_ps,
    };
    assert!(x.len() >= out.len() + 3, "the FIR reads 3 past each output");
    let m = out.len();
    let [c0, c1, c2, c3] = c.map(|v| _mm512_set1_ps(v));
    let (xp, op) = (x.as_ptr(), out.as_mut_ptr());
    let mut k = 0;
    while k < m {
        let lanes = (m - k).min(16);
        let mask = (u32::MAX >> (32 - lanes)) as u16;
        // SAFETY: the unmasked lanes read x[k..k + lanes + 3] and out[k..k + lanes], within
        // both slices (lanes ≤ m − k, x.len() ≥ m + 3); masked lanes are neither read nor
        // written, and cannot fault.
        unsafe {
            let w0 = _mm512_maskz_loadu_ps(mask, xp.add(k));
            let w1 = _mm512_maskz_loadu_ps(mask, xp.add(k + 1));
            let w2 = _mm512_maskz_loadu_ps(mask, xp.add(k + 2));
            let w3 = _mm512_maskz_loadu_ps(mask, xp.add(k + 3));
            let o = _mm512_maskz_loadu_ps(mask, op.add(k));
            let sum = _mm512_add_ps(
                _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(c0, w0), _mm512_mul_ps(c1, w1)),
                    _mm512_mul_ps(c2, w2),
                ),
                _mm512_mul_ps(c3, w3),
            );
            _mm512_mask_storeu_ps(op.add(k), mask, _mm512_add_ps(o, sum));
        }
        k += 16;
    }
}

/// The ego-noise's generators: one common to both ears, one each ear's own.
struct EgoState {
    built_for: EgoNoise,
    common: SignalGen,
    own: [SignalGen; 2],
    /// The amplitude at the end of the last span (each span ramps from it).
    amp: f64,
    /// Scratch: the common part and each ear's own, for one span.
    pieces: [Vec<f64>; 3],
}

impl EgoState {
    fn new(ego: EgoNoise, sample_rate_hz: u32) -> Self {
        let gen = |k: u64| SignalGen::new(ego.signal, sample_rate_hz, ego.seed.wrapping_add(k));
        Self {
            built_for: ego,
            common: gen(0),
            own: [gen(1), gen(2)],
            amp: 0.0,
            pieces: Default::default(),
        }
    }

    /// The wheels' mean speed as the follower moves from `a` to `b` over `span_s`, m/s.
    fn wheel_speed(ego: &EgoNoise, a: &Pose2, b: &Pose2, span_s: f64) -> f64 {
        if let Some(v) = ego.at_speed_m_s {
            return v;
        }
        let v = (b.x_m - a.x_m).hypot(b.y_m - a.y_m) / span_s;
        let w = earshot_base::state::wrap_pi(b.yaw_rad - a.yaw_rad) / span_s;
        let half = w * ego.track_m / 2.0;
        // Both wheels' magnitudes: a turn in place turns them at ±ω·track/2.
        0.5 * ((v - half).abs() + (v + half).abs())
    }

    /// Adds `frames` of the ego-noise to `block` for a follower moving `a` → `b`.
    fn add(&mut self, fs: f64, a: &Pose2, b: &Pose2, frames: usize, block: &mut [f32]) {
        let ego = self.built_for;
        let speed = Self::wheel_speed(&ego, a, b, frames as f64 / fs);
        let full = 10f64.powf(ego.level_db / 20.0);
        let to = full * (speed / ego.full_speed_m_s.max(1e-9)).min(2.0);
        let from = self.amp;
        let (c, o) = ((1.0 - EGO_OWN_SHARE).sqrt(), EGO_OWN_SHARE.sqrt());
        let [common, own_l, own_r] = &mut self.pieces;
        for (buf, gen) in [&mut *common, &mut *own_l, &mut *own_r]
            .into_iter()
            .zip(std::iter::once(&mut self.common).chain(self.own.iter_mut()))
        {
            buf.resize(frames, 0.0);
            gen.fill(0.0, buf);
        }
        for (i, frame) in block.chunks_exact_mut(2).enumerate() {
            let amp = from + (to - from) * (i + 1) as f64 / frames as f64;
            let m = c * common[i];
            frame[0] += (amp * (m + o * own_l[i])) as f32;
            frame[1] += (amp * (m + o * own_r[i])) as f32;
        }
        self.amp = to;
    }
}

/// Synthesizes what the two ears hear.
pub struct Acoustics {
    cfg: AcousticConfig,
    prop: Option<Propagation>,
    ego: Option<EgoState>,
    rng: ChaCha8Rng,
    /// Seconds of audio synthesized so far (the synthesis clock).
    t: f64,
    frames: u64,
    clipped: u64,
}

/// The two ear positions (left, right) and the follower's heading.
fn ears(pose: &Pose2, spacing: f64) -> ((f64, f64), (f64, f64)) {
    let (s, c) = pose.yaw_rad.sin_cos();
    let h = spacing / 2.0;
    // The left ear is at +y in the robot frame (REP-103).
    (
        (pose.x_m - h * s, pose.y_m + h * c),
        (pose.x_m + h * s, pose.y_m - h * c),
    )
}

impl Acoustics {
    /// A synthesizer at time 0.
    pub fn new(cfg: AcousticConfig) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            prop: None,
            ego: None,
            cfg,
            t: 0.0,
            frames: 0,
            clipped: 0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &AcousticConfig {
        &self.cfg
    }

    /// Mutable settings: scenarios change gains, tone or level mid-run.
    pub fn config_mut(&mut self) -> &mut AcousticConfig {
        &mut self.cfg
    }

    /// Seconds synthesized so far.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// Samples clipped at ±1 so far (each channel counted).
    pub fn clipped(&self) -> u64 {
        self.clipped
    }

    /// Arrival-samples dropped because their delay exceeded the ring (a leader farther
    /// than the room's reach); zero in any configured room.
    pub fn beyond_reach(&self) -> u64 {
        self.prop.as_ref().map_or(0, |p| p.beyond)
    }

    /// Ear `ear`'s gain (0 left, 1 right), linear amplitude.
    fn ear_gain(&self, ear: usize) -> f64 {
        10f64.powf(
            if ear == 0 {
                self.cfg.ear_gain_db.0
            } else {
                self.cfg.ear_gain_db.1
            } / 20.0,
        )
    }

    /// The leader's image sources for the leader at `src` (x, y): every image the room has,
    /// or in the open the leader itself at the ears' height (z 0).
    fn images_of(&self, src: (f64, f64), images: &mut Vec<Image>) {
        match &self.cfg.room {
            Some(room) => room.images([src.0, src.1, room.height_m], images),
            None => {
                images.clear();
                images.push(([src.0, src.1, 0.0], 0, 1.0));
            }
        }
    }

    /// Each arrival of `images` at one ear of the follower at `pose`: (distance m,
    /// amplitude per unit source amplitude at 1 m), in the images' order. A speaker's
    /// `emit` is its axis (cos, sin, in the plane) and each image's mirror signs, so that each
    /// arrival leaves the real source in its own direction (the image's ray, mirrored back);
    /// None for an omni source.
    fn arrivals(
        &self,
        ear: usize,
        pose: &Pose2,
        images: &[Image],
        emit: Option<Emit<'_>>,
        out: &mut Vec<(f64, f64)>,
    ) {
        out.clear();
        let (l, r) = ears(pose, self.cfg.ear_spacing_m);
        let pos = if ear == 0 { l } else { r };
        let h = self.cfg.room.map_or(0.0, |r| r.height_m);
        let aim = match self.cfg.directivity {
            Directivity::Omni => None,
            Directivity::Cardioid { aim_deg } => {
                let a = pose.yaw_rad + if ear == 0 { aim_deg } else { -aim_deg }.to_radians();
                Some(a.sin_cos())
            }
        };
        let ear_gain = self.ear_gain(ear);
        for (i, (img, _, refl)) in images.iter().enumerate() {
            let d = [img[0] - pos.0, img[1] - pos.1, img[2] - h];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let g = match aim {
                None => 1.0,
                // The cardioid at this arrival's own direction: cos θ = u·axis.
                Some((s, c)) => 0.5 * (1.0 + (d[0] * c + d[1] * s) / dist.max(1e-12)),
            };
            // The ray leaves the source toward the ear: −d, mirrored back on each axis the
            // image is mirrored in.
            let e = match emit {
                None => 1.0,
                Some(((c, s), signs)) => {
                    let sg = signs.get(i).copied().unwrap_or([1.0; 3]);
                    speaker_gain(-(sg[0] * d[0] * c + sg[1] * d[1] * s) / dist.max(1e-12))
                }
            };
            let amp = refl * g * e * ear_gain / dist.max(MIN_RANGE_M);
            out.push((dist, amp));
        }
    }

    /// The ring path over one piece (≤ [`CHUNK`] frames) into `block` (zeroed); the piece
    /// spans `times` (s since the start), where the other sources stand on their paths.
    #[allow(clippy::too_many_arguments)]
    fn propagate(
        &mut self,
        leader0: Pose2,
        leader1: Pose2,
        follower0: Pose2,
        follower1: Pose2,
        robots: &[(Pose2, Pose2)],
        times: (f64, f64),
        frames: usize,
        block: &mut [f32],
    ) {
        let built_for = (self.cfg.room, self.cfg.signal, self.cfg.sample_rate_hz);
        let stale = self
            .prop
            .as_ref()
            .is_none_or(|p| p.built_for != built_for || p.built_sources != self.cfg.sources);
        if stale {
            self.prop = Some(Propagation::new(&self.cfg));
        }
        let mut p = self.prop.take().expect("built above");
        let fs = f64::from(self.cfg.sample_rate_hz);
        let c = self.cfg.speed_of_sound_m_s;
        let src_amp = 10f64.powf(self.cfg.source_level_db / 20.0);
        // Each source's amplitude at 1 m: the leader's, then the others'.
        let mut amps = vec![src_amp];
        amps.extend(
            self.cfg
                .sources
                .iter()
                .map(|s| 10f64.powf(s.level_db / 20.0)),
        );
        // A robot's speaker feeds the tail with its cardioid's mean power over the sphere.
        let weights: Vec<f64> = amps[1..]
            .iter()
            .zip(&self.cfg.sources)
            .map(|(a, s)| {
                let spread = match s.carried_by {
                    // Not placed: not in the room's field either.
                    Some(j) if !robots.get(j).is_some_and(|(r, _)| r.x_m.is_finite()) => 0.0,
                    Some(_) => (1.0f64 / 3.0).sqrt(),
                    None => 1.0,
                };
                a / src_amp * spread
            })
            .collect();
        for acc in &mut p.acc {
            acc.clear();
            acc.resize(frames, 0.0);
        }
        // Play this piece into the history (and through the tail, which every arrival
        // direction shares: the directivity's mean power over the sphere, 1/3 for a
        // cardioid, and the ear's gain apply).
        let dir = self.cfg.directivity.diffuse_power();
        let ear_gains = [self.ear_gain(0), self.ear_gain(1)];
        p.play(
            frames,
            self.cfg.tone_hz,
            Some((src_amp, dir.sqrt(), ear_gains)),
            &weights,
        );
        // The images move with their source only: found once per end, heard by both ears.
        let limit = (p.reach - 4) as f64;
        for (k, (e, amp)) in p.emitters.iter_mut().zip(&amps).enumerate() {
            // Where it stands at the piece's ends, and a speaker's axis there.
            let (a, b, aims) = match k {
                0 => ((leader0.x_m, leader0.y_m), (leader1.x_m, leader1.y_m), None),
                _ => {
                    let s = &self.cfg.sources[k - 1];
                    match s.carried_by {
                        None => (s.position(times.0), s.position(times.1), None),
                        Some(j) => {
                            // A robot the world did not place (absent, or at a
                            // non-finite pose: a peer not heard from) plays nothing.
                            let Some((r0, r1)) = robots
                                .get(j)
                                .filter(|(a, b)| a.x_m.is_finite() && b.x_m.is_finite())
                            else {
                                continue;
                            };
                            let ((a, aim0), (b, aim1)) = (speaker_of(r0), speaker_of(r1));
                            (a, b, Some((aim0, aim1)))
                        }
                    }
                }
            };
            self.images_of(a, &mut e.images.0);
            self.images_of(b, &mut e.images.1);
            let octaves = p.octaves.as_ref();
            if octaves.is_some() {
                // Each band's reflections are applied per arrival below.
                for img in e.images.0.iter_mut().chain(e.images.1.iter_mut()) {
                    img.2 = 1.0;
                }
            }
            let signs = &p.signs[..];
            for ear in 0..2 {
                let emit =
                    |end: usize| aims.map(|(a0, a1)| (if end == 0 { a0 } else { a1 }, signs));
                self.arrivals(ear, &follower0, &e.images.0, emit(0), &mut e.arrivals[ear]);
                self.arrivals(ear, &follower1, &e.images.1, emit(1), &mut e.ends[ear]);
                for (i, (&(d0, a0), &(d1, a1))) in
                    e.arrivals[ear].iter().zip(&e.ends[ear]).enumerate()
                {
                    // A source nearer an ear than MIN_RANGE_M is heard from there, in time
                    // as in level (the robots pass through each other in the world): a
                    // delay under the FIR's two samples of look-ahead would read past the
                    // history.
                    let (t0, t1) = (d0.max(MIN_RANGE_M) / c * fs, d1.max(MIN_RANGE_M) / c * fs);
                    let late = if octaves.is_some() {
                        SPLIT_DELAY as f64
                    } else {
                        0.0
                    };
                    if t0.max(t1) + late > limit {
                        p.beyond += frames as u64;
                        continue;
                    }
                    match octaves {
                        // The direct sound reflects off nothing: the whole signal, as late
                        // as the bands are.
                        Some(_) if e.images.0[i].1 == 0 => p.pending.push(Pending {
                            emitter: k,
                            ear,
                            delay: (t0 + late, t1 + late),
                            amp: (a0 * amp, a1 * amp),
                        }),
                        Some(o) => p.pending_octaves.push(PendingOctaves {
                            emitter: k,
                            ear,
                            delay: (t0, t1),
                            amp: o.refl[i].map(|r| (a0 * amp * r, a1 * amp * r)),
                        }),
                        None => p.pending.push(Pending {
                            emitter: k,
                            ear,
                            delay: (t0, t1),
                            amp: (a0 * amp, a1 * amp),
                        }),
                    }
                }
            }
        }
        p.mix();
        for (i, frame) in block.chunks_exact_mut(2).enumerate() {
            frame[0] += p.acc[0][i];
            frame[1] += p.acc[1][i];
        }
        p.advance(frames);
        self.prop = Some(p);
    }

    fn gain(&self, ear: usize, pose: &Pose2, pos: (f64, f64), src: (f64, f64)) -> f64 {
        match self.cfg.directivity {
            Directivity::Omni => 1.0,
            Directivity::Cardioid { aim_deg } => {
                let bearing = (src.1 - pos.1).atan2(src.0 - pos.0) - pose.yaw_rad;
                let aim = if ear == 0 { aim_deg } else { -aim_deg }.to_radians();
                0.5 * (1.0 + (bearing - aim).cos())
            }
        }
    }

    /// Amplitude (peak) and distance of a source at an ear, for a follower pose.
    fn at_ear(&self, ear: usize, pose: &Pose2, src: &Source) -> (f64, f64) {
        let (l, r) = ears(pose, self.cfg.ear_spacing_m);
        let pos = if ear == 0 { l } else { r };
        let d = ((src.x - pos.0).powi(2) + (src.y - pos.1).powi(2))
            .sqrt()
            .max(MIN_RANGE_M);
        let ms = 10f64.powf(src.level_db / 10.0) / (d * d);
        let g = self.gain(ear, pose, pos, (src.x, src.y));
        ((2.0 * ms).sqrt() * g * self.ear_gain(ear), d)
    }

    /// Appends `frames` stereo frames (L, R) to `out`, for the span that starts now: the
    /// leader and follower move linearly from the `*_0` poses to the `*_1` poses over it.
    pub fn synthesize(
        &mut self,
        leader0: Pose2,
        leader1: Pose2,
        follower0: Pose2,
        follower1: Pose2,
        frames: usize,
        out: &mut Vec<f32>,
    ) {
        self.synthesize_among(leader0, leader1, follower0, follower1, &[], frames, out);
    }

    /// The steady tones added as phasors, each at a span's start and end: the leader's
    /// (when the phasor path synthesizes it, from `leader0` to `leader1`) and the
    /// distractor's.
    fn tones(&self, leader0: Pose2, leader1: Pose2, phasor: bool) -> Vec<(Source, Source)> {
        let leader = |p: Pose2| Source {
            x: p.x_m,
            y: p.y_m,
            hz: self.cfg.tone_hz,
            level_db: self.cfg.source_level_db,
        };
        let mut sources = Vec::new();
        if phasor {
            sources.push((leader(leader0), leader(leader1)));
        }
        if let Some(d) = self.cfg.distractor {
            let s = || Source {
                x: d.x_m,
                y: d.y_m,
                hz: d.tone_hz,
                level_db: d.level_db,
            };
            sources.push((s(), s()));
        }
        sources
    }

    /// [`Acoustics::synthesize`] among a convoy's robots: `robots` holds each robot's pose at
    /// the span's start and end, for the sources they carry (`WorldSource::carried_by`).
    #[allow(clippy::too_many_arguments)]
    pub fn synthesize_among(
        &mut self,
        leader0: Pose2,
        leader1: Pose2,
        follower0: Pose2,
        follower1: Pose2,
        robots: &[(Pose2, Pose2)],
        frames: usize,
        out: &mut Vec<f32>,
    ) {
        if frames == 0 {
            return;
        }
        let fs = f64::from(self.cfg.sample_rate_hz);
        let dt = 1.0 / fs;
        let span = frames as f64 * dt;
        let t0 = self.t;
        let phasor = self.cfg.is_phasor();
        let sources = self.tones(leader0, leader1, phasor);
        let start = out.len();
        out.resize(start + 2 * frames, 0.0);
        let block = &mut out[start..];
        if !phasor {
            // The ring path, piece by piece, the poses interpolated to each piece's ends.
            let lerp = |a: Pose2, b: Pose2, k: f64| Pose2 {
                x_m: a.x_m + (b.x_m - a.x_m) * k,
                y_m: a.y_m + (b.y_m - a.y_m) * k,
                yaw_rad: a.yaw_rad + (b.yaw_rad - a.yaw_rad) * k,
            };
            let total = frames as f64;
            let mut done = 0;
            let mut at = Vec::with_capacity(robots.len());
            for piece in block.chunks_mut(2 * CHUNK) {
                let n = piece.len() / 2;
                let (ka, kb) = (done as f64 / total, (done + n) as f64 / total);
                at.clear();
                at.extend(
                    robots
                        .iter()
                        .map(|&(a, b)| (lerp(a, b, ka), lerp(a, b, kb))),
                );
                self.propagate(
                    lerp(leader0, leader1, ka),
                    lerp(leader0, leader1, kb),
                    lerp(follower0, follower1, ka),
                    lerp(follower0, follower1, kb),
                    &at,
                    (t0 + span * ka, t0 + span * kb),
                    n,
                    piece,
                );
                done += n;
            }
        }
        let c = self.cfg.speed_of_sound_m_s;
        let mut chains = Vec::with_capacity(2 * sources.len());
        for ear in 0..2 {
            for (s0, s1) in &sources {
                let (a0, d0) = self.at_ear(ear, &follower0, s0);
                let (a1, d1) = self.at_ear(ear, &follower1, s1);
                // Phase at the ear: 2πf(t − d(t)/c), with d linear over the span, so the
                // phase advances by a constant step per sample: a rotating phasor.
                let w = std::f64::consts::TAU * s0.hz;
                let phase0 = w * (t0 - d0 / c);
                let phase1 = w * (t0 + span - d1 / c);
                let step = (phase1 - phase0) / frames as f64;
                let (im, re) = phase0.rem_euclid(std::f64::consts::TAU).sin_cos();
                let (ds, dc) = step.sin_cos();
                let da = (a1 - a0) / frames as f64;
                chains.push(Phasor {
                    ear,
                    re,
                    im,
                    dc,
                    ds,
                    a: a0,
                    da,
                });
            }
        }
        // Two chains at a time: each sample's rotation waits on the last, so two independent
        // chains in one loop take the time of one. Every ear sample still adds its sources'
        // terms in the same order (the chains run ear by ear, source by source).
        // (Copied out, so that the states stay in registers.)
        for pair in chains.chunks_exact(2) {
            let (mut p, mut q) = (pair[0], pair[1]);
            for frame in block.chunks_exact_mut(2) {
                frame[p.ear] += p.next();
                frame[q.ear] += q.next();
            }
        }
        if let Some(&(mut p)) = chains.chunks_exact(2).remainder().first() {
            for frame in block.chunks_exact_mut(2) {
                frame[p.ear] += p.next();
            }
        }
        match self.cfg.ego_noise {
            Some(ego) => {
                if self.ego.as_ref().map(|e| e.built_for) != Some(ego) {
                    self.ego = Some(EgoState::new(ego, self.cfg.sample_rate_hz));
                }
                if let Some(e) = &mut self.ego {
                    e.add(fs, &follower0, &follower1, frames, block);
                }
            }
            None => self.ego = None,
        }
        let sigma = 10f64.powf(self.cfg.noise_db / 20.0);
        for x in block.iter_mut() {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            let v = f64::from(*x) + sigma * n;
            if v.abs() > 1.0 {
                self.clipped += 1;
            }
            *x = v.clamp(-1.0, 1.0) as f32;
        }
        self.frames += frames as u64;
        self.t = self.frames as f64 * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use earshot_ears::{power_db, BandConfig, BandMeter};

    fn level(cfg: AcousticConfig, leader: Pose2, follower: Pose2) -> (f64, f64) {
        let rate = cfg.sample_rate_hz;
        let mut a = Acoustics::new(cfg);
        let mut pcm = Vec::new();
        a.synthesize(leader, leader, follower, follower, rate as usize, &mut pcm);
        let mut m = BandMeter::new(BandConfig {
            band_low_hz: 1800.0,
            band_high_hz: 2200.0,
            ..BandConfig::around(rate, 2000.0)
        })
        .unwrap();
        let mut frames = Vec::new();
        m.process(&pcm, &mut frames);
        let n = frames.len() as f64;
        (
            power_db(frames.iter().map(|f| f.left).sum::<f64>() / n),
            power_db(frames.iter().map(|f| f.right).sum::<f64>() / n),
        )
    }

    fn at(x: f64, y: f64, yaw_deg: f64) -> Pose2 {
        Pose2 {
            x_m: x,
            y_m: y,
            yaw_rad: yaw_deg.to_radians(),
        }
    }

    fn quiet_omni() -> AcousticConfig {
        AcousticConfig {
            directivity: Directivity::Omni,
            noise_db: -120.0,
            ..AcousticConfig::default()
        }
    }

    /// The open world's tones, two phasor chains at a time, are the bits of one chain at a
    /// time (each ear, each source, the whole block), as first written: with one source
    /// (the pair spans both ears) and with a distractor (each pair one ear's two sources).
    #[test]
    fn paired_phasors_are_one_chain_at_a_time() {
        let silent = AcousticConfig {
            noise_db: f64::NEG_INFINITY,
            ..AcousticConfig::default()
        };
        let distracted = AcousticConfig {
            distractor: Some(Distractor {
                x_m: 2.0,
                y_m: -1.0,
                tone_hz: 1700.0,
                level_db: -30.0,
            }),
            ..silent.clone()
        };
        for cfg in [silent, distracted] {
            let mut ac = Acoustics::new(cfg.clone());
            assert!(ac.cfg.is_phasor());
            let (l0, l1) = (at(2.0, 0.5, 0.0), at(2.1, 0.52, 3.0));
            let (f0, f1) = (at(0.0, 0.0, 10.0), at(0.02, 0.001, 11.0));
            let frames = 4801;
            let mut out = Vec::new();
            ac.synthesize_among(l0, l1, f0, f1, &[], frames, &mut out);
            let reference = Acoustics::new(cfg.clone());
            let sources = reference.tones(l0, l1, true);
            let (c, span) = (
                cfg.speed_of_sound_m_s,
                frames as f64 / f64::from(cfg.sample_rate_hz),
            );
            let mut want = vec![0.0f32; 2 * frames];
            for ear in 0..2 {
                for (s0, s1) in &sources {
                    let (a0, d0) = reference.at_ear(ear, &f0, s0);
                    let (a1, d1) = reference.at_ear(ear, &f1, s1);
                    let w = std::f64::consts::TAU * s0.hz;
                    let phase0 = w * (0.0 - d0 / c);
                    let phase1 = w * (span - d1 / c);
                    let step = (phase1 - phase0) / frames as f64;
                    let (mut im, mut re) = phase0.rem_euclid(std::f64::consts::TAU).sin_cos();
                    let (ds, dc) = step.sin_cos();
                    let da = (a1 - a0) / frames as f64;
                    let mut a = a0;
                    for frame in want.chunks_exact_mut(2) {
                        frame[ear] += (a * im) as f32;
                        let nre = re * dc - im * ds;
                        im = re * ds + im * dc;
                        re = nre;
                        a += da;
                    }
                }
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert!(want.iter().any(|&x| x.abs() > 1e-4), "a tone is heard");
            assert_eq!(bits(&out), bits(&want));
        }
    }

    /// The arrival mixer as it was first written: one sub-block at a time, its
    /// coefficients computed alone. The batched mixer must give its bits.
    fn add_arrival_reference(
        hist: &[f32],
        reach: usize,
        acc: &mut [f32],
        t: (f64, f64),
        a: (f64, f64),
    ) {
        let n = acc.len();
        let (slope, gslope, len) = Propagation::sub_blocks(n, t, a);
        let mut i0 = 0;
        while i0 < n {
            let m = len.min(n - i0);
            let mid = i0 as f64 + (m as f64 - 1.0) / 2.0;
            let delay = t.0 + slope * mid;
            let gain = a.0 + gslope * mid;
            let at = reach as f64 + i0 as f64 - delay;
            let base = at as usize;
            let mu = at - base as f64;
            let (p, q, r) = (mu + 1.0, mu - 1.0, mu - 2.0);
            let c = [
                (-gain * mu * q * r * (1.0 / 6.0)) as f32,
                (gain * p * q * r * 0.5) as f32,
                (-gain * p * mu * r * 0.5) as f32,
                (gain * p * mu * q * (1.0 / 6.0)) as f32,
            ];
            for i in 0..m {
                let x = &hist[base + i - 1..base + i + 3];
                acc[i0 + i] += c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
            }
            i0 += m;
        }
    }

    /// The history slides over many pieces and back: after every piece its live window is
    /// the last `reach` samples played and the piece, whatever the pieces' lengths.
    #[test]
    fn the_sliding_history_holds_the_last_samples_played() {
        let mut p = Propagation::new(&AcousticConfig {
            signal: Signal::Noise {
                low_hz: 500.0,
                high_hz: 4000.0,
            },
            ..AcousticConfig::default()
        });
        let reach = p.reach;
        let mut played: Vec<f32> = Vec::new();
        let mut wrapped = 0;
        for (i, n) in [4800usize, 17, 4800, 1, 960, 4800]
            .iter()
            .cycle()
            .take(60)
            .enumerate()
        {
            p.play(*n, 0.0, None, &[]);
            played.extend(p.emitters[0].fresh.iter().map(|&v| v as f32));
            if played.len() >= reach + n {
                let want = &played[played.len() - reach - n..];
                let got = &p.emitters[0].hist[p.off..p.off + reach + n];
                assert_eq!(got, want, "piece {i}");
            }
            let before = p.off;
            p.advance(*n);
            wrapped += usize::from(p.off < before);
        }
        assert!(
            wrapped >= 3,
            "the history went back to its start {wrapped} times"
        );
    }

    /// Still, gliding slowly and fast (sub-blocks of 256 down to 1 sample, whole lanes and
    /// not), short and long pieces: the batched mixer, generic, with AVX2 and with AVX-512's
    /// masked FIR, is the reference bit for bit.
    #[test]
    fn the_arrival_mixer_is_the_one_sub_block_at_a_time_reference() {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let reach = 3000;
        let hist: Vec<f32> = (0..reach + CHUNK)
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        for n in [1usize, 17, 31, 480, 4800] {
            for (d0, dd) in [
                (700.3, 0.0),
                (12.5, 0.9),
                (2500.0, -4.0),
                (40.0, 300.0),
                (333.3, 7.7),
            ] {
                let (t, a) = ((d0, d0 + dd), (0.3, 0.3 + dd * 1e-3));
                let mut want = vec![0.25f32; n];
                add_arrival_reference(&hist, reach, &mut want, t, a);
                add_arrival_reference(&hist, reach, &mut want, t, a);
                let mut p = Propagation::new(&AcousticConfig::default());
                p.reach = reach;
                p.off = 0;
                p.emitters[0].hist = hist.clone();
                // Every path this CPU can run: the generic code, AVX2, AVX-512's masked
                // FIR, and whichever `mix` picks.
                for path in crate::kernel_paths() {
                    p.acc = [vec![0.25; n], vec![0.0; n]];
                    for _ in 0..2 {
                        p.pending.push(Pending {
                            emitter: 0,
                            ear: 0,
                            delay: t,
                            amp: a,
                        });
                    }
                    match path {
                        "generic" => p.mix_any::<false>(),
                        // SAFETY: each feature was checked just above.
                        #[cfg(target_arch = "x86_64")]
                        "avx2" => unsafe { p.mix_avx2() },
                        #[cfg(target_arch = "x86_64")]
                        "avx512" => unsafe { p.mix_avx512() },
                        _ => p.mix(),
                    }
                    let same = p.acc[0]
                        .iter()
                        .zip(&want)
                        .all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(same, "n {n}, delay {t:?}, path {path}");
                    assert!(p.pending.is_empty());
                }
            }
        }
    }

    #[test]
    fn six_db_less_per_doubling_of_distance() {
        let leader = at(0.0, 0.0, 0.0);
        // Facing the leader, both ears at the same distance.
        let near = level(quiet_omni(), leader, at(-2.0, 0.0, 0.0));
        let far = level(quiet_omni(), leader, at(-4.0, 0.0, 0.0));
        let drop = near.0 - far.0;
        assert!((drop - 6.02).abs() < 0.1, "{drop} dB");
        // And the absolute level follows the source level: −20 dB at 1 m → at r ≈ 2.006 m.
        let r = (4.0f64 + 0.15 * 0.15).sqrt();
        assert!(
            (near.0 - (-20.0 - 20.0 * r.log10())).abs() < 0.15,
            "{}",
            near.0
        );
    }

    #[test]
    fn the_ear_on_the_leaders_side_is_louder() {
        for dir in [Directivity::Omni, Directivity::Cardioid { aim_deg: 60.0 }] {
            let cfg = AcousticConfig {
                directivity: dir,
                noise_db: -120.0,
                ..AcousticConfig::default()
            };
            // Leader 2 m ahead and 1 m to the left of a follower heading +x.
            let (l, r) = level(cfg.clone(), at(2.0, 1.0, 0.0), at(0.0, 0.0, 0.0));
            assert!(l > r + 0.5, "{dir:?}: L {l} R {r}");
            let (l, r) = level(cfg, at(2.0, -1.0, 0.0), at(0.0, 0.0, 0.0));
            assert!(r > l + 0.5, "{dir:?}: L {l} R {r}");
        }
    }

    #[test]
    fn ear_gain_is_applied_in_db() {
        let mut cfg = quiet_omni();
        cfg.ear_gain_db = (-4.5, 0.0);
        let (l, r) = level(cfg, at(3.0, 0.0, 0.0), at(0.0, 0.0, 0.0));
        assert!((r - l - 4.5).abs() < 0.05, "{}", r - l);
    }

    #[test]
    fn same_seed_same_samples_other_seed_other_noise() {
        let make = |seed| {
            let mut a = Acoustics::new(AcousticConfig {
                seed,
                ..AcousticConfig::default()
            });
            let mut v = Vec::new();
            a.synthesize(
                at(2.0, 0.0, 0.0),
                at(2.1, 0.0, 0.0),
                Pose2::default(),
                Pose2::default(),
                4800,
                &mut v,
            );
            a.synthesize(
                at(2.1, 0.0, 0.0),
                at(2.2, 0.0, 0.0),
                Pose2::default(),
                Pose2::default(),
                4800,
                &mut v,
            );
            v
        };
        assert_eq!(make(5), make(5));
        assert_ne!(make(5), make(6));
    }

    #[test]
    fn chunking_does_not_change_the_tone() {
        // One 0.2 s span versus two 0.1 s spans of a still scene: same phase continuity.
        let cfg = quiet_omni();
        let leader = at(2.0, 0.0, 0.0);
        let f = Pose2::default();
        let mut one = Vec::new();
        Acoustics::new(cfg.clone()).synthesize(leader, leader, f, f, 9600, &mut one);
        let mut two = Vec::new();
        let mut a = Acoustics::new(cfg);
        a.synthesize(leader, leader, f, f, 4800, &mut two);
        a.synthesize(leader, leader, f, f, 4800, &mut two);
        let worst = one
            .iter()
            .zip(&two)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{worst}");
    }

    #[test]
    fn noise_level_matches_its_setting() {
        let mut a = Acoustics::new(AcousticConfig {
            source_level_db: -200.0,
            noise_db: -30.0,
            ..AcousticConfig::default()
        });
        let mut v = Vec::new();
        a.synthesize(
            Pose2::default(),
            Pose2::default(),
            Pose2::default(),
            Pose2::default(),
            48_000,
            &mut v,
        );
        let ms = v.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>() / v.len() as f64;
        assert!((power_db(ms) + 30.0).abs() < 0.1, "{}", power_db(ms));
    }

    fn room_tone(room: RoomConfig, directivity: Directivity) -> AcousticConfig {
        AcousticConfig {
            directivity,
            noise_db: -120.0,
            room: Some(room),
            ..AcousticConfig::default()
        }
    }

    fn lab() -> RoomConfig {
        RoomConfig::preset("lab").unwrap().unwrap()
    }

    /// The steady tone's power at each ear as a sum over image sources, enumerated the way
    /// Allen & Berkley write it (mirror bits u, v, w and lattice n, l, m), not the way the
    /// room does.
    fn brute_force_db(cfg: &AcousticConfig, leader: (f64, f64), f: Pose2) -> (f64, f64) {
        brute_force_speaker_db(cfg, leader, cfg.source_level_db, None, f)
    }

    /// [`brute_force_db`] for a source at `src` of `level_db` at 1 m that radiates as a
    /// cardioid along `axis` (cos, sin) when given: each image's axis is the source's,
    /// mirrored by its mirror bits (the room's images are found the other way round, by
    /// mirroring each ray back).
    fn brute_force_speaker_db(
        cfg: &AcousticConfig,
        leader: (f64, f64),
        level_db: f64,
        axis: Option<(f64, f64)>,
        f: Pose2,
    ) -> (f64, f64) {
        let room = cfg.room.unwrap();
        let (lx, ly, lz) = room.size_m;
        let (ox, oy) = room.origin_m;
        let src = [leader.0 - ox, leader.1 - oy, room.height_m];
        let beta = (1.0 - room.absorption()).sqrt();
        let k = std::f64::consts::TAU * cfg.tone_hz / cfg.speed_of_sound_m_s;
        let n = room.image_order as i64;
        let amp0 = (2.0 * 10f64.powf(level_db / 10.0)).sqrt();
        let mut out = [0.0; 2];
        for (ear, aim_sign) in [(0, 1.0), (1, -1.0)] {
            let side = if ear == 0 { 1.0 } else { -1.0 };
            let h = cfg.ear_spacing_m / 2.0;
            let e = [
                f.x_m - ox - side * h * f.yaw_rad.sin(),
                f.y_m - oy + side * h * f.yaw_rad.cos(),
                room.height_m,
            ];
            let (mut re, mut im) = (0.0, 0.0);
            for u in 0..2i64 {
                for v in 0..2i64 {
                    for w in 0..2i64 {
                        for a in -n - 1..=n + 1 {
                            for b in -n - 1..=n + 1 {
                                for c in -n - 1..=n + 1 {
                                    let refl = (a - u).abs()
                                        + a.abs()
                                        + (b - v).abs()
                                        + b.abs()
                                        + (c - w).abs()
                                        + c.abs();
                                    if refl > n {
                                        continue;
                                    }
                                    let p = [
                                        (1 - 2 * u) as f64 * src[0] + 2.0 * a as f64 * lx,
                                        (1 - 2 * v) as f64 * src[1] + 2.0 * b as f64 * ly,
                                        (1 - 2 * w) as f64 * src[2] + 2.0 * c as f64 * lz,
                                    ];
                                    let d = [p[0] - e[0], p[1] - e[1], p[2] - e[2]];
                                    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                                    let g = match cfg.directivity {
                                        Directivity::Omni => 1.0,
                                        Directivity::Cardioid { aim_deg } => {
                                            let ax = f.yaw_rad + aim_sign * aim_deg.to_radians();
                                            0.5 * (1.0 + (d[0] * ax.cos() + d[1] * ax.sin()) / r)
                                        }
                                    };
                                    let emit = axis.map_or(1.0, |(c, s)| {
                                        let (ic, is) =
                                            ((1 - 2 * u) as f64 * c, (1 - 2 * v) as f64 * s);
                                        0.5 * (1.0 - (d[0] * ic + d[1] * is) / r)
                                    });
                                    let a_k = amp0 * beta.powi(refl as i32) * g * emit / r;
                                    re += a_k * (k * r).cos();
                                    im -= a_k * (k * r).sin();
                                }
                            }
                        }
                    }
                }
            }
            out[ear] = power_db((re * re + im * im) / 2.0);
        }
        (out[0], out[1])
    }

    #[test]
    fn a_tone_in_the_room_is_the_sum_over_its_image_sources() {
        for (order, dir) in [
            (1, Directivity::Omni),
            (2, Directivity::Cardioid { aim_deg: 60.0 }),
            (3, Directivity::Cardioid { aim_deg: 60.0 }),
        ] {
            let room = RoomConfig {
                image_order: order,
                diffuse_tail: false,
                origin_m: (-2.0, -1.0),
                ..lab()
            };
            let cfg = room_tone(room, dir);
            for (leader, follower) in [
                ((4.0, 2.5), at(1.0, 2.0, 20.0)),
                ((0.5, 4.5), at(2.5, 1.0, 120.0)),
            ] {
                let want = brute_force_db(&cfg, leader, follower);
                let l = at(leader.0, leader.1, 0.0);
                let got = level(cfg.clone(), l, follower);
                assert!(
                    (got.0 - want.0).abs() < 0.1 && (got.1 - want.1).abs() < 0.1,
                    "order {order} {dir:?}: synthesized {got:?}, image sum {want:?}"
                );
            }
        }
    }

    /// A convoy robot's speaker (a cardioid aimed backward, [`SPEAKER_BEHIND_M`] behind its
    /// centre): its tone in the room is the image sum with each image's axis mirrored, and in
    /// the open it is on axis behind the robot, 6 dB down beside it and silent ahead.
    #[test]
    fn a_robots_speaker_is_a_backward_cardioid_through_the_room() {
        let speaker = || WorldSource {
            signal: Signal::Tone,
            level_db: -20.0,
            path_m: Vec::new(),
            speed_m_s: 0.0,
            seed: 1,
            carried_by: Some(0),
        };
        let heard = |cfg: &AcousticConfig, robot: Pose2, f: Pose2| {
            let cfg = AcousticConfig {
                source_level_db: -200.0,
                sources: vec![speaker()],
                ..cfg.clone()
            };
            let rate = cfg.sample_rate_hz;
            let mut a = Acoustics::new(cfg);
            let mut pcm = Vec::new();
            let l = at(50.0, 50.0, 0.0);
            a.synthesize_among(l, l, f, f, &[(robot, robot)], rate as usize, &mut pcm);
            band_db(&pcm, (1800.0, 2200.0))
        };
        for order in [1, 3] {
            let room = RoomConfig {
                image_order: order,
                diffuse_tail: false,
                origin_m: (-2.0, -1.0),
                ..lab()
            };
            let cfg = room_tone(room, Directivity::Omni);
            for (robot, follower) in [
                (at(4.0, 2.5, 30.0), at(1.0, 2.0, 20.0)),
                (at(0.5, 4.5, -100.0), at(2.5, 1.0, 120.0)),
            ] {
                let ((x, y), axis) = speaker_of(&robot);
                let want = brute_force_speaker_db(&cfg, (x, y), -20.0, Some(axis), follower);
                let got = heard(&cfg, robot, follower);
                assert!(
                    (got.0 - want.0).abs() < 0.1 && (got.1 - want.1).abs() < 0.1,
                    "order {order}: synthesized {got:?}, image sum {want:?}"
                );
            }
        }
        // In the open, 3 m from the speaker, omni ears: behind the robot on its axis, then
        // beside it (90° off the axis, −6.02 dB), then ahead of it (its null).
        let open = AcousticConfig {
            noise_db: -120.0,
            ..AcousticConfig::default()
        };
        let robot = at(0.0, 0.0, 0.0);
        let (sx, sy) = (-SPEAKER_BEHIND_M, 0.0);
        let p = |db: f64| 10f64.powf(db / 10.0);
        let mean = |v: (f64, f64)| power_db((p(v.0) + p(v.1)) / 2.0);
        let behind = mean(heard(&open, robot, at(sx - 3.0, sy, 0.0)));
        let beside = mean(heard(&open, robot, at(sx, sy + 3.0, -90.0)));
        let ahead = mean(heard(&open, robot, at(sx + 3.0, sy, 180.0)));
        // On its axis it is as loud as an omni source standing there.
        let omni = {
            let cfg = AcousticConfig {
                source_level_db: -200.0,
                sources: vec![WorldSource {
                    path_m: vec![(sx, sy)],
                    carried_by: None,
                    ..speaker()
                }],
                ..open.clone()
            };
            let l = at(50.0, 50.0, 0.0);
            let f = at(sx - 3.0, sy, 0.0);
            let mut pcm = Vec::new();
            Acoustics::new(cfg).synthesize(l, l, f, f, 48_000, &mut pcm);
            let (ml, mr) = band_db(&pcm, (1800.0, 2200.0));
            mean((ml, mr))
        };
        assert!((behind - omni).abs() < 0.05, "{behind} {omni}");
        assert!((behind - beside - 6.02).abs() < 0.2, "{behind} {beside}");
        assert!(ahead < behind - 40.0, "{ahead}");
    }

    #[test]
    fn the_direct_path_alone_reproduces_the_open_world() {
        // A room whose images are off (order 0, no tail) hears only the direct sound through
        // the ring path: the phasor path's levels, to within the interpolation's error.
        for dir in [Directivity::Omni, Directivity::Cardioid { aim_deg: 60.0 }] {
            let open = AcousticConfig {
                directivity: dir,
                noise_db: -120.0,
                ..AcousticConfig::default()
            };
            let direct = AcousticConfig {
                room: Some(RoomConfig {
                    image_order: 0,
                    diffuse_tail: false,
                    ..lab()
                }),
                ..open.clone()
            };
            for (l, f) in [
                (at(6.0, 3.0, 0.0), at(4.0, 3.5, 0.0)),
                (at(2.0, 5.0, 0.0), at(4.0, 3.5, -70.0)),
            ] {
                let a = level(open.clone(), l, f);
                let b = level(direct.clone(), l, f);
                assert!(
                    (a.0 - b.0).abs() < 0.01 && (a.1 - b.1).abs() < 0.01,
                    "{dir:?}: open {a:?} room {b:?}"
                );
            }
        }
    }

    /// Schroeder's backward integral of h², in dB re its total.
    fn schroeder_t30(h: &[f64], fs: f64) -> f64 {
        let mut edc = vec![0.0; h.len()];
        let mut acc = 0.0;
        for i in (0..h.len()).rev() {
            acc += h[i] * h[i];
            edc[i] = acc;
        }
        let db: Vec<f64> = edc.iter().map(|e| 10.0 * (e / edc[0]).log10()).collect();
        let i5 = db.iter().position(|&d| d <= -5.0).unwrap();
        let i35 = db.iter().position(|&d| d <= -35.0).unwrap();
        // Least-squares slope of the decay between −5 and −35 dB, dB/s.
        let pts: Vec<(f64, f64)> = (i5..=i35).map(|i| (i as f64 / fs, db[i])).collect();
        let m = pts.len() as f64;
        let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let (mx, my) = (sx / m, sy / m);
        let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |a, p| {
            (a.0 + (p.0 - mx) * (p.1 - my), a.1 + (p.0 - mx).powi(2))
        });
        -60.0 / (sxy / sxx)
    }

    #[test]
    fn the_impulse_response_decays_at_the_configured_rt60() {
        for (name, leader, follower) in [
            ("lab", (6.5, 4.0), at(3.0, 2.5, 0.0)),
            ("hall", (12.0, 7.0), at(5.0, 4.0, 30.0)),
        ] {
            let room = RoomConfig::preset(name).unwrap().unwrap();
            let fs = f64::from(AcousticConfig::default().sample_rate_hz);
            let l = at(leader.0, leader.1, 0.0);
            let ears = impulse_response(room, l, follower, 2.0 * room.rt60_s);
            for (ear, h) in ears.iter().enumerate() {
                let t30 = schroeder_t30(h, fs);
                assert!(
                    (t30 / room.rt60_s - 1.0).abs() < 0.1,
                    "{name} ear {ear}: T30 {t30:.3} s, configured {} s",
                    room.rt60_s
                );
            }
        }
    }

    /// Each ear's impulse response, `seconds` long, of a quiet omni world in `room`.
    fn impulse_response(
        room: RoomConfig,
        leader: Pose2,
        follower: Pose2,
        seconds: f64,
    ) -> [Vec<f64>; 2] {
        let cfg = AcousticConfig {
            directivity: Directivity::Omni,
            noise_db: -300.0,
            source_level_db: 0.0,
            signal: Signal::Impulse,
            room: Some(room),
            ..AcousticConfig::default()
        };
        let n = (seconds * f64::from(cfg.sample_rate_hz)) as usize;
        let mut pcm = Vec::new();
        Acoustics::new(cfg).synthesize(leader, leader, follower, follower, n, &mut pcm);
        [0, 1].map(|ear| {
            pcm.iter()
                .skip(ear)
                .step_by(2)
                .map(|&x| f64::from(x))
                .collect()
        })
    }

    /// The power spectrum of `h` zero-padded to `n`, and the bins' spacing, Hz.
    fn power_spectrum(h: &[f64], n: usize, fs: f64) -> (Vec<f64>, f64) {
        let mut x = h.to_vec();
        x.resize(n, 0.0);
        let fft = realfft::RealFftPlanner::<f64>::new().plan_fft_forward(n);
        let mut spec = fft.make_output_vec();
        fft.process(&mut x, &mut spec).unwrap();
        (spec.iter().map(|z| z.norm_sqr()).collect(), fs / n as f64)
    }

    /// The mean of `p` over the bins in `band`, Hz.
    fn band_mean(p: &[f64], df: f64, band: (f64, f64)) -> f64 {
        let (lo, hi) = (
            (band.0 / df).ceil() as usize,
            (band.1 / df).floor() as usize,
        );
        p[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
    }

    /// A room of materials reflects each octave as its surface absorbs in that octave: one
    /// floor reflection (every other surface fully absorbing, ears and speaker 1.5 m up so
    /// that it arrives 4.7 ms after the direct sound), its spectrum over the direct
    /// sound's, against β² = 1 − α of each octave times the spreading (d₀/d₁)², within
    /// 0.3 dB at the octaves' middles; between them it moves from one to the next without
    /// a dip or a bump. A frequency-flat room (the bands' mean) misses by 2.6–7 dB.
    #[test]
    fn a_room_of_materials_reflects_each_octave_as_its_surface_absorbs_it() {
        let floor = [0.1, 0.5, 0.9];
        let room = |floor: [f64; OCTAVES]| {
            RoomConfig {
                image_order: 1,
                diffuse_tail: false,
                height_m: 1.5,
                ..lab()
            }
            .with_materials(std::array::from_fn(|b| [1.0, 1.0, 1.0, 1.0, floor[b], 1.0]))
        };
        let (leader, follower) = (at(6.0, 3.5, 0.0), at(4.0, 3.5, 0.0));
        let both = impulse_response(room(floor), leader, follower, 0.05);
        let direct = impulse_response(room([1.0; OCTAVES]), leader, follower, 0.05);
        let fs = 48_000.0;
        let d0 = (4.0f64 + 0.15 * 0.15).sqrt();
        let d1 = (d0 * d0 + 9.0).sqrt();
        for ear in 0..2 {
            let reflection: Vec<f64> = both[ear]
                .iter()
                .zip(&direct[ear])
                .map(|(a, b)| a - b)
                .collect();
            // The reflection alone, nothing of it before the direct sound's arrival.
            let arrive = direct[ear].iter().position(|v| v.abs() > 1e-3).unwrap();
            assert!(reflection[..arrive].iter().all(|v| v.abs() < 1e-6));
            let (pr, df) = power_spectrum(&reflection, 8192, fs);
            let (pd, _) = power_spectrum(&direct[ear], 8192, fs);
            let ratio_db = |band: (f64, f64)| {
                10.0 * (band_mean(&pr, df, band) / band_mean(&pd, df, band)).log10()
            };
            for (b, band) in [(900.0, 1100.0), (1800.0, 2300.0), (3500.0, 4500.0)]
                .into_iter()
                .enumerate()
            {
                let want = 10.0 * ((1.0 - floor[b]) * (d0 / d1).powi(2)).log10();
                let got = ratio_db(band);
                assert!(
                    (got - want).abs() < 0.3,
                    "ear {ear}, octave {b}: {got:.2} dB, want {want:.2}"
                );
            }
            // From one octave's level to the next's across each hand-over, 100 Hz at a time.
            for (b, split) in OCTAVE_SPLITS_HZ.iter().enumerate() {
                let lv = |b: usize| 10.0 * ((1.0 - floor[b]) * (d0 / d1).powi(2)).log10();
                let (hi, lo) = (lv(b), lv(b + 1));
                for k in -4..=4 {
                    let f = split + 100.0 * f64::from(k);
                    let got = ratio_db((f - 50.0, f + 50.0));
                    assert!(
                        got < hi + 0.3 && got > lo - 0.3,
                        "ear {ear}, {f:.0} Hz: {got:.2} dB, outside {lo:.2}..{hi:.2}"
                    );
                }
            }
        }
    }

    /// A room of materials whose every octave is alike is the frequency-flat room at that
    /// absorption, 128 samples late (the splitter's delay): the bands add up to the signal,
    /// the tails and the images alike, to within the samples' f32 rounding.
    #[test]
    fn octave_bands_alike_are_the_flat_room_late() {
        let a = [0.2, 0.3, 0.25, 0.4, 0.5, 0.1];
        let flat = lab().with_surfaces(a);
        let banded = lab().with_materials([a; OCTAVES]);
        let (leader, follower) = (at(6.5, 4.0, 0.0), at(3.0, 2.5, 20.0));
        let x = impulse_response(flat, leader, follower, 0.5);
        let y = impulse_response(banded, leader, follower, 0.5);
        for ear in 0..2 {
            let peak = x[ear].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = x[ear][..x[ear].len() - SPLIT_DELAY]
                .iter()
                .zip(&y[ear][SPLIT_DELAY..])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f64, f64::max);
            assert!(
                worst < 1e-5 * peak,
                "ear {ear}: {worst:e} against a peak of {peak:e}"
            );
            assert!(y[ear][..SPLIT_DELAY].iter().all(|v| v.abs() < 1e-9 * peak));
        }
    }

    /// Schroeder's T30 of one octave of `h`, taken out by an FFT's mask (a Hann window over
    /// `band`, Hz: a brick wall's sinc would ring out of it for longer than the decay).
    fn octave_t30(h: &[f64], band: (f64, f64), fs: f64) -> f64 {
        let n = h.len().next_power_of_two() * 2;
        let mut x = h.to_vec();
        x.resize(n, 0.0);
        let mut planner = realfft::RealFftPlanner::<f64>::new();
        let (fwd, inv) = (planner.plan_fft_forward(n), planner.plan_fft_inverse(n));
        let mut spec = fwd.make_output_vec();
        fwd.process(&mut x, &mut spec).unwrap();
        let df = fs / n as f64;
        for (k, z) in spec.iter_mut().enumerate() {
            let u = (k as f64 * df - band.0) / (band.1 - band.0);
            *z *= if (0.0..=1.0).contains(&u) {
                0.5 - 0.5 * (std::f64::consts::TAU * u).cos()
            } else {
                0.0
            };
        }
        let mut y = inv.make_output_vec();
        inv.process(&mut spec, &mut y).unwrap();
        y.truncate(h.len());
        schroeder_t30(&y, fs)
    }

    /// Each octave of a room of materials decays at its own reverberation time: a carpeted
    /// lab (Eyring: 0.30 s at 1 kHz, 0.15 and 0.13 s at 2 and 4 kHz). In each octave its
    /// impulse response's T30 is within 10 % of that of a frequency-flat room at that
    /// octave's absorptions, and within 12 % of Eyring's in the 1 and 2 kHz octaves. (The
    /// flat room itself reads 0.17 s against Eyring's 0.13 in 3.3–4.8 kHz, measured this
    /// way: a property of the room model there, not of the octaves.)
    #[test]
    fn each_octave_decays_at_its_own_reverberation_time() {
        let c = crate::room::material_octaves("carpet").unwrap();
        let room = lab().with_materials(std::array::from_fn(|b| [c[b]; 6]));
        let (leader, follower) = (at(6.5, 4.0, 0.0), at(3.0, 2.5, 0.0));
        let h = impulse_response(room, leader, follower, 0.6);
        let fs = 48_000.0;
        let bands = [(800.0, 1150.0), (1750.0, 2450.0), (3300.0, 4800.0)];
        for (b, band) in bands.into_iter().enumerate() {
            let flat_room = room.octave(b).unwrap();
            let flat = impulse_response(flat_room, leader, follower, 0.6);
            for ear in 0..2 {
                let (t30, want) = (
                    octave_t30(&h[ear], band, fs),
                    octave_t30(&flat[ear], band, fs),
                );
                assert!(
                    (t30 / want - 1.0).abs() < 0.1,
                    "octave {b}, ear {ear}: T30 {t30:.3} s, the flat room's {want:.3} s"
                );
                if b < 2 {
                    let eyring = flat_room.rt60_s;
                    assert!(
                        (t30 / eyring - 1.0).abs() < 0.12,
                        "octave {b}, ear {ear}: T30 {t30:.3} s, Eyring's {eyring:.3} s"
                    );
                }
            }
        }
    }

    #[test]
    fn the_room_repeats_for_a_seed_and_glides_when_the_leader_moves() {
        let cfg = AcousticConfig {
            signal: Signal::named("beacon", 2000.0).unwrap(),
            room: Some(lab()),
            ..AcousticConfig::default()
        };
        let f = at(3.0, 3.0, 10.0);
        let (a, b, c) = (at(6.0, 3.0, 0.0), at(6.03, 3.01, 0.0), at(6.06, 3.02, 0.0));
        let run = |split: bool| {
            let mut ac = Acoustics::new(cfg.clone());
            let mut v = Vec::new();
            if split {
                ac.synthesize(a, b, f, f, 4800, &mut v);
                ac.synthesize(b, c, f, f, 4800, &mut v);
            } else {
                ac.synthesize(a, c, f, f, 9600, &mut v);
            }
            v
        };
        assert_eq!(run(true), run(true));
        // Two spans or one, the delays move the same way: no click at the seam.
        let worst = run(true)
            .iter()
            .zip(&run(false))
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 2e-3, "{worst}");
    }

    /// The robots pass through each other in the world: a leader that walks through the
    /// follower's ear (and one that stands on it) is heard from MIN_RANGE_M, with finite
    /// samples, and never reads past the history (a course with the beacon in the lab once
    /// panicked here).
    #[test]
    fn a_leader_through_the_ear_is_heard_from_its_minimum_range() {
        let cfg = AcousticConfig {
            signal: Signal::named("beacon", 2000.0).unwrap(),
            room: Some(lab()),
            ..AcousticConfig::default()
        };
        let f = at(3.0, 3.0, 0.0);
        // The left ear is at (3.0, 3.15); the speaker's height is the ears'.
        let (a, b) = (at(2.9, 3.15, 0.0), at(3.1, 3.15, 0.0));
        let mut ac = Acoustics::new(cfg.clone());
        let mut v = Vec::new();
        ac.synthesize(a, b, f, f, 4800, &mut v);
        let on = at(3.0, 3.15, 0.0);
        ac.synthesize(on, on, f, f, 4800, &mut v);
        assert_eq!(v.len(), 2 * 9600);
        assert!(v.iter().all(|x| x.is_finite()));
        let ms = |x: &[f32]| x.iter().map(|&s| f64::from(s) * f64::from(s)).sum::<f64>();
        let (l, r): (Vec<f32>, Vec<f32>) = v[9600..].chunks(2).map(|p| (p[0], p[1])).unzip();
        assert!(ms(&l) > ms(&r), "the ear it stands on hears it louder");
    }

    fn band_db(pcm: &[f32], band: (f64, f64)) -> (f64, f64) {
        let mut m = BandMeter::new(BandConfig::for_band(48_000, band)).unwrap();
        let mut frames = Vec::new();
        m.process(pcm, &mut frames);
        let n = frames.len() as f64;
        (
            power_db(frames.iter().map(|f| f.left).sum::<f64>() / n),
            power_db(frames.iter().map(|f| f.right).sum::<f64>() / n),
        )
    }

    fn fan_at(x: f64, y: f64, level_db: f64) -> WorldSource {
        WorldSource {
            signal: Signal::Fan,
            level_db,
            path_m: vec![(x, y)],
            speed_m_s: 0.0,
            seed: 9,
            carried_by: None,
        }
    }

    /// A second, uncorrelated source adds in power to the leader at each ear, in
    /// a room as in the open (images, tail and all): L = 10·log10(10^(L1/10) + 10^(L2/10)).
    #[test]
    fn two_uncorrelated_sources_add_in_power() {
        for room in [None, Some(lab())] {
            // Omni ears: a cardioid's back would hide the fan behind the robot by 35 dB.
            let base = AcousticConfig {
                signal: Signal::named("wide-noise", 2000.0).unwrap(),
                room,
                ..quiet_omni()
            };
            let (robot, leader) = (at(5.0, 3.5, 0.0), at(7.0, 4.5, 0.0));
            let hear = |cfg: AcousticConfig| {
                let mut a = Acoustics::new(cfg);
                let mut pcm = Vec::new();
                a.synthesize(leader, leader, robot, robot, 96_000, &mut pcm);
                band_db(&pcm, (1000.0, 4000.0))
            };
            let alone = hear(base.clone());
            let fan = AcousticConfig {
                source_level_db: -200.0,
                sources: vec![fan_at(3.5, 2.0, -14.0)],
                ..base.clone()
            };
            let fan_alone = hear(fan.clone());
            let both = hear(AcousticConfig {
                source_level_db: base.source_level_db,
                ..fan
            });
            for (ear, (a, f, b)) in [
                (alone.0, fan_alone.0, both.0),
                (alone.1, fan_alone.1, both.1),
            ]
            .into_iter()
            .enumerate()
            {
                let want = 10.0 * (10f64.powf(a / 10.0) + 10f64.powf(f / 10.0)).log10();
                assert!(
                    (b - want).abs() < 0.3,
                    "room {}, ear {ear}: {a} ⊕ {f} = {want}, heard {b}",
                    room.is_some()
                );
                assert!((a - f).abs() < 12.0, "comparable levels: {a} {f}");
            }
        }
    }

    /// A source stands where its path says, walking it there and back.
    #[test]
    fn a_source_walks_its_path_back_and_forth() {
        let s = WorldSource {
            path_m: vec![(0.0, 0.0), (3.0, 0.0), (3.0, 4.0)],
            speed_m_s: 1.0,
            ..fan_at(0.0, 0.0, -20.0)
        };
        let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1) < 1e-9;
        assert!(close(s.position(0.0), (0.0, 0.0)));
        assert!(close(s.position(1.5), (1.5, 0.0)));
        assert!(close(s.position(5.0), (3.0, 2.0)));
        assert!(close(s.position(7.0), (3.0, 4.0)));
        assert!(close(s.position(9.0), (3.0, 2.0)), "{:?}", s.position(9.0));
        assert!(close(s.position(14.0), (0.0, 0.0)));
        assert!(close(fan_at(1.0, 2.0, 0.0).position(30.0), (1.0, 2.0)));
    }

    /// The ego-noise: nearly the same at both ears (|ILD| under 0.5 dB at any speed), its
    /// level following the wheels' speed (−6 dB at half speed), heard when the robot turns
    /// in place, and gone when it stands.
    #[test]
    fn ego_noise_follows_the_wheels_and_is_the_same_at_both_ears() {
        let ego = EgoNoise {
            level_db: -30.0,
            signal: Signal::Fan,
            full_speed_m_s: 0.5,
            track_m: 0.33,
            at_speed_m_s: None,
            seed: 4,
        };
        let cfg = AcousticConfig {
            noise_db: -120.0,
            source_level_db: -200.0,
            ego_noise: Some(ego),
            ..quiet_omni()
        };
        let leader = at(50.0, 0.0, 0.0);
        // One second of driving at `v` m/s turning at `w` rad/s, heard after a first second.
        let drive = |v: f64, w: f64| {
            let mut a = Acoustics::new(cfg.clone());
            let mut pose = Pose2::default();
            let mut pcm = Vec::new();
            for i in 0..20 {
                let next = Pose2 {
                    x_m: pose.x_m + v * 0.1 * pose.yaw_rad.cos(),
                    y_m: pose.y_m + v * 0.1 * pose.yaw_rad.sin(),
                    yaw_rad: pose.yaw_rad + w * 0.1,
                };
                if i == 10 {
                    pcm.clear();
                }
                a.synthesize(leader, leader, pose, next, 4800, &mut pcm);
                pose = next;
            }
            band_db(&pcm, (1000.0, 4000.0))
        };
        let full = drive(0.5, 0.0);
        let half = drive(0.25, 0.0);
        let spin = drive(0.0, 0.5 / 0.165);
        let still = drive(0.0, 0.0);
        for (l, r) in [full, half, spin] {
            assert!((l - r).abs() < 0.5, "ILD {} dB", l - r);
        }
        assert!(
            (full.0 - half.0 - 6.02).abs() < 0.5,
            "full {full:?} half {half:?}"
        );
        // Turning in place at ω = v/(track/2) turns the wheels at ±0.5 m/s: full speed.
        assert!((spin.0 - full.0).abs() < 0.5, "spin {spin:?} full {full:?}");
        assert!(still.0 < full.0 - 60.0, "standing: {still:?}");
    }
}
