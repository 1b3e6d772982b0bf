//! A sample's safety words → the reason the cell must stop. UR reports its stops in
//! `safety_status_bits` (the e-Series and CB3 since 3.4); `safety_mode` says the same as one
//! number and is read where the bits are empty (an older controller).

use crate::driver::ArmSample;
use softjig_ur::program::ProgramState;
use softjig_ur::rtde::vars::{robot_bits, robot_mode, runtime_state, safety_bits, safety_mode};

/// Why the bridge stopped the cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopCause {
    /// An emergency stop (the robot's, the system's, or an external one).
    EmergencyStop,
    /// A protective stop (a collision, a limit).
    ProtectiveStop,
    /// A safeguard stop (a light curtain, a door).
    SafeguardStop,
    /// A safety limit violated.
    Violation,
    /// A safety fault.
    Fault,
    /// The arm no longer runs (`robot_mode`).
    NotRunning(i32),
    /// The control program is not servoing any more (stopped by its watchdog, by a stop, or
    /// another program took over).
    ProgramStopped(ProgramState),
    /// The connection is gone, or the controller went silent.
    ConnectionLost(String),
}

impl core::fmt::Display for StopCause {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::EmergencyStop => f.write_str("robot: emergency stop"),
            Self::ProtectiveStop => f.write_str("robot: protective stop"),
            Self::SafeguardStop => f.write_str("robot: safeguard stop"),
            Self::Violation => f.write_str("robot: safety violation"),
            Self::Fault => f.write_str("robot: safety fault"),
            Self::NotRunning(mode) => write!(
                f,
                "robot: not running (robot_mode {mode}, {})",
                softjig_ur::dashboard::robot_mode_name(*mode)
            ),
            Self::ProgramStopped(s) => write!(f, "robot: control program stopped ({s:?})"),
            Self::ConnectionLost(why) => write!(f, "robot: connection lost: {why}"),
        }
    }
}

/// The reason `s` must stop the cell. `armed`: the control program has been running, so that
/// it no longer running is a stop too.
pub fn classify(s: &ArmSample, armed: bool) -> Option<StopCause> {
    let b = s.safety_bits;
    let any = |mask: u32| b & mask != 0;
    let mode = s.safety_mode;
    if any(safety_bits::SYSTEM_EMERGENCY_STOPPED
        | safety_bits::ROBOT_EMERGENCY_STOPPED
        | safety_bits::EMERGENCY_STOPPED)
        || (b == 0
            && matches!(
                mode,
                safety_mode::SYSTEM_EMERGENCY_STOP | safety_mode::ROBOT_EMERGENCY_STOP
            ))
    {
        return Some(StopCause::EmergencyStop);
    }
    if any(safety_bits::FAULT) || (b == 0 && mode == safety_mode::FAULT) {
        return Some(StopCause::Fault);
    }
    if any(safety_bits::VIOLATION) || (b == 0 && mode == safety_mode::VIOLATION) {
        return Some(StopCause::Violation);
    }
    if any(safety_bits::PROTECTIVE_STOPPED) || (b == 0 && mode == safety_mode::PROTECTIVE_STOP) {
        return Some(StopCause::ProtectiveStop);
    }
    if any(safety_bits::SAFEGUARD_STOPPED) || (b == 0 && mode == safety_mode::SAFEGUARD_STOP) {
        return Some(StopCause::SafeguardStop);
    }
    if !armed {
        return None;
    }
    if s.robot_mode != robot_mode::RUNNING {
        return Some(StopCause::NotRunning(s.robot_mode));
    }
    let program = ProgramState::from_code(s.program_state);
    if program != ProgramState::Servoing
        || s.runtime_state != runtime_state::PLAYING
        || s.robot_bits & robot_bits::PROGRAM_RUNNING == 0
    {
        return Some(StopCause::ProgramStopped(program));
    }
    None
}

/// The program runs and servos: what the bridge waits for before it reports ready.
pub fn program_running(s: &ArmSample) -> bool {
    ProgramState::from_code(s.program_state) == ProgramState::Servoing
        && s.runtime_state == runtime_state::PLAYING
        && s.robot_bits & robot_bits::PROGRAM_RUNNING != 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn running() -> ArmSample {
        ArmSample {
            robot_mode: robot_mode::RUNNING,
            safety_mode: safety_mode::NORMAL,
            safety_bits: safety_bits::NORMAL_MODE,
            runtime_state: runtime_state::PLAYING,
            robot_bits: robot_bits::POWER_ON | robot_bits::PROGRAM_RUNNING,
            program_state: ProgramState::Servoing.code(),
            ..Default::default()
        }
    }

    #[test]
    fn each_stop_is_named_and_a_running_program_is_none() {
        assert_eq!(classify(&running(), true), None);
        assert!(program_running(&running()));
        let with = |bits: u32| ArmSample {
            safety_bits: bits,
            ..running()
        };
        assert_eq!(
            classify(&with(safety_bits::PROTECTIVE_STOPPED), false),
            Some(StopCause::ProtectiveStop)
        );
        assert_eq!(
            classify(&with(safety_bits::ROBOT_EMERGENCY_STOPPED), false),
            Some(StopCause::EmergencyStop)
        );
        assert_eq!(
            classify(&with(safety_bits::SAFEGUARD_STOPPED), true),
            Some(StopCause::SafeguardStop)
        );
        assert_eq!(
            classify(&with(safety_bits::VIOLATION), true),
            Some(StopCause::Violation)
        );
        assert_eq!(
            classify(
                &with(safety_bits::FAULT | safety_bits::PROTECTIVE_STOPPED),
                true
            ),
            Some(StopCause::Fault),
            "the graver stop wins"
        );
        // An older controller: no bits, the mode alone.
        let old = ArmSample {
            safety_bits: 0,
            safety_mode: safety_mode::PROTECTIVE_STOP,
            ..running()
        };
        assert_eq!(classify(&old, false), Some(StopCause::ProtectiveStop));
    }

    #[test]
    fn a_stopped_program_stops_the_cell_only_once_armed() {
        let stopped = ArmSample {
            program_state: ProgramState::WatchdogStopped.code(),
            runtime_state: runtime_state::STOPPED,
            ..running()
        };
        assert_eq!(classify(&stopped, false), None, "not started yet");
        assert_eq!(
            classify(&stopped, true),
            Some(StopCause::ProgramStopped(ProgramState::WatchdogStopped))
        );
        assert!(!program_running(&stopped));
        let off = ArmSample {
            robot_mode: robot_mode::IDLE,
            ..running()
        };
        assert_eq!(classify(&off, true), Some(StopCause::NotRunning(5)));
    }
}
