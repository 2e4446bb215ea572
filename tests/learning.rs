//! The learning core end to end: the GA learns the classic controller's map from examples
//! that controller generates, for three seeds; a retrain that validates worse than the
//! current network is refused.
//!
//! Measured on 2,000 examples and seeds 1–12: a single 200-generation run reaches 95 % on
//! 7 seeds (the rest sit on a 0.94 plateau: the no-bias network's ratio boundaries, before
//! a constant node is tuned to the dead zone); the best of four such runs by training
//! fitness, as `train` does with `restarts`, on all 12 (lowest 0.951). Larger, heavy-tailed
//! or log-scaled mutation, node-wise crossover, a 1/5 success rule and soft restarts on
//! stagnation were tried on single runs and did no better.

mod common;

use earshot::core::action::{Action, NetKind, Sense};
use earshot::core::control::{Classic, Controller, Neural};
use earshot::core::learn::ga::{evolve, Dataset, GaConfig};
use earshot::core::learn::trainset::Example;
use rand::{Rng, SeedableRng};

/// Ear pairs as a follower meets them: a level, and a small imbalance.
fn senses(n: usize, seed: u64) -> Vec<Sense> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let i: f64 = rng.gen_range(0.2..0.8);
            let d: f64 = rng.gen_range(-0.12..0.12);
            Sense::new((i + d / 2.0).clamp(0.0, 1.0), (i - d / 2.0).clamp(0.0, 1.0))
        })
        .collect()
}

/// Examples the GA learns from: with 1,000 the best of four still generalized below 95 %
/// on one seed in twelve (0.945 held out at 0.960 trained).
const N_TRAIN: usize = 2000;

#[test]
fn ga_learns_the_classic_map_to_95_percent_for_three_seeds() {
    let mut classic = Classic { dead_zone: 0.03 };
    let label = |c: &mut Classic, s: &Sense| c.decide(&[*s], Action::Straight);
    let train: Vec<Example> = senses(N_TRAIN, 1)
        .iter()
        .map(|s| Example {
            inputs: vec![s.left as f32, s.right as f32],
            action: label(&mut classic, s),
            positive: true,
            weight: 1.0,
            tick: 0,
        })
        .collect();
    let data = Dataset::new(&train, 2);
    let test = senses(2000, 99);
    for seed in [1, 2, 3] {
        let out = (0..4)
            .map(|k| {
                evolve(
                    &data,
                    6,
                    &GaConfig::default(),
                    seed * 1000 + k,
                    None,
                    |_| {},
                )
            })
            .max_by(|a, b| a.fitness.total_cmp(&b.fitness))
            .expect("four runs");
        assert!(out.generations <= 200);
        let mut net = Neural::new(out.best, NetKind::Reactive, "learned");
        let agree = test
            .iter()
            .filter(|s| net.decide(&[**s], Action::Straight) == label(&mut classic, s))
            .count() as f64
            / test.len() as f64;
        eprintln!("seed {seed}: agreement {agree:.3}");
        assert!(
            agree >= 0.95,
            "seed {seed}: {:.3} agreement (train fitness {:.3})",
            agree,
            out.fitness
        );
    }
}

/// A retrain must validate at least as well as the network driving: trained on a memory
/// whose held-out recent part was heard with the ears swapped, the new network loses to
/// one that knows the swapped ears, and is refused; without a current network it is taken.
#[test]
fn a_retrain_that_validates_worse_than_the_current_network_is_refused() {
    use earshot::core::learn::memory::Sample;
    use earshot::core::learn::train::{train, TrainConfig, TrainError};
    use earshot::core::learn::trainset::TrainOptions;
    let swap = |v: Vec<common::Tick>| -> Vec<Sample> {
        v.into_iter()
            .map(|t| Sample {
                left: t.sample.right,
                right: t.sample.left,
                ..t.sample
            })
            .collect()
    };
    let normal: Vec<Sample> = common::explore(2400, 0.2, 7)
        .into_iter()
        .map(|t| t.sample)
        .collect();
    let swapped = swap(common::explore(3000, 0.2, 8));
    let cfg = TrainConfig {
        // Mirroring would make the two worlds one training set.
        options: TrainOptions {
            mirror: false,
            ..TrainOptions::robust()
        },
        ..TrainConfig::default()
    };
    let knows_swapped = train(&swapped, NetKind::Reactive, &cfg, 1, None, |_, _| {})
        .unwrap()
        .network;
    // The last 20 % (what is held out) heard with swapped ears.
    let mut memory = normal;
    memory.extend(swap(common::explore(600, 0.2, 9)));
    match train(
        &memory,
        NetKind::Reactive,
        &cfg,
        2,
        Some(&knows_swapped),
        |_, _| {},
    ) {
        Err(TrainError::NoBetter {
            candidate,
            incumbent,
        }) => {
            eprintln!("candidate {candidate:.3}, incumbent {incumbent:.3}");
            assert!(candidate < incumbent);
        }
        other => panic!(
            "expected the current network kept, got {:?}",
            other.map(|t| t.validation_accuracy)
        ),
    }
    assert!(train(&memory, NetKind::Reactive, &cfg, 2, None, |_, _| {}).is_ok());
}

/// A retrain must also hold a strategy about as consistent as the one driving: from a
/// memory heard through ears so noisy that no network reproduces it well, the retrain's
/// network fits its set under `retrain_min_accuracy_ratio` of the driving network's
/// accuracy on its own, and is refused — though it beats that network on the held-out
/// memory, which is just as noisy. At a ratio of 0 the same job swaps it in.
#[test]
fn a_retrain_that_fits_its_memory_far_worse_than_the_driving_network_fit_its_own_is_refused() {
    use earshot::core::learn::memory::Sample;
    use earshot::core::learn::train::{train, TrainConfig, TrainError};
    use earshot::core::lifecycle::TrainJob;
    let samples =
        |v: Vec<common::Tick>| -> Vec<Sample> { v.into_iter().map(|t| t.sample).collect() };
    let cfg = TrainConfig::default();
    let driving = train(
        &samples(common::explore(2400, 0.2, 7)),
        NetKind::Reactive,
        &cfg,
        1,
        None,
        |_, _| {},
    )
    .unwrap();
    let noisy = samples(common::explore(2400, NOISY_DB, 9));
    let job = |ratio: f64| TrainJob {
        kind: NetKind::Reactive,
        train: TrainConfig {
            retrain_min_accuracy_ratio: ratio,
            ..cfg.clone()
        },
        seed: 2,
        seed_net: Some(driving.network.clone()),
        incumbent_accuracy: Some(driving.accuracy),
        window_ticks: 0,
        conditions: Default::default(),
        reason: "alarm",
    };
    let refused = job(0.8).run(&noisy).result;
    eprintln!("driving accuracy {:.3}: {refused:?}", driving.accuracy);
    match refused {
        Err(TrainError::Inconsistent {
            candidate,
            incumbent,
            ratio,
        }) => {
            assert_eq!(incumbent, driving.accuracy);
            assert_eq!(ratio, 0.8);
            assert!(candidate < 0.8 * incumbent, "{candidate} {incumbent}");
        }
        other => panic!("expected the retrain refused as inconsistent, got {other:?}"),
    }
    // The same job without the floor: the candidate validates better and is taken, with
    // the training accuracy the refusal named.
    let taken = job(0.0)
        .run(&noisy)
        .result
        .expect("swapped in without the floor");
    assert!(
        taken.accuracy < 0.8 * driving.accuracy,
        "{}",
        taken.accuracy
    );
}

/// Ear noise per tick, dB, under which the explored memory's labels contradict each other.
const NOISY_DB: f64 = 10.0;
