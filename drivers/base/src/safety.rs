//! The client's safety gate, as pure rules: which commands count as motion, when a motion
//! command may go out, when the robot must be stopped, and when the keep-alive may speak
//! for the caller. The link task ([`crate::client`]) applies them; the rules themselves
//! take times and flags, not a clock or a port, so each is unit-tested here.

use std::time::Duration;

use crate::command::Command;
use crate::state::RobotState;

/// A command that moves (or may move) the robot: translation, rotation, wheel speeds,
/// heading changes, and command 8 (MOVE) however it is written.
pub fn is_motion(c: &Command) -> bool {
    matches!(
        c,
        Command::Vel(_)
            | Command::RotVel(_)
            | Command::Vel2 { .. }
            | Command::Head(_)
            | Command::DeltaHead(_)
            | Command::Other { number: 8, .. }
    )
}

/// A motion command that asks for movement (a zero speed is a way of stopping).
pub fn is_nonzero_motion(c: &Command) -> bool {
    match c {
        Command::Vel(v) | Command::RotVel(v) | Command::DeltaHead(v) => *v != 0,
        Command::Vel2 { left, right } => *left != 0 || *right != 0,
        Command::Head(_) | Command::Other { .. } => true,
        _ => false,
    }
}

/// Why the robot counts as blocked: each stalled wheel and pressed bumper, named.
pub fn blocked_reason(s: &RobotState) -> String {
    let mut parts = Vec::new();
    if s.left_stalled {
        parts.push("left wheel stalled");
    }
    if s.right_stalled {
        parts.push("right wheel stalled");
    }
    if s.front_bumpers != 0 {
        parts.push("front bumper pressed");
    }
    if s.rear_bumpers != 0 {
        parts.push("rear bumper pressed");
    }
    parts.join(", ")
}

/// Whether the robot spoke recently enough to be driven: a SIP at `last_sip_s` is fresh at
/// `now_s` for `stale` (none yet: not fresh, so nothing moves before the robot has spoken).
pub fn sip_fresh(last_sip_s: Option<f64>, now_s: f64, stale: Duration) -> bool {
    last_sip_s.is_some_and(|t| now_s - t <= stale.as_secs_f64())
}

/// What the gate does with one motion request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Send it; afterwards the robot counts as moving when `moving`.
    Send {
        /// The request asks for movement.
        moving: bool,
    },
    /// Refused: no fresh SIP (the robot's state is unknown).
    NoFreshSip,
    /// Refused: the robot is blocked (a stall, a bumper) and this would drive it on.
    Blocked,
}

/// The motion rule: a motion request goes out only on a fresh SIP, and one that asks for
/// movement not while the robot is blocked (it would drive into what stopped it); a zero
/// speed, which stops, always passes a fresh SIP.
pub fn admit(cmds: &[Command], sip_fresh: bool, blocked: bool) -> Admit {
    if !sip_fresh {
        return Admit::NoFreshSip;
    }
    let moving = cmds.iter().any(is_nonzero_motion);
    if moving && blocked {
        return Admit::Blocked;
    }
    Admit::Send { moving }
}

/// The command timeout: a moving robot whose caller sent no motion command for `limit`
/// (`None`: off, the firmware watchdog alone) is stopped, and this says why.
pub fn timeout_stop(
    moving: bool,
    since_motion: Duration,
    limit: Option<Duration>,
) -> Option<String> {
    let limit = limit?;
    (moving && since_motion > limit)
        .then(|| format!("no motion command for {} ms", limit.as_millis()))
}

/// Whether the keep-alive PULSE is due: nothing written for `keepalive`, and the caller
/// alive — a standing robot always is, a moving one only while its caller sends motion
/// commands within `keepalive`. A hung control loop thus starves the firmware watchdog
/// instead of driving on at its last speed.
pub fn pulse_due(
    moving: bool,
    since_motion: Duration,
    since_write: Duration,
    keepalive: Duration,
) -> bool {
    let caller_alive = !moving || since_motion < keepalive;
    since_write >= keepalive && caller_alive
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn motion_is_classified_by_what_it_can_do() {
        for c in [
            Command::Vel(0),
            Command::RotVel(5),
            Command::Vel2 { left: 0, right: 0 },
            Command::Head(90),
            Command::DeltaHead(0),
        ] {
            assert!(is_motion(&c), "{c:?}");
        }
        for c in [
            Command::Stop,
            Command::Pulse,
            Command::Enable(true),
            Command::Close,
        ] {
            assert!(!is_motion(&c), "{c:?}");
            assert!(!is_nonzero_motion(&c), "{c:?}");
        }
        assert!(!is_nonzero_motion(&Command::Vel(0)));
        assert!(!is_nonzero_motion(&Command::Vel2 { left: 0, right: 0 }));
        assert!(is_nonzero_motion(&Command::Vel2 { left: 0, right: -1 }));
        assert!(is_nonzero_motion(&Command::DeltaHead(-3)));
        // A heading is a place to turn to: it always may move.
        assert!(is_nonzero_motion(&Command::Head(0)));
    }

    #[test]
    fn nothing_moves_without_a_fresh_sip_or_into_what_blocked_it() {
        let go = [Command::Vel(300), Command::RotVel(0)];
        let halt = [Command::Vel(0), Command::RotVel(0)];
        assert_eq!(admit(&go, false, false), Admit::NoFreshSip);
        assert_eq!(admit(&halt, false, false), Admit::NoFreshSip);
        assert_eq!(admit(&go, true, true), Admit::Blocked);
        assert_eq!(admit(&halt, true, true), Admit::Send { moving: false });
        assert_eq!(admit(&go, true, false), Admit::Send { moving: true });
        assert_eq!(admit(&halt, true, false), Admit::Send { moving: false });
    }

    #[test]
    fn a_sip_is_fresh_up_to_the_stale_time_and_none_is_never_fresh() {
        let stale = ms(500);
        assert!(!sip_fresh(None, 10.0, stale));
        assert!(sip_fresh(Some(10.0), 10.5, stale));
        assert!(!sip_fresh(Some(10.0), 10.501, stale));
        assert!(sip_fresh(Some(10.0), 10.0, stale));
    }

    #[test]
    fn a_moving_robot_whose_caller_went_quiet_is_stopped_and_says_why() {
        let limit = Some(ms(600));
        assert_eq!(timeout_stop(true, ms(600), limit), None);
        assert_eq!(
            timeout_stop(true, ms(601), limit).as_deref(),
            Some("no motion command for 600 ms")
        );
        assert_eq!(timeout_stop(false, ms(5000), limit), None, "standing");
        assert_eq!(
            timeout_stop(true, ms(5000), None),
            None,
            "off: the watchdog's"
        );
    }

    #[test]
    fn the_keepalive_never_speaks_for_a_hung_loop_on_a_moving_robot() {
        let k = ms(500);
        // Standing: pulses once the line has been quiet for the keep-alive time.
        assert!(pulse_due(false, ms(60_000), ms(500), k));
        assert!(!pulse_due(false, ms(60_000), ms(499), k));
        // Moving with a live caller: pulses as needed.
        assert!(pulse_due(true, ms(100), ms(500), k));
        // Moving with a caller silent for the keep-alive time: no pulse, so the firmware
        // watchdog stops the robot.
        assert!(!pulse_due(true, ms(500), ms(5000), k));
    }

    #[test]
    fn a_blocked_robot_names_every_cause() {
        let mut s = RobotState::default();
        assert_eq!(blocked_reason(&s), "");
        s.left_stalled = true;
        s.front_bumpers = 1;
        assert!(s.blocked());
        assert_eq!(
            blocked_reason(&s),
            "left wheel stalled, front bumper pressed"
        );
        s.right_stalled = true;
        s.rear_bumpers = 2;
        assert_eq!(
            blocked_reason(&s),
            "left wheel stalled, right wheel stalled, front bumper pressed, rear bumper pressed"
        );
    }
}
