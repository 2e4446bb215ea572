//! The same run at `tick_ms = 50` and `100`: the observer's window, the exploration and
//! the retrain horizons, the out-of-earshot hold and the memory span mean the same
//! seconds (they are set in seconds and turned into ticks once, by the loop's period).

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
