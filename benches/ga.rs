//! The Elite GA at the sizes: 200 generations × population 100 × 1,000 examples,
//! reactive 2-6-3 and memory-based 8-8-3, one core.

use criterion::{criterion_group, Criterion};
use earshot::core::action::Action;
use earshot::core::learn::ffnn::{argmax, Ffnn, Transfer};
use earshot::core::learn::ga::{evolve, Dataset, GaConfig};
use earshot::core::learn::trainset::Example;
use rand::{Rng, SeedableRng};

/// A learnable set like a follower's: ear pairs near balance at follower levels (earlier
/// ticks for the memory-based inputs drift toward the current one), labelled by a
/// dead-zone rule; one example in five is a negative naming a wrong action.
fn examples(inputs: usize, n: usize) -> Vec<Example> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| {
            let i: f32 = rng.gen_range(0.2..0.8);
            let d: f32 = rng.gen_range(-0.12..0.12);
            let mut x = Vec::with_capacity(inputs);
            for k in 0..inputs / 2 {
                let back = (inputs / 2 - 1 - k) as f32 * 0.01;
                x.push((i + d / 2.0 - back).clamp(0.0, 1.0));
                x.push((i - d / 2.0 - back).clamp(0.0, 1.0));
            }
            let action = if d > 0.03 {
                Action::Left
            } else if d < -0.03 {
                Action::Right
            } else {
                Action::Straight
            };
            let positive = rng.gen_bool(0.8);
            let action = if positive {
                action
            } else {
                Action::from_index((action.index() + 1) % 3)
            };
            Example {
                inputs: x,
                action,
                positive,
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
        // Each iteration takes the next of eight seeds: a run's cost depends on where its
        // population wanders (sigmoid nodes, pruning), so one seed alone would flatter or
        // wrong the kernel.
        let mut seed = 0u64;
        g.bench_function(format!("{name}, 200 gen x 100 x 1000"), |b| {
            b.iter(|| {
                seed = seed % 8 + 1;
                evolve(&data, hidden, &cfg, seed, None, |_| {})
            })
        });
    }
    g.finish();
}

/// A population's evaluation, as the GA does it every generation: the tuned kernel
/// ([`Dataset::fitness`]) beside a plain per-example forward pass ([`Ffnn::outputs`] and
/// argmax for each example in turn), on the same 100 networks and 1,000 examples.
fn plain_score(examples: &[Example], net: &Ffnn) -> f64 {
    let mut s = 0.0;
    for e in examples {
        let hit = argmax(&net.outputs(&e.inputs)) == e.action.index();
        if hit == e.positive {
            s += e.weight;
        }
    }
    s
}

fn population(inputs: usize, hidden: usize) -> Vec<Ffnn> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    (0..100)
        .map(|_| Ffnn {
            inputs,
            hidden,
            weights: (0..Ffnn::weight_count(inputs, hidden))
                .map(|_| rng.gen_range(-1.0f32..=1.0))
                .collect(),
            transfer: (0..hidden)
                .map(|_| Transfer::from_code(rng.gen_range(0..3)))
                .collect(),
        })
        .collect()
}

fn kernels(c: &mut Criterion) {
    let mut g = c.benchmark_group("kernel");
    for (name, inputs, hidden) in [("reactive 2-6-3", 2, 6), ("memory 8-8-3", 8, 8)] {
        let ex = examples(inputs, 1000);
        let data = Dataset::new(&ex, inputs);
        let pop = population(inputs, hidden);
        g.bench_function(format!("{name}, tuned, 100 nets x 1000"), |b| {
            b.iter(|| pop.iter().map(|n| data.fitness(n)).sum::<f64>())
        });
        g.bench_function(format!("{name}, plain, 100 nets x 1000"), |b| {
            b.iter(|| pop.iter().map(|n| plain_score(&ex, n)).sum::<f64>())
        });
    }
    g.finish();
}

/// The plain/tuned ratio of the same run, so a figure means something on any machine:
/// the fastest of 20 rounds of each, interleaved.
fn ratio_report() {
    for (name, inputs, hidden) in [("reactive 2-6-3", 2, 6), ("memory 8-8-3", 8, 8)] {
        let ex = examples(inputs, 1000);
        let data = Dataset::new(&ex, inputs);
        let pop = population(inputs, hidden);
        let (mut tuned, mut plain) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..20 {
            let t = std::time::Instant::now();
            std::hint::black_box(pop.iter().map(|n| data.fitness(n)).sum::<f64>());
            tuned = tuned.min(t.elapsed().as_secs_f64());
            let t = std::time::Instant::now();
            std::hint::black_box(pop.iter().map(|n| plain_score(&ex, n)).sum::<f64>());
            plain = plain.min(t.elapsed().as_secs_f64());
        }
        println!(
            "kernel ratio {name}: plain {:.3} ms, tuned {:.3} ms per population: tuned is {:.1}x the plain forward pass",
            plain * 1e3,
            tuned * 1e3,
            plain / tuned
        );
    }
}

criterion_group!(benches, ga, kernels);

fn main() {
    benches();
    ratio_report();
    Criterion::default().configure_from_args().final_summary();
}
