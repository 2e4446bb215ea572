//! Every cue the hearing computes, tick by tick, from the two ears' PCM: the band levels
//! and balance (the paper's cue and the controllers'), the sub-band balance, the
//! interaural time difference by GCC-PHAT, and the precedence cues of a pulsed beacon.
//! `earshot room` and `earshot listen` both hear through it.

use anyhow::{Context, Result};

use crate::core::action::Cue;
use earshot_ears::{
    power_db, BandConfig, BandMeter, EarFrame, GccPhat, Onset, OnsetConfig, OnsetCues,
};

/// The ears' spacing the time-difference search assumes on a robot, m (earshot's ear
/// geometry, ±0.87 ms): ears set wider need a wider search.
pub const EAR_SPACING_M: f64 = 0.3;

/// Sub-bands the balance is taken in before the median combines them.
pub const SUB_BANDS: usize = 6;

/// Every cue the hearing computes, for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickCues {
    /// Band level per ear (mean of the tick's frames), dB.
    pub left_db: f64,
    /// Right ear, dB.
    pub right_db: f64,
    /// left − right, dB: the paper's cue.
    pub balance_db: f64,
    /// The median over sub-bands of each sub-band's balance, dB.
    pub subband_balance_db: f64,
    /// GCC-PHAT over the whole tick, s (positive: the left ear earlier).
    pub itd_s: Option<f64>,
    /// The level difference after the latest onset heard (held between onsets), dB.
    pub onset_balance_db: Option<f64>,
    /// The time difference after the latest onset heard (held), s.
    pub onset_itd_s: Option<f64>,
    /// Onsets heard in this tick.
    pub onsets: usize,
    /// Band-meter frames in this tick (none: no levels this tick).
    pub frames: usize,
}

/// The cue meters, fed one tick of interleaved stereo PCM at a time.
pub struct CueMeter {
    meter: BandMeter,
    gcc: GccPhat,
    onsets: OnsetCues,
    onset_cfg: OnsetConfig,
    sub: Vec<(usize, usize)>,
    held: (Option<f64>, Option<f64>),
    frames: Vec<EarFrame>,
    found: Vec<Onset>,
    left: Vec<f32>,
    right: Vec<f32>,
    /// Skip the time difference and the onsets (a loop that does not use them).
    itd: bool,
    onset: bool,
}

impl CueMeter {
    /// Meters for `band_hz` at `sample_rate_hz`, ears `spacing_m` apart, ticks of up to
    /// `tick_frames` frames (longer ticks' ITD uses their first `tick_frames`).
    pub fn new(
        sample_rate_hz: u32,
        band_hz: (f64, f64),
        spacing_m: f64,
        tick_frames: usize,
    ) -> Result<Self> {
        let mut meter = BandMeter::new(BandConfig {
            band_low_hz: band_hz.0,
            band_high_hz: band_hz.1,
            ..BandConfig::around(sample_rate_hz, (band_hz.0 + band_hz.1) / 2.0)
        })
        .context("the band meter")?;
        meter.keep_spectrum(true);
        let onset = OnsetConfig::beacon(sample_rate_hz, band_hz, spacing_m);
        Ok(Self {
            gcc: GccPhat::new(tick_frames, sample_rate_hz, band_hz, onset.max_itd_s)
                .context("GCC-PHAT")?,
            onsets: OnsetCues::new(onset.clone()).context("the onset cues")?,
            onset_cfg: onset,
            sub: sub_bands(&meter, band_hz),
            meter,
            held: (None, None),
            frames: Vec::new(),
            found: Vec::new(),
            left: Vec::new(),
            right: Vec::new(),
            itd: true,
            onset: true,
        })
    }

    /// Computes only what `cues` needs beside the levels and the sub-band balance (the
    /// time difference and the onset cues cost an FFT a tick each): those not asked for
    /// read `None`.
    pub fn only(mut self, cues: &[Cue]) -> Self {
        self.itd = cues.contains(&Cue::Itd);
        self.onset = cues.contains(&Cue::Onset);
        self
    }

    /// Forgets the samples gathered toward the next frame and the onset detector's
    /// history: after a gap in the stream, no cue joins audio across it.
    pub fn restart(&mut self) -> Result<()> {
        self.meter.restart();
        self.onsets = OnsetCues::new(self.onset_cfg.clone()).context("the onset cues")?;
        Ok(())
    }

    /// The band meter (its settings, the last frame's spectrum).
    pub fn meter(&self) -> &BandMeter {
        &self.meter
    }

    /// The cues of one tick's samples.
    pub fn tick(&mut self, pcm: &[f32]) -> TickCues {
        let hop = self.meter.config().hop;
        let mut levels = (0.0, 0.0, 0usize);
        // Each sub-band's power summed over the tick's frames, then balanced: a median of
        // per-frame balances would be ruled by the silent frames between a beacon's bursts.
        let mut subs = vec![(0.0f64, 0.0f64); self.sub.len()];
        for chunk in pcm.chunks(2 * hop) {
            self.frames.clear();
            self.meter.process(chunk, &mut self.frames);
            for f in &self.frames {
                levels = (levels.0 + f.left, levels.1 + f.right, levels.2 + 1);
                if let Some((l, r)) = self.meter.spectrum() {
                    for (acc, &(a, b)) in subs.iter_mut().zip(&self.sub) {
                        acc.0 += l[a..b].iter().map(|&v| f64::from(v)).sum::<f64>();
                        acc.1 += r[a..b].iter().map(|&v| f64::from(v)).sum::<f64>();
                    }
                }
            }
        }
        let itd = if self.itd {
            self.left.clear();
            self.right.clear();
            for f in pcm.chunks_exact(2) {
                self.left.push(f[0]);
                self.right.push(f[1]);
            }
            self.gcc.itd(&self.left, &self.right).map(|i| i.itd_s)
        } else {
            None
        };
        self.found.clear();
        if self.onset {
            self.onsets.process(pcm, &mut self.found);
        }
        if let Some(last) = self.found.last() {
            self.held = (Some(last.ild_db), last.itd.map(|i| i.itd_s).or(self.held.1));
        }
        let n = levels.2.max(1) as f64;
        let (l_db, r_db) = (power_db(levels.0 / n), power_db(levels.1 / n));
        TickCues {
            left_db: l_db,
            right_db: r_db,
            balance_db: l_db - r_db,
            subband_balance_db: if levels.2 == 0 {
                l_db - r_db
            } else {
                median(subs.iter().map(|&(l, r)| power_db(l) - power_db(r)))
            },
            itd_s: itd,
            onset_balance_db: self.held.0,
            onset_itd_s: self.held.1,
            onsets: self.found.len(),
            frames: levels.2,
        }
    }
}

/// The meter's bins of `band` cut into [`SUB_BANDS`] equal ranges (half-open, in bins).
fn sub_bands(meter: &BandMeter, band: (f64, f64)) -> Vec<(usize, usize)> {
    let df = meter.bin_hz(1);
    let lo = (band.0 / df).ceil() as usize;
    let hi = ((band.1 / df).floor() as usize).max(lo + 1);
    let k = SUB_BANDS.min(hi - lo).max(1);
    (0..k)
        .map(|i| (lo + (hi - lo) * i / k, lo + (hi - lo) * (i + 1) / k))
        .filter(|(a, b)| b > a)
        .collect()
}

/// The median of finite values (NaN-free input assumed; 0 for none).
pub fn median(it: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = it.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}
