//! Training sets from a recent memory: reactive (§8.5, equations 8.3–8.5, with the
//! intensity filter and mirroring) and memory-based principal parts (§8.6).
//!
//! Each builder has the paper's exact rules ([`Rules::Paper`]) and a robust variant
//! ([`Rules::Robust`]) for noisy ears (research/experiment-findings.md: per-tick noise is
//! larger than per-tick signal, so one-tick comparisons are close to coin flips and strict
//! principal parts starve). The robust variant compares energy over a horizon of k ticks
//! with a margin, keeps only examples whose action was held over the horizon, uses
//! negatives, and balances the classes. Near the leader's direction, where the energy is
//! at its peak and says nothing, the ears' balance judges instead (scaled to the ears'
//! own spread); every example is also shown at other ranges (level-shifted copies); and
//! the memory-based set carries the reactive verdicts in window form beside the principal
//! parts. What each rule bought is measured in the course (docs/experiments.md, "Learning robustly").

use serde::{Deserialize, Serialize};

use super::memory::Sample;
use crate::core::action::{Action, Cue, Layout, NetKind};

/// One training example.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    /// Network inputs.
    pub inputs: Vec<f32>,
    /// The action the example is about.
    pub action: Action,
    /// Positive: reward taking `action`. Negative: reward taking anything else.
    pub positive: bool,
    /// Weight in the fitness.
    pub weight: f64,
    /// Index of the memory tick it was made from (the run's last tick for principal
    /// parts), for tracing an example back to what happened.
    pub tick: usize,
}

/// Which rules build the set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Rules {
    /// The paper's rules as written.
    Paper,
    /// Horizon, margin, held actions, negatives and class balance (see the module docs).
    Robust,
}

impl std::str::FromStr for Rules {
    type Err = String;

    /// The rules by name, as flags give them (config files go through serde).
    fn from_str(s: &str) -> Result<Rules, String> {
        match s {
            "paper" => Ok(Rules::Paper),
            "robust" => Ok(Rules::Robust),
            _ => Err(format!("unknown rules {s:?}: robust or paper")),
        }
    }
}

/// Options of the training-set builders.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainOptions {
    /// Paper or robust rules.
    pub rules: Rules,
    /// Mirror examples (swap ears, swap left/right); assumes symmetric ears (§8.3).
    pub mirror: bool,
    /// Intensity filter: keep ticks whose I lies in this band, where the action can
    /// influence the next reading (audible, and not stopped by the governor).
    pub intensity_band: (f64, f64),
    /// Robust: ticks over which energy is compared (the paper's is 1).
    pub horizon: usize,
    /// Robust: |ΔE| below this is ambiguous and dropped.
    pub margin: f64,
    /// Use negative examples (8.5), rewarding a different action.
    pub negatives: bool,
    /// Weight of a negative example relative to a positive one.
    pub negative_weight: f64,
    /// Weight examples so each action's positives weigh the same in total.
    pub balance: bool,
    /// Principal parts: |ΔI| within this is "stable" (the paper's ε).
    pub epsilon: f64,
    /// Robust: |ML − MR| within this is balanced, for straight examples that hold the goal.
    pub balance_tolerance: f64,
    /// Principal parts, robust: ticks ahead to look for the rising run that labels a
    /// dropping one.
    pub label_horizon: usize,
    /// Robust reactive rules: the ears' balance judges where the energy cannot. A held
    /// turn past balance to a larger opposite imbalance is negative, one toward the louder
    /// ear that brings them toward balance without losing energy positive; going straight
    /// off balance (beyond `balance_tolerance`) is no evidence, however the energy rose.
    #[serde(default)]
    pub balance_rewards: bool,
    /// Copies of every example with this added to all its inputs (clamped copies are
    /// skipped). On the dB scale a change of range adds the same to both ears, so each
    /// copy is the same bearing heard from nearer or farther: steering learned beside a
    /// waiting leader then holds over the whole band the follower drives in.
    #[serde(default)]
    pub level_shifts: Vec<f64>,
    /// Robust principal parts: add the reactive rules' examples, each shown the 4-tick
    /// window that ends at its tick.
    #[serde(default)]
    pub window_examples: bool,
    /// The ears' spread ([`ear_span`]) the balance tolerance and margins scale to (robust
    /// rules, see [`REFERENCE_EAR_SPAN`]); `None`: measured on the memory trained from. The
    /// runtime fixes it from the first exploration, when the explorer has turned all round.
    #[serde(default)]
    pub ear_span: Option<f64>,
    /// Robust principal parts: every rising run driven straight is also shown reversed in
    /// time, as a dropping run that teaches a turn toward the louder ear (mirroring adds
    /// the other side). §8.5's forward/backward ambiguity: driving straight away from a
    /// leader behind is heard as an approach played backwards (exactly so with omni ears,
    /// whose levels carry no front/back cue), and the trend says turn. Beside a waiting
    /// leader the explorer, which the governor holds at its stop, records approaches but
    /// never drives away from it, so without this the set holds no such window.
    #[serde(default)]
    pub reversed_approaches: bool,
    /// The direction cues each tick's inputs carry after ML, MR (`[ears] cues`; robust
    /// rules only). Labels still come from the levels: the rules judge what an action did
    /// to the energy and the balance; the cues are what the network is shown.
    #[serde(default)]
    pub cues: Vec<Cue>,
    /// Ticks between the readings the rules judge and a memory-based network reads
    /// ([`crate::core::reading_stride`] of the loop's tick: 1 at 100 ms, 2 at 50 ms). The
    /// horizons above count readings, [`crate::core::READING_S`] apart, so they mean the
    /// same seconds at any tick.
    #[serde(default = "one")]
    pub reading_stride: usize,
}

fn one() -> usize {
    1
}

impl TrainOptions {
    /// The paper's rules: one-tick energy, positives only, mirroring, ε = 0.001.
    pub fn paper() -> Self {
        Self {
            rules: Rules::Paper,
            mirror: true,
            intensity_band: (0.0, 1.0),
            horizon: 1,
            margin: 0.0,
            negatives: false,
            negative_weight: 1.0,
            balance: false,
            epsilon: 0.001,
            balance_tolerance: 0.0,
            label_horizon: 4,
            balance_rewards: false,
            level_shifts: Vec::new(),
            window_examples: false,
            ear_span: None,
            reversed_approaches: false,
            cues: Vec::new(),
            reading_stride: 1,
        }
    }

    /// The robust rules, the defaults. Measured by `tests/rules_experiment.rs` (explorer
    /// memories of 3,000 ticks with 0.5 dB of ear noise per tick, five seeds, three GA seeds
    /// each; agreement = share of fresh ticks where the trained controller's action turns
    /// toward the source):
    ///
    /// | | paper | robust |
    /// |---|---|---|
    /// | reactive positives that really turned toward the source | 0.477 | 0.853 |
    /// | memory-based examples | 70 | 5,710 |
    /// | reactive controller agreement | 0.763 | 0.836 |
    /// | memory-based controller agreement | 0.727 | 0.903 |
    ///
    /// (The classic controller with a 0.02 dead zone scores 0.944 on the same ticks.) What
    /// each robust rule bought on the simulated course is in docs/experiments.md ("Learning
    /// robustly").
    pub fn robust() -> Self {
        Self {
            rules: Rules::Robust,
            mirror: true,
            intensity_band: (0.0, 1.0),
            horizon: 5,
            margin: 0.004,
            negatives: true,
            negative_weight: 0.5,
            balance: true,
            // 3σ of the 5-tick slope's noise (σ(ΔI) ≈ 0.0007 a tick, measured standing in
            // the simulator): the approach from 1.5 m (0.0015 a tick) rises. At 0.002 it
            // was "stable", and explorer memories held no rising or dropping run at all.
            epsilon: 0.0005,
            balance_tolerance: 0.02,
            label_horizon: 12,
            balance_rewards: true,
            level_shifts: vec![-0.3, -0.15, 0.1],
            window_examples: true,
            ear_span: None,
            reversed_approaches: true,
            cues: Vec::new(),
            reading_stride: 1,
        }
    }
}

impl TrainOptions {
    /// The options `rules` name: [`TrainOptions::paper`] or [`TrainOptions::robust`].
    pub fn for_rules(rules: Rules) -> Self {
        match rules {
            Rules::Paper => Self::paper(),
            Rules::Robust => Self::robust(),
        }
    }
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self::robust()
    }
}

impl Stats {
    /// Adds another set's counts (the sets of a memory's reading phases, joined).
    pub fn add(&mut self, o: &Stats) {
        self.ticks += o.ticks;
        self.examples += o.examples;
        for a in 0..3 {
            self.positives[a] += o.positives[a];
            self.negatives[a] += o.negatives[a];
        }
        self.mirrored += o.mirrored;
        self.shifted += o.shifted;
        self.filtered_out += o.filtered_out;
        self.ambiguous += o.ambiguous;
        self.categories = match (self.categories, o.categories) {
            (Some(a), Some(b)) => Some(Categories {
                rising: a.rising + b.rising,
                stable: a.stable + b.stable,
                dropping_labelled: a.dropping_labelled + b.dropping_labelled,
                dropping_discarded: a.dropping_discarded + b.dropping_discarded,
                fluctuating: a.fluctuating + b.fluctuating,
                windowed: a.windowed + b.windowed,
                reversed: a.reversed + b.reversed,
            }),
            (a, b) => a.or(b),
        };
    }
}

/// Counts per principal-parts category (§8.6).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Categories {
    /// Rising runs used.
    pub rising: usize,
    /// Stable runs used.
    pub stable: usize,
    /// Dropping runs labelled from a rising run.
    pub dropping_labelled: usize,
    /// Dropping runs with no rising run to label them: not used.
    pub dropping_discarded: usize,
    /// Fluctuating runs (or runs with mixed actions): not used.
    pub fluctuating: usize,
    /// Robust: reactive-rule examples shown their 4-tick window.
    #[serde(default)]
    pub windowed: usize,
    /// Robust: rising straight runs added reversed in time, as dropping ones.
    #[serde(default)]
    pub reversed: usize,
}

/// Statistics of a training set.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Ticks in the memory.
    pub ticks: usize,
    /// Examples in all.
    pub examples: usize,
    /// Positive examples per action (left, straight, right), mirrored ones included,
    /// level-shifted copies not.
    pub positives: [usize; 3],
    /// Negative examples per action.
    pub negatives: [usize; 3],
    /// Examples added by mirroring.
    pub mirrored: usize,
    /// Examples added as level-shifted copies.
    #[serde(default)]
    pub shifted: usize,
    /// Ticks left out by the intensity filter.
    pub filtered_out: usize,
    /// Ticks left out as ambiguous (|ΔE| under the margin, or an action not held).
    pub ambiguous: usize,
    /// Principal-parts categories (memory-based sets only).
    pub categories: Option<Categories>,
}

/// A training set and what went into it.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    /// The network kind it trains.
    pub kind: NetKind,
    /// The examples.
    pub examples: Vec<Example>,
    /// The statistics.
    pub stats: Stats,
}

impl TrainingSet {
    /// The paper's assumption 3, checked: does the memory hold enough to form a complete
    /// strategy? Names what is missing: positives of each action, and examples in all.
    pub fn sufficiency(&self, min_per_action: usize) -> Result<(), Vec<String>> {
        let mut missing = Vec::new();
        for a in Action::ALL {
            let have = self.stats.positives[a.index()];
            if have < min_per_action {
                missing.push(format!(
                    "{} positive '{}' examples (have {have})",
                    min_per_action,
                    a.name()
                ));
            }
        }
        let seen = self.examples.len() - self.stats.shifted;
        if seen < 3 * min_per_action {
            missing.push(format!(
                "{} examples in all (have {seen})",
                3 * min_per_action
            ));
        }
        if missing.is_empty() {
            Ok(())
        } else {
            Err(missing)
        }
    }

    fn finish(mut self, opts: &TrainOptions) -> Self {
        let layout = Layout::with_cues(opts.cues.len());
        if opts.mirror {
            let before = self.examples.len();
            let mirrored: Vec<Example> = self
                .examples
                .iter()
                // The paper mirrors positives; negatives mirror just as well.
                .map(|e| Example {
                    inputs: layout.mirrored(&e.inputs),
                    action: e.action.mirrored(),
                    positive: e.positive,
                    weight: e.weight,
                    tick: e.tick,
                })
                .collect();
            self.examples.extend(mirrored);
            self.stats.mirrored = self.examples.len() - before;
        }
        // The statistics (and so the sufficiency check) count what the memory showed;
        // level-shifted copies add no evidence.
        let count = |examples: &[Example]| {
            let (mut pos, mut neg) = ([0usize; 3], [0usize; 3]);
            for e in examples {
                if e.positive {
                    pos[e.action.index()] += 1;
                } else {
                    neg[e.action.index()] += 1;
                }
            }
            (pos, neg)
        };
        (self.stats.positives, self.stats.negatives) = count(&self.examples);
        if !opts.level_shifts.is_empty() {
            let before = self.examples.len();
            let mut shifted = Vec::new();
            for &c in &opts.level_shifts {
                let c = c as f32;
                for e in &self.examples[..before] {
                    if let Some(inputs) = layout.shifted(&e.inputs, c) {
                        shifted.push(Example {
                            inputs,
                            ..e.clone()
                        });
                    }
                }
            }
            self.stats.shifted = shifted.len();
            self.examples.extend(shifted);
        }
        if opts.balance {
            // Each action's positives weigh 1/3 of the positive total; negatives likewise.
            let (pos, neg) = count(&self.examples);
            let (pos_total, neg_total): (usize, usize) = (pos.iter().sum(), neg.iter().sum());
            for e in &mut self.examples {
                let (count, total) = if e.positive {
                    (pos[e.action.index()], pos_total)
                } else {
                    (neg[e.action.index()], neg_total)
                };
                if count > 0 {
                    e.weight *= total as f64 / (3.0 * count as f64);
                }
            }
        }
        self.stats.examples = self.examples.len();
        self
    }
}

/// The spread of |ML − MR| the balance settings were chosen on: the 95th percentile over
/// the simulated cardioid ears' exploration (`earshot course --plot`, seeds 1–10: 0.43–0.48).
pub const REFERENCE_EAR_SPAN: f64 = 0.47;

/// The ears' spread: the 95th percentile of |ML − MR| over `memory` (0 when empty).
pub fn ear_span(memory: &[Sample]) -> f64 {
    let mut d: Vec<f64> = memory.iter().map(|s| (s.left - s.right).abs()).collect();
    if d.is_empty() {
        return 0.0;
    }
    let k = ((d.len() - 1) as f64 * 0.95).round() as usize;
    let (_, v, _) = d.select_nth_unstable_by(k, f64::total_cmp);
    *v
}

/// How much smaller than the reference these ears' differences run: omni ears, whose
/// difference comes from their spacing alone, spread about a twentieth as far as the
/// cardioids, and a balance tolerance set for cardioids would call every bearing balanced.
/// Never above 1: wider ears keep the settings as written.
fn balance_scale(memory: &[Sample], opts: &TrainOptions) -> f64 {
    if opts.rules == Rules::Paper {
        return 1.0;
    }
    let span = opts.ear_span.unwrap_or_else(|| ear_span(memory));
    (span / REFERENCE_EAR_SPAN).clamp(0.01, 1.0)
}

fn in_band(s: &Sample, band: (f64, f64)) -> bool {
    let i = s.intensity();
    i >= band.0 && i <= band.1
}

/// The reactive set (§8.5). Paper: SA[t] is positive if E[t+1] ≥ E[t] (8.4), negative
/// otherwise (8.5), for ticks that pass the intensity filter; positives only unless
/// `negatives`; mirrored. Robust: ΔE over `horizon` ticks, |ΔE| < margin dropped, the action
/// must be held over the horizon, negatives weighted, classes balanced.
pub fn reactive(memory: &[Sample], opts: &TrainOptions) -> TrainingSet {
    let mut stats = Stats {
        ticks: memory.len(),
        ..Stats::default()
    };
    let examples = reactive_examples(memory, opts, &mut stats);
    TrainingSet {
        kind: NetKind::Reactive,
        examples,
        stats,
    }
    .finish(opts)
}

/// The examples of [`reactive`], before mirroring, shifting and balancing.
fn reactive_examples(memory: &[Sample], opts: &TrainOptions, stats: &mut Stats) -> Vec<Example> {
    let mut examples = Vec::new();
    let scale = balance_scale(memory, opts);
    let (tol, bmargin) = (opts.balance_tolerance * scale, opts.margin * scale);
    let k = match opts.rules {
        Rules::Paper => 1,
        Rules::Robust => opts.horizon.max(1),
    };
    for t in 0..memory.len().saturating_sub(k) {
        let s = &memory[t];
        if !in_band(s, opts.intensity_band) {
            stats.filtered_out += 1;
            continue;
        }
        // Robust rules judge a straight tick over a shorter horizon: the explorer rarely
        // holds straight for long (only under 8.1), so the full horizon starves the class.
        let k = if opts.rules == Rules::Robust && s.action == Action::Straight {
            k.min(2)
        } else {
            k
        };
        let de = memory[t + k].energy() - s.energy();
        let (positive, keep) = match opts.rules {
            // (8.4) E[t+1] ≥ E[t] → P; (8.5) E[t+1] < E[t] → N.
            Rules::Paper => (de >= 0.0, true),
            Rules::Robust => {
                let held = memory[t..t + k].iter().all(|m| m.action == s.action);
                // Holding the goal counts too: going straight with balanced ears and the
                // energy unchanged keeps the follower where it wants to be (a follower held
                // at the top of the band by the governor sees no energy change at all).
                let next = &memory[t + 1];
                let holding = s.action == Action::Straight
                    && (next.energy() - s.energy()).abs() < opts.margin
                    && (s.left - s.right).abs() <= tol
                    && (next.left - next.right).abs() <= tol;
                // Near the leader's direction E is at its peak and its change too small to
                // say anything, so the ears' balance judges a held turn there: one that
                // swings the ears past balance to a larger opposite imbalance overshot
                // (negative); one toward the louder ear that brings them toward balance
                // without losing energy is right (positive).
                let (d0, dk) = (s.left - s.right, memory[t + k].left - memory[t + k].right);
                let judged = opts.balance_rewards && s.action != Action::Straight && held;
                if holding {
                    (true, true)
                } else if judged && d0 * dk < 0.0 && dk.abs() > d0.abs() + bmargin {
                    (false, true)
                } else if judged
                    && dk.abs() + bmargin <= d0.abs()
                    && de > -opts.margin
                    // Toward the louder ear, the leader's side: balancing the ears by turning
                    // away from it puts the leader behind (with omni ears the two are
                    // alike to the energy).
                    && s.action.turn_sign() * d0 > 0.0
                {
                    (true, true)
                } else if opts.balance_rewards
                    && s.action == Action::Straight
                    && d0.abs() > tol
                    && de > 0.0
                {
                    // Off balance, going straight only closed the range, which a turn toward
                    // the louder ear does as well: no evidence for straight. (Counted, the
                    // follower learned to hold the leader 15° off the nose.)
                    (true, false)
                } else {
                    (de > 0.0, held && de.abs() >= opts.margin)
                }
            }
        };
        if !keep {
            stats.ambiguous += 1;
            continue;
        }
        if !positive && !opts.negatives {
            continue;
        }
        let mut inputs = Vec::with_capacity(2 + opts.cues.len());
        tick_inputs(s, opts.cues.len(), &mut inputs);
        examples.push(Example {
            inputs,
            action: s.action,
            positive,
            weight: if positive { 1.0 } else { opts.negative_weight },
            tick: t,
        });
    }
    examples
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Trend {
    Rising,
    Stable,
    Dropping,
    Fluctuating,
}

/// Classifies the run ending at `end` (4 ticks, `end − 3 ..= end`), as §8.6 does: each of
/// its ticks must rise (ΔI > ε), stay (|ΔI| ≤ ε) or drop (ΔI < −ε) from the tick before,
/// and all four actions must agree; otherwise it fluctuates.
fn classify_paper(m: &[Sample], end: usize, eps: f64) -> (Trend, Option<Action>) {
    let start = end - 3;
    let action = m[start].action;
    let consistent = m[start..=end].iter().all(|s| s.action == action);
    let d: Vec<f64> = (start..=end)
        .map(|j| m[j].intensity() - m[j - 1].intensity())
        .collect();
    let trend = if d.iter().all(|&x| x > eps) {
        Trend::Rising
    } else if d.iter().all(|&x| x.abs() <= eps) {
        Trend::Stable
    } else if d.iter().all(|&x| x < -eps) {
        Trend::Dropping
    } else {
        Trend::Fluctuating
    };
    if consistent {
        (trend, Some(action))
    } else {
        (Trend::Fluctuating, None)
    }
}

/// The robust classification: the least-squares slope of I over the run and the tick
/// before it (5 ticks), against ε per tick; the run's action must be held over all four
/// ticks, as in the paper.
fn classify_robust(m: &[Sample], end: usize, eps: f64) -> (Trend, Option<Action>) {
    let start = end - 4;
    let xs = [-2.0, -1.0, 0.0, 1.0, 2.0];
    let slope = (start..=end)
        .zip(xs)
        .map(|(j, x)| x * m[j].intensity())
        .sum::<f64>()
        / xs.iter().map(|x| x * x).sum::<f64>();
    let action = m[end].action;
    if m[end - 3..end].iter().any(|s| s.action != action) {
        return (Trend::Fluctuating, None);
    }
    let trend = if slope > eps {
        Trend::Rising
    } else if slope < -eps {
        Trend::Dropping
    } else {
        Trend::Stable
    };
    (trend, Some(action))
}

/// One tick's inputs: ML, MR and `cues` cue values (a tick recorded with fewer reads the
/// missing ones balanced, 0.5).
fn tick_inputs(s: &Sample, cues: usize, out: &mut Vec<f32>) {
    out.push(s.left as f32);
    out.push(s.right as f32);
    out.extend((0..cues).map(|j| s.cues.values().get(j).copied().unwrap_or(0.5)));
}

fn window_inputs(m: &[Sample], end: usize, cues: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(4 * (2 + cues));
    for s in &m[end - 3..=end] {
        tick_inputs(s, cues, &mut out);
    }
    out
}

/// The memory-based set of principal parts (§8.6). Runs of 4 consecutive SA are rising,
/// stable, dropping or fluctuating; rising and stable runs teach their own (consistent)
/// action; a dropping run takes the action of an adjacent or overlapping rising run (the
/// first correct action after the loss), or is not used; fluctuating runs are not used.
/// Robust rules classify by a 5-tick slope; count a stable run only going straight with the
/// ears balanced (standing beside the leader every action is "stable"); look
/// `label_horizon` ticks ahead for the labelling rising run, never taking the dropping
/// run's own action as its label, and add that action as a negative; and, with
/// `window_examples`, add the reactive rules' examples shown their windows.
pub fn principal_parts(memory: &[Sample], opts: &TrainOptions) -> TrainingSet {
    let mut stats = Stats {
        ticks: memory.len(),
        ..Stats::default()
    };
    let mut cats = Categories::default();
    let ncues = opts.cues.len();
    let tol = opts.balance_tolerance * balance_scale(memory, opts);
    // Both classifications read the tick before the run: runs end at tick 4 or later.
    let classes: Vec<(usize, Trend, Option<Action>)> = (4..memory.len())
        .map(|end| {
            let (t, a) = match opts.rules {
                Rules::Paper => classify_paper(memory, end, opts.epsilon),
                Rules::Robust => classify_robust(memory, end, opts.epsilon),
            };
            (end, t, a)
        })
        .collect();
    let mut examples = Vec::new();
    let look = match opts.rules {
        // Overlapping (starts inside the dropping run) or adjacent (starts right after it).
        Rules::Paper => 4,
        Rules::Robust => opts.label_horizon.max(4),
    };
    for (idx, &(end, trend, action)) in classes.iter().enumerate() {
        if !in_band(&memory[end], opts.intensity_band) {
            stats.filtered_out += 1;
            continue;
        }
        match (trend, action) {
            (Trend::Stable, Some(a))
                if opts.rules == Rules::Robust
                    && !(a == Action::Straight
                        && (memory[end].left - memory[end].right).abs() <= tol) =>
            {
                // Robust: stable holds the goal only going straight with balanced ears;
                // standing beside the leader every action is stable.
                cats.fluctuating += 1;
            }
            (Trend::Rising, Some(a)) | (Trend::Stable, Some(a)) => {
                if trend == Trend::Rising {
                    cats.rising += 1;
                } else {
                    cats.stable += 1;
                }
                examples.push(Example {
                    inputs: window_inputs(memory, end, ncues),
                    action: a,
                    positive: true,
                    weight: 1.0,
                    tick: end,
                });
            }
            (Trend::Dropping, own) => {
                // The first rising run that overlaps this one or starts right after it.
                let label = classes[idx + 1..]
                    .iter()
                    .take_while(|(e, _, _)| *e <= end + look)
                    .find(|(_, t, a)| *t == Trend::Rising && a.is_some())
                    .and_then(|(_, _, a)| *a)
                    // Robust: the action that lost the leader is not the one that finds it.
                    .filter(|a| !(opts.rules == Rules::Robust && Some(*a) == own));
                match label {
                    Some(a) => {
                        cats.dropping_labelled += 1;
                        examples.push(Example {
                            inputs: window_inputs(memory, end, ncues),
                            action: a,
                            positive: true,
                            weight: 1.0,
                            tick: end,
                        });
                    }
                    None => cats.dropping_discarded += 1,
                }
                if let (Some(a), true, Rules::Robust) = (own, opts.negatives, opts.rules) {
                    examples.push(Example {
                        inputs: window_inputs(memory, end, ncues),
                        action: a,
                        positive: false,
                        weight: opts.negative_weight,
                        tick: end,
                    });
                }
            }
            _ => cats.fluctuating += 1,
        }
    }
    if opts.rules == Rules::Robust && opts.reversed_approaches {
        for &(end, trend, action) in &classes {
            if trend != Trend::Rising
                || action != Some(Action::Straight)
                || !in_band(&memory[end], opts.intensity_band)
            {
                continue;
            }
            let mut inputs = Vec::with_capacity(4 * (2 + ncues));
            for s in memory[end - 3..=end].iter().rev() {
                tick_inputs(s, ncues, &mut inputs);
            }
            // Toward the louder ear at the window's last tick (now the run's first).
            let d = memory[end - 3].left - memory[end - 3].right;
            cats.reversed += 1;
            examples.push(Example {
                inputs,
                action: if d >= 0.0 {
                    Action::Left
                } else {
                    Action::Right
                },
                positive: true,
                weight: 1.0,
                tick: end,
            });
        }
    }
    if opts.rules == Rules::Robust && opts.window_examples {
        // The reactive rules' verdict on each tick, shown the window that led to it: what
        // a one-tick controller already knows, so the trend can add to it rather than
        // replace it (a straight tick while the level falls is a negative the window can
        // tell from the same ears ahead of a standing leader).
        let mut scratch = Stats::default();
        for e in reactive_examples(memory, opts, &mut scratch) {
            if e.tick >= 3 {
                cats.windowed += 1;
                examples.push(Example {
                    inputs: window_inputs(memory, e.tick, ncues),
                    ..e
                });
            }
        }
    }
    stats.categories = Some(cats);
    TrainingSet {
        kind: NetKind::Memory,
        examples,
        stats,
    }
    .finish(opts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mem(rows: &[(f64, f64, Action)]) -> Vec<Sample> {
        rows.iter()
            .enumerate()
            .map(|(i, &(left, right, action))| Sample {
                t: i as f64 * 0.1,
                left,
                right,
                action,
                cues: Default::default(),
                still: false,
            })
            .collect()
    }

    use crate::core::action::Cue;
    use Action::{Left as L, Right as R, Straight as S};

    /// Robust rules on exactly the ticks given: no mirrored or shifted copies, the balance
    /// settings as written (the reference spread).
    fn bare_robust() -> TrainOptions {
        TrainOptions {
            mirror: false,
            level_shifts: Vec::new(),
            ear_span: Some(REFERENCE_EAR_SPAN),
            ..TrainOptions::robust()
        }
    }

    #[test]
    fn positives_and_negatives_by_8_4_and_8_5() {
        let m = mem(&[(0.4, 0.4, L), (0.5, 0.4, R), (0.45, 0.4, S), (0.45, 0.4, L)]);
        let mut o = TrainOptions::paper();
        o.mirror = false;
        o.negatives = true;
        let set = reactive(&m, &o);
        // t=0: E rises → P(left); t=1: E falls → N(right); t=2: equal → P(straight) (≥).
        let got: Vec<(Action, bool)> = set
            .examples
            .iter()
            .map(|e| (e.action, e.positive))
            .collect();
        assert_eq!(got, vec![(L, true), (R, false), (S, true)]);
        // The paper's own use: positives only.
        o.negatives = false;
        assert_eq!(reactive(&m, &o).examples.len(), 2);
    }

    #[test]
    fn mirroring_swaps_ears_and_turns() {
        let m = mem(&[(0.6, 0.3, L), (0.7, 0.3, L)]);
        let set = reactive(&m, &TrainOptions::paper());
        assert_eq!(set.stats.mirrored, 1);
        assert_eq!(set.examples[1].inputs, vec![0.3, 0.6]);
        assert_eq!(set.examples[1].action, R);
        assert_eq!(set.stats.positives, [1, 0, 1]);
    }

    /// With cues each tick's inputs are ML, MR and the cues; a mirrored copy swaps the
    /// levels and flips each cue about 0.5; a level-shifted copy moves the levels only
    /// (the range changed, the side did not); windows carry every tick's cues.
    #[test]
    fn cues_ride_with_their_tick_mirrored_and_shifted_as_directions() {
        let mut m = mem(&[(0.6, 0.3, L), (0.7, 0.3, L)]);
        m[0].cues = crate::core::action::Cues::new(&[0.8]);
        m[1].cues = crate::core::action::Cues::new(&[0.9]);
        let mut o = TrainOptions::paper();
        o.cues = vec![Cue::Subband];
        o.level_shifts = vec![0.1];
        let set = reactive(&m, &o);
        let inputs: Vec<Vec<f32>> = set.examples.iter().map(|e| e.inputs.clone()).collect();
        let near = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert_eq!(inputs.len(), 4, "{inputs:?}");
        assert!(near(&inputs[0], &[0.6, 0.3, 0.8]), "{inputs:?}");
        assert!(near(&inputs[1], &[0.3, 0.6, 0.2]), "mirrored: {inputs:?}");
        assert!(near(&inputs[2], &[0.7, 0.4, 0.8]), "shifted: {inputs:?}");
        assert!(
            near(&inputs[3], &[0.4, 0.7, 0.2]),
            "shifted mirror: {inputs:?}"
        );
        // A tick recorded without cues reads them balanced; windows are tick by tick.
        let mut w = mem(&[(0.1, 0.2, L), (0.3, 0.4, L), (0.5, 0.6, L), (0.7, 0.8, L)]);
        w[3].cues = crate::core::action::Cues::new(&[0.9, 0.1]);
        let got = window_inputs(&w, 3, 2);
        let want = [
            0.1, 0.2, 0.5, 0.5, 0.3, 0.4, 0.5, 0.5, 0.5, 0.6, 0.5, 0.5, 0.7, 0.8, 0.9, 0.1,
        ];
        assert!(near(&got, &want), "{got:?}");
        assert_eq!(got.len(), want.len());
    }

    #[test]
    fn intensity_filter_drops_ticks_outside_the_band() {
        let m = mem(&[(0.05, 0.05, L), (0.5, 0.5, L), (0.6, 0.6, L)]);
        let mut o = TrainOptions::paper();
        o.intensity_band = (0.1, 0.9);
        let set = reactive(&m, &o);
        assert_eq!(set.stats.filtered_out, 1);
        assert_eq!(set.examples.len(), 2); // t=1, mirrored
    }

    #[test]
    fn robust_rules_use_a_horizon_a_margin_and_held_actions() {
        // Noise-like ±0.002 wiggles with a slow rise under a held left turn.
        let m = mem(&[
            (0.500, 0.50, L),
            (0.504, 0.50, L),
            (0.502, 0.50, L),
            (0.506, 0.50, L),
            (0.504, 0.50, L),
            (0.510, 0.50, L),
            (0.508, 0.50, R),
        ]);
        let mut o = bare_robust();
        o.horizon = 5;
        o.margin = 0.005;
        let set = reactive(&m, &o);
        // t=0: E[5] − E[0] = 0.010 ≥ margin, left held over 0..5: positive.
        // t=1: the action changes inside the horizon: ambiguous.
        assert_eq!(set.examples.len(), 1);
        assert!(set.examples[0].positive && set.examples[0].action == L);
        assert_eq!(set.stats.ambiguous, 1);
        // The paper's one-tick rule sees those wiggles as alternating signs.
        let paper = reactive(
            &m,
            &TrainOptions {
                mirror: false,
                negatives: true,
                ..TrainOptions::paper()
            },
        );
        let signs: Vec<bool> = paper.examples.iter().map(|e| e.positive).collect();
        assert_eq!(signs, vec![true, false, true, false, true, false]);
    }

    #[test]
    fn the_ears_balance_judges_a_held_turn_near_the_nose() {
        // A left turn held 3 ticks from D = +0.02: to D = +0.005 it came toward balance
        // (E flat), to D = −0.03 it swung past the leader.
        let toward = mem(&[
            (0.510, 0.490, L),
            (0.505, 0.495, L),
            (0.5025, 0.4975, L),
            (0.5025, 0.4975, S),
        ]);
        let past = mem(&[
            (0.510, 0.490, L),
            (0.500, 0.500, L),
            (0.490, 0.510, L),
            (0.485, 0.515, S),
        ]);
        let mut o = bare_robust();
        o.horizon = 3;
        o.margin = 0.004;
        let first = |m: &[Sample], o: &TrainOptions| {
            reactive(m, o)
                .examples
                .into_iter()
                .find(|e| e.tick == 0)
                .map(|e| (e.action, e.positive))
        };
        assert_eq!(first(&toward, &o), Some((L, true)));
        assert_eq!(first(&past, &o), Some((L, false)));
        // The energy alone cannot tell: both are ambiguous without the balance.
        o.balance_rewards = false;
        assert_eq!(first(&toward, &o), None);
        assert_eq!(first(&past, &o), None);
    }

    #[test]
    fn level_shifted_copies_stay_inside_the_scale() {
        let m = mem(&[(0.2, 0.1, L), (0.3, 0.1, L), (0.95, 0.9, L), (0.97, 0.9, L)]);
        let mut o = TrainOptions::paper();
        o.mirror = false;
        o.level_shifts = vec![-0.15, 0.1];
        let set = reactive(&m, &o);
        // t=0 (0.2, 0.1) and t=1 (0.3, 0.1): −0.15 would leave the scale, +0.1 fits;
        // t=2 (0.95, 0.9): only −0.15 fits.
        assert_eq!(set.stats.shifted, 3, "{:?}", set.stats);
        let shifted: Vec<Vec<f32>> = set.examples[3..].iter().map(|e| e.inputs.clone()).collect();
        assert!(shifted
            .iter()
            .any(|x| (x[0] - 0.8).abs() < 1e-6 && (x[1] - 0.75).abs() < 1e-6));
        assert!(set.examples[3..].iter().all(|e| e.action == L));
    }

    #[test]
    fn balance_gives_each_action_the_same_weight() {
        let m = mem(&[
            (0.4, 0.4, L),
            (0.5, 0.4, L),
            (0.6, 0.4, L),
            (0.7, 0.4, S),
            (0.8, 0.4, S),
        ]);
        let mut o = TrainOptions::paper();
        o.mirror = false;
        o.balance = true;
        let set = reactive(&m, &o);
        let w = |a: Action| {
            set.examples
                .iter()
                .filter(|e| e.action == a)
                .map(|e| e.weight)
                .sum::<f64>()
        };
        assert!((w(L) - w(S)).abs() < 1e-12, "{} {}", w(L), w(S));
    }

    #[test]
    fn principal_parts_every_category() {
        // I per tick (ML = MR = I): 5 rising with left, 4 stable with straight, then a
        // dropping run with right that a following rising run with left labels, then a
        // fluctuating stretch, then a dropping run nothing rises after.
        let i = [
            0.40, 0.41, 0.42, 0.43, 0.44, // rising, left
            0.44, 0.44, 0.44, 0.44, // stable, straight
            0.43, 0.42, 0.41, 0.40, // dropping, right
            0.41, 0.42, 0.43, 0.44, // rising, left
            0.46, 0.44, 0.47, 0.43, // fluctuating, left
            0.42, 0.41, 0.40, 0.39, 0.38, // dropping, straight, then the memory ends
        ];
        let acts = [
            L, L, L, L, L, S, S, S, S, R, R, R, R, L, L, L, L, L, L, L, L, S, S, S, S, S,
        ];
        let rows: Vec<(f64, f64, Action)> = i.iter().zip(acts).map(|(&v, a)| (v, v, a)).collect();
        let m = mem(&rows);
        let mut o = TrainOptions::paper();
        o.mirror = false;
        let set = principal_parts(&m, &o);
        let c = set.stats.categories.unwrap();
        assert!(c.rising >= 2, "{c:?}");
        assert!(c.stable >= 1, "{c:?}");
        assert!(c.dropping_labelled >= 1, "{c:?}");
        assert!(c.dropping_discarded >= 1, "{c:?}");
        assert!(c.fluctuating >= 1, "{c:?}");
        // The dropping run of right turns (ending at tick 12) is taught as left: the action
        // of the rising run that follows it.
        let dropping = window_inputs(&m, 12, 0);
        let e = set
            .examples
            .iter()
            .find(|e| e.inputs == dropping)
            .expect("labelled");
        assert_eq!(e.action, L);
        // No example teaches right: the right turns only ever lost the leader.
        assert_eq!(set.stats.positives[R.index()], 0);
        // The last dropping run is not used.
        let last = window_inputs(&m, 25, 0);
        assert!(!set.examples.iter().any(|e| e.inputs == last));
    }

    #[test]
    fn the_balance_settings_scale_to_the_ears_spread() {
        // Spread 0.047 (a tenth of the reference): a tolerance of 0.02 becomes 0.002.
        let mut rows: Vec<(f64, f64, Action)> = (0..40)
            .map(|k| (0.5 + 0.047 * (k % 2) as f64, 0.5, S))
            .collect();
        assert!((ear_span(&mem(&rows)) - 0.047).abs() < 1e-12);
        // Straight and still with D = 0.005: holding the goal for cardioid-sized ears, off
        // balance for these.
        rows.extend([(0.505, 0.5, S); 8]);
        let m = mem(&rows);
        let mut o = bare_robust();
        let held = |o: &TrainOptions| {
            reactive(&m, o)
                .examples
                .iter()
                .any(|e| e.tick == 40 && e.positive && e.action == S)
        };
        o.ear_span = Some(REFERENCE_EAR_SPAN);
        assert!(held(&o));
        o.ear_span = None; // measured: 0.047
        assert!(!held(&o));
        // The paper's rules never scale.
        assert_eq!(balance_scale(&m, &TrainOptions::paper()), 1.0);
    }

    #[test]
    fn robust_principal_parts_hold_the_goal_only_straight_and_balanced() {
        // Standing: the level stable for every action. Balanced and straight (ticks 0–9),
        // turning left off balance (10–19).
        let mut rows: Vec<(f64, f64, Action)> = (0..10).map(|_| (0.6, 0.6, S)).collect();
        rows.extend((0..10).map(|_| (0.7, 0.5, L)));
        let m = mem(&rows);
        let mut o = bare_robust();
        o.window_examples = false;
        let set = principal_parts(&m, &o);
        assert!(
            set.examples.iter().all(|e| e.action == S),
            "{:?}",
            set.stats
        );
        assert!(set.stats.positives[S.index()] > 0);
        // The paper's rules teach the left turns too.
        let paper = principal_parts(
            &m,
            &TrainOptions {
                mirror: false,
                ..TrainOptions::paper()
            },
        );
        assert!(paper.stats.positives[L.index()] > 0, "{:?}", paper.stats);
    }

    #[test]
    fn a_dropping_run_is_never_labelled_with_its_own_action_and_windows_join_in() {
        // Straight while the level falls, then straight while it rises: the paper labels the
        // dropping run "straight"; robust rules keep it only as a negative for straight.
        let i = [
            0.60, 0.59, 0.58, 0.57, 0.56, 0.55, 0.54, 0.55, 0.56, 0.57, 0.58, 0.59, 0.60,
        ];
        let rows: Vec<(f64, f64, Action)> = i.iter().map(|&v| (v, v, S)).collect();
        let m = mem(&rows);
        let mut o = bare_robust();
        o.window_examples = false;
        o.reversed_approaches = false;
        let set = principal_parts(&m, &o);
        let dropping = window_inputs(&m, 6, 0);
        let at: Vec<_> = set
            .examples
            .iter()
            .filter(|e| e.inputs == dropping)
            .collect();
        assert!(!at.is_empty());
        assert!(at.iter().all(|e| !e.positive && e.action == S), "{at:?}");
        let paper = principal_parts(
            &m,
            &TrainOptions {
                mirror: false,
                ..TrainOptions::paper()
            },
        );
        assert!(paper
            .examples
            .iter()
            .any(|e| e.inputs == dropping && e.positive && e.action == S));
        // With window examples the reactive verdicts join, shown their windows.
        o.window_examples = true;
        let with = principal_parts(&m, &o);
        let c = with.stats.categories.unwrap();
        assert!(c.windowed > 0, "{c:?}");
        assert!(with.examples.iter().all(|e| e.inputs.len() == 8));
    }

    #[test]
    fn an_approach_played_backwards_teaches_a_turn_toward_the_louder_ear() {
        // Straight while the level rises 0.01 a tick, the left ear a little louder; then a
        // turn in place. Each rising straight run also joins reversed in time: a falling
        // window that teaches "left" (the louder ear), never "straight".
        let mut rows: Vec<(f64, f64, Action)> = (0..10)
            .map(|k| (0.505 + 0.01 * k as f64, 0.5 + 0.01 * k as f64, S))
            .collect();
        rows.extend((0..4).map(|_| (0.6, 0.6, R)));
        let m = mem(&rows);
        let mut o = bare_robust();
        o.window_examples = false;
        let set = principal_parts(&m, &o);
        let c = set.stats.categories.unwrap();
        assert!(c.reversed >= 4 && c.reversed <= c.rising, "{c:?}");
        let backwards: Vec<f32> = window_inputs(&m, 8, 0)
            .chunks(2)
            .rev()
            .flatten()
            .copied()
            .collect();
        let at: Vec<_> = set
            .examples
            .iter()
            .filter(|e| e.inputs == backwards)
            .collect();
        assert_eq!(at.len(), 1, "{at:?}");
        assert!(at[0].positive && at[0].action == L, "{:?}", at[0]);
        // The falling windows' levels fall, oldest first.
        assert!(backwards[0] > backwards[6]);
        // Off (and in the paper's rules): no reversed windows.
        o.reversed_approaches = false;
        let off = principal_parts(&m, &o);
        assert_eq!(off.stats.categories.unwrap().reversed, 0);
        assert!(!off.examples.iter().any(|e| e.inputs == backwards));
        let paper = principal_parts(&m, &TrainOptions::paper());
        assert_eq!(paper.stats.categories.unwrap().reversed, 0);
    }

    #[test]
    fn sufficiency_names_what_is_missing() {
        let m = mem(&[(0.4, 0.4, L), (0.5, 0.4, L), (0.6, 0.4, L)]);
        let mut o = TrainOptions::paper();
        o.mirror = false;
        let err = reactive(&m, &o).sufficiency(2).unwrap_err();
        assert!(err.iter().any(|s| s.contains("'straight'")), "{err:?}");
        assert!(err.iter().any(|s| s.contains("'right'")), "{err:?}");
        assert!(!err.iter().any(|s| s.contains("'left'")), "{err:?}");
    }
}
