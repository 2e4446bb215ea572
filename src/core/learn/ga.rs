//! The Elite GA of §8.4, breeding [`Ffnn`] weights and transfer functions against a
//! training set.
//!
//! Each generation keeps the best `top_percent` of the population unchanged (and does not
//! evaluate them again), and fills the rest with children of two elite parents (uniform
//! crossover of weights and transfer functions, then mutation). Fitness is agreement with
//! the positive examples plus disagreement with the negative ones, each weighted, over the
//! total weight: 1.0 is perfect.
//!
//! Speed comes from the layout: examples are stored input-major (one contiguous column per
//! input), and a network is evaluated on sixteen examples at a time in fixed-size lanes the
//! compiler vectorizes; on x86-64 with AVX-512 or AVX2 the same code is compiled for those
//! units and picked at run time. Reactive networks (two inputs) get their own kernel and the
//! polynomial sigmoid (see [`Ffnn::near`]). A child that cannot enter the elite stops being
//! scored once that is certain, and children are scored on the examples the elite miss most
//! first (re-ranked every twenty generations), where a weak child shows it soonest: the
//! order changes no score's bits (`Dataset::fitness_above_via` says why). Measured
//! (`cargo bench --bench ga`, mean over seeds 1–8, one core of an EPYC with AVX-512):
//! reactive 2-6-3 7.4 ms, memory-based 8-8-3 17.0 ms. Evaluation is pure, so splitting the
//! population over threads cannot change the result: a seed gives the same network on any
//! number of cores.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::ffnn::{sigmoid, sigmoid_near, Ffnn, Transfer, OUTPUTS};
use super::trainset::Example;

/// Columns are padded to a multiple of this (padding examples weigh nothing).
const LANES: usize = 16;
/// Examples between two pruning checks: every lane, since a child the elite's own misses
/// rule out is ruled out as soon as it has missed one more than the elite's weakest (two
/// lanes into the reactive peer set, 17 into the memory-based one: the earliest lane
/// possible for most children).
const PRUNE_EVERY: usize = LANES;
/// Generations between two re-rankings of the examples by what the elite miss.
const REORDER_EVERY: usize = 20;

/// A training set laid out for fast evaluation.
#[derive(Debug, Clone)]
pub struct Dataset {
    inputs: usize,
    n: usize,
    /// Column per input, each padded to a multiple of [`LANES`].
    cols: Vec<Vec<f32>>,
    target: Vec<u8>,
    /// The target as a float, for the branch-free comparison.
    target_f: Vec<f32>,
    /// Weight for agreeing (positives) — or for disagreeing (negatives) — with the target.
    weight: Vec<f32>,
    negative: Vec<f32>,
    /// Weight of the examples from chunk c on, for pruning.
    remaining: Vec<f32>,
    total: f64,
    /// Set when every weight is a multiple of this power of two and every sum of them is
    /// exact in f32: then the score does not depend on the order the examples are summed
    /// in, and a tie with a bound can be told from a miss by a hair.
    quantum: Option<f32>,
}

impl Dataset {
    /// Lays out `examples` (all with `inputs` inputs).
    pub fn new(examples: &[Example], inputs: usize) -> Dataset {
        let n = examples.len();
        let padded = n.div_ceil(LANES) * LANES;
        let mut cols = vec![vec![0.0f32; padded]; inputs];
        let mut target = vec![0u8; padded];
        let mut weight = vec![0.0f32; padded];
        let mut negative = vec![0.0f32; padded];
        for (j, e) in examples.iter().enumerate() {
            for (i, col) in cols.iter_mut().enumerate() {
                col[j] = e.inputs.get(i).copied().unwrap_or(0.0);
            }
            target[j] = e.action.index() as u8;
            weight[j] = e.weight as f32;
            negative[j] = if e.positive { 0.0 } else { 1.0 };
        }
        let total = examples.iter().map(|e| e.weight).sum();
        let target_f = target.iter().map(|&t| f32::from(t)).collect();
        let quantum = exact_quantum(&weight, total);
        let mut d = Dataset {
            inputs,
            n,
            cols,
            target_f,
            remaining: Vec::new(),
            target,
            weight,
            negative,
            total,
            quantum,
        };
        d.sum_remaining();
        d
    }

    fn sum_remaining(&mut self) {
        let chunks = self.target.len() / LANES;
        self.remaining.clear();
        self.remaining.resize(chunks + 1, 0.0);
        for c in (0..chunks).rev() {
            self.remaining[c] =
                self.remaining[c + 1] + self.weight[c * LANES..(c + 1) * LANES].iter().sum::<f32>();
        }
    }

    /// Makes this set `src`'s examples at `order` (distinct indices), in that order; its
    /// total stays `src`'s, so that over all of them a score reads as `src`'s.
    fn reorder_from(&mut self, src: &Dataset, order: &[u32]) {
        let padded = order.len().div_ceil(LANES) * LANES;
        fn pick<T: Copy + Default>(to: &mut Vec<T>, from: &[T], order: &[u32], len: usize) {
            to.clear();
            to.extend(order.iter().map(|&j| from[j as usize]));
            to.resize(len, T::default());
        }
        self.cols.resize(src.cols.len(), Vec::new());
        for (to, from) in self.cols.iter_mut().zip(&src.cols) {
            pick(to, from, order, padded);
        }
        pick(&mut self.target, &src.target, order, padded);
        pick(&mut self.target_f, &src.target_f, order, padded);
        pick(&mut self.weight, &src.weight, order, padded);
        pick(&mut self.negative, &src.negative, order, padded);
        self.inputs = src.inputs;
        self.n = order.len();
        self.total = src.total;
        self.quantum = src.quantum;
        self.sum_remaining();
    }

    /// Examples in the set.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Network inputs per example.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Fitness of `net` on this set, in [0, 1].
    pub fn fitness(&self, net: &Ffnn) -> f64 {
        if self.total <= 0.0 {
            return 0.0;
        }
        f64::from(score(self, net, f32::NEG_INFINITY)) / self.total
    }

    /// The fitness if it exceeds `threshold`; otherwise some value at or below it (the
    /// evaluation stops as soon as `threshold` is out of reach).
    pub fn fitness_above(&self, net: &Ffnn, threshold: f64) -> f64 {
        if self.total <= 0.0 {
            return 0.0;
        }
        let bound = match self.quantum {
            // Sums are exact: a score at or under the threshold's is told apart exactly, so
            // a network that can at best tie stops there too (a tie never enters the elite).
            Some(q) if threshold.is_finite() => {
                let q = f64::from(q);
                ((threshold * self.total / q).round() * q + 0.5 * q) as f32
            }
            // A hair under the threshold, so f32 rounding can never prune a network that
            // would have reached it.
            _ => (threshold * self.total * (1.0 - 1e-5)) as f32,
        };
        let s = score(self, net, bound);
        // Either the exact score, or (pruned) an upper bound already below `bound`.
        f64::from(s) / self.total
    }

    /// [`Dataset::fitness_above`], found out first on `hardest` (these examples, hardest
    /// first). Where sums are exact that is the score itself. Otherwise `hardest` rules a
    /// network out only when even its upper bound there falls short of the threshold by
    /// more than f32 rounding in either order can span; a network it cannot rule out has
    /// every example's share in `rec`, and these are summed in this set's own order, lane
    /// by lane as the kernels sum: the same bits as scoring it here.
    fn fitness_above_via(
        &self,
        hardest: &Hardest,
        net: &Ffnn,
        threshold: f64,
        rec: &mut [f32],
    ) -> f64 {
        if self.quantum.is_some() {
            return hardest.set.fitness_above(net, threshold);
        }
        if self.total <= 0.0 {
            return 0.0;
        }
        // A recursive f32 sum of m non-negative terms is off by at most (m − 1)·u of their
        // sum (u = 2⁻²⁴); a kernel's sum is sixteen lanes of n/16 terms, their sum, and the
        // suffix sums of the weights: for both orders together well within (n + 128)·u.
        let slack = (self.target.len() + 8 * LANES) as f64 * f64::from(f32::EPSILON) / 2.0;
        let bound = ((threshold - slack) * self.total) as f32;
        let s = score_rec(&hardest.set, net, bound, rec);
        if s < bound {
            return f64::from(s) / self.total;
        }
        let mut lanes = [0.0f32; LANES];
        for at in hardest.at.chunks_exact(LANES) {
            for (lane, &p) in lanes.iter_mut().zip(at) {
                *lane += rec[p as usize];
            }
        }
        f64::from(lanes.iter().sum::<f32>()) / self.total
    }

    /// Share of positive examples whose action the network takes, and of negative examples
    /// whose action it avoids (unweighted).
    pub fn accuracy(&self, net: &Ffnn) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let mut x = vec![0.0f32; self.inputs];
        let mut right = 0usize;
        for j in 0..self.n {
            for (i, v) in x.iter_mut().enumerate() {
                *v = self.cols[i][j];
            }
            let hit = net.decide(&x).index() as u8 == self.target[j];
            if hit != (self.negative[j] > 0.0) {
                right += 1;
            }
        }
        right as f64 / self.n as f64
    }
}

/// The power of two that every weight is a whole multiple of, when there is one no finer
/// than 2⁻⁸ and twice the total in those units stays within f32's 24-bit significand: then
/// every partial sum of the weights, in any order, and every bound halfway between two such
/// sums is exact. Integer weights (the peer's data) and the paper's rules' 1 and ½ qualify;
/// class-balanced weights do not.
fn exact_quantum(weight: &[f32], total: f64) -> Option<f32> {
    (0..=8).find_map(|k| {
        let scale = (1u32 << k) as f32;
        let whole = weight
            .iter()
            .all(|&w| w >= 0.0 && (w * scale).fract() == 0.0);
        (whole && total * f64::from(scale) * 2.0 <= f64::from(1u32 << 24)).then(|| 1.0 / scale)
    })
}

/// A hidden node's transfer function over a lane of examples; `near` as [`Ffnn::near`].
#[inline(always)]
fn apply_transfer(t: Transfer, acc: &mut [f32; LANES], near: bool) {
    match t {
        Transfer::Discrete => {
            for a in acc.iter_mut() {
                *a = if *a >= 0.0 { 1.0 } else { 0.0 };
            }
        }
        Transfer::Linear => {}
        Transfer::Sigmoid if near => {
            for a in acc.iter_mut() {
                *a = sigmoid_near(*a);
            }
        }
        Transfer::Sigmoid => {
            for a in acc.iter_mut() {
                *a = sigmoid(*a);
            }
        }
    }
}

/// Adds a hidden node's activations, times its output weights `w` (one per output), to the
/// three outputs.
#[inline(always)]
fn add_node(out: &mut [[f32; LANES]; OUTPUTS], w: [f32; OUTPUTS], acc: &[f32; LANES]) {
    for (o, w) in out.iter_mut().zip(w) {
        for l in 0..LANES {
            o[l] = w.mul_add(acc[l], o[l]);
        }
    }
}

/// Each example's share of the score in one lane of examples, from the three outputs: its
/// weight when the argmax (first on ties, branch-free) is its target, else 0; a negative
/// example's when the network does something else.
#[inline(always)]
fn lane_shares(d: &Dataset, base: usize, out: &[[f32; LANES]; OUTPUTS]) -> [f32; LANES] {
    let t: &[f32; LANES] = d.target_f[base..base + LANES].try_into().expect("lanes");
    let w: &[f32; LANES] = d.weight[base..base + LANES].try_into().expect("lanes");
    let neg: &[f32; LANES] = d.negative[base..base + LANES].try_into().expect("lanes");
    let mut share = [0.0f32; LANES];
    for l in 0..LANES {
        let (a, b, c) = (out[0][l], out[1][l], out[2][l]);
        // (Plain comparisons: f32::max's NaN rules would keep this loop scalar.)
        let ab = if b > a { 1.0 } else { 0.0 };
        let m = if b > a { b } else { a };
        let best = if c > m { 2.0 } else { ab };
        // It pays when the argmax is the target of a positive or not the target of a
        // negative: a factor of exactly 1 or 0, as `hit + neg·(1 − 2·hit)` was, by two
        // comparisons and a select instead of five operations.
        let pays = (best == t[l]) != (neg[l] != 0.0);
        share[l] = w[l] * if pays { 1.0 } else { 0.0 };
    }
    share
}

/// Scores one lane of examples into the per-lane sums, and each example's share into `rec`
/// when it holds them (an empty `rec` records nothing); returns the lane's sum, for
/// pruning. (Summing each lane's shares into a running total, rather than the per-lane
/// sums at every check, keeps those sums one vector: summed at the checks, the compiler
/// kept them as eight pairs, two dozen shuffles and adds per lane.)
#[inline(always)]
fn score_lanes<S: LaneSum>(
    d: &Dataset,
    base: usize,
    out: &[[f32; LANES]; OUTPUTS],
    lanes: &mut [f32; LANES],
    rec: &mut [f32],
) -> f32 {
    let share = lane_shares(d, base, out);
    if let Some(r) = rec.get_mut(base..base + LANES) {
        r.copy_from_slice(&share);
    }
    for l in 0..LANES {
        lanes[l] += share[l];
    }
    S::sum(&share)
}

/// The sum of a lane of examples' shares, for pruning only: any order will do there (see
/// [`pruned`]), so each vector unit sums a register its own way. (Written portably, the
/// compiler builds the sum from two-float pieces: two dozen shuffles and adds per lane.)
trait LaneSum {
    /// The sixteen values' sum, in some order.
    fn sum(x: &[f32; LANES]) -> f32;
}

/// In turn, on any CPU.
struct Portable;

impl LaneSum for Portable {
    #[inline(always)]
    fn sum(x: &[f32; LANES]) -> f32 {
        x.iter().sum()
    }
}

/// One AVX-512 register's halves added down to one value. Only the kernels compiled for
/// AVX-512 (`score_avx512`, reached only once the CPU was checked for it) use this type.
#[cfg(target_arch = "x86_64")]
struct Avx512;

#[cfg(target_arch = "x86_64")]
impl LaneSum for Avx512 {
    #[inline(always)]
    fn sum(x: &[f32; LANES]) -> f32 {
        // SAFETY: this type is used only inside `score_avx512`, which runs only once the
        // CPU was checked for AVX-512F.
        unsafe { sum_avx512(x) }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn sum_avx512(x: &[f32; LANES]) -> f32 {
    use std::arch::x86_64::{_mm512_loadu_ps, _mm512_reduce_add_ps};
    // SAFETY: `x` is sixteen readable floats.
    _mm512_reduce_add_ps(unsafe { _mm512_loadu_ps(x.as_ptr()) })
}

/// Two AVX registers added, then halved down to one value; used only by `score_avx2`.
#[cfg(target_arch = "x86_64")]
struct Avx2;

#[cfg(target_arch = "x86_64")]
impl LaneSum for Avx2 {
    #[inline(always)]
    fn sum(x: &[f32; LANES]) -> f32 {
        // SAFETY: this type is used only inside `score_avx2`, which runs only once the CPU
        // was checked for AVX2.
        unsafe { sum_avx2(x) }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn sum_avx2(x: &[f32; LANES]) -> f32 {
    use std::arch::x86_64::*;
    // SAFETY: `x` is sixteen readable floats, read as two halves of eight.
    let (lo, hi) = unsafe {
        (
            _mm256_loadu_ps(x.as_ptr()),
            _mm256_loadu_ps(x.as_ptr().add(8)),
        )
    };
    let v = _mm256_add_ps(lo, hi);
    let v = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let v = _mm_add_ps(v, _mm_movehl_ps(v, v));
    _mm_cvtss_f32(_mm_add_ss(v, _mm_movehdup_ps(v)))
}

/// Pruning: once even a perfect rest could not reach `bound`, the exact score no longer
/// matters (the caller only needs to know it is below); returns that upper bound.
#[inline(always)]
fn pruned(d: &Dataset, base: usize, n: usize, bound: f32, run: f32) -> Option<f32> {
    if !base.is_multiple_of(PRUNE_EVERY) || base >= n {
        return None;
    }
    // `run` is the lanes' sums summed in turn: any order is safe here, as the bound leaves
    // room for f32 rounding in any order, and the value of a pruned score only has to fall
    // below its bound (no score that is kept is summed here).
    let upper = run + d.remaining[base / LANES];
    (upper < bound).then_some(upper)
}

/// The network's three outputs on the [`LANES`] examples from `base`, everything in
/// registers: for each hidden node the weighted sum of the input columns, its transfer
/// function, and its share of the three outputs.
#[inline(always)]
fn outputs_generic<const NEAR: bool>(
    d: &Dataset,
    net: &Ffnn,
    base: usize,
) -> [[f32; LANES]; OUTPUTS] {
    let (ih, ho) = net.weights.split_at(net.inputs * net.hidden);
    let inputs = net.inputs.min(d.inputs);
    let mut out = [[0.0f32; LANES]; OUTPUTS];
    for h in 0..net.hidden {
        let row = &ih[h * net.inputs..h * net.inputs + inputs];
        let mut acc = [0.0f32; LANES];
        for (i, &w) in row.iter().enumerate() {
            let col: &[f32; LANES] = d.cols[i][base..base + LANES]
                .try_into()
                .expect("columns are padded to whole lanes");
            for l in 0..LANES {
                acc[l] = w.mul_add(col[l], acc[l]);
            }
        }
        apply_transfer(net.transfer[h], &mut acc, NEAR);
        let hd = net.hidden;
        add_node(&mut out, [ho[h], ho[hd + h], ho[2 * hd + h]], &acc);
    }
    out
}

/// The network on [`LANES`] examples at a time ([`outputs_generic`]), then the argmax
/// against the target, accumulated per lane so the sum runs in a fixed order
/// (deterministic) and vectorizes.
#[inline(always)]
fn score_generic<const NEAR: bool, S: LaneSum>(
    d: &Dataset,
    net: &Ffnn,
    bound: f32,
    rec: &mut [f32],
) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let mut run = 0.0f32;
    let n = d.target.len();
    let mut base = 0;
    while base + LANES <= n {
        let out = outputs_generic::<NEAR>(d, net, base);
        run += score_lanes::<S>(d, base, &out, &mut lanes, rec);
        base += LANES;
        if let Some(upper) = pruned(d, base, n, bound, run) {
            return upper;
        }
    }
    lanes.iter().sum()
}

/// The same network on [`LANES`] examples at a time, for a shape known at compile time:
/// all hidden pre-activations are built together input by input, so the multiply-adds of
/// different nodes are independent (no latency chain), and everything stays in registers.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops over fixed lanes are what vectorizes
fn score_fixed<const I: usize, const H: usize, const NEAR: bool, S: LaneSum>(
    d: &Dataset,
    net: &Ffnn,
    bound: f32,
    rec: &mut [f32],
) -> f32 {
    let (ih, ho) = net.weights.split_at(I * H);
    let mut w_ih = [[0.0f32; I]; H];
    for (h, row) in w_ih.iter_mut().enumerate() {
        row.copy_from_slice(&ih[h * I..(h + 1) * I]);
    }
    let mut w_ho = [[0.0f32; H]; OUTPUTS];
    for (k, row) in w_ho.iter_mut().enumerate() {
        row.copy_from_slice(&ho[k * H..(k + 1) * H]);
    }
    let transfer: [Transfer; H] = std::array::from_fn(|h| net.transfer[h]);
    let mut lanes = [0.0f32; LANES];
    let mut run = 0.0f32;
    let n = d.target.len();
    // Every column cut to the examples' length once: in the lane loop each is then a
    // pointer already at hand, checked against the loop's own bound (read through the
    // set, each lane reloaded every column's pointer and length and checked it).
    let cols: [&[f32]; I] = std::array::from_fn(|i| &d.cols[i][..n]);
    let mut base = 0;
    while base + LANES <= n {
        let mut acc = [[0.0f32; LANES]; H];
        for i in 0..I {
            let col: &[f32; LANES] = cols[i][base..base + LANES]
                .try_into()
                .expect("columns are padded to whole lanes");
            for h in 0..H {
                let w = w_ih[h][i];
                for l in 0..LANES {
                    acc[h][l] = w.mul_add(col[l], acc[h][l]);
                }
            }
        }
        for h in 0..H {
            apply_transfer(transfer[h], &mut acc[h], NEAR);
        }
        let mut out = [[0.0f32; LANES]; OUTPUTS];
        for h in 0..H {
            for k in 0..OUTPUTS {
                let w = w_ho[k][h];
                for l in 0..LANES {
                    out[k][l] = w.mul_add(acc[h][l], out[k][l]);
                }
            }
        }
        run += score_lanes::<S>(d, base, &out, &mut lanes, rec);
        base += LANES;
        if let Some(upper) = pruned(d, base, n, bound, run) {
            return upper;
        }
    }
    lanes.iter().sum()
}

/// A few inputs (the reactive shapes: ML, MR, and a cue or not), up to [`NODES_MAX`]
/// hidden nodes, on [`LANES`] examples at a time: the input lanes loaded once per lane, then
/// node by node its pre-activation, transfer and share of the outputs, so only the three
/// output lanes stay live (the all-nodes-at-once layout of [`score_fixed`] spills at these
/// shapes: twice as slow at two inputs, four times at three). Each output weight is spread
/// over a lane once per network: read as a scalar, each cost a load and a broadcast per
/// node in every lane, a fifth of the lane's vector work (spread, the peer's reactive job
/// ran 1.03–1.13× as fast). The sums run in the general kernel's order.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops over fixed lanes are what vectorizes
fn score_nodes<const I: usize, const NEAR: bool, S: LaneSum>(
    d: &Dataset,
    net: &Ffnn,
    bound: f32,
    rec: &mut [f32],
) -> f32 {
    // [`score_rec`] sends more nodes to the general kernel. (With that choice made in this
    // kernel or in [`score_any`], or the spread weights built by `array::from_fn`, the
    // kernel compiled to 0.91–0.95× the speed.)
    debug_assert!(
        net.hidden <= NODES_MAX,
        "score_rec sends more to the general kernel"
    );
    let hidden = net.hidden.min(NODES_MAX);
    let (ih, ho) = net.weights.split_at(I * net.hidden);
    let (ho0, ho12) = ho.split_at(net.hidden);
    let (ho1, ho2) = ho12.split_at(net.hidden);
    let mut spread = [[[0.0f32; LANES]; OUTPUTS]; NODES_MAX];
    for h in 0..hidden {
        spread[h] = [[ho0[h]; LANES], [ho1[h]; LANES], [ho2[h]; LANES]];
    }
    let mut lanes = [0.0f32; LANES];
    let mut run = 0.0f32;
    let n = d.target.len();
    let mut base = 0;
    while base + LANES <= n {
        let x: [&[f32; LANES]; I] = std::array::from_fn(|i| {
            d.cols[i][base..base + LANES]
                .try_into()
                .expect("columns are padded to whole lanes")
        });
        let mut out = [[0.0f32; LANES]; OUTPUTS];
        // Each node's input and output weights by iterators, not indices: no bounds checks
        // between the multiply-adds.
        for ((&t, w), wo) in net
            .transfer
            .iter()
            .zip(ih.chunks_exact(I))
            .zip(&spread[..hidden])
        {
            let mut acc = [0.0f32; LANES];
            for i in 0..I {
                for l in 0..LANES {
                    acc[l] = w[i].mul_add(x[i][l], acc[l]);
                }
            }
            apply_transfer(t, &mut acc, NEAR);
            for (o, wk) in out.iter_mut().zip(wo) {
                for l in 0..LANES {
                    o[l] = wk[l].mul_add(acc[l], o[l]);
                }
            }
        }
        run += score_lanes::<S>(d, base, &out, &mut lanes, rec);
        base += LANES;
        if let Some(upper) = pruned(d, base, n, bound, run) {
            return upper;
        }
    }
    lanes.iter().sum()
}

/// Hidden nodes [`score_nodes`] takes; [`score_rec`] sends more to [`score_generic`] (the
/// same sums).
const NODES_MAX: usize = 8;

/// Picks the compiled shape, or the general kernel, and the network's sigmoid.
#[inline(always)]
fn score_any<S: LaneSum>(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    let near = net.near();
    if net.inputs == d.inputs {
        match (net.inputs, net.hidden, near) {
            (2, _, true) => return score_nodes::<2, true, S>(d, net, bound, rec),
            (2, _, false) => return score_nodes::<2, false, S>(d, net, bound, rec),
            // With a cue beside ML, MR (`[ears] cues`, a room's default: the sub-band
            // balance).
            (3, _, false) => return score_nodes::<3, false, S>(d, net, bound, rec),
            (8, 8, false) => return score_fixed::<8, 8, false, S>(d, net, bound, rec),
            (8, 6, false) => return score_fixed::<8, 6, false, S>(d, net, bound, rec),
            (12, 8, false) => return score_fixed::<12, 8, false, S>(d, net, bound, rec),
            _ => {}
        }
    }
    score_generic_any::<S>(d, net, bound, rec)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn score_avx512(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    score_any::<Avx512>(d, net, bound, rec)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn score_avx2(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    score_any::<Avx2>(d, net, bound, rec)
}

/// The weighted score of `net` on `d`. Every path runs the same operations in the same
/// order (fused multiply-adds are exactly rounded in hardware and in software alike, and
/// the fixed-shape kernels sum in the general kernel's order), so the result does not
/// depend on the CPU.
fn score(d: &Dataset, net: &Ffnn, bound: f32) -> f32 {
    score_rec(d, net, bound, &mut [])
}

/// The vector unit the kernels run on: the widest this CPU has of those they are compiled
/// for.
#[derive(Clone, Copy)]
enum Unit {
    #[cfg(target_arch = "x86_64")]
    Avx512,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    Portable,
}

fn unit() -> Unit {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma")
        {
            return Unit::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Unit::Avx2;
        }
    }
    Unit::Portable
}

/// [`score`], each example's share written into `rec` (one per padded example) as far as
/// the evaluation goes. A network of a few inputs and more than [`NODES_MAX`] hidden nodes
/// takes the general kernel (the same sums), chosen here so that [`score_any`] need not ask
/// (see [`score_nodes`]).
fn score_rec(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    let wide = net.hidden > NODES_MAX && net.inputs <= 3;
    match (unit(), wide) {
        // SAFETY (each vector unit's arm): `unit` names a unit only once the CPU was
        // checked for the features its functions are compiled for; they are otherwise the
        // safe generic code.
        #[cfg(target_arch = "x86_64")]
        (Unit::Avx512, false) => unsafe { score_avx512(d, net, bound, rec) },
        #[cfg(target_arch = "x86_64")]
        (Unit::Avx512, true) => unsafe { score_wide_avx512(d, net, bound, rec) },
        #[cfg(target_arch = "x86_64")]
        (Unit::Avx2, false) => unsafe { score_avx2(d, net, bound, rec) },
        #[cfg(target_arch = "x86_64")]
        (Unit::Avx2, true) => unsafe { score_wide_avx2(d, net, bound, rec) },
        (Unit::Portable, false) => score_any::<Portable>(d, net, bound, rec),
        (Unit::Portable, true) => score_generic_any::<Portable>(d, net, bound, rec),
    }
}

/// The general kernel with the network's sigmoid.
#[inline(always)]
fn score_generic_any<S: LaneSum>(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    if net.near() {
        score_generic::<true, S>(d, net, bound, rec)
    } else {
        score_generic::<false, S>(d, net, bound, rec)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
fn score_wide_avx512(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    score_generic_any::<Avx512>(d, net, bound, rec)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn score_wide_avx2(d: &Dataset, net: &Ffnn, bound: f32, rec: &mut [f32]) -> f32 {
    score_generic_any::<Avx2>(d, net, bound, rec)
}

/// GA settings. Defaults: population 100, top 20 %, 200 generations (§8.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaConfig {
    /// Individuals per generation.
    pub population: usize,
    /// Share of the population kept as the elite, 0.10–0.33 (the paper's topPercent).
    pub top_percent: f64,
    /// Generations M.
    pub generations: usize,
    /// Stop early once the best fitness reaches this.
    pub target_fitness: f64,
    /// Probability that a child's weight is mutated.
    pub mutation_rate: f64,
    /// Standard deviation of a weight mutation.
    pub mutation_sigma: f64,
    /// Probability that a child's transfer function is redrawn.
    pub transfer_mutation_rate: f64,
    /// Threads for evaluation (1 = this thread only); results do not depend on it.
    pub threads: usize,
}

impl Default for GaConfig {
    fn default() -> Self {
        Self {
            population: 100,
            top_percent: 0.20,
            generations: 200,
            target_fitness: 1.0,
            mutation_rate: 0.10,
            mutation_sigma: 0.10,
            transfer_mutation_rate: 0.05,
            threads: 1,
        }
    }
}

impl GaConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), String> {
        if self.population < 4 {
            return Err(format!("population {} must be at least 4", self.population));
        }
        if !(0.10..=0.33).contains(&self.top_percent) {
            return Err(format!(
                "top_percent {} must lie in 0.10..=0.33 (the paper's range)",
                self.top_percent
            ));
        }
        if self.generations == 0 {
            return Err("generations must be at least 1".into());
        }
        Ok(())
    }
}

/// What a generation reports to the callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Generation just finished, from 1.
    pub generation: usize,
    /// Best fitness so far.
    pub best: f64,
    /// Mean fitness of the elite.
    pub elite_mean: f64,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The best network found.
    pub best: Ffnn,
    /// Its fitness.
    pub fitness: f64,
    /// Generations run.
    pub generations: usize,
    /// Best fitness after each generation.
    pub history: Vec<f64>,
}

fn random_net(rng: &mut ChaCha8Rng, inputs: usize, hidden: usize) -> Ffnn {
    let q = Ffnn::weight_count(inputs, hidden);
    Ffnn {
        inputs,
        hidden,
        weights: (0..q).map(|_| rng.gen_range(-1.0f32..=1.0)).collect(),
        transfer: (0..hidden)
            .map(|_| Transfer::from_code(rng.gen_range(0..3)))
            .collect(),
    }
}

/// The examples the elite miss most, by weight, hardest first: where a child that cannot
/// enter the elite shows it soonest.
struct Hardest {
    set: Dataset,
    /// Where each example of the set in its own order (and each padding) is in `set`.
    at: Vec<u32>,
}

impl Hardest {
    /// `data` in its own order.
    fn new(data: &Dataset) -> Hardest {
        Hardest {
            set: data.clone(),
            at: (0..data.target.len() as u32).collect(),
        }
    }

    /// `data` laid out in `order` (a permutation of its examples).
    fn reorder(&mut self, data: &Dataset, order: &[u32]) {
        self.set.reorder_from(data, order);
        for (p, &j) in order.iter().enumerate() {
            self.at[j as usize] = p as u32;
        }
    }
}

/// Evaluates `pop[from..]` into `fit[from..]`, over `threads` threads, ruling children
/// out on `hardest` first ([`Dataset::fitness_above_via`]).
fn evaluate(
    d: &Dataset,
    hardest: &Hardest,
    pop: &[Ffnn],
    fit: &mut [f64],
    from: usize,
    threads: usize,
    threshold: f64,
) {
    let todo = &pop[from..];
    let out = &mut fit[from..];
    if threads <= 1 || todo.len() < 2 * threads {
        let mut rec = vec![0.0f32; d.target.len()];
        for (net, f) in todo.iter().zip(out) {
            *f = d.fitness_above_via(hardest, net, threshold, &mut rec);
        }
        return;
    }
    let per = todo.len().div_ceil(threads);
    std::thread::scope(|s| {
        for (nets, fs) in todo.chunks(per).zip(out.chunks_mut(per)) {
            s.spawn(move || {
                let mut rec = vec![0.0f32; d.target.len()];
                for (net, f) in nets.iter().zip(fs) {
                    *f = d.fitness_above_via(hardest, net, threshold, &mut rec);
                }
            });
        }
    });
}

/// An integer that orders as `x` does under [`f32::total_cmp`].
fn total_order_key(x: f32) -> u32 {
    let b = x.to_bits() as i32;
    ((b ^ (((b >> 31) as u32) >> 1) as i32) as u32) ^ 0x8000_0000
}

/// Gaps counted in the table of powers; a longer one (about one draw in five at the GA's
/// rate 0.1) takes the logarithm. (A table as long as the genome cost the memory-based
/// net's 88 genes more than the logarithms it saved.)
const GAP_TABLE: usize = 16;

/// The gaps between the genes a mutation at rate p picks: ⌊ln u / ln(1 − p)⌋ for a uniform
/// draw u, one draw per mutation instead of one per gene.
struct Gaps {
    p: f64,
    ln_q: f64,
    /// (1 − p)^k · (1 − 1e-9), k = 0..=genes: a draw under it is surely a gap of at least k
    /// (the margin is far over the rounding of the logarithm and of the power).
    surely_past: Vec<f64>,
    /// (1 − p)^k, k = 0..=min(genes + 1, [`GAP_TABLE`]), decreasing: the gap is k exactly
    /// when (1 − p)^(k+1) < u ≤ (1 − p)^k, so k is how many of the powers from k = 1 on are
    /// at least u. Then −1 (under every draw) to [`GAP_TABLE`] entries past k = 0.
    power: [f64; GAP_TABLE + 1],
}

impl Gaps {
    fn new(p: f64, genes: usize) -> Gaps {
        let ln_q = (1.0 - p).ln();
        let pow = |k: usize| (ln_q * k as f64).exp();
        let surely_past = (0..=genes).map(|k| pow(k) * (1.0 - 1e-9)).collect();
        let power = std::array::from_fn(|k| if k <= genes + 1 { pow(k) } else { -1.0 });
        Gaps {
            p,
            ln_q,
            surely_past,
            power,
        }
    }

    /// The next gap — or, when the draw alone makes it certain that the gap reaches past
    /// the `left` genes still to come, `left` itself without the logarithm: either way the
    /// loop ends there, after the same draws.
    #[inline(always)]
    fn draw(&self, rng: &mut ChaCha8Rng, left: usize) -> usize {
        if self.p <= 0.0 {
            return usize::MAX;
        }
        if self.p >= 1.0 {
            return 0;
        }
        let u: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
        if self.surely_past.get(left).is_some_and(|&t| u < t) {
            return left;
        }
        self.of(u)
    }

    /// The gap a draw `u` makes: ⌊ln u / ln(1 − p)⌋. Counted in the table of powers (every
    /// power compared at once, one bit each, the bits counted: no branch, no chain; summed
    /// as 64-bit lanes the count cost 1.04–1.07× the reactive job's time) where `u` is clear of
    /// both powers that bracket it by far more than the logarithm's and the powers'
    /// rounding (then the logarithm gives the same k), by the logarithm itself otherwise:
    /// the same gaps.
    #[inline(always)]
    fn of(&self, u: f64) -> usize {
        // One bit per power (the comparisons' masks), counted.
        let mut at_least = 0u32;
        for (j, &t) in self.power[1..].iter().enumerate() {
            at_least |= u32::from(t >= u) << j;
        }
        let k = at_least.count_ones() as usize;
        if let (Some(&hi), Some(&lo)) = (self.power.get(k), self.power.get(k + 1)) {
            // (No `lo`, or a padding one, means the gap reaches past the table: the logarithm
            // says how far.)
            if u < hi * (1.0 - 1e-9) && lo > 0.0 && u > lo * (1.0 + 1e-9) {
                return k;
            }
        }
        self.by_log(u)
    }

    /// The gap by the logarithm.
    fn by_log(&self, u: f64) -> usize {
        (u.ln() / self.ln_q).floor().min(1e9) as usize
    }
}

/// Uniform crossover of the transfer functions: bit `first + h` of `masks` picks `b`'s
/// function h over `a`'s. Sixteen at a time as bytes in vector lanes: one at a time, the
/// compiler turns the pick into a branch on the random bit (mispredicted half the time)
/// whatever the source says.
#[inline]
fn cross_transfers(
    child: &mut [Transfer],
    a: &[Transfer],
    b: &[Transfer],
    masks: &[u64],
    first: usize,
) {
    const W: usize = 16;
    let bit = |j: usize| (masks[j / 64] >> (j % 64)) & 1;
    for (s, ((c, a), b)) in child
        .chunks_mut(W)
        .zip(a.chunks(W))
        .zip(b.chunks(W))
        .enumerate()
    {
        let word = (0..c.len()).fold(0u64, |w, k| w | (bit(first + s * W + k) << k));
        let (mut ca, mut cb) = ([0u8; W], [0u8; W]);
        for ((x, y), (&ta, &tb)) in ca.iter_mut().zip(&mut cb).zip(a.iter().zip(b)) {
            (*x, *y) = (ta.code(), tb.code());
        }
        let mut cc = [0u8; W];
        for k in 0..W {
            let m = (((word >> k) & 1) as u8).wrapping_neg();
            cc[k] = ca[k] ^ ((ca[k] ^ cb[k]) & m);
        }
        for (t, &code) in c.iter_mut().zip(&cc) {
            *t = Transfer::from_code(code);
        }
    }
}

/// Uniform crossover of the weights: bit j of `masks` picks `b`'s weight j over `a`'s. A
/// word of bits at a time, each bit widened to a lane mask by a shift, so the loop runs in
/// vector lanes (one load per parent, a blend) where picking each parent's address by its
/// bit compiled to one scalar load per weight.
#[inline]
fn cross_weights(child: &mut [f32], a: &[f32], b: &[f32], masks: &[u64]) {
    const W: usize = 32;
    let words = masks.iter().flat_map(|&m| [m as u32, (m >> 32) as u32]);
    for (((c, a), b), word) in child
        .chunks_mut(W)
        .zip(a.chunks(W))
        .zip(b.chunks(W))
        .zip(words)
    {
        if let (Ok(c), Ok(a), Ok(b)) = (
            <&mut [f32; W]>::try_from(&mut *c),
            <&[f32; W]>::try_from(a),
            <&[f32; W]>::try_from(b),
        ) {
            for k in 0..W {
                c[k] = pick(a[k], b[k], word, k);
            }
        } else {
            for (k, (c, (&wa, &wb))) in c.iter_mut().zip(a.iter().zip(b)).enumerate() {
                *c = pick(wa, wb, word, k);
            }
        }
    }
}

/// `b` where bit `k` of `word` is set, else `a`: by a mask, not a branch.
#[inline(always)]
fn pick(a: f32, b: f32, word: u32, k: usize) -> f32 {
    let m = ((word >> k) & 1).wrapping_neg();
    let (xa, xb) = (a.to_bits(), b.to_bits());
    f32::from_bits(xa ^ ((xa ^ xb) & m))
}

/// Runs the Elite GA on `data` for a network with `hidden` nodes, seeded with `seed_net`
/// when given (the current best, §8.5), deterministic for `seed`. `progress` is called after
/// every generation.
pub fn evolve(
    data: &Dataset,
    hidden: usize,
    cfg: &GaConfig,
    seed: u64,
    seed_net: Option<&Ffnn>,
    progress: impl FnMut(Progress),
) -> Outcome {
    evolve_in(data, hidden, cfg, seed, seed_net, progress, true)
}

/// [`evolve`], its children scored hardest examples first or (the reference the tests
/// hold it to) in the set's own order.
fn evolve_in(
    data: &Dataset,
    hidden: usize,
    cfg: &GaConfig,
    seed: u64,
    seed_net: Option<&Ffnn>,
    mut progress: impl FnMut(Progress),
    hardest_first: bool,
) -> Outcome {
    let inputs = data.inputs();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pop_n = cfg.population.max(4);
    let elite_n = ((pop_n as f64 * cfg.top_percent).round() as usize).clamp(2, pop_n - 1);
    let mut pop: Vec<Ffnn> = (0..pop_n)
        .map(|_| random_net(&mut rng, inputs, hidden))
        .collect();
    if let Some(s) = seed_net.filter(|s| s.inputs == inputs && s.hidden == hidden) {
        pop[0] = s.clone();
    }
    // Children are scored hardest examples first (those the elite miss most, by weight):
    // one that cannot enter the elite is found out sooner; see [`Dataset::fitness_above_via`]
    // for why no score changes.
    let mut hardest = Hardest::new(data);
    let mut fit = vec![0.0; pop_n];
    evaluate(
        data,
        &hardest,
        &pop,
        &mut fit,
        0,
        cfg.threads,
        f64::NEG_INFINITY,
    );
    let normal =
        Normal::new(0.0f32, cfg.mutation_sigma as f32).unwrap_or(Normal::new(0.0, 0.25).unwrap());
    let mut history = Vec::with_capacity(cfg.generations);
    let mut order: Vec<usize> = (0..pop_n).collect();
    let mut generations = 0;
    let mut next: Vec<Ffnn> = pop.clone();
    let mut next_fit = vec![0.0; pop_n];
    // The geometric gaps between mutated genes: one draw per mutation instead of one per
    // gene (see [`Gaps`]).
    let weight_gaps = Gaps::new(cfg.mutation_rate, Ffnn::weight_count(inputs, hidden));
    let transfer_gaps = Gaps::new(cfg.transfer_mutation_rate, hidden);
    let q = Ffnn::weight_count(inputs, hidden);
    let mut masks = vec![0u64; (q + hidden).div_ceil(64)];
    let mut share = vec![0.0f32; data.target.len()];
    let mut missed = vec![0.0f32; data.n];
    let mut by_miss: Vec<u32> = (0..data.n as u32).collect();
    let mut keyed: Vec<u64> = Vec::with_capacity(data.n);
    for g in 1..=cfg.generations {
        // Rank: best first; ties keep the older (lower index) individual first. Only the
        // elite's ranks are used, and the order is total, so selecting them and sorting
        // those alone gives the same elite in the same order as sorting everyone.
        let rank = |&a: &usize, &b: &usize| fit[b].total_cmp(&fit[a]).then(a.cmp(&b));
        order.select_nth_unstable_by(elite_n - 1, rank);
        order[..elite_n].sort_unstable_by(rank);
        for (slot, &i) in order[..elite_n].iter().enumerate() {
            next[slot].weights.copy_from_slice(&pop[i].weights);
            next[slot].transfer.copy_from_slice(&pop[i].transfer);
            next_fit[slot] = fit[i];
        }
        for c in elite_n..pop_n {
            let (elite, rest) = next.split_at_mut(elite_n);
            let child = &mut rest[c - elite_n];
            let a = &elite[rng.gen_range(0..elite_n)];
            let b = &elite[rng.gen_range(0..elite_n)];
            // Uniform crossover: one random bit per gene (weights, then transfer functions)
            // picks the parent; the bits are drawn first, and each choice is branch-free (a
            // branch on a random bit mispredicts half the time).
            for word in masks.iter_mut() {
                *word = rng.gen();
            }
            cross_weights(&mut child.weights, &a.weights, &b.weights, &masks);
            cross_transfers(&mut child.transfer, &a.transfer, &b.transfer, &masks, q);
            let mut j = weight_gaps.draw(&mut rng, q);
            while j < q {
                let w = &mut child.weights[j];
                *w = (*w + normal.sample(&mut rng)).clamp(-1.0, 1.0);
                j = j.saturating_add(1 + weight_gaps.draw(&mut rng, q - j - 1));
            }
            let len = child.transfer.len();
            let mut j = transfer_gaps.draw(&mut rng, len);
            while j < len {
                child.transfer[j] = Transfer::from_code(rng.gen_range(0..3));
                j = j.saturating_add(1 + transfer_gaps.draw(&mut rng, len - j - 1));
            }
            next_fit[c] = 0.0;
        }
        // The elite keep their fitness; only the children are evaluated.
        // A child that cannot beat the weakest elite never joins the next elite (ties go
        // to the elite, which rank first), so its exact fitness is not needed.
        let threshold = next_fit[..elite_n]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        if hardest_first && (g - 1) % REORDER_EVERY == 0 {
            missed.fill(0.0);
            for net in &next[..elite_n] {
                score_rec(data, net, f32::NEG_INFINITY, &mut share);
                for ((m, &s), &w) in missed.iter_mut().zip(&share).zip(&data.weight) {
                    *m += w - s;
                }
            }
            // Most missed first, ties by index: as integer keys, one comparison each, in
            // the order `f32::total_cmp` gives.
            keyed.clear();
            keyed.extend(
                missed
                    .iter()
                    .enumerate()
                    .map(|(j, &m)| (u64::from(!total_order_key(m)) << 32) | j as u64),
            );
            keyed.sort_unstable();
            by_miss.clear();
            by_miss.extend(keyed.iter().map(|&k| k as u32));
            hardest.reorder(data, &by_miss);
        }
        evaluate(
            data,
            &hardest,
            &next,
            &mut next_fit,
            elite_n,
            cfg.threads,
            threshold,
        );
        std::mem::swap(&mut pop, &mut next);
        std::mem::swap(&mut fit, &mut next_fit);
        let best = fit.iter().copied().fold(f64::MIN, f64::max);
        let elite_mean = fit[..elite_n].iter().sum::<f64>() / elite_n as f64;
        history.push(best);
        generations = g;
        progress(Progress {
            generation: g,
            best,
            elite_mean,
        });
        if best >= cfg.target_fitness {
            break;
        }
    }
    let best_i = (0..pop_n)
        .max_by(|&a, &b| fit[a].total_cmp(&fit[b]).then(b.cmp(&a)))
        .unwrap_or(0);
    Outcome {
        best: pop[best_i].clone(),
        fitness: fit[best_i],
        generations,
        history,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::Action;

    fn ex(l: f32, r: f32, a: Action, positive: bool) -> Example {
        Example {
            inputs: vec![l, r],
            action: a,
            positive,
            weight: 1.0,
            tick: 0,
        }
    }

    #[test]
    fn the_integer_key_orders_as_total_cmp() {
        let xs = [
            f32::NEG_INFINITY,
            -3.5,
            -0.0,
            0.0,
            f32::MIN_POSITIVE,
            1.0,
            1.0 + f32::EPSILON,
            7.25,
            f32::INFINITY,
            f32::NAN,
        ];
        for &a in &xs {
            for &b in &xs {
                assert_eq!(
                    total_order_key(a).cmp(&total_order_key(b)),
                    a.total_cmp(&b),
                    "{a} vs {b}"
                );
            }
        }
    }

    /// The gaps skip the logarithm only where the gap surely ends the genome: on a sweep of
    /// draws, each gap is the logarithm's, or (skipped) both reach past what is left.
    #[test]
    fn a_gap_skipped_is_one_that_ends_the_genome() {
        for &p in &[0.02, 0.1, 0.5, 0.9] {
            let g = Gaps::new(p, 40);
            for left in 0..=41usize {
                for i in 1..20_000u32 {
                    let u = f64::from(i) / 20_000.0;
                    let exact = g.by_log(u);
                    let skipped = g.surely_past.get(left).is_some_and(|&t| u < t);
                    if skipped {
                        assert!(exact >= left, "p {p} left {left} u {u}: {exact}");
                    }
                }
                // The threshold sits a hair under (1 − p)^left.
                if let Some(&t) = g.surely_past.get(left) {
                    let q = (1.0 - p).powi(left as i32);
                    assert!(t < q && t > q * (1.0 - 1e-8), "p {p} left {left}");
                }
            }
        }
    }

    /// The table of powers gives the logarithm's gap for every draw: on a sweep, on random
    /// draws, and on draws a few ulps either side of each power (where the table defers to
    /// the logarithm).
    #[test]
    fn the_table_of_powers_gives_the_logarithms_gap() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for &p in &[0.02, 0.05, 0.1, 0.5, 0.9] {
            for genes in [6usize, 30, 88] {
                let g = Gaps::new(p, genes);
                let mut draws: Vec<f64> = (1..20_000u32).map(|i| f64::from(i) / 20_000.0).collect();
                draws.extend((0..20_000).map(|_| rng.gen_range(f64::MIN_POSITIVE..1.0)));
                for &t in &g.power {
                    let mut x = t;
                    for _ in 0..4 {
                        x = x.next_down();
                        draws.push(x);
                    }
                    let mut x = t;
                    for _ in 0..4 {
                        x = x.next_up();
                        draws.push(x);
                    }
                    draws.push(t);
                }
                for &u in draws.iter().filter(|u| **u > 0.0 && **u < 1.0) {
                    assert_eq!(g.of(u), g.by_log(u), "p {p} genes {genes} u {u:e}");
                }
            }
        }
    }

    #[test]
    fn vectorized_score_equals_the_plain_forward_pass() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let examples: Vec<Example> = (0..203)
            .map(|i| {
                ex(
                    rng.gen_range(0.0..1.0),
                    rng.gen_range(0.0..1.0),
                    Action::from_index(i % 3),
                    i % 4 != 0,
                )
            })
            .collect();
        let d = Dataset::new(&examples, 2);
        for _ in 0..20 {
            let net = random_net(&mut rng, 2, 6);
            let mut plain = 0.0;
            for e in &examples {
                let hit = net.decide(&e.inputs) == e.action;
                if hit == e.positive {
                    plain += 1.0;
                }
            }
            assert!((d.fitness(&net) - plain / examples.len() as f64).abs() < 1e-9);
            assert!((d.accuracy(&net) - plain / examples.len() as f64).abs() < 1e-9);
        }
    }

    /// Every kernel — the node-by-node 2- and 3-input ones, the fixed 8-8, 8-6, 12-8 and 3-6
    /// shapes, the generic one (at both sigmoids), and the dispatcher through the CPU's
    /// feature paths — the same bits as the generic kernel's, and against a plain
    /// per-example forward pass ([`Ffnn::outputs`], argmax), on weighted positives and
    /// negatives. Examples whose two best outputs lie within 1e-4 may round either way
    /// (the kernels fuse multiply-adds); their weight is the only slack allowed.
    /// Pruning sums each lane its own way on each vector unit; on every one a bound under
    /// the exact score never prunes (the score comes back, the same bits), and a bound over
    /// it gets a value under it.
    #[test]
    fn every_vector_units_pruning_keeps_a_score_that_reaches_its_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for &(inputs, hidden) in &[(2, 6), (3, 6), (8, 8), (4, 3)] {
            let examples: Vec<Example> = (0..997)
                .map(|i| Example {
                    inputs: (0..inputs).map(|_| rng.gen_range(0.0..1.0)).collect(),
                    action: Action::from_index(i % 3),
                    positive: i % 7 != 0,
                    weight: rng.gen_range(0.1..2.0),
                    tick: 0,
                })
                .collect();
            let d = Dataset::new(&examples, inputs);
            assert!(d.quantum.is_none(), "weights that round: the inexact case");
            type Kernel = fn(&Dataset, &Ffnn, f32, &mut [f32]) -> f32;
            let mut units: Vec<(&str, Kernel)> = vec![("portable", score_any::<Portable>)];
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU was just checked for the kernel's features.
                    units.push(("avx512", |d, n, b, r| unsafe { score_avx512(d, n, b, r) }));
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    units.push(("avx2", |d, n, b, r| unsafe { score_avx2(d, n, b, r) }));
                }
            }
            let mut pruned = vec![0; units.len()];
            for _ in 0..40 {
                let net = random_net(&mut rng, inputs, hidden);
                let exact = score_any::<Portable>(&d, &net, f32::NEG_INFINITY, &mut []);
                for (&(name, unit), pruned) in units.iter().zip(&mut pruned) {
                    let under = exact * (1.0 - 1e-4);
                    let got = unit(&d, &net, under, &mut []);
                    assert_eq!(got.to_bits(), exact.to_bits(), "{name} {inputs}-{hidden}");
                    let over = exact * 1.2 + 1.0;
                    let got = unit(&d, &net, over, &mut []);
                    assert!(
                        got < over,
                        "{name} {inputs}-{hidden}: {got} vs bound {over}"
                    );
                    *pruned += usize::from(got != exact);
                }
            }
            // Each unit's pruning ran (it did not just score everything).
            assert!(
                pruned.iter().all(|&p| p > 20),
                "{inputs}-{hidden}: {pruned:?}"
            );
        }
    }

    #[test]
    fn every_kernel_equals_a_plain_forward_pass() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for &(inputs, hidden) in &[
            (2, 6),
            (2, 3),
            // At `NODES_MAX`, and past it (the general kernel's turn).
            (2, 8),
            (2, 11),
            (3, 9),
            (8, 8),
            (8, 6),
            (8, 5),
            (4, 3),
            (3, 7),
            (3, 6),
            (12, 8),
        ] {
            let examples: Vec<Example> = (0..301)
                .map(|i| Example {
                    inputs: (0..inputs).map(|_| rng.gen_range(0.0..1.0)).collect(),
                    action: Action::from_index(i % 3),
                    positive: i % 5 != 0,
                    weight: [0.5, 1.0, 2.0][i % 3],
                    tick: 0,
                })
                .collect();
            let d = Dataset::new(&examples, inputs);
            for _ in 0..25 {
                let net = random_net(&mut rng, inputs, hidden);
                let (mut plain, mut slack) = (0.0f64, 0.0f64);
                for e in &examples {
                    let o = net.outputs(&e.inputs);
                    let best = crate::core::learn::ffnn::argmax(&o);
                    let mut sorted = o;
                    sorted.sort_by(f32::total_cmp);
                    if sorted[2] - sorted[1] < 1e-4 {
                        slack += e.weight;
                    }
                    if (best == e.action.index()) == e.positive {
                        plain += e.weight;
                    }
                }
                let near = net.near();
                let mut kernels: Vec<(&str, f32)> = vec![
                    ("dispatch", score(&d, &net, f32::NEG_INFINITY)),
                    (
                        "generic",
                        if near {
                            score_generic::<true, Portable>(&d, &net, f32::NEG_INFINITY, &mut [])
                        } else {
                            score_generic::<false, Portable>(&d, &net, f32::NEG_INFINITY, &mut [])
                        },
                    ),
                ];
                if inputs == 2 && hidden <= NODES_MAX {
                    kernels.push((
                        "nodes 2",
                        if near {
                            score_nodes::<2, true, Portable>(&d, &net, f32::NEG_INFINITY, &mut [])
                        } else {
                            score_nodes::<2, false, Portable>(&d, &net, f32::NEG_INFINITY, &mut [])
                        },
                    ));
                }
                if inputs == 3 && !near && hidden <= NODES_MAX {
                    kernels.push((
                        "nodes 3",
                        score_nodes::<3, false, Portable>(&d, &net, f32::NEG_INFINITY, &mut []),
                    ));
                }
                if !near && (inputs, hidden) == (8, 8) {
                    kernels.push((
                        "fixed 8-8",
                        score_fixed::<8, 8, false, Portable>(&d, &net, f32::NEG_INFINITY, &mut []),
                    ));
                }
                if !near && (inputs, hidden) == (8, 6) {
                    kernels.push((
                        "fixed 8-6",
                        score_fixed::<8, 6, false, Portable>(&d, &net, f32::NEG_INFINITY, &mut []),
                    ));
                }
                if !near && (inputs, hidden) == (12, 8) {
                    kernels.push((
                        "fixed 12-8",
                        score_fixed::<12, 8, false, Portable>(&d, &net, f32::NEG_INFINITY, &mut []),
                    ));
                }
                if !near && (inputs, hidden) == (3, 6) {
                    kernels.push((
                        "fixed 3-6",
                        score_fixed::<3, 6, false, Portable>(&d, &net, f32::NEG_INFINITY, &mut []),
                    ));
                }
                // Every kernel sums in the general kernel's order: the same bits.
                let generic = kernels[1].1;
                for &(name, got) in &kernels {
                    assert_eq!(
                        got.to_bits(),
                        generic.to_bits(),
                        "{name}, {inputs}-{hidden}"
                    );
                }
                for (name, got) in kernels {
                    assert!(
                        (f64::from(got) - plain).abs() <= slack + 1e-3,
                        "{name} kernel, {inputs}-{hidden} (near {near}): {got} vs plain {plain} (slack {slack})"
                    );
                }
                assert!((d.fitness(&net) * d.total - plain).abs() <= slack + 1e-3);
            }
        }
    }

    #[test]
    fn negatives_reward_a_different_action() {
        let d = Dataset::new(&[ex(0.9, 0.1, Action::Right, false)], 2);
        // Always-left network: outputs (1,0,0)·(L+R).
        let left = Ffnn {
            inputs: 2,
            hidden: 1,
            weights: vec![1.0, 1.0, 1.0, 0.0, 0.0],
            transfer: vec![Transfer::Linear],
        };
        assert_eq!(d.fitness(&left), 1.0);
        let right = Ffnn {
            weights: vec![1.0, 1.0, 0.0, 0.0, 1.0],
            ..left
        };
        assert_eq!(d.fitness(&right), 0.0);
    }

    #[test]
    fn elitism_never_lets_the_best_fall_and_seed_repeats() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let examples: Vec<Example> = (0..300)
            .map(|_| {
                let (l, r) = (rng.gen_range(0.0..1.0f32), rng.gen_range(0.0..1.0f32));
                let a = if l > r + 0.05 {
                    Action::Left
                } else if r > l + 0.05 {
                    Action::Right
                } else {
                    Action::Straight
                };
                ex(l, r, a, true)
            })
            .collect();
        let d = Dataset::new(&examples, 2);
        let cfg = GaConfig {
            generations: 60,
            ..GaConfig::default()
        };
        let a = evolve(&d, 6, &cfg, 11, None, |_| {});
        assert!(
            a.history.windows(2).all(|w| w[1] >= w[0]),
            "{:?}",
            a.history
        );
        let b = evolve(&d, 6, &cfg, 11, None, |_| {});
        assert_eq!(a.best, b.best);
        let threaded = evolve(
            &d,
            6,
            &GaConfig {
                threads: 3,
                ..cfg.clone()
            },
            11,
            None,
            |_| {},
        );
        assert_eq!(a.best, threaded.best, "threads do not change the result");
        let other = evolve(&d, 6, &cfg, 12, None, |_| {});
        assert_ne!(a.best, other.best);
    }

    #[test]
    fn a_seed_network_is_kept_when_it_is_best() {
        let examples = vec![
            ex(0.9, 0.1, Action::Left, true),
            ex(0.1, 0.9, Action::Right, true),
        ];
        let d = Dataset::new(&examples, 2);
        let perfect = Ffnn {
            inputs: 2,
            hidden: 1,
            weights: vec![1.0, -1.0, 1.0, 0.0, -1.0],
            transfer: vec![Transfer::Linear],
        };
        let out = evolve(
            &d,
            1,
            &GaConfig {
                generations: 5,
                ..GaConfig::default()
            },
            1,
            Some(&perfect),
            |_| {},
        );
        assert_eq!(out.fitness, 1.0);
        assert_eq!(out.generations, 1, "stops at the target fitness");
    }

    #[test]
    fn a_quantum_is_found_only_when_every_sum_is_exact() {
        let total = |w: &[f32]| w.iter().map(|&x| f64::from(x)).sum::<f64>();
        let whole = [1.0f32, 3.0, 0.0, 2.0];
        assert_eq!(exact_quantum(&whole, total(&whole)), Some(1.0));
        let halves = [1.0f32, 0.5, 1.5];
        assert_eq!(exact_quantum(&halves, total(&halves)), Some(0.5));
        // Class-balanced weights are thirds: no power of two divides them.
        let thirds = [1.0f32 / 3.0, 2.0 / 3.0];
        assert_eq!(exact_quantum(&thirds, total(&thirds)), None);
        assert_eq!(exact_quantum(&[-1.0, 1.0], 0.0), None, "negative weight");
        // 2²³ whole units: twice that is the last total f32 holds to the unit.
        assert_eq!(exact_quantum(&[1.0], f64::from(1u32 << 23)), Some(1.0));
        assert_eq!(exact_quantum(&[1.0], f64::from(1u32 << 23) + 1.0), None);
    }

    /// Examples with the paper rules' weights (1 and ½), positives and negatives, inputs
    /// spread so that random networks disagree on many of them.
    fn exact_examples(rng: &mut ChaCha8Rng, n: usize, inputs: usize) -> Vec<Example> {
        (0..n)
            .map(|i| Example {
                inputs: (0..inputs).map(|_| rng.gen_range(0.0..1.0)).collect(),
                action: Action::from_index(rng.gen_range(0..3)),
                positive: i % 7 != 0,
                weight: if i % 3 == 0 { 0.5 } else { 1.0 },
                tick: 0,
            })
            .collect()
    }

    #[test]
    fn a_set_in_any_order_scores_the_same_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        for &(inputs, hidden) in &[(2, 6), (8, 8), (5, 4)] {
            let d = Dataset::new(&exact_examples(&mut rng, 403, inputs), inputs);
            assert_eq!(d.quantum, Some(0.5));
            let mut order: Vec<u32> = (0..d.n as u32).collect();
            for k in (1..order.len()).rev() {
                order.swap(k, rng.gen_range(0..=k));
            }
            let mut shuffled = d.clone();
            shuffled.reorder_from(&d, &order);
            for _ in 0..20 {
                let net = random_net(&mut rng, inputs, hidden);
                assert_eq!(d.fitness(&net).to_bits(), shuffled.fitness(&net).to_bits());
                let mut share = vec![0.0f32; d.target.len()];
                score_rec(&d, &net, f32::NEG_INFINITY, &mut share);
                let summed: f64 = share.iter().map(|&s| f64::from(s)).sum();
                assert_eq!(
                    summed / d.total,
                    d.fitness(&net),
                    "shares add up to the score"
                );
                // A bound at the exact score lets it through; one a quantum over prunes it.
                let f = d.fitness(&net);
                assert_eq!(
                    shuffled.fitness_above(&net, f - 1e-12).to_bits(),
                    f.to_bits()
                );
                assert!(shuffled.fitness_above(&net, f) <= f);
            }
        }
    }

    /// Hardest examples first breeds the very same networks, generation by generation, as
    /// scoring every child in the set's own order with the inexact bound: on a set whose
    /// sums are exact (ties cut too) and on one with class-balanced, inexact weights.
    #[test]
    fn ordering_the_hardest_first_changes_no_generation() {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        for &(inputs, hidden) in &[(2, 6), (8, 8)] {
            let examples = exact_examples(&mut rng, 500, inputs);
            let balanced: Vec<Example> = examples
                .iter()
                .map(|e| Example {
                    weight: [1.0 / 3.0, 0.7, 1.9][e.action.index()],
                    ..e.clone()
                })
                .collect();
            for (examples, exact) in [(&examples, true), (&balanced, false)] {
                let d = Dataset::new(examples, inputs);
                assert_eq!(d.quantum.is_some(), exact);
                let mut plain = d.clone();
                plain.quantum = None;
                let cfg = GaConfig {
                    population: 40,
                    generations: 3 * REORDER_EVERY + 1,
                    target_fitness: 2.0,
                    ..GaConfig::default()
                };
                let (mut fa, mut fb) = (Vec::new(), Vec::new());
                let a = evolve(&d, hidden, &cfg, 5, None, |p| fa.push(p.elite_mean));
                let b = evolve_in(
                    &plain,
                    hidden,
                    &cfg,
                    5,
                    None,
                    |p| fb.push(p.elite_mean),
                    false,
                );
                assert_eq!(a.best, b.best);
                assert_eq!(a.history, b.history);
                assert_eq!(fa, fb, "the same elite every generation");
                assert!(
                    a.history.last() > a.history.first(),
                    "it learned: {:?}",
                    a.history
                );
            }
        }
    }
}
