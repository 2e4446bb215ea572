//! `earshot room`: what the robot hears in a room, through the binary. In the open every
//! cue points the leader's way and the time difference is the far-field d·sin θ / c; in the
//! lab the steady tone's balance points the wrong way at some bearings while the default
//! beacon's does not; bad rooms, signals and placements exit 2 with the value and range.

#[path = "support/bin.rs"]
mod bin;

fn earshot(args: &[&str]) -> (i32, String, String) {
    let out = bin::earshot()
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("earshot runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn rows(args: &[&str]) -> Vec<serde_json::Value> {
    let (code, out, err) = earshot(args);
    assert_eq!(code, 0, "{args:?}: {err}");
    out.lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

fn f(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn in_the_open_every_cue_points_the_leaders_way() {
    let r = rows(&[
        "room",
        "--room",
        "anechoic",
        "--distance",
        "2",
        "--bearings",
        "-90:90:30",
        "--seconds",
        "1",
        "--json",
    ]);
    assert_eq!(r.len(), 7);
    let mut last = f64::NEG_INFINITY;
    for row in &r {
        let b = f(row, "bearing_deg");
        for key in [
            "bearing_deg",
            "distance_m",
            "left_db",
            "right_db",
            "balance_db",
        ] {
            assert!(row[key].is_number(), "{key} in {row}");
        }
        if b == 0.0 {
            assert!(row["right_sign_share"].is_null(), "{row}");
            assert!(f(row, "balance_db").abs() < 0.1, "{row}");
        } else {
            assert_eq!(f(row, "right_sign_share"), 1.0, "{row}");
            assert_eq!(f(row, "itd_sign_share"), 1.0, "{row}");
            let want = 0.3 * b.to_radians().sin() / 343.0 * 1e3;
            assert!((f(row, "itd_ms") - want).abs() < 0.05, "{row}");
        }
        // The balance rises with the bearing to the left.
        assert!(f(row, "balance_db") > last, "{r:?}");
        last = f(row, "balance_db");
    }
    // Mirror bearings mirror the balance.
    assert!((f(&r[0], "balance_db") + f(&r[6], "balance_db")).abs() < 0.5);
}

#[test]
fn in_the_lab_the_tone_misleads_and_the_beacon_does_not() {
    let args = |signal: &'static str| {
        vec![
            "room",
            "--room",
            "lab",
            "--robot=3.7,3.4,10",
            "--distance",
            "3",
            "--bearings",
            "-90:90:15",
            "--signal",
            signal,
            "--seconds",
            "1",
            "--json",
        ]
    };
    let tone = rows(&args("tone"));
    let wrong = tone
        .iter()
        .filter(|r| f(r, "bearing_deg") != 0.0 && f(r, "right_sign_share") < 0.5)
        .count();
    assert!(
        wrong >= 1,
        "the tone's balance was right everywhere: {tone:?}"
    );
    for r in rows(&args("beacon"))
        .iter()
        .filter(|r| f(r, "bearing_deg") != 0.0)
    {
        assert!(f(r, "right_sign_share") >= 0.95, "{r}");
        // A room adds reverberant energy: the far ear hears more than in the open.
        assert!(f(r, "balance_db").abs() < 20.0, "{r}");
    }
}

#[test]
fn bad_rooms_signals_and_placements_exit_2_naming_the_value() {
    for (args, needle) in [
        (vec!["--room", "gym"], "allowed: anechoic, lab, hall"),
        (
            vec!["--room-size", "10,7,3", "--rt60", "9"],
            "rt60_s = 9 s is out of range",
        ),
        (
            vec!["--room-size", "1,7,3", "--rt60", "0.5"],
            "size_m x = 1 m is out of range",
        ),
        (vec!["--signal", "whistle"], "allowed: tone, noise"),
        (vec!["--robot=20,3,0"], "outside the room"),
        (vec!["--distance", "6"], "outside the room"),
        (vec!["--bearings", "0:90"], "FROM:TO:STEP"),
        (
            vec!["--room", "anechoic", "--image-order", "2"],
            "needs a room",
        ),
        (
            vec!["--room", "lab", "--image-order", "9"],
            "image_order = 9",
        ),
    ] {
        let mut full = vec!["room"];
        full.extend(args.iter().copied());
        let (code, _, err) = earshot(&full);
        assert_eq!(code, 2, "{full:?}: {err}");
        assert!(err.contains(needle), "{full:?}: {err}");
    }
}

#[test]
fn the_map_is_a_png_of_the_room_and_counts_the_wrong_side() {
    let path = std::env::temp_dir().join(format!("earshot-room-map-{}.png", std::process::id()));
    let p = path.to_str().unwrap();
    let (code, _, err) = earshot(&[
        "room",
        "--room",
        "lab",
        "--signal",
        "tone",
        "--bearings",
        "0:0:1",
        "--seconds",
        "0.1",
        "--plot",
        p,
    ]);
    assert_eq!(code, 0, "{err}");
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // "map written to … (N of M leader positions heard on the wrong side)": the steady
    // tone in the lab is heard on the wrong side in a good share of the room.
    let (n, m) = err
        .split_once('(')
        .and_then(|(_, r)| r.split_once(" of "))
        .and_then(|(n, r)| {
            Some((
                n.parse::<f64>().ok()?,
                r.split(' ').next()?.parse::<f64>().ok()?,
            ))
        })
        .unwrap_or_else(|| panic!("{err}"));
    assert!(m > 300.0 && n / m > 0.1 && n / m < 0.6, "{err}");
    std::fs::remove_file(&path).ok();
}

/// The other sounds' baseline: a fan as loud in the band as the leader (here −16.6 dB at 1 m,
/// 2.5 m to the robot's right, against the wide-noise leader's −20 dB at 3 m) pulls the
/// level cues its way — the leader at +15° is heard on the fan's side on most ticks — where
/// without it every tick points to the leader. The fan passes the room as the leader does.
#[test]
fn a_fan_as_loud_as_the_leader_pulls_the_level_cues_its_way() {
    let args = |fan: bool| {
        let mut a = vec![
            "room",
            "--room",
            "lab",
            "--robot=5,3.5,0",
            "--bearings",
            "15:15:1",
            "--seconds",
            "2",
            "--json",
        ];
        if fan {
            a.extend(["--source", "5,1.0,-16.6,fan"]);
        }
        a
    };
    let quiet = rows(&args(false));
    let loud = rows(&args(true));
    assert_eq!(f(&quiet[0], "balance_sign_share"), 1.0, "{}", quiet[0]);
    assert!(f(&loud[0], "balance_sign_share") < 0.2, "{}", loud[0]);
    assert!(f(&loud[0], "subband_sign_share") < 0.2, "{}", loud[0]);
    // The fan adds power at both ears, more at the right (the nearer, facing it).
    assert!(f(&loud[0], "right_db") > f(&quiet[0], "right_db") + 1.0);
    // The leader playing its code, heard by its matched filter: the same fan, and the
    // leader's side on every tick, the code's balance near the direct sound's ~3 dB.
    let mut a = args(true);
    a.extend(["--signal", "code", "--code", "4"]);
    let code = rows(&a);
    assert_eq!(f(&code[0], "right_sign_share"), 1.0, "{}", code[0]);
    assert_eq!(f(&code[0], "code_balance_sign_share"), 1.0, "{}", code[0]);
    let bal = f(&code[0], "code_balance_db");
    assert!((1.5..5.0).contains(&bal), "{}", code[0]);
    assert!(f(&code[0], "code_snr_db") > 13.0, "{}", code[0]);
}

/// Bad sources exit 2 naming the flag, the value and the range, before any synthesis.
#[test]
fn bad_sources_exit_2_naming_the_value() {
    for (flag, want) in [
        ("2,1,-20,hum", "fan, voice, radio"),
        ("0.1,1,-20,fan", "at least 0.25 m from each wall"),
        ("2,1,90,fan", "-120..=40 dB"),
        ("2,1,fan", "X,Y,LEVEL_DB,SIGNAL"),
    ] {
        let (code, _, err) = earshot(&["room", "--room", "lab", "--source", flag]);
        assert_eq!(code, 2, "{flag}: {err}");
        assert!(
            err.contains("--source") && err.contains(want),
            "{flag}: {err}"
        );
    }
    let (code, _, err) = earshot(&["room", "--ego-noise-db", "10"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--ego-noise-db") && err.contains("..=0 dB"),
        "{err}"
    );
}

#[path = "peers/mod.rs"]
mod peers;

/// A room, the robot's pose (x, y m, heading °), the leader's distance (m) and bearing (°).
type Case = (&'static str, (f64, f64, f64), f64, f64);

/// The rooms' sizes and reverberation times, as the presets hold them.
fn preset(name: &str) -> ([f64; 3], f64) {
    match name {
        "lab" => ([10.0, 7.0, 3.0], 0.4),
        "hall" => ([18.0, 12.0, 5.0], 0.9),
        "office" => ([4.5, 3.6, 2.7], 0.5),
        "corridor" => ([24.0, 2.4, 2.7], 1.2),
        _ => unreachable!(),
    }
}

/// The reference's median-converged balance, dB, at each case of one room (all `cases`
/// in `room`), its walls at the preset's RT60 or at `surfaces`' absorptions.
fn reference_balances(room: &str, cases: &[&Case], surfaces: Option<[f64; 6]>) -> Vec<f64> {
    let walls = surfaces.map_or(
        serde_json::json!({}),
        |a| serde_json::json!({"alpha_by_surface": a}),
    );
    reference_balances_with(room, cases, walls)
}

/// [`reference_balances`] with the walls as `walls` says (the reference's keys: none, or
/// `alpha_by_surface`, or `alpha_by_octave` with `octave_centres_hz`).
fn reference_balances_with(room: &str, cases: &[&Case], walls: serde_json::Value) -> Vec<f64> {
    let (size, rt60) = preset(room);
    let poses: Vec<serde_json::Value> = cases
        .iter()
        .map(|&&(_, (x, y, h), d, b)| {
            let a = (h + b).to_radians();
            serde_json::json!({"robot": [x, y, h], "leader": [x + d * a.cos(), y + d * a.sin()]})
        })
        .collect();
    let mut query = serde_json::json!({
        "size_m": size, "rt60_s": rt60, "height_m": 0.4, "ear_spacing_m": 0.3,
        "aim_deg": 60.0, "band_hz": [1000.0, 4000.0], "c_m_s": 343.0,
        "max_order": 30, "poses": poses,
    });
    let tag = walls
        .as_object()
        .and_then(|o| o.keys().next().cloned())
        .unwrap_or_default();
    if let (Some(q), Some(w)) = (query.as_object_mut(), walls.as_object()) {
        q.extend(w.clone());
    }
    let dir = std::env::temp_dir().join(format!("earshot-room-ref-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{room}-{tag}.json"));
    std::fs::write(&file, query.to_string()).unwrap();
    let reference = peers::run_json("room_reference.py", &[&file]);
    std::fs::remove_file(&file).ok();
    (0..cases.len())
        .map(|k| reference["balance_db"][k].as_f64().unwrap())
        .collect()
}

/// earshot's median balance of 5 s of `wide-noise` at one case, with `extra` flags.
fn earshot_balance(&(room, (x, y, h), d, b): &Case, extra: &[&str]) -> f64 {
    let robot = format!("--robot={x},{y},{h}");
    let bearings = format!("{b}:{b}:1");
    let distance = d.to_string();
    let mut args = vec![
        "room",
        "--room",
        room,
        &robot,
        "--distance",
        &distance,
        "--bearings",
        &bearings,
        "--signal",
        "wide-noise",
        "--seconds",
        "5",
        "--json",
    ];
    args.extend(extra);
    f(&rows(&args)[0], "balance_db")
}

/// earshot's room against an independent one: pyroomacoustics' image-source method at
/// order 30 (tests/py/room_reference.py), the same walls, ears and band, at poses that
/// include the lab's weak one (1.5 m from a wall facing away, the leader at +15° at 3 m),
/// robots within 1.5 m of a wall, the small live office and the corridor — the hardest of
/// 59 poses swept (there: worst 0.60 dB, mean 0.16). The median balance of 100 ms ticks of
/// `wide-noise` agrees within 0.8 dB at every pose, and on average within 0.4 dB (measured
/// 0.50 and 0.29). (The previous room — two image orders and a tail at the
/// diffuse field's level — read +1.54 dB at the weak pose where the reference reads
/// +1.10, and +5.55 against +4.09 at 60°.)
#[test]
fn the_room_agrees_with_an_independent_full_order_image_source_room() {
    let cases: [Case; 14] = [
        ("lab", (1.5, 3.5, 0.0), 3.0, 15.0),
        ("lab", (1.5, 3.5, 0.0), 3.0, 60.0),
        ("lab", (5.0, 1.3, 90.0), 3.0, -30.0),
        ("lab", (3.5, 5.5, -90.0), 3.0, 15.0),
        ("lab", (3.5, 5.5, -90.0), 1.5, 30.0),
        ("lab", (5.0, 3.5, 0.0), 3.0, 30.0),
        ("hall", (9.0, 6.0, 0.0), 3.0, 60.0),
        ("hall", (9.0, 1.2, 90.0), 3.0, -30.0),
        ("hall", (1.3, 6.3, 0.0), 1.5, 15.0),
        ("office", (1.0, 1.8, 0.0), 3.0, 15.0),
        ("office", (2.2, 0.8, 90.0), 1.5, 15.0),
        ("office", (1.0, 1.8, 0.0), 1.5, 60.0),
        ("corridor", (6.0, 0.7, 0.0), 3.0, 15.0),
        ("corridor", (3.0, 1.2, 0.0), 1.5, 30.0),
    ];
    let mut errors = Vec::new();
    for room in ["lab", "hall", "office", "corridor"] {
        let mine: Vec<&Case> = cases.iter().filter(|c| c.0 == room).collect();
        let want = reference_balances(room, &mine, None);
        for (case, want) in mine.into_iter().zip(want) {
            errors.push((*case, earshot_balance(case, &[]), want));
        }
    }
    let worst = errors
        .iter()
        .map(|e| (e.1 - e.2).abs())
        .fold(0.0f64, f64::max);
    let mean = errors.iter().map(|e| (e.1 - e.2).abs()).sum::<f64>() / errors.len() as f64;
    eprintln!("against the reference: worst {worst:.2} dB, mean {mean:.2} dB");
    assert!(
        worst <= 0.8 && mean <= 0.4,
        "worst {worst:.2} dB, mean {mean:.2} dB ((room, pose, distance, bearing), earshot, reference): {errors:#?}"
    );
}

/// A room whose surfaces differ — plaster walls, a carpeted floor, an acoustic-tile ceiling
/// (`--materials`), each absorbing per octave band — against the same reference given
/// each surface's published coefficients per octave (125 Hz–4 kHz, 8 kHz held at 4 kHz's,
/// typed here, not read from earshot), its own octave filter bank splitting the bands:
/// the images each surface reflects are weighted by that surface in that band alone.
/// Within 0.6 dB at every pose, 0.3 dB on average (measured: 0.36 and 0.18). Beside it,
/// the same reference with each surface at its 1–4 kHz mean, frequency-flat, which
/// earshot's room of materials was before it was synthesized per octave.
#[test]
fn a_room_of_materials_agrees_with_the_reference_given_the_same_octaves() {
    let cases: [Case; 5] = [
        ("lab", (1.5, 3.5, 0.0), 3.0, 15.0),
        ("lab", (1.5, 3.5, 0.0), 3.0, 60.0),
        ("lab", (5.0, 1.3, 90.0), 3.0, -30.0),
        ("lab", (3.5, 5.5, -90.0), 1.5, 30.0),
        ("lab", (5.0, 3.5, 0.0), 3.0, 30.0),
    ];
    // Smooth plaster, heavy carpet on concrete, suspended acoustic tile.
    let plaster = [0.013, 0.015, 0.02, 0.03, 0.04, 0.05, 0.05];
    let carpet = [0.02, 0.06, 0.14, 0.37, 0.60, 0.65, 0.65];
    let tile = [0.50, 0.70, 0.60, 0.70, 0.70, 0.50, 0.50];
    let centres = [125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0];
    let all: Vec<&Case> = cases.iter().collect();
    let by_octave = serde_json::json!({
        "alpha_by_octave": [plaster, plaster, plaster, plaster, carpet, tile],
        "octave_centres_hz": centres,
    });
    let want = reference_balances_with("lab", &all, by_octave);
    let mean = |a: &[f64; 7]| (a[3] + a[4] + a[5]) / 3.0;
    let (w, fl, c) = (mean(&plaster), mean(&carpet), mean(&tile));
    let flat = reference_balances("lab", &all, Some([w, w, w, w, fl, c]));
    let materials = ["--materials", "plaster,carpet,acoustic-tile"];
    let mine: Vec<f64> = cases
        .iter()
        .map(|case| earshot_balance(case, &materials))
        .collect();
    let errors: Vec<(Case, f64, f64, f64)> = cases
        .iter()
        .zip(&mine)
        .zip(want.iter().zip(&flat))
        .map(|((case, &m), (&w, &f))| (*case, m, w, f))
        .collect();
    let worst = errors
        .iter()
        .map(|e| (e.1 - e.2).abs())
        .fold(0.0f64, f64::max);
    let mean_err = errors.iter().map(|e| (e.1 - e.2).abs()).sum::<f64>() / errors.len() as f64;
    let flat_worst = errors
        .iter()
        .map(|e| (e.1 - e.3).abs())
        .fold(0.0f64, f64::max);
    eprintln!(
        "against the per-octave reference: worst {worst:.2} dB, mean {mean_err:.2} dB; \
         against the flat one: worst {flat_worst:.2} dB"
    );
    assert!(
        worst <= 0.6 && mean_err <= 0.3,
        "worst {worst:.2} dB, mean {mean_err:.2} dB ((case), earshot, reference, flat reference): {errors:#?}"
    );
}
