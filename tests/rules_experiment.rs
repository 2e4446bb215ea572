//! The measured experiment that chose the training-set defaults: the paper's rules against
//! the robust ones, on memories the explorer records with 0.5 dB of per-tick ear noise
//! (the prototype's setting, research/experiment-findings.md). Two figures per rule set and
//! seed: label precision (the share of positive examples whose action really turned toward
//! the source) and the trained reactive controller's agreement with that oracle on a fresh
//! memory. Run with `--nocapture` to see the table.

mod common;

use earshot::control::{Action, Classic, Controller, NetKind, Neural};
use earshot::learn::memory::Sample;
use earshot::learn::train::{train, TrainConfig};
use earshot::learn::trainset::{principal_parts, reactive, TrainOptions};

fn precision(
    ticks: &[common::Tick],
    examples: &[earshot::learn::trainset::Example],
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
    for t in ticks.iter().filter(|t| (1.0..=4.0).contains(&t.range)) {
        n += 1;
        if c.decide(&[t.sample.sense()], Action::Straight) == common::oracle(t.bearing, 10.0) {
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
            let trained = train(&samples, NetKind::Reactive, &cfg, seed, None, |_, _| {}).unwrap();
            let mut net = Neural::new(trained.controller.network, NetKind::Reactive, "x");
            row.extend([p, n as f64, pp, pn as f64, agreement(&mut net, &fresh)]);
        }
        let mut classic = Classic { dead_zone: 0.02 };
        row.push(agreement(&mut classic, &fresh));
        rows.push(row);
    }
    eprintln!("seed | paper: reactive precision (n), principal-parts precision (n), agreement | robust: same | classic 0.02 agreement");
    for r in &rows {
        eprintln!(
            "{:4} | {:.3} ({:4}) {:.3} ({:4}) {:.3} | {:.3} ({:4}) {:.3} ({:4}) {:.3} | {:.3}",
            r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11]
        );
    }
    let mean = |i: usize| rows.iter().map(|r| r[i]).sum::<f64>() / rows.len() as f64;
    eprintln!(
        "mean | {:.3}        {:.3}        {:.3} | {:.3}        {:.3}        {:.3} | {:.3}",
        mean(1),
        mean(3),
        mean(5),
        mean(6),
        mean(8),
        mean(10),
        mean(11)
    );
    // What chose the defaults: the robust rules label better and train a better follower.
    assert!(
        mean(6) > mean(1) + 0.05,
        "reactive precision {} vs {}",
        mean(6),
        mean(1)
    );
    assert!(mean(10) >= mean(5), "agreement {} vs {}", mean(10), mean(5));
}
