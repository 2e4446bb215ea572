//! earshot's GA on the tuned peer's data sets (`../shared/peers/ga/data`), the peer's job
//! exactly: population 100, 200 generations with no early stop, top 20 kept, gaussian kick
//! p 0.1 σ 0.05, transfer redraw p 0.02, every row a positive example; one thread. Times
//! the 200 generations only (the CSV is loaded first) and prints one JSON line, as the
//! peer does. `scripts/ga-ratio` runs it beside the peer on one core.
//!
//! Usage: `ga_peer DATA_DIR reactive|memory [SEED]`

use earshot::core::action::Action;
use earshot::core::learn::ga::{evolve, Dataset, GaConfig};
use earshot::core::learn::trainset::Example;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: ga_peer DATA_DIR reactive|memory [SEED]";
    let (dir, net) = match (args.get(1), args.get(2)) {
        (Some(d), Some(n)) => (d, n.as_str()),
        _ => return Err(usage.into()),
    };
    let seed: u64 = match args.get(3) {
        Some(s) => s.parse().map_err(|_| format!("seed {s:?}: {usage}"))?,
        None => 1,
    };
    let (file, inputs, hidden) = match net {
        "reactive" => ("reactive.csv", 2, 6),
        "memory" => ("memory.csv", 8, 8),
        _ => return Err(usage.into()),
    };
    let path = std::path::Path::new(dir).join(file);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut examples = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f32> = line
            .split(',')
            .map(|x| x.trim().parse::<f32>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?;
        if v.len() != inputs + 1 {
            return Err(format!(
                "{}:{}: {} columns, not {}",
                path.display(),
                i + 1,
                v.len(),
                inputs + 1
            ));
        }
        examples.push(Example {
            inputs: v[..inputs].to_vec(),
            action: Action::from_index(v[inputs] as usize),
            positive: true,
            weight: 1.0,
            tick: 0,
        });
    }
    let data = Dataset::new(&examples, inputs);
    let cfg = GaConfig {
        population: 100,
        top_percent: 0.20,
        generations: 200,
        // Never reached: all 200 generations run, as the peer's do.
        target_fitness: 2.0,
        mutation_rate: 0.10,
        mutation_sigma: 0.05,
        transfer_mutation_rate: 0.02,
        threads: 1,
    };
    let t0 = std::time::Instant::now();
    let out = evolve(&data, hidden, &cfg, seed, None, |_| {});
    let loop_s = t0.elapsed().as_secs_f64();
    println!(
        "{{\"impl\":\"earshot\",\"net\":\"{net}\",\"seed\":{seed},\"n\":{},\"best\":{:.4},\"loop_s\":{loop_s:.6}}}",
        examples.len(),
        out.fitness
    );
    Ok(())
}
