//! The course's figures from per-tick ground truth (section 8.7 and issue 6): distance and
//! heading difference, the leader's bearing off the follower's nose, formation (distance in
//! the band *and* the leader near the nose: distance alone is blind, since the governor
//! holds it), left↔right reversals, lost, and recovery after an event.

use serde::Serialize;

use crate::core::action::Action;

/// One tick of a course run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Loop time, s.
    pub t: f64,
    /// Leader pose (x, y m; yaw rad).
    pub leader: (f64, f64, f64),
    /// Follower pose.
    pub follower: (f64, f64, f64),
    /// The action commanded.
    pub action: Action,
}

impl Tick {
    /// Leader–follower distance, m.
    pub fn distance_m(&self) -> f64 {
        (self.leader.0 - self.follower.0).hypot(self.leader.1 - self.follower.1)
    }

    /// Leader yaw minus follower yaw, wrapped to (−180, 180], deg.
    pub fn heading_diff_deg(&self) -> f64 {
        earshot_base::state::wrap_pi(self.leader.2 - self.follower.2).to_degrees()
    }

    /// The leader's angle off the follower's nose (REP-103: positive to the left), deg.
    pub fn bearing_deg(&self) -> f64 {
        let dy = self.leader.1 - self.follower.1;
        let dx = self.leader.0 - self.follower.0;
        earshot_base::state::wrap_pi(dy.atan2(dx) - self.follower.2).to_degrees()
    }
}

/// What counts as formation and as lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criteria {
    /// Distance band, m.
    pub band_m: (f64, f64),
    /// |bearing| limit, deg.
    pub bearing_deg: f64,
    /// Farther than this is lost, m.
    pub lost_m: f64,
    /// Back in formation = in formation this long without a break, s.
    pub settle_s: f64,
}

impl Default for Criteria {
    /// Formation 1–3 m with the leader within ±30° of the nose; lost beyond 6 m; recovered
    /// after 5 s unbroken in formation.
    fn default() -> Self {
        Self {
            band_m: (1.0, 3.0),
            bearing_deg: 30.0,
            lost_m: 6.0,
            settle_s: 5.0,
        }
    }
}

impl Criteria {
    /// Whether a tick is in formation.
    pub fn in_formation(&self, k: &Tick) -> bool {
        let d = k.distance_m();
        d >= self.band_m.0 && d <= self.band_m.1 && k.bearing_deg().abs() <= self.bearing_deg
    }
}

/// A run's figures: means and shares over the course (from the leader's departure).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figures {
    /// Mean distance, m.
    pub mean_distance_m: f64,
    /// Its standard deviation, m.
    pub std_distance_m: f64,
    /// Largest distance, m.
    pub max_distance_m: f64,
    /// Mean |heading difference|, deg.
    pub mean_abs_heading_diff_deg: f64,
    /// Left↔right command reversals per minute (the paper's oscillation).
    pub turn_reversals_per_min: f64,
    /// Mean |bearing| of the leader off the nose, deg.
    pub mean_abs_bearing_deg: f64,
    /// Share of ticks in formation.
    pub formation_fraction: f64,
    /// Ticks explored before the first controller (set by the caller, which knows).
    pub explore_ticks: usize,
    /// Ever farther than the lost distance during the course.
    pub lost: bool,
}

/// The figures of the ticks from `from_s` on, under `c`.
pub fn figures(ticks: &[Tick], c: &Criteria, from_s: f64) -> Figures {
    let driven: Vec<&Tick> = ticks.iter().filter(|k| k.t >= from_s).collect();
    let n = driven.len().max(1) as f64;
    let d: Vec<f64> = driven.iter().map(|k| k.distance_m()).collect();
    let mean = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let mut reversals = 0usize;
    let mut last_turn: Option<Action> = None;
    for k in &driven {
        if k.action != Action::Straight {
            if last_turn.is_some_and(|a| a != k.action) {
                reversals += 1;
            }
            last_turn = Some(k.action);
        }
    }
    let minutes = match (driven.first(), driven.last()) {
        (Some(a), Some(b)) if b.t > a.t => (b.t - a.t) / 60.0,
        _ => 0.0,
    };
    Figures {
        mean_distance_m: mean,
        std_distance_m: var.sqrt(),
        max_distance_m: d.iter().copied().fold(0.0, f64::max),
        mean_abs_heading_diff_deg: driven
            .iter()
            .map(|k| k.heading_diff_deg().abs())
            .sum::<f64>()
            / n,
        turn_reversals_per_min: if minutes > 0.0 {
            reversals as f64 / minutes
        } else {
            0.0
        },
        mean_abs_bearing_deg: driven.iter().map(|k| k.bearing_deg().abs()).sum::<f64>() / n,
        formation_fraction: driven.iter().filter(|k| c.in_formation(k)).count() as f64 / n,
        explore_ticks: 0,
        lost: d.iter().any(|x| *x > c.lost_m),
    }
}

/// Seconds from `event_s` until the follower is in formation for `settle_s` unbroken (the
/// start of that stretch), or `None` if it never is.
pub fn recovery_s(ticks: &[Tick], c: &Criteria, event_s: f64) -> Option<f64> {
    let mut since: Option<f64> = None;
    for k in ticks.iter().filter(|k| k.t >= event_s) {
        if c.in_formation(k) {
            let s = *since.get_or_insert(k.t);
            if k.t - s >= c.settle_s {
                return Some(s - event_s);
            }
        } else {
            since = None;
        }
    }
    None
}

/// Settling, tick by tick: seconds from the first tick observed until the follower is in
/// formation for `settle_s` unbroken (the start of that stretch, as [`recovery_s`] counts
/// from an event), and the share of ticks in formation from then on. A daemon sees its
/// ticks one at a time, so this keeps counts, not the ticks.
#[derive(Debug, Clone, Default)]
pub struct Settling {
    start: Option<f64>,
    /// The unbroken stretch in formation so far: its first tick's time and its ticks.
    streak: Option<(f64, u64)>,
    settled: Option<f64>,
    /// Ticks from the settled stretch's start on, and those in formation.
    after: (u64, u64),
}

impl Settling {
    /// One tick at `t`, in formation or not.
    pub fn observe(&mut self, t: f64, in_formation: bool, settle_s: f64) {
        let start = *self.start.get_or_insert(t);
        if self.settled.is_some() {
            self.after.0 += 1;
            self.after.1 += u64::from(in_formation);
            return;
        }
        if !in_formation {
            self.streak = None;
            return;
        }
        let (since, n) = self.streak.get_or_insert((t, 0));
        *n += 1;
        if t - *since >= settle_s {
            self.settled = Some(*since - start);
            self.after = (*n, *n);
        }
    }

    /// Seconds from the first tick to the settled stretch's start; `None` if it never
    /// settled.
    pub fn settle_s(&self) -> Option<f64> {
        self.settled
    }

    /// The share of ticks in formation from the settled stretch's start on.
    pub fn formation_after(&self) -> Option<f64> {
        self.settled
            .map(|_| self.after.1 as f64 / self.after.0.max(1) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(t: f64, leader: (f64, f64, f64), follower: (f64, f64, f64), a: Action) -> Tick {
        Tick {
            t,
            leader,
            follower,
            action: a,
        }
    }

    #[test]
    fn bearing_is_positive_to_the_left_and_formation_needs_it() {
        // Follower at the origin facing +x; leader 2 m ahead and 2 m to the left: 45°.
        let k = tick(0.0, (2.0, 2.0, 0.0), (0.0, 0.0, 0.0), Action::Straight);
        assert!((k.bearing_deg() - 45.0).abs() < 1e-9);
        assert!((k.distance_m() - 8f64.sqrt()).abs() < 1e-12);
        let c = Criteria::default();
        assert!(
            !c.in_formation(&k),
            "in the distance band but 45° off the nose"
        );
        let ahead = tick(0.0, (2.0, 0.3, 0.5), (0.0, 0.0, 0.0), Action::Straight);
        assert!(c.in_formation(&ahead));
        assert!((ahead.heading_diff_deg() - 0.5f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn reversals_count_left_right_changes_across_straights() {
        use Action::*;
        let acts = [
            Left, Straight, Right, Right, Straight, Straight, Left, Left, Straight,
        ];
        let ticks: Vec<Tick> = acts
            .iter()
            .enumerate()
            .map(|(i, a)| tick(i as f64 * 7.5, (2.0, 0.0, 0.0), (0.0, 0.0, 0.0), *a))
            .collect();
        // Left→Right, Right→Left: 2 reversals in 60 s.
        let f = figures(&ticks, &Criteria::default(), 0.0);
        assert!((f.turn_reversals_per_min - 2.0).abs() < 1e-9, "{f:?}");
        assert!((f.formation_fraction - 1.0).abs() < 1e-12);
        assert!(!f.lost);
    }

    #[test]
    fn recovery_is_the_start_of_an_unbroken_settled_stretch() {
        let c = Criteria::default();
        let ticks: Vec<Tick> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.1;
                // Out of formation (4 m) until 6.0 s, a blip out at 7.0 s, then in.
                let d = if t < 6.0 || (t - 7.0).abs() < 0.05 {
                    4.0
                } else {
                    2.0
                };
                tick(t, (d, 0.0, 0.0), (0.0, 0.0, 0.0), Action::Straight)
            })
            .collect();
        let r = recovery_s(&ticks, &c, 5.0).unwrap();
        assert!((r - 2.1).abs() < 1e-9, "{r}");
        assert_eq!(recovery_s(&ticks[..100], &c, 5.0), None);
    }

    /// The tick-by-tick settling says what `recovery_s` and `figures` say over the same
    /// ticks: a follower out of formation for 10 s, in for 3 s, out for 2 s, then in but for half a second.
    #[test]
    fn settling_tick_by_tick_agrees_with_the_recovery_over_all_ticks() {
        let c = Criteria::default();
        let (ahead, far) = ((2.0, 0.0, 0.0), (8.0, 0.0, 0.0));
        let ticks: Vec<Tick> = (0..400)
            .map(|i| {
                let t = 10.0 + 0.1 * i as f64;
                let out = t < 20.0 || (23.0..25.0).contains(&t) || (32.0..32.5).contains(&t);
                tick(
                    t,
                    if out { far } else { ahead },
                    (0.0, 0.0, 0.0),
                    Action::Straight,
                )
            })
            .collect();
        let mut s = Settling::default();
        for k in &ticks {
            s.observe(k.t, c.in_formation(k), c.settle_s);
        }
        let want = recovery_s(&ticks, &c, 10.0).unwrap();
        assert!((s.settle_s().unwrap() - want).abs() < 1e-9, "{s:?} {want}");
        assert!((want - 15.0).abs() < 0.05, "{want}");
        let after: Vec<Tick> = ticks
            .iter()
            .filter(|k| k.t >= 10.0 + want - 1e-9)
            .cloned()
            .collect();
        let inside = after.iter().filter(|k| c.in_formation(k)).count() as f64 / after.len() as f64;
        assert!((s.formation_after().unwrap() - inside).abs() < 1e-12);
        assert!(inside < 1.0 && inside > 0.95, "{inside}");
        let mut never = Settling::default();
        never.observe(0.0, false, c.settle_s);
        assert_eq!((never.settle_s(), never.formation_after()), (None, None));
    }
}
