//! The PCM seam and its real side: stereo capture with cpal into a lock-free ring.
//!
//! The cpal callback only converts the two configured channels to f32 and copies them into
//! an `rtrb` ring, counting what does not fit (overruns). Stream errors are latched and
//! returned by the next [`PcmSource::pull`], so a lost device is an error, never a stall.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use cpal::{FromSample, SampleFormat, SizedSample};

use crate::error::EarsError;
use crate::source::PcmSource;

/// What to capture from.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureConfig {
    /// Device id (`alsa:hw:1,0`), its id without the host (`hw:1,0`), or its description;
    /// `None`: the host's default input device.
    pub device: Option<String>,
    /// Sample rate; `None`: the device's default.
    pub sample_rate_hz: Option<u32>,
    /// Sample format to open the device in (`"i16"`, `"f32"`, …); `None`: the device's
    /// default. Ask for the format a device really delivers: ALSA's plug layer may drop
    /// samples when it converts (research/no-hardware.md §2, pitfall 3).
    pub sample_format: Option<String>,
    /// Channel index of the left ear.
    pub left_channel: u16,
    /// Channel index of the right ear.
    pub right_channel: u16,
    /// Ring capacity, s of stereo audio.
    pub ring_seconds: f64,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            device: None,
            sample_rate_hz: None,
            sample_format: None,
            left_channel: 0,
            right_channel: 1,
            ring_seconds: 2.0,
        }
    }
}

/// An input device as `earshot devices` shows it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DeviceInfo {
    /// Host-qualified id, e.g. `alsa:mockmic`.
    pub id: String,
    /// Human-readable description.
    pub name: String,
    /// Most input channels of any configuration.
    pub max_channels: u16,
    /// Rate ranges offered, Hz.
    pub rates_hz: Vec<(u32, u32)>,
    /// Sample formats offered.
    pub formats: Vec<String>,
    /// Whether it is the host's default input.
    pub default: bool,
}

fn device_id(d: &cpal::Device) -> String {
    d.id()
        .map(|id| id.to_string())
        .unwrap_or_else(|_| d.to_string())
}

fn device_name(d: &cpal::Device) -> String {
    d.description()
        .map(|desc| desc.name().to_string())
        .unwrap_or_else(|_| d.to_string())
}

/// Lists the host's input devices with what they offer. Devices that fail to answer are
/// listed with what is known.
pub fn list_input_devices(host: &cpal::Host) -> Vec<DeviceInfo> {
    let default_id = host.default_input_device().map(|d| device_id(&d));
    let Ok(devices) = host.input_devices() else {
        return Vec::new();
    };
    devices
        .map(|d| {
            let id = device_id(&d);
            let mut info = DeviceInfo {
                default: default_id.as_deref() == Some(id.as_str()),
                name: device_name(&d),
                id,
                max_channels: 0,
                rates_hz: Vec::new(),
                formats: Vec::new(),
            };
            if let Ok(configs) = d.supported_input_configs() {
                for c in configs {
                    info.max_channels = info.max_channels.max(c.channels());
                    let r = (c.min_sample_rate(), c.max_sample_rate());
                    if !info.rates_hz.contains(&r) {
                        info.rates_hz.push(r);
                    }
                    let f = c.sample_format().to_string();
                    if !info.formats.contains(&f) {
                        info.formats.push(f);
                    }
                }
            }
            info
        })
        .collect()
}

/// Finds the device `name` names (or the default).
fn find_device(host: &cpal::Host, name: Option<&str>) -> Result<cpal::Device, EarsError> {
    let available = || {
        list_input_devices(host)
            .into_iter()
            .map(|d| format!("{} ({})", d.id, d.name))
            .collect::<Vec<_>>()
    };
    let Some(name) = name else {
        return host
            .default_input_device()
            .ok_or_else(|| EarsError::NoDefaultDevice {
                available: available(),
            });
    };
    let devices = host.input_devices().map_err(|e| EarsError::Backend {
        device: name.to_string(),
        message: e.to_string(),
    })?;
    for d in devices {
        let id = device_id(&d);
        let bare = id.split_once(':').map(|(_, rest)| rest.to_string());
        if id == name || bare.as_deref() == Some(name) || device_name(&d) == name {
            return Ok(d);
        }
    }
    Err(EarsError::NoSuchDevice {
        name: name.to_string(),
        available: available(),
    })
}

/// The sample formats `--format` and `sample_format` take, by name.
pub const SAMPLE_FORMATS: &str = "i8, i16, i24, i32, i64, u8, u16, u24, u32, u64, f32, f64";

/// Whether `s` names a sample format (case-insensitive), so callers can refuse a wrong one
/// before any device opens.
pub fn is_sample_format(s: &str) -> bool {
    parse_format(s).is_some()
}

pub(crate) fn parse_format(s: &str) -> Option<SampleFormat> {
    use SampleFormat::*;
    Some(match s.to_ascii_lowercase().as_str() {
        "i8" => I8,
        "i16" => I16,
        "i24" => I24,
        "i32" => I32,
        "i64" => I64,
        "u8" => U8,
        "u16" => U16,
        "u24" => U24,
        "u32" => U32,
        "u64" => U64,
        "f32" => F32,
        "f64" => F64,
        _ => return None,
    })
}

/// Live capture from a cpal input device.
pub struct Capture {
    _stream: cpal::Stream,
    consumer: rtrb::Consumer<f32>,
    stats: Arc<RingStats>,
    /// Where the gaps lie (frames written before each), oldest first.
    gaps: rtrb::Consumer<u64>,
    /// Frames read so far, and where the last pull began.
    read: u64,
    pulled_from: u64,
    failure: Arc<Mutex<Option<String>>>,
    rate: u32,
    device: String,
    /// The format the stream was opened in.
    pub format: SampleFormat,
    /// The device's channel count as opened.
    pub channels: u16,
}

/// Picks the narrowest configuration with the channels, rate and format asked for, or says
/// which of the three the device lacks.
pub(crate) fn choose_config(
    configs: &[cpal::SupportedStreamConfigRange],
    id: &str,
    wanted_ch: u16,
    rate: u32,
    format: SampleFormat,
) -> Result<cpal::SupportedStreamConfigRange, EarsError> {
    let max_ch = configs.iter().map(|c| c.channels()).max().unwrap_or(0);
    if max_ch <= wanted_ch {
        return Err(EarsError::TooFewChannels {
            device: id.to_string(),
            channels: max_ch,
            wanted: wanted_ch,
        });
    }
    let fits = |c: &cpal::SupportedStreamConfigRange| {
        c.channels() > wanted_ch && (c.min_sample_rate()..=c.max_sample_rate()).contains(&rate)
    };
    if !configs.iter().any(fits) {
        let offered = configs
            .iter()
            .map(|c| format!("{}..{} Hz", c.min_sample_rate(), c.max_sample_rate()))
            .collect::<Vec<_>>()
            .join(", ");
        return Err(EarsError::UnsupportedRate {
            device: id.to_string(),
            rate_hz: rate,
            offered,
        });
    }
    configs
        .iter()
        .filter(|c| fits(c) && c.sample_format() == format)
        .min_by_key(|c| c.channels())
        .cloned()
        .ok_or_else(|| EarsError::UnsupportedFormat {
            device: id.to_string(),
            format: format.to_string(),
        })
}

struct Pick {
    left: usize,
    right: usize,
    channels: usize,
}

/// What the capture callback tells the reader besides the samples.
#[derive(Default)]
struct RingStats {
    /// Frames dropped because the ring was full.
    overruns: AtomicU64,
    /// Frames written into the ring so far.
    written: AtomicU64,
    /// Gaps the gap queue had no room for (each still counted in `overruns`).
    gaps_unmarked: AtomicU64,
}

/// Copies the picked channels of an interleaved block into the ring as f32.
/// Each gap is queued as the count of frames written before it, so the reader can restart
/// its analysis exactly there.
fn copy_block<T>(
    data: &[T],
    pick: &Pick,
    producer: &mut rtrb::Producer<f32>,
    gaps: &mut rtrb::Producer<u64>,
    stats: &RingStats,
) where
    T: SizedSample,
    f32: FromSample<T>,
{
    let frames = data.len() / pick.channels;
    let fits = (producer.slots() / 2).min(frames);
    let written = stats.written.fetch_add(fits as u64, Ordering::Relaxed) + fits as u64;
    if fits < frames {
        stats
            .overruns
            .fetch_add((frames - fits) as u64, Ordering::Relaxed);
        // A gap right after the last one (the ring still full) is the same gap.
        if gaps.push(written).is_err() {
            stats.gaps_unmarked.fetch_add(1, Ordering::Relaxed);
        }
    }
    if let Ok(chunk) = producer.write_chunk_uninit(fits * 2) {
        let samples = data.chunks_exact(pick.channels).take(fits).flat_map(|f| {
            [
                f32::from_sample_(f[pick.left]),
                f32::from_sample_(f[pick.right]),
            ]
        });
        chunk.fill_from_iter(samples);
    }
}

/// How long opening a device may take before it is given up, s (a driver once hung for
/// 60 s on open, silently).
pub const OPEN_TIMEOUT_S: f64 = 10.0;

/// Runs `f` on a thread of its own and waits at most `limit` for it; past that, the error
/// names `device` (the thread is left to finish or hang on its own).
pub fn bounded<T: Send + 'static>(
    device: &str,
    limit: std::time::Duration,
    f: impl FnOnce() -> Result<T, EarsError> + Send + 'static,
) -> Result<T, EarsError> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("earshot-open".into())
        .spawn(move || {
            let _ = tx.send(f());
        })
        .map_err(|e| EarsError::Backend {
            device: device.to_string(),
            message: format!("cannot start the thread that opens it: {e}"),
        })?;
    rx.recv_timeout(limit).unwrap_or_else(|_| {
        Err(EarsError::Backend {
            device: device.to_string(),
            message: format!(
                "opening it did not finish within {:.0} s: another program may hold it, or its \
                 driver hangs; check `earshot devices` and try again",
                limit.as_secs_f64()
            ),
        })
    })
}

impl Capture {
    /// Opens and starts the stream `cfg` describes on `host`, within [`OPEN_TIMEOUT_S`].
    pub fn open(host: &cpal::Host, cfg: &CaptureConfig) -> Result<Capture, EarsError> {
        let host_id = host.id();
        let cfg2 = cfg.clone();
        let name = cfg
            .device
            .clone()
            .unwrap_or_else(|| "the default input".into());
        bounded(
            &name,
            std::time::Duration::from_secs_f64(OPEN_TIMEOUT_S),
            move || {
                let host = cpal::host_from_id(host_id).map_err(|e| EarsError::Backend {
                    device: "the audio host".into(),
                    message: e.to_string(),
                })?;
                Capture::open_now(&host, &cfg2)
            },
        )
    }

    /// Opens and starts the stream now, however long that takes.
    fn open_now(host: &cpal::Host, cfg: &CaptureConfig) -> Result<Capture, EarsError> {
        let device = find_device(host, cfg.device.as_deref())?;
        let id = device_id(&device);
        let backend = |e: cpal::Error| EarsError::Backend {
            device: id.clone(),
            message: e.to_string(),
        };
        let default = device.default_input_config().map_err(|e| {
            if cfg.device.is_none() && e.kind() == cpal::ErrorKind::DeviceNotAvailable {
                // The host names a default it cannot open (no card): say what exists.
                EarsError::NoDefaultDevice {
                    available: list_input_devices(host)
                        .into_iter()
                        .map(|d| format!("{} ({})", d.id, d.name))
                        .collect(),
                }
            } else {
                backend(e)
            }
        })?;
        let wanted_ch = cfg.left_channel.max(cfg.right_channel);
        let rate = cfg.sample_rate_hz.unwrap_or(default.sample_rate());
        let format = match &cfg.sample_format {
            Some(f) => parse_format(f).ok_or_else(|| EarsError::UnsupportedFormat {
                device: id.clone(),
                format: f.clone(),
            })?,
            None => default.sample_format(),
        };
        let configs: Vec<_> = device.supported_input_configs().map_err(backend)?.collect();
        let chosen = choose_config(&configs, &id, wanted_ch, rate, format)?;
        let channels = chosen.channels();
        let stream_cfg = cpal::StreamConfig {
            channels,
            sample_rate: rate,
            buffer_size: cpal::BufferSize::Default,
        };
        let capacity = ((cfg.ring_seconds.max(0.1) * f64::from(rate)) as usize * 2).max(4096);
        let (mut producer, consumer) = rtrb::RingBuffer::new(capacity);
        let stats = Arc::new(RingStats::default());
        let (mut gap_tx, gap_rx) = rtrb::RingBuffer::new(256);
        let failure = Arc::new(Mutex::new(None));
        let pick = Pick {
            left: usize::from(cfg.left_channel),
            right: usize::from(cfg.right_channel),
            channels: usize::from(channels),
        };
        let cb_stats = stats.clone();
        let data_cb = move |data: &cpal::Data, _: &cpal::InputCallbackInfo| {
            macro_rules! copy {
                ($t:ty) => {
                    if let Some(s) = data.as_slice::<$t>() {
                        copy_block(s, &pick, &mut producer, &mut gap_tx, &cb_stats)
                    }
                };
            }
            match data.sample_format() {
                SampleFormat::I8 => copy!(i8),
                SampleFormat::I16 => copy!(i16),
                SampleFormat::I24 => copy!(cpal::I24),
                SampleFormat::I32 => copy!(i32),
                SampleFormat::I64 => copy!(i64),
                SampleFormat::U8 => copy!(u8),
                SampleFormat::U16 => copy!(u16),
                SampleFormat::U24 => copy!(cpal::U24),
                SampleFormat::U32 => copy!(u32),
                SampleFormat::U64 => copy!(u64),
                SampleFormat::F32 => copy!(f32),
                SampleFormat::F64 => copy!(f64),
                _ => {}
            }
        };
        let cb_failure = failure.clone();
        let err_cb = move |e: cpal::Error| {
            if let Ok(mut f) = cb_failure.lock() {
                f.get_or_insert_with(|| e.to_string());
            }
        };
        let stream = device
            .build_input_stream_raw(stream_cfg, format, data_cb, err_cb, None)
            .map_err(backend)?;
        stream.play().map_err(backend)?;
        tracing::info!(
            "capturing {id} at {rate} Hz, {channels} channels, {format}, ears on channels {} and {}",
            cfg.left_channel,
            cfg.right_channel
        );
        Ok(Capture {
            _stream: stream,
            consumer,
            stats,
            gaps: gap_rx,
            read: 0,
            pulled_from: 0,
            failure,
            rate,
            device: id,
            format,
            channels,
        })
    }

    /// Frames dropped because the ring was full (the reader fell behind).
    pub fn overruns(&self) -> u64 {
        self.stats.overruns.load(Ordering::Relaxed)
    }
}

impl PcmSource for Capture {
    fn sample_rate_hz(&self) -> u32 {
        self.rate
    }

    fn overruns(&self) -> u64 {
        Capture::overruns(self)
    }

    fn take_gap(&mut self) -> Option<usize> {
        // Gaps up to what the last pull read, oldest first; later ones wait their pull.
        match self.gaps.peek() {
            Ok(&g) if g <= self.read => {
                let _ = self.gaps.pop();
                Some(g.saturating_sub(self.pulled_from) as usize)
            }
            _ => None,
        }
    }

    fn name(&self) -> String {
        self.device.clone()
    }

    fn pull(&mut self, max_frames: usize, out: &mut Vec<f32>) -> Result<usize, EarsError> {
        if let Some(message) = self.failure.lock().ok().and_then(|f| f.clone()) {
            return Err(EarsError::StreamFailed {
                device: self.device.clone(),
                message,
            });
        }
        let n = (self.consumer.slots() / 2).min(max_frames) * 2;
        if n == 0 {
            return Ok(0);
        }
        let start = out.len();
        out.resize(start + n, 0.0);
        let (got, _) = self.consumer.pop_partial_slice(&mut out[start..]);
        let got = got.len();
        out.truncate(start + got);
        self.pulled_from = self.read;
        self.read += (got / 2) as u64;
        Ok(got / 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_open_that_hangs_is_given_up_naming_the_device() {
        // The closure blocks on a channel nobody sends on: it never returns by itself.
        let (_keep, rx) = std::sync::mpsc::channel::<()>();
        let r: Result<(), _> = bounded("hw:9,0", std::time::Duration::from_millis(50), move || {
            let _ = rx.recv();
            Ok(())
        });
        let e = r.unwrap_err().to_string();
        assert!(e.contains("hw:9,0") && e.contains("did not finish"), "{e}");
        assert_eq!(
            bounded("hw:0,0", std::time::Duration::from_secs(5), || Ok(7)).unwrap(),
            7
        );
    }
    use cpal::{SupportedBufferSize, SupportedStreamConfigRange};

    fn range(ch: u16, lo: u32, hi: u32, f: SampleFormat) -> SupportedStreamConfigRange {
        SupportedStreamConfigRange::new(ch, lo, hi, SupportedBufferSize::Unknown, f)
    }

    #[test]
    fn mono_device_is_refused_naming_it() {
        let err = choose_config(
            &[range(1, 8000, 48000, SampleFormat::I16)],
            "alsa:mono",
            1,
            48000,
            SampleFormat::I16,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            EarsError::TooFewChannels {
                channels: 1,
                wanted: 1,
                ..
            }
        ));
        assert!(err.to_string().contains("alsa:mono"));
    }

    #[test]
    fn rate_and_format_are_checked_and_the_narrowest_config_chosen() {
        let cfgs = [
            range(2, 44100, 48000, SampleFormat::I16),
            range(4, 8000, 96000, SampleFormat::I16),
            range(2, 16000, 16000, SampleFormat::F32),
        ];
        let c = choose_config(&cfgs, "d", 1, 48000, SampleFormat::I16).unwrap();
        assert_eq!(c.channels(), 2);
        let c = choose_config(&cfgs, "d", 1, 16000, SampleFormat::I16).unwrap();
        assert_eq!(c.channels(), 4);
        let err = choose_config(&cfgs, "d", 1, 192000, SampleFormat::I16).unwrap_err();
        assert!(
            err.to_string().contains("192000 Hz") && err.to_string().contains("8000..96000"),
            "{err}"
        );
        let err = choose_config(&cfgs, "d", 1, 48000, SampleFormat::U8).unwrap_err();
        assert!(matches!(err, EarsError::UnsupportedFormat { .. }), "{err}");
    }

    #[test]
    fn every_common_format_converts_to_the_same_level() {
        let pick = Pick {
            left: 1,
            right: 0,
            channels: 2,
        };
        let (mut p, mut c) = rtrb::RingBuffer::new(16);
        let over = RingStats::default();
        let (mut gaps, mut gap_rx) = rtrb::RingBuffer::<u64>::new(8);
        copy_block(
            &[0i16, i16::MAX, 0, i16::MIN],
            &pick,
            &mut p,
            &mut gaps,
            &over,
        );
        copy_block(&[0.0f32, 1.0, 0.0, -1.0], &pick, &mut p, &mut gaps, &over);
        copy_block(&[128u8, 255, 128, 0], &pick, &mut p, &mut gaps, &over);
        let mut v = Vec::new();
        while let Ok(x) = c.pop() {
            v.push(x);
        }
        // Left is channel 1, right channel 0.
        for chunk in v.chunks(4) {
            assert!(
                (chunk[0] - 1.0).abs() < 0.01 && chunk[1].abs() < 0.01,
                "{v:?}"
            );
            assert!(
                (chunk[2] + 1.0).abs() < 0.01 && chunk[3].abs() < 0.01,
                "{v:?}"
            );
        }
        // A full ring counts the frames it could not take.
        copy_block(&[0.5f32; 40], &pick, &mut p, &mut gaps, &over);
        assert_eq!(over.overruns.load(Ordering::Relaxed), 20 - 8);
        // And marks where the gap lies: after the frames it did write.
        assert_eq!(
            gap_rx.pop().ok(),
            Some(over.written.load(Ordering::Relaxed))
        );
    }
}
