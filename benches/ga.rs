//! The Elite GA at the sizes: 200 generations × population 100 × 1,000 examples,
//! reactive 2-6-3 and memory-based 8-8-3, one core.

use criterion::{criterion_group, criterion_main, Criterion};
use earshot::control::Action;
use earshot::learn::ga::{evolve, Dataset, GaConfig};
use earshot::learn::trainset::Example;
use rand::{Rng, SeedableRng};

fn examples(inputs: usize, n: usize) -> Vec<Example> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| {
            let x: Vec<f32> = (0..inputs).map(|_| rng.gen_range(0.0..1.0)).collect();
            let (l, r) = (x[inputs - 2], x[inputs - 1]);
            let action = if l > r + 0.03 {
                Action::Left
            } else if r > l + 0.03 {
                Action::Right
            } else {
                Action::Straight
            };
            Example {
                inputs: x,
                action,
                positive: rng.gen_bool(0.8),
                weight: 1.0,
                tick: 0,
            }
        })
        .collect()
}

fn ga(c: &mut Criterion) {
    // Run all 200 generations: no early stop.
    let cfg = GaConfig {
        target_fitness: 2.0,
        ..GaConfig::default()
    };
    let mut g = c.benchmark_group("elite-ga");
    g.sample_size(10);
    for (name, inputs, hidden) in [("reactive 2-6-3", 2, 6), ("memory 8-8-3", 8, 8)] {
        let data = Dataset::new(&examples(inputs, 1000), inputs);
        g.bench_function(format!("{name}, 200 gen x 100 x 1000"), |b| {
            b.iter(|| evolve(&data, hidden, &cfg, 7, None, |_| {}))
        });
    }
    g.finish();
}

criterion_group!(benches, ga);
criterion_main!(benches);
