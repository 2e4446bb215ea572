//! Controllers: what to do next from the recent ear history (paper §8.3–8.6).
//!
//! Every controller sees the same thing — the normalized ear values of the last ticks,
//! oldest first — and returns one of three steering actions. Forward speed is not theirs to
//! choose: the [`SpeedGovernor`] sets it from the intensity, for all of them alike.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::action::{Action, NetKind, Sense};
use super::learn::ffnn::Ffnn;

/// Decides the next action from the recent ear history.
pub trait Controller: Send {
    /// `history` holds the latest ticks, oldest first, the current one last (never empty
    /// when called by the runtime). `previous` is the action taken at the last tick.
    fn decide(&mut self, history: &[Sense], previous: Action) -> Action;
    /// A short name for logs and telemetry.
    fn name(&self) -> String;
    /// How many ticks of history it reads.
    fn history_len(&self) -> usize {
        1
    }
    /// Forward speed, m/s, given the governor's: the governor's, unless the controller
    /// knows better (the course's oracle knows the true range).
    fn speed_m_s(&mut self, governor: f64) -> f64 {
        governor
    }
    /// Called before [`Controller::decide`] on a tick at which the base reports its wheels
    /// stalled or a bumper pressed (a wall, another robot): the last command did not move
    /// it. Returns whether the controller moves away by itself; if not, the runtime holds
    /// its forward speed at 0 for [`BUMP_HOLD_S`] (turning only), so that it does not press
    /// on against what stopped it.
    fn blocked(&mut self) -> bool {
        false
    }
}

/// No controller: the robot stands (`run --no-controller`), moved only by teleop.
#[derive(Debug, Clone, Default)]
pub struct Stand;

impl Controller for Stand {
    fn decide(&mut self, _history: &[Sense], _previous: Action) -> Action {
        Action::Straight
    }

    fn name(&self) -> String {
        "none".into()
    }

    fn speed_m_s(&mut self, _governor: f64) -> f64 {
        0.0
    }
}

/// The paper's baseline (Braitenberg): turn toward the louder ear outside a dead zone
/// (toward the side the first direction cue gives, when the hearing gives cues).
#[derive(Debug, Clone)]
pub struct Classic {
    /// |ML − MR| at or below which it goes straight.
    pub dead_zone: f64,
}

impl Controller for Classic {
    fn decide(&mut self, history: &[Sense], _previous: Action) -> Action {
        let Some(s) = history.last() else {
            return Action::Straight;
        };
        // The same direction the learners are shown: the first configured cue, else the
        // levels' balance.
        let d = s.direction();
        if d > self.dead_zone {
            Action::Left
        } else if -d > self.dead_zone {
            Action::Right
        } else {
            Action::Straight
        }
    }

    fn name(&self) -> String {
        format!("classic(dead_zone={})", self.dead_zone)
    }
}

/// The random-but-purposeful explorer (§8.3): goes straight when both ears rise and are
/// close (8.1), keeps its action while either ear rises (8.2), else picks at random.
#[derive(Debug, Clone)]
pub struct Explorer {
    /// The closeness factor f of (8.1): straight when Little·f ≥ Big (e.g. 1.05).
    pub f: f64,
    /// With the ears close (Little·f ≥ Big) but not both rising, pick at random instead
    /// of keeping the action by (8.2). Standing beside a waiting leader (the governor
    /// holds it), the paper's explorer turns in place and one ear always rises, so (8.2)
    /// spins it through the leader's direction in a few ticks and it never goes straight
    /// there: the memory then holds almost nothing of the one place a follower lives.
    pub pick_when_close: bool,
    /// Stand (no forward speed) while the intensity is below what it was
    /// `stand_after_falling` ticks ago; 0 never. Beside a waiting leader a free explorer
    /// drives off: with omni ears turning changes nothing, so (8.2) follows the noise and
    /// the governor, seeing the leader fade, drives it on at full speed (40 m in 180 s).
    pub stand_after_falling: usize,
    falling: bool,
    /// A random pick is held for 1 to `hold_ticks` ticks (uniformly); 1 re-picks every
    /// tick, as the paper's explorer does.
    pub hold_ticks: usize,
    holding: usize,
    /// Blocked by a wall: the next pick is a turn, held [`WALL_TURN_S`].
    turn_away: bool,
    /// [`WALL_TURN_S`] in ticks.
    wall_turn_ticks: usize,
    /// Ticks left of a turn away from a wall, and which.
    wall_turn: (usize, Action),
    rng: ChaCha8Rng,
}

/// How long a blocked explorer holds its turn away from the wall, s (at the paper's
/// 30 °/s: 90°, enough to drive along the wall instead of into it).
pub const WALL_TURN_S: f64 = 3.0;

/// How long a blocked controller that does not turn away by itself is held at no forward
/// speed (turning only), s. A trained network following a robot it cannot tell is touching
/// (its speaker heard from the side, as from a metre) crept on at the governor's speed and
/// pressed against it every other tick for 750 s; held, it tries again once per hold.
pub const BUMP_HOLD_S: f64 = 2.0;

/// The robust explorer holds a random pick for up to this long, s: with omni ears every
/// bearing is "close" and each tick a fresh pick, so turns never lasted the horizon that
/// judges them, and no turn was ever learned.
pub const ROBUST_HOLD_S: f64 = 0.8;

/// The robust explorer stands while the intensity is below what it was this long ago, s.
pub const ROBUST_STAND_AFTER_FALLING_S: f64 = 0.5;

impl Explorer {
    /// The paper's explorer with factor `f`, seeded, in a loop ticking every `tick`: it
    /// picks afresh every tick, as the paper's does.
    pub fn new(f: f64, seed: u64, tick: std::time::Duration) -> Self {
        Self {
            f,
            pick_when_close: false,
            stand_after_falling: 0,
            falling: false,
            hold_ticks: 1,
            holding: 0,
            turn_away: false,
            wall_turn_ticks: crate::core::ticks(WALL_TURN_S, tick).max(1),
            wall_turn: (0, Action::Straight),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The robust variant (see [`Explorer::pick_when_close`]), its holds in seconds.
    pub fn robust(f: f64, seed: u64, tick: std::time::Duration) -> Self {
        Self {
            pick_when_close: true,
            stand_after_falling: crate::core::ticks(ROBUST_STAND_AFTER_FALLING_S, tick),
            hold_ticks: crate::core::ticks(ROBUST_HOLD_S, tick).max(1),
            ..Self::new(f, seed, tick)
        }
    }

    /// Ticks a blocked explorer holds its turn away from the wall.
    pub fn wall_turn_ticks(&self) -> usize {
        self.wall_turn_ticks
    }
}

impl Controller for Explorer {
    fn decide(&mut self, history: &[Sense], previous: Action) -> Action {
        if std::mem::take(&mut self.turn_away) {
            let side = [Action::Left, Action::Right][self.rng.gen_range(0..2)];
            self.wall_turn = (self.wall_turn_ticks, side);
        }
        if self.wall_turn.0 > 0 {
            self.wall_turn.0 -= 1;
            return self.wall_turn.1;
        }
        let n = history.len();
        let k = self.stand_after_falling;
        self.falling =
            k > 0 && n > k && history[n - 1].intensity() < history[n - 1 - k].intensity();
        if n >= 2 {
            let (now, before) = (history[n - 1], history[n - 2]);
            let left_up = now.left > before.left;
            let right_up = now.right > before.right;
            let big = now.left.max(now.right);
            let little = now.left.min(now.right);
            // (8.1) C_Straight.
            if left_up && right_up && little * self.f >= big {
                return Action::Straight;
            }
            // (8.2) C_Nochange.
            let close = little * self.f >= big;
            if (left_up || right_up) && !(self.pick_when_close && close) {
                return previous;
            }
        }
        // Neither: a random choice from {left, straight, right}, held a few ticks by the
        // robust explorer so that its turns last long enough to be judged.
        if self.holding > 0 {
            self.holding -= 1;
            return previous;
        }
        if self.hold_ticks > 1 {
            self.holding = self.rng.gen_range(0..self.hold_ticks);
        }
        Action::ALL[self.rng.gen_range(0..3)]
    }

    fn name(&self) -> String {
        if self.pick_when_close {
            format!("explore-robust(f={})", self.f)
        } else {
            format!("explore(f={})", self.f)
        }
    }

    fn history_len(&self) -> usize {
        2.max(self.stand_after_falling + 1)
    }

    fn blocked(&mut self) -> bool {
        // Pushing into a wall teaches nothing: turn away, once per contact.
        if self.wall_turn.0 == 0 {
            self.turn_away = true;
        }
        true
    }

    fn speed_m_s(&mut self, governor: f64) -> f64 {
        if self.falling {
            0.0
        } else {
            governor
        }
    }
}

/// A trained network as a controller.
#[derive(Debug, Clone)]
pub struct Neural {
    /// The network.
    pub net: Ffnn,
    /// How it reads the history.
    pub kind: NetKind,
    /// A name (controller id) for telemetry.
    pub id: String,
    /// Ticks between the readings it reads (its training's `reading_stride`).
    pub stride: usize,
    buf: Vec<f32>,
}

impl Neural {
    /// Wraps a network that reads every tick (trained at 100 ms).
    pub fn new(net: Ffnn, kind: NetKind, id: impl Into<String>) -> Self {
        Self {
            buf: vec![0.0; net.inputs],
            net,
            kind,
            id: id.into(),
            stride: 1,
        }
    }

    /// A trained controller's network, reading the history as it was trained to.
    pub fn of(c: &crate::core::learn::train::ControllerFile, id: impl Into<String>) -> Self {
        Self {
            stride: c.options.reading_stride.max(1),
            ..Self::new(c.network.clone(), c.kind, id)
        }
    }

    /// The same network reading every `stride` ticks.
    pub fn reading_every(mut self, stride: usize) -> Self {
        self.stride = stride.max(1);
        self
    }
}

impl Controller for Neural {
    fn decide(&mut self, history: &[Sense], _previous: Action) -> Action {
        self.kind.inputs_from(history, self.stride, &mut self.buf);
        self.net.decide(&self.buf)
    }

    fn name(&self) -> String {
        self.id.clone()
    }

    fn history_len(&self) -> usize {
        (self.kind.window() - 1) * self.stride + 1
    }
}

/// Forward speed from intensity, shared by every controller: full speed while the leader
/// is far (I below `far`), slowing linearly to a stop at `stop` (the top of the band), and
/// standing above it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpeedGovernor {
    /// Cruise speed, m/s.
    pub max_speed_m_s: f64,
    /// Intensity below which it drives at full speed.
    pub far: f64,
    /// Intensity at and above which it stands.
    pub stop: f64,
}

impl SpeedGovernor {
    /// Forward speed for intensity `i`, m/s.
    pub fn speed(&self, i: f64) -> f64 {
        if !i.is_finite() {
            return 0.0;
        }
        let span = (self.stop - self.far).max(1e-9);
        self.max_speed_m_s * ((self.stop - i) / span).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: std::time::Duration = std::time::Duration::from_millis(100);

    fn s(left: f64, right: f64) -> Sense {
        Sense::new(left, right)
    }

    #[test]
    fn explorer_rule_8_1_at_its_f_boundary() {
        let mut e = Explorer::new(1.05, 1, TICK);
        // Both rise; Little·f = 0.50·1.05 = 0.525 ≥ Big 0.525: straight.
        assert_eq!(
            e.decide(&[s(0.4, 0.4), s(0.525, 0.5)], Action::Left),
            Action::Straight
        );
        // Just beyond the boundary it is not (8.1) but (8.2): keep the previous action.
        assert_eq!(
            e.decide(&[s(0.4, 0.4), s(0.526, 0.5)], Action::Left),
            Action::Left
        );
    }

    #[test]
    fn explorer_rule_8_2_keeps_the_action_while_either_ear_rises() {
        let mut e = Explorer::new(1.05, 1, TICK);
        assert_eq!(
            e.decide(&[s(0.5, 0.5), s(0.6, 0.4)], Action::Right),
            Action::Right
        );
        assert_eq!(
            e.decide(&[s(0.5, 0.5), s(0.4, 0.6)], Action::Left),
            Action::Left
        );
    }

    #[test]
    fn the_robust_explorer_picks_afresh_near_balance_holds_its_picks_and_stands_when_fading() {
        // Close ears (0.80/0.79 < f = 1.05), the left rising: the paper keeps turning right
        // by (8.2); the robust one picks at random instead, and holds each pick a while.
        let h = [s(0.78, 0.79), s(0.80, 0.79)];
        let mut paper = Explorer::new(1.05, 5, TICK);
        assert!((0..50).all(|_| paper.decide(&h, Action::Right) == Action::Right));
        let mut robust = Explorer::robust(1.05, 5, TICK);
        let mut prev = Action::Right;
        let mut picks = Vec::new();
        for _ in 0..300 {
            prev = robust.decide(&h, prev);
            picks.push(prev);
        }
        for a in Action::ALL {
            assert!(picks.contains(&a), "{a:?} never picked");
        }
        // Held: far fewer changes than fresh picks every tick (2/3 of ticks would change).
        let changes = picks.windows(2).filter(|w| w[0] != w[1]).count();
        assert!(changes < 100, "{changes} changes in 300 ticks");
        // Fading (the level below what it was 5 ticks ago): no forward speed; else the
        // governor's.
        let fading: Vec<Sense> = (0..8).map(|k| s(0.8 - 0.01 * k as f64, 0.8)).collect();
        robust.decide(&fading, Action::Straight);
        assert_eq!(robust.speed_m_s(0.3), 0.0);
        let rising: Vec<Sense> = (0..8).map(|k| s(0.7 + 0.01 * k as f64, 0.7)).collect();
        robust.decide(&rising, Action::Straight);
        assert_eq!(robust.speed_m_s(0.3), 0.3);
        // The paper's explorer always drives at the governor's speed.
        paper.decide(&fading, Action::Straight);
        assert_eq!(paper.speed_m_s(0.3), 0.3);
    }

    #[test]
    fn explorer_otherwise_picks_at_random_and_is_seeded() {
        let run = |seed| {
            let mut e = Explorer::new(1.05, seed, TICK);
            (0..300)
                .map(|_| e.decide(&[s(0.5, 0.5), s(0.4, 0.4)], Action::Straight))
                .collect::<Vec<_>>()
        };
        let a = run(3);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
        for act in Action::ALL {
            let n = a.iter().filter(|&&x| x == act).count();
            assert!((70..130).contains(&n), "{act:?}: {n}");
        }
    }

    #[test]
    fn classic_turns_toward_the_louder_ear_outside_its_dead_zone() {
        let mut c = Classic { dead_zone: 0.02 };
        assert_eq!(c.decide(&[s(0.53, 0.5)], Action::Straight), Action::Left);
        assert_eq!(c.decide(&[s(0.5, 0.53)], Action::Straight), Action::Right);
        assert_eq!(
            c.decide(&[s(0.51, 0.5)], Action::Straight),
            Action::Straight
        );
    }

    #[test]
    fn governor_slows_to_a_stop_at_the_top_of_the_band() {
        let g = SpeedGovernor {
            max_speed_m_s: 0.4,
            far: 0.5,
            stop: 0.7,
        };
        assert_eq!(g.speed(0.3), 0.4);
        assert!((g.speed(0.6) - 0.2).abs() < 1e-12);
        assert_eq!(g.speed(0.8), 0.0);
        assert_eq!(g.speed(f64::NAN), 0.0);
    }

    #[test]
    fn memory_inputs_are_oldest_first_and_padded() {
        let mut buf = [0f32; 8];
        NetKind::Memory.inputs_from(&[s(0.1, 0.2), s(0.3, 0.4)], 1, &mut buf);
        assert_eq!(buf, [0.1, 0.2, 0.1, 0.2, 0.1, 0.2, 0.3, 0.4]);
        let mut buf = [0f32; 2];
        NetKind::Reactive.inputs_from(&[s(0.1, 0.2), s(0.3, 0.4)], 1, &mut buf);
        assert_eq!(buf, [0.3, 0.4]);
    }
}
