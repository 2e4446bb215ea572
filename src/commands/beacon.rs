//! `earshot beacon`: the leader's signal through a sound card, so that a leader robot, a
//! laptop or a person with a speaker can lead. The same generator as the simulated
//! leader's, at a mean-square level re full scale, on both channels.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use earshot_ears::{Playback, PlaybackConfig};
use earshot_sim::{Signal, SignalGen};
use serde::Serialize;

/// What `earshot beacon` plays.
#[derive(Debug, Clone)]
pub struct BeaconOptions {
    /// The output.
    pub playback: PlaybackConfig,
    /// The signal, and its name.
    pub signal: (Signal, String),
    /// The tone's frequency, Hz (for `tone` and the ±10 % `noise`).
    pub tone_hz: f64,
    /// Mean-square level re full scale, dB.
    pub level_db: f64,
    /// Play this long (`None`: until SIGINT, SIGTERM, SIGHUP or SIGQUIT).
    pub seconds: Option<f64>,
    /// Seed of the noise.
    pub seed: u64,
    /// One JSON object at the end.
    pub json: bool,
}

/// Allowed levels, dB re full scale (mean square): the beacon's bursts peak some 13 dB
/// above their mean square.
pub const LEVEL_RANGE_DB: (f64, f64) = (-60.0, -6.0);

/// What was played.
#[derive(Debug, Serialize)]
pub struct BeaconReport {
    /// The device.
    pub device: String,
    /// Its rate, Hz.
    pub sample_rate_hz: u32,
    /// The signal's name.
    pub signal: String,
    /// Mean-square level, dB re full scale.
    pub level_db: f64,
    /// Frames of the signal handed to the device.
    pub frames: u64,
    /// Seconds played (wall clock).
    pub seconds: f64,
    /// Samples clipped at full scale.
    pub clipped: u64,
}

/// Runs `earshot beacon`.
pub async fn beacon(opts: &BeaconOptions) -> Result<()> {
    let host = earshot_ears::cpal::default_host();
    let amp = 10f64.powf(opts.level_db / 20.0);
    let (signal, seed, tone, seconds) = (opts.signal.0, opts.seed, opts.tone_hz, opts.seconds);
    // Frames of the signal generated so far (after `--seconds` of them: silence).
    let played = Arc::new(AtomicU64::new(0));
    let counter = played.clone();
    // The generator runs at the rate the stream opened at.
    let play = Playback::open(&host, &opts.playback, |rate| {
        let mut gen = SignalGen::new(signal, rate, seed);
        let limit = seconds.map_or(u64::MAX, |s| (s * f64::from(rate)).round() as u64);
        let mut done = 0u64;
        move |block: &mut [f32]| {
            for frame in block.chunks_exact_mut(2) {
                let v = if done < limit {
                    done += 1;
                    (amp * gen.next(tone)) as f32
                } else {
                    0.0
                };
                frame[0] = v;
                frame[1] = v;
            }
            counter.store(done, Ordering::Relaxed);
        }
    })?;
    let rate = play.sample_rate_hz();
    if let Err(why) = signal.validate(rate) {
        bail!(
            "{} cannot be played at {rate} Hz: {why}; ask for a higher --rate",
            opts.signal.1
        );
    }
    if !opts.json {
        crate::errln!(
            "playing {} at {:.1} dB re full scale to {} ({} Hz); Ctrl-C to stop",
            opts.signal.1,
            opts.level_db,
            play.device(),
            rate
        );
    }
    let t0 = Instant::now();
    let interrupt = crate::daemon::event::shutdown_signal();
    tokio::pin!(interrupt);
    let end = opts
        .seconds
        .map(|s| tokio::time::Instant::now() + Duration::from_secs_f64(s));
    // Often enough that a device faster than real time (a file) is stopped soon after.
    let mut check = tokio::time::interval(Duration::from_millis(10));
    loop {
        tokio::select! {
            _ = check.tick() => {}
            _ = &mut interrupt => break,
        }
        if let Some(why) = play.failure() {
            bail!("the output stream to {} failed: {why}", play.device());
        }
        if end.is_some_and(|e| tokio::time::Instant::now() >= e) {
            break;
        }
        if let Some(s) = opts.seconds {
            // All of it handed over faster than real time: the device is no sound card (a
            // file) and nothing is left to hear; stop before it fills up with silence.
            let all = played.load(Ordering::Relaxed) >= (s * f64::from(rate)).round() as u64;
            if all && t0.elapsed().as_secs_f64() < s {
                break;
            }
        }
    }
    let report = BeaconReport {
        device: play.device().to_string(),
        sample_rate_hz: rate,
        signal: opts.signal.1.clone(),
        level_db: opts.level_db,
        frames: played.load(Ordering::Relaxed),
        seconds: t0.elapsed().as_secs_f64(),
        clipped: play.clipped(),
    };
    drop(play);
    if report.clipped > 0 {
        tracing::warn!(
            "{} samples clipped at full scale: lower --level-db",
            report.clipped
        );
    }
    if opts.json {
        crate::outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        crate::outln!(
            "played {} frames ({:.1} s) of {} to {}; {} samples clipped",
            report.frames,
            report.seconds,
            report.signal,
            report.device,
            report.clipped
        )?;
    }
    Ok(())
}
