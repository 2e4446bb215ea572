//! Robot profiles: per-model conversion factors (reference §9) and motion limits.
//!
//! Conversion factors are ARIA's built-in values, with AngleConvFactor exactly 2π/4096
//! (pitfall 14). Speed limits are ARIA's `MaxVelocity`/`MaxRVelocity` where its parameter
//! files give them (p3dx 2200 mm/s and 500 °/s, amigo 1000 mm/s and 300 °/s); the others are
//! conservative figures of our own. The client also lowers them to the robot's CONFIGpac
//! tops when the robot reports them.

use std::f64::consts::PI;

/// One robot model.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Profile {
    /// Profile key used in configs and `--profile` (e.g. `p3dx`).
    pub key: &'static str,
    /// Human-readable model name.
    pub model: &'static str,
    /// SYNC2 subclasses this profile answers for (lower case).
    pub subclasses: &'static [&'static str],
    /// Identity the emulator reports for this profile: (name, class, subclass).
    pub identity: (&'static str, &'static str, &'static str),
    /// mm per SIP position unit.
    pub dist_conv_mm: f64,
    /// mm/s per SIP wheel-velocity unit.
    pub vel_conv_mm_s: f64,
    /// Heading units per full turn (4096 for every P2/P3/AmigoBot/PeopleBot).
    pub angle_units_per_turn: u16,
    /// mm per sonar range unit.
    pub range_conv_mm: f64,
    /// rad/s of rotation per mm/s of (right − left)/2 wheel speed: 2 / track width in mm.
    pub diff_conv: f64,
    /// mm/s per VEL2 unit.
    pub vel2_divisor_mm_s: f64,
    /// Whether earshot may use VEL2 with this model.
    pub vel2: bool,
    /// Highest forward speed earshot will command, m/s.
    pub max_speed_m_s: f64,
    /// Highest turn rate earshot will command, deg/s.
    pub max_turn_rate_deg_s: f64,
    /// Translational acceleration the firmware uses by default, m/s².
    pub accel_m_s2: f64,
    /// Translational deceleration the firmware uses by default, m/s².
    pub decel_m_s2: f64,
    /// Rotational acceleration the firmware uses by default, deg/s².
    pub rot_accel_deg_s2: f64,
    /// Rotational deceleration the firmware uses by default, deg/s².
    pub rot_decel_deg_s2: f64,
    /// Number of sonar transducers.
    pub sonars: u8,
    /// Whether the model has bumper rings.
    pub bumpers: bool,
}

impl Profile {
    /// Radians per heading unit.
    pub fn angle_conv_rad(&self) -> f64 {
        2.0 * PI / f64::from(self.angle_units_per_turn)
    }

    /// Track width implied by DiffConvFactor, m (used by the emulator's kinematics).
    pub fn track_m(&self) -> f64 {
        2.0 / self.diff_conv / 1000.0
    }

    /// Distance after which the 15-bit X/Y counters roll over, m.
    pub fn rollover_m(&self) -> f64 {
        32768.0 * self.dist_conv_mm / 1000.0
    }
}

const P3_LIMITS: (f64, f64, f64, f64, f64, f64) = (2.2, 500.0, 0.3, 0.3, 100.0, 100.0);

macro_rules! profile {
    ($key:expr, $model:expr, [$($sub:expr),*], $id:expr,
     dist $dist:expr, vel $vel:expr, range $range:expr, diff $diff:expr,
     limits $limits:expr, sonars $sonars:expr, bumpers $bumpers:expr) => {
        Profile {
            key: $key,
            model: $model,
            subclasses: &[$($sub),*],
            identity: $id,
            dist_conv_mm: $dist,
            vel_conv_mm_s: $vel,
            angle_units_per_turn: 4096,
            range_conv_mm: $range,
            diff_conv: $diff,
            vel2_divisor_mm_s: 20.0,
            vel2: true,
            max_speed_m_s: $limits.0,
            max_turn_rate_deg_s: $limits.1,
            accel_m_s2: $limits.2,
            decel_m_s2: $limits.3,
            rot_accel_deg_s2: $limits.4,
            rot_decel_deg_s2: $limits.5,
            sonars: $sonars,
            bumpers: $bumpers,
        }
    };
}

/// Every profile earshot knows.
pub fn all() -> Vec<Profile> {
    vec![
        profile!("p2dx", "Pioneer 2-DX (P2OS)", ["p2dx"], ("Pioneer2", "Pioneer", "p2dx"),
            dist 0.84, vel 1.0, range 0.268, diff 0.0056,
            limits (1.5, 300.0, 0.3, 0.3, 100.0, 100.0), sonars 16, bumpers false),
        profile!("p3dx", "Pioneer 3-DX (AROS)", ["p3dx", "p2d8", "p2d8+"], ("Pioneer3", "Pioneer", "p3dx"),
            dist 0.485, vel 1.0, range 1.0, diff 0.0056,
            limits P3_LIMITS, sonars 16, bumpers false),
        profile!("p3dx-sh", "Pioneer 3-DX (ARCOS)", ["p3dx-sh"], ("Pioneer3", "Pioneer", "p3dx-sh"),
            dist 1.0, vel 1.0, range 1.0, diff 0.0056,
            limits P3_LIMITS, sonars 16, bumpers false),
        profile!("amigobot", "AmigoBot (AmigOS)", ["amigo"], ("AmigoBot", "Pioneer", "amigo"),
            dist 0.5083, vel 0.6154, range 1.0, diff 0.011,
            limits (1.0, 300.0, 0.3, 0.3, 100.0, 100.0), sonars 8, bumpers false),
        profile!("amigobot-sh", "AmigoBot (AmigoSH)", ["amigo-sh"], ("AmigoBot", "Pioneer", "amigo-sh"),
            dist 1.0, vel 1.0, range 1.0, diff 0.011,
            limits (1.0, 300.0, 0.3, 0.3, 100.0, 100.0), sonars 8, bumpers false),
        profile!("peoplebot", "PeopleBot (P2OS)", ["p2pb"], ("PeopleBot", "Pioneer", "p2pb"),
            dist 0.424, vel 1.0, range 0.268, diff 0.0056,
            limits (1.2, 300.0, 0.3, 0.3, 100.0, 100.0), sonars 24, bumpers true),
        profile!("peoplebot-sh", "PeopleBot (ARCOS)", ["peoplebot-sh"], ("PeopleBot", "Pioneer", "peoplebot-sh"),
            dist 1.0, vel 1.0, range 1.0, diff 0.006,
            limits (1.2, 300.0, 0.3, 0.3, 100.0, 100.0), sonars 32, bumpers true),
        // MobileSim/AMRISim's default robot: a p3dx with AROS factors, named after the simulator.
        profile!("mobilesim", "MobileSim default (simulated Pioneer 3-DX)", [], ("MobileSim", "Pioneer", "p3dx"),
            dist 0.485, vel 1.0, range 1.0, diff 0.0056,
            limits P3_LIMITS, sonars 16, bumpers false),
    ]
}

/// The profile with this key (case-insensitive).
pub fn by_key(key: &str) -> Option<Profile> {
    all().into_iter().find(|p| p.key.eq_ignore_ascii_case(key))
}

/// Comma-separated list of the profile keys, for error messages.
pub fn keys() -> String {
    all().iter().map(|p| p.key).collect::<Vec<_>>().join(", ")
}

/// The profile for an identity reported at sync: simulators by name, robots by subclass.
pub fn for_identity(name: &str, subclass: &str) -> Option<Profile> {
    if name.eq_ignore_ascii_case("MobileSim") || name.eq_ignore_ascii_case("AMRISim") {
        let sim = by_key("mobilesim")?;
        // A simulator models other robots too: its subclass wins when it names one.
        return match_subclass(subclass)
            .map(|mut p| {
                p.key = sim.key;
                p.model = sim.model;
                p
            })
            .or(Some(sim));
    }
    match_subclass(subclass)
}

fn match_subclass(subclass: &str) -> Option<Profile> {
    let sub = subclass.to_ascii_lowercase();
    all()
        .into_iter()
        .find(|p| p.subclasses.contains(&sub.as_str()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn required_models_are_present() {
        for key in [
            "p2dx",
            "p3dx",
            "amigobot",
            "peoplebot",
            "mobilesim",
            "p3dx-sh",
        ] {
            assert!(by_key(key).is_some(), "{key}");
        }
    }

    #[test]
    fn angle_factor_is_exact_not_arias_rounded_value() {
        let p = by_key("p3dx").unwrap();
        assert!((p.angle_conv_rad() - 0.001_533_980_8).abs() < 1e-9);
        // ARIA's .p files say 0.00153: 0.26 % short, i.e. 0.94° lost per turn.
        assert!((p.angle_conv_rad() * 4096.0 - 2.0 * PI).abs() < 1e-12);
    }

    #[test]
    fn identity_lookup() {
        assert_eq!(for_identity("x", "P3DX").unwrap().key, "p3dx");
        assert_eq!(for_identity("x", "amigo").unwrap().vel_conv_mm_s, 0.6154);
        assert_eq!(for_identity("AMRISim", "p3dx").unwrap().key, "mobilesim");
        assert_eq!(
            for_identity("AMRISim", "amigo").unwrap().dist_conv_mm,
            0.5083
        );
        assert!(for_identity("x", "wheelchair").is_none());
    }

    #[test]
    fn rollover_distances_match_reference() {
        assert!((by_key("p3dx").unwrap().rollover_m() - 15.89).abs() < 0.01);
        assert!((by_key("p3dx-sh").unwrap().rollover_m() - 32.768).abs() < 0.001);
        assert!((by_key("p3dx").unwrap().track_m() - 0.357).abs() < 0.001);
    }
}
