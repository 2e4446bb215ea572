//! A synthetic follower for learning tests: a robot on the plane exploring around a
//! stationary tone source with the random-but-purposeful explorer, heard by two cardioid
//! ears with per-tick noise, recorded as a memory — the prototype's world of
//! research/experiment-findings.md, analytic rather than synthesized, so it runs in
//! milliseconds. Each tick also carries the true bearing, so labels can be checked.

#![allow(dead_code)]

use earshot::core::action::{Action, Sense};
use earshot::core::control::{Controller, Explorer, SpeedGovernor};
use earshot::core::learn::memory::Sample;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// One tick with the ground truth.
pub struct Tick {
    /// What the memory records.
    pub sample: Sample,
    /// The source's bearing off the nose, rad (+ left).
    pub bearing: f64,
    /// Distance to the source, m.
    pub range: f64,
}

/// Normalized ear value: (dB re the on-axis level at 0.5 m + 60)/60, clamped.
fn ear(range: f64, off_axis: f64) -> f64 {
    let g = 0.5 * (1.0 + off_axis.cos());
    let db = 20.0 * (g.max(1e-6) / (range / 0.5)).log10();
    ((db + 60.0) / 60.0).clamp(0.0, 1.0)
}

/// Explores for `ticks` ticks of 0.1 s; `noise_db` of independent noise per ear per tick.
pub fn explore(ticks: usize, noise_db: f64, seed: u64) -> Vec<Tick> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_db / 60.0).unwrap();
    let mut explorer = Explorer::new(1.05, seed, std::time::Duration::from_millis(100));
    let governor = SpeedGovernor {
        max_speed_m_s: 0.3,
        far: ear(2.5, 0.0),
        stop: ear(1.0, 0.0),
    };
    let (mut x, mut y, mut th) = (-2.0f64, 0.8f64, 0.3f64);
    let mut history: Vec<Sense> = Vec::new();
    let mut action = Action::Straight;
    let mut out = Vec::with_capacity(ticks);
    for k in 0..ticks {
        let (dx, dy) = (-x, -y);
        let range = (dx * dx + dy * dy).sqrt().max(0.2);
        let bearing = earshot_base::state::wrap_pi(dy.atan2(dx) - th);
        let aim = 60f64.to_radians();
        let s = Sense::new(
            (ear(range, bearing - aim) + noise.sample(&mut rng)).clamp(0.0, 1.0),
            (ear(range, bearing + aim) + noise.sample(&mut rng)).clamp(0.0, 1.0),
        );
        history.push(s);
        if history.len() > 8 {
            history.remove(0);
        }
        action = explorer.decide(&history, action);
        out.push(Tick {
            sample: Sample {
                t: k as f64 * 0.1,
                left: s.left,
                right: s.right,
                action,
                cues: Default::default(),
                still: false,
            },
            bearing,
            range,
        });
        // Move: the governor's speed, ±30°/s for the turns.
        let v = governor.speed(s.intensity());
        let w = action.turn_sign() * 30f64.to_radians();
        th += w * 0.1;
        x += v * th.cos() * 0.1;
        y += v * th.sin() * 0.1;
        // Keep the exploration in earshot: a robot that wandered off is put back.
        if range > 6.0 {
            x = -2.0;
            y = 0.0;
        }
    }
    out
}

/// The action that turns toward the source (straight within ±`straight_deg`).
pub fn oracle(bearing: f64, straight_deg: f64) -> Action {
    if bearing > straight_deg.to_radians() {
        Action::Left
    } else if bearing < -straight_deg.to_radians() {
        Action::Right
    } else {
        Action::Straight
    }
}
