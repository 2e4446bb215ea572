//! Every config key, defined once: its table, name, type, range, unit, default and a
//! one-line doc. The validators take the range, the unit and the default from here, the
//! error messages name the range from here, and `docs/configuration.md` is generated from
//! here ([`reference`]; a test fails when the committed page differs).

/// A key's value type, as TOML writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ty {
    /// A whole number.
    Int,
    /// A number.
    Float,
    /// `true` or `false`.
    Bool,
    /// A string.
    Text,
    /// An array (of numbers, strings or pairs).
    List,
    /// A table.
    Table,
}

impl Ty {
    /// Its name in the reference.
    pub fn name(self) -> &'static str {
        match self {
            Ty::Int => "integer",
            Ty::Float => "number",
            Ty::Bool => "boolean",
            Ty::Text => "string",
            Ty::List => "array",
            Ty::Table => "table",
        }
    }
}

/// A key's default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Dflt {
    /// A number the validators use.
    Num(f64),
    /// A boolean the validators use.
    Bool(bool),
    /// A string value (shown quoted).
    Text(&'static str),
    /// Said in words: derived from other keys, or absent.
    Said(&'static str),
}

/// One config key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Key {
    /// `table.key` (`world.sources[].signal` for an array of tables' key).
    pub path: &'static str,
    /// Its type.
    pub ty: Ty,
    /// Inclusive range of a number (`None`: any, or not a number).
    pub range: Option<(f64, f64)>,
    /// Its unit (empty: none).
    pub unit: &'static str,
    /// Its default.
    pub default: Dflt,
    /// What it does, one line.
    pub doc: &'static str,
}

const fn ranged(
    ty: Ty,
    path: &'static str,
    range: (f64, f64),
    unit: &'static str,
    default: Dflt,
    doc: &'static str,
) -> Key {
    Key {
        path,
        ty,
        range: Some(range),
        unit,
        default,
        doc,
    }
}

const fn int(p: &'static str, r: (f64, f64), u: &'static str, d: Dflt, doc: &'static str) -> Key {
    ranged(Ty::Int, p, r, u, d, doc)
}

const fn float(p: &'static str, r: (f64, f64), u: &'static str, d: Dflt, doc: &'static str) -> Key {
    ranged(Ty::Float, p, r, u, d, doc)
}

const fn flag(path: &'static str, default: bool, doc: &'static str) -> Key {
    Key {
        path,
        ty: Ty::Bool,
        range: None,
        unit: "",
        default: Dflt::Bool(default),
        doc,
    }
}

const fn other(path: &'static str, ty: Ty, default: Dflt, doc: &'static str) -> Key {
    Key {
        path,
        ty,
        range: None,
        unit: "",
        default,
        doc,
    }
}

use Dflt::{Num, Said, Text};

/// Every key of every table, in the reference's order.
pub const KEYS: &[Key] = &[
    // [base]
    other("base.port", Ty::Text, Text("emulator:p3dx"), "serial device, `tcp://HOST:PORT` (MobileSim: `tcp://localhost:8101`), or `emulator[:PROFILE]`, the built-in emulator on a pseudo-terminal"),
    int("base.baud", (0.0, 4_000_000.0), "baud", Said("autobaud"), "300 or more; `0` or absent tries 9600, 38400, 19200, 115200, 57600 in turn"),
    other("base.profile", Ty::Text, Said("from the robot"), "`p2dx`, `p3dx`, `p3dx-sh`, `amigobot`, `amigobot-sh`, `peoplebot`, `peoplebot-sh`, `mobilesim`; an unknown robot is refused, never driven with guessed factors"),
    float("base.max_speed_m_s", (0.0, 3.0), "m/s", Said("profile's"), "earshot's own forward-speed cap (the lowest of it, the profile's and the robot's CONFIGpac top wins)"),
    float("base.max_turn_rate_deg_s", (0.0, 720.0), "deg/s", Said("profile's"), "earshot's own turn-rate cap, likewise"),
    int("base.sip_stale_ms", (150.0, 5000.0), "ms", Num(500.0), "no SIP this long: STOP, and motion is refused until a fresh SIP"),
    int("base.link_timeout_ms", (300.0, 60_000.0), "ms", Num(2000.0), "no byte this long: the link is lost, and reconnected with backoff"),
    int("base.command_timeout_ms", (0.0, 10_000.0), "ms (0 = off)", Num(600.0), "no motion command this long while moving: STOP (0: the firmware watchdog alone, which the keep-alive never feeds for a loop that stopped commanding a moving robot: a hung loop stops within its 2 s plus braking)"),
    flag("base.reconnect", true, "reconnect after a lost link (motors re-enabled, no motion before a fresh SIP)"),
    flag("base.enable_motors", true, "send ENABLE 1 after each connect (the motors are disabled after every connect)"),
    // [ears]
    other("ears.source", Ty::Text, Text("sim"), "`sim` (the simulated world's microphones; needs `base.port = \"emulator…\"`), `cpal` (a sound card) or `virtual` (a virtual leader's world heard at the base's odometry, any base)"),
    other("ears.device", Ty::Text, Said("default input"), "cpal device id or description (`earshot devices` lists them)"),
    int("ears.sample_rate_hz", (8000.0, 192_000.0), "Hz", Num(48_000.0), "capture rate"),
    int("ears.left_channel", (0.0, 63.0), "", Num(0.0), "channel of the left ear"),
    int("ears.right_channel", (0.0, 63.0), "", Num(1.0), "channel of the right ear"),
    float("ears.band_low_hz", (20.0, 20_000.0), "Hz", Said("the signal's band (tone: 1800)"), "lower band edge; a calibration profile overrides it"),
    float("ears.band_high_hz", (20.0, 20_000.0), "Hz", Said("the signal's band (tone: 2200)"), "upper band edge, above the lower and below half the rate"),
    other("ears.calibration", Ty::Text, Said("none"), "profile from `earshot calibrate`, relative to the config file; refused if made for another device, rate or leader's signal"),
    float("ears.ref_db", (-200.0, 50.0), "dB", Said("calibration's"), "the band level that reads 1.0 (required for `cpal` without a calibration)"),
    float("ears.span_db", (10.0, 150.0), "dB", Num(60.0), "this far below `ref_db` reads 0.0"),
    int("ears.stale_ms", (50.0, 2000.0), "ms", Num(300.0), "no fresh ear frame this long: STOP, held until the ears return"),
    other("ears.cues", Ty::List, Said("`[\"subband\"]` for a band-filling signal, else `[]` (and `[]` with `listen_for`)"), "direction cues the controllers take beside ML, MR, each once: `subband` (the median sub-band balance), `itd` (GCC-PHAT), `onset` (the beacon's precedence balance), `code_itd` (the leader's code's direct arrival; with `listen_for` only); none with `learning.rules = \"paper\"`"),
    int("ears.listen_for", (1.0, 999.0), "", Said("none"), "listen for the leader's code N by its matched filter: ML and MR are its direct arrival's levels. Needs `sample_rate_hz = 48000` and, with simulated ears, a leader that plays code N"),
    // [learning]
    other("learning.kind", Ty::Text, Text("reactive"), "`reactive` (ML, MR and `ears.cues`) or `memory` (the last 4 readings of them, 0.1 s apart)"),
    other("learning.rules", Ty::Text, Text("robust"), "`robust`, or `paper`: the explorer and the training sets as the paper writes them, for comparison (`course --rules` overrides it)"),
    float("learning.explore_s", (1.0, 3600.0), "s", Num(180.0), "least exploration of a blank robot before its first training"),
    flag("learning.retrain", true, "retrain when the goal observer fires"),
    float("learning.recent_s", (10.0, 3600.0), "s", Num(120.0), "a retrain learns from this much recent driving (ticks stood still do not count)"),
    float("learning.retrain_explore_s", (0.0, 600.0), "s", Num(10.0), "exploration when that memory lacks an action"),
    float("learning.retrain_min_accuracy_ratio", (0.0, 1.0), "", Num(0.8), "a retrain drives only if its network reproduces its training set at least this share as well as the network driving reproduced its own (else that one drives on, counted as `inconsistent_retrains`; it refuses one such retrain, and the next that validates better takes over); 0 never refuses"),
    other("learning.library", Ty::Text, Text("library"), "controller library folder (one sub-folder per robot)"),
    flag("learning.start_from_library", true, "start from the library's best controller for this robot and kind that takes the `[ears] cues` and was trained at this `[run] tick_ms` (one from before the tick was recorded counts as 100 ms); the others are skipped with a warning naming each file and why"),
    other("learning.robot", Ty::Text, Said("profile key"), "the robot's name in the library"),
    other("learning.seed", Ty::Int, Num(1.0), "explorer and GA seed"),
    // [run]
    int("run.tick_ms", (20.0, 1000.0), "ms", Num(100.0), "the loop's period. Every window and horizon is set in seconds and turned into ticks of it once (the training rules and the memory network count readings 0.1 s apart: every tick at 100 ms, every other at 50 ms; every tick above 100 ms)"),
    float("run.turn_rate_deg_s", (1.0, 180.0), "deg/s", Num(30.0), "turn rate of a left/right action"),
    float("run.max_forward_m_s", (0.0, 2.0), "m/s", Num(0.45), "the governor's top speed (the base's caps still apply)"),
    float("run.far_level", (0.0, 1.0), "(normalized level)", Said("from the world"), "full speed below it (required for real ears, with `stop_level`)"),
    float("run.stop_level", (0.0, 1.0), "(normalized level)", Said("from the world"), "stand at it, above `far_level`"),
    other("run.observer_band", Ty::List, Said("from the world"), "`[low, high]` normalized levels of a follower in formation, 0 ≤ low < high ≤ 1 (required for real ears)"),
    float("run.balance_tolerance", (0.0, 1.0), "(normalized)", Num(0.06), "the observer's `|left − right|` of a healthy follower (a convoy follower behind a weaving robot ahead holds it off the nose: at 0.04 it was fired on while driving well)"),
    other("run.out_dir", Ty::Text, Text("runs"), "run folders go here"),
    float("run.memory_file_max_mb", (0.01, 10_000.0), "MB", Num(64.0), "`memory.jsonl` rotates to `memory.N.jsonl` at this size"),
    float("run.telemetry_file_max_mb", (0.01, 10_000.0), "MB", Num(64.0), "`telemetry.csv` rotates to `telemetry.N.csv` at this size (each file with its header)"),
    float("run.mcap_file_max_mb", (0.01, 100_000.0), "MB", Num(256.0), "`run.mcap` rotates to `run.N.mcap` at this size (each a complete MCAP file with the run's metadata)"),
    float("run.mcap_file_max_s", (10.0, 86_400.0), "s", Num(3600.0), "`run.mcap` also rotates at this age of loop time: the writer holds each chunk's index (one a second) in memory until its file closes, so the age bounds the daemon's memory"),
    int("run.rotated_files_keep", (1.0, 100_000.0), "files", Num(16.0), "rotated memory, telemetry and MCAP files kept per run, the oldest deleted (at the defaults at most 64 MB × 16 × 2 + 256 MB × 16 ≈ 6 GB per run)"),
    float("run.ear_step_db", (0.0, 20.0), "dB", Num(3.0), "a step this large in one ear's level, the other ear still, is an ear fault: corrected at once and logged as an `ear_step` event (0: off). With `ears.listen_for`, only a step the code's direct-sound levels and the band levels both show, in the same ear, the smaller at least half the larger, 0.2 s apart at most, and only while the code's time difference (which no gain moves) still has the leader within 0.3 ms of the nose after it and did not move over 0.12 ms the levels' way; such a step is taken for motion and counted (`ear_steps_moved`)"),
    float("run.inaudible_below_band_db", (0.0, 40.0), "dB", Num(20.0), "the leader is out of earshot while the louder ear stays this far below `observer_band`'s floor: the robot stands, turning only, logs `inaudible`, and drives on once it hears the leader 1 dB above that (0: never). The governor would otherwise read the silence as far and drive on blind"),
    int("run.inaudible_hold_ms", (100.0, 60_000.0), "ms", Num(2000.0), "... for this long (a dip in a corner is not a loss)"),
    float("run.search_leg_m", (0.0, 5.0), "m", Num(0.5), "listening for a code and not hearing it: after the first revolution in place, the search drives an expanding square round the spot, a quarter turn and a leg before each further revolution, the k-th leg this × ⌈k/2⌉ long at 0.2 m/s (0: turning in place only). A robot in front of a convoy's robot ahead stands in its backward speaker's null, where no heading hears it"),
    int("run.search_legs", (0.0, 20.0), "legs", Num(6.0), "... this many legs at most (6 at 0.5 m: 6 m of path, never over 1 m out on either axis from where the code went); then it stands and turns only"),
    // [world]
    float("world.leader_wait_s", (0.0, 3600.0), "s", Num(200.0), "the simulated leader waits this long at the start while the robot explores"),
    other("world.seed", Ty::Int, Num(1.0), "seed of the world (its noise, its sources)"),
    float("world.left_ear_gain_db", (-40.0, 40.0), "dB", Num(0.0), "the left ear's gain error (a mismatched microphone)"),
    float("world.right_ear_gain_db", (-40.0, 40.0), "dB", Num(0.0), "the right ear's gain error"),
    float("world.tone_hz", (100.0, 10_000.0), "Hz", Num(2000.0), "the leader's tone"),
    flag("world.leader_silent", false, "the leader makes no sound"),
    other("world.leader_plays", Ty::Text, Said("`[leader] signal`"), "a signal name: the simulated leader plays it instead of what `[leader] signal` says"),
    flag("world.swap_channels", false, "the ears are wired the other way round"),
    float("world.source_level_db", (-120.0, 40.0), "dB at 1 m", Said("the world's"), "the leader's source level"),
    flag("world.estop_pressed", false, "the follower's E-stop is pressed (it cannot move)"),
    float("world.ego_noise_db", (-120.0, 0.0), "dB", Said("silent (`course --room`: −40)"), "the follower's own drive at each ear at the wheels' mean speed of 0.5 m/s, in proportion to that speed (silent at rest, heard turning in place; nearly the same at both ears, 5 % of its power each ear's own). −40 dB beside the leader's −20 dB at 1 m stands for a Pioneer-class base's ~60 dB SPL against ~80"),
    other("world.ego_noise_signal", Ty::Text, Text("fan"), "the ego-noise's spectrum, a source signal's name"),
    // [world.room]
    other("world.room.preset", Ty::Text, Said("the open world"), "`anechoic`, `lab`, `hall`, `office`, `corridor` (`office` and `corridor` hold no course: they serve `earshot room`); or `size_m` with `rt60_s`"),
    other("world.room.size_m", Ty::List, Said("none"), "`[X, Y, Z]`, 2–100 m across, 2–30 m high: a custom room, with `rt60_s`"),
    float("world.room.rt60_s", (0.1, 3.0), "s", Said("none"), "a custom room's reverberation time, no shorter than fully absorbent walls allow; not with materials"),
    int("world.room.image_order", (0.0, 8.0), "", Said("the preset's (lab 3, hall 2, office and corridor 6)"), "image-source order"),
    other("world.room.walls", Ty::Text, Said("plaster, with `floor` or `ceiling` given"), "`carpet`, `plaster`, `glass`, `acoustic-tile`, `concrete`: each surface absorbs as its material does in each octave band (its 1, 2 and 4 kHz coefficients; below 1.41 kHz as at 1 kHz, above 2.83 kHz as at 4 kHz), and each band decays at its own reverberation time; the room's `rt60_s` as reported is the bands' mean absorption's (Eyring, area-weighted). Every sound in the room is heard 2.7 ms later (the band splitter's delay)"),
    other("world.room.floor", Ty::Text, Said("concrete, with `walls` or `ceiling` given"), "the floor's material"),
    other("world.room.ceiling", Ty::Text, Said("plaster, with `walls` or `floor` given"), "the ceiling's material"),
    // [[world.sources]]
    other("world.sources[].signal", Ty::Text, Text("fan"), "another sound, through the room as the leader is: `fan` (pink noise 100 Hz–8 kHz, steady), `voice` (pink noise 200 Hz–4 kHz at a syllable rate of 3–6 Hz in phrases, with pauses), `radio` (pink noise 150 Hz–6 kHz drifting ±6 dB), or any leader signal"),
    float("world.sources[].level_db", (-120.0, 40.0), "dB at 1 m", Said("required"), "its level, as the leader's `source_level_db`"),
    other("world.sources[].position_m", Ty::List, Said("required, or `path_m`"), "`[x, y]` where it stands (in a room, the room's frame: its corner at the origin, at least 0.25 m from every wall)"),
    other("world.sources[].path_m", Ty::List, Said("none"), "`[[x, y], …]`: a path walked there and back at `speed_m_s`"),
    float("world.sources[].speed_m_s", (0.0, 3.0), "m/s", Num(1.0), "its walking speed along `path_m`"),
    other("world.sources[].seed", Ty::Int, Said("the world's seed plus its number"), "seed of its signal"),
    // [leader]
    other("leader.signal", Ty::Text, Said("`tone` in the open, `wide-noise` in a room"), "what the leader plays: `tone`, `noise`, `wide-noise`, `chirp`, `beacon`, `code`; the ears' band defaults to its band, their `cues` to the sub-band balance for any signal but the tone"),
    int("leader.code", (1.0, 999.0), "", Num(1.0), "with `signal = \"code\"`: which of the leader signatures it plays"),
    other("leader.waypoints_m", Ty::List, Said("the paper's course"), "the course's corners, m, in the frame the robot starts in (the robot at the origin facing +x)"),
    float("leader.speed_m_s", (0.05, 2.0), "m/s", Said("the course's"), "its cruise speed"),
    float("leader.turn_rate_deg_s", (5.0, 180.0), "deg/s", Said("the course's"), "its turn rate in the corners"),
    int("leader.laps", (1.0, 100.0), "", Said("the course's"), "laps it drives, then stands"),
    flag("leader.stand", false, "stand where it starts instead of driving a course"),
    other("leader.script", Ty::List, Said("none"), "or drive timed segments from 1.5 m ahead of the robot: `[[seconds, m/s, deg/s], …]`"),
    other("leader.follow", Ty::Text, Said("the robot ahead in `convoy.chain`"), "a convoy follower's leader: the robot ahead, by its `[ros2] namespace`; must be this robot's predecessor in `convoy.chain` (the head follows its virtual course)"),
    other("leader.space_m", Ty::List, Said("none"), "`[x, y]`, 0.5–1000 m each: the free space around the robot's start (x along its heading); a virtual leader's course that does not fit is refused, and on a real robot it is required"),
    // [emulator]
    float("emulator.accel_cap_m_s2", (0.02, 10.0), "m/s²", Said("the profile's"), "translational acceleration cap of the built-in emulator (only with `base.port = \"emulator…\"`)"),
    float("emulator.rot_accel_cap_deg_s2", (5.0, 2000.0), "deg/s²", Said("the profile's"), "rotational acceleration cap"),
    other("emulator.command_latency_ms", Ty::List, Said("`[0, 0]`"), "`[low, high]`, 0–2000 ms: each command takes effect after a latency drawn from it"),
    other("emulator.wheel_gain", Ty::List, Said("`[1, 1]`"), "`[left, right]`, each 0.5–1.5: wheel speed multipliers (a wheel bias)"),
    int("emulator.sip_ms", (20.0, 1000.0), "ms", Num(100.0), "SIP period"),
    other("emulator.wheel_slip", Ty::List, Said("`[0, 0]`"), "`[left, right]`, each 0–0.5: the share of each wheel's turning that does not move the robot (odometry drifts)"),
    flag("emulator.odometry", true, "the SIPs report odometry (false: their pose stays at zero)"),
    // [ros2]
    flag("ros2.enabled", false, "a ROS 2 node over DDS (the `ros2` cargo feature; true in a build without it exits 2 saying how to build it; not with `--fast`)"),
    int("ros2.domain_id", (0.0, 232.0), "", Num(0.0), "the DDS domain, as ROS_DOMAIN_ID"),
    other("ros2.namespace", Ty::Text, Text("/"), "`/name[/name…]`, one per robot in a fleet"),
    other("ros2.node_name", Ty::Text, Text("earshot"), "the node's name"),
    other("ros2.frame_prefix", Ty::Text, Said("the namespace's (`follower1/` for `/follower1`, none for `/`)"), "prefix of the frame ids"),
    flag("ros2.localhost_only", false, "discovery and traffic on the loopback interface only, as ROS_LOCALHOST_ONLY"),
    int("ros2.cmd_vel_timeout_ms", (50.0, 10_000.0), "ms", Num(500.0), "a `cmd_vel` teleop command holds this long; then the robot stops and control returns"),
    other("ros2.odom_topic", Ty::Text, Text("odom"), "topic names: a relative one resolves under the namespace, a `/…` one is taken as it is (a ROS name: letters, digits, `_`, a letter or `_` first)"),
    other("ros2.tf_topic", Ty::Text, Text("tf"), "the tf topic (`/tf` shares one tree across a fleet, the frames prefixed)"),
    other("ros2.ears_topic", Ty::Text, Text("earshot/ears"), "the ears' topic"),
    other("ros2.state_topic", Ty::Text, Text("earshot/state"), "the state's topic"),
    other("ros2.cmd_vel_topic", Ty::Text, Text("cmd_vel"), "the teleop topic"),
    flag("ros2.teleop", false, "subscribe to `cmd_vel` at all (off: nobody drives the robot uninvited)"),
    float("ros2.teleop_max_speed_m_s", (0.0, 2.0), "m/s", Said("`run.max_forward_m_s`"), "teleop's top speed, forward and backward"),
    float("ros2.teleop_max_turn_deg_s", (0.0, 500.0), "deg/s", Said("`run.turn_rate_deg_s`"), "teleop's top turn rate"),
    flag("ros2.allow_insecure_teleop", false, "let teleop run unattended (`--yes`, no terminal) on a shared network without DDS Security: the operator says they mean it"),
    other("ros2.security", Ty::Table, Said("none"), "`{ keystore = \"DIR\", enclave = \"/earshot\" }`: join only with that SROS 2 enclave's credentials, the keystore relative to the config file; an enclave lacking one of its six files exits 2 naming it"),
    other("convoy.chain", Ty::List, Said("none"), "the convoy's robots by their `[ros2] namespace`, the head first, 1 to 6, each once: robot k plays code `convoy.code + k` from its speaker (0.2 m behind its centre, aimed backward), hears every other robot's as they publish their poses, and follows robot k − 1 by its code. This robot is the entry that is its own namespace. Needs `ros2.enabled`, `ears.source = \"virtual\"` and `convoy.start_in_map`; a follower's `[leader]` is the robot ahead: `signal = \"code\"`, its code, and `ears.listen_for` the same, no course"),
    int("convoy.code", (1.0, 999.0), "", Num(1.0), "the code the head plays; the last robot's, `code` + robots − 1, at most 999"),
    float("convoy.speaker_level_db", (-80.0, 0.0), "dB", Said("`world.source_level_db`'s"), "each robot's speaker level at 1 m on its axis"),
    other("convoy.start_in_map", Ty::List, Said("none"), "`[x m, y m, heading deg]`: where this robot starts in the shared `map` frame; its odometry is placed there, `map → <prefix>odom` is published on its tf, and its world (the head's course, the room) is in `map`. In a room it must stand 0.26 m inside the walls"),
    flag("convoy.allow_insecure", false, "let a follower run unattended (`--yes`, no terminal) on a network other than loopback without DDS Security, where anyone could lead it by publishing the robot ahead's tf: the operator says they mean it"),
    float("convoy.wait_s", (1.0, 600.0), "s", Num(30.0), "a follower whose robot ahead has published no pose this long after the start fails (exit 1), naming the topic"),
    // [live]
    int("live.max_viewers", (1.0, 1000.0), "", Num(8.0), "viewers of `run --live` at once; the next is refused with 503 and counted in `live_refused`"),
    other("live.allowed_origins", Ty::List, Said("`[\"https://app.foxglove.dev\"]`"), "web origins whose pages may connect (403 otherwise); a client that sends no `Origin`, such as Foxglove's desktop app or a script, is always let in"),
];

/// The key at `path`. Panics on a path no key has: a validator's key is a literal checked
/// against this table by the tests.
pub fn key(path: &str) -> &'static Key {
    KEYS.iter()
        .find(|k| k.path == path)
        .unwrap_or_else(|| panic!("no config key {path}"))
}

/// A number as the reference writes it: whole numbers without a point, large ones grouped.
fn number(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        let s = format!("{}", v.abs() as u64);
        let mut out = String::new();
        for (i, c) in s.chars().enumerate() {
            if i > 0 && (s.len() - i) % 3 == 0 && s.len() > 4 {
                out.push(',');
            }
            out.push(c);
        }
        if v < 0.0 {
            format!("−{out}")
        } else {
            out
        }
    } else if v < 0.0 {
        format!("−{}", -v)
    } else {
        format!("{v}")
    }
}

impl Key {
    /// Its numeric default. Panics for a key whose default is not a number: the tests run
    /// every validator's default.
    pub fn num(&self) -> f64 {
        match self.default {
            Dflt::Num(v) => v,
            d => panic!("config key {} has no numeric default ({d:?})", self.path),
        }
    }

    /// Its boolean default (panics for another kind, as [`Key::num`]).
    pub fn flag(&self) -> bool {
        match self.default {
            Dflt::Bool(b) => b,
            d => panic!("config key {} has no boolean default ({d:?})", self.path),
        }
    }

    /// Its string default (panics for another kind, as [`Key::num`]).
    pub fn text(&self) -> &'static str {
        match self.default {
            Dflt::Text(t) => t,
            d => panic!("config key {} has no string default ({d:?})", self.path),
        }
    }

    /// Its table (`world.sources[]` for an array of tables).
    pub fn table(&self) -> &'static str {
        self.path.rsplit_once('.').map_or("", |(t, _)| t)
    }

    /// Its name in its table.
    pub fn name(&self) -> &'static str {
        self.path.rsplit_once('.').map_or(self.path, |(_, n)| n)
    }

    /// The allowed range as messages and the reference give it (`20..=1000 ms`).
    pub fn allowed(&self) -> String {
        match self.range {
            Some((lo, hi)) => format!("{lo}..={hi} {}", self.unit).trim().into(),
            None => String::new(),
        }
    }

    fn default_shown(&self) -> String {
        match self.default {
            Dflt::Num(v) => number(v),
            Dflt::Bool(b) => b.to_string(),
            Dflt::Text(t) => format!("`\"{t}\"`"),
            Dflt::Said(s) => s.to_string(),
        }
    }

    fn range_shown(&self) -> String {
        match self.range {
            Some((lo, hi)) => {
                let unit = if self.unit.is_empty() || self.unit.starts_with('(') {
                    String::new()
                } else {
                    format!(" {}", self.unit)
                };
                format!("{}–{}{unit}", number(lo), number(hi))
            }
            None => String::new(),
        }
    }
}

/// The tables in the reference's order, each with its heading's note.
const TABLES: &[(&str, &str)] = &[
    ("base", "the robot base and its link"),
    ("ears", "the two microphones and what is heard in them"),
    ("learning", "the learning lifecycle"),
    ("run", "the loop"),
    ("world", "the simulated world (simulation only)"),
    ("world.room", "the room around it (simulation; absent: the open world). The paper's course must fit with a metre to the walls, scaled down at most to a quarter, else exit 2"),
    ("world.sources[]", "`[[world.sources]]`, any number: other sounds in the world (simulation). A bad signal, position, level or speed exits 2 naming `world.sources`, the source's number, the value and the range"),
    ("leader", "what the leader plays (the simulated leader, a virtual leader, and `earshot beacon`) and where it drives"),
    ("emulator", "harder dynamics for the built-in emulator (bring-up tests; only with `base.port = \"emulator…\"`)"),
    ("ros2", "the daemon on a ROS 2 network (the `ros2` cargo feature; see [ROS 2](robot.md#ros-2))"),
    ("live", "who may watch `run --live`"),
    ("convoy", "a convoy of daemons over ROS 2, each robot following the one ahead by its code (see [A convoy over ROS 2](robot.md#a-convoy-over-ros-2))"),
];

/// `docs/configuration.md`, generated from [`KEYS`].
pub fn reference() -> String {
    let mut out = String::from(
        "# Configuration reference\n\n\
         <!-- Generated from src/config/keys.rs by `./dev docs`; a test fails when this page \
         differs from it. Edit the keys there, not here. -->\n\n\
         Every config key, its type, default, range and unit. Back to the \
         [README](../README.md).\n\n\
         Configs are TOML; unknown keys are errors that name the key, and every value is \
         range-checked (the message names the file, the key and the allowed range), before \
         anything is opened: a mistake exits 2. Flags that override a key pass the same \
         checks. Shipped: `configs/sim.toml` (the emulator), `configs/p3dx.toml`, \
         `configs/amigobot.toml`, `configs/virtual-leader.toml`.\n",
    );
    for (table, note) in TABLES {
        let heading = match *table {
            "world.sources[]" => "`[[world.sources]]`".to_string(),
            t => format!("`[{t}]`"),
        };
        out.push_str(&format!(
            "\n## {heading}\n\n{}{}.\n\n| key | type | default | range | meaning |\n|---|---|---|---|---|\n",
            note[..1].to_uppercase(),
            &note[1..]
        ));
        for k in KEYS.iter().filter(|k| k.table() == *table) {
            out.push_str(&format!(
                "| `{}` | {} | {} | {} | {} |\n",
                k.name(),
                k.ty.name(),
                k.default_shown(),
                k.range_shown(),
                k.doc
            ));
        }
    }
    out.push_str(
        "\nProfiles carry the conversion factors of ARIA's tables (AngleConvFactor exactly \
         2π/4096) and speed limits (p3dx 2.2 m/s, 500 °/s; amigobot 1.0 m/s, 300 °/s; the \
         others conservative). An unknown robot is refused with the list of profiles, never \
         driven with guessed factors.\n",
    );
    out
}
