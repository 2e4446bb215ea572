//! World synthesis of 48 kHz stereo: a moving leader heard by a moving follower, with noise,
//! in the open (the phasor path) and in the rooms (image sources and the diffuse tail), and
//! one follower's world in a convoy of three in the hall (the leader's code and every
//! follower's speaker). Throughput in frames per second; each room case also prints its
//! real-time factor.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use earshot_base::Pose2;
use earshot_sim::{AcousticConfig, Acoustics, RoomConfig, Signal, WorldSource};

/// One second in 100 ms spans (a control tick's), both robots moving.
fn second(a: &mut Acoustics, out: &mut Vec<f32>, block: usize) {
    let frames = 48_000usize;
    out.clear();
    for k in 0..frames / block {
        let t0 = k as f64 * block as f64 / 48_000.0;
        let t1 = t0 + block as f64 / 48_000.0;
        let pose = |t: f64, dx: f64| Pose2 {
            x_m: 4.0 + dx + 0.3 * t,
            y_m: 3.0 + 0.2 * (0.5 * t).sin(),
            yaw_rad: 0.1 * (0.5 * t).cos(),
        };
        a.synthesize(
            pose(t0, 1.5),
            pose(t1, 1.5),
            pose(t0, 0.0),
            pose(t1, 0.0),
            block,
            out,
        );
    }
}

/// One second of one follower's world in a convoy of `robots` in 100 ms spans, the line
/// 1.5 m apart driving along x behind the leader: what `course --convoy 3` synthesizes per
/// follower.
fn convoy_second(a: &mut Acoustics, out: &mut Vec<f32>, robots: usize, t_s: &mut f64) {
    let block = 4800usize;
    out.clear();
    let pose = |t: f64, back: f64| Pose2 {
        x_m: 10.0 - back + 0.3 * (t % 20.0),
        y_m: 8.0 + 0.2 * (0.5 * t).sin(),
        yaw_rad: 0.1 * (0.5 * t).cos(),
    };
    let mut line = Vec::with_capacity(robots);
    for _ in 0..10 {
        let (t0, t1) = (*t_s, *t_s + 0.1);
        line.clear();
        line.extend((1..=robots).map(|k| (pose(t0, 1.5 * k as f64), pose(t1, 1.5 * k as f64))));
        a.synthesize_among(
            pose(t0, 0.0),
            pose(t1, 0.0),
            line[0].0,
            line[0].1,
            &line,
            block,
            out,
        );
        *t_s = t1;
    }
}

fn world(c: &mut Criterion) {
    let cfg = AcousticConfig::default();
    let mut a = Acoustics::new(cfg);
    let frames = 48_000usize;
    let block = 480;
    let mut out = Vec::with_capacity(2 * frames);
    let mut g = c.benchmark_group("world");
    g.throughput(Throughput::Elements(frames as u64));
    for room in ["lab", "hall"] {
        for signal in ["tone", "beacon"] {
            let mut a = Acoustics::new(AcousticConfig {
                room: RoomConfig::preset(room).unwrap(),
                signal: Signal::named(signal, 2000.0).unwrap(),
                ..AcousticConfig::default()
            });
            let name = format!("synthesize 48k stereo in the {room}, {signal}, 100 ms spans, 1 s");
            g.bench_function(&name, |b| b.iter(|| second(&mut a, &mut out, 4800)));
            let t = std::time::Instant::now();
            for _ in 0..5 {
                second(&mut a, &mut out, 4800);
            }
            println!(
                "real-time factor, {room} {signal}: {:.0}x",
                5.0 / t.elapsed().as_secs_f64()
            );
        }
    }
    {
        let robots = 3;
        let mut cfg = AcousticConfig {
            room: RoomConfig::preset("hall").unwrap(),
            signal: Signal::Code { code: 1 },
            ..AcousticConfig::default()
        };
        cfg.sources.extend((0..robots).map(|j| WorldSource {
            signal: Signal::Code { code: 2 + j as u16 },
            level_db: cfg.source_level_db,
            path_m: Vec::new(),
            speed_m_s: 0.0,
            seed: 0,
            carried_by: Some(j),
        }));
        let mut a = Acoustics::new(cfg);
        let mut t_s = 0.0;
        g.bench_function(
            "synthesize 48k stereo in the hall, the first of a convoy of 3, 100 ms spans, 1 s",
            |b| b.iter(|| convoy_second(&mut a, &mut out, robots, &mut t_s)),
        );
        let t = std::time::Instant::now();
        for _ in 0..5 {
            convoy_second(&mut a, &mut out, robots, &mut t_s);
        }
        println!(
            "real-time factor, hall convoy of {robots} (one follower's world): {:.0}x",
            5.0 / t.elapsed().as_secs_f64()
        );
    }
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
