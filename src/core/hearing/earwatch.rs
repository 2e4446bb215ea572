//! Online ear-balance re-estimation: a step in one ear's level that the other ear does not
//! share is a fault of that ear (a microphone knocked, covered or re-plugged, a gain
//! changed), not the leader moving, and is corrected before any controller sees it.
//!
//! Why it is needed: a follower that balances its ears holds a leader heard 6 dB quieter
//! on the left about 20–25° off its nose, and nothing it learns afterwards can tell — the
//! goal observer sees balanced ears, and the balance-judged training labels teach the
//! faulty balance (research/experiment-findings.md, finding 9: "re-estimate the ears'
//! balance online"). Why a step is safe to attribute: between two ticks 0.2 s apart the
//! leader moves the ears' difference by at most a few tenths of a dB (the turn rate, the
//! leader's speed) and a range change moves both ears alike, so several dB in one ear with
//! the other still is no motion. The step must also persist over the confirmation ticks,
//! which a one-tick glitch does not.

use std::collections::VecDeque;

use crate::core::action::Sense;
use crate::core::action::{Cue, Cues};

/// Settings, on the controllers' normalized scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarWatchConfig {
    /// Smallest one-ear step (over two ticks) taken as a fault; 0 disables the watch.
    pub min_step: f64,
    /// The other ear may move at most this much meanwhile.
    pub max_other: f64,
    /// Ticks the new level must hold before the correction is made ([`CONFIRM_S`]).
    pub confirm_ticks: usize,
    /// Ticks one stream's confirmed step waits for the other's, with a witness
    /// ([`AGREE_S`]).
    pub agree_ticks: u32,
    /// Only while the ears were within this of balance before the step (the leader ahead,
    /// far from the cardioid nulls where one ear alone can swing steeply).
    pub max_imbalance: f64,
}

/// How long a step's new level must hold before it is corrected, s.
pub const CONFIRM_S: f64 = 0.3;

/// How long one stream's confirmed step waits for the other's (with a witness), s.
pub const AGREE_S: f64 = 0.2;

impl EarWatchConfig {
    /// From a step in dB on a scale whose 1.0 spans `span_db`, in a loop ticking every
    /// `tick`: the other ear may move a quarter of that, [`CONFIRM_S`] confirm it, the
    /// leader must be within 0.1 of balance.
    pub fn from_db(min_step_db: f64, span_db: f64, tick: std::time::Duration) -> Self {
        let step = if span_db > 0.0 {
            min_step_db / span_db
        } else {
            0.0
        };
        Self {
            min_step: step,
            max_other: step / 4.0,
            confirm_ticks: crate::core::ticks(CONFIRM_S, tick).max(1),
            agree_ticks: crate::core::ticks(AGREE_S, tick) as u32,
            max_imbalance: 0.1,
        }
    }
}

/// A confirmed one-ear step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarStep {
    /// The ear: true for the left.
    pub left: bool,
    /// The step, normalized (negative: the ear went quieter).
    pub step: f64,
    /// The corrections now applied (left, right), normalized.
    pub correction: (f64, f64),
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    left: bool,
    before: Sense,
    ticks: usize,
}

/// Looks for one-ear steps in one stream of levels.
#[derive(Debug, Clone, Default)]
struct Detector {
    raw: VecDeque<Sense>,
    candidate: Option<Candidate>,
}

impl Detector {
    /// Takes a tick's levels; a step confirmed at this tick: (the left ear?, the step).
    /// `correction` is what is applied already (the leader must have been ahead, the
    /// corrected ears balanced, before the step).
    fn see(
        &mut self,
        raw: Sense,
        cfg: &EarWatchConfig,
        correction: (f64, f64),
    ) -> Option<(bool, f64)> {
        self.raw.push_back(raw);
        if self.raw.len() > 8 {
            self.raw.pop_front();
        }
        if let Some(mut c) = self.candidate.take() {
            c.ticks += 1;
            if c.ticks < cfg.confirm_ticks {
                self.candidate = Some(c);
                return None;
            }
            // The mean over the confirmation ticks against the level before the step.
            let n = cfg.confirm_ticks.min(self.raw.len()).max(1);
            let (mut l, mut r) = (0.0, 0.0);
            for s in self.raw.iter().rev().take(n) {
                l += s.left / n as f64;
                r += s.right / n as f64;
            }
            let (dl, dr) = (l - c.before.left, r - c.before.right);
            let (mine, other) = if c.left { (dl, dr) } else { (dr, dl) };
            // Held (most of the step still there), and the other ear still (allowing for
            // the controller turning a little meanwhile).
            return (mine.abs() >= 0.7 * cfg.min_step && other.abs() <= 2.0 * cfg.max_other)
                .then_some((c.left, mine));
        }
        if self.raw.len() >= 3 {
            // Over two ticks: a step that falls inside a tick is split across two.
            let before = self.raw[self.raw.len() - 3];
            let (dl, dr) = (raw.left - before.left, raw.right - before.right);
            let was = (before.left + correction.0) - (before.right + correction.1);
            let ahead = was.abs() <= cfg.max_imbalance;
            let one =
                |mine: f64, other: f64| mine.abs() >= cfg.min_step && other.abs() <= cfg.max_other;
            if ahead && (one(dl, dr) || one(dr, dl)) {
                self.candidate = Some(Candidate {
                    left: one(dl, dr),
                    before,
                    ticks: 0,
                });
            }
        }
        None
    }
}

/// How far the two streams' steps may differ, as a share of the larger: each view hears the
/// step through its own noise (measured at one fault: −7.3 dB in the direct sound, −4.6 dB
/// in the total field).
const AGREE_SHARE: f64 = 0.5;

/// How much looser each stream's own test is with a witness.
const WITNESS_SLACK: f64 = 2.0;

/// A step is motion when the direct sound's time difference after it (the median of the
/// step's and the confirmation's ticks) has the leader further off the nose than this, s:
/// about 20° with the ears 0.3 m apart. A median, because while the matched filter's
/// window straddles a gain step the time difference jumps (measured at a −7.9 dB fault:
/// −0.50 and −0.37 ms in two of the five ticks, 0.02–0.03 ms in the others). Measured at
/// the lab's ear faults (learners and oracle, seeds 1–5) it was within 0.16 ms; at the
/// convoy's false steps 0.40–0.45 ms on three of seven.
pub const MAX_AHEAD_ITD_S: f64 = 0.3e-3;

/// A step is motion, too, when the time difference moved this far, s, the way the levels
/// moved (a left ear louder and the right lagging more: the leader gone left), from the
/// five ticks before it to the five after: about 8°. At the lab's ear faults it moved so
/// by at most 0.094 ms; at the convoy's false steps by 0.12–0.21 ms on four of seven.
pub const MAX_MOVED_ITD_S: f64 = 0.12e-3;

/// Ticks of time difference on each side of a step: the step's two and the confirmation's.
fn itd_span(cfg: &EarWatchConfig) -> usize {
    cfg.confirm_ticks + 2
}

/// A second view of the same ears, while listening for the leader's code: what a gain
/// fault does not touch the way it touches the direct sound's levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Witness {
    /// The room's total field at each ear (its band levels), normalized.
    pub field: (f64, f64),
    /// The direct sound's time difference (the right ear's lag behind the left), s.
    pub itd_s: f64,
}

/// The watch's state.
#[derive(Debug, Clone)]
pub struct EarWatch {
    cfg: EarWatchConfig,
    /// Steps in the levels the controllers take.
    levels: Detector,
    /// Steps in the witness (with one).
    field: Detector,
    /// A step one stream confirmed that the other has not yet: (from the witness?, the
    /// left ear?, the step, ticks waited).
    pending: Option<(bool, bool, f64, u32)>,
    correction: (f64, f64),
    /// The witness's last time differences, s (the step's and the confirmation's ticks).
    itds: VecDeque<f64>,
    /// Steps both views agreed on that the time difference showed to be motion.
    moved: u64,
    /// Which of the tick's cues are level differences (a gain fault shifts them as it
    /// shifts ML − MR); the time difference is not.
    level_cues: Vec<bool>,
}

impl EarWatch {
    /// A watch with no correction yet.
    pub fn new(cfg: EarWatchConfig) -> Self {
        Self {
            cfg,
            levels: Detector::default(),
            field: Detector::default(),
            pending: None,
            correction: (0.0, 0.0),
            itds: VecDeque::new(),
            moved: 0,
            level_cues: Vec::new(),
        }
    }

    /// The cues the ticks carry, in order: the level differences among them are corrected
    /// with the levels.
    pub fn set_cues(&mut self, cues: &[Cue]) {
        self.level_cues = cues.iter().map(|c| c.is_level_difference()).collect();
    }

    /// The corrections applied (left, right), normalized.
    pub fn correction(&self) -> (f64, f64) {
        self.correction
    }

    /// One-ear steps both views showed that were not taken as faults, because the
    /// direct sound's time difference had the leader off the nose after them or had
    /// moved with them.
    pub fn moved(&self) -> u64 {
        self.moved
    }

    fn corrected(&self, s: Sense) -> Sense {
        // A level-difference cue c = 0.5 + dB/(2·span) moves by half of what the gain
        // fault moved ML − MR; the time difference is deaf to gains.
        let shift = ((self.correction.0 - self.correction.1) / 2.0) as f32;
        let values: Vec<f32> = s
            .cues
            .values()
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                if self.level_cues.get(i).copied().unwrap_or(false) {
                    (c + shift).clamp(0.0, 1.0)
                } else {
                    c
                }
            })
            .collect();
        Sense {
            left: (s.left + self.correction.0).clamp(0.0, 1.0),
            right: (s.right + self.correction.1).clamp(0.0, 1.0),
            cues: Cues::new(&values),
        }
    }

    /// Takes one tick's raw ears; returns them corrected, and the step if one was
    /// confirmed at this tick.
    ///
    /// `witness`, when given, is a second view of the same ears: the room's total field
    /// at each (its band levels) while `raw` is the leader's direct sound alone. Each view
    /// alone breaks the premise that one ear never steps by itself — the direct sound
    /// steps as a wall or the cardioid's back comes between one ear and the leader, the
    /// total field as a voice starts on one side — but a gain fault steps both, in the
    /// same ear, by the same dB, within a tick or two. Only that is taken as a fault.
    ///
    /// And it must leave the leader ahead, and unmoved, by the one cue no gain moves: the
    /// direct sound's time difference ([`MAX_AHEAD_ITD_S`], [`MAX_MOVED_ITD_S`]). A follower whose leader swings to one side while the other sounds
    /// mask the first reflections sees both views step in one ear (measured in a convoy,
    /// a robot ahead turning a corner: −4.8 dB on the left, the right within 0.1 dB, the
    /// time difference from −0.1 to −0.45 ms); corrected as a fault, such steps added up
    /// to +8.3 dB and the follower held the leader 40° off its nose. A fault taken with the
    /// leader ahead leaves the time difference near 0.
    pub fn observe(&mut self, raw: Sense, witness: Option<Witness>) -> (Sense, Option<EarStep>) {
        if self.cfg.min_step <= 0.0 {
            return (raw, None);
        }
        if let Some(w) = witness {
            self.itds.push_back(w.itd_s);
            while self.itds.len() > 2 * itd_span(&self.cfg) {
                self.itds.pop_front();
            }
        }
        let step = match witness {
            None => self.levels.see(raw, &self.cfg, self.correction),
            Some(Witness { field: (l, r), .. }) => {
                // Each view is noisier than the band levels of a room with one sound, and
                // the agreement guards against what either does alone: each may let the
                // other ear move WITNESS_SLACK times as far, the leader stand that much
                // further off balance.
                let loose = EarWatchConfig {
                    max_other: self.cfg.max_other * WITNESS_SLACK,
                    max_imbalance: self.cfg.max_imbalance * WITNESS_SLACK,
                    ..self.cfg
                };
                let mine = self.levels.see(raw, &loose, self.correction);
                let theirs = self.field.see(Sense::new(l, r), &loose, self.correction);
                let step = self.agreed(mine, theirs);
                match step.and_then(|st| self.motion(st)) {
                    Some((after, moved)) => {
                        self.moved += 1;
                        tracing::debug!(
                            "a one-ear step in both views with the time difference at \
                             {:+.2} ms, moved {:+.2} ms its way: motion, not a fault",
                            after * 1e3,
                            moved * 1e3
                        );
                        None
                    }
                    None => step,
                }
            }
        };
        let found = step.map(|(left, step)| {
            if left {
                self.correction.0 -= step;
            } else {
                self.correction.1 -= step;
            }
            EarStep {
                left,
                step,
                correction: self.correction,
            }
        });
        (self.corrected(raw), found)
    }

    /// A step the time difference shows to be motion: (its median after the step, how far
    /// it moved the way the levels did).
    fn motion(&self, (left, step): (bool, f64)) -> Option<(f64, f64)> {
        let span = itd_span(&self.cfg);
        let n = self.itds.len();
        let after = median(self.itds.range(n.saturating_sub(span)..));
        // The levels' difference rose (the left louder, or the right quieter): motion
        // would have taken the leader left, the right ear lagging more.
        let rose = left == (step > 0.0);
        let moved = if n >= 2 * span {
            let before = median(self.itds.range(..span));
            if rose {
                after - before
            } else {
                before - after
            }
        } else {
            0.0
        };
        (after.abs() > MAX_AHEAD_ITD_S || moved > MAX_MOVED_ITD_S).then_some((after, moved))
    }

    /// The levels' step when the witness confirmed the same one within its agree ticks.
    fn agreed(
        &mut self,
        mine: Option<(bool, f64)>,
        theirs: Option<(bool, f64)>,
    ) -> Option<(bool, f64)> {
        let same = |a: (bool, f64), b: (bool, f64)| {
            a.0 == b.0 && (a.1 - b.1).abs() <= AGREE_SHARE * a.1.abs().max(b.1.abs())
        };
        let agree = self.cfg.agree_ticks;
        let waiting = self.pending.take().filter(|p| p.3 <= agree);
        let matched = match (mine, theirs, waiting) {
            (Some(a), Some(b), _) if same(a, b) => Some(a),
            (Some(a), None, Some((true, l, s, _))) if same(a, (l, s)) => Some(a),
            (None, Some(b), Some((false, l, s, _))) if same((l, s), b) => Some((l, s)),
            _ => None,
        };
        if matched.is_some() {
            return matched;
        }
        self.pending = match (mine, theirs) {
            (Some((l, s)), _) => Some((false, l, s, 0)),
            (None, Some((l, s))) => Some((true, l, s, 0)),
            (None, None) => waiting.map(|(w, l, s, t)| (w, l, s, t + 1)),
        };
        None
    }
}

/// The middle value (the mean of the middle two of an even count; 0 of none).
fn median<'a>(xs: impl Iterator<Item = &'a f64>) -> f64 {
    let mut v: Vec<f64> = xs.copied().collect();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(left: f64, right: f64) -> Sense {
        Sense::new(left, right)
    }

    /// The total field at each ear, the leader's direct sound arriving at both at once.
    fn ahead(left: f64, right: f64) -> Witness {
        Witness {
            field: (left, right),
            itd_s: 0.0,
        }
    }

    fn cfg() -> EarWatchConfig {
        EarWatchConfig::from_db(3.0, 60.0, std::time::Duration::from_millis(100))
    }

    #[test]
    fn a_one_ear_step_is_confirmed_and_corrected() {
        let mut w = EarWatch::new(cfg());
        for _ in 0..5 {
            assert_eq!(w.observe(s(0.70, 0.70), None).1, None);
        }
        // −6 dB on the left, split across two ticks as it falls inside one.
        let mut steps = Vec::new();
        let mut last = s(0.0, 0.0);
        for x in [
            s(0.66, 0.70),
            s(0.60, 0.70),
            s(0.60, 0.70),
            s(0.60, 0.70),
            s(0.60, 0.701),
        ] {
            let (c, st) = w.observe(x, None);
            last = c;
            steps.extend(st);
        }
        assert_eq!(steps.len(), 1, "{steps:?}");
        assert!(steps[0].left);
        assert!((steps[0].step + 0.1).abs() < 1e-3, "{steps:?}");
        assert!((last.left - 0.70).abs() < 1e-3 && (last.right - 0.701).abs() < 1e-9);
        // And it stays corrected.
        assert!((w.observe(s(0.61, 0.71), None).0.left - 0.71).abs() < 1e-3);
    }

    /// A gain fault shifts every level difference as it shifts ML − MR: the corrected
    /// balance cue moves by half the level correction (2c − 1 is in ML − MR's units),
    /// the time difference not at all.
    #[test]
    fn a_correction_moves_the_level_cues_with_the_levels() {
        let mut w = EarWatch::new(cfg());
        w.set_cues(&[Cue::Subband, Cue::Itd]);
        let with = |l: f64, r: f64, c: f32| Sense {
            cues: Cues::new(&[c, 0.6]),
            ..s(l, r)
        };
        for _ in 0..5 {
            w.observe(with(0.70, 0.70, 0.5), None);
        }
        // The left ear 6 dB down: ML − MR and the sub-band balance both fall.
        let mut last = with(0.0, 0.0, 0.0);
        for _ in 0..5 {
            last = w.observe(with(0.60, 0.70, 0.45), None).0;
        }
        assert!((last.left - 0.70).abs() < 1e-3, "{last:?}");
        let c = last.cues.values();
        assert!(
            (c[0] - 0.5).abs() < 1e-3,
            "the balance cue corrected: {c:?}"
        );
        assert!(
            (c[1] - 0.6).abs() < 1e-6,
            "the time difference untouched: {c:?}"
        );
    }

    #[test]
    fn motion_range_changes_and_glitches_are_not_faults() {
        let mut w = EarWatch::new(cfg());
        // A turn: the ears move apart by 0.009 a tick; the leader closing: both rise.
        let mut x = s(0.70, 0.70);
        for k in 0..40 {
            x = if k < 20 {
                s(x.left + 0.0045, x.right - 0.0045)
            } else {
                s(x.left + 0.02, x.right + 0.02)
            };
            assert_eq!(w.observe(x, None).1, None, "tick {k}");
        }
        // A one-tick dropout of the left ear comes back before it is confirmed.
        let mut w = EarWatch::new(cfg());
        let seq = [
            s(0.7, 0.7),
            s(0.7, 0.7),
            s(0.7, 0.7),
            s(0.55, 0.7),
            s(0.7, 0.7),
            s(0.7, 0.7),
            s(0.7, 0.7),
        ];
        for x in seq {
            assert_eq!(w.observe(x, None).1, None);
        }
        assert_eq!(w.correction(), (0.0, 0.0));
    }

    #[test]
    fn off_balance_steps_and_a_disabled_watch_change_nothing() {
        // The leader far off to the right: the left ear near its null may swing alone.
        let mut w = EarWatch::new(cfg());
        for x in [
            s(0.3, 0.8),
            s(0.3, 0.8),
            s(0.3, 0.8),
            s(0.2, 0.8),
            s(0.2, 0.8),
        ] {
            w.observe(x, None);
        }
        for _ in 0..4 {
            assert_eq!(w.observe(s(0.2, 0.8), None).1, None);
        }
        assert_eq!(w.correction(), (0.0, 0.0));
        let mut off = EarWatch::new(EarWatchConfig::from_db(
            0.0,
            60.0,
            std::time::Duration::from_millis(100),
        ));
        for x in [
            s(0.7, 0.7),
            s(0.7, 0.7),
            s(0.6, 0.7),
            s(0.6, 0.7),
            s(0.6, 0.7),
        ] {
            assert_eq!(off.observe(x, None), (x, None));
        }
    }

    /// With a witness (the total field, while the ears take the leader's direct sound),
    /// the steps are looked for in it: the direct sound stepping in one ear alone (a wall
    /// between that ear and the leader) is no fault, and a gain fault, which steps both,
    /// is corrected in the levels the controllers take.
    #[test]
    fn a_witness_decides_what_is_a_fault() {
        let mut w = EarWatch::new(cfg());
        let field = Some(ahead(0.70, 0.70));
        for _ in 0..3 {
            w.observe(s(0.60, 0.60), field);
        }
        // The direct sound drops 6 dB at the left ear; the field holds.
        for _ in 0..5 {
            let (c, st) = w.observe(s(0.50, 0.60), field);
            assert_eq!(st, None);
            assert_eq!(c, s(0.50, 0.60));
        }
        // A voice starts on the right: the field's right ear rises 6 dB, the direct holds.
        for _ in 0..5 {
            let (c, st) = w.observe(s(0.50, 0.60), Some(ahead(0.70, 0.80)));
            assert_eq!(st, None);
            assert_eq!(c, s(0.50, 0.60));
        }
        for _ in 0..3 {
            w.observe(s(0.50, 0.60), field);
        }
        // A 6 dB gain fault in the left ear: both drop.
        let mut steps = Vec::new();
        let mut last = s(0.0, 0.0);
        for _ in 0..6 {
            let (c, st) = w.observe(s(0.40, 0.60), Some(ahead(0.60, 0.70)));
            // (the voice gone again)
            steps.extend(st);
            last = c;
        }
        assert_eq!(steps.len(), 1, "{steps:?}");
        assert!(
            steps[0].left && (steps[0].step + 0.1).abs() < 1e-3,
            "{steps:?}"
        );
        assert!((last.left - 0.50).abs() < 1e-3, "{last:?}");
    }

    /// The same step in both views is motion when the direct sound's time difference has
    /// the leader off the nose after it, or moved the way the levels did — the robot ahead
    /// swinging round a corner — and a fault when it stays where it was, whatever the two
    /// ticks in which the matched filter's window straddles the step read.
    #[test]
    fn a_step_the_time_difference_moved_with_is_motion() {
        // The left ear 6 dB down in both views (the levels' difference falls: motion would
        // have taken the leader right, the time difference down), the time difference
        // `before` over eight ticks and then tick by tick `after(k)`.
        let run = |before: f64, after: &dyn Fn(usize) -> f64| {
            let mut w = EarWatch::new(cfg());
            let at = |l: f64, r: f64, itd_s: f64| Witness {
                field: (l, r),
                itd_s,
            };
            for _ in 0..8 {
                w.observe(s(0.60, 0.60), Some(at(0.70, 0.70, before)));
            }
            let mut steps = Vec::new();
            for k in 0..6 {
                let x = w.observe(s(0.50, 0.60), Some(at(0.60, 0.70, after(k))));
                steps.extend(x.1);
            }
            (steps.len(), w.moved(), w.correction())
        };
        // (steps corrected, steps taken for motion)
        let fault = (1, 0);
        let motion = (0, 1);
        let found = |r: (usize, u64, (f64, f64))| (r.0, r.1);
        // The leader swung 0.45 ms to the right (about 30°): nothing corrected.
        let r = run(0.0, &|_| -0.45e-3);
        assert_eq!((r.0, r.1, r.2), (0, 1, (0.0, 0.0)));
        // Off the nose after it, on either side, whatever it was before; and just within.
        let a = MAX_AHEAD_ITD_S;
        assert_eq!(found(run(-1.01 * a, &|_| -1.01 * a)), motion);
        assert_eq!(found(run(1.01 * a, &|_| 1.01 * a)), motion);
        assert_eq!(found(run(0.9 * a, &|_| 0.9 * a)), fault);
        assert_eq!(found(run(-0.9 * a, &|_| -0.9 * a)), fault);
        // Moved the levels' way (down) past the bound, and within it; moved the other way
        // as far as the leader may stand off: a fault.
        let m = MAX_MOVED_ITD_S;
        assert_eq!(found(run(0.0, &|_| -1.1 * m)), motion);
        assert_eq!(found(run(0.0, &|_| -0.9 * m)), fault);
        assert_eq!(found(run(-0.9 * a, &|_| 0.9 * a)), fault);
        // A fault measured in the lab: the window straddling the step reads −0.50 and
        // −0.37 ms in two ticks, the leader ahead in the rest.
        let straddled = [0.02e-3, -0.50e-3, -0.37e-3, 0.03e-3, 0.02e-3, 0.0];
        assert_eq!(found(run(0.0, &|k| straddled[k])), fault);
    }
}
