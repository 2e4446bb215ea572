//! From a memory to a controller: build the training set, check it suffices, hold out the
//! most recent share for validation, breed with the Elite GA (several restarts, keeping
//! the one that validates best), and package the network with its provenance. Pure: no
//! files and no clock (`store::controller` keeps the file, the trainer times the run).

use serde::{Deserialize, Serialize};

use super::ffnn::Ffnn;
use super::ga::{evolve, Dataset, GaConfig, Progress};
use super::memory::Sample;
use super::trainset::{principal_parts, reactive, Stats, TrainOptions, TrainingSet};
use crate::core::action::NetKind;

/// Settings of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Training-set rules and options.
    pub options: TrainOptions,
    /// The GA.
    pub ga: GaConfig,
    /// Hidden nodes; `None`: [`NetKind::hidden`].
    pub hidden: Option<usize>,
    /// Independent GA runs; the one with the best validation fitness is kept.
    pub restarts: usize,
    /// Share of the memory (its most recent ticks) held out for validation; 0 for none.
    pub validation_share: f64,
    /// Fewest positive examples of each action the set must hold (assumption 3).
    pub min_per_action: usize,
    /// Fewest ticks of memory to learn from ([`MIN_MEMORY_S`] at the loop's tick).
    pub min_ticks: usize,
    /// A retrain is swapped in only if its network reproduces its own training set at
    /// least this share as well as the driving network reproduced its own (training
    /// accuracy over training accuracy); 0 never refuses. A driving network refuses one
    /// retrain so (see [`TrainError::Inconsistent`] and the lifecycle).
    pub retrain_min_accuracy_ratio: f64,
}

/// Least memory to learn from, s: less holds a moment, not a strategy (a wrong controller's
/// first 10 s trained a network that fit them and drove off).
pub const MIN_MEMORY_S: f64 = 30.0;

impl TrainConfig {
    /// The settings for a memory recorded at `tick`: its least memory in ticks, and the
    /// stride of the readings its rules judge and its network reads.
    pub fn at_tick(mut self, tick: std::time::Duration) -> Self {
        self.min_ticks = crate::core::ticks(MIN_MEMORY_S, tick).max(1);
        self.options.reading_stride = crate::core::reading_stride(tick);
        self
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            options: TrainOptions::default(),
            ga: GaConfig::default(),
            hidden: None,
            restarts: 3,
            validation_share: 0.2,
            // Straight positives are the rarest (the explorer goes straight only under
            // (8.1)); with 10 required, one of three seeds of tests/follow_sim.rs was still
            // exploring when the leader left, with 4 all three trained in time and followed.
            min_per_action: 4,
            // MIN_MEMORY_S at 100 ms; `at_tick` converts for another.
            min_ticks: 300,
            // Healthy retrains measured 0.97–1.24 of the network they replaced (seven, in
            // the lab and hall courses and convoys); the one that lost a convoy link, 0.69.
            retrain_min_accuracy_ratio: 0.8,
        }
    }
}

/// The controller-file format this build writes and reads.
pub const CONTROLLER_FORMAT: u32 = 1;

/// A trained controller file: the network and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerFile {
    /// File format version.
    pub format: u32,
    /// Reactive or memory-based.
    pub kind: NetKind,
    /// Network inputs.
    pub inputs: usize,
    /// The network.
    pub network: Ffnn,
    /// The training set's statistics.
    pub training: Stats,
    /// The options it was built with.
    pub options: TrainOptions,
    /// Best fitness on the training set.
    pub fitness: f64,
    /// Unweighted accuracy on the training set.
    pub accuracy: f64,
    /// Accuracy on the held-out memory, if any was held out.
    pub validation_accuracy: Option<f64>,
    /// Examples the held-out memory gave (0: nothing to validate on — a following memory's
    /// last fifth can hold no example the rules accept, hence no validation accuracy).
    #[serde(default)]
    pub validation_examples: usize,
    /// Ticks of memory held out for validation.
    #[serde(default)]
    pub validation_ticks: usize,
    /// Generations run (of the kept restart).
    pub generations: usize,
    /// The seed of the kept restart.
    pub seed: u64,
    /// Creation time, seconds since the Unix epoch (0 until stamped by whoever keeps it).
    pub created_unix_s: u64,
    /// Free-form conditions it was trained in (robot, calibration, scenario).
    #[serde(default)]
    pub conditions: std::collections::BTreeMap<String, String>,
}

impl ControllerFile {
    /// The inputs its network takes: the kind's window of ML, MR and its cues.
    pub fn expected_inputs(&self) -> usize {
        self.kind.inputs_with(self.options.cues.len())
    }
}

/// Why training could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainError {
    /// The memory does not hold enough to form a complete strategy (assumption 3).
    #[error("the memory is not sufficient to train a {kind:?} controller: it needs {}", .missing.join("; "))]
    Insufficient {
        /// The kind asked for.
        kind: NetKind,
        /// What is missing.
        missing: Vec<String>,
    },
    /// A retrain's best network does worse on the held-out recent memory than the one
    /// driving: it is not swapped in.
    #[error("the retrained network scores {candidate:.3} on the held-out memory, the current one {incumbent:.3}: keeping the current one")]
    NoBetter {
        /// The candidate's validation fitness.
        candidate: f64,
        /// The current network's.
        incumbent: f64,
    },
    /// A retrain's network reproduces its own training set much less well than the
    /// driving network reproduced its own: the recent memory holds no strategy as
    /// consistent as the one driving, and it is not swapped in. (A convoy follower
    /// retrained at accuracy 0.59 after an alarm, where its network had trained at 0.86,
    /// beat that network on the held-out memory, swapped in, turned the wrong way at the
    /// next corner and drove into a wall with the robot ahead behind it.)
    #[error("the retrained network reproduces {candidate:.3} of its training set, under {ratio} of the current one's {incumbent:.3}: keeping the current one")]
    Inconsistent {
        /// The candidate's training accuracy.
        candidate: f64,
        /// The driving network's, on its own training set.
        incumbent: f64,
        /// The least share of it a candidate must reach.
        ratio: f64,
    },
    /// Bad settings.
    #[error("training settings: {0}")]
    Config(String),
}

/// The training set for `kind`. At a stride of readings above 1 (a tick under 100 ms)
/// each phase of the stride is a memory of readings [`crate::core::READING_S`] apart,
/// judged as one; their sets are joined.
pub fn training_set(memory: &[Sample], kind: NetKind, opts: &TrainOptions) -> TrainingSet {
    let of = |m: &[Sample]| match kind {
        NetKind::Reactive => reactive(m, opts),
        NetKind::Memory => principal_parts(m, opts),
    };
    let stride = opts.reading_stride.max(1);
    if stride == 1 {
        return of(memory);
    }
    let mut all: Option<TrainingSet> = None;
    for phase in 0..stride {
        let readings: Vec<Sample> = memory.iter().skip(phase).step_by(stride).copied().collect();
        let set = of(&readings);
        match &mut all {
            None => all = Some(set),
            Some(a) => {
                a.stats.add(&set.stats);
                a.examples.extend(set.examples);
            }
        }
    }
    all.unwrap_or_else(|| of(&[]))
}

/// Trains a controller of `kind` from `memory`. `seed_net` (the current best) seeds the
/// first restart's population, and the result must validate at least as well as it on
/// the held-out memory (when that holds enough examples to compare). `progress` sees every generation of every restart.
pub fn train(
    memory: &[Sample],
    kind: NetKind,
    cfg: &TrainConfig,
    seed: u64,
    seed_net: Option<&Ffnn>,
    mut progress: impl FnMut(usize, Progress),
) -> Result<ControllerFile, TrainError> {
    cfg.ga.validate().map_err(TrainError::Config)?;
    if !(0.0..0.9).contains(&cfg.validation_share) {
        return Err(TrainError::Config(format!(
            "validation_share {} must lie in [0, 0.9)",
            cfg.validation_share
        )));
    }
    let split = ((memory.len() as f64) * (1.0 - cfg.validation_share)).round() as usize;
    let (fit_part, val_part) = memory.split_at(split.min(memory.len()));
    let set = training_set(fit_part, kind, &cfg.options);
    let mut missing = set
        .sufficiency(cfg.min_per_action)
        .err()
        .unwrap_or_default();
    if memory.len() < cfg.min_ticks {
        missing.push(format!(
            "{} ticks of memory (have {})",
            cfg.min_ticks,
            memory.len()
        ));
    }
    if !missing.is_empty() {
        return Err(TrainError::Insufficient { kind, missing });
    }
    let inputs = kind.inputs_with(cfg.options.cues.len());
    let data = Dataset::new(&set.examples, inputs);
    // The held-out set is what happened, no more: mirrored copies would score a mirrored
    // network exactly as its original, and shifted ones are not observations.
    let val_options = TrainOptions {
        mirror: false,
        level_shifts: Vec::new(),
        ..cfg.options.clone()
    };
    let val = (!val_part.is_empty()).then(|| {
        let v = training_set(val_part, kind, &val_options);
        Dataset::new(&v.examples, inputs)
    });
    let hidden = cfg.hidden.unwrap_or(kind.hidden());
    let mut best: Option<(f64, u64, super::ga::Outcome)> = None;
    for r in 0..cfg.restarts.max(1) {
        let s = seed.wrapping_add(r as u64);
        let out = evolve(
            &data,
            hidden,
            &cfg.ga,
            s,
            if r == 0 { seed_net } else { None },
            |p| progress(r, p),
        );
        let score = match &val {
            Some(v) if !v.is_empty() => v.fitness(&out.best),
            _ => out.fitness,
        };
        if best.as_ref().is_none_or(|(b, _, _)| score > *b) {
            best = Some((score, s, out));
        }
    }
    let (kept_score, kept_seed, out) =
        best.ok_or_else(|| TrainError::Config("no GA run".into()))?;
    // Fewer held-out examples than this make the comparison noise (a wrong controller's
    // 60 ticks of exploration scored it above a sound candidate).
    const MIN_COMPARED: usize = 200;
    let compared = val.as_ref().filter(|v| v.len() >= MIN_COMPARED);
    if let (Some(v), Some(current)) = (compared, seed_net) {
        if current.inputs == inputs {
            let incumbent = v.fitness(current);
            if kept_score < incumbent {
                return Err(TrainError::NoBetter {
                    candidate: kept_score,
                    incumbent,
                });
            }
        }
    }
    let accuracy = data.accuracy(&out.best);
    let validation_examples = val.as_ref().map_or(0, |v| v.len());
    let validation_accuracy = val
        .as_ref()
        .filter(|v| !v.is_empty())
        .map(|v| v.accuracy(&out.best));
    Ok(ControllerFile {
        format: CONTROLLER_FORMAT,
        kind,
        inputs,
        network: out.best,
        training: set.stats,
        options: cfg.options.clone(),
        fitness: out.fitness,
        accuracy,
        validation_accuracy,
        validation_examples,
        validation_ticks: val_part.len(),
        generations: out.generations,
        seed: kept_seed,
        // No clock here: whoever keeps the file stamps it (`store::unix_now`).
        created_unix_s: 0,
        conditions: Default::default(),
    })
}
