//! `[ears]`: the two microphones, the band, the cues and the code listened for.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::super::raw::RawConfig;
use super::{check, or_default, ConfigError};
use crate::core::action::Cue;
use crate::core::learn::trainset::Rules;

/// Where the ears listen.
#[derive(Debug, Clone, PartialEq)]
pub enum EarsSource {
    /// The simulated world's microphones (needs the emulator as the base).
    Sim,
    /// A sound card through cpal; `None` is the default input device.
    Cpal(Option<String>),
    /// The simulated world heard at the pose the base's odometry gives: a virtual leader
    /// for a real base (hardware in the loop).
    Virtual,
}

/// The validated `[ears]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EarsConfig {
    /// Where.
    pub source: EarsSource,
    /// Capture rate, Hz.
    pub sample_rate_hz: u32,
    /// Left and right channels.
    pub channels: (u16, u16),
    /// Band edges, Hz.
    pub band_hz: (f64, f64),
    /// Calibration profile, resolved against the config's folder.
    pub calibration: Option<PathBuf>,
    /// Level that reads 1.0, dB (else from the calibration, or the world in simulation).
    pub ref_db: Option<f64>,
    /// dB below it that reads 0.0.
    pub span_db: f64,
    /// Stale-ears limit.
    pub stale: Duration,
    /// Direction cues the controllers take beside ML, MR, in order (none: the paper's).
    pub cues: Vec<Cue>,
    /// The leader's code listened for (`None`: the band levels are ML, MR).
    pub listen_for: Option<u16>,
}

/// `[ears]`, heard in the band of `signal` unless it says otherwise.
pub(super) fn ears(
    raw: &RawConfig,
    signal: &earshot_sim::Signal,
    tone_hz: f64,
    path: &Path,
) -> Result<EarsConfig, ConfigError> {
    let range = |key: &'static str, value: String, allowed: &str| {
        super::range_error(path, key, value, allowed)
    };
    // Heard in its own band unless `[ears]` says otherwise (the tone: ±10 %, 1800–2200).
    let band_default = match signal {
        earshot_sim::Signal::Tone => (1800.0, 2200.0),
        s => s.band_hz(tone_hz),
    };
    let e = raw.ears.clone().unwrap_or_default();
    let source = match e.source.as_deref() {
        None | Some("sim") => EarsSource::Sim,
        Some("cpal") => EarsSource::Cpal(e.device.clone()),
        Some("virtual") => EarsSource::Virtual,
        Some(other) => {
            return Err(range(
                "ears.source",
                format!("{other:?}"),
                "\"sim\", \"cpal\" or \"virtual\"",
            ))
        }
    };
    let low = check(path, "ears.band_low_hz", e.band_low_hz)?.unwrap_or(band_default.0);
    let high = check(path, "ears.band_high_hz", e.band_high_hz)?.unwrap_or(band_default.1);
    if high <= low {
        return Err(range(
            "ears.band_high_hz",
            high.to_string(),
            &format!("above ears.band_low_hz = {low} Hz"),
        ));
    }
    let rate = or_default(path, "ears.sample_rate_hz", e.sample_rate_hz)?;
    if high >= f64::from(rate) / 2.0 {
        return Err(range(
            "ears.band_high_hz",
            high.to_string(),
            &format!("below half of ears.sample_rate_hz ({} Hz)", rate / 2),
        ));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let ears = EarsConfig {
        source: source.clone(),
        sample_rate_hz: rate,
        channels: (
            or_default(path, "ears.left_channel", e.left_channel)?,
            or_default(path, "ears.right_channel", e.right_channel)?,
        ),
        band_hz: (low, high),
        calibration: e
            .calibration
            .as_ref()
            .filter(|c| !c.is_empty())
            .map(|c| dir.join(c)),
        ref_db: check(path, "ears.ref_db", e.ref_db)?,
        span_db: or_default(path, "ears.span_db", e.span_db)?,
        stale: Duration::from_millis(or_default(path, "ears.stale_ms", e.stale_ms)?),
        // A signal with a band to split gets the sub-band balance beside ML, MR (what
        // kept the learners in formation in the rooms, docs/experiments.md, "Following in a room");
        // the paper's tone, and the paper's rules, keep the paper's inputs.
        listen_for: e.listen_for,
        cues: e.cues.clone().unwrap_or_else(|| {
            let paper = raw.learning.as_ref().and_then(|l| l.rules) == Some(Rules::Paper);
            // Listening for a code, ML and MR are the leader's own: the band's
            // sub-band balance would bring every other sound back in.
            if *signal == earshot_sim::Signal::Tone || paper || e.listen_for.is_some() {
                Vec::new()
            } else {
                vec![Cue::Subband]
            }
        }),
    };
    for (i, c) in ears.cues.iter().enumerate() {
        if ears.cues[..i].contains(c) {
            return Err(range(
                "ears.cues",
                format!(
                    "{:?}",
                    ears.cues.iter().map(|c| c.name()).collect::<Vec<_>>()
                ),
                &format!("each cue once: {}", Cue::names()),
            ));
        }
    }
    if let Some(n) = ears.listen_for {
        earshot_ears::code::check_code(n).map_err(|_| {
            range(
                "ears.listen_for",
                n.to_string(),
                &format!("a code number, 1..={}", earshot_ears::code::MAX_CODE),
            )
        })?;
        if ears.sample_rate_hz != earshot_ears::code::CODE_RATE_HZ {
            return Err(range(
                "ears.sample_rate_hz",
                ears.sample_rate_hz.to_string(),
                &format!(
                    "{} Hz with ears.listen_for (the codes' rate)",
                    earshot_ears::code::CODE_RATE_HZ
                ),
            ));
        }
        // (A convoy's checks say which robot plays what: `convoy.rs`.)
        if matches!(source, EarsSource::Sim | EarsSource::Virtual)
            && raw.convoy.is_none()
            && *signal != (earshot_sim::Signal::Code { code: n })
        {
            return Err(range(
                "ears.listen_for",
                n.to_string(),
                &format!(
                    "the code the simulated leader plays: set [leader] signal = \"code\" \
                     and code = {n}"
                ),
            ));
        }
    }
    if let Some(c) = ears.cues.iter().find(|c| c.needs_code()) {
        if ears.listen_for.is_none() {
            return Err(range(
                "ears.cues",
                format!("{:?}", c.name()),
                "code cues only with ears.listen_for = N",
            ));
        }
    }
    if matches!(source, EarsSource::Cpal(_)) && ears.ref_db.is_none() && ears.calibration.is_none()
    {
        return Err(range(
            "ears.calibration",
            "absent".into(),
            "a calibration profile (run `earshot calibrate`) or ears.ref_db for a sound card",
        ));
    }
    Ok(ears)
}
