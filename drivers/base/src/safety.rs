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
/// movement not while the robot is blocked (it would drive into what stopped it) unless it
/// backs away from it; a zero speed, which stops, always passes a fresh SIP.
pub fn admit(cmds: &[Command], sip_fresh: bool, state: &RobotState) -> Admit {
    if !sip_fresh {
        return Admit::NoFreshSip;
    }
    let moving = cmds.iter().any(is_nonzero_motion);
    if moving && state.blocked() && !backs_away(cmds, state) {
        return Admit::Blocked;
    }
    Admit::Send { moving }
}

/// Whether `cmds` drive a blocked robot straight away from what blocks it: the bumpers of
/// one side pressed (the wheels may stall as they push), and every translation away from
/// that side, at least one of them, with any rotation beside it. A bumper is a switch that
/// stays pressed while the robot rests against the obstacle, so without this a robot that
/// bumped a wall could never be backed off it, by its controller or by teleop. Turning in
/// place at the contact (the bumper ring dragging along it), a heading, a stall with no
/// bumper (its cause unknown) and both sides pressed stay refused.
pub fn backs_away(cmds: &[Command], state: &RobotState) -> bool {
    let (front, rear) = (state.front_bumpers != 0, state.rear_bumpers != 0);
    if front == rear {
        return false;
    }
    // The sign a translation away from the pressed side has.
    let away = if front { -1 } else { 1 };
    let mut translates = false;
    for c in cmds {
        match c {
            Command::Vel(0) | Command::RotVel(_) => {}
            Command::Vel(v) if v.signum() == away => translates = true,
            Command::Vel2 { left, right }
                if i32::from(*left).signum() == away && i32::from(*right).signum() == away =>
            {
                translates = true
            }
            Command::Vel2 { left: 0, right: 0 } => {}
            _ => return false,
        }
    }
    translates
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
        let free = RobotState::default();
        let stalled = RobotState {
            left_stalled: true,
            ..RobotState::default()
        };
        assert_eq!(admit(&go, false, &free), Admit::NoFreshSip);
        assert_eq!(admit(&halt, false, &free), Admit::NoFreshSip);
        assert_eq!(admit(&go, true, &stalled), Admit::Blocked);
        assert_eq!(admit(&halt, true, &stalled), Admit::Send { moving: false });
        assert_eq!(admit(&go, true, &free), Admit::Send { moving: true });
        assert_eq!(admit(&halt, true, &free), Admit::Send { moving: false });
    }

    /// A robot against something may back straight away from it and do nothing else.
    #[test]
    fn a_bumped_robot_may_back_away_and_only_that() {
        let vel = |v: i32, w: i32| vec![Command::Vel(v), Command::RotVel(w)];
        let wheels = |left: i8, right: i8| vec![Command::Vel2 { left, right }];
        // Pushing into it: the wheels stall and the front bumper is pressed.
        let front = RobotState {
            left_stalled: true,
            right_stalled: true,
            front_bumpers: 0b100,
            ..RobotState::default()
        };
        let rear = RobotState {
            rear_bumpers: 0b1,
            ..RobotState::default()
        };
        let both = RobotState {
            rear_bumpers: 0b1,
            ..front.clone()
        };
        let stall_only = RobotState {
            right_stalled: true,
            ..RobotState::default()
        };
        let sent = Admit::Send { moving: true };
        for away in [vel(-200, 0), vel(-200, -15), wheels(-3, -1)] {
            assert_eq!(admit(&away, true, &front), sent, "{away:?}");
            assert_eq!(admit(&away, true, &rear), Admit::Blocked, "{away:?}");
            assert_eq!(admit(&away, true, &both), Admit::Blocked, "{away:?}");
            assert_eq!(admit(&away, true, &stall_only), Admit::Blocked, "{away:?}");
        }
        for into in [vel(200, 0), vel(0, 20), wheels(-3, 2), wheels(0, -2)] {
            assert_eq!(admit(&into, true, &front), Admit::Blocked, "{into:?}");
        }
        assert_eq!(admit(&vel(200, 10), true, &rear), sent);
        assert_eq!(admit(&wheels(2, 2), true, &rear), sent);
        for other in [
            vec![Command::Head(90)],
            vec![Command::DeltaHead(-10)],
            vec![Command::RotVel(30)],
            vec![Command::Vel(-200), Command::Head(0)],
        ] {
            assert_eq!(admit(&other, true, &front), Admit::Blocked, "{other:?}");
        }
        // Stopping always passes.
        assert_eq!(
            admit(&vel(0, 0), true, &both),
            Admit::Send { moving: false }
        );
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
