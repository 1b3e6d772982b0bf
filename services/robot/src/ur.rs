//! A Universal Robots arm: RTDE for the state and the target, the script interface for
//! softjig's control program, the Robotiq socket for the gripper, the dashboard for the
//! operator. The [`RobotDriver`] for UR.

use crate::driver::{ArmSample, DriverError, RobotDriver};
use crate::safety::{self, StopCause};
use softjig_shared::config::{Controller, RobotConfig};
use softjig_ur::program::{self, COMMAND_SERVO, COMMAND_STOP, ServoParams, regs};
use softjig_ur::rtde::client::{Client, ControllerVersion};
use softjig_ur::rtde::{Recipe, Value};
use std::net::{SocketAddr, ToSocketAddrs};
use std::time::Duration;

/// The outputs the bridge reads, in recipe order (the indices of [`ArmSample`]'s fields).
pub const OUTPUTS: [&str; 11] = [
    "timestamp",
    "actual_TCP_pose",
    "actual_TCP_speed",
    "actual_q",
    "robot_mode",
    "safety_mode",
    "safety_status_bits",
    "runtime_state",
    "robot_status_bits",
    regs::STATE,
    regs::SEEN,
];

/// The inputs the bridge writes, in recipe order: the counter, the command, the target.
pub const INPUTS: [&str; 8] = [
    regs::SEQ,
    regs::COMMAND,
    regs::TARGET[0],
    regs::TARGET[1],
    regs::TARGET[2],
    regs::TARGET[3],
    regs::TARGET[4],
    regs::TARGET[5],
];

/// One of the controller's ports on `robot.host`.
pub fn address(cfg: &RobotConfig, port: u16) -> Result<SocketAddr, DriverError> {
    (cfg.host.as_str(), port)
        .to_socket_addrs()
        .map_err(|e| DriverError(format!("robot.host {:?}: {e}", cfg.host)))?
        .next()
        .ok_or_else(|| DriverError(format!("robot.host {:?} has no address", cfg.host)))
}

/// The control program's parameters from `[robot]`.
pub fn servo_params(cfg: &RobotConfig) -> ServoParams {
    ServoParams {
        lookahead_time_s: cfg.servo_lookahead_s,
        gain: cfg.servo_gain,
        watchdog_cycles: cfg.watchdog_cycles,
        stop_deceleration_m_s2: cfg.stop_deceleration_m_s2,
        cycle_time_s: 1.0 / cfg.rtde_frequency_hz,
    }
}

fn rtde(what: &str) -> impl Fn(softjig_ur::rtde::RtdeError) -> DriverError + '_ {
    move |e| DriverError(format!("RTDE {what}: {e}"))
}

/// A UR controller over RTDE.
#[derive(Debug)]
pub struct UrDriver {
    client: Client,
    outputs: Recipe,
    inputs: Recipe,
    values: [Value; OUTPUTS.len()],
    written: [Value; INPUTS.len()],
    seq: i32,
    /// The program has been seen servoing: from then on it stopping is a stop.
    armed: bool,
}

impl UrDriver {
    /// Connects to RTDE, checks the controller's family against `robot.controller`, sets up
    /// the recipes at `robot.rtde_frequency_hz` and starts the stream. Reads after that time
    /// out after `robot.stale_periods` periods.
    pub fn connect(cfg: &RobotConfig) -> Result<Self, DriverError> {
        let addr = address(cfg, cfg.rtde_port)?;
        let timeout = Duration::from_millis(cfg.connect_timeout_ms);
        let mut client = Client::connect(addr, timeout).map_err(rtde("connect"))?;
        check_family(cfg.controller, client.version)?;
        let outputs = client
            .setup_outputs(cfg.rtde_frequency_hz, &OUTPUTS)
            .map_err(rtde("output recipe"))?;
        let inputs = client.setup_inputs(&INPUTS).map_err(rtde("input recipe"))?;
        client.start().map_err(rtde("start"))?;
        client
            .set_read_timeout(Duration::from_secs_f64(
                f64::from(cfg.stale_periods) / cfg.rtde_frequency_hz,
            ))
            .map_err(rtde("socket"))?;
        let zeros = |names: &[(String, softjig_ur::rtde::VarType)], i: usize| names[i].1.zero();
        Ok(Self {
            values: std::array::from_fn(|i| zeros(&outputs.variables, i)),
            written: std::array::from_fn(|i| zeros(&inputs.variables, i)),
            client,
            outputs,
            inputs,
            seq: 0,
            armed: false,
        })
    }

    /// The controller's version.
    pub fn version(&self) -> ControllerVersion {
        self.client.version
    }

    /// Sends softjig's control program to the script interface (`robot.script_port`): the
    /// controller runs it at once, replacing any program running.
    pub fn send_program(cfg: &RobotConfig) -> Result<(), DriverError> {
        use std::io::Write;
        let params = servo_params(cfg);
        params
            .check()
            .map_err(|e| DriverError(format!("control program: {e}")))?;
        let addr = address(cfg, cfg.script_port)?;
        let timeout = Duration::from_millis(cfg.connect_timeout_ms);
        let io = |e: std::io::Error| DriverError(format!("script interface {addr}: {e}"));
        let mut s = std::net::TcpStream::connect_timeout(&addr, timeout).map_err(io)?;
        s.set_write_timeout(Some(timeout)).map_err(io)?;
        s.write_all(params.render().as_bytes()).map_err(io)?;
        s.shutdown(std::net::Shutdown::Write).map_err(io)
    }

    fn write(&mut self, command: i32, pose: &[f64; 6]) -> Result<(), DriverError> {
        self.seq = self.seq.wrapping_add(1);
        self.written[0] = Value::Int32(self.seq);
        self.written[1] = Value::Int32(command);
        for (slot, v) in self.written[2..].iter_mut().zip(pose) {
            *slot = Value::Double(*v);
        }
        self.client
            .send(&self.inputs, &self.written)
            .map_err(rtde("input package"))
    }
}

fn check_family(want: Controller, v: ControllerVersion) -> Result<(), DriverError> {
    let ok = match want {
        Controller::ESeries => v.major >= 5,
        Controller::Cb3 => v.major == 3,
    };
    if ok {
        Ok(())
    } else {
        Err(DriverError(format!(
            "robot.controller is {want:?} but the controller is version {}.{}.{}.{}",
            v.major, v.minor, v.bugfix, v.build
        )))
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn v6(v: &Value) -> [f64; 6] {
    match *v {
        Value::Vector6d(a) => a,
        _ => [f64::NAN; 6],
    }
}

impl RobotDriver for UrDriver {
    fn next_sample(&mut self) -> Result<ArmSample, DriverError> {
        self.client
            .receive_into(&self.outputs, &mut self.values)
            .map_err(rtde("data package"))?;
        let v = &self.values;
        let s = ArmSample {
            controller_time_s: f(&v[0]),
            tcp_pose: v6(&v[1]),
            tcp_speed: v6(&v[2]),
            q: v6(&v[3]),
            robot_mode: f(&v[4]) as i32,
            safety_mode: f(&v[5]) as i32,
            safety_bits: f(&v[6]) as u32,
            runtime_state: f(&v[7]) as u32,
            robot_bits: f(&v[8]) as u32,
            program_state: f(&v[9]) as i32,
        };
        self.armed |= safety::program_running(&s);
        Ok(s)
    }

    fn send_target(&mut self, tcp_pose: &[f64; 6]) -> Result<(), DriverError> {
        self.write(COMMAND_SERVO, tcp_pose)
    }

    fn stop(&mut self) -> Result<(), DriverError> {
        let hold = match self.written[2..] {
            [
                Value::Double(a),
                Value::Double(b),
                Value::Double(c),
                Value::Double(d),
                Value::Double(e),
                Value::Double(g),
            ] => [a, b, c, d, e, g],
            _ => [0.0; 6],
        };
        self.write(COMMAND_STOP, &hold)
    }

    fn stop_cause(&self, sample: &ArmSample) -> Option<StopCause> {
        safety::classify(sample, self.armed)
    }
}

/// The program's state register's meaning, for messages.
pub fn program_state(s: &ArmSample) -> program::ProgramState {
    program::ProgramState::from_code(s.program_state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_controller_family_is_checked_against_the_config() {
        let v = |major| ControllerVersion {
            major,
            minor: 15,
            bugfix: 0,
            build: 0,
        };
        assert!(check_family(Controller::ESeries, v(5)).is_ok());
        assert!(check_family(Controller::Cb3, v(3)).is_ok());
        let e = check_family(Controller::Cb3, v(5)).unwrap_err();
        assert!(e.0.contains("Cb3") && e.0.contains("5.15"), "{e}");
    }
}
