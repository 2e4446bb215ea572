//! The feed-forward network of §8.4: one hidden layer, no biases, weights in [−1, 1],
//! q = inputs·hidden + hidden·outputs weights, a transfer function per hidden node chosen
//! by the GA (0 discrete, 1 linear, 2 sigmoid), argmax over the three outputs.

use serde::{Deserialize, Serialize};

use crate::core::action::Action;

/// Outputs of every network: one per action.
pub const OUTPUTS: usize = 3;

/// A hidden node's transfer function (t_j of §8.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transfer {
    /// t = 0: a threshold unit, 1 for a non-negative input, else 0.
    Discrete,
    /// t = 1: the identity.
    Linear,
    /// t = 2: the logistic sigmoid 1/(1 + e^−x).
    Sigmoid,
}

impl Transfer {
    /// The paper's code for it.
    pub fn code(self) -> u8 {
        match self {
            Transfer::Discrete => 0,
            Transfer::Linear => 1,
            Transfer::Sigmoid => 2,
        }
    }

    /// From the paper's code (anything above 2 reads as sigmoid).
    pub fn from_code(c: u8) -> Self {
        match c {
            0 => Transfer::Discrete,
            1 => Transfer::Linear,
            _ => Transfer::Sigmoid,
        }
    }

    /// Applies it; `near` picks [`sigmoid_near`] for sigmoid nodes (see [`Ffnn::near`]).
    #[inline(always)]
    pub fn apply(self, x: f32, near: bool) -> f32 {
        match self {
            Transfer::Discrete => {
                if x >= 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Transfer::Linear => x,
            Transfer::Sigmoid if near => sigmoid_near(x),
            Transfer::Sigmoid => sigmoid(x),
        }
    }
}

/// 2^x for |x| ≤ 126, to a few parts in 1e6: split into integer and fraction, a degree-6
/// polynomial for the fraction (Horner with fused multiply-adds), the integer into the
/// exponent bits. Branch-free, so it vectorizes across examples.
#[inline(always)]
pub fn exp2(x: f32) -> f32 {
    let x = x.clamp(-126.0, 126.0);
    let n = x.floor();
    let f = x - n;
    // Taylor coefficients of 2^f = e^(f ln 2) on [0, 1).
    let p = f
        .mul_add(0.000_154_035_3, 0.001_333_355)
        .mul_add(f, 0.009_618_129)
        .mul_add(f, 0.055_504_11)
        .mul_add(f, 0.240_226_5)
        .mul_add(f, std::f32::consts::LN_2)
        .mul_add(f, 1.0);
    // 2^n from the bits: adding 1.5·2^23 leaves the integer n + 127 in the low mantissa
    // bits, so no float-to-int conversion (which does not vectorize) is needed.
    let biased = (n + (127.0 + 12_582_912.0))
        .to_bits()
        .wrapping_sub(0x4B40_0000);
    p * f32::from_bits(biased << 23)
}

/// 1/y for y ≥ 1 without a division (a vector division is the slowest instruction on the
/// GA's hot path): an initial guess from the bits of y, then three Newton steps
/// r ← r(2 − y·r), each squaring the relative error (12 % → 1.4 % → 2e-4 → 4e-8).
#[inline(always)]
pub fn recip(y: f32) -> f32 {
    let mut r = f32::from_bits(0x7EF3_11C7u32.wrapping_sub(y.to_bits()));
    for _ in 0..3 {
        r *= (-y).mul_add(r, 2.0);
    }
    r
}

/// Where [`sigmoid_near`] is accurate: |x| ≤ this. A network with at most this many inputs
/// never leaves it (inputs in [0, 1], weights in [−1, 1]), so reactive networks use it.
pub const SIGMOID_NEAR: f32 = 2.0;

/// The logistic sigmoid for |x| ≤ [`SIGMOID_NEAR`]: 1/2 + x·P(x²), P the least-squares
/// degree-11 odd fit on Chebyshev points, within 1.3e-7 of the exact value; nine vector
/// operations (with the clamp that keeps it bounded outside), against some thirty through
/// [`exp2`] and [`recip`].
#[inline(always)]
pub fn sigmoid_near(x: f32) -> f32 {
    let x = x.clamp(-SIGMOID_NEAR, SIGMOID_NEAR);
    let x2 = x * x;
    let p = x2
        .mul_add(-6.882_376e-7, 1.568_16e-5)
        .mul_add(x2, -1.988_931_3e-4)
        .mul_add(x2, 2.070_479e-3)
        .mul_add(x2, -2.082_722_8e-2)
        .mul_add(x2, 0.249_999_16);
    p.mul_add(x, 0.5)
}

/// The logistic sigmoid 1/(1 + e^−x) over the whole line: 1/(1 + 2^(−x·log2 e)) through
/// [`exp2`] and [`recip`], within 5e-6 of the exact value, branch-free so it vectorizes
/// across examples.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    recip(1.0 + exp2(-x * std::f32::consts::LOG2_E))
}

/// A network: weights input→hidden (row per hidden node), then hidden→output (row per
/// output), and a transfer function per hidden node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ffnn {
    /// Inputs.
    pub inputs: usize,
    /// Hidden nodes.
    pub hidden: usize,
    /// The q weights, each in [−1, 1]: `w[h·inputs + i]`, then `w[H·I + k·hidden + h]`.
    pub weights: Vec<f32>,
    /// One per hidden node.
    pub transfer: Vec<Transfer>,
}

impl Ffnn {
    /// q = inputs·hidden + hidden·outputs (§8.4).
    pub fn weight_count(inputs: usize, hidden: usize) -> usize {
        inputs * hidden + hidden * OUTPUTS
    }

    /// A network with all weights zero and linear nodes.
    pub fn zeros(inputs: usize, hidden: usize) -> Self {
        Self {
            inputs,
            hidden,
            weights: vec![0.0; Self::weight_count(inputs, hidden)],
            transfer: vec![Transfer::Linear; hidden],
        }
    }

    /// Checks the shape and the weight range (for networks read from files).
    pub fn validate(&self) -> Result<(), String> {
        if self.inputs == 0 || self.hidden == 0 {
            return Err("a network needs at least one input and one hidden node".into());
        }
        if self.weights.len() != Self::weight_count(self.inputs, self.hidden) {
            return Err(format!(
                "{} weights for a {}-{}-3 network, which has {}",
                self.weights.len(),
                self.inputs,
                self.hidden,
                Self::weight_count(self.inputs, self.hidden)
            ));
        }
        if self.transfer.len() != self.hidden {
            return Err(format!(
                "{} transfer functions for {} hidden nodes",
                self.transfer.len(),
                self.hidden
            ));
        }
        if let Some(w) = self
            .weights
            .iter()
            .find(|w| !(w.is_finite() && (-1.0..=1.0).contains(*w)))
        {
            return Err(format!("weight {w} outside [-1, 1]"));
        }
        Ok(())
    }

    /// Whether its sigmoid nodes use [`sigmoid_near`]: with inputs in [0, 1] and weights in
    /// [−1, 1] no pre-activation exceeds the input count, so up to [`SIGMOID_NEAR`] inputs the
    /// cheap polynomial is as accurate as the general form. The GA scores a network with the
    /// same choice, so it decides exactly as it was scored.
    pub fn near(&self) -> bool {
        self.inputs as f32 <= SIGMOID_NEAR
    }

    /// The three outputs for `x` (length `inputs`).
    pub fn outputs(&self, x: &[f32]) -> [f32; OUTPUTS] {
        let (ih, ho) = self.weights.split_at(self.inputs * self.hidden);
        let mut out = [0.0; OUTPUTS];
        for h in 0..self.hidden {
            let row = &ih[h * self.inputs..(h + 1) * self.inputs];
            let a: f32 = row.iter().zip(x).map(|(w, v)| w * v).sum();
            let a = self.transfer[h].apply(a, self.near());
            for (k, o) in out.iter_mut().enumerate() {
                *o += ho[k * self.hidden + h] * a;
            }
        }
        out
    }

    /// The action: argmax of the outputs (ties go to the lower index: left, straight).
    pub fn decide(&self, x: &[f32]) -> Action {
        Action::from_index(argmax(&self.outputs(x)))
    }
}

/// Index of the largest of three (first on ties).
#[inline(always)]
pub fn argmax(o: &[f32; OUTPUTS]) -> usize {
    let mut best = 0;
    if o[1] > o[best] {
        best = 1;
    }
    if o[2] > o[best] {
        best = 2;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_sigmoid_is_accurate() {
        let mut worst = 0f64;
        for i in -2000..=2000 {
            let x = i as f32 / 100.0;
            let exact = 1.0 / (1.0 + (-f64::from(x)).exp());
            worst = worst.max((f64::from(sigmoid(x)) - exact).abs());
        }
        assert!(worst < 5e-6, "{worst}");
        let mut near = 0f64;
        for i in -20_000..=20_000 {
            let x = i as f32 * SIGMOID_NEAR / 20_000.0;
            let exact = 1.0 / (1.0 + (-f64::from(x)).exp());
            near = near.max((f64::from(sigmoid_near(x)) - exact).abs());
        }
        assert!(near < 3e-7, "{near}");
        assert!((exp2(3.0) - 8.0).abs() < 1e-5 && (exp2(-1.5) - 0.353_553_4).abs() < 1e-6);
    }

    #[test]
    fn weight_count_is_the_papers_q() {
        assert_eq!(Ffnn::weight_count(2, 6), 2 * 6 + 6 * 3);
        assert_eq!(Ffnn::weight_count(8, 8), 8 * 8 + 8 * 3);
    }

    #[test]
    fn forward_pass_by_hand() {
        // 2-1-3: hidden = linear(0.5·L − 0.5·R); outputs (+1, 0, −1)·hidden.
        let net = Ffnn {
            inputs: 2,
            hidden: 1,
            weights: vec![0.5, -0.5, 1.0, 0.0, -1.0],
            transfer: vec![Transfer::Linear],
        };
        assert_eq!(net.outputs(&[0.8, 0.2]), [0.3, 0.0, -0.3]);
        assert_eq!(net.decide(&[0.8, 0.2]), Action::Left);
        assert_eq!(net.decide(&[0.2, 0.8]), Action::Right);
        let mut bad = net.clone();
        bad.weights[0] = 1.5;
        assert!(bad.validate().unwrap_err().contains("1.5"));
    }
}
