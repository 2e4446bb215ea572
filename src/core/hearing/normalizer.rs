//! The one normaliser: calibrated band levels (dB) onto the [0, 1] scale that
//! controllers, memories and the observer share.

use earshot_ears::{power_db, CueScale, EarFrame, TickCues, EAR_SPACING_M, SPEED_OF_SOUND_M_S};

use crate::core::action::{Cue, Cues, Sense};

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

    /// The ears' values from levels already measured (dB per ear): the leader's code's
    /// direct arrival when listening for a code, so the paper's method runs on the leader
    /// alone.
    pub fn sense_db(&self, left_db: f64, right_db: f64) -> Sense {
        let (mut l, mut r) = (left_db, right_db);
        if self.swap {
            std::mem::swap(&mut l, &mut r);
        }
        Sense::new(
            self.level(l + self.gain_db.0),
            self.level(r + self.gain_db.1),
        )
    }

    /// The direction cues `wanted` of a tick, on [0, 1] (0.5 balanced, above: the leader
    /// to the left), through the same wiring and gains as the levels ([`Cue::unit`]).
    pub fn cues(&self, tick: &TickCues, wanted: &[Cue]) -> Cues {
        let scale = CueScale {
            sign: if self.swap { -1.0 } else { 1.0 },
            gain_db: self.gain_db.0 - self.gain_db.1,
            span_db: self.span_db,
            max_itd_s: EAR_SPACING_M / SPEED_OF_SOUND_M_S,
        };
        let values: Vec<f32> = wanted.iter().map(|c| c.unit(tick, &scale) as f32).collect();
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

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(subband_db: f64, onset_db: Option<f64>, itd_s: Option<f64>) -> TickCues {
        TickCues {
            left_db: -20.0,
            right_db: -20.0,
            balance_db: 0.0,
            subband_balance_db: subband_db,
            itd_s,
            onset_balance_db: onset_db,
            onset_itd_s: None,
            onsets: 0,
            frames: 4,
            code: None,
        }
    }

    /// A balance maps as 0.5 + dB/(2·span) after the calibration's gains; swapped wiring
    /// flips every cue; the time difference spans its physical ±0.3/343 s; a cue not heard
    /// reads balanced.
    #[test]
    fn cues_go_through_the_wiring_and_gains_onto_their_scale() {
        let mut n = Normalizer {
            ref_db: 0.0,
            span_db: 40.0,
            gain_db: (0.0, 0.0),
            swap: false,
        };
        let all = [Cue::Subband, Cue::Onset, Cue::Itd];
        let max_itd = 0.3 / 343.0;
        let c = n.cues(&tick(8.0, Some(-4.0), Some(max_itd / 2.0)), &all);
        let want = [0.6, 0.45, 0.75];
        for (got, want) in c.values().iter().zip(want) {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{c:?}");
        }
        // 2c − 1 is the balance over the span, as ML − MR is.
        assert!((2.0 * f64::from(c.values()[0]) - 1.0 - 8.0 / 40.0).abs() < 1e-6);
        n.gain_db = (2.0, -2.0);
        assert!((f64::from(n.cues(&tick(8.0, None, None), &all).values()[0]) - 0.65).abs() < 1e-6);
        n.gain_db = (0.0, 0.0);
        n.swap = true;
        let s = n.cues(&tick(8.0, None, Some(max_itd / 2.0)), &all);
        let want = [0.4, 0.5, 0.25];
        for (got, want) in s.values().iter().zip(want) {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{s:?}");
        }
        // Out of scale: clamped; only the asked-for cues, in their order.
        let far = n.cues(&tick(-500.0, None, None), &[Cue::Subband]);
        assert_eq!(far.values(), &[1.0]);
    }
}
