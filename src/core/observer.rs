//! The goal observer (§8.3, assumption 2): is the follower where it wants to be? Over a
//! sliding window of ticks, the share with the intensity inside its band and the ears
//! balanced within a tolerance. It fires when the share falls below a threshold, re-arms
//! only once the share has climbed a hysteresis above it, and stays quiet for a refractory
//! time after firing; a follower still failing `refire_s` after an alarm is given another.
//! Its window starts afresh whenever a controller takes over ([`Observer::restart`]).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::core::action::Sense;

/// Observer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// The sliding window, s (in ticks: [`crate::core::ticks`] of the loop's period).
    pub window_s: f64,
    /// The intensity band of "in formation" (I = (ML+MR)/2).
    pub band: (f64, f64),
    /// |ML − MR| within this counts as balanced; match it to the ears' noise and the
    /// controller's own straight zone, or it fires on a healthy follower.
    pub balance_tolerance: f64,
    /// Fire when the in-goal share falls below this.
    pub threshold: f64,
    /// Re-arm once the share is back above threshold + hysteresis.
    pub hysteresis: f64,
    /// No second firing within this time, s.
    pub refractory_s: f64,
    /// Still below the threshold this long after firing (never having re-armed): fire
    /// again, s; 0 never. A follower whose retrain did not bring it back — lost, driving
    /// on with the leader behind it — would otherwise never be given another.
    pub refire_s: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            window_s: 10.0,
            band: (0.35, 0.75),
            balance_tolerance: 0.05,
            // 0.4: at 0.5 a healthy follower dipped below it in a corner on one of twelve
            // noise seeds (`earshot run --fast --json --blank --seed N`, N = 1–12: seed 6
            // fired four times and retrained itself worse); at 0.4 none fired, and a wrong
            // controller still fires within 10 s. (A 20 s window also silenced seed 6 but
            // let a wrong controller stray 11.6 m before it fired.)
            threshold: 0.4,
            hysteresis: 0.1,
            refractory_s: 60.0,
            refire_s: 60.0,
        }
    }
}

/// The observer's state.
#[derive(Debug, Clone)]
pub struct Observer {
    cfg: ObserverConfig,
    window_ticks: usize,
    window: VecDeque<bool>,
    in_goal: usize,
    armed: bool,
    last_fired_s: Option<f64>,
}

impl Observer {
    /// A fresh, armed observer for a loop ticking every `tick`.
    pub fn new(cfg: ObserverConfig, tick: std::time::Duration) -> Self {
        let window_ticks = crate::core::ticks(cfg.window_s, tick).max(1);
        Self {
            window: VecDeque::with_capacity(window_ticks),
            window_ticks,
            cfg,
            in_goal: 0,
            armed: true,
            last_fired_s: None,
        }
    }

    /// The settings.
    pub fn config(&self) -> &ObserverConfig {
        &self.cfg
    }

    /// Ticks in the sliding window.
    pub fn window_ticks(&self) -> usize {
        self.window_ticks
    }

    /// Whether a tick meets the goal.
    pub fn in_goal(&self, s: &Sense) -> bool {
        let i = s.intensity();
        i >= self.cfg.band.0
            && i <= self.cfg.band.1
            && (s.left - s.right).abs() <= self.cfg.balance_tolerance
    }

    /// The in-goal share over the window (1.0 until the first tick).
    pub fn score(&self) -> f64 {
        if self.window.is_empty() {
            1.0
        } else {
            self.in_goal as f64 / self.window.len() as f64
        }
    }

    /// Starts the window afresh: a controller that has just taken over is judged on its own
    /// ticks, not on those of the one before it (or of the exploration before the first
    /// training), so it cannot be fired on before it has driven a whole window. Whether it
    /// is armed and when it last fired stay as they were.
    pub fn restart(&mut self) {
        self.window.clear();
        self.in_goal = 0;
    }

    /// Takes one tick at time `t_s`; returns true when the observer fires (learning is due).
    pub fn observe(&mut self, s: &Sense, t_s: f64) -> bool {
        let ok = self.in_goal(s);
        if self.window.len() == self.window_ticks && self.window.pop_front() == Some(true) {
            self.in_goal -= 1;
        }
        self.window.push_back(ok);
        if ok {
            self.in_goal += 1;
        }
        let score = self.score();
        if !self.armed && score >= self.cfg.threshold + self.cfg.hysteresis {
            self.armed = true;
        }
        let full = self.window.len() >= self.window_ticks;
        let quiet = self
            .last_fired_s
            .is_some_and(|t| t_s - t < self.cfg.refractory_s);
        let still_failing = !self.armed
            && self.cfg.refire_s > 0.0
            && self
                .last_fired_s
                .is_some_and(|t| t_s - t >= self.cfg.refire_s);
        if full && (self.armed || still_failing) && !quiet && score < self.cfg.threshold {
            self.armed = false;
            self.last_fired_s = Some(t_s);
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: std::time::Duration = std::time::Duration::from_millis(100);

    fn good() -> Sense {
        Sense::new(0.5, 0.52)
    }

    fn bad() -> Sense {
        Sense::new(0.2, 0.5)
    }

    fn cfg() -> ObserverConfig {
        ObserverConfig {
            window_s: 1.0,
            threshold: 0.5,
            refractory_s: 5.0,
            ..ObserverConfig::default()
        }
    }

    #[test]
    fn fires_when_the_share_falls_below_the_threshold() {
        let mut o = Observer::new(cfg(), TICK);
        let mut t = 0.0;
        for _ in 0..10 {
            assert!(!o.observe(&good(), t));
            t += 0.1;
        }
        // Five bad ticks: share 0.5, not below; the sixth makes it 0.4.
        for _ in 0..5 {
            assert!(!o.observe(&bad(), t));
            t += 0.1;
        }
        assert!(o.observe(&bad(), t));
        assert!(o.score() < 0.5);
    }

    #[test]
    fn a_follower_still_failing_is_given_another_alarm_after_refire_s() {
        let run = |refire_s: f64| {
            let mut o = Observer::new(ObserverConfig { refire_s, ..cfg() }, TICK);
            let mut fired = Vec::new();
            for k in 0..300 {
                let t = k as f64 * 0.1;
                if o.observe(&bad(), t) {
                    fired.push(t);
                }
            }
            fired
        };
        // Bad throughout, 30 s: the first alarm at the 10th tick, then one every 8 s.
        let f = run(8.0);
        assert_eq!(f.len(), 4, "{f:?}");
        assert!((f[0] - 0.9).abs() < 1e-9);
        for w in f.windows(2) {
            assert!((w[1] - w[0] - 8.0).abs() < 0.15, "{f:?}");
        }
        // 0: one alarm, and never another without recovering first.
        assert_eq!(run(0.0).len(), 1);
    }

    #[test]
    fn hysteresis_and_refractory_time_stop_a_second_alarm() {
        let mut o = Observer::new(cfg(), TICK);
        let mut fired = Vec::new();
        let mut t = 0.0;
        let mut feed = |o: &mut Observer, s: Sense, n: usize, t: &mut f64| {
            for _ in 0..n {
                if o.observe(&s, *t) {
                    fired.push(*t);
                }
                *t += 0.1;
            }
        };
        feed(&mut o, bad(), 10, &mut t); // fires once at the 10th tick
                                         // Back to a 0.5 share only: not re-armed (needs 0.6), so no new alarm after.
        feed(&mut o, good(), 5, &mut t);
        feed(&mut o, bad(), 3, &mut t);
        assert_eq!(fired.len(), 1, "{fired:?}");
        // Fully recovered (re-armed), then lost again within the refractory time: quiet.
        let mut o2 = Observer::new(cfg(), TICK);
        let mut t2 = 0.0;
        let mut f2 = 0;
        for (s, n) in [(bad(), 10), (good(), 10), (bad(), 10)] {
            for _ in 0..n {
                f2 += usize::from(o2.observe(&s, t2));
                t2 += 0.1;
            }
        }
        assert_eq!(f2, 1, "second alarm 2 s after the first is refractory");
        // After the refractory time it may fire again.
        for (s, n) in [(good(), 40), (bad(), 10)] {
            for _ in 0..n {
                f2 += usize::from(o2.observe(&s, t2));
                t2 += 0.1;
            }
        }
        assert_eq!(f2, 2);
    }

    /// A controller that has just taken over is judged on its own ticks: after a restart
    /// the observer fires only once a whole window of them falls short, where without one
    /// the ticks before (the last controller's, the exploration's) fire it at once.
    #[test]
    fn a_restarted_window_judges_only_the_ticks_after_it() {
        let mut o = Observer::new(cfg(), TICK);
        let mut t = 0.0;
        for _ in 0..10 {
            assert!(!o.observe(&good(), t));
            t += 0.1;
        }
        for _ in 0..4 {
            assert!(!o.observe(&bad(), t));
            t += 0.1;
        }
        let mut kept = o.clone();
        o.restart();
        assert_eq!(o.score(), 1.0);
        let first_alarm = |o: &mut Observer, mut t: f64| {
            (1..=20).find(|_| {
                let fired = o.observe(&bad(), t);
                t += 0.1;
                fired
            })
        };
        // Without the restart: the sixth bad tick of the window (share 0.4) fires.
        assert_eq!(first_alarm(&mut kept, t), Some(2));
        // With it: only the tenth bad tick fills a window, all of it bad.
        assert_eq!(first_alarm(&mut o, t), Some(10));
    }
}
