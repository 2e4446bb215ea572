//! Out of earshot: the leader's tone has fallen so far below the formation band that the
//! follower no longer hears where it is, and the robot stands rather than drive on blind.
//!
//! Why it is needed: the speed governor reads "quiet" as "far" and drives at full speed, so
//! a follower that has lost its leader — the leader's speaker off or blocked, a network
//! that drove off with the leader behind it — crosses the room at its top speed in
//! whatever direction the noise picks (a network that drove off in the course's `backward`
//! went 74 m in 180 s).
//! While it stands it may still turn as its controller says, so with directional ears it
//! can find the leader's side again; it drives on once the louder ear is back above the
//! floor by a margin.

/// Settings, on the controllers' normalized scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HearingConfig {
    /// The leader is out of earshot while the louder ear stays below this level; `None`
    /// never.
    pub floor: Option<f64>,
    /// Ticks below the floor before the robot stands (a dip in a corner is not a loss).
    pub hold_ticks: usize,
    /// Heard again once the louder ear is this far above the floor.
    pub margin: f64,
}

impl HearingConfig {
    /// `below_db` under the observer band's `band_floor` on a scale whose 1.0 spans
    /// `span_db` (0 dB: off), held for `hold_ticks`; heard again 1 dB above the floor.
    pub fn from_db(band_floor: f64, below_db: f64, span_db: f64, hold_ticks: usize) -> Self {
        let per_db = if span_db > 0.0 { 1.0 / span_db } else { 0.0 };
        Self {
            floor: (below_db > 0.0 && per_db > 0.0).then_some(band_floor - below_db * per_db),
            hold_ticks: hold_ticks.max(1),
            margin: per_db,
        }
    }
}

/// A change of state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// The leader went out of earshot: stand.
    Lost,
    /// Heard again: drive on.
    Heard,
}

/// The watch's state.
#[derive(Debug, Clone)]
pub struct Hearing {
    cfg: HearingConfig,
    below: usize,
    lost: bool,
}

impl Hearing {
    /// A watch that starts hearing the leader.
    pub fn new(cfg: HearingConfig) -> Self {
        Self {
            cfg,
            below: 0,
            lost: false,
        }
    }

    /// Whether the leader is out of earshot now.
    pub fn lost(&self) -> bool {
        self.lost
    }

    /// Takes one tick's louder-ear level; reports a change of state.
    pub fn observe(&mut self, louder: f64) -> Option<Change> {
        let floor = self.cfg.floor?;
        if self.lost {
            if louder >= floor + self.cfg.margin {
                self.lost = false;
                self.below = 0;
                return Some(Change::Heard);
            }
            return None;
        }
        // NaN counts as below: a reading that says nothing is not a leader heard.
        if louder >= floor {
            self.below = 0;
            return None;
        }
        self.below += 1;
        if self.below >= self.cfg.hold_ticks {
            self.lost = true;
            return Some(Change::Lost);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> HearingConfig {
        // Band floor 0.5, 6 dB below it on a 60 dB span: 0.4; three ticks; 1 dB = 0.0167.
        HearingConfig::from_db(0.5, 6.0, 60.0, 3)
    }

    #[test]
    fn stands_after_the_hold_below_the_floor_and_drives_on_above_it_by_the_margin() {
        let c = cfg();
        assert!((c.floor.unwrap() - 0.4).abs() < 1e-12);
        let mut h = Hearing::new(c);
        // A two-tick dip is not a loss.
        assert_eq!(h.observe(0.39), None);
        assert_eq!(h.observe(0.39), None);
        assert_eq!(h.observe(0.45), None);
        assert!(!h.lost());
        // Three ticks below: lost on the third.
        assert_eq!(h.observe(0.3), None);
        assert_eq!(h.observe(f64::NAN), None);
        assert_eq!(h.observe(0.3), Some(Change::Lost));
        assert!(h.lost());
        // Back just above the floor is not enough; above it by 1 dB is.
        assert_eq!(h.observe(0.41), None);
        assert!(h.lost());
        assert_eq!(h.observe(0.42), Some(Change::Heard));
        assert!(!h.lost());
    }

    #[test]
    fn zero_db_turns_it_off() {
        let mut h = Hearing::new(HearingConfig::from_db(0.5, 0.0, 60.0, 3));
        assert!((0..100).all(|_| h.observe(0.0).is_none()));
        assert!(!h.lost());
    }
}
