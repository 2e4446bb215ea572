//! `earshot devices` and `earshot listen` end to end: the simulated world through the real
//! FFT path, and a real ALSA device (defined in a config file, fed from a file this test
//! writes) through cpal.

#[path = "support/bin.rs"]
mod bin;

use bin::earshot;

#[path = "support/devices.rs"]
mod devices;

fn updates(out: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(out)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

#[test]
fn listen_sim_json_reports_levels_balance_and_the_tone() {
    let out = earshot()
        .args(["listen", "--sim", "--seconds", "1.5", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let u = updates(&out.stdout);
    // About ten updates a second (the first waits for a full window).
    assert!((11..=16).contains(&u.len()), "{} updates", u.len());
    for v in &u {
        for key in [
            "t",
            "left_db",
            "right_db",
            "balance_db",
            "subband_balance_db",
            "itd_ms",
            "onset_balance_db",
            "onset_itd_ms",
            "onsets",
            "peak_hz",
            "overruns",
        ] {
            assert!(v.get(key).is_some(), "{key} missing: {v}");
        }
        // The follower starts 1.5 m straight behind the leader: balanced ears, no time
        // difference, no onset in a steady tone, nothing lost. (A tone's sub-bands but one
        // hold only noise: their median balance is noise's, not asserted.)
        assert!(v["balance_db"].as_f64().unwrap().abs() < 0.5, "{v}");
        assert!(v["itd_ms"].as_f64().unwrap().abs() < 0.05, "{v}");
        assert_eq!(v["onsets"], 0, "{v}");
        assert_eq!(v["overruns"], 0, "{v}");
        let peak = v["peak_hz"].as_f64().unwrap();
        assert!((peak - 2000.0).abs() < 5.0, "{peak}");
    }
}

#[test]
fn listen_to_an_alsa_device_from_a_config_file() {
    let dir = std::env::temp_dir().join(format!("earshot-listen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let alsa = devices::tone_device(&dir, "listen_mic", (-6.0, -12.0));
    let devices = earshot()
        .args(["devices", "--json"])
        .env("ALSA_CONFIG_PATH", &alsa)
        .output()
        .unwrap();
    assert!(devices.status.success());
    let d: serde_json::Value = serde_json::from_slice(&devices.stdout).unwrap();
    let ids: Vec<&str> = d["audio_inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["id"].as_str().unwrap())
        .collect();
    assert!(ids.contains(&"alsa:listen_mic"), "{ids:?}");
    let out = earshot()
        .args([
            "listen",
            "--device",
            "listen_mic",
            "--rate",
            "48000",
            "--format",
            "i16",
            "--seconds",
            "0.6",
            "--json",
        ])
        .env("ALSA_CONFIG_PATH", &alsa)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let u = updates(&out.stdout);
    assert!(!u.is_empty());
    let mut lost = 0;
    for v in &u {
        let b = v["balance_db"].as_f64().unwrap();
        assert!((b - 6.0).abs() < 0.2, "{v}");
        // The capture's count of lost frames is reported and only grows: a file-fed PCM
        // delivers faster than real time, so its ring does overflow.
        let o = v["overruns"]
            .as_u64()
            .unwrap_or_else(|| panic!("overruns in {v}"));
        assert!(o >= lost, "{v}");
        lost = o;
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn listen_to_a_missing_device_lists_what_exists() {
    let out = earshot()
        .args(["listen", "--device", "no-such-mic", "--seconds", "0.1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no-such-mic") && err.contains("available input devices"),
        "{err}"
    );
}

#[test]
fn a_band_above_nyquist_is_refused() {
    let out = earshot()
        .args([
            "listen",
            "--sim",
            "--band",
            "20000..30000",
            "--seconds",
            "0.1",
        ])
        .output()
        .unwrap();
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("24000") && err.contains("20000"), "{err}");
}

/// The power share of `x` (samples at `fs`) between `lo` and `hi` Hz, and the strongest
/// frequency, by a naive DFT.
fn spectrum_share(x: &[f64], fs: f64, lo: f64, hi: f64) -> (f64, f64) {
    let n = x.len();
    let (mut inside, mut total, mut peak) = (0.0, 0.0, (0.0, 0.0));
    for k in 1..n / 2 {
        let w = std::f64::consts::TAU * k as f64 / n as f64;
        let (re, im) = x.iter().enumerate().fold((0.0, 0.0), |(re, im), (i, v)| {
            (re + v * (w * i as f64).cos(), im - v * (w * i as f64).sin())
        });
        let p = re * re + im * im;
        let hz = k as f64 * fs / n as f64;
        total += p;
        if (lo..=hi).contains(&hz) {
            inside += p;
        }
        if p > peak.0 {
            peak = (p, hz);
        }
    }
    (inside / total, peak.1)
}

#[test]
fn the_beacon_plays_the_signal_at_its_rate_level_and_spectrum() {
    let dir = std::env::temp_dir().join(format!("earshot-beacon-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("out.raw");
    let conf = format!(
        "pcm.beacon_raw {{ type file slave.pcm \"null\" file \"{}\" format \"raw\" }}\n\
         pcm.beacon_spk {{ type plug slave {{ pcm \"beacon_raw\" format S16_LE rate 48000 channels 2 }} \
         hint {{ show on description \"earshot beacon test\" }} }}\n",
        out.display()
    );
    std::fs::write(dir.join("spk.conf"), conf).unwrap();
    let alsa = format!(
        "/usr/share/alsa/alsa.conf:{}",
        dir.join("spk.conf").display()
    );
    let play = |signal: &str, level: &str| -> (serde_json::Value, Vec<f64>, Vec<f64>) {
        let _ = std::fs::remove_file(&out);
        let o = earshot()
            .args(["beacon", "--device", "beacon_spk", "--signal", signal])
            .args(["--level-db", level, "--seconds", "0.5", "--json"])
            .env("ALSA_CONFIG_PATH", &alsa)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        let s: Vec<f64> = bytes
            .chunks_exact(2)
            .map(|b| f64::from(i16::from_le_bytes([b[0], b[1]])) / 32768.0)
            .collect();
        let l = s.iter().step_by(2).copied().collect();
        let r = s.iter().skip(1).step_by(2).copied().collect();
        (report, l, r)
    };
    let ms_db = |x: &[f64]| 10.0 * (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).log10();
    // The tone: 24,000 frames at 48 kHz, at −20 dB on both channels, at 2 kHz (so at the
    // rate asked for), then silence.
    let (report, l, r) = play("tone", "-20");
    assert_eq!(report["frames"], 24_000, "{report}");
    assert_eq!(report["sample_rate_hz"], 48_000, "{report}");
    assert_eq!(report["clipped"], 0, "{report}");
    assert!(l.len() >= 24_000, "{} frames in the file", l.len());
    for ch in [&l, &r] {
        assert!(
            (ms_db(&ch[..24_000]) + 20.0).abs() < 0.1,
            "{}",
            ms_db(&ch[..24_000])
        );
        assert!(ch[24_000..].iter().all(|v| *v == 0.0), "silence after");
    }
    let (_, peak) = spectrum_share(&l[..4800], 48_000.0, 1990.0, 2010.0);
    assert!((peak - 2000.0).abs() < 10.1, "{peak} Hz");
    // The room-proof band noise: its power inside 1–4 kHz, at the level asked for.
    let (_, l, _) = play("wide-noise", "-26");
    assert!(
        (ms_db(&l[..24_000]) + 26.0).abs() < 0.5,
        "{}",
        ms_db(&l[..24_000])
    );
    let (share, _) = spectrum_share(&l[4800..9600], 48_000.0, 1000.0, 4000.0);
    assert!(share > 0.97, "{share} of the power in 1–4 kHz");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_beacon_exits_2_and_a_missing_speaker_1_naming_it() {
    for (args, code, needle) in [
        (vec!["--level-db", "0"], 2, "allowed: -60..=-6"),
        (vec!["--signal", "whistle"], 2, "allowed: tone, noise"),
        (vec!["--seconds=-1"], 2, "--seconds"),
        (
            vec!["--device", "no-such-speaker", "--seconds", "0.1"],
            1,
            "no-such-speaker",
        ),
    ] {
        let o = earshot().arg("beacon").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// `beacon --signal code` plays code N through a real sound-card path (an ALSA
/// file PCM), and `listen --code N` hears it back through another: what was played repeats
/// every period (6144 samples), has the level asked for and fills 1–4 kHz (properties read off the
/// file, not the generator), and its own matched filter finds it far above everything
/// else while another code's hears nothing.
#[test]
fn a_played_code_is_heard_by_its_own_matched_filter_and_not_by_anothers() {
    let dir = std::env::temp_dir().join(format!("earshot-code-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("code.raw");
    let conf = format!(
        "pcm.code_raw {{ type file slave.pcm \"null\" file \"{o}\" format \"raw\" }}\n\
         pcm.code_spk {{ type plug slave {{ pcm \"code_raw\" format S16_LE rate 48000 channels 2 }} }}\n\
         pcm.code_in {{ type file slave.pcm \"null\" file \"/dev/null\" infile \"{o}\" format \"raw\" }}\n\
         pcm.code_mic {{ type plug slave {{ pcm \"code_in\" format S16_LE rate 48000 channels 2 }} }}\n",
        o = out.display()
    );
    std::fs::write(dir.join("code.conf"), conf).unwrap();
    let alsa = format!(
        "/usr/share/alsa/alsa.conf:{}",
        dir.join("code.conf").display()
    );
    let o = earshot()
        .args([
            "beacon", "--device", "code_spk", "--signal", "code", "--code", "5",
        ])
        .args(["--level-db", "-20", "--seconds", "1", "--json"])
        .env("ALSA_CONFIG_PATH", &alsa)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&out).unwrap();
    let l: Vec<f64> = bytes
        .chunks_exact(4)
        .map(|b| f64::from(i16::from_le_bytes([b[0], b[1]])) / 32768.0)
        .take(48_000)
        .collect();
    assert_eq!(l.len(), 48_000);
    let period = earshot_ears::code::CODE_PERIOD;
    let worst = (0..48_000 - period)
        .map(|i| (l[i] - l[i + period]).abs())
        .fold(0.0, f64::max);
    assert!(worst < 3.0 / 32768.0, "not periodic: {worst}");
    let ms = 10.0 * (l.iter().map(|v| v * v).sum::<f64>() / l.len() as f64).log10();
    assert!((ms + 20.0).abs() < 0.1, "{ms} dB");
    let (share, _) = spectrum_share(&l[..period], 48_000.0, 1000.0, 4000.0);
    assert!(share > 0.99, "{share} of the power in 1–4 kHz");
    let heard = |code: &str| {
        let o = earshot()
            .args([
                "listen", "--device", "code_mic", "--rate", "48000", "--format", "i16",
            ])
            .args(["--code", code, "--seconds", "0.6", "--json"])
            .env("ALSA_CONFIG_PATH", &alsa)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // The file is read faster than real time: its second is all in the first update
        // (the silence after it, with overruns, in the later ones).
        let u = updates(&o.stdout);
        assert!(!u.is_empty());
        u[0].clone()
    };
    let own = heard("5");
    assert!(own["code_snr_db"].as_f64().unwrap() > 25.0, "{own}");
    assert!(
        own["code_balance_db"].as_f64().unwrap().abs() < 0.1,
        "{own}"
    );
    assert!(own["code_itd_ms"].as_f64().unwrap().abs() < 0.01, "{own}");
    // The band's own level: the code is all there is, so the matched filter reads it too.
    let band = own["left_db"].as_f64().unwrap();
    assert!((band + 20.0).abs() < 0.5, "{own}");
    // Another code's filter finds no arrival 13 dB over its floor: it does not hear
    // this leader at all.
    let other = heard("6");
    assert!(other["code_snr_db"].is_null(), "{other}");
    assert!(other["code_balance_db"].is_null(), "{other}");
    // `listen --config`: the device, rate and code the config's [ears] name, no flags.
    let cfg = dir.join("robot.toml");
    std::fs::write(
        &cfg,
        "[ears]\nsource = \"cpal\"\ndevice = \"code_mic\"\nsample_rate_hz = 48000\n\
         ref_db = -20.0\nlisten_for = 5\n[leader]\nsignal = \"code\"\ncode = 5\n\
         [run]\nfar_level = 0.5\nstop_level = 0.8\nobserver_band = [0.6, 0.9]\n",
    )
    .unwrap();
    let o = earshot()
        .args([
            "listen",
            "--config",
            cfg.to_str().unwrap(),
            "--format",
            "i16",
        ])
        .args(["--seconds", "0.6", "--json"])
        .env("ALSA_CONFIG_PATH", &alsa)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = updates(&o.stdout)[0].clone();
    assert!(first["code_snr_db"].as_f64().unwrap() > 25.0, "{first}");
    std::fs::remove_dir_all(&dir).ok();
}
