//! The one normaliser: calibrated band levels (dB) onto the [0, 1] scale that
//! controllers, memories and the observer share.

use earshot_ears::{power_db, EarFrame};

use crate::core::action::Sense;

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
        Some(Sense {
            left: self.level(l + self.gain_db.0),
            right: self.level(r + self.gain_db.1),
        })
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
