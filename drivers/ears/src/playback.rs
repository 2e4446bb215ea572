//! Playback through a cpal output stream: the leader's side of the sound, for a beacon
//! played by a leader robot, a laptop or a person with a speaker. The callback pulls
//! interleaved stereo f32 from a fill function (a signal generator) and converts it to the
//! device's format; frames played and samples clipped are counted.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use cpal::{FromSample, SampleFormat, SizedSample};

use crate::error::EarsError;

/// What to open.
#[derive(Debug, Clone, Default)]
pub struct PlaybackConfig {
    /// Output device id (`alsa:hw:1,0`), bare id or description; `None`: the default.
    pub device: Option<String>,
    /// Sample rate, Hz (`None`: the device's default).
    pub sample_rate_hz: Option<u32>,
    /// Sample format (`i16`, `f32`, …; `None`: the device's default).
    pub sample_format: Option<String>,
}

/// A running output stream.
pub struct Playback {
    _stream: cpal::Stream,
    frames: Arc<AtomicU64>,
    clipped: Arc<AtomicU64>,
    failure: Arc<Mutex<Option<String>>>,
    rate: u32,
    device: String,
    /// The format the stream was opened in.
    pub format: SampleFormat,
    /// The device's channel count as opened (the signal goes to the first two).
    pub channels: u16,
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

/// Output devices, as `id (description)`.
pub fn list_output_devices(host: &cpal::Host) -> Vec<String> {
    host.output_devices()
        .map(|ds| {
            ds.map(|d| format!("{} ({})", device_id(&d), device_name(&d)))
                .collect()
        })
        .unwrap_or_default()
}

fn find_output(host: &cpal::Host, name: Option<&str>) -> Result<cpal::Device, EarsError> {
    let Some(name) = name else {
        return host
            .default_output_device()
            .ok_or_else(|| EarsError::NoDefaultOutput {
                available: list_output_devices(host),
            });
    };
    let devices = host.output_devices().map_err(|e| EarsError::Backend {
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
    Err(EarsError::NoSuchOutput {
        name: name.to_string(),
        available: list_output_devices(host),
    })
}

/// Writes `stereo` (L, R, …) into a device block of `channels`, converting and clipping.
fn write_block<T>(out: &mut [T], stereo: &[f32], channels: usize, clipped: &AtomicU64)
where
    T: SizedSample + FromSample<f32>,
{
    let mut clips = 0u64;
    for (frame, lr) in out.chunks_exact_mut(channels).zip(stereo.chunks_exact(2)) {
        for (k, s) in frame.iter_mut().enumerate() {
            let v = if k < 2 { lr[k] } else { 0.0 };
            if v.abs() > 1.0 {
                clips += 1;
            }
            *s = T::from_sample_(v.clamp(-1.0, 1.0));
        }
    }
    if clips > 0 {
        clipped.fetch_add(clips, Ordering::Relaxed);
    }
}

impl Playback {
    /// Opens and starts an output stream on `host`. `make_fill` gets the sample rate
    /// opened and returns the fill function, asked for each block's frames as interleaved
    /// stereo f32 (its slice is the block's length × 2).
    pub fn open<F>(
        host: &cpal::Host,
        cfg: &PlaybackConfig,
        make_fill: impl FnOnce(u32) -> F,
    ) -> Result<Playback, EarsError>
    where
        F: FnMut(&mut [f32]) + Send + 'static,
    {
        let device = find_output(host, cfg.device.as_deref())?;
        let id = device_id(&device);
        let backend = |e: cpal::Error| EarsError::Backend {
            device: id.clone(),
            message: e.to_string(),
        };
        let default = device.default_output_config().map_err(backend)?;
        let rate = cfg.sample_rate_hz.unwrap_or(default.sample_rate());
        let format = match &cfg.sample_format {
            Some(f) => {
                crate::capture::parse_format(f).ok_or_else(|| EarsError::UnsupportedFormat {
                    device: id.clone(),
                    format: f.clone(),
                })?
            }
            None => default.sample_format(),
        };
        let configs: Vec<_> = device
            .supported_output_configs()
            .map_err(backend)?
            .collect();
        let chosen = crate::capture::choose_config(&configs, &id, 1, rate, format)?;
        let channels = chosen.channels();
        let stream_cfg = cpal::StreamConfig {
            channels,
            sample_rate: rate,
            buffer_size: cpal::BufferSize::Default,
        };
        let frames = Arc::new(AtomicU64::new(0));
        let clipped = Arc::new(AtomicU64::new(0));
        let failure = Arc::new(Mutex::new(None));
        let (cb_frames, cb_clipped) = (frames.clone(), clipped.clone());
        let ch = usize::from(channels);
        let mut stereo: Vec<f32> = Vec::new();
        let mut fill = make_fill(rate);
        let data_cb = move |data: &mut cpal::Data, _: &cpal::OutputCallbackInfo| {
            let n = data.len() / ch;
            stereo.clear();
            stereo.resize(2 * n, 0.0);
            fill(&mut stereo);
            macro_rules! write {
                ($t:ty) => {
                    if let Some(s) = data.as_slice_mut::<$t>() {
                        write_block(s, &stereo, ch, &cb_clipped)
                    }
                };
            }
            match data.sample_format() {
                SampleFormat::I8 => write!(i8),
                SampleFormat::I16 => write!(i16),
                SampleFormat::I24 => write!(cpal::I24),
                SampleFormat::I32 => write!(i32),
                SampleFormat::I64 => write!(i64),
                SampleFormat::U8 => write!(u8),
                SampleFormat::U16 => write!(u16),
                SampleFormat::U24 => write!(cpal::U24),
                SampleFormat::U32 => write!(u32),
                SampleFormat::U64 => write!(u64),
                SampleFormat::F32 => write!(f32),
                SampleFormat::F64 => write!(f64),
                _ => {}
            }
            cb_frames.fetch_add(n as u64, Ordering::Relaxed);
        };
        let cb_failure = failure.clone();
        let err_cb = move |e: cpal::Error| {
            if let Ok(mut f) = cb_failure.lock() {
                f.get_or_insert_with(|| e.to_string());
            }
        };
        let stream = device
            .build_output_stream_raw(stream_cfg, format, data_cb, err_cb, None)
            .map_err(backend)?;
        stream.play().map_err(backend)?;
        tracing::info!("playing to {id} at {rate} Hz, {channels} channels, {format}");
        Ok(Playback {
            _stream: stream,
            frames,
            clipped,
            failure,
            rate,
            device: id,
            format,
            channels,
        })
    }

    /// Frames handed to the device so far.
    pub fn frames(&self) -> u64 {
        self.frames.load(Ordering::Relaxed)
    }

    /// Samples clipped at full scale so far (each channel counted).
    pub fn clipped(&self) -> u64 {
        self.clipped.load(Ordering::Relaxed)
    }

    /// The stream's failure, if it failed.
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }

    /// The sample rate opened, Hz.
    pub fn sample_rate_hz(&self) -> u32 {
        self.rate
    }

    /// The device's id.
    pub fn device(&self) -> &str {
        &self.device
    }
}
