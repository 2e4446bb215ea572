//! The validators' own tests: each table's ranges and the cross-table checks.

mod tables {
    use super::super::*;
    use crate::core::action::Cue;
    use std::time::Duration;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("test.toml"))
    }

    /// The `[ears]` and `[run]` a real robot's config needs.
    const ROBOT: &str = "[ears]\nsource = \"cpal\"\nref_db = -20.0\n[run]\nfar_level = 0.3\nstop_level = 0.6\nobserver_band = [0.3, 0.7]\n";

    #[test]
    fn the_simulated_ears_need_the_simulated_robot() {
        let msg = parse("[base]\nport = \"/dev/ttyUSB0\"")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("ears.source") && msg.contains("emulator:p3dx"),
            "{msg}"
        );
        assert!(parse(&format!("{ROBOT}[base]\nport = \"tcp://localhost:8101\"")).is_ok());
    }

    #[test]
    fn defaults_and_values() {
        let c = parse("").unwrap();
        assert_eq!(c.base.port, BasePort::Emulator("p3dx".into()));
        let c = parse(&format!("{ROBOT}[base]\nport = \"/dev/ttyUSB0\"\nbaud = 38400\nprofile = \"amigobot\"\ncommand_timeout_ms = 0\n")).unwrap();
        assert_eq!(c.base.port, BasePort::Link("/dev/ttyUSB0".into()));
        assert_eq!(c.base.baud, Some(38400));
        assert_eq!(c.base.command_timeout, None);
        assert_eq!(parse("[base]\nbaud = 0").unwrap().base.baud, None);
    }

    #[test]
    fn learning_rules_the_ear_watch_and_out_of_earshot() {
        let d = parse("").unwrap();
        assert_eq!(d.learning.rules, Rules::Robust);
        assert_eq!(d.run.ear_step_db, 3.0);
        let c = parse("[learning]\nrules = \"paper\"\n[run]\near_step_db = 0.0").unwrap();
        assert_eq!(c.learning.rules, Rules::Paper);
        assert_eq!(c.run.ear_step_db, 0.0);
        let c = parse("[run]\ninaudible_below_band_db = 0.0\ninaudible_hold_ms = 500").unwrap();
        assert_eq!(c.run.inaudible_below_band_db, 0.0);
        assert_eq!(c.run.inaudible_hold, Duration::from_millis(500));
        assert_eq!(d.run.inaudible_below_band_db, 20.0);
        assert_eq!(d.run.inaudible_hold, Duration::from_secs(2));
    }

    /// `[leader]` paths (in the robot's start frame) and `[emulator]` dynamics, each value
    /// checked; a virtual leader's course must fit `space_m`.
    #[test]
    fn the_leaders_path_and_the_emulators_dynamics() {
        let c = parse(
            "[leader]\nwaypoints_m = [[1.5, 0.0], [4.5, 0.0], [4.5, -2.5], [1.5, -2.5]]\n\
             speed_m_s = 0.2\nlaps = 1\n[emulator]\ncommand_latency_ms = [100.0, 200.0]\n\
             wheel_gain = [1.0, 0.97]\naccel_cap_m_s2 = 0.3\nsip_ms = 50",
        )
        .unwrap();
        let Some(earshot_sim::LeaderPath::Course {
            laps, speed_m_s, ..
        }) = c.leader.path
        else {
            panic!("{:?}", c.leader.path)
        };
        assert_eq!((laps, speed_m_s), (1, 0.2));
        assert_eq!(c.emulator.dynamics.command_latency_s, (0.1, 0.2));
        assert_eq!(c.emulator.dynamics.accel_cap_m_s2, Some(0.3));
        assert_eq!(c.emulator.wheel_gain, (1.0, 0.97));
        assert!((c.emulator.sip_s - 0.05).abs() < 1e-12);
        let s = parse("[leader]\nscript = [[10.0, 0.2, 0.0], [5.0, 0.2, -20.0]]").unwrap();
        assert!(matches!(
            s.leader.path,
            Some(earshot_sim::LeaderPath::Script { .. })
        ));
        let stand = parse("[leader]\nstand = true").unwrap();
        assert!(matches!(
            stand.leader.path,
            Some(earshot_sim::LeaderPath::Stationary { .. })
        ));
        assert_eq!(parse("").unwrap().leader.path, None);
        let err = |text: &str| parse(text).unwrap_err().to_string();
        for (text, needles) in [
            ("[leader]\nscript = [[0.0, 0.2, 0.0]]", &["leader.script", "0 < seconds"][..]),
            (
                "[leader]\nstand = true\nwaypoints_m = [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]]",
                &["leader.stand"],
            ),
            (
                "[leader]\nwaypoints_m = [[0.0, 0.0], [0.3, 0.0], [0.3, 0.3]]",
                &["leader.waypoints_m", "turning radius"],
            ),
            ("[leader]\nspeed_m_s = 0.2", &["leader.waypoints_m", "absent"]),
            ("[emulator]\ncommand_latency_ms = [200.0, 100.0]", &["emulator.command_latency_ms"]),
            ("[emulator]\nwheel_gain = [0.1, 1.0]", &["emulator.wheel_gain", "0.5–1.5"]),
            (
                "[base]\nport = \"/dev/ttyUSB0\"\n[ears]\nsource = \"virtual\"\n[leader]\nspace_m = [20.0, 10.0]\n[emulator]\nsip_ms = 100",
                &["emulator", "only with base.port"],
            ),
            (
                "[ears]\nsource = \"virtual\"\n[leader]\nspace_m = [10.0, 10.0]",
                &["leader.space_m", "at least [14.02, 6.52]"],
            ),
        ] {
            let e = err(text);
            for n in needles {
                assert!(e.contains(n), "{text}: {e:?} lacks {n:?}");
            }
        }
    }

    /// `[ears] cues`: the paper's inputs with the tone (the default signal), the sub-band
    /// balance with a band-filling signal, as written otherwise; each cue once; none under
    /// the paper's rules; an unknown name is refused with the names.
    #[test]
    fn the_cues_follow_the_signal_unless_written() {
        assert!(parse("").unwrap().ears.cues.is_empty());
        let wide = parse("[leader]\nsignal = \"wide-noise\"").unwrap();
        assert_eq!(wide.ears.cues, vec![Cue::Subband]);
        let paper = parse("[leader]\nsignal = \"beacon\"\n[learning]\nrules = \"paper\"").unwrap();
        assert!(paper.ears.cues.is_empty());
        let none = parse("[leader]\nsignal = \"beacon\"\n[ears]\ncues = []").unwrap();
        assert!(none.ears.cues.is_empty());
        let two = parse("[leader]\nsignal = \"beacon\"\n[ears]\ncues = [\"onset\", \"subband\"]")
            .unwrap();
        assert_eq!(two.ears.cues, vec![Cue::Onset, Cue::Subband]);
        let err = |text: &str| parse(text).unwrap_err().to_string();
        let e = err("[ears]\ncues = [\"itd\", \"itd\"]");
        assert!(
            e.contains("ears.cues") && e.contains("each cue once"),
            "{e}"
        );
        let e = err("[ears]\ncues = [\"subband\"]\n[learning]\nrules = \"paper\"");
        assert!(
            e.contains("ears.cues") && e.contains("remove ears.cues"),
            "{e}"
        );
        let e = err("[ears]\ncues = [\"ild\"]");
        assert!(e.contains("ild") && e.contains("subband"), "{e}");
    }

    /// A leader's code and the hearing that listens for it. Listening for a code
    /// drops the default sub-band cue (ML, MR are the code's own); a code out of range, a
    /// `code` without the code signal, `listen_for` while the simulated leader plays
    /// another code or none, a rate other than the codes', and a code cue without
    /// `listen_for` each exit 2 naming the key.
    #[test]
    fn a_leader_code_and_the_hearing_that_listens_for_it() {
        let ok = parse("[leader]\nsignal = \"code\"\ncode = 7\n[ears]\nlisten_for = 7\ncues = [\"code_itd\"]\n").unwrap();
        assert_eq!(ok.leader.signal, earshot_sim::Signal::Code { code: 7 });
        assert_eq!(ok.ears.listen_for, Some(7));
        assert_eq!(ok.ears.band_hz, (1000.0, 4000.0));
        let plain = parse("[world.room]\npreset = \"lab\"\n[leader]\nsignal = \"code\"\ncode = 7\n[ears]\nlisten_for = 7\n").unwrap();
        assert!(plain.ears.cues.is_empty(), "{:?}", plain.ears.cues);
        let check_err = |text: &str, needles: &[&str]| {
            let msg = parse(text).unwrap_err().to_string();
            for n in needles {
                assert!(msg.contains(n), "{msg:?} lacks {n:?}");
            }
        };
        check_err(
            "[leader]\nsignal = \"code\"\ncode = 1000\n",
            &["leader.code", "1..=999"],
        );
        check_err(
            "[leader]\nsignal = \"tone\"\ncode = 3\n",
            &["leader.code", "signal = \"code\""],
        );
        check_err(
            "[leader]\nsignal = \"code\"\ncode = 3\n[ears]\nlisten_for = 4\n",
            &["ears.listen_for", "code = 4"],
        );
        check_err(
            "[ears]\nlisten_for = 4\n",
            &["ears.listen_for", "signal = \"code\""],
        );
        check_err("[ears]\nlisten_for = 0\n", &["ears.listen_for", "1..=999"]);
        check_err(
            "[leader]\nsignal = \"code\"\n[ears]\nlisten_for = 1\nsample_rate_hz = 44100\n",
            &["ears.sample_rate_hz", "48000"],
        );
        check_err(
            "[leader]\nsignal = \"code\"\n[ears]\ncues = [\"code_itd\"]\n",
            &["ears.cues", "listen_for"],
        );
    }

    /// `[[world.sources]]` and the ego-noise are read in the room's frame; a bad
    /// signal, a source at a wall or outside, a level out of range, and a table naming
    /// neither a position nor a path each name the key, the value and the range.
    #[test]
    fn world_sources_are_checked_and_kept() {
        let room = "[world.room]\npreset = \"lab\"\n";
        let ok = parse(&format!(
            "{room}[world]\nego_noise_db = -40\n[[world.sources]]\nsignal = \"fan\"\nlevel_db = -20\nposition_m = [2.0, 1.0]\n[[world.sources]]\nsignal = \"voice\"\nlevel_db = -25\npath_m = [[1.0, 1.0], [8.0, 5.0]]\n"
        ))
        .unwrap();
        let s = &ok.world.sources;
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].signal, earshot_sim::Signal::Fan);
        assert_eq!(s[0].path_m, vec![(2.0, 1.0)]);
        assert_eq!(s[1].speed_m_s, 1.0, "a path is walked at 1 m/s by default");
        assert_ne!(s[0].seed, s[1].seed);
        assert_eq!(ok.world.ego_noise.map(|e| e.level_db), Some(-40.0));
        let check_err = |text: &str, needles: &[&str]| {
            let msg = parse(&format!("{room}{text}")).unwrap_err().to_string();
            for n in needles {
                assert!(msg.contains(n), "{msg:?} lacks {n:?}");
            }
        };
        let src = |body: &str| format!("[[world.sources]]\n{body}\n");
        check_err(
            &src("signal = \"hum\"\nlevel_db = -20\nposition_m = [2, 1]"),
            &["world.sources", "hum", "fan, voice, radio"],
        );
        check_err(
            &src("level_db = -20\nposition_m = [0.1, 1]"),
            &["sources[0]", "0.25 m from each wall"],
        );
        check_err(
            &src("level_db = -20\nposition_m = [12, 1]"),
            &["(12, 1)", "x in 0.25..=9.75 m"],
        );
        check_err(
            &src("level_db = 60\nposition_m = [2, 1]"),
            &["sources[0].level_db = 60", "-120..=40 dB"],
        );
        check_err(&src("level_db = -20"), &["position_m", "exactly one of"]);
        check_err(
            &src("level_db = -20\nposition_m = [2, 1]\ncolour = 3"),
            &["colour"],
        );
        check_err(
            "[world]\nego_noise_db = 5\n",
            &["world.ego_noise_db", "..=0 dB"],
        );
        check_err(
            "[world]\nego_noise_db = -40\nego_noise_signal = \"hum\"\n",
            &["world.ego_noise_signal", "fan"],
        );
    }

    #[test]
    fn errors_name_file_key_and_range() {
        let check_err = |text: &str, needles: &[&str]| {
            let msg = parse(text).unwrap_err().to_string();
            for n in needles {
                assert!(msg.contains(n), "{msg:?} lacks {n:?}");
            }
        };
        check_err("[base]\nspeed = 1", &["test.toml", "speed"]);
        check_err(
            "[base]\nmax_speed_m_s = 9.0",
            &["base.max_speed_m_s", "0..=3 m/s"],
        );
        check_err("[base]\nprofile = \"roomba\"", &["base.profile", "p3dx"]);
        check_err(
            "[base]\nport = \"emulator:roomba\"",
            &["base.port", "amigobot"],
        );
        check_err(
            "[base]\nport = \"tcp://nohost\"",
            &["base.port", "tcp://HOST:PORT"],
        );
        check_err("[base]\nbaud = 12", &["base.baud", "autobaud"]);
        check_err(
            "[base]\nsip_stale_ms = \"fast\"",
            &["test.toml", "sip_stale_ms"],
        );
        check_err("[bsae]\n", &["bsae"]);
        check_err(
            "[learning]\nrules = \"fancy\"",
            &["rules", "paper", "line 2"],
        );
        check_err("[run]\near_step_db = 40.0", &["run.ear_step_db", "dB"]);
        check_err(
            "[run]\ninaudible_hold_ms = 10",
            &["run.inaudible_hold_ms", "ms"],
        );
        check_err("[run]\nsearch_leg_m = -0.5", &["run.search_leg_m", "m"]);
        check_err("[run]\nsearch_legs = 50", &["run.search_legs", "20"]);
        let c = parse("[run]\nsearch_leg_m = 0.0\nsearch_legs = 2").unwrap();
        assert_eq!((c.run.search_leg_m, c.run.search_legs), (0.0, 2));
        let d = parse("").unwrap();
        assert_eq!((d.run.search_leg_m, d.run.search_legs), (0.5, 6));
    }
}

mod shipped {
    use super::super::*;

    /// Every config the project ships parses and validates.
    #[test]
    fn shipped_configs_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 3);
    }

    /// The convoy's configs: its training config everywhere; each robot's needs the
    /// `ros2` feature and says so in a build without it (tests/ros2_convoy.rs loads them
    /// in the feature's build).
    #[test]
    fn shipped_convoy_configs_are_valid_or_ask_for_ros2() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/convoy");
        let mut robots = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            match Config::load(&path) {
                Ok(c) => robots += usize::from(c.convoy.is_some()),
                Err(e) if !cfg!(feature = "ros2") => {
                    let m = e.to_string();
                    assert!(
                        m.contains("ros2.enabled") && m.contains("--features ros2"),
                        "{m}"
                    );
                    robots += 1;
                }
                Err(e) => panic!("{}: {e}", path.display()),
            }
        }
        assert_eq!(robots, 4);
    }
}

mod ros_names {
    use super::super::resolve_ros_name as r;

    #[test]
    fn relative_names_resolve_under_the_namespace_and_absolute_ones_stay() {
        assert_eq!(r("/", "odom").as_deref(), Some("/odom"));
        assert_eq!(r("/follower1", "odom").as_deref(), Some("/follower1/odom"));
        assert_eq!(
            r("/fleet/f1", "earshot/ears").as_deref(),
            Some("/fleet/f1/earshot/ears")
        );
        assert_eq!(r("/follower1", "/tf").as_deref(), Some("/tf"));
        for bad in ["", "/", "a//b", "a/", "9a", "a__b", "cmd vel", "a-b"] {
            assert_eq!(r("/x", bad), None, "{bad:?}");
        }
    }
}

mod ros_security_env {
    use super::super::*;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    /// rcl's switches: off unless ROS_SECURITY_ENABLE=true; under Enforce a keystore or
    /// enclave that is not there is refused (naming the variable, or the missing file);
    /// Permissive goes on without; a complete enclave is joined with.
    #[test]
    fn ros_security_variables_stand_for_the_table_and_enforce_refuses_what_is_missing() {
        let cfg = Path::new("/etc/earshot/earshot.toml");
        let from = |pairs: &[(&str, &str)]| Ros2Security::from_env(cfg, env(pairs));
        assert!(from(&[]).unwrap().is_none());
        assert!(from(&[("ROS_SECURITY_ENABLE", "false")]).unwrap().is_none());
        let on = ("ROS_SECURITY_ENABLE", "true");
        let enforce = ("ROS_SECURITY_STRATEGY", "Enforce");
        let e = from(&[on, enforce]).unwrap_err().to_string();
        assert!(e.contains("ROS_SECURITY_KEYSTORE is not set"), "{e}");
        assert!(from(&[on]).unwrap().is_none(), "Permissive goes on");
        let dir = std::env::temp_dir().join(format!("earshot-ros-env-{}", std::process::id()));
        let enclave = dir.join("enclaves/fleet/follower1");
        std::fs::create_dir_all(&enclave).unwrap();
        let ks = dir.display().to_string();
        let named = [
            on,
            enforce,
            ("ROS_SECURITY_KEYSTORE", ks.as_str()),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/fleet/follower1"),
        ];
        let e = from(&named).unwrap_err().to_string();
        assert!(e.contains("identity_ca.cert.pem is missing"), "{e}");
        let e = from(&named[..3]).unwrap_err().to_string();
        assert!(
            e.contains("ROS_SECURITY_ENCLAVE_OVERRIDE is not set"),
            "{e}"
        );
        for f in ENCLAVE_FILES {
            std::fs::write(enclave.join(f), "").unwrap();
        }
        let s = from(&named).unwrap().unwrap();
        assert_eq!(s.enclave, "/fleet/follower1");
        assert_eq!(s.dir, enclave);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
