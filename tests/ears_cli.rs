//! `earshot devices` and `earshot listen` end to end: the simulated world through the real
//! FFT path, and a real ALSA device (defined in a config file, fed from a file this test
//! writes) through cpal.

use std::process::Command;

fn earshot() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_earshot"));
    c.env_remove("RUST_LOG");
    c
}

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
    let rate = 48_000u32;
    let mut raw = Vec::new();
    for i in 0..rate * 3 {
        let s = (std::f64::consts::TAU * 2000.0 * f64::from(i) / f64::from(rate)).sin();
        for db in [-6.0f64, -12.0] {
            let v = (10f64.powf(db / 20.0) * s * 32767.0).round() as i16;
            raw.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(dir.join("tone.raw"), raw).unwrap();
    let conf = format!(
        "pcm.listen_raw {{ type file slave.pcm \"null\" file \"/dev/null\" infile \"{}\" format \"raw\" }}\n\
         pcm.listen_mic {{ type plug slave {{ pcm \"listen_raw\" format S16_LE rate {rate} channels 2 }} \
         hint {{ show on description \"earshot listen test\" }} }}\n",
        dir.join("tone.raw").display()
    );
    std::fs::write(dir.join("mic.conf"), conf).unwrap();
    let alsa = format!(
        "/usr/share/alsa/alsa.conf:{}",
        dir.join("mic.conf").display()
    );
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
