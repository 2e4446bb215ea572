//! The whole hearing path for 48 kHz stereo, 2048-point window, hop 1024: the capture ring,
//! window, both FFTs, band sums and smoothing. Throughput is in frames (stereo samples) per
//! second: divide by 48 000 for the real-time factor.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use earshot_ears::{BandConfig, BandMeter};

fn band(c: &mut Criterion) {
    let rate = 48_000u32;
    let secs = 1.0;
    let frames = (f64::from(rate) * secs) as usize;
    // A 2 kHz tone with a little noise-like variation, as i16 from a device callback.
    let device: Vec<i16> = (0..frames * 2)
        .map(|i| {
            let t = (i / 2) as f64 / f64::from(rate);
            ((std::f64::consts::TAU * 2000.0 * t).sin() * 8000.0 + ((i * 7919) % 97) as f64) as i16
        })
        .collect();
    let mut cfg = BandConfig::around(rate, 2000.0);
    cfg.smoothing_tau_s = Some(0.1);
    let mut meter = BandMeter::new(cfg).unwrap();
    let (mut producer, mut consumer) = rtrb::RingBuffer::<f32>::new(1 << 16);
    let mut block = vec![0.0f32; 2 * 480];
    let mut out = Vec::with_capacity(64);
    let mut g = c.benchmark_group("hearing");
    g.throughput(Throughput::Elements(frames as u64));
    g.bench_function("ring+band 48k stereo, 2048/1024, 1 s", |b| {
        b.iter(|| {
            out.clear();
            // The callback's side: 10 ms blocks converted to f32 into the ring...
            for chunk in device.chunks(2 * 480) {
                for (dst, &s) in block.iter_mut().zip(chunk) {
                    *dst = f32::from(s) / 32768.0;
                }
                let _ = producer.push_partial_slice(&block[..chunk.len()]);
                // ...and the reader's: take them out and through the meter.
                let n = consumer.slots();
                let mut buf = [0.0f32; 2 * 480];
                let (got, _) = consumer.pop_partial_slice(&mut buf[..n.min(2 * 480)]);
                let got = got.len();
                meter.process(&buf[..got], &mut out);
            }
            std::hint::black_box(&out);
        })
    });
    g.finish();
}

/// The hearing front end a second at a time, in 100 ms ticks: the levels and sub-band
/// balance alone, and with the leader's code's matched filter (two period-long forward FFTs
/// and two inverse per tick). Throughput in frames: divide by 48 000 for the real-time
/// factor; the two side by side give the matched filter's own cost.
fn hearing(c: &mut Criterion) {
    use earshot_ears::{Hearing, EAR_SPACING_M};
    let code = earshot_ears::code::code_period(3);
    let pcm: Vec<f32> = (0..48_000)
        .flat_map(|i| {
            let v = code[i % code.len()] as f32 * 0.1;
            [v, 0.7 * v]
        })
        .collect();
    let band = BandConfig {
        band_low_hz: 1000.0,
        band_high_hz: 4000.0,
        ..BandConfig::around(48_000, 2500.0)
    };
    let mut g = c.benchmark_group("hearing front end");
    g.throughput(Throughput::Elements(48_000));
    for (name, listen) in [("levels", None), ("levels+code", Some(3u16))] {
        let mut h = Hearing::new(band.clone(), EAR_SPACING_M).unwrap();
        h.listen_for_code(listen).unwrap();
        g.bench_function(format!("{name}, 1 s in 100 ms ticks"), |b| {
            b.iter(|| {
                for tick in pcm.chunks(2 * 4800) {
                    std::hint::black_box(h.tick(tick));
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, band, hearing);
criterion_main!(benches);
