//! The acoustic world: the leader as a point source of a tone, spherical spreading (1/r² in
//! power), two ears on the follower with a lateral spacing and a directivity, propagation
//! delay per ear, ambient noise, a gain per ear, an optional distractor tone. It synthesizes
//! interleaved stereo PCM, deterministic for a seed.
//!
//! Levels are mean-square powers in dB re a full-scale mean square of 1, the scale the band
//! meter reports (so a source of −20 dB at 1 m reads about −20 dB in its band at 1 m, omni).

use earshot_base::Pose2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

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
    /// An optional second tone.
    pub distractor: Option<Distractor>,
    /// Seed of the noise.
    pub seed: u64,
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
        }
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

/// Synthesizes what the two ears hear.
pub struct Acoustics {
    cfg: AcousticConfig,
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
        let ear_gain = 10f64.powf(
            if ear == 0 {
                self.cfg.ear_gain_db.0
            } else {
                self.cfg.ear_gain_db.1
            } / 20.0,
        );
        ((2.0 * ms).sqrt() * g * ear_gain, d)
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
        let mut sources = vec![(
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
        )];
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
}
