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

/// A direction cue the hearing can give the controllers beside ML, MR: it lives in the
/// hearing front end, which computes it (`earshot_ears::hearing`).
pub use earshot_ears::Cue;

/// Most direction cues a tick carries beside ML, MR (each cue once).
pub const MAX_CUES: usize = Cue::ALL.len();

/// A tick's direction cues beyond ML, MR, in the configured order (none: the paper's
/// inputs). Fixed-size so a [`Sense`] stays `Copy` in the loop's history.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cues {
    n: u8,
    v: [f32; MAX_CUES],
}

impl Cues {
    /// These values (at most [`MAX_CUES`]; more are dropped).
    pub fn new(values: &[f32]) -> Cues {
        let mut c = Cues::default();
        for &x in values.iter().take(MAX_CUES) {
            c.v[c.n as usize] = x;
            c.n += 1;
        }
        c
    }

    /// The values, in order.
    pub fn values(&self) -> &[f32] {
        &self.v[..self.n as usize]
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    /// None: the paper's inputs.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The mirror image (ears swapped): every cue's side flips about 0.5.
    pub fn mirrored(&self) -> Cues {
        let mut c = *self;
        for x in &mut c.v[..c.n as usize] {
            *x = 1.0 - *x;
        }
        c
    }
}

impl Serialize for Cues {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.values().serialize(s)
    }
}

impl<'de> Deserialize<'de> for Cues {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Cues, D::Error> {
        let v = Vec::<f32>::deserialize(d)?;
        if v.len() > MAX_CUES {
            return Err(serde::de::Error::custom(format!(
                "{} cues, at most {MAX_CUES}",
                v.len()
            )));
        }
        Ok(Cues::new(&v))
    }
}

/// What the ears said at one tick, normalized to [0, 1] (ML, MR of the paper), and the
/// direction cues the hearing adds when configured.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Sense {
    /// Left ear.
    pub left: f64,
    /// Right ear.
    pub right: f64,
    /// Direction cues beyond the levels (`[ears] cues`; none by default).
    #[serde(default, skip_serializing_if = "Cues::is_empty")]
    pub cues: Cues,
}

impl Sense {
    /// The paper's two levels, no further cues.
    pub fn new(left: f64, right: f64) -> Sense {
        Sense {
            left,
            right,
            cues: Cues::default(),
        }
    }

    /// Intensity I = (ML + MR)/2 (§8.6).
    pub fn intensity(&self) -> f64 {
        (self.left + self.right) / 2.0
    }

    /// Energy E = ML + MR (8.3).
    pub fn energy(&self) -> f64 {
        self.left + self.right
    }

    /// Ears swapped, cues flipped.
    pub fn mirrored(&self) -> Sense {
        Sense {
            left: self.right,
            right: self.left,
            cues: self.cues.mirrored(),
        }
    }

    /// The direction the ears give, in ML − MR's units: the first cue's (2c − 1, which for
    /// the balance cues is their dB over the span, as ML − MR is) when there is one, else
    /// ML − MR.
    pub fn direction(&self) -> f64 {
        match self.cues.values().first() {
            Some(&c) => 2.0 * f64::from(c) - 1.0,
            None => self.left - self.right,
        }
    }

    /// Appends this tick's network inputs: ML, MR, then the cues.
    pub fn push_features(&self, out: &mut Vec<f32>) {
        out.push(self.left as f32);
        out.push(self.right as f32);
        out.extend_from_slice(self.cues.values());
    }
}

/// The layout of a network's inputs: per tick ML, MR and then `cues` cue values, ticks
/// oldest first. Mirroring and level shifts act on these positions alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Values per tick: 2 + cues.
    pub width: usize,
}

impl Layout {
    /// ML, MR and `cues` cues a tick.
    pub fn with_cues(cues: usize) -> Layout {
        Layout { width: 2 + cues }
    }

    /// The mirror image of `inputs`: ears swapped and cues flipped, tick by tick.
    pub fn mirrored(&self, inputs: &[f32]) -> Vec<f32> {
        inputs
            .chunks(self.width)
            .flat_map(|t| {
                let (levels, cues) = t.split_at(2.min(t.len()));
                levels
                    .iter()
                    .rev()
                    .copied()
                    .chain(cues.iter().map(|c| 1.0 - c))
                    .collect::<Vec<f32>>()
            })
            .collect()
    }

    /// `inputs` with `c` added to the levels (ML, MR) only: a range change moves both
    /// ears' levels and leaves a balance as it is. None when a level leaves [0, 1].
    pub fn shifted(&self, inputs: &[f32], c: f32) -> Option<Vec<f32>> {
        let mut out = inputs.to_vec();
        for t in out.chunks_mut(self.width) {
            for x in t.iter_mut().take(2) {
                *x += c;
                if !(0.0..=1.0).contains(x) {
                    return None;
                }
            }
        }
        Some(out)
    }
}

/// How a network reads the history.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetKind {
    /// Current ML, MR only (§8.5): 2 inputs.
    Reactive,
    /// The last 4 readings (§8.6; [`crate::core::READING_S`] apart): 8 inputs, oldest
    /// first.
    Memory,
}

impl NetKind {
    /// Readings of history the network reads (a reading every
    /// [`crate::core::reading_stride`] ticks).
    pub fn window(self) -> usize {
        match self {
            NetKind::Reactive => 1,
            NetKind::Memory => 4,
        }
    }

    /// Network inputs with the paper's ML, MR alone.
    pub fn inputs(self) -> usize {
        self.inputs_with(0)
    }

    /// Network inputs with `cues` cues a tick beside ML, MR.
    pub fn inputs_with(self, cues: usize) -> usize {
        (2 + cues) * self.window()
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

    /// The network inputs for a history (oldest first) read every `stride` ticks back from
    /// the latest, `out.len() / window` values a reading (ML, MR, then as many cues as fit;
    /// a tick short of cues reads them balanced); a short history repeats its oldest tick,
    /// as if the ears had held it.
    pub fn inputs_from(self, history: &[Sense], stride: usize, out: &mut [f32]) {
        let w = self.window();
        let width = out.len() / w;
        for k in 0..w {
            // k = 0 is the oldest of the window.
            let back = w - 1 - k;
            let s = if history.is_empty() {
                Sense::default()
            } else {
                history[history
                    .len()
                    .saturating_sub(1 + back * stride.max(1))
                    .min(history.len() - 1)]
            };
            let tick = &mut out[width * k..width * (k + 1)];
            tick[0] = s.left as f32;
            tick[1] = s.right as f32;
            for (j, x) in tick[2..].iter_mut().enumerate() {
                *x = s.cues.values().get(j).copied().unwrap_or(0.5);
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The network reads ML, MR and the cues tick by tick, oldest first; a tick short of
    /// cues reads them balanced. The direction is the first cue's (2c − 1), else ML − MR.
    #[test]
    fn inputs_carry_each_ticks_cues_and_the_direction_is_the_first_cues() {
        let a = Sense {
            cues: Cues::new(&[0.75]),
            ..Sense::new(0.2, 0.4)
        };
        let b = Sense::new(0.6, 0.1);
        let mut out = [0f32; 12];
        NetKind::Memory.inputs_from(&[a, b], 1, &mut out);
        assert_eq!(
            out,
            [0.2, 0.4, 0.75, 0.2, 0.4, 0.75, 0.2, 0.4, 0.75, 0.6, 0.1, 0.5]
        );
        assert_eq!(NetKind::Memory.inputs_with(1), 12);
        assert!((a.direction() - 0.5).abs() < 1e-12);
        assert!((b.direction() - 0.5).abs() < 1e-12);
        assert_eq!(a.mirrored().cues.values(), &[0.25]);
    }

    /// Cues are written as a list, absent when there are none (memory files of the
    /// paper's inputs are as before), and more than there are cues is refused.
    #[test]
    fn cues_serialize_as_a_list_and_only_when_present() {
        let s = Sense::new(0.5, 0.25);
        assert_eq!(
            serde_json::to_string(&s).unwrap(),
            r#"{"left":0.5,"right":0.25}"#
        );
        let c = Sense {
            cues: Cues::new(&[0.5, 0.75]),
            ..s
        };
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(text, r#"{"left":0.5,"right":0.25,"cues":[0.5,0.75]}"#);
        assert_eq!(serde_json::from_str::<Sense>(&text).unwrap(), c);
        let five = r#"{"left":0.5,"right":0.25,"cues":[0.5,0.5,0.5,0.5,0.5]}"#;
        let e = serde_json::from_str::<Sense>(five).unwrap_err().to_string();
        assert!(e.contains("at most 4"), "{e}");
        assert_eq!("onset".parse::<Cue>(), Ok(Cue::Onset));
        assert!("ild"
            .parse::<Cue>()
            .unwrap_err()
            .contains("subband, itd, onset or code_itd"));
    }

    /// Mirroring a window swaps each tick's levels and flips its cues; shifting moves
    /// levels only and refuses to leave [0, 1].
    #[test]
    fn a_layout_mirrors_and_shifts_tick_by_tick() {
        let l = Layout::with_cues(1);
        assert_eq!(
            l.mirrored(&[0.1, 0.2, 0.75, 0.3, 0.4, 0.5]),
            vec![0.2, 0.1, 0.25, 0.4, 0.3, 0.5]
        );
        let shifted = l.shifted(&[0.1, 0.2, 0.75], 0.5).unwrap();
        assert!((shifted[0] - 0.6).abs() < 1e-6 && (shifted[2] - 0.75).abs() < 1e-6);
        assert_eq!(l.shifted(&[0.1, 0.6, 0.75], 0.5), None);
    }
}
