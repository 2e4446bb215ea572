//! Errors of the ears. Messages name the device and the fix; variant docs say what the
//! caller should do.

/// What went wrong hearing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EarsError {
    /// No input device of that name. Give up: pick one of those listed.
    #[error("no audio input device {name:?}; available input devices: {}", list(.available))]
    NoSuchDevice {
        /// The name asked for.
        name: String,
        /// The input devices found (id and description).
        available: Vec<String>,
    },
    /// No default input device. Give up: name a device.
    #[error(
        "no default audio input device (is a microphone connected, and is the user in the \
         `audio` group?); available input devices: {}", list(.available)
    )]
    NoDefaultDevice {
        /// The input devices found.
        available: Vec<String>,
    },
    /// No output device of that name (the beacon plays through one). Pick one listed.
    #[error("no audio output device {name:?}; available output devices: {}", list(.available))]
    NoSuchOutput {
        /// The name asked for.
        name: String,
        /// The output devices found (id and description).
        available: Vec<String>,
    },
    /// No default output device. Name one.
    #[error(
        "no default audio output device (is a speaker connected, and is the user in the \
         `audio` group?); available output devices: {}", list(.available)
    )]
    NoDefaultOutput {
        /// The output devices found.
        available: Vec<String>,
    },
    /// The device has too few input channels for the channels configured.
    #[error(
        "audio device {device:?} has {channels} input channel(s), but channel {wanted} is \
         configured (channels count from 0); earshot needs two microphones: use a stereo \
         input or set the channel indices"
    )]
    TooFewChannels {
        /// The device.
        device: String,
        /// Channels it offers.
        channels: u16,
        /// The highest channel index configured.
        wanted: u16,
    },
    /// The rate is not offered by the device. Give up: choose one listed.
    #[error("audio device {device:?} cannot capture at {rate_hz} Hz; it offers {offered}")]
    UnsupportedRate {
        /// The device.
        device: String,
        /// The rate asked for.
        rate_hz: u32,
        /// What it offers.
        offered: String,
    },
    /// The device's sample format is not one earshot reads.
    #[error("audio device {device:?} delivers samples as {format}, which earshot cannot read")]
    UnsupportedFormat {
        /// The device.
        device: String,
        /// The format.
        format: String,
    },
    /// The band does not fit below Nyquist. Give up: fix the band or the rate.
    #[error(
        "band {low_hz}..{high_hz} Hz does not fit in 0..{nyquist_hz} Hz (half the sample \
         rate): lower the band or raise the rate"
    )]
    BandOutsideNyquist {
        /// Lower edge.
        low_hz: f64,
        /// Upper edge.
        high_hz: f64,
        /// Half the sample rate.
        nyquist_hz: f64,
    },
    /// Inconsistent meter settings.
    #[error("ears settings: {0}")]
    Config(String),
    /// The audio backend failed to open or start the stream. Retry, or check the device.
    #[error("audio device {device:?}: {message}")]
    Backend {
        /// The device.
        device: String,
        /// The backend's message.
        message: String,
    },
    /// The stream reported an error or the device disappeared mid-run. Reopen the device.
    #[error("audio stream of {device:?} failed: {message}")]
    StreamFailed {
        /// The device.
        device: String,
        /// The backend's message.
        message: String,
    },
}

fn list(v: &[String]) -> String {
    if v.is_empty() {
        "none".to_string()
    } else {
        v.join(", ")
    }
}
