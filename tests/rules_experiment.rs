//! The measured experiment that chose the training-set defaults: the paper's rules against
//! the robust ones, on memories the explorer records with 0.5 dB of per-tick ear noise
//! (the prototype's setting, research/experiment-findings.md). Two figures per rule set and
//! seed: label precision (the share of positive examples whose action really turned toward
//! the source) and the trained reactive controller's agreement with that oracle on a fresh
//! memory. Run with `--nocapture` to see the table.

mod common;

use earshot::core::action::{Action, NetKind};
use earshot::core::control::{Classic, Controller, Neural};
use earshot::core::learn::memory::Sample;
use earshot::core::learn::train::{train, TrainConfig};
use earshot::core::learn::trainset::{principal_parts, reactive, TrainOptions};

fn precision(
    ticks: &[common::Tick],
    examples: &[earshot::core::learn::trainset::Example],
) -> (f64, usize) {
    let pos: Vec<_> = examples.iter().filter(|e| e.positive).collect();
    let good = pos
        .iter()
        .filter(|e| common::oracle(ticks[e.tick].bearing, 10.0) == e.action)
        .count();
    (good as f64 / pos.len().max(1) as f64, pos.len())
}

fn agreement(c: &mut dyn Controller, ticks: &[common::Tick]) -> f64 {
    let mut n = 0;
    let mut ok = 0;
    let senses: Vec<_> = ticks.iter().map(|t| t.sample.sense()).collect();
    for (k, t) in ticks.iter().enumerate().skip(4) {
        if !(1.0..=4.0).contains(&t.range) {
            continue;
        }
        n += 1;
        if c.decide(&senses[k - 3..=k], Action::Straight) == common::oracle(t.bearing, 10.0) {
            ok += 1;
        }
    }
    ok as f64 / n.max(1) as f64
}

#[test]
fn robust_rules_label_better_and_train_better_than_the_papers() {
    let mut rows = Vec::new();
    for seed in 1..=5u64 {
        let ticks = common::explore(3000, 0.5, seed);
        let samples: Vec<Sample> = ticks.iter().map(|t| t.sample).collect();
        let fresh = common::explore(2000, 0.5, seed + 100);
        let mut row = vec![seed as f64];
        for opts in [TrainOptions::paper(), TrainOptions::robust()] {
            let unmirrored = TrainOptions {
                mirror: false,
                ..opts.clone()
            };
            let (p, n) = precision(&ticks, &reactive(&samples, &unmirrored).examples);
            let (pp, pn) = precision(&ticks, &principal_parts(&samples, &unmirrored).examples);
            let cfg = TrainConfig {
                options: opts,
                validation_share: 0.0,
                ..TrainConfig::default()
            };
            // Three GA seeds per memory: one run's luck would otherwise outweigh the rules.
            let ga_seeds = [seed, seed + 10, seed + 20];
            let mut reactive_agreement = 0.0;
            let mut memory_agreement = 0.0;
            for &g in &ga_seeds {
                let trained = train(&samples, NetKind::Reactive, &cfg, g, None, |_, _| {}).unwrap();
                let mut net = Neural::new(trained.network, NetKind::Reactive, "x");
                reactive_agreement += agreement(&mut net, &fresh) / ga_seeds.len() as f64;
                memory_agreement += match train(&samples, NetKind::Memory, &cfg, g, None, |_, _| {})
                {
                    Ok(t) => agreement(&mut Neural::new(t.network, NetKind::Memory, "m"), &fresh),
                    // Too few examples to train at all: the paper's principal parts starve.
                    Err(_) => f64::NAN,
                } / ga_seeds.len() as f64;
            }
            row.extend([
                p,
                n as f64,
                pp,
                pn as f64,
                reactive_agreement,
                memory_agreement,
            ]);
        }
        let mut classic = Classic { dead_zone: 0.02 };
        row.push(agreement(&mut classic, &fresh));
        rows.push(row);
    }
    eprintln!(
        "seed | paper: reactive precision (n), principal-parts precision (n), reactive \
         agreement, memory agreement | robust: same | classic 0.02 agreement"
    );
    for r in &rows {
        let f = |v: &[f64]| {
            format!(
                "{:.3} ({:4}) {:.3} ({:4}) {:.3} {:.3}",
                v[0], v[1], v[2], v[3], v[4], v[5]
            )
        };
        eprintln!(
            "{:4} | {} | {} | {:.3}",
            r[0],
            f(&r[1..7]),
            f(&r[7..13]),
            r[13]
        );
    }
    let mean = |i: usize| {
        let v: Vec<f64> = rows
            .iter()
            .map(|r| r[i])
            .filter(|x| x.is_finite())
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let m: Vec<f64> = (0..14).map(mean).collect();
    eprintln!("mean | {:.3} ({:4.0}) {:.3} ({:4.0}) {:.3} {:.3} | {:.3} ({:4.0}) {:.3} ({:4.0}) {:.3} {:.3} | {:.3}",
        m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11], m[12], m[13]);
    // What chose the defaults: the robust rules label better and train a better follower.
    assert!(
        m[7] > m[1] + 0.05,
        "reactive precision {} vs {}",
        m[7],
        m[1]
    );
    assert!(m[11] >= m[5], "reactive agreement {} vs {}", m[11], m[5]);
    assert!(m[12] >= m[6], "memory agreement {} vs {}", m[12], m[6]);
}
