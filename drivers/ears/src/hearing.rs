//! The hearing front end, sans-IO: every cue of a tick from one pass over its samples.
//!
//! One band meter's FFT per frame gives the band levels, the sub-band balance (from the
//! same spectrum) and the interaural time difference (GCC-PHAT over the frames' summed
//! cross-spectrum); the onset cues of a pulsed beacon run beside it on the waveform, in
//! the same pass. A [`Cue`] carries what the rest of earshot needs to know of it — its
//! name, what it measures, how it maps onto [0, 1], where a tick's value is — so a new cue
//! is a variant here, its field in [`TickCues`] and its kernel, and every `match` the
//! compiler then points to.
//!
//! Sign convention (REP-103): positive means the source is to the left.

use serde::{Deserialize, Serialize};

use crate::band::{power_db, BandConfig, BandMeter, EarFrame};
use crate::code::{CodeHeard, CodeListener};
use crate::cues::{CrossItd, Onset, OnsetConfig, OnsetCues};
use crate::error::EarsError;

/// The ears' spacing the time-difference search assumes on a robot, m (earshot's ear
/// geometry, ±0.87 ms): ears set wider need a wider search.
pub const EAR_SPACING_M: f64 = 0.3;

/// The speed of sound the time-difference cue's scale assumes, m/s (20 °C).
pub const SPEED_OF_SOUND_M_S: f64 = 343.0;

/// Sub-bands the balance is taken in before the median combines them.
pub const SUB_BANDS: usize = 6;

/// A direction cue the hearing can give the controllers beside the paper's ML, MR
/// (`[ears] cues`). Each is carried on [0, 1]: 0.5 balanced, above it the leader to the left.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Cue {
    /// The median over sub-bands of each sub-band's balance, 0.5 + dB/(2·span).
    Subband,
    /// The interaural time difference by GCC-PHAT over the tick's frames,
    /// 0.5 + ITD/(2·max ITD).
    Itd,
    /// The level difference in the first milliseconds after a pulse's onset (the
    /// precedence effect; a pulsed beacon only), 0.5 + dB/(2·span).
    Onset,
    /// The time difference of the leader's code's direct arrival, by its matched filter
    /// (`[ears] listen_for` only), 0.5 + ITD/(2·max ITD).
    #[serde(rename = "code_itd")]
    CodeItd,
}

/// What a cue measures, which decides its [0, 1] map and whether the ears' gain
/// corrections apply to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    /// A level difference left − right, dB.
    LevelDifference,
    /// A time difference (the right ear's lag), s.
    TimeDifference,
}

/// How a cue's value maps onto [0, 1]: the ears' wiring and the normalizer's scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CueScale {
    /// −1 when the channels are wired the other way round, else +1.
    pub sign: f64,
    /// The gain correction's difference, left − right, dB (level differences only).
    pub gain_db: f64,
    /// dB that span the normalized level range.
    pub span_db: f64,
    /// The largest time difference the ears can hear, s.
    pub max_itd_s: f64,
}

impl Cue {
    /// Every cue, in the order the names list them.
    pub const ALL: [Cue; 4] = [Cue::Subband, Cue::Itd, Cue::Onset, Cue::CodeItd];

    /// Its name, as in config files and controller files.
    pub fn name(self) -> &'static str {
        match self {
            Cue::Subband => "subband",
            Cue::Itd => "itd",
            Cue::Onset => "onset",
            Cue::CodeItd => "code_itd",
        }
    }

    /// What it measures.
    pub fn measure(self) -> Measure {
        match self {
            Cue::Subband | Cue::Onset => Measure::LevelDifference,
            Cue::Itd | Cue::CodeItd => Measure::TimeDifference,
        }
    }

    /// A level difference (the ears' gain mismatch shows in it), not a time difference.
    pub fn is_level_difference(self) -> bool {
        self.measure() == Measure::LevelDifference
    }

    /// Its value in a tick, in its measure's SI unit (dB or s); `None` when the tick has
    /// none (no onset heard yet, silence, or the cue not computed).
    pub fn value(self, tick: &TickCues) -> Option<f64> {
        match self {
            Cue::Subband => Some(tick.subband_balance_db),
            Cue::Itd => tick.itd_s,
            Cue::Onset => tick.onset_balance_db,
            Cue::CodeItd => tick.code.map(|c| c.itd_s),
        }
    }

    /// It needs the hearing to listen for a leader's code.
    pub fn needs_code(self) -> bool {
        matches!(self, Cue::CodeItd)
    }

    /// Its value in a tick on [0, 1] (0.5 balanced, above: to the left). A level
    /// difference maps as 0.5 + (dB + gain)/(2·span), so 2c − 1 is in ML − MR's units; a
    /// time difference as 0.5 + ITD/(2·max ITD). A missing value reads balanced.
    pub fn unit(self, tick: &TickCues, scale: &CueScale) -> f64 {
        let v = self.value(tick).map(|v| match self.measure() {
            Measure::LevelDifference => {
                0.5 + (scale.sign * v + scale.gain_db) / (2.0 * scale.span_db)
            }
            Measure::TimeDifference => 0.5 + scale.sign * v / (2.0 * scale.max_itd_s),
        });
        v.filter(|x| x.is_finite()).unwrap_or(0.5).clamp(0.0, 1.0)
    }

    /// The list of names, for messages ("subband, itd or onset").
    pub fn names() -> String {
        let n: Vec<&str> = Cue::ALL.iter().map(|c| c.name()).collect();
        match n.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
            _ => n.join(""),
        }
    }
}

impl std::str::FromStr for Cue {
    type Err = String;

    /// The cue by name, as flags give it.
    fn from_str(s: &str) -> Result<Cue, String> {
        Cue::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| format!("unknown cue {s:?}: {}", Cue::names()))
    }
}

/// Every cue the hearing computes, for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickCues {
    /// Band level per ear (mean power of the tick's frames), dB.
    pub left_db: f64,
    /// Right ear, dB.
    pub right_db: f64,
    /// left − right, dB: the paper's cue.
    pub balance_db: f64,
    /// The median over sub-bands of each sub-band's balance, dB.
    pub subband_balance_db: f64,
    /// GCC-PHAT over the tick's frames, s (positive: the left ear earlier).
    pub itd_s: Option<f64>,
    /// The level difference after the latest onset heard (held between onsets), dB.
    pub onset_balance_db: Option<f64>,
    /// The time difference after the latest onset heard (held), s.
    pub onset_itd_s: Option<f64>,
    /// Onsets heard in this tick.
    pub onsets: usize,
    /// Band-meter frames in this tick (none: no levels this tick).
    pub frames: usize,
    /// What the matched filter heard of the leader's code over the last period (`None`:
    /// not listening for one, or not a whole period heard yet).
    pub code: Option<CodeHeard>,
}

/// One of a tick's direction readings as reports show it (`room`, `listen`): its JSON
/// field, its share's field, and its value in the field's unit.
#[derive(Debug, Clone, Copy)]
pub struct Reading {
    /// The value's field, unit last (`itd_ms`).
    pub field: &'static str,
    /// The field of the share of ticks pointing to the source's side.
    pub share_field: &'static str,
    /// A short column label, unit last (`itd ms`).
    pub label: &'static str,
    /// Decimals a table shows it with.
    pub digits: usize,
    /// Reads the value off a tick, in the field's unit.
    pub get: fn(&TickCues) -> Option<f64>,
}

/// Every direction reading of a tick, in report order: the whole band's balance, then
/// each cue's (the onset cue's level and time differences apart).
pub const READINGS: [Reading; 8] = [
    Reading {
        field: "balance_db",
        label: "bal dB",
        digits: 2,
        share_field: "balance_sign_share",
        get: |t| Some(t.balance_db),
    },
    Reading {
        field: "subband_balance_db",
        label: "sub dB",
        digits: 2,
        share_field: "subband_sign_share",
        get: |t| Some(t.subband_balance_db),
    },
    Reading {
        field: "itd_ms",
        label: "itd ms",
        digits: 3,
        share_field: "itd_sign_share",
        get: |t| t.itd_s.map(|s| s * 1e3),
    },
    Reading {
        field: "onset_balance_db",
        label: "on dB",
        digits: 2,
        share_field: "onset_balance_sign_share",
        get: |t| t.onset_balance_db,
    },
    Reading {
        field: "onset_itd_ms",
        label: "on ms",
        digits: 3,
        share_field: "onset_itd_sign_share",
        get: |t| t.onset_itd_s.map(|s| s * 1e3),
    },
    Reading {
        field: "code_balance_db",
        label: "code dB",
        digits: 2,
        share_field: "code_balance_sign_share",
        get: |t| t.code.map(|c| c.left_db - c.right_db),
    },
    Reading {
        field: "code_itd_ms",
        label: "code ms",
        digits: 3,
        share_field: "code_itd_sign_share",
        get: |t| t.code.map(|c| c.itd_s * 1e3),
    },
    Reading {
        field: "code_snr_db",
        label: "snr dB",
        digits: 1,
        share_field: "code_snr_positive_share",
        get: |t| t.code.map(|c| c.snr_db),
    },
];

/// The front end: a band meter whose frames also give the sub-band balance and the time
/// difference, and the onset detector beside it, fed a tick's samples at a time.
pub struct Hearing {
    meter: BandMeter,
    band_hz: (f64, f64),
    max_itd_s: f64,
    onset_cfg: OnsetConfig,
    /// The time difference from the frames' cross-spectrum (`None`: not asked for).
    itd: Option<CrossItd>,
    /// The onset detector (`None`: not asked for).
    onsets: Option<OnsetCues>,
    /// The leader's code's matched filter (`None`: not listening for one).
    code: Option<CodeListener>,
    sub: Vec<(usize, usize)>,
    held: (Option<f64>, Option<f64>),
    frames: Vec<EarFrame>,
    found: Vec<Onset>,
    /// Per-ear band power summed over the tick's frames.
    levels: (f64, f64),
    /// Each sub-band's power summed over the tick's frames, per ear.
    subs: Vec<(f64, f64)>,
    onsets_heard: usize,
    /// The last tick was finished: the next samples start a new one.
    finished: bool,
}

impl Hearing {
    /// A front end on a band meter set by `band`, for ears `spacing_m` apart; it hears
    /// the levels and the sub-band balance until [`Hearing::listen_for`] asks for more.
    pub fn new(band: BandConfig, spacing_m: f64) -> Result<Self, EarsError> {
        let band_hz = (band.band_low_hz, band.band_high_hz);
        let mut meter = BandMeter::new(band)?;
        meter.keep_spectrum(true);
        let onset_cfg = OnsetConfig::beacon(meter.config().sample_rate_hz, band_hz, spacing_m);
        let sub = sub_bands(&meter, band_hz);
        Ok(Self {
            max_itd_s: onset_cfg.max_itd_s,
            onset_cfg,
            meter,
            band_hz,
            itd: None,
            onsets: None,
            code: None,
            held: (None, None),
            frames: Vec::new(),
            found: Vec::new(),
            levels: (0.0, 0.0),
            subs: vec![(0.0, 0.0); sub.len()],
            sub,
            onsets_heard: 0,
            finished: true,
        })
    }

    /// Computes what `cues` needs beside the levels and the sub-band balance: the time
    /// difference and the onset cues cost work per frame, so cues not asked for read `None`.
    pub fn listen_for(&mut self, cues: &[Cue]) -> Result<(), EarsError> {
        let rate = self.meter.config().sample_rate_hz;
        let fft = self.meter.config().fft_size;
        let mut itd = false;
        let mut onset = false;
        for c in cues {
            match c {
                Cue::Subband => {}
                Cue::Itd => itd = true,
                Cue::Onset => onset = true,
                Cue::CodeItd => {
                    if self.code.is_none() {
                        return Err(EarsError::Config(
                            "the code_itd cue needs the hearing to listen for a code \
                             ([ears] listen_for)"
                                .into(),
                        ));
                    }
                }
            }
        }
        self.itd = if itd {
            Some(CrossItd::new(fft, rate, self.band_hz, self.max_itd_s)?)
        } else {
            None
        };
        self.meter.keep_cross_spectrum(itd);
        self.onsets = if onset {
            Some(OnsetCues::new(self.onset_cfg.clone())?)
        } else {
            None
        };
        Ok(())
    }

    /// Listens for the leader's code `code` by its matched filter (`None`: for none): its
    /// cues fill [`TickCues::code`].
    pub fn listen_for_code(&mut self, code: Option<u16>) -> Result<(), EarsError> {
        self.code = match code {
            Some(n) => Some(CodeListener::new(
                n,
                self.meter.config().sample_rate_hz,
                self.max_itd_s,
            )?),
            None => None,
        };
        Ok(())
    }

    /// The code listened for.
    pub fn code(&self) -> Option<u16> {
        self.code.as_ref().map(CodeListener::code)
    }

    /// Whether the code's listener has heard a whole period, so that no code heard means
    /// the code is not there (`false` when not listening for one).
    pub fn code_ready(&self) -> bool {
        self.code.as_ref().is_some_and(CodeListener::ready)
    }

    /// Forgets the samples gathered toward the next frame and the onset detector's
    /// history: after a gap in the stream, no cue joins audio across it.
    pub fn restart(&mut self) {
        self.meter.restart();
        if let Some(c) = &mut self.code {
            c.restart();
        }
        if self.onsets.is_some() {
            // The configuration was accepted when the detector was made.
            self.onsets = OnsetCues::new(self.onset_cfg.clone()).ok();
        }
    }

    /// The band meter (its settings, the last frame's spectrum).
    pub fn meter(&self) -> &BandMeter {
        &self.meter
    }

    /// The band meter, to keep its mean spectrum.
    pub fn meter_mut(&mut self) -> &mut BandMeter {
        &mut self.meter
    }

    /// The frames of the tick in progress, or of the last one finished.
    pub fn frames(&self) -> &[EarFrame] {
        &self.frames
    }

    /// Takes interleaved stereo samples of the tick in progress through every cue.
    pub fn feed(&mut self, interleaved: &[f32]) {
        if self.finished {
            self.finished = false;
            self.frames.clear();
            self.levels = (0.0, 0.0);
            self.subs.fill((0.0, 0.0));
            self.onsets_heard = 0;
        }
        let hop = self.meter.config().hop;
        // A hop's samples at a time: at most one frame each, whose spectrum is the last.
        for chunk in interleaved.chunks(2 * hop) {
            let before = self.frames.len();
            self.meter.process(chunk, &mut self.frames);
            for f in &self.frames[before..] {
                self.levels.0 += f.left;
                self.levels.1 += f.right;
            }
            if self.frames.len() > before {
                if let Some((l, r)) = self.meter.spectrum() {
                    for (acc, &(a, b)) in self.subs.iter_mut().zip(&self.sub) {
                        acc.0 += l[a..b].iter().map(|&v| f64::from(v)).sum::<f64>();
                        acc.1 += r[a..b].iter().map(|&v| f64::from(v)).sum::<f64>();
                    }
                }
            }
        }
        if let Some(c) = &mut self.code {
            c.feed(interleaved);
        }
        if let Some(o) = &mut self.onsets {
            self.found.clear();
            o.process(interleaved, &mut self.found);
            self.onsets_heard += self.found.len();
            if let Some(last) = self.found.last() {
                self.held = (Some(last.ild_db), last.itd.map(|i| i.itd_s).or(self.held.1));
            }
        }
    }

    /// Ends the tick in progress: its cues. Its frames stay readable until more samples
    /// come.
    pub fn finish(&mut self) -> TickCues {
        if self.finished {
            // A tick with no samples at all.
            self.feed(&[]);
        }
        self.finished = true;
        let frames = self.frames.len();
        let n = frames.max(1) as f64;
        let (l_db, r_db) = (power_db(self.levels.0 / n), power_db(self.levels.1 / n));
        // Each sub-band's power summed over the tick's frames, then balanced: a median of
        // per-frame balances would be ruled by the silent frames between a beacon's bursts.
        let subband = if frames == 0 {
            l_db - r_db
        } else {
            median(self.subs.iter().map(|&(l, r)| power_db(l) - power_db(r)))
        };
        let itd = match (&mut self.itd, self.meter.take_cross_spectrum()) {
            (Some(g), Some((cross, _))) => g.itd(cross).map(|i| i.itd_s),
            _ => None,
        };
        TickCues {
            left_db: l_db,
            right_db: r_db,
            balance_db: l_db - r_db,
            subband_balance_db: subband,
            itd_s: itd,
            onset_balance_db: self.held.0,
            onset_itd_s: self.held.1,
            onsets: self.onsets_heard,
            frames,
            code: self.code.as_mut().and_then(CodeListener::hear),
        }
    }

    /// The cues of one tick's samples (feed, then finish).
    pub fn tick(&mut self, interleaved: &[f32]) -> TickCues {
        self.feed(interleaved);
        self.finish()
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

/// The median of finite values (0 for none).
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
