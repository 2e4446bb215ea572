//! The ears' calibration profile (`calibration/NAME.toml`, written by `earshot calibrate`):
//! what the daemon applies to map band levels onto the controllers' [0, 1] scale.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::StoreError;

const WHAT: &str = "calibration profile";

/// A calibration profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The capture device it was made on.
    pub device: String,
    /// Its sample rate, Hz.
    pub sample_rate_hz: u32,
    /// Left and right channel indices.
    pub channels: [u16; 2],
    /// The leader's signal it was made for (`[leader] signal`; a profile from before the
    /// key was the tone's).
    #[serde(default = "tone")]
    pub signal: String,
    /// The band, Hz.
    pub band_hz: [f64; 2],
    /// The leader's tone, Hz.
    pub peak_hz: f64,
    /// Each ear's noise floor in the band, dB.
    pub noise_floor_db: [f64; 2],
    /// Gain corrections that balance the ears, dB (added to each ear's level).
    pub gain_db: [f64; 2],
    /// The channels were wired the other way round (and are swapped back).
    pub swapped: bool,
    /// Band level that reads 1.0 (the near end of the following band), dB.
    pub ref_db: f64,
    /// dB below it that reads 0.0.
    pub span_db: f64,
    /// Normalized levels at the near and far ends of the following band.
    pub range_levels: [f64; 2],
    /// When, seconds since the Unix epoch.
    pub created_unix_s: u64,
    /// The balance fit's R².
    pub fit_r2: f64,
}

fn tone() -> String {
    "tone".into()
}

/// `v` within `lo..=hi` (and a number), or the message naming `key`.
fn within(key: &str, v: &[f64], lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    if v.iter().all(|x| x.is_finite() && (lo..=hi).contains(x)) {
        Ok(())
    } else {
        Err(format!(
            "key `{key}` = {v:?} is out of range; allowed: {lo}..={hi}{unit}{}",
            if v.len() > 1 { " each" } else { "" }
        ))
    }
}

impl Calibration {
    /// Checks every value as a config key is checked (the same ranges as `[ears]`'s): a
    /// NaN gain would write `null` into every memory line, a negative span pin both ears
    /// at 1.0.
    pub fn check(&self) -> Result<(), String> {
        let nyquist = f64::from(self.sample_rate_hz) / 2.0;
        if !(8000..=192_000).contains(&self.sample_rate_hz) {
            return Err(format!(
                "key `sample_rate_hz` = {} is out of range; allowed: 8000..=192000 Hz",
                self.sample_rate_hz
            ));
        }
        within("band_hz", &self.band_hz, 20.0, nyquist, " Hz")?;
        if self.band_hz[0] >= self.band_hz[1] {
            return Err(format!(
                "key `band_hz` = {:?}: the low edge must be below the high one",
                self.band_hz
            ));
        }
        within("peak_hz", &[self.peak_hz], 20.0, nyquist, " Hz")?;
        within("noise_floor_db", &self.noise_floor_db, -200.0, 0.0, " dB")?;
        within("gain_db", &self.gain_db, -40.0, 40.0, " dB")?;
        within("ref_db", &[self.ref_db], -200.0, 50.0, " dB")?;
        within("span_db", &[self.span_db], 10.0, 150.0, " dB")?;
        within("range_levels", &self.range_levels, 0.0, 1.0, "")?;
        within("fit_r2", &[self.fit_r2], -1.0, 1.0, "")?;
        // The same bound as `ears.left_channel` / `ears.right_channel`.
        if let Some(c) = self.channels.iter().find(|&&c| c > 63) {
            return Err(format!(
                "key `channels` = {:?}: channel {c} is out of range; allowed: 0..=63",
                self.channels
            ));
        }
        if self.channels[0] == self.channels[1] {
            return Err(format!(
                "key `channels` = {:?}: the two ears need two channels",
                self.channels
            ));
        }
        Ok(())
    }

    /// Reads a profile, checking it was made for `device` at `rate_hz` and for the leader's
    /// `signal` (a tone's slit band would hear a tenth of a wide signal, and a wide band
    /// all the noise around a tone).
    pub fn load_for(
        path: &Path,
        device: &str,
        rate_hz: u32,
        signal: &str,
    ) -> Result<Calibration, StoreError> {
        let hint = format!(
            "; make it on the robot with `earshot calibrate --config FILE --out {}`",
            path.display()
        );
        // A profile is a few hundred bytes: a megabyte is a wrong file.
        let text = super::read_regular(path, 1 << 20).map_err(|source| StoreError::Read {
            what: WHAT,
            path: path.to_path_buf(),
            hint: hint.clone(),
            source,
        })?;
        let invalid = |message: String| StoreError::Invalid {
            what: WHAT,
            path: path.to_path_buf(),
            message,
            hint: hint.clone(),
        };
        let c: Calibration = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        c.check().map_err(invalid)?;
        if c.device != device || c.sample_rate_hz != rate_hz {
            return Err(StoreError::Invalid {
                what: WHAT,
                path: path.to_path_buf(),
                message: format!(
                    "made for device {:?} at {} Hz, not {:?} at {} Hz",
                    c.device, c.sample_rate_hz, device, rate_hz
                ),
                hint: format!(
                    "; recalibrate with `earshot calibrate --config FILE --out {}`",
                    path.display()
                ),
            });
        }
        if c.signal != signal {
            return Err(StoreError::Invalid {
                what: WHAT,
                path: path.to_path_buf(),
                message: format!(
                    "made for the leader's signal {:?}, not {signal:?} (`[leader] signal`)",
                    c.signal
                ),
                hint: format!(
                    "; recalibrate for it with `earshot calibrate --config FILE --out {}`, or \
                     set `[leader] signal = {:?}`",
                    path.display(),
                    c.signal
                ),
            });
        }
        Ok(c)
    }
}
