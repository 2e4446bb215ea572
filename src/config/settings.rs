//! The run's settings, derived from the validated config once: the calibration profile
//! read and checked, the band and the dB scale the ears actually use (the calibration's
//! when there is one, else the config's), and the learning lifecycle's settings. Every
//! command and the rig take these; nothing re-derives them along the way.

use std::collections::BTreeMap;

use super::validate::{Config, ConfigError, EarsSource};
use crate::core::action::NetKind;
use crate::core::hearing::Normalizer;
use crate::core::lifecycle::LearningConfig;
use crate::store::calibration::Calibration;

/// The settings of one run.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The validated config.
    pub config: Config,
    /// The calibration profile `[ears] calibration` names, read and checked.
    pub calibration: Option<Calibration>,
    /// The band the ears listen to, Hz: the calibration's, else `[ears]`'s.
    pub band_hz: (f64, f64),
    /// dB below the 1.0 level that reads 0.0: the calibration's, else `[ears]`'s.
    pub span_db: f64,
}

/// A band whose top is under this multiple of its bottom (an octave) is narrow enough to
/// fade in a room as a tone does.
const NARROW_BAND_RATIO: f64 = 2.0;

impl Settings {
    /// Derives the settings of `config`, reading its calibration profile (checked against
    /// the capture device and rate it names) before anything is opened.
    pub fn resolve(config: Config) -> Result<Settings, ConfigError> {
        let calibration = match &config.ears.calibration {
            Some(path) => Some(
                Calibration::load_for(
                    path,
                    &ears_device(&config),
                    config.ears.sample_rate_hz,
                    &config.leader.signal_name,
                )
                .map_err(ConfigError::Calibration)?,
            ),
            None => None,
        };
        let (band_hz, span_db) = match &calibration {
            Some(c) => ((c.band_hz[0], c.band_hz[1]), c.span_db),
            None => (config.ears.band_hz, config.ears.span_db),
        };
        Ok(Settings {
            config,
            calibration,
            band_hz,
            span_db,
        })
    }

    /// The embedded `configs/sim.toml`, resolved.
    pub fn embedded_sim() -> Settings {
        let cfg = Config::parse(super::SIM_TOML, std::path::Path::new("configs/sim.toml"))
            .expect("the embedded config is valid (tested)");
        Settings::resolve(cfg).expect("the embedded config names no calibration")
    }

    /// The ears' normaliser: the calibration's gains, wiring and 1.0 level (`[ears]
    /// ref_db` wins), else `default_ref_db` (the simulated ears' own scale).
    pub fn normalizer(&self, default_ref_db: f64) -> Normalizer {
        let ears = &self.config.ears;
        match &self.calibration {
            Some(c) => Normalizer {
                ref_db: ears.ref_db.unwrap_or(c.ref_db),
                span_db: self.span_db,
                gain_db: (c.gain_db[0], c.gain_db[1]),
                swap: c.swapped,
            },
            None => Normalizer {
                ref_db: ears.ref_db.unwrap_or(default_ref_db),
                span_db: self.span_db,
                gain_db: (0.0, 0.0),
                swap: false,
            },
        }
    }

    /// The learning lifecycle of a `kind` network seeded with `seed`, from `[learning]`.
    pub fn learning(&self, kind: NetKind, seed: u64) -> LearningConfig {
        let l = &self.config.learning;
        let mut c = LearningConfig::blank(kind, seed).with_rules(l.rules);
        c.explore_s = l.explore_s;
        c.retrain_on_alarm = l.retrain;
        c.recent_s = l.recent_s;
        c.retrain_explore_s = l.retrain_explore_s;
        c.train.retrain_min_accuracy_ratio = l.retrain_min_accuracy_ratio;
        c.train.options.cues = self.config.ears.cues.clone();
        c
    }

    /// What the config asks for that is known not to work, each a sentence naming the keys
    /// and the fix; the commands that run the world log them as warnings at the start.
    ///
    /// A steady tone in a room: the room's standing waves set its level at each ear, ±10 dB
    /// and more within a wavelength (17 cm at 2 kHz). In the lab (`earshot room --room lab
    /// --signal tone`) it reads −18.8 dB 1.5 m ahead and −22.0 dB 1 m ahead, and the far ear
    /// is the louder at 1.5 m and ±60°. So the level says neither distance nor side: the
    /// governor drives up to the leader, the controllers turn the wrong way, and the ear
    /// watch takes the steps for faults. A band of noise or a code averages the waves out.
    pub fn cautions(&self) -> Vec<String> {
        let cfg = &self.config;
        let plays = cfg.world.leader_plays.unwrap_or(cfg.leader.signal);
        // Real ears hear whatever room they are in; only a simulated world's is known.
        let simulated = !matches!(cfg.ears.source, EarsSource::Cpal(_));
        let mut out = Vec::new();
        if !simulated || cfg.world.room.is_none() {
            return out;
        }
        if plays == earshot_sim::Signal::Tone {
            out.push(format!(
                "the leader plays a steady tone in a room ([world.room] {}): the room's \
                 standing waves set its level at each ear, so it measures neither the \
                 leader's distance nor its side, and the follower will lose it; set [leader] \
                 signal = \"wide-noise\" (or \"code\" with [ears] listen_for)",
                cfg.world.room_name
            ));
        } else {
            // Not a tone, but a slit of it: a 400 Hz band of wide-noise in the lab lost the
            // leader on seeds 1, 2 and 4 (formation 0.04–0.15; 1.00 with 1–4 kHz).
            let (lo, hi) = self.band_hz;
            if hi < NARROW_BAND_RATIO * lo {
                let own = plays.band_hz(cfg.world.tone_hz);
                let fix = if own.1 >= NARROW_BAND_RATIO * own.0 {
                    format!(
                        "unset [ears] band_low_hz and band_high_hz (the band then follows the \
                         leader's {}: {:.0}–{:.0} Hz)",
                        cfg.leader.signal_name, own.0, own.1
                    )
                } else {
                    "set [leader] signal = \"wide-noise\" (or \"code\" with [ears] \
                     listen_for) and unset [ears] band_low_hz and band_high_hz"
                        .to_string()
                };
                out.push(format!(
                    "the ears hear {lo:.0}–{hi:.0} Hz in a room ([world.room] {}): a band \
                     under an octave fades with position as a tone does, so its level \
                     misleads the follower; {fix}",
                    cfg.world.room_name
                ));
            }
        }
        out
    }

    /// What a trained controller records of the conditions it was trained in: the robot,
    /// the ears, the band actually heard, and the tick.
    pub fn conditions(&self, robot: &str) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("robot".to_string(), robot.to_string()),
            ("ears".to_string(), format!("{:?}", self.config.ears.source)),
            ("band_hz".to_string(), format!("{:?}", self.band_hz)),
            // A network learned at one tick reads its memory window at that tick.
            (
                "tick_ms".to_string(),
                self.config.run.tick.as_millis().to_string(),
            ),
        ])
    }
}

/// The capture device a calibration profile must have been made on.
pub fn ears_device(config: &Config) -> String {
    match &config.ears.source {
        EarsSource::Sim => earshot_sim::SIM_EARS_NAME.to_string(),
        EarsSource::Cpal(d) => d.clone().unwrap_or_else(|| "default".into()),
        EarsSource::Virtual => earshot_sim::VIRTUAL_EARS_NAME.to_string(),
    }
}

/// The world's `[world]` knobs (ear gain errors, tone, a silent leader) on `world_cfg`,
/// and the room placed around the leader's course (validation checked that it fits).
pub fn apply_world_knobs(
    cfg: &Config,
    mut world_cfg: earshot_sim::WorldConfig,
) -> earshot_sim::WorldConfig {
    let w = &cfg.world;
    world_cfg.acoustics.signal = w.leader_plays.unwrap_or(cfg.leader.signal);
    // A room not yet placed (the course places its own): around the leader's course,
    // which validation has checked fits.
    if let (Some(room), None) = (&w.room, &world_cfg.acoustics.room) {
        match room.place_course(
            &world_cfg.leader,
            world_cfg.formation_distance_m,
            earshot_sim::room::COURSE_WALL_MARGIN_M,
        ) {
            Ok((placed, path, _)) => {
                world_cfg.acoustics.room = Some(placed);
                world_cfg.leader = path;
            }
            // A leader that stands or follows a script: the room centred on its start.
            Err(_) => {
                let start = earshot_sim::Leader::new(world_cfg.leader.clone())
                    .map(|l| l.pose())
                    .unwrap_or_default();
                world_cfg.acoustics.room = Some(earshot_sim::RoomConfig {
                    origin_m: (
                        start.x_m - room.size_m.0 / 2.0,
                        start.y_m - room.size_m.1 / 2.0,
                    ),
                    ..*room
                });
                tracing::info!("[world.room] centred on the leader's start");
            }
        }
    }
    // The sources stand in the room's frame: they move with it.
    let origin = world_cfg.acoustics.room.map_or((0.0, 0.0), |r| r.origin_m);
    world_cfg.acoustics.sources = w
        .sources
        .iter()
        .map(|s| earshot_sim::WorldSource {
            path_m: s
                .path_m
                .iter()
                .map(|&(x, y)| (x + origin.0, y + origin.1))
                .collect(),
            ..s.clone()
        })
        .collect();
    world_cfg.acoustics.ego_noise = w.ego_noise;
    if w.ear_gain_db != (0.0, 0.0) {
        world_cfg.acoustics.ear_gain_db = w.ear_gain_db;
    }
    world_cfg.acoustics.tone_hz = w.tone_hz;
    if let Some(db) = w.source_level_db {
        world_cfg.acoustics.source_level_db = db;
    }
    if w.leader_silent {
        world_cfg.acoustics.source_level_db = -300.0;
    }
    world_cfg
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The embedded sim config with `ears` lines in `[ears]` and `extra` appended, resolved.
    fn sim_with_ears(ears: &str, extra: &str) -> Settings {
        let text = super::super::SIM_TOML.replacen("\n[ears]\n", &format!("\n[ears]\n{ears}\n"), 1);
        let cfg = Config::parse(
            &format!("{text}\n{extra}"),
            std::path::Path::new("sim.toml"),
        )
        .unwrap();
        Settings::resolve(cfg).unwrap()
    }

    fn sim_with(extra: &str) -> Settings {
        sim_with_ears("", extra)
    }

    #[test]
    fn a_tone_or_a_narrow_band_in_a_room_is_cautioned_and_the_shipped_worlds_are_not() {
        // The open world (the paper's tone), and a room with the band following its
        // default wide-noise: nothing to say.
        assert!(Settings::embedded_sim().cautions().is_empty());
        let room = "[world.room]\npreset = \"lab\"\n";
        let lab = sim_with(room);
        assert_eq!(lab.band_hz, (1000.0, 4000.0), "the band follows wide-noise");
        assert!(lab.cautions().is_empty(), "{:?}", lab.cautions());
        // The tone in the room.
        let tone = sim_with(&format!("{room}\n[leader]\nsignal = \"tone\"\n"));
        let c = tone.cautions();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(
            c[0].contains("standing waves") && c[0].contains("wide-noise"),
            "{c:?}"
        );
        // Wide-noise through the tone's slit: unset the band.
        let slit = sim_with_ears("band_low_hz = 1800.0\nband_high_hz = 2200.0", room);
        let c = slit.cautions();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(
            c[0].contains("1800–2200 Hz") && c[0].contains("unset"),
            "{c:?}"
        );
        assert!(c[0].contains("1000–4000 Hz"), "{c:?}");
        // Narrow band noise in its own narrow band: play a wider signal.
        let noise = sim_with(&format!("{room}\n[leader]\nsignal = \"noise\"\n"));
        let c = noise.cautions();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(
            c[0].contains("set [leader] signal = \"wide-noise\""),
            "{c:?}"
        );
    }
}
