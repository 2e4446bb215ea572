//! The same run at `tick_ms = 50` and `100`: the observer's window, the exploration and
//! the retrain horizons, the out-of-earshot hold and the memory span mean the same
//! seconds (they are set in seconds and turned into ticks once, by the loop's period).

mod common;

use earshot::config::{Config, Settings};
use earshot::core::action::NetKind;
use earshot::daemon::rig::{self, Clock};
use earshot_sim::WorldConfig;

async fn horizons_s(tick_ms: u64) -> [f64; 6] {
    let text = format!(
        "{}\n",
        earshot::config::SIM_TOML.replace("tick_ms = 100", &format!("tick_ms = {tick_ms}"))
    );
    let cfg = Config::parse(&text, std::path::Path::new("tick.toml")).unwrap();
    assert_eq!(cfg.run.tick.as_millis() as u64, tick_ms);
    let settings = Settings::resolve(cfg).unwrap();
    let sim = rig::sim(&settings, WorldConfig::default(), 1, Clock::Virtual)
        .await
        .unwrap();
    let rt = sim.runtime.learn(settings.learning(NetKind::Reactive, 1));
    let tick = tick_ms as f64 / 1000.0;
    let (explore, recent, brief) = rt.lifecycle().unwrap().horizons_ticks();
    let c = rt.config();
    [
        rt.observer().window_ticks() as f64 * tick,
        explore as f64 * tick,
        recent as f64 * tick,
        brief as f64 * tick,
        c.hearing.hold_ticks as f64 * tick,
        c.memory_ticks as f64 * tick,
    ]
}

#[tokio::test(start_paused = true)]
async fn windows_and_horizons_are_the_same_seconds_at_any_tick_rate() {
    let fast = horizons_s(50).await;
    let slow = horizons_s(100).await;
    // observer window, least exploration, retrain window, brief exploration, inaudible
    // hold, memory: the config's 10 s, 180 s, 120 s, 10 s, 2 s and the loop's 2000 s.
    assert_eq!(slow, [10.0, 180.0, 120.0, 10.0, 2.0, 2000.0]);
    for (a, b) in fast.iter().zip(&slow) {
        assert!((a - b).abs() < 1e-9, "50 ms {fast:?} vs 100 ms {slow:?}");
    }
}

#[path = "support/bin.rs"]
mod bin;

use std::time::Duration;

use earshot::core::control::Controller;

/// Every other knob, in seconds, at a tick of `tick_ms`: the explorer's wall turn, hold and
/// stand; the least memory to train on and the readings' spacing (the training rules'
/// horizons and the memory network's window count readings); the ear watch's confirmation
/// and agreement; the frozen-odometry guard; the memory network's span of history.
async fn knobs_s(tick_ms: u64) -> Vec<(&'static str, f64)> {
    let tick = Duration::from_millis(tick_ms);
    let t = tick.as_secs_f64();
    let text = earshot::config::SIM_TOML.replace("tick_ms = 100", &format!("tick_ms = {tick_ms}"));
    let cfg = Config::parse(&format!("{text}\n"), std::path::Path::new("tick.toml")).unwrap();
    let settings = Settings::resolve(cfg).unwrap();
    let learning = settings.learning(NetKind::Memory, 1);
    let explorer = learning.explorer(1, tick);
    let sim = rig::sim(&settings, WorldConfig::default(), 1, Clock::Virtual)
        .await
        .unwrap();
    let rt = sim.runtime.learn(learning);
    let lc = rt.lifecycle().unwrap().config();
    let stride = lc.train.options.reading_stride;
    let watch = rt.config().ear_watch;
    let net = earshot::core::control::Neural::new(
        earshot::core::learn::ffnn::Ffnn::zeros(8, 8),
        NetKind::Memory,
        "m",
    )
    .reading_every(stride);
    vec![
        ("wall turn", explorer.wall_turn_ticks() as f64 * t),
        ("explorer hold", explorer.hold_ticks as f64 * t),
        ("explorer stand", explorer.stand_after_falling as f64 * t),
        ("least memory", lc.train.min_ticks as f64 * t),
        ("reading", stride as f64 * t),
        ("ear confirm", watch.confirm_ticks as f64 * t),
        ("ear agree", f64::from(watch.agree_ticks) * t),
        (
            "frozen odometry",
            earshot::daemon::sinks::FrozenOdometry::new(tick).limit_ticks() as f64 * t,
        ),
        ("memory window span", (net.history_len() - 1) as f64 * t),
    ]
}

#[tokio::test(start_paused = true)]
async fn every_knob_is_the_same_seconds_at_any_tick_rate() {
    let fast = knobs_s(50).await;
    let slow = knobs_s(100).await;
    let want = [3.0, 0.8, 0.5, 30.0, 0.1, 0.3, 0.2, 5.0, 0.3];
    for ((name, s), w) in slow.iter().zip(want) {
        assert!((s - w).abs() < 1e-9, "{name}: {s} s at 100 ms, not {w}");
    }
    for ((name, a), (_, b)) in fast.iter().zip(&slow) {
        assert!(
            (a - b).abs() < 1e-9,
            "{name}: {a} s at 50 ms, {b} s at 100 ms"
        );
    }
}

/// The training rules judge readings 0.1 s apart at any tick: a memory at 50 ms is two
/// memories of readings, interleaved, and its set is exactly theirs, joined.
#[test]
fn a_memory_at_50_ms_is_judged_as_its_two_interleaved_memories_of_readings() {
    use earshot::core::learn::train::{training_set, TrainConfig};
    let a: Vec<_> = common::explore(2000, 0.5, 4)
        .into_iter()
        .map(|t| t.sample)
        .collect();
    let b: Vec<_> = common::explore(2000, 0.5, 5)
        .into_iter()
        .map(|t| t.sample)
        .collect();
    let mut fifty = Vec::new();
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        for (j, s) in [x, y].into_iter().enumerate() {
            let mut s = *s;
            s.t = (2 * k + j) as f64 * 0.05;
            fifty.push(s);
        }
    }
    for kind in [NetKind::Reactive, NetKind::Memory] {
        let at_100 = TrainConfig::default()
            .at_tick(Duration::from_millis(100))
            .options;
        let at_50 = TrainConfig::default()
            .at_tick(Duration::from_millis(50))
            .options;
        assert_eq!((at_100.reading_stride, at_50.reading_stride), (1, 2));
        let (sa, sb) = (
            training_set(&a, kind, &at_100),
            training_set(&b, kind, &at_100),
        );
        let joined = training_set(&fifty, kind, &at_50);
        assert!(sa.stats.examples > 100, "{kind:?}: {:?}", sa.stats);
        assert_eq!(
            joined.stats.examples,
            sa.stats.examples + sb.stats.examples,
            "{kind:?}"
        );
        for i in 0..3 {
            assert_eq!(
                joined.stats.positives[i],
                sa.stats.positives[i] + sb.stats.positives[i],
                "{kind:?}"
            );
        }
        assert_eq!(
            joined.examples[..sa.examples.len()],
            sa.examples[..],
            "{kind:?}"
        );
    }
}

/// `train --max-s` bounds the seconds of memory trained on, whatever the memory's tick.
#[test]
fn train_max_s_counts_seconds_at_the_memorys_own_tick() {
    let dir = bin::tmp("tick-rate", "train");
    for (ms, used) in [(100u64, 1000u64), (50, 2000)] {
        let mut m = common::explore(3000, 0.5, 4);
        for (k, t) in m.iter_mut().enumerate() {
            t.sample.t = k as f64 * ms as f64 / 1000.0;
        }
        let memory = earshot::core::learn::memory::Memory::from_samples(
            m.iter().map(|t| t.sample).collect(),
        );
        let path = dir.join(format!("memory-{ms}.jsonl"));
        memory.save(&path).unwrap();
        let out = dir.join(format!("c-{ms}.json"));
        let r = bin::json(&[
            "train",
            "--memory",
            bin::arg(&path),
            "--kind",
            "reactive",
            "--max-s",
            "100",
            "--generations",
            "5",
            "--population",
            "20",
            "--restarts",
            "1",
            "--out",
            bin::arg(&out),
            "--json",
        ]);
        assert_eq!(r["ticks_used"].as_u64(), Some(used), "{ms} ms: {r}");
        let c: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(c["conditions"]["tick_ms"], ms.to_string(), "{c}");
        assert_eq!(c["options"]["reading_stride"], if ms == 50 { 2 } else { 1 });
    }
}
