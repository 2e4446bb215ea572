//! The vocabulary every part shares: what the ears say at a tick ([`Sense`]), what the
//! robot does about it ([`Action`]), and how a network reads the history ([`NetKind`]).
//! It depends on nothing, so controllers, networks and training sets all stand on it.

use serde::{Deserialize, Serialize};

/// A steering action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// Turn counter-clockwise (toward +y, the left ear's side).
    Left,
    /// Hold the heading.
    Straight,
    /// Turn clockwise.
    Right,
}

impl Action {
    /// All three, in network output order.
    pub const ALL: [Action; 3] = [Action::Left, Action::Straight, Action::Right];

    /// Output index in a network (0 left, 1 straight, 2 right).
    pub fn index(self) -> usize {
        match self {
            Action::Left => 0,
            Action::Straight => 1,
            Action::Right => 2,
        }
    }

    /// The action for an output index.
    pub fn from_index(i: usize) -> Action {
        Action::ALL[i.min(2)]
    }

    /// The mirror image: left and right swapped (the paper's mirroring, §8.3).
    pub fn mirrored(self) -> Action {
        match self {
            Action::Left => Action::Right,
            Action::Straight => Action::Straight,
            Action::Right => Action::Left,
        }
    }

    /// Lower-case name, as in memory files.
    pub fn name(self) -> &'static str {
        match self {
            Action::Left => "left",
            Action::Straight => "straight",
            Action::Right => "right",
        }
    }

    /// Turn-rate sign: +1 left (counter-clockwise), 0, −1 right.
    pub fn turn_sign(self) -> f64 {
        match self {
            Action::Left => 1.0,
            Action::Straight => 0.0,
            Action::Right => -1.0,
        }
    }
}

/// What the ears said at one tick, normalized to [0, 1] (ML, MR of the paper).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Sense {
    /// Left ear.
    pub left: f64,
    /// Right ear.
    pub right: f64,
}

impl Sense {
    /// Intensity I = (ML + MR)/2 (§8.6).
    pub fn intensity(&self) -> f64 {
        (self.left + self.right) / 2.0
    }

    /// Energy E = ML + MR (8.3).
    pub fn energy(&self) -> f64 {
        self.left + self.right
    }

    /// Ears swapped.
    pub fn mirrored(&self) -> Sense {
        Sense {
            left: self.right,
            right: self.left,
        }
    }
}

/// How a network reads the history.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetKind {
    /// Current ML, MR only (§8.5): 2 inputs.
    Reactive,
    /// The last 4 ticks (§8.6): 8 inputs, oldest first.
    Memory,
}

impl NetKind {
    /// Ticks of history the network reads.
    pub fn window(self) -> usize {
        match self {
            NetKind::Reactive => 1,
            NetKind::Memory => 4,
        }
    }

    /// Network inputs.
    pub fn inputs(self) -> usize {
        2 * self.window()
    }

    /// Hidden nodes of its network: 6 reactive, 8 memory-based (the one place that says).
    pub fn hidden(self) -> usize {
        match self {
            NetKind::Reactive => 6,
            NetKind::Memory => 8,
        }
    }

    /// Its lower-case name, as in config files, flags and controller names.
    pub fn name(self) -> &'static str {
        match self {
            NetKind::Reactive => "reactive",
            NetKind::Memory => "memory",
        }
    }

    /// The network inputs for a history (oldest first); a short history repeats its
    /// oldest tick, as if the ears had held it.
    pub fn inputs_from(self, history: &[Sense], out: &mut [f32]) {
        let w = self.window();
        for k in 0..w {
            // k = 0 is the oldest of the window.
            let back = w - 1 - k;
            let s = if history.is_empty() {
                Sense::default()
            } else {
                history[history
                    .len()
                    .saturating_sub(1 + back)
                    .min(history.len() - 1)]
            };
            out[2 * k] = s.left as f32;
            out[2 * k + 1] = s.right as f32;
        }
    }
}

impl std::str::FromStr for NetKind {
    type Err = String;

    /// The kind by name, as flags give it (config files go through serde).
    fn from_str(s: &str) -> Result<NetKind, String> {
        match s {
            "reactive" => Ok(NetKind::Reactive),
            "memory" => Ok(NetKind::Memory),
            _ => Err(format!("unknown network kind {s:?}: reactive or memory")),
        }
    }
}
