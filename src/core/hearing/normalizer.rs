//! The one normaliser: calibrated band levels (dB) onto the [0, 1] scale that
//! controllers, memories and the observer share.

use earshot_ears::{power_db, EarFrame};

use super::cues::{TickCues, EAR_SPACING_M};
use crate::core::action::{Cue, Cues, Sense};

/// The speed of sound the time-difference cue's scale assumes, m/s (20 °C).
const SPEED_OF_SOUND_M_S: f64 = 343.0;

/// Maps calibrated band levels (dB) onto the [0, 1] scale controllers and memories share:
/// n = (dB + gain − ref + span)/span, clamped, with `ref_db` the level that reads 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalizer {
    /// Level that reads 1.0, dB.
    pub ref_db: f64,
    /// dB below `ref_db` that reads 0.0.
    pub span_db: f64,
    /// Gain corrections (left, right), dB.
    pub gain_db: (f64, f64),
    /// The channels are wired the other way round.
    pub swap: bool,
}

impl Normalizer {
    /// The ears' values for one tick from the frames it produced (mean linear power).
    pub fn sense(&self, frames: &[EarFrame]) -> Option<Sense> {
        if frames.is_empty() {
            return None;
        }
        let n = frames.len() as f64;
        let (mut l, mut r) = (
            power_db(frames.iter().map(|f| f.left).sum::<f64>() / n),
            power_db(frames.iter().map(|f| f.right).sum::<f64>() / n),
        );
        if self.swap {
            std::mem::swap(&mut l, &mut r);
        }
        Some(Sense::new(
            self.level(l + self.gain_db.0),
            self.level(r + self.gain_db.1),
        ))
    }

    /// The direction cues `wanted` of a tick, on [0, 1] (0.5 balanced, above: the leader
    /// to the left), through the same wiring and gains as the levels: a balance in dB maps
    /// as 0.5 + dB/(2·span), so 2c − 1 is in ML − MR's units; the time difference as
    /// 0.5 + ITD/(2·max ITD). A cue the tick lacks (no onset heard yet) reads balanced.
    pub fn cues(&self, tick: &TickCues, wanted: &[Cue]) -> Cues {
        let sign = if self.swap { -1.0 } else { 1.0 };
        let gain = self.gain_db.0 - self.gain_db.1;
        let balance = |db: f64| 0.5 + (sign * db + gain) / (2.0 * self.span_db);
        let max_itd = EAR_SPACING_M / SPEED_OF_SOUND_M_S;
        let values: Vec<f32> = wanted
            .iter()
            .map(|c| {
                let v = match c {
                    Cue::Subband => Some(balance(tick.subband_balance_db)),
                    Cue::Onset => tick.onset_balance_db.map(balance),
                    Cue::Itd => tick.itd_s.map(|t| 0.5 + sign * t / (2.0 * max_itd)),
                };
                v.filter(|x| x.is_finite()).unwrap_or(0.5).clamp(0.0, 1.0) as f32
            })
            .collect();
        Cues::new(&values)
    }

    /// A corrected band level, dB, on the [0, 1] scale (the one formula: the loop, the
    /// simulated levels and the calibration's range step all use it).
    pub fn level(&self, db: f64) -> f64 {
        ((db - self.ref_db + self.span_db) / self.span_db).clamp(0.0, 1.0)
    }

    /// Normalized units per dB.
    pub fn per_db(&self) -> f64 {
        1.0 / self.span_db
    }
}
