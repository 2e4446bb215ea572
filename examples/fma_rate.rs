//! The core's fused multiply-add rate in f32, the machine's limit for the GA's kernels:
//! twelve independent accumulator chains of eight lanes (one AVX2 register each when built
//! with `target-cpu=native`, as `scripts/ga-ratio` builds it), enough to cover the FMA
//! unit's latency, for about a second; prints one JSON line with the best of five rounds.
//!
//! Usage: `fma_rate`

use std::hint::black_box;

const CHAINS: usize = 12;
const LANES: usize = 8;

/// `steps` rounds of `acc = acc·m + a` on every lane of every chain; returns the sum (so
/// the work is not optimized away). One flat array, walked in order: with chains of
/// arrays LLVM's znver5 model turned the loop into gathers and scatters through memory
/// (1.7·10⁹ per second where the core does 10¹¹).
#[inline(never)]
fn run(steps: u64, m: f32, a: f32) -> f32 {
    let mut acc = [0.0f32; CHAINS * LANES];
    for (i, v) in acc.iter_mut().enumerate() {
        *v = i as f32 * 1e-3;
    }
    for _ in 0..steps {
        for v in acc.iter_mut() {
            *v = v.mul_add(m, a);
        }
    }
    acc.iter().sum()
}

fn main() {
    let steps = 20_000_000u64;
    let mut best = f64::INFINITY;
    let mut sink = 0.0;
    for _ in 0..5 {
        let t = std::time::Instant::now();
        sink += run(steps, black_box(0.999_999), black_box(1e-7));
        best = best.min(t.elapsed().as_secs_f64());
    }
    let fmas = (steps as usize * CHAINS * LANES) as f64;
    println!(
        "{{\"fma_per_s\":{:.4e},\"gflops\":{:.1},\"check\":{sink:.3}}}",
        fmas / best,
        2.0 * fmas / best / 1e9
    );
}
