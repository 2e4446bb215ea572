//! `earshot calibrate`: once per robot, measure the ears and write the profile the daemon
//! applies — noise floor, the leader's tone and band, each ear's gain and the wiring (from a
//! 360° turn in place), and the levels at the ends of the following band.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use earshot_base::Client;
use earshot_ears::{power_db, BandConfig, Ears};
use earshot_sim::{LeaderPath, WorldConfig};
use serde::Serialize;

use crate::config::{Config, EarsSource, Settings};
use crate::core::hearing::Normalizer;
use crate::daemon::event::{Event, Ticker};
use crate::daemon::rig;
use crate::store::calibration::Calibration;

/// What the command prints with `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Each ear's band noise floor, dB.
    pub noise_floor_db: [f64; 2],
    /// Each ear's noise spread (standard deviation), dB.
    pub noise_spread_db: [f64; 2],
    /// The leader's signal the profile is made for (`[leader] signal`).
    pub signal: String,
    /// The band the ears will listen to, Hz.
    pub band_hz: [f64; 2],
    /// How the band was found: `peak ±5 %` (the tone) or `spectrum ≥ 10 dB over the noise`
    /// (a band signal, checked against its nominal band).
    pub band_method: String,
    /// The band the signal plays, Hz (`None` for the tone: its frequency is what is found).
    pub nominal_band_hz: Option<[f64; 2]>,
    /// The strongest frequency of the leader's spectrum (the tone), Hz.
    pub peak_hz: f64,
    /// The leader's level in the band above the noise floor there, dB.
    pub snr_db: f64,
    /// Gain corrections that balance the ears, dB.
    pub gain_db: [f64; 2],
    /// The channels are wired the other way round.
    pub swapped: bool,
    /// Heading of equal levels relative to the start (the leader ahead), deg.
    pub balance_heading_deg: f64,
    /// R² of the balance fit.
    pub fit_r2: f64,
    /// Normalized levels at the near and far ends of the following band.
    pub range_levels: [f64; 2],
    /// What the turn's and the range's levels are: `band` (the band's power, the room's
    /// total field), or `code N` (listening for the leader's code N: its direct sound's, as
    /// the daemon will hear ML and MR).
    pub levels: String,
    /// Each cue the config uses (`[ears] cues`), fitted over the 360° turn as the levels'
    /// balance is.
    pub cues: std::collections::BTreeMap<String, CueFit>,
    /// The profile written.
    pub out: String,
}

/// A cue over the 360° turn: y ≈ a + c·cos b + s·sin b of the leader's bearing b.
#[derive(Debug, Clone, Serialize)]
pub struct CueFit {
    /// R² of the fit (how much of the cue the bearing explains).
    pub fit_r2: f64,
    /// The cue says the channels are crossed (its sine term negative: louder, or earlier,
    /// on the right with the leader on the left).
    pub swapped: bool,
    /// It says what the levels' balance says about the wiring.
    pub agrees: bool,
    /// Ticks with a value (an onset cue holds between a beacon's bursts; none before the
    /// first).
    pub ticks: usize,
}

/// Where the ears and the base come from.
struct Rig {
    quiet: bool,
    ears: Ears,
    peak: std::sync::Arc<std::sync::atomic::AtomicU32>,
    client: Client,
    _world: Option<earshot_sim::World>,
    _base_emulator: Option<(earshot_sim::Emulator, earshot_sim::PtyServer)>,
    device: String,
    rate: u32,
    tick: Duration,
    /// While set, every tick's cues are logged too, with the robot's yaw.
    log_cues: bool,
    cue_log: Vec<(f64, earshot_ears::TickCues)>,
}

/// Passes samples through, keeping the largest |sample| seen: clipping makes every level
/// and the balance fit wrong, so the calibration refuses it.
struct PeakTap {
    inner: Box<dyn earshot_ears::PcmSource>,
    peak: std::sync::Arc<std::sync::atomic::AtomicU32>,
}

impl earshot_ears::PcmSource for PeakTap {
    fn sample_rate_hz(&self) -> u32 {
        self.inner.sample_rate_hz()
    }

    fn name(&self) -> String {
        self.inner.name()
    }

    fn pull(
        &mut self,
        max_frames: usize,
        out: &mut Vec<f32>,
    ) -> Result<usize, earshot_ears::EarsError> {
        let start = out.len();
        let n = self.inner.pull(max_frames, out)?;
        let m = out[start..].iter().fold(0.0f32, |m, x| m.max(x.abs()));
        self.peak
            .fetch_max(m.to_bits(), std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
}

/// Turn rate of the balance step, rad/s.
const TURN_RAD_S: f64 = 0.5;

impl Rig {
    /// The ears listen for the leader's code (from the turn on, when the config says so).
    fn code_levels(&self) -> bool {
        self.ears.hearing().code().is_some()
    }

    /// Per-ear band power (mean square) over `secs`, from the spectrum, with the robot
    /// commanded to (`v`, `w`) every tick; also the poses seen and the loudest sample.
    async fn listen(
        &mut self,
        secs: f64,
        band: (f64, f64),
        v: f64,
        w: f64,
    ) -> Result<Vec<(f64, f64, f64)>> {
        let mut out = Vec::new();
        let mut ticker = Ticker::new(self.tick).until(Duration::from_secs_f64(secs));
        let bar = self.bar((secs / self.tick.as_secs_f64()) as u64);
        // Every frame of the tick counts (a beacon's bursts are shorter than a tick): the
        // frames from before this step do not.
        self.ears.meter_mut().take_mean_spectrum();
        while let Event::Tick { .. } = ticker.next().await {
            bar.inc(1);
            self.client.set_velocity(v, w).await?;
            let cues = self.ears.poll().context("the ears failed")?.cues;
            let bin = self.ears.meter().bin_hz(1);
            let Some((l, r, _)) = self.ears.meter_mut().take_mean_spectrum() else {
                continue;
            };
            let sum = |s: &[f32]| -> f64 {
                s.iter()
                    .enumerate()
                    .filter(|(k, _)| {
                        let f = *k as f64 * bin;
                        f >= band.0 && f <= band.1
                    })
                    .map(|(_, p)| f64::from(*p))
                    .sum()
            };
            let yaw = self.client.status().robot.pose.yaw_rad;
            // Listening for the leader's code, the levels are its direct sound's (ticks it
            // is not heard are left out), not the band's power.
            match (self.code_levels(), cues.code) {
                (false, _) => out.push((yaw, sum(&l), sum(&r))),
                (true, Some(c)) => out.push((
                    yaw,
                    10f64.powf(c.left_db / 10.0),
                    10f64.powf(c.right_db / 10.0),
                )),
                (true, None) => {}
            }
            if self.log_cues {
                self.cue_log.push((yaw, cues));
            }
        }
        bar.finish_and_clear();
        Ok(out)
    }

    /// A progress bar over `ticks` (hidden with --json, and when stderr is not a terminal).
    fn bar(&self, ticks: u64) -> indicatif::ProgressBar {
        if self.quiet {
            return indicatif::ProgressBar::hidden();
        }
        let b = indicatif::ProgressBar::new(ticks);
        b.set_style(
            indicatif::ProgressStyle::with_template("  [{bar:40}] {percent:>3}%")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    }

    /// Fails if any sample so far reached full scale.
    fn check_clipping(&self) -> Result<()> {
        let peak = f32::from_bits(self.peak.load(std::sync::atomic::Ordering::Relaxed));
        if peak >= 0.999 {
            bail!(
                "the input clips (peak {peak:.3} of full scale): lower the capture gain (e.g. in \
                 alsamixer) or move the leader back, then calibrate again"
            );
        }
        Ok(())
    }

    /// The mean power spectrum of both ears (summed) over every frame of `secs`.
    async fn spectrum(&mut self, secs: f64) -> Result<Vec<f32>> {
        let mut acc: Vec<f32> = Vec::new();
        let mut frames = 0usize;
        let mut ticker = Ticker::new(self.tick).until(Duration::from_secs_f64(secs));
        self.ears.meter_mut().take_mean_spectrum();
        while let Event::Tick { .. } = ticker.next().await {
            self.client.set_velocity(0.0, 0.0).await?;
            self.ears.poll().context("the ears failed")?;
            if let Some((l, r, n)) = self.ears.meter_mut().take_mean_spectrum() {
                if acc.is_empty() {
                    acc = vec![0.0; l.len()];
                }
                for (a, (x, y)) in acc.iter_mut().zip(l.iter().zip(&r)) {
                    *a += (x + y) * n as f32;
                }
                frames += n;
            }
        }
        for a in &mut acc {
            *a /= frames.max(1) as f32;
        }
        Ok(acc)
    }
}

fn mean_db(xs: &[f64]) -> f64 {
    power_db(xs.iter().sum::<f64>() / xs.len().max(1) as f64)
}

fn spread_db(xs: &[f64]) -> f64 {
    let db: Vec<f64> = xs.iter().map(|x| power_db(*x)).collect();
    let m = db.iter().sum::<f64>() / db.len().max(1) as f64;
    (db.iter().map(|d| (d - m).powi(2)).sum::<f64>() / db.len().max(1) as f64).sqrt()
}

/// Least squares of y ≈ a + c·cos θ + s·sin θ; returns (a, c, s, R²).
fn fit_harmonic(pts: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    // Normal equations M·x = b, solved by Cramer's rule (3×3).
    let mut m = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for &(th, y) in pts {
        let x = [1.0, th.cos(), th.sin()];
        for i in 0..3 {
            b[i] += x[i] * y;
            for j in 0..3 {
                m[i][j] += x[i] * x[j];
            }
        }
    }
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(&m);
    let mut sol = [0.0f64; 3];
    if d.abs() > 1e-12 {
        for (k, v) in sol.iter_mut().enumerate() {
            let mut mk = m;
            for i in 0..3 {
                mk[i][k] = b[i];
            }
            *v = det(&mk) / d;
        }
    }
    let mean = pts.iter().map(|p| p.1).sum::<f64>() / pts.len().max(1) as f64;
    let (mut ss_res, mut ss_tot) = (0.0, 0.0);
    for &(th, y) in pts {
        let f = sol[0] + sol[1] * th.cos() + sol[2] * th.sin();
        ss_res += (y - f).powi(2);
        ss_tot += (y - mean).powi(2);
    }
    let r2 = if ss_tot > 0.0 {
        1.0 - ss_res / ss_tot
    } else {
        0.0
    };
    (sol[0], sol[1], sol[2], r2)
}

/// Each of `wanted`'s cues over one revolution from `yaw0` (the leader ahead at the
/// start), fitted against the leader's bearing as the levels' balance is; `swapped` is
/// what the levels say of the wiring.
fn cue_fits(
    wanted: &[crate::core::action::Cue],
    log: &[(f64, earshot_ears::TickCues)],
    yaw0: f64,
    swapped: bool,
) -> std::collections::BTreeMap<String, CueFit> {
    wanted
        .iter()
        .map(|&cue| {
            let pts: Vec<(f64, f64)> = log
                .iter()
                .filter(|(y, _)| (y - yaw0).abs() < 2.0 * std::f64::consts::PI)
                .filter_map(|(y, t)| {
                    cue.value(t)
                        .filter(|v| v.is_finite())
                        .map(|v| (-(y - yaw0), v))
                })
                .collect();
            let (_, _, s, r2) = fit_harmonic(&pts);
            let says = s < 0.0;
            (
                cue.name().to_string(),
                CueFit {
                    fit_r2: r2,
                    swapped: says,
                    agrees: says == swapped,
                    ticks: pts.len(),
                },
            )
        })
        .collect()
}

/// How far above the noise floor's spectrum a band signal's must stand to count as its
/// band, dB.
const BAND_MARGIN_DB: f64 = 10.0;
/// How far each edge of the band found may lie from the signal's nominal edge, as a share
/// of the nominal width: beyond it the leader plays something else, or a microphone cuts
/// the band.
const BAND_TOLERANCE: f64 = 0.15;

/// A band signal's band: where the leader's mean spectrum `spec` stands
/// [`BAND_MARGIN_DB`] over the noise's `noise` and within 10 dB of its own median level
/// (a room's response tilts and dips it by several dB across the band; the window's skirts
/// stand far lower), smoothed over 50 Hz and across dips up to 300 Hz wide, checked against
/// the signal's nominal band `nominal`.
fn signal_band(
    spec: &[f32],
    noise: &[f32],
    bin_hz: f64,
    search: (f64, f64),
    nominal: (f64, f64),
    name: &str,
) -> Result<(f64, f64)> {
    let search = earshot_ears::band::BandSearch {
        within_hz: search,
        margin_db: BAND_MARGIN_DB,
        edge_db: 10.0,
        smooth_hz: 50.0,
        gap_hz: 300.0,
    };
    let found =
        earshot_ears::band::occupied_band(spec, noise, bin_hz, &search).with_context(|| {
            format!(
            "no signal found: nothing between {:.0} and {:.0} Hz stands {BAND_MARGIN_DB} dB above \
             the noise floor; is the leader playing its {name} signal, within a few metres?",
            search.within_hz.0, search.within_hz.1
        )
        })?;
    let tol = BAND_TOLERANCE * (nominal.1 - nominal.0);
    if (found.0 - nominal.0).abs() > tol || (found.1 - nominal.1).abs() > tol {
        bail!(
            "the leader's sound stands above the noise from {:.0} to {:.0} Hz, but `[leader] \
             signal = \"{name}\"` plays {:.0}–{:.0} Hz (each edge may differ by {tol:.0} Hz): \
             the leader plays something else, or a microphone cuts the band; check the \
             leader's signal and the microphones, then calibrate again",
            found.0,
            found.1,
            nominal.0,
            nominal.1
        );
    }
    Ok(found)
}

/// The simulated rig: the leader standing 1.5 m ahead, the robot in place; in `[world]`
/// the ears' faults. Silent for the first `quiet_s` (the operator's "keep the leader quiet").
async fn sim_rig(cfg: &Config, quiet_s: f64, fast: bool) -> Result<Rig> {
    let mut world_cfg = WorldConfig {
        leader: LeaderPath::Stationary {
            x_m: 1.5,
            y_m: 0.0,
            yaw_deg: 0.0,
        },
        follower_start: Some((0.0, 0.0, 0.0)),
        ..WorldConfig::default()
    };
    world_cfg = crate::config::apply_world_knobs(cfg, world_cfg);
    world_cfg.acoustics.seed = cfg.world.seed;
    let level = world_cfg.acoustics.source_level_db;
    world_cfg.acoustics.source_level_db = -300.0;
    world_cfg.schedule.push(earshot_sim::Scheduled {
        at_s: quiet_s,
        change: earshot_sim::Change::SourceLevelDb { db: level },
    });
    let p = earshot_base::profile::by_key("p3dx").context("p3dx")?;
    let world = earshot_sim::World::new(world_cfg, p, cfg.world.seed)?;
    if cfg.world.estop_pressed {
        world.emulator().set_conditions(earshot_sim::Conditions {
            estop_button: true,
            ..Default::default()
        });
    }
    let endpoint = if fast {
        earshot_base::Endpoint::Pipe {
            name: "simulated robot".into(),
            connect: world.emulator().pipe_connector(),
        }
    } else {
        bail!("calibrating the simulated robot runs in virtual time: add --fast")
    };
    let client = Client::connect(cfg.base.client_config(endpoint)).await?;
    let pcm = rig::sim_pcm(cfg, &world);
    let device = earshot_ears::PcmSource::name(&*pcm);
    let peak = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let pcm = Box::new(PeakTap {
        inner: pcm,
        peak: peak.clone(),
    });
    let mut ears = Ears::new(pcm, BandConfig::around(48_000, 2000.0))?;
    ears.meter_mut().keep_spectrum_mean(true);
    Ok(Rig {
        quiet: false,
        ears,
        peak,
        client,
        _world: Some(world),
        _base_emulator: None,
        device,
        rate: 48_000,
        tick: cfg.run.tick,
        log_cues: false,
        cue_log: Vec::new(),
    })
}

/// The robot's rig: its sound card (opened first: a missing device fails before the base is
/// touched) and its base.
async fn hw_rig(cfg: &Config, device: &Option<String>) -> Result<Rig> {
    let capture = rig::open_capture(cfg, device)?;
    let rate = earshot_ears::PcmSource::sample_rate_hz(&capture);
    let peak = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let pcm = Box::new(PeakTap {
        inner: Box::new(capture),
        peak: peak.clone(),
    });
    let mut ears = Ears::new(pcm, BandConfig::around(rate, 2000.0))?;
    ears.meter_mut().keep_spectrum_mean(true);
    let base = rig::connect_base(&cfg.base, &cfg.emulator).await?;
    Ok(Rig {
        quiet: false,
        ears,
        peak,
        client: base.client,
        _world: None,
        _base_emulator: base.emulator,
        device: device.clone().unwrap_or_else(|| "default".into()),
        rate,
        tick: cfg.run.tick,
        log_cues: false,
        cue_log: Vec::new(),
    })
}

fn say(json: bool, text: &str) {
    if !json {
        crate::errln!("{text}");
    }
}

fn ask(yes: bool, text: &str) -> Result<()> {
    if yes {
        return Ok(());
    }
    crate::errln!("{text} Press Enter when ready.");
    let mut line = String::new();
    std::io::stdin()
        .read_line(&mut line)
        .context("reading the operator's Enter")?;
    Ok(())
}

/// Runs the calibration; writes the profile to `out`.
pub async fn calibrate(
    settings: &Settings,
    out: &Path,
    yes: bool,
    json: bool,
    fast: bool,
) -> Result<Report> {
    let cfg = &settings.config;
    // A band signal's band is where it stands above the noise: the noise's spectrum is
    // measured too, in a longer quiet.
    let signal = cfg.leader.signal;
    let nominal = (signal != earshot_sim::Signal::Tone).then(|| signal.band_hz(cfg.world.tone_hz));
    let quiet_s = if nominal.is_some() { 4.5 } else { 3.0 };
    // `resolve` has matched --fast to the ears (virtual time for the simulated robot only).
    let mut rig = match &cfg.ears.source {
        EarsSource::Sim => sim_rig(cfg, quiet_s, fast).await?,
        EarsSource::Cpal(device) => hw_rig(cfg, device).await?,
        // Refused by `resolve` (exit 2), named again for a caller that built its own.
        EarsSource::Virtual => anyhow::bail!(
            "a virtual leader's ears need no calibration: their scale is the simulated world's"
        ),
    };
    rig.quiet = json;
    ask(yes, "Step 1/4, noise floor: keep the leader silent.")?;
    say(
        json,
        "step 1/4: measuring the noise floor (3 s, leader silent)",
    );
    let wide = (300.0, (f64::from(rig.rate) / 2.0 - 200.0).min(8000.0));
    let noise = rig.listen(2.8, wide, 0.0, 0.0).await?;
    let noise_spectrum = match nominal {
        Some(_) => Some(rig.spectrum(1.4).await?),
        None => None,
    };
    let what = if nominal.is_some() { "signal" } else { "tone" };
    ask(
        yes,
        &format!(
            "Step 2/4, the {what}: let the leader play its {} signal, 1.5 m ahead of the robot.",
            cfg.leader.signal_name
        ),
    )?;
    // Let the signal start (the simulated leader's schedule, the operator's hand) first.
    rig.listen(0.4, wide, 0.0, 0.0).await?;
    say(
        json,
        &format!("step 2/4: finding the leader's {what} (2 s)"),
    );
    let spec = rig.spectrum(2.0).await?;
    let bin = rig.ears.meter().bin_hz(1);
    let peak = earshot_ears::band::peak_hz(&spec, bin, wide.0, wide.1)
        .context("no spectrum from the ears")?;
    let (band, band_method) = match (nominal, &noise_spectrum) {
        (Some(nom), Some(ns)) => (
            signal_band(&spec, ns, bin, wide, nom, &cfg.leader.signal_name)?,
            format!("spectrum ≥ {BAND_MARGIN_DB} dB over the noise"),
        ),
        _ => ((peak * 0.95, peak * 1.05), "peak ±5 %".to_string()),
    };
    let noise_in_band: Vec<(f64, f64)> = {
        // The noise floor in the band found (the wide-band figures are the noise's share).
        let share = (band.1 - band.0) / (wide.1 - wide.0);
        noise
            .iter()
            .map(|(_, l, r)| (l * share, r * share))
            .collect()
    };
    let nl: Vec<f64> = noise_in_band.iter().map(|p| p.0).collect();
    let nr: Vec<f64> = noise_in_band.iter().map(|p| p.1).collect();
    let noise_floor = [mean_db(&nl), mean_db(&nr)];
    let tone = rig.listen(1.0, band, 0.0, 0.0).await?;
    let tl: Vec<f64> = tone.iter().map(|p| p.1).collect();
    let tr: Vec<f64> = tone.iter().map(|p| p.2).collect();
    let snr = (mean_db(&tl).max(mean_db(&tr))) - noise_floor[0].max(noise_floor[1]);
    if snr < 6.0 {
        bail!(
            "no tone found: the strongest sound between {:.0} and {:.0} Hz ({peak:.0} Hz) is only \
             {snr:.1} dB above the noise floor; is the leader sounding, within a few metres?",
            wide.0,
            wide.1
        );
    }
    if snr < 15.0 {
        bail!(
            "the {what} at {:.0}–{:.0} Hz is too weak: {snr:.1} dB above the noise floor (at \
             least 15 dB needed); bring the leader closer or make it louder",
            band.0,
            band.1
        );
    }
    ask(
        yes,
        "Step 3/4, balance: the robot turns in place once; keep clear.",
    )?;
    say(json, "step 3/4: turning 360° in place, recording both ears");
    let yaw0 = rig.client.status().robot.pose.yaw_rad;
    let turn_s = 2.0 * std::f64::consts::PI / TURN_RAD_S + 1.0;
    // The cues the config uses are heard over the turn too, in the band just found.
    if !cfg.ears.cues.is_empty() {
        rig.ears
            .retune(BandConfig::for_band(rig.rate, band))
            .and_then(|()| rig.ears.listen_for(&cfg.ears.cues))
            .context("the cue meters")?;
        rig.ears.meter_mut().keep_spectrum_mean(true);
        rig.log_cues = true;
    }
    // Listening for the leader's code, the daemon's ML and MR are its direct sound's levels:
    // the turn and the range are measured in them (the band's power, the room's total
    // field, reads louder than the direct sound by the room's reverberation, and a fan's
    // or a voice's sound counts in it).
    if let Some(code) = cfg.ears.listen_for {
        rig.ears
            .listen_for_code(Some(code))
            .context("the code's matched filter")?;
    }
    let turn = rig.listen(turn_s, band, 0.0, TURN_RAD_S).await?;
    let expected = (turn_s / rig.tick.as_secs_f64()) as usize;
    if let (Some(code), true) = (cfg.ears.listen_for, turn.len() < expected / 2) {
        bail!(
            "the leader's code {code} was heard on only {} of the turn's {expected} ticks: does the leader play code {code} (`earshot beacon --signal code --code {code}`), 1.5 m ahead?",
            turn.len()
        );
    }
    rig.log_cues = false;
    let cue_log = std::mem::take(&mut rig.cue_log);
    rig.listen(1.0, band, 0.0, 0.0).await?;
    let turned = rig.client.status().robot.pose.yaw_rad - yaw0;
    if turned.abs() < 1.75 * std::f64::consts::PI {
        bail!(
            "the robot did not turn: odometry changed by {:.0}° of the 360° asked; are the \
             motors enabled and the E-stop released?",
            turned.to_degrees()
        );
    }
    // Bearing of the leader relative to the nose (it stood ahead at the start), over exactly
    // one revolution, so every bearing counts once in the means.
    let one_turn: Vec<&(f64, f64, f64)> = turn
        .iter()
        .filter(|(y, _, _)| (y - yaw0).abs() < 2.0 * std::f64::consts::PI)
        .collect();
    let pts_l: Vec<(f64, f64)> = one_turn
        .iter()
        .map(|(y, l, _)| (-(y - yaw0), power_db(*l)))
        .collect();
    let pts_r: Vec<(f64, f64)> = one_turn
        .iter()
        .map(|(y, _, r)| (-(y - yaw0), power_db(*r)))
        .collect();
    // Each ear's level over the revolution as the mean of its linear power: the cardioid
    // nulls, near the noise floor, would bias a mean of dB values toward the quieter ear.
    let al = mean_db(&one_turn.iter().map(|p| p.1).collect::<Vec<_>>());
    let ar = mean_db(&one_turn.iter().map(|p| p.2).collect::<Vec<_>>());
    let diff: Vec<(f64, f64)> = pts_l
        .iter()
        .zip(&pts_r)
        .map(|(l, r)| (l.0, l.1 - r.1))
        .collect();
    let (_, dc, ds, r2) = fit_harmonic(&diff);
    // L − R ≈ d0 + dc·cos b + ds·sin b: the left ear should be louder with the leader on the
    // left (b = +90°), i.e. ds > 0; negative means the channels are crossed.
    let swapped = ds < 0.0;
    let cues = cue_fits(&cfg.ears.cues, &cue_log, yaw0, swapped);
    for (name, fit) in &cues {
        if !fit.agrees {
            tracing::warn!(
                "the {name} cue says the channels are {}crossed, the levels that they are \
                 {}: check the microphones' placement (fit R² {:.2})",
                if fit.swapped { "" } else { "not " },
                if swapped { "" } else { "not" },
                fit.fit_r2
            );
        }
    }
    // After the gain correction L − R ≈ A·cos(b − φ): equal at b = φ ± 90°; the one nearer
    // the front is the ears' axis.
    let phi = ds.atan2(dc);
    let balance_heading = [
        phi + std::f64::consts::FRAC_PI_2,
        phi - std::f64::consts::FRAC_PI_2,
    ]
    .iter()
    .map(|b| earshot_base::state::wrap_pi(*b))
    .min_by(|a, b| a.abs().total_cmp(&b.abs()))
    .unwrap_or(0.0)
    .to_degrees();
    // The quieter ear is raised to the louder one, in the channels as the daemon will read
    // them (crossed ones swapped back first).
    let (el, er) = if swapped { (ar, al) } else { (al, ar) };
    let gain = if er >= el {
        [er - el, 0.0]
    } else {
        [0.0, el - er]
    };
    ask(yes, "Step 4/4, range: the robot backs away to the far end of the following band and comes back.")?;
    say(json, "step 4/4: the levels at 1 m and 3 m");
    // The leader is 1.5 m ahead: back off 1.5 m (to 3 m), listen, come forward 2 m (to 1 m).
    // The band's levels are taken over the last ticks of each move; the code's once the
    // robot stands at each end: its matched filter folds 256 ms, over which a range
    // changing at 0.3 m/s moves the arrival by 11 samples and the fold loses its top band.
    let tail = |pts: &[(f64, f64, f64)]| -> Vec<f64> {
        pts.iter().rev().take(5).map(|p| p.1.max(p.2)).collect()
    };
    let far = rig.listen(5.0, band, -0.3, 0.0).await?;
    let far_still = rig.listen(1.0, band, 0.0, 0.0).await?;
    let near = rig.listen(6.667, band, 0.3, 0.0).await?;
    let (far_tail, near_tail) = if rig.code_levels() {
        let near_still = rig.listen(1.0, band, 0.0, 0.0).await?;
        (tail(&far_still), tail(&near_still))
    } else {
        (tail(&far), tail(&near))
    };
    if far_tail.is_empty() || near_tail.is_empty() {
        bail!(
            "the leader's code was not heard at the {} end of the range: keep it playing, in line with the robot, until the calibration ends",
            if far_tail.is_empty() { "far" } else { "near" }
        );
    }
    rig.client.stop().await?;
    rig.check_clipping()?;
    let (far_db, near_db) = (mean_db(&far_tail), mean_db(&near_tail));
    // 1.0 reads at the level 0.5 m away (6 dB above the near end at 1 m).
    let ref_db = near_db + 6.02;
    let span_db = settings.span_db;
    let scale = Normalizer {
        ref_db,
        span_db,
        gain_db: (0.0, 0.0),
        swap: false,
    };
    let norm = |db: f64| scale.level(db);
    let cal = Calibration {
        device: rig.device.clone(),
        sample_rate_hz: rig.rate,
        channels: [cfg.ears.channels.0, cfg.ears.channels.1],
        signal: cfg.leader.signal_name.clone(),
        band_hz: [band.0, band.1],
        peak_hz: peak,
        noise_floor_db: noise_floor,
        gain_db: gain,
        swapped,
        ref_db,
        span_db,
        range_levels: [norm(near_db), norm(far_db)],
        created_unix_s: crate::store::unix_now(),
        fit_r2: r2,
    };
    let text = format!(
        "# Ear calibration by `earshot calibrate` for {} at {} Hz.\n{}",
        cal.device,
        cal.sample_rate_hz,
        toml::to_string(&cal).context("encoding the profile")?
    );
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    crate::store::write_atomic(out, text.as_bytes())
        .with_context(|| format!("cannot write {}", out.display()))?;
    rig.client.close().await.ok();
    Ok(Report {
        noise_floor_db: noise_floor,
        noise_spread_db: [spread_db(&nl), spread_db(&nr)],
        signal: cfg.leader.signal_name.clone(),
        band_hz: [band.0, band.1],
        band_method,
        nominal_band_hz: nominal.map(|n| [n.0, n.1]),
        peak_hz: peak,
        snr_db: snr,
        gain_db: gain,
        swapped,
        balance_heading_deg: balance_heading,
        fit_r2: r2,
        range_levels: cal.range_levels,
        levels: cfg
            .ears
            .listen_for
            .map_or_else(|| "band".to_string(), |n| format!("code {n}")),
        cues,
        out: out.display().to_string(),
    })
}

/// Prints the report: one JSON object, or a sentence and the profile's path.
pub fn print(r: &Report, json: bool) -> Result<(), super::out::OutError> {
    if json {
        return crate::outln!("{}", serde_json::to_string(r).unwrap_or_default());
    }
    crate::outln!(
        "tone {:.0} Hz ({:.1} dB above the noise), band {:.0}..{:.0} Hz; noise floor L {:.1} R \
         {:.1} dB; gain correction L {:+.2} R {:+.2} dB; channels {}; fit R² {:.3}; levels near \
         {:.3} far {:.3}",
        r.peak_hz,
        r.snr_db,
        r.band_hz[0],
        r.band_hz[1],
        r.noise_floor_db[0],
        r.noise_floor_db[1],
        r.gain_db[0],
        r.gain_db[1],
        if r.swapped {
            "SWAPPED (corrected in the profile)"
        } else {
            "as wired"
        },
        r.fit_r2,
        r.range_levels[0],
        r.range_levels[1]
    )?;
    crate::outln!("profile: {}", r.out)
}

/// The default profile path for a config: `calibration/<robot>.toml`.
pub fn default_out(cfg: &Config) -> PathBuf {
    PathBuf::from("calibration").join(format!(
        "{}.toml",
        cfg.learning.robot.clone().unwrap_or_else(|| "robot".into())
    ))
}
