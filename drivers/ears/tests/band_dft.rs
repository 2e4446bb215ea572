//! The band meter against a naive DFT computed here, in f64, straight from the documented
//! definition (periodic Hann window, one-sided spectrum, bins weighted by their overlap
//! with the band, DC and Nyquist at half weight, mean-square scale): random signals, random
//! bands, both ears, overlapping hops.

use earshot_ears::{BandConfig, BandMeter};
use rand::{Rng, SeedableRng};

/// The band power of the last `n` samples of `x` by the definition, O(n²).
fn naive_band_power(x: &[f64], rate: f64, band: (f64, f64)) -> f64 {
    let n = x.len();
    let w: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos())
        .collect();
    let sum_w2: f64 = w.iter().map(|v| v * v).sum();
    let df = rate / n as f64;
    let mut p = 0.0;
    for k in 0..=n / 2 {
        let lo = (k as f64 - 0.5).max(0.0) * df;
        let hi = ((k as f64 + 0.5) * df).min(rate / 2.0);
        let overlap = (hi.min(band.1) - lo.max(band.0)).max(0.0);
        if overlap <= 0.0 {
            continue;
        }
        let edge = if k == 0 || k == n / 2 { 0.5 } else { 1.0 };
        let (mut re, mut im) = (0.0, 0.0);
        for (i, (&xi, &wi)) in x.iter().zip(&w).enumerate() {
            let a = -std::f64::consts::TAU * (k * i) as f64 / n as f64;
            re += xi * wi * a.cos();
            im += xi * wi * a.sin();
        }
        p += (re * re + im * im) * overlap / (hi - lo) * edge;
    }
    p * 2.0 / (n as f64 * sum_w2)
}

#[test]
fn band_power_equals_a_naive_dft_on_random_signals() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let rate = 8000u32;
    for case in 0..12 {
        let n = [64usize, 128, 256][case % 3];
        let hop = [n, n / 2, n / 4][(case / 3) % 3];
        let lo = rng.gen_range(0.0..3000.0);
        let band = (lo, lo + rng.gen_range(50.0..1000.0f64).min(4000.0 - lo));
        let mut meter = BandMeter::new(BandConfig {
            sample_rate_hz: rate,
            fft_size: n,
            hop,
            band_low_hz: band.0,
            band_high_hz: band.1,
            smoothing_tau_s: None,
        })
        .unwrap();
        // Noise plus a random tone per ear, at different levels.
        let len = 3 * n + hop;
        let tone =
            |f: f64, a: f64, i: usize| a * (std::f64::consts::TAU * f * i as f64 / 8000.0).sin();
        let (fl, fr) = (rng.gen_range(50.0..3900.0), rng.gen_range(50.0..3900.0));
        let left: Vec<f64> = (0..len)
            .map(|i| tone(fl, 0.5, i) + rng.gen_range(-0.2..0.2))
            .collect();
        let right: Vec<f64> = (0..len)
            .map(|i| tone(fr, 0.05, i) + rng.gen_range(-0.02..0.02))
            .collect();
        let interleaved: Vec<f32> = left
            .iter()
            .zip(&right)
            .flat_map(|(l, r)| [*l as f32, *r as f32])
            .collect();
        let mut frames = Vec::new();
        meter.process(&interleaved, &mut frames);
        assert_eq!(
            frames.len(),
            1 + (len - n) / hop,
            "case {case}: one frame a hop"
        );
        // Every frame covers the n samples up to its end.
        for (j, f) in frames.iter().enumerate() {
            let end = n + j * hop;
            let want_l = naive_band_power(
                &left[end - n..end]
                    .iter()
                    .map(|v| f64::from(*v as f32))
                    .collect::<Vec<_>>(),
                f64::from(rate),
                band,
            );
            let want_r = naive_band_power(
                &right[end - n..end]
                    .iter()
                    .map(|v| f64::from(*v as f32))
                    .collect::<Vec<_>>(),
                f64::from(rate),
                band,
            );
            for (got, want, ear) in [(f.left, want_l, "left"), (f.right, want_r, "right")] {
                let err = (got - want).abs() / want.max(1e-12);
                assert!(
                    err < 2e-4,
                    "case {case} (n {n}, hop {hop}, band {band:?}) frame {j} {ear}: meter {got:e}, DFT {want:e}"
                );
            }
        }
    }
}

/// Closed form: a sine of amplitude A on a bin centre reads A²/2.
#[test]
fn a_sine_reads_half_its_amplitude_squared() {
    let (n, rate) = (1024usize, 48_000u32);
    let f = 40.0 * f64::from(rate) / n as f64; // bin 40
    let mut meter = BandMeter::new(BandConfig {
        sample_rate_hz: rate,
        fft_size: n,
        hop: n,
        band_low_hz: f - 200.0,
        band_high_hz: f + 200.0,
        smoothing_tau_s: None,
    })
    .unwrap();
    let a = 0.3;
    let x: Vec<f32> = (0..n)
        .flat_map(|i| {
            let s = (a * (std::f64::consts::TAU * f * i as f64 / f64::from(rate)).sin()) as f32;
            [s, s]
        })
        .collect();
    let mut frames = Vec::new();
    meter.process(&x, &mut frames);
    let got = frames[0].left;
    assert!((got - a * a / 2.0).abs() / (a * a / 2.0) < 1e-3, "{got}");
}
