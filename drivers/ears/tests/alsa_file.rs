//! The real cpal/ALSA capture path with no sound card: an ALSA PCM defined in a config file
//! (the `file` plugin over `null`, wrapped in `plug`), fed from a raw file this test writes.
//! cpal enumerates, opens and reads it exactly as it would a microphone
//! (research/no-hardware.md §2).

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use earshot_ears::{power_db, BandConfig, BandMeter, Capture, CaptureConfig, EarsError, PcmSource};

const RATE: u32 = 48_000;

/// Writes the tone file and the ALSA config once, and points alsa-lib at them. Must run
/// before the first cpal host is created in this process (alsa-lib reads its config once).
fn setup() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("earshot-alsa-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 3 s of 2 kHz, left −6 dBFS and right −12 dBFS, S16LE interleaved, then 1 s of
        // silence (the plugin repeats the last period at end of file).
        let (a_l, a_r) = (10f64.powf(-6.0 / 20.0), 10f64.powf(-12.0 / 20.0));
        let mut raw = Vec::new();
        for i in 0..(RATE * 4) {
            let s = if i < RATE * 3 {
                (std::f64::consts::TAU * 2000.0 * f64::from(i) / f64::from(RATE)).sin()
            } else {
                0.0
            };
            for a in [a_l, a_r] {
                let v = (a * s * 32767.0).round() as i16;
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
        let raw_path = dir.join("tone.raw");
        std::fs::write(&raw_path, raw).unwrap();
        let conf = format!(
            r#"pcm.earshot_raw {{
    type file
    slave.pcm "null"
    file "/dev/null"
    infile "{}"
    format "raw"
}}
pcm.earshot_mic {{
    type plug
    slave {{ pcm "earshot_raw" format S16_LE rate {RATE} channels 2 }}
    hint {{ show on description "earshot test microphone (raw file)" }}
}}
"#,
            raw_path.display()
        );
        let conf_path = dir.join("earshot-mic.conf");
        std::fs::write(&conf_path, conf).unwrap();
        std::env::set_var(
            "ALSA_CONFIG_PATH",
            format!("/usr/share/alsa/alsa.conf:{}", conf_path.display()),
        );
        dir
    })
}

fn capture_cfg(device: &str) -> CaptureConfig {
    CaptureConfig {
        device: Some(device.into()),
        sample_rate_hz: Some(RATE),
        // The file's own format: the plug layer loses samples when it converts.
        sample_format: Some("i16".into()),
        ..CaptureConfig::default()
    }
}

#[test]
fn alsa_device_from_a_config_file_gives_the_expected_balance() {
    setup();
    let host = cpal::default_host();
    let mut cap = Capture::open(&host, &capture_cfg("earshot_mic")).expect("open the ALSA PCM");
    assert_eq!(cap.sample_rate_hz(), RATE);
    assert!(cap.name().contains("earshot_mic"), "{}", cap.name());
    // Read one second of audio (the null slave has no clock: it arrives at once).
    let mut pcm = Vec::new();
    let end = Instant::now() + Duration::from_secs(10);
    while pcm.len() < 2 * RATE as usize && Instant::now() < end {
        if cap.pull(RATE as usize, &mut pcm).unwrap() == 0 {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    assert!(pcm.len() >= 2 * RATE as usize, "only {} samples", pcm.len());
    pcm.truncate(2 * RATE as usize);
    let cfg = BandConfig {
        band_low_hz: 1800.0,
        band_high_hz: 2200.0,
        ..BandConfig::around(RATE, 2000.0)
    };
    let mut meter = BandMeter::new(cfg).unwrap();
    let mut frames = Vec::new();
    meter.process(&pcm, &mut frames);
    let n = frames.len() as f64;
    let l = power_db(frames.iter().map(|f| f.left).sum::<f64>() / n);
    let r = power_db(frames.iter().map(|f| f.right).sum::<f64>() / n);
    assert!(
        (l - r - 6.0).abs() < 0.2,
        "balance {} dB (L {l:.2}, R {r:.2})",
        l - r
    );
    assert!((l + 9.03).abs() < 0.3, "left {l:.2} dB");
}

#[test]
fn unknown_device_lists_the_available_ones() {
    setup();
    let host = cpal::default_host();
    let err = match Capture::open(&host, &capture_cfg("no-such-mic")) {
        Err(e) => e,
        Ok(_) => panic!("opened a device that does not exist"),
    };
    assert!(matches!(err, EarsError::NoSuchDevice { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("no-such-mic") && msg.contains("earshot_mic"),
        "{msg}"
    );
}

/// Issue 15.3: the file PCM delivers faster than real time, so the capture's ring overruns;
/// on the real capture path every overrun is reported as a gap and the meter restarts at
/// it, no frame reading the tone off. (ALSA's periods here are whole periods of the tone, so
/// a splice would not show in the level; `Ears`' own test shows that it does otherwise.)
#[test]
fn overruns_are_gaps_no_frame_spans() {
    setup();
    let host = cpal::default_host();
    let cap = Capture::open(&host, &capture_cfg("earshot_mic")).expect("open the ALSA PCM");
    let cfg = BandConfig {
        band_low_hz: 1800.0,
        band_high_hz: 2200.0,
        ..BandConfig::around(RATE, 2000.0)
    };
    let mut ears = earshot_ears::Ears::new(Box::new(cap), cfg).unwrap();
    let mut frames = Vec::new();
    let end = Instant::now() + Duration::from_secs(10);
    // Read until the reader has come past a gap (it lies where the ring was full).
    while (ears.gaps() == 0 || frames.len() < 200) && Instant::now() < end {
        let got = ears.poll().unwrap().frames.to_vec();
        if got.is_empty() {
            std::thread::sleep(Duration::from_millis(5));
        }
        frames.extend(got);
    }
    assert!(
        ears.overruns() > 0,
        "the file outran the reader: overruns expected"
    );
    assert!(
        ears.gaps() > 0,
        "{} overruns, no gap reported",
        ears.overruns()
    );
    // The tone plays to the file's end, then silence: judge the frames before the two
    // windows that span the end (those join tone and silence, not two sides of a gap).
    let end = frames
        .iter()
        .position(|f| f.left_db < -100.0)
        .unwrap_or(frames.len());
    let judged = &frames[..end.saturating_sub(2)];
    assert!(
        judged.len() > 50,
        "{} frames before the file's end",
        judged.len()
    );
    for f in judged {
        assert!(
            (f.left_db + 9.03).abs() < 0.1,
            "a frame read {:.2} dB",
            f.left_db
        );
    }
}
