//! The controller's variables, with their types (UR's RTDE guide, e-Series 5.x): every output
//! `ur-rtde`'s receive interface asks for by default, the status words, the general-purpose
//! registers, and the inputs a client may write.

use crate::rtde::VarType::{self, *};

/// The outputs (controller → client) that are not registers.
const OUTPUTS: &[(&str, VarType)] = &[
    ("timestamp", Double),
    ("target_q", Vector6d),
    ("target_qd", Vector6d),
    ("target_qdd", Vector6d),
    ("target_current", Vector6d),
    ("target_moment", Vector6d),
    ("actual_q", Vector6d),
    ("actual_qd", Vector6d),
    ("actual_current", Vector6d),
    ("joint_control_output", Vector6d),
    ("actual_TCP_pose", Vector6d),
    ("actual_TCP_speed", Vector6d),
    ("actual_TCP_force", Vector6d),
    ("target_TCP_pose", Vector6d),
    ("target_TCP_speed", Vector6d),
    ("actual_digital_input_bits", Uint64),
    ("joint_temperatures", Vector6d),
    ("actual_execution_time", Double),
    ("robot_mode", Int32),
    ("joint_mode", Vector6Int32),
    ("safety_mode", Int32),
    ("safety_status", Int32),
    ("actual_tool_accelerometer", Vector3d),
    ("speed_scaling", Double),
    ("target_speed_fraction", Double),
    ("actual_momentum", Double),
    ("actual_main_voltage", Double),
    ("actual_robot_voltage", Double),
    ("actual_robot_current", Double),
    ("actual_joint_voltage", Vector6d),
    ("actual_digital_output_bits", Uint64),
    ("runtime_state", Uint32),
    ("elbow_position", Vector3d),
    ("elbow_velocity", Vector3d),
    ("robot_status_bits", Uint32),
    ("safety_status_bits", Uint32),
    ("analog_io_types", Uint32),
    ("standard_analog_input0", Double),
    ("standard_analog_input1", Double),
    ("standard_analog_output0", Double),
    ("standard_analog_output1", Double),
    ("io_current", Double),
    ("tool_mode", Uint32),
    ("tool_analog_input_types", Uint32),
    ("tool_analog_input0", Double),
    ("tool_analog_input1", Double),
    ("tool_output_voltage", Int32),
    ("tool_output_current", Double),
    ("tool_temperature", Double),
    ("tcp_force_scalar", Double),
    ("output_bit_registers0_to_31", Uint32),
    ("output_bit_registers32_to_63", Uint32),
    ("input_bit_registers0_to_31", Uint32),
    ("input_bit_registers32_to_63", Uint32),
    ("ft_raw_wrench", Vector6d),
    ("payload", Double),
    ("payload_cog", Vector3d),
    ("payload_inertia", Vector6d),
    ("script_control_line", Uint32),
];

/// The inputs (client → controller) that are not registers.
const INPUTS: &[(&str, VarType)] = &[
    ("speed_slider_mask", Uint32),
    ("speed_slider_fraction", Double),
    ("standard_digital_output_mask", Uint8),
    ("standard_digital_output", Uint8),
    ("configurable_digital_output_mask", Uint8),
    ("configurable_digital_output", Uint8),
    ("tool_digital_output_mask", Uint8),
    ("tool_digital_output", Uint8),
    ("standard_analog_output_mask", Uint8),
    ("standard_analog_output_type", Uint8),
    ("standard_analog_output_0", Double),
    ("standard_analog_output_1", Double),
    ("input_bit_registers0_to_31", Uint32),
    ("input_bit_registers32_to_63", Uint32),
    ("external_force_torque", Vector6d),
];

/// The general-purpose registers: `<prefix><n>` for n in 0..=47 (64..=127 for the bits).
fn register(name: &str, prefix: &str) -> Option<VarType> {
    let n: u32 = name.strip_prefix(prefix)?.parse().ok()?;
    if prefix.ends_with("int_register_") && n <= 47 {
        Some(Int32)
    } else if prefix.ends_with("double_register_") && n <= 47 {
        Some(Double)
    } else if prefix.ends_with("bit_register_") && (64..=127).contains(&n) {
        Some(Bool)
    } else {
        None
    }
}

/// The type of output `name`, or `None` when the controller has no such output (`NOT_FOUND`).
pub fn output_type(name: &str) -> Option<VarType> {
    OUTPUTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .or_else(|| {
            [
                "output_int_register_",
                "output_double_register_",
                "output_bit_register_",
            ]
            .into_iter()
            .chain([
                "input_int_register_",
                "input_double_register_",
                "input_bit_register_",
            ])
            .find_map(|p| register(name, p))
        })
}

/// The type of input `name`, or `None` when the controller has no such input (`NOT_FOUND`).
pub fn input_type(name: &str) -> Option<VarType> {
    INPUTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .or_else(|| {
            [
                "input_int_register_",
                "input_double_register_",
                "input_bit_register_",
            ]
            .into_iter()
            .find_map(|p| register(name, p))
        })
}

/// `robot_mode` values.
pub mod robot_mode {
    /// The controller is not connected to the arm.
    pub const DISCONNECTED: i32 = 0;
    /// Brakes engaged, power on.
    pub const IDLE: i32 = 5;
    /// Power off.
    pub const POWER_OFF: i32 = 3;
    /// Brakes released, ready to run a program.
    pub const RUNNING: i32 = 7;
}

/// `safety_mode` values.
pub mod safety_mode {
    /// Normal operation.
    pub const NORMAL: i32 = 1;
    /// Reduced mode.
    pub const REDUCED: i32 = 2;
    /// A protective stop.
    pub const PROTECTIVE_STOP: i32 = 3;
    /// Recovery mode.
    pub const RECOVERY: i32 = 4;
    /// A safeguard stop (the safety I/O).
    pub const SAFEGUARD_STOP: i32 = 5;
    /// An emergency stop from a system E-stop input.
    pub const SYSTEM_EMERGENCY_STOP: i32 = 6;
    /// An emergency stop from the teach pendant or a robot E-stop input.
    pub const ROBOT_EMERGENCY_STOP: i32 = 7;
    /// A safety violation.
    pub const VIOLATION: i32 = 8;
    /// A safety fault.
    pub const FAULT: i32 = 9;
}

/// Bits of `safety_status_bits`.
pub mod safety_bits {
    /// Normal mode.
    pub const NORMAL_MODE: u32 = 1 << 0;
    /// Reduced mode.
    pub const REDUCED_MODE: u32 = 1 << 1;
    /// Protective stop.
    pub const PROTECTIVE_STOPPED: u32 = 1 << 2;
    /// Recovery mode.
    pub const RECOVERY_MODE: u32 = 1 << 3;
    /// Safeguard stop.
    pub const SAFEGUARD_STOPPED: u32 = 1 << 4;
    /// System emergency stop.
    pub const SYSTEM_EMERGENCY_STOPPED: u32 = 1 << 5;
    /// Robot emergency stop.
    pub const ROBOT_EMERGENCY_STOPPED: u32 = 1 << 6;
    /// Emergency stop (either).
    pub const EMERGENCY_STOPPED: u32 = 1 << 7;
    /// Violation.
    pub const VIOLATION: u32 = 1 << 8;
    /// Fault.
    pub const FAULT: u32 = 1 << 9;
    /// Stopped due to safety.
    pub const STOPPED_DUE_TO_SAFETY: u32 = 1 << 10;
}

/// Bits of `robot_status_bits`.
pub mod robot_bits {
    /// Power on.
    pub const POWER_ON: u32 = 1 << 0;
    /// A program is running.
    pub const PROGRAM_RUNNING: u32 = 1 << 1;
    /// The teach button is pressed.
    pub const TEACH_BUTTON: u32 = 1 << 2;
    /// The power button is pressed.
    pub const POWER_BUTTON: u32 = 1 << 3;
}

/// `runtime_state` values.
pub mod runtime_state {
    /// Stopped.
    pub const STOPPED: u32 = 1;
    /// Playing (a program runs).
    pub const PLAYING: u32 = 2;
    /// Pausing.
    pub const PAUSING: u32 = 3;
    /// Paused.
    pub const PAUSED: u32 = 4;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The outputs `ur-rtde` 1.6.5's `RTDEReceiveInterface` asks for by default (captured from
    /// its `O` request): every one must be known.
    pub(crate) const UR_RTDE_RECEIVE_DEFAULTS: &str = "timestamp,target_q,target_qd,target_qdd,target_current,target_moment,actual_q,actual_qd,actual_current,joint_control_output,actual_TCP_pose,actual_TCP_speed,actual_TCP_force,target_TCP_pose,target_TCP_speed,actual_digital_input_bits,joint_temperatures,actual_execution_time,robot_mode,joint_mode,safety_mode,actual_tool_accelerometer,speed_scaling,target_speed_fraction,actual_momentum,actual_main_voltage,actual_robot_voltage,actual_robot_current,actual_joint_voltage,actual_digital_output_bits,runtime_state,standard_analog_input0,standard_analog_input1,standard_analog_output0,standard_analog_output1,robot_status_bits,safety_status_bits,ft_raw_wrench,payload,payload_cog,payload_inertia,output_int_register_2,output_int_register_12,output_int_register_13,output_int_register_14,output_int_register_15,output_int_register_16,output_int_register_17,output_int_register_18,output_int_register_19,output_double_register_12,output_double_register_13,output_double_register_14,output_double_register_15,output_double_register_16,output_double_register_17,output_double_register_18,output_double_register_19,";

    #[test]
    fn every_default_output_of_ur_rtde_is_known_and_typed_as_ur_documents() {
        let names: Vec<&str> = UR_RTDE_RECEIVE_DEFAULTS
            .split(',')
            .filter(|n| !n.is_empty())
            .collect();
        assert_eq!(names.len(), 58);
        for n in &names {
            assert!(output_type(n).is_some(), "{n} unknown");
        }
        assert_eq!(output_type("actual_TCP_pose"), Some(Vector6d));
        assert_eq!(output_type("joint_mode"), Some(Vector6Int32));
        assert_eq!(output_type("robot_status_bits"), Some(Uint32));
        assert_eq!(output_type("output_int_register_47"), Some(Int32));
        assert_eq!(output_type("output_int_register_48"), None);
        assert_eq!(output_type("output_bit_register_64"), Some(Bool));
        assert_eq!(output_type("output_bit_register_63"), None);
        assert_eq!(
            output_type("actual_tcp_pose"),
            None,
            "names are case-sensitive"
        );
        assert_eq!(input_type("input_double_register_24"), Some(Double));
        assert_eq!(input_type("actual_q"), None, "an output is not an input");
        assert_eq!(input_type("input_int_register_x"), None);
    }
}
