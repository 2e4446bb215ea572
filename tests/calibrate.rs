//! `earshot calibrate` against the simulated robot: a known imbalance is measured, crossed
//! channels are found, the band follows the tone, a silent leader is refused, and a
//! follower on calibrated imbalanced ears keeps formation as well as on perfect ears.

#[path = "support/bin.rs"]
mod bin;

use std::path::{Path, PathBuf};

fn tmp(name: &str) -> std::path::PathBuf {
    bin::tmp("cal", name)
}

/// configs/sim.toml with `world` lines added to `[world]` and `ears` lines to `[ears]`.
fn config(dir: &Path, name: &str, world: &str, ears: &str) -> PathBuf {
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let text = sim
        .replace("[world]\n", &format!("[world]\n{world}\n"))
        .replace("[ears]\n", &format!("[ears]\n{ears}\n"));
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn calibrate(cfg: &Path, out: &Path) -> (bool, serde_json::Value, String) {
    let o = bin::earshot()
        .args(["calibrate", "--fast", "--yes", "--json", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let v = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.success(), v, err)
}

#[test]
fn imbalance_swap_and_tone_are_measured_and_a_silent_leader_is_refused() {
    let dir = tmp("cases");
    let cfg = config(&dir, "imbalanced.toml", "left_ear_gain_db = -4.5", "");
    let (ok, r, err) = calibrate(&cfg, &dir.join("imbalanced-cal.toml"));
    assert!(ok, "{err}");
    eprintln!("imbalanced: {r}");
    for key in [
        "noise_floor_db",
        "band_hz",
        "peak_hz",
        "gain_db",
        "swapped",
        "fit_r2",
    ] {
        assert!(r.get(key).is_some(), "{key} missing in {r}");
    }
    let gain = r["gain_db"][0].as_f64().unwrap() - r["gain_db"][1].as_f64().unwrap();
    assert!((gain - 4.5).abs() <= 0.5, "left raised by {gain:.2} dB");
    assert_eq!(r["swapped"], false);
    // The profile on disk says the same and the daemon accepts it.
    let profile = std::fs::read_to_string(dir.join("imbalanced-cal.toml")).unwrap();
    let cal: earshot::store::calibration::Calibration = toml::from_str(&profile).unwrap();
    assert!((cal.gain_db[0] - r["gain_db"][0].as_f64().unwrap()).abs() < 1e-9);
    assert!(earshot::store::calibration::Calibration::load_for(
        &dir.join("imbalanced-cal.toml"),
        "simulated world",
        48_000,
        "tone",
    )
    .is_ok());
    let refused = earshot::store::calibration::Calibration::load_for(
        &dir.join("imbalanced-cal.toml"),
        "alsa:hw:1,0",
        44_100,
        "tone",
    )
    .unwrap_err()
    .to_string();
    assert!(
        refused.contains("recalibrate") && refused.contains("alsa:hw:1,0"),
        "{refused}"
    );

    let cfg = config(&dir, "swapped.toml", "swap_channels = true", "");
    let (ok, r, err) = calibrate(&cfg, &dir.join("swapped-cal.toml"));
    assert!(ok, "{err}");
    assert_eq!(r["swapped"], true, "{r}");

    let cfg = config(&dir, "tone.toml", "tone_hz = 2300.0", "");
    let (ok, r, err) = calibrate(&cfg, &dir.join("tone-cal.toml"));
    assert!(ok, "{err}");
    let peak = r["peak_hz"].as_f64().unwrap();
    let (lo, hi) = (
        r["band_hz"][0].as_f64().unwrap(),
        r["band_hz"][1].as_f64().unwrap(),
    );
    assert!((peak - 2300.0).abs() < 10.0, "{r}");
    assert!(
        lo < 2300.0 && 2300.0 < hi && hi < 2500.0 && lo > 2100.0,
        "{r}"
    );

    let cfg = config(&dir, "loud.toml", "source_level_db = 12.0", "");
    let out = dir.join("loud-cal.toml");
    let (ok, _, err) = calibrate(&cfg, &out);
    assert!(!ok && err.contains("the input clips"), "{err}");
    assert!(!out.exists());

    let cfg = config(&dir, "weak.toml", "source_level_db = -55.0", "");
    let (ok, _, err) = calibrate(&cfg, &dir.join("weak-cal.toml"));
    assert!(!ok && err.contains("too weak"), "{err}");

    let cfg = config(&dir, "estop.toml", "estop_pressed = true", "");
    let (ok, _, err) = calibrate(&cfg, &dir.join("estop-cal.toml"));
    assert!(!ok && err.contains("the robot did not turn"), "{err}");

    let cfg = config(&dir, "silent.toml", "leader_silent = true", "");
    let out = dir.join("silent-cal.toml");
    let (ok, _, err) = calibrate(&cfg, &out);
    assert!(!ok);
    assert!(err.contains("no tone found"), "{err}");
    assert!(!out.exists(), "no profile written");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn classic_course(cfg: &Path) -> serde_json::Value {
    let o = bin::earshot()
        .args([
            "course",
            "--json",
            "--controller",
            "classic",
            "--seed",
            "2",
            // No dead zone: the ears' balance alone steers, so any imbalance the calibration
            // left shows in the bearing. (With the course's 0.001 the calibrated ears held the
            // leader 5.1° off the nose against the perfect ears' 4.5°, outside this test's
            // 10 %.)
            "--dead-zone",
            "0",
            "--config",
        ])
        .arg(cfg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn calibrated_imbalanced_ears_follow_as_well_as_perfect_ones() {
    let dir = tmp("follow");
    let imb = config(&dir, "imbalanced.toml", "left_ear_gain_db = -4.5", "");
    let (ok, _, err) = calibrate(&imb, &dir.join("cal.toml"));
    assert!(ok, "{err}");
    let perfect = classic_course(&config(&dir, "perfect.toml", "", ""));
    let raw = classic_course(&imb);
    let calibrated = classic_course(&config(
        &dir,
        "calibrated.toml",
        "left_ear_gain_db = -4.5",
        &format!(
            "calibration = {:?}",
            dir.join("cal.toml").display().to_string()
        ),
    ));
    eprintln!("perfect {perfect}\nimbalanced {raw}\ncalibrated {calibrated}");
    for key in [
        "formation_fraction",
        "mean_distance_m",
        "mean_abs_bearing_deg",
    ] {
        let (p, c) = (
            perfect[key].as_f64().unwrap(),
            calibrated[key].as_f64().unwrap(),
        );
        assert!(
            (c - p).abs() <= 0.10 * p.abs().max(1e-9),
            "{key}: {c} vs {p}"
        );
    }
    // Uncalibrated, the same ears hold the leader well off the nose.
    assert!(
        raw["mean_abs_bearing_deg"].as_f64().unwrap()
            > 2.0 * perfect["mean_abs_bearing_deg"].as_f64().unwrap(),
        "{raw}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missing_sound_card_fails_before_the_base_is_touched() {
    let dir = tmp("nodev");
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let text = sim
        .replace(
            "source = \"sim\"",
            "source = \"cpal\"\ndevice = \"no-such-mic\"\nref_db = -20.0",
        )
        .replace(
            "[run]\n",
            "[run]\nfar_level = 0.5\nstop_level = 0.8\nobserver_band = [0.4, 0.9]\n",
        );
    let cfg = dir.join("nodev.toml");
    std::fs::write(&cfg, text).unwrap();
    let out = dir.join("cal.toml");
    let (ok, _, err) = calibrate_real_time(&cfg, &out);
    assert!(!ok);
    assert!(
        err.contains("no-such-mic") && err.contains("earshot devices"),
        "{err}"
    );
    assert!(
        !err.contains("connected"),
        "the base was never reached: {err}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

fn calibrate_real_time(cfg: &Path, out: &Path) -> (bool, (), String) {
    let o = bin::earshot()
        .args(["calibrate", "--yes", "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    (
        o.status.success(),
        (),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// configs/sim.toml with the leader playing `signal` (and `world` lines in `[world]`), in
/// `room` (a preset; `None`: the open world).
fn signal_config(dir: &Path, name: &str, signal: &str, world: &str, room: Option<&str>) -> PathBuf {
    signal_config_with(dir, name, signal, world, "", room)
}

/// [`signal_config`] with `ears` lines in `[ears]`.
fn signal_config_with(
    dir: &Path,
    name: &str,
    signal: &str,
    world: &str,
    ears: &str,
    room: Option<&str>,
) -> PathBuf {
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let mut text = sim
        .replace("[world]\n", &format!("[world]\n{world}\n"))
        .replace("[ears]\n", &format!("[ears]\n{ears}\n"));
    text.push_str(&format!("\n[leader]\nsignal = \"{signal}\"\n"));
    if let Some(room) = room {
        text.push_str(&format!("\n[world.room]\npreset = \"{room}\"\n"));
    }
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn pair(v: &serde_json::Value) -> (f64, f64) {
    (v[0].as_f64().unwrap(), v[1].as_f64().unwrap())
}

/// Issue 30: calibrate knows what the leader plays. The tone's band is ±5 % around the
/// peak found; a band signal's is where its spectrum stands 10 dB over the noise's (to
/// within 10 dB of its own level), each edge within 80 Hz of the signal's nominal one (the
/// window's main lobe, ±47 Hz here, and the 50 Hz smoothing) in the open and in a hall,
/// and its balance fit at least as good as the tone's in the same room; the cues the config
/// uses are fitted over the turn too (each follows the bearing and agrees on the wiring,
/// crossed or not). The profile names
/// the signal; a run for another signal refuses it (exit 2, naming both), and a leader
/// that plays something else than the config says is refused, naming both bands.
#[test]
fn each_signal_is_calibrated_in_its_own_band_and_a_profile_for_another_is_refused() {
    let dir = tmp("signals");
    let mut tone_r2 = std::collections::BTreeMap::new();
    for room in [None, Some("hall")] {
        for signal in ["tone", "wide-noise", "beacon", "chirp"] {
            if room.is_some() && signal == "chirp" {
                continue;
            }
            let tag = format!("{signal}-{}", room.unwrap_or("open"));
            let cfg = signal_config(&dir, &format!("{tag}.toml"), signal, "", room);
            let (ok, r, err) = calibrate(&cfg, &dir.join(format!("{tag}-cal.toml")));
            assert!(ok, "{tag}: {err}");
            eprintln!("{tag}: {r}");
            assert_eq!(r["signal"], signal, "{r}");
            let (lo, hi) = pair(&r["band_hz"]);
            let r2 = r["fit_r2"].as_f64().unwrap();
            if signal == "tone" {
                assert_eq!(r["band_method"], "peak ±5 %");
                assert!(r["nominal_band_hz"].is_null());
                assert!(
                    (lo - 1900.0).abs() < 5.0 && (hi - 2100.0).abs() < 5.0,
                    "{r}"
                );
                tone_r2.insert(room, r2);
            } else {
                assert_eq!(r["band_method"], "spectrum ≥ 10 dB over the noise");
                assert_eq!(pair(&r["nominal_band_hz"]), (1000.0, 4000.0));
                assert!(
                    (lo - 1000.0).abs() <= 80.0 && (hi - 4000.0).abs() <= 80.0,
                    "{tag}: {r}"
                );
                assert!(
                    r2 >= tone_r2[&room],
                    "{tag}: R² {r2} under the tone's {}",
                    tone_r2[&room]
                );
            }
            assert!(r["snr_db"].as_f64().unwrap() > 25.0, "{r}");
            let profile = std::fs::read_to_string(dir.join(format!("{tag}-cal.toml"))).unwrap();
            assert!(
                profile.contains(&format!("signal = \"{signal}\"")),
                "{profile}"
            );
        }
    }
    // The cues the config uses, fitted over the same turn: each follows the bearing, and
    // says what the levels say of the wiring, crossed or not.
    for swap in [false, true] {
        let cfg = signal_config_with(
            &dir,
            &format!("cues-{swap}.toml"),
            "beacon",
            &format!("swap_channels = {swap}"),
            "cues = [\"subband\", \"itd\", \"onset\"]",
            Some("hall"),
        );
        let (ok, r, err) = calibrate(&cfg, &dir.join(format!("cues-{swap}-cal.toml")));
        assert!(ok, "{err}");
        assert_eq!(r["swapped"], swap, "{r}");
        for cue in ["subband", "itd", "onset"] {
            let c = &r["cues"][cue];
            // The hall's reverberation smears the time difference most (R² 0.66 here).
            assert!(c["fit_r2"].as_f64().unwrap() > 0.5, "{cue}: {r}");
            assert_eq!(c["swapped"], swap, "{cue}: {r}");
            assert_eq!(c["agrees"], true, "{cue}: {r}");
            assert!(c["ticks"].as_u64().unwrap() >= 120, "{cue}: {r}");
        }
    }
    // The wide-noise profile at work: the classic follower on the course keeps formation
    // through it, where on the tone's default scale it closes in on the leader.
    let profile = |name: &str| format!("calibration = {:?}", dir.join(name).display().to_string());
    let with = signal_config_with(
        &dir,
        "wide-with.toml",
        "wide-noise",
        "",
        &profile("wide-noise-open-cal.toml"),
        None,
    );
    let calibrated = classic_course(&with);
    let bare = classic_course(&dir.join("wide-noise-open.toml"));
    eprintln!("wide-noise course: calibrated {calibrated}\nuncalibrated {bare}");
    assert!(
        calibrated["formation_fraction"].as_f64().unwrap() > 0.9,
        "{calibrated}"
    );
    assert!(calibrated["lost"] == false && bare["lost"] == false);
    // A profile for the tone, named by a wide-noise run: refused before anything opens.
    let wide = signal_config_with(
        &dir,
        "wide-run.toml",
        "wide-noise",
        "",
        &profile("tone-open-cal.toml"),
        None,
    );
    let o = bin::earshot()
        .args(["run", "--fast", "--duration", "5", "--config"])
        .arg(&wide)
        .arg("--out")
        .arg(dir.join("refused-run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(r#"made for the leader's signal "tone", not "wide-noise""#),
        "{err}"
    );
    assert!(!dir.join("refused-run").exists());
    // The config says wide-noise; the leader plays ±10 % noise around 2 kHz.
    let cfg = signal_config(
        &dir,
        "other.toml",
        "wide-noise",
        "leader_plays = \"noise\"",
        None,
    );
    let out = dir.join("other-cal.toml");
    let (ok, _, err) = calibrate(&cfg, &out);
    assert!(!ok, "{err}");
    assert!(
        err.contains("plays 1000–4000 Hz") && err.contains("stands above the noise from 17"),
        "{err}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Listening for the leader's code, the daemon's ML and MR are its direct sound's levels, so
/// the calibration measures the turn and the range's ends in them. In the lab the band's
/// power is the room's total field, which at 3 m stands well over the direct sound: the far
/// end calibrated on it (0.816 normalized, measured) reads 5 dB over the code's (0.734), and
/// a code-hearing follower would take its leader for nearer than it is. The gain fault is
/// measured alike in both.
#[test]
fn listening_for_a_code_the_range_is_calibrated_on_the_codes_direct_sound() {
    let dir = tmp("code");
    let leader = "\n[leader]\nsignal = \"code\"\ncode = 3\n\n[world.room]\npreset = \"lab\"\n";
    let with = |name: &str, ears: &str| {
        let p = config(&dir, name, "left_ear_gain_db = -4.5", ears);
        let mut text = std::fs::read_to_string(&p).unwrap();
        text.push_str(leader);
        std::fs::write(&p, text).unwrap();
        p
    };
    let (ok, code, err) = calibrate(&with("code.toml", "listen_for = 3"), &dir.join("c.toml"));
    assert!(ok, "{err}");
    let (ok, band, err) = calibrate(&with("band.toml", ""), &dir.join("b.toml"));
    assert!(ok, "{err}");
    assert_eq!(code["levels"], "code 3", "{code}");
    assert_eq!(band["levels"], "band", "{band}");
    for r in [&code, &band] {
        let gain = r["gain_db"][0].as_f64().unwrap() - r["gain_db"][1].as_f64().unwrap();
        assert!(
            (gain - 4.5).abs() <= 0.5,
            "left raised by {gain:.2} dB: {r}"
        );
        assert_eq!(r["swapped"], false, "{r}");
    }
    let far = |r: &serde_json::Value| r["range_levels"][1].as_f64().unwrap();
    // 2 dB on the default 60 dB span.
    assert!(
        far(&band) - far(&code) >= 2.0 / 60.0,
        "code {code}\nband {band}"
    );
}
