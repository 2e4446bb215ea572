//! The learning subcommands: `train` (a controller from a memory file, offline) and
//! `inspect` (what a controller does over the (left, right) plane).

use std::io::IsTerminal;
use std::path::Path;

use crate::core::learn::memory::Sample;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::core::action::{Action, Cue, Cues, NetKind, Sense};
use crate::core::control::{Controller, Neural};
use crate::core::learn::memory::Memory;
use crate::core::learn::train::{train, ControllerFile, TrainConfig};

/// `earshot train --json`.
#[derive(Debug, Serialize)]
pub struct TrainReport {
    /// reactive or memory.
    pub kind: NetKind,
    /// Training examples.
    pub examples: usize,
    /// Generations run.
    pub generations: usize,
    /// Best fitness.
    pub fitness: f64,
    /// Accuracy on the training set.
    pub accuracy: f64,
    /// Accuracy on the held-out memory.
    pub validation_accuracy: Option<f64>,
    /// Ticks the memory file held, and those trained on (at most `--max-ticks`).
    pub ticks_in_file: usize,
    /// Ticks trained on.
    pub ticks_used: usize,
    /// Held-out ticks and the examples they gave (why a validation accuracy is null).
    pub validation_ticks: usize,
    /// Examples from the held-out ticks.
    pub validation_examples: usize,
    /// The GA's own wall time, ms (set-up excluded).
    pub train_ms: f64,
    /// Memory lines skipped as corrupt.
    pub skipped_lines: usize,
    /// Where the controller was written.
    pub out: String,
}

/// Options of `earshot train` beyond the config.
pub struct TrainArgs<'a> {
    /// The memory file.
    pub memory: &'a Path,
    /// Train on at most this many seconds of memory (0: all), sampled by [`bounded_sample`].
    pub max_s: f64,
    /// Network kind.
    pub kind: NetKind,
    /// Seed.
    pub seed: u64,
    /// Output file.
    pub out: &'a Path,
    /// JSON report.
    pub json: bool,
    /// `--cues` named the memory's cues (`cfg.options.cues`; none: ML, MR alone).
    pub cues_given: bool,
}

/// Contiguous stretches a long memory is sampled in.
pub const STRETCHES: usize = 10;

/// At most `max` ticks of `all` (0: all of it): a longer memory is sampled as
/// [`STRETCHES`] contiguous stretches spread evenly from its start to its end, so training
/// takes bounded time and still sees every part of the robot's history (exploration,
/// following, faults) with the tick-to-tick sequences its rules read. Only the few ticks
/// of a horizon at each joint mix two stretches.
pub fn bounded_sample(all: &[Sample], max: usize) -> Vec<Sample> {
    if max == 0 || all.len() <= max {
        return all.to_vec();
    }
    let len = (max / STRETCHES).max(1);
    let room = all.len() - len;
    (0..STRETCHES)
        .flat_map(|k| {
            let start = room * k / (STRETCHES - 1).max(1);
            all[start..start + len].iter().copied()
        })
        .collect()
}

/// The tick of a memory too short to tell its own: the paper's 10 Hz.
const DEFAULT_TICK: std::time::Duration = std::time::Duration::from_millis(100);

/// `earshot train`.
pub fn run_train(args: TrainArgs<'_>, cfg: &TrainConfig) -> Result<TrainReport> {
    let loaded = Memory::load(args.memory)?;
    for b in loaded.bad.iter().take(20) {
        crate::errln!(
            "earshot: {}:{}: skipped: {}",
            args.memory.display(),
            b.line,
            b.message
        );
    }
    if loaded.bad.len() > 20 {
        crate::errln!("earshot: ... and {} more bad lines", loaded.bad.len() - 20);
    }
    let mut memory = loaded.memory;
    if memory.is_empty() {
        bail!(
            "memory file {} holds no usable ticks (each line must be a JSON object with t, left, right, action)",
            args.memory.display()
        );
    }
    let all = memory.samples();
    // The file holds the cues' values, not their names: the run's `[ears] cues` said
    // which they are, and a network must be trained on the cues it will be given.
    let carried = all.iter().map(|s| s.cues.len()).max().unwrap_or(0);
    let named = cfg.options.cues.len();
    if carried > 0 && !args.cues_given {
        bail!(
            "memory file {} carries {carried} cue(s) a tick beside ML, MR: name them as the \
             run's [ears] cues did (e.g. --cues subband), or train on ML, MR alone with --cues none",
            args.memory.display()
        );
    }
    if named > 0 && named != carried {
        bail!(
            "--cues names {named} cue(s) but memory file {} carries {carried} a tick: give the \
             run's [ears] cues, or --cues none",
            args.memory.display()
        );
    }
    // The memory's own tick: the seconds of every knob become its ticks.
    let tick = crate::core::tick_of(all.iter().map(|s| s.t)).unwrap_or(DEFAULT_TICK);
    let cfg = &cfg.clone().at_tick(tick);
    let samples = bounded_sample(all, crate::core::ticks(args.max_s, tick));
    if samples.len() < all.len() && !args.json {
        crate::errln!(
            "memory: training on {} of its {} ticks, {} stretches of {} spread evenly over it \
             (--max-s; 0 for all)",
            samples.len(),
            all.len(),
            STRETCHES,
            samples.len() / STRETCHES
        );
    }
    let all_len = all.len();
    let preview = crate::core::learn::train::training_set(
        &samples[..((samples.len() as f64) * (1.0 - cfg.validation_share)).round() as usize],
        args.kind,
        &cfg.options,
    );
    let s = &preview.stats;
    if !args.json {
        crate::errln!(
            "memory: {} ticks ({} bad lines skipped); {:?} rules, {:?} network",
            samples.len(),
            loaded.bad.len(),
            cfg.options.rules,
            args.kind
        );
        crate::errln!(
            "training set: {} examples; positives left/straight/right {}/{}/{}, negatives {}/{}/{}; {} mirrored, {} filtered, {} ambiguous",
            s.examples,
            s.positives[0],
            s.positives[1],
            s.positives[2],
            s.negatives[0],
            s.negatives[1],
            s.negatives[2],
            s.mirrored,
            s.filtered_out,
            s.ambiguous
        );
        if let Some(c) = &s.categories {
            crate::errln!(
                "principal parts: rising {}, stable {}, dropping labelled {}, dropping discarded {}, fluctuating {}",
                c.rising, c.stable, c.dropping_labelled, c.dropping_discarded, c.fluctuating
            );
        }
    }
    let bar = if args.json {
        indicatif::ProgressBar::hidden()
    } else {
        let total = (cfg.ga.generations * cfg.restarts.max(1)) as u64;
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} generations  best fitness {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    };
    let started = std::time::Instant::now();
    // Off a terminal (a log, a pipe) the bar does not draw: a line every tenth instead.
    let lines = !args.json && !std::io::stderr().is_terminal();
    let tenth = (cfg.ga.generations / 10).max(1);
    let mut c = train(&samples, args.kind, cfg, args.seed, None, |r, p| {
        bar.set_position((r * cfg.ga.generations + p.generation) as u64);
        bar.set_message(format!("{:.4}", p.best));
        if lines && p.generation % tenth == 0 {
            crate::errln!(
                "training: restart {}/{}, generation {}/{}, best fitness {:.4}, {:.1} s",
                r + 1,
                cfg.restarts.max(1),
                p.generation,
                cfg.ga.generations,
                p.best,
                started.elapsed().as_secs_f64()
            );
        }
    })?;
    let train_ms = started.elapsed().as_secs_f64() * 1000.0;
    bar.finish_and_clear();
    c.created_unix_s = crate::store::unix_now();
    // The library passes over a controller trained at another tick than its run's.
    c.conditions
        .insert("tick_ms".into(), tick.as_millis().to_string());
    let c = &c;
    c.save(args.out)?;
    let report = TrainReport {
        kind: c.kind,
        examples: c.training.examples,
        generations: c.generations,
        fitness: c.fitness,
        accuracy: c.accuracy,
        validation_accuracy: c.validation_accuracy,
        validation_ticks: c.validation_ticks,
        validation_examples: c.validation_examples,
        ticks_in_file: all_len,
        ticks_used: samples.len(),
        train_ms,
        skipped_lines: loaded.bad.len(),
        out: args.out.display().to_string(),
    };
    if args.json {
        crate::outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        crate::outln!(
            "trained a {:?} controller in {} generations ({:.0} ms): fitness {:.4}, accuracy {:.3}{}; written to {}",
            c.kind,
            c.generations,
            train_ms,
            c.fitness,
            c.accuracy,
            match c.validation_accuracy {
                Some(v) => format!(", validation accuracy {v:.3}"),
                None => format!(
                    ", no validation accuracy: the {} held-out ticks gave {} examples under these rules",
                    c.validation_ticks, c.validation_examples
                ),
            },
            args.out.display()
        )?;
    }
    Ok(report)
}

/// One cell of `inspect`'s grid.
#[derive(Debug, Serialize)]
pub struct Cell {
    /// Left ear level.
    pub left: f64,
    /// Right ear level.
    pub right: f64,
    /// The action.
    pub action: Action,
}

/// `earshot inspect --json`.
#[derive(Debug, Serialize)]
pub struct InspectReport {
    /// reactive or memory.
    pub kind: NetKind,
    /// Inputs, hidden nodes, outputs.
    pub shape: [usize; 3],
    /// The direction cues each tick's inputs carry after ML, MR (none: the paper's).
    pub cues: Vec<Cue>,
    /// Transfer function per hidden node.
    pub transfer: Vec<crate::core::learn::ffnn::Transfer>,
    /// Training fitness and accuracy.
    pub fitness: f64,
    /// Accuracy on the training set.
    pub accuracy: f64,
    /// The grid, row by row (left rising), N×N cells spanning [0, 1].
    pub grid: Vec<Cell>,
}

/// The action at each (left, right) of an N×N grid over [0, 1]²; a memory-based network
/// sees the ears hold those levels over its whole history, and a network with cues sees
/// each cue agree with the levels' balance.
pub fn grid(c: &ControllerFile, n: usize) -> Vec<Cell> {
    let mut net = Neural::of(c, "inspect");
    let n = n.max(2);
    let mut cells = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let left = i as f64 / (n - 1) as f64;
            let right = j as f64 / (n - 1) as f64;
            // The cues read what the levels' balance says (2c − 1 = ML − MR): the map
            // shows the policy where the cues agree with the levels.
            let cue = (0.5 + (left - right) / 2.0).clamp(0.0, 1.0) as f32;
            let sense = Sense {
                cues: Cues::new(&vec![cue; c.options.cues.len()]),
                ..Sense::new(left, right)
            };
            let history = vec![sense; c.kind.window()];
            cells.push(Cell {
                left,
                right,
                action: net.decide(&history, Action::Straight),
            });
        }
    }
    cells
}

/// Writes the grid as a PNG heat map: left ear level up the image, right ear level across;
/// blue = left, grey = straight, red = right. No text, so no fonts are needed.
pub fn write_heatmap(cells: &[Cell], n: usize, path: &Path) -> Result<()> {
    let px = (512 / n.max(1)).max(1);
    let size = n * px;
    let mut img = vec![0u8; size * size * 3];
    for (k, c) in cells.iter().enumerate() {
        let (i, j) = (k / n, k % n);
        let rgb = match c.action {
            Action::Left => [40, 90, 220],
            Action::Straight => [200, 200, 200],
            Action::Right => [220, 60, 50],
        };
        // Row i (left level) is drawn from the bottom up.
        for y in 0..px {
            for x in 0..px {
                let row = size - 1 - (i * px + y);
                let col = j * px + x;
                let o = (row * size + col) * 3;
                img[o..o + 3].copy_from_slice(&rgb);
            }
        }
    }
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, size as u32, size as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().context("PNG header")?;
        w.write_image_data(&img).context("PNG data")?;
    }
    crate::store::write_atomic(path, &bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// `earshot inspect`.
pub fn run_inspect(path: &Path, n: usize, json: bool, plot: Option<&Path>) -> Result<()> {
    let c = ControllerFile::load(path)?;
    let n = n.clamp(2, 256);
    let cells = grid(&c, n);
    if let Some(p) = plot {
        write_heatmap(&cells, n, p)?;
    }
    let report = InspectReport {
        kind: c.kind,
        shape: [c.network.inputs, c.network.hidden, 3],
        cues: c.options.cues.clone(),
        transfer: c.network.transfer.clone(),
        fitness: c.fitness,
        accuracy: c.accuracy,
        grid: cells,
    };
    if json {
        crate::outln!("{}", serde_json::to_string(&report)?)?;
        return Ok(());
    }
    crate::outln!(
        "{:?} network {}-{}-3, transfer {:?}; trained to fitness {:.4}, accuracy {:.3} ({} examples, {:?} rules)",
        c.kind,
        c.network.inputs,
        c.network.hidden,
        c.network
            .transfer
            .iter()
            .map(|t| t.code())
            .collect::<Vec<_>>(),
        c.fitness,
        c.accuracy,
        c.training.examples,
        c.options.rules
    )?;
    if c.options.cues.is_empty() {
        crate::outln!("inputs per tick: ML, MR")?;
    } else {
        let names: Vec<&str> = c.options.cues.iter().map(|c| c.name()).collect();
        crate::outln!(
            "inputs per tick: ML, MR, {} (the map shows the cues agreeing with the levels' balance)",
            names.join(", ")
        )?;
    }
    crate::outln!("action over (left ↑, right →) in [0, 1]: L left, . straight, R right")?;
    for i in (0..n).rev() {
        let row: String = (0..n)
            .map(|j| match report.grid[i * n + j].action {
                Action::Left => 'L',
                Action::Straight => '.',
                Action::Right => 'R',
            })
            .collect();
        crate::outln!("{:5.2} {row}", i as f64 / (n - 1) as f64)?;
    }
    if let Some(p) = plot {
        crate::outln!("heat map written to {}", p.display())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::Action;

    fn memory(n: usize) -> Vec<Sample> {
        (0..n)
            .map(|i| Sample {
                t: i as f64 * 0.1,
                left: 0.5,
                right: 0.5,
                action: Action::Straight,
                cues: Default::default(),
                still: false,
            })
            .collect()
    }

    /// Issue 15.10: a long memory is trained on a bounded sample that spans it, in
    /// contiguous stretches; a short one whole.
    #[test]
    fn a_long_memory_is_sampled_in_stretches_that_span_it() {
        let all = memory(200_000);
        let s = bounded_sample(&all, 20_000);
        assert_eq!(s.len(), 20_000);
        assert_eq!(s[0].t, all[0].t, "from its start");
        assert_eq!(s.last().unwrap().t, all.last().unwrap().t, "to its end");
        let joints = s
            .windows(2)
            .filter(|w| (w[1].t - w[0].t - 0.1).abs() > 1e-6)
            .count();
        assert_eq!(joints, STRETCHES - 1, "contiguous stretches");
        assert_eq!(bounded_sample(&all[..15_000], 20_000).len(), 15_000);
        assert_eq!(bounded_sample(&all, 0).len(), 200_000);
    }
}
