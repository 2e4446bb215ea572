//! World synthesis of 48 kHz stereo: a moving leader heard by a moving follower, with noise.
//! Throughput in frames per second: divide by 48 000 for the real-time factor.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use earshot_base::Pose2;
use earshot_sim::{AcousticConfig, Acoustics};

fn world(c: &mut Criterion) {
    let cfg = AcousticConfig::default();
    let mut a = Acoustics::new(cfg);
    let frames = 48_000usize;
    let block = 480;
    let mut out = Vec::with_capacity(2 * frames);
    let mut g = c.benchmark_group("world");
    g.throughput(Throughput::Elements(frames as u64));
    g.bench_function("synthesize 48k stereo, 10 ms spans, 1 s", |b| {
        b.iter(|| {
            out.clear();
            for k in 0..frames / block {
                let t0 = k as f64 * 0.01;
                let pose = |t: f64, dx: f64| Pose2 {
                    x_m: dx + 0.3 * t,
                    y_m: 0.2 * (0.5 * t).sin(),
                    yaw_rad: 0.1 * (0.5 * t).cos(),
                };
                a.synthesize(
                    pose(t0, 1.5),
                    pose(t0 + 0.01, 1.5),
                    pose(t0, 0.0),
                    pose(t0 + 0.01, 0.0),
                    block,
                    &mut out,
                );
            }
            std::hint::black_box(&out);
        })
    });
    g.finish();
}

criterion_group!(benches, world);
criterion_main!(benches);
