//! The ears subcommands: `devices` (what can be heard and driven) and `listen` (a live
//! meter of the two ears, from a device or from the simulated world).

use std::io::IsTerminal;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use earshot_ears::{
    band::peak_hz, list_input_devices, BandConfig, Capture, CaptureConfig, Cue, Ears, PcmSource,
    READINGS,
};
use earshot_sim::{World, WorldConfig};
use serde::Serialize;
use tokio::time::Instant;

/// The simulated world's sample rate, as `listen --sim` hears it.
pub fn sim_rate_hz() -> u32 {
    WorldConfig::default().acoustics.sample_rate_hz
}

/// Parses `LOW..HIGH` (Hz).
pub fn parse_band(text: &str) -> Result<(f64, f64)> {
    let (lo, hi) = text
        .split_once("..")
        .with_context(|| format!("--band {text:?}: expected LOW..HIGH in Hz, e.g. 1800..2200"))?;
    let lo: f64 = lo
        .trim()
        .parse()
        .with_context(|| format!("--band {text:?}: bad LOW"))?;
    let hi: f64 = hi
        .trim()
        .parse()
        .with_context(|| format!("--band {text:?}: bad HIGH"))?;
    if !(lo >= 0.0 && hi > lo) {
        bail!("--band {text:?}: need 0 ≤ LOW < HIGH");
    }
    Ok((lo, hi))
}

#[derive(Serialize)]
struct DevicesReport {
    audio_host: String,
    audio_inputs: Vec<earshot_ears::DeviceInfo>,
    /// Output devices (for `earshot beacon`), as `id (description)`.
    audio_outputs: Vec<String>,
    serial_ports: Vec<String>,
}

/// `earshot devices`.
pub fn devices(json: bool) -> Result<()> {
    let host = earshot_ears::cpal::default_host();
    let report = DevicesReport {
        audio_host: host.id().name().to_string(),
        audio_inputs: list_input_devices(&host),
        audio_outputs: earshot_ears::list_output_devices(&host),
        serial_ports: earshot_base::transport::list_serial_ports(),
    };
    if json {
        crate::outln!("{}", serde_json::to_string(&report)?)?;
        return Ok(());
    }
    crate::outln!("audio inputs ({}):", report.audio_host)?;
    if report.audio_inputs.is_empty() {
        crate::outln!(
            "  none found (no sound card, or no permission: is the user in the `audio` group?)"
        )?;
    }
    for d in &report.audio_inputs {
        let rates: Vec<String> = d
            .rates_hz
            .iter()
            .map(|(a, b)| {
                if a == b {
                    format!("{a}")
                } else {
                    format!("{a}-{b}")
                }
            })
            .collect();
        crate::outln!(
            "  {}{}  \"{}\"  {} ch  {} Hz  {}",
            d.id,
            if d.default { " (default)" } else { "" },
            d.name,
            d.max_channels,
            rates.join(", "),
            d.formats.join(" ")
        )?;
    }
    crate::outln!("audio outputs (earshot beacon):")?;
    if report.audio_outputs.is_empty() {
        crate::outln!("  none found")?;
    }
    for d in &report.audio_outputs {
        crate::outln!("  {d}")?;
    }
    crate::outln!("serial ports:")?;
    if report.serial_ports.is_empty() {
        crate::outln!("  none found (USB adapters appear as /dev/ttyUSB* or /dev/serial/by-id/*)")?;
    }
    for p in &report.serial_ports {
        crate::outln!("  {p}")?;
    }
    Ok(())
}

/// Where `listen` hears from.
pub enum ListenSource {
    /// A cpal device.
    Device(CaptureConfig),
    /// The simulated world (default course, follower standing at its start).
    Sim,
}

/// One update of `listen --json`.
#[derive(Debug, Serialize)]
pub struct ListenUpdate {
    /// Seconds since listening began.
    pub t: f64,
    /// Left band level, dB.
    pub left_db: f64,
    /// Right band level, dB.
    pub right_db: f64,
    /// Every reading of the hearing ([`earshot_ears::READINGS`]) under its field:
    /// `balance_db`, `subband_balance_db`, `itd_ms` (GCC-PHAT over the update's frames,
    /// positive: left first), `onset_balance_db`, `onset_itd_ms` (after the latest onset).
    #[serde(flatten)]
    pub readings: std::collections::BTreeMap<&'static str, Option<f64>>,
    /// Onsets heard in this update.
    pub onsets: usize,
    /// Strongest frequency in the search range, Hz.
    pub peak_hz: Option<f64>,
    /// Frames averaged into this update.
    pub frames: usize,
    /// Frames the capture has lost so far (it fell behind).
    pub overruns: u64,
}

fn bar(db: f64, floor: f64) -> String {
    let width = 30usize;
    let filled = (((db - floor) / -floor).clamp(0.0, 1.0) * width as f64).round() as usize;
    format!("{}{}", "#".repeat(filled), ".".repeat(width - filled))
}

/// `earshot listen`: ~10 updates a second of per-ear band level, balance and peak.
pub async fn listen(
    source: ListenSource,
    band: (f64, f64),
    code: Option<u16>,
    seconds: Option<f64>,
    json: bool,
) -> Result<()> {
    let (pcm, _world): (Box<dyn PcmSource>, Option<World>) = match source {
        ListenSource::Device(cfg) => {
            let host = earshot_ears::cpal::default_host();
            (Box::new(Capture::open(&host, &cfg)?), None)
        }
        ListenSource::Sim => {
            let mut cfg = WorldConfig::default();
            // Listening for a code, the simulated leader plays it.
            if let Some(code) = code {
                cfg.acoustics.signal = earshot_sim::Signal::Code { code };
            }
            let world = World::new(
                cfg,
                earshot_base::profile::by_key("p3dx").context("p3dx profile")?,
                0,
            )?;
            (Box::new(world.ears()), Some(world))
        }
    };
    let rate = pcm.sample_rate_hz();
    let name = pcm.name();
    // Every cue the controllers could use, over each update's samples (~100 ms).
    let mut ears = Ears::new(pcm, BandConfig::for_band(rate, band))?;
    ears.listen_for_code(code)?;
    let all: Vec<Cue> = Cue::ALL
        .into_iter()
        .filter(|c| code.is_some() || !c.needs_code())
        .collect();
    ears.listen_for(&all)?;
    let search = (100.0, (f64::from(rate) / 2.0).min(10_000.0));
    if !json {
        crate::errln!(
            "listening to {name} at {rate} Hz, band {:.0}..{:.0} Hz; Ctrl-C to stop",
            band.0,
            band.1
        );
    }
    let tty = std::io::stdout().is_terminal() && !json;
    let t0 = Instant::now();
    let end = seconds.map(|s| t0 + Duration::from_secs_f64(s.max(0.0)));
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let interrupt = crate::daemon::event::shutdown_signal();
    tokio::pin!(interrupt);
    let mut last_audio = Instant::now();
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = &mut interrupt => break,
        }
        if end.is_some_and(|e| Instant::now() >= e) {
            break;
        }
        // What the source has now, at most a second of it; the hearing restarts at a gap.
        let c = ears.poll()?.cues;
        if c.frames == 0 {
            let quiet = last_audio.elapsed();
            if quiet > Duration::from_secs(1) && !json {
                crate::errln!("no audio from {name} for {:.1} s", quiet.as_secs_f64());
                last_audio = Instant::now();
            }
            continue;
        }
        last_audio = Instant::now();
        let peak = ears.meter().spectrum().and_then(|(sl, sr)| {
            let sum: Vec<f32> = sl.iter().zip(sr).map(|(a, b)| a + b).collect();
            peak_hz(&sum, ears.meter().bin_hz(1), search.0, search.1)
        });
        let u = ListenUpdate {
            t: t0.elapsed().as_secs_f64(),
            left_db: c.left_db,
            right_db: c.right_db,
            readings: READINGS.iter().map(|r| (r.field, (r.get)(&c))).collect(),
            onsets: c.onsets,
            peak_hz: peak,
            frames: c.frames,
            overruns: ears.overruns(),
        };
        if json {
            crate::outln!("{}", serde_json::to_string(&u)?)?;
        } else {
            let readings: Vec<String> = READINGS
                .iter()
                .map(|r| {
                    let (label, unit) = r.label.split_once(' ').unwrap_or((r.label, ""));
                    match u.readings.get(r.field).copied().flatten() {
                        Some(v) => format!("{label} {v:+5.2} {unit}"),
                        None => format!("{label}     - {unit}"),
                    }
                })
                .collect();
            let line = format!(
                "t {:6.1} s  L {:6.1} dB {}  R {:6.1} dB {}  {}  peak {}  overruns {}",
                u.t,
                u.left_db,
                bar(u.left_db, -90.0),
                u.right_db,
                bar(u.right_db, -90.0),
                readings.join("  "),
                u.peak_hz
                    .map(|p| format!("{p:7.1} Hz"))
                    .unwrap_or_else(|| "      - Hz".into()),
                u.overruns
            );
            if tty {
                crate::out!("\r{line}")?;
            } else {
                crate::outln!("{line}")?;
            }
        }
    }
    if tty {
        crate::outln!()?;
    }
    Ok(())
}
