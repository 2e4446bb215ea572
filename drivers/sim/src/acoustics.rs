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

use crate::room::{Image, RoomConfig, Tail};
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

    /// Whether the exact phasor path synthesizes this world (no room, the steady tone).
    pub fn is_phasor(&self) -> bool {
        self.room.is_none() && self.signal == Signal::Tone
    }
}

/// Nearest a source may come to an ear in the model, m (keeps 1/r² finite).
const MIN_RANGE_M: f64 = 0.1;

struct Source {
    x: f64,
    y: f64,
    hz: f64,
    level_db: f64,
}

/// Frames synthesized per piece on the ring path (bounds the history's headroom).
const CHUNK: usize = 4800;

/// Largest delay error a sub-block may make, samples: within a sub-block an arrival's delay
/// is held at its mid-point value, and sub-blocks are as long as keeps it within this
/// (0.02 samples, 0.4 µs, is 0.01 rad of phase at 4 kHz and 1/50 of a sample of ITD).
const MAX_DELAY_ERROR: f64 = 0.02;

/// Longest sub-block, samples (a still scene).
const MAX_SUB_BLOCK: usize = 256;

/// The diffuse tail and how it is fed.
struct TailState {
    tail: Tail,
    /// Samples the tail hears the signal late (its start less the FDN's own latency).
    pre: usize,
    /// Its amplitude relative to the direct sound at 1 m.
    amp: f64,
}

/// The ring path's state: the leader's signal as played, the tail, scratch.
struct Propagation {
    /// What it was built for: rebuilt when the room, signal or rate changes.
    built_for: (Option<RoomConfig>, Signal, u32),
    gen: SignalGen,
    /// The signal as played: `reach` past samples, then the piece being synthesized (f32:
    /// the output's precision, and twice the lanes).
    hist: Vec<f32>,
    reach: usize,
    tail: Option<TailState>,
    /// The leader's images at the piece's start and end.
    images: (Vec<Image>, Vec<Image>),
    arrivals: [Vec<(f64, f64)>; 2],
    ends: [Vec<(f64, f64)>; 2],
    acc: [Vec<f32>; 2],
    /// Arrival-samples dropped because their delay exceeded the history (a leader farther
    /// than the room's reach), counted.
    beyond: u64,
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
        let tail = cfg.room.filter(|r| r.diffuse_tail).map(|r| {
            let t = Tail::new(r.rt60_s, cfg.sample_rate_hz);
            let start = (r.tail_start_s(c) * fs).round() as usize;
            let pre = start.saturating_sub(t.latency_samples()).max(1);
            TailState {
                tail: t,
                pre,
                amp: r.tail_energy(c).sqrt(),
            }
        });
        let pre = tail.as_ref().map_or(0, |t| t.pre);
        let reach = ((reach_m / c * fs).ceil() as usize).max(pre) + 8;
        let mut p = Self {
            built_for: (cfg.room, cfg.signal, cfg.sample_rate_hz),
            gen: SignalGen::new(cfg.signal, cfg.sample_rate_hz, cfg.seed),
            // Silence before the first sample played.
            hist: vec![0.0; reach + CHUNK],
            reach,
            tail,
            images: (Vec::new(), Vec::new()),
            arrivals: [Vec::new(), Vec::new()],
            ends: [Vec::new(), Vec::new()],
            acc: [Vec::new(), Vec::new()],
            beyond: 0,
        };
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
                p.play(n, cfg.tone_hz, None);
                p.advance(n);
                done += n;
            }
        }
        p
    }

    /// Plays `n` samples into the history after the past, and runs the tail over them (it
    /// hears the signal `pre` samples late), adding it to the accumulators at `gains`
    /// (left, right), or dropping it (the pre-roll).
    fn play(&mut self, n: usize, tone_hz: f64, gains: Option<(f64, f64)>) {
        let r = self.reach;
        for i in 0..n {
            self.hist[r + i] = self.gen.next(tone_hz) as f32;
        }
        if let Some(t) = &mut self.tail {
            let [acc_l, acc_r] = &mut self.acc;
            for i in 0..n {
                let (l, rt) = t.tail.run(f64::from(self.hist[r + i - t.pre]));
                if let Some((gl, gr)) = gains {
                    acc_l[i] += (gl * l) as f32;
                    acc_r[i] += (gr * rt) as f32;
                }
            }
        }
    }

    /// Moves the piece into the past.
    fn advance(&mut self, n: usize) {
        self.hist.copy_within(n..self.reach + n, 0);
    }

    /// Adds one arrival to `acc`: the signal read `t0` samples late at the piece's start
    /// moving linearly to `t1` at its end, scaled from `a0` to `a1`. Each sub-block holds
    /// its mid-point delay and gain, so its read is a 4-tap Lagrange FIR over contiguous
    /// samples; sub-blocks are short enough that the held delay errs by at most
    /// [`MAX_DELAY_ERROR`].
    fn add_arrival(hist: &[f32], reach: usize, acc: &mut [f32], t: (f64, f64), a: (f64, f64)) {
        let n = acc.len();
        let slope = (t.1 - t.0) / n as f64;
        let gslope = (a.1 - a.0) / n as f64;
        let len = if slope == 0.0 {
            MAX_SUB_BLOCK
        } else {
            ((2.0 * MAX_DELAY_ERROR / slope.abs()) as usize).clamp(1, MAX_SUB_BLOCK)
        };
        let mut i0 = 0;
        while i0 < n {
            let m = len.min(n - i0);
            let mid = i0 as f64 + (m as f64 - 1.0) / 2.0;
            let delay = t.0 + slope * mid;
            let gain = a.0 + gslope * mid;
            // Output i reads position reach + i − delay = base + i + μ (positive: the
            // delay is under `reach`, so truncation is the floor).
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
            let x = &hist[base - 1..base + m + 2];
            for (o, w) in acc[i0..i0 + m].iter_mut().zip(x.windows(4)) {
                *o += c[0] * w[0] + c[1] * w[1] + c[2] * w[2] + c[3] * w[3];
            }
            i0 += m;
        }
    }
}

/// Synthesizes what the two ears hear.
pub struct Acoustics {
    cfg: AcousticConfig,
    prop: Option<Propagation>,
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
                images.push(([src.0, src.1, 0.0], 0));
            }
        }
    }

    /// Each arrival of `images` at one ear of the follower at `pose`: (distance m,
    /// amplitude per unit source amplitude at 1 m), in the images' order.
    fn arrivals(&self, ear: usize, pose: &Pose2, images: &[Image], out: &mut Vec<(f64, f64)>) {
        out.clear();
        let (l, r) = ears(pose, self.cfg.ear_spacing_m);
        let pos = if ear == 0 { l } else { r };
        let (h, beta) = self
            .cfg
            .room
            .map_or((0.0, 1.0), |r| (r.height_m, r.reflection()));
        let aim = match self.cfg.directivity {
            Directivity::Omni => None,
            Directivity::Cardioid { aim_deg } => {
                let a = pose.yaw_rad + if ear == 0 { aim_deg } else { -aim_deg }.to_radians();
                Some(a.sin_cos())
            }
        };
        let ear_gain = self.ear_gain(ear);
        for (img, order) in images {
            let d = [img[0] - pos.0, img[1] - pos.1, img[2] - h];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let g = match aim {
                None => 1.0,
                // The cardioid at this arrival's own direction: cos θ = u·axis.
                Some((s, c)) => 0.5 * (1.0 + (d[0] * c + d[1] * s) / dist.max(1e-12)),
            };
            let amp = beta.powi(*order as i32) * g * ear_gain / dist.max(MIN_RANGE_M);
            out.push((dist, amp));
        }
    }

    /// The ring path over one piece (≤ [`CHUNK`] frames) into `block` (zeroed).
    #[allow(clippy::too_many_arguments)]
    fn propagate(
        &mut self,
        leader0: Pose2,
        leader1: Pose2,
        follower0: Pose2,
        follower1: Pose2,
        frames: usize,
        block: &mut [f32],
    ) {
        let built_for = (self.cfg.room, self.cfg.signal, self.cfg.sample_rate_hz);
        if self.prop.as_ref().map(|p| p.built_for) != Some(built_for) {
            self.prop = Some(Propagation::new(&self.cfg));
        }
        let mut p = self.prop.take().expect("built above");
        let fs = f64::from(self.cfg.sample_rate_hz);
        let c = self.cfg.speed_of_sound_m_s;
        let src_amp = 10f64.powf(self.cfg.source_level_db / 20.0);
        for acc in &mut p.acc {
            acc.clear();
            acc.resize(frames, 0.0);
        }
        // Play this piece into the history (and through the tail, which every arrival
        // direction shares: the directivity's mean power over the sphere, 1/3 for a
        // cardioid, and the ear's gain apply).
        let dir = self.cfg.directivity.diffuse_power();
        let tail_amp = p.tail.as_ref().map_or(0.0, |t| t.amp);
        let g = |ear| src_amp * tail_amp * dir.sqrt() * self.ear_gain(ear);
        p.play(frames, self.cfg.tone_hz, Some((g(0), g(1))));
        // The images move with the leader only: found once per end, heard by both ears.
        self.images_of((leader0.x_m, leader0.y_m), &mut p.images.0);
        self.images_of((leader1.x_m, leader1.y_m), &mut p.images.1);
        for ear in 0..2 {
            let mut starts = std::mem::take(&mut p.arrivals[ear]);
            let mut ends = std::mem::take(&mut p.ends[ear]);
            self.arrivals(ear, &follower0, &p.images.0, &mut starts);
            self.arrivals(ear, &follower1, &p.images.1, &mut ends);
            let limit = (p.reach - 4) as f64;
            for (&(d0, a0), &(d1, a1)) in starts.iter().zip(&ends) {
                // A source nearer an ear than MIN_RANGE_M is heard from there, in time as
                // in level (the robots pass through each other in the world): a delay under
                // the FIR's two samples of look-ahead would read past the history.
                let (t0, t1) = (d0.max(MIN_RANGE_M) / c * fs, d1.max(MIN_RANGE_M) / c * fs);
                if t0.max(t1) > limit {
                    p.beyond += frames as u64;
                    continue;
                }
                Propagation::add_arrival(
                    &p.hist,
                    p.reach,
                    &mut p.acc[ear],
                    (t0, t1),
                    (a0 * src_amp, a1 * src_amp),
                );
            }
            p.arrivals[ear] = starts;
            p.ends[ear] = ends;
        }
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
        if frames == 0 {
            return;
        }
        let fs = f64::from(self.cfg.sample_rate_hz);
        let dt = 1.0 / fs;
        let span = frames as f64 * dt;
        let t0 = self.t;
        let phasor = self.cfg.is_phasor();
        let mut sources = Vec::new();
        if phasor {
            sources.push((
                Source {
                    x: leader0.x_m,
                    y: leader0.y_m,
                    hz: self.cfg.tone_hz,
                    level_db: self.cfg.source_level_db,
                },
                Source {
                    x: leader1.x_m,
                    y: leader1.y_m,
                    hz: self.cfg.tone_hz,
                    level_db: self.cfg.source_level_db,
                },
            ));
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
            for piece in block.chunks_mut(2 * CHUNK) {
                let n = piece.len() / 2;
                let (ka, kb) = (done as f64 / total, (done + n) as f64 / total);
                self.propagate(
                    lerp(leader0, leader1, ka),
                    lerp(leader0, leader1, kb),
                    lerp(follower0, follower1, ka),
                    lerp(follower0, follower1, kb),
                    n,
                    piece,
                );
                done += n;
            }
        }
        let c = self.cfg.speed_of_sound_m_s;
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
                let (mut im, mut re) = phase0.rem_euclid(std::f64::consts::TAU).sin_cos();
                let (ds, dc) = step.sin_cos();
                let da = (a1 - a0) / frames as f64;
                let mut a = a0;
                for frame in block.chunks_exact_mut(2) {
                    frame[ear] += (a * im) as f32;
                    let nre = re * dc - im * ds;
                    im = re * ds + im * dc;
                    re = nre;
                    a += da;
                }
            }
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
        let room = cfg.room.unwrap();
        let (lx, ly, lz) = room.size_m;
        let (ox, oy) = room.origin_m;
        let src = [leader.0 - ox, leader.1 - oy, room.height_m];
        let beta = (1.0 - room.absorption()).sqrt();
        let k = std::f64::consts::TAU * cfg.tone_hz / cfg.speed_of_sound_m_s;
        let n = room.image_order as i64;
        let amp0 = (2.0 * 10f64.powf(cfg.source_level_db / 10.0)).sqrt();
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
                                    let a_k = amp0 * beta.powi(refl as i32) * g / r;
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
            let cfg = AcousticConfig {
                directivity: Directivity::Omni,
                noise_db: -300.0,
                source_level_db: 0.0,
                signal: Signal::Impulse,
                room: Some(room),
                ..AcousticConfig::default()
            };
            let fs = f64::from(cfg.sample_rate_hz);
            let n = (2.0 * room.rt60_s * fs) as usize;
            let mut pcm = Vec::new();
            let l = at(leader.0, leader.1, 0.0);
            Acoustics::new(cfg).synthesize(l, l, follower, follower, n, &mut pcm);
            for ear in 0..2 {
                let h: Vec<f64> = pcm
                    .iter()
                    .skip(ear)
                    .step_by(2)
                    .map(|&x| f64::from(x))
                    .collect();
                let t30 = schroeder_t30(&h, fs);
                assert!(
                    (t30 / room.rt60_s - 1.0).abs() < 0.1,
                    "{name} ear {ear}: T30 {t30:.3} s, configured {} s",
                    room.rt60_s
                );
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
}
