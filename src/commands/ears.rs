//! The ears subcommands: `devices` (what can be heard and driven) and `listen` (a live
//! meter of the two ears, from a device or from the simulated world).

use std::io::{IsTerminal, Write};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use earshot_ears::{
    band::peak_hz, list_input_devices, BandConfig, Capture, CaptureConfig, Ears, PcmSource,
};
use earshot_sim::{World, WorldConfig};
use serde::Serialize;
use tokio::time::Instant;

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
    serial_ports: Vec<String>,
}

/// `earshot devices`.
pub fn devices(json: bool) -> Result<()> {
    let host = earshot_ears::cpal::default_host();
    let report = DevicesReport {
        audio_host: host.id().name().to_string(),
        audio_inputs: list_input_devices(&host),
        serial_ports: earshot_base::transport::list_serial_ports(),
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("audio inputs ({}):", report.audio_host);
    if report.audio_inputs.is_empty() {
        println!(
            "  none found (no sound card, or no permission: is the user in the `audio` group?)"
        );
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
        println!(
            "  {}{}  \"{}\"  {} ch  {} Hz  {}",
            d.id,
            if d.default { " (default)" } else { "" },
            d.name,
            d.max_channels,
            rates.join(", "),
            d.formats.join(" ")
        );
    }
    println!("serial ports:");
    if report.serial_ports.is_empty() {
        println!("  none found (USB adapters appear as /dev/ttyUSB* or /dev/serial/by-id/*)");
    }
    for p in &report.serial_ports {
        println!("  {p}");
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
    /// Left minus right, dB.
    pub balance_db: f64,
    /// Strongest frequency in the search range, Hz.
    pub peak_hz: Option<f64>,
    /// Frames averaged into this update.
    pub frames: usize,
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
    seconds: Option<f64>,
    json: bool,
) -> Result<()> {
    let (pcm, _world): (Box<dyn PcmSource>, Option<World>) = match source {
        ListenSource::Device(cfg) => {
            let host = earshot_ears::cpal::default_host();
            (Box::new(Capture::open(&host, &cfg)?), None)
        }
        ListenSource::Sim => {
            let world = World::new(
                WorldConfig::default(),
                earshot_base::profile::by_key("p3dx").context("p3dx profile")?,
                0,
            )?;
            (Box::new(world.ears()), Some(world))
        }
    };
    let rate = pcm.sample_rate_hz();
    let name = pcm.name();
    let cfg = BandConfig {
        band_low_hz: band.0,
        band_high_hz: band.1,
        ..BandConfig::around(rate, (band.0 + band.1) / 2.0)
    };
    let mut ears = Ears::new(pcm, cfg)?;
    ears.meter_mut().keep_spectrum(true);
    let search = (100.0, (f64::from(rate) / 2.0).min(10_000.0));
    if !json {
        eprintln!(
            "listening to {name} at {rate} Hz, band {:.0}..{:.0} Hz; Ctrl-C to stop",
            band.0, band.1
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
    let mut out = std::io::stdout();
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = &mut interrupt => break,
        }
        if end.is_some_and(|e| Instant::now() >= e) {
            break;
        }
        let frames = ears.poll()?;
        if frames.is_empty() {
            let quiet = last_audio.elapsed();
            if quiet > Duration::from_secs(1) && !json {
                eprintln!("no audio from {name} for {:.1} s", quiet.as_secs_f64());
                last_audio = Instant::now();
            }
            continue;
        }
        last_audio = Instant::now();
        let n = frames.len();
        let l = frames.iter().map(|f| f.left).sum::<f64>() / n as f64;
        let r = frames.iter().map(|f| f.right).sum::<f64>() / n as f64;
        let peak = ears.meter().spectrum().and_then(|(sl, sr)| {
            let sum: Vec<f32> = sl.iter().zip(sr).map(|(a, b)| a + b).collect();
            peak_hz(&sum, ears.meter().bin_hz(1), search.0, search.1)
        });
        let u = ListenUpdate {
            t: t0.elapsed().as_secs_f64(),
            left_db: earshot_ears::power_db(l),
            right_db: earshot_ears::power_db(r),
            balance_db: earshot_ears::power_db(l) - earshot_ears::power_db(r),
            peak_hz: peak,
            frames: n,
        };
        if json {
            writeln!(out, "{}", serde_json::to_string(&u)?)?;
        } else {
            let line = format!(
                "t {:6.1} s  L {:6.1} dB {}  R {:6.1} dB {}  bal {:+5.1} dB  peak {}",
                u.t,
                u.left_db,
                bar(u.left_db, -90.0),
                u.right_db,
                bar(u.right_db, -90.0),
                u.balance_db,
                u.peak_hz
                    .map(|p| format!("{p:7.1} Hz"))
                    .unwrap_or_else(|| "      - Hz".into())
            );
            if tty {
                write!(out, "\r{line}")?;
            } else {
                writeln!(out, "{line}")?;
            }
        }
        out.flush()?;
    }
    if tty {
        writeln!(out)?;
    }
    Ok(())
}
