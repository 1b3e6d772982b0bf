//! The UR dashboard server (TCP port 29999): one text line per command, one per reply, after a
//! greeting line. softjig uses it for the operator's actions, which are never automatic after a
//! safety stop, and for the commissioning check.

use std::io::{BufRead, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// The greeting the server sends on connect.
pub const GREETING: &str = "Connected: Universal Robots Dashboard Server";

/// A dashboard command softjig sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// `power on`: power the arm (brakes stay engaged).
    PowerOn,
    /// `power off`.
    PowerOff,
    /// `brake release`.
    BrakeRelease,
    /// `unlock protective stop` (the controller refuses for 5 s after the stop).
    UnlockProtectiveStop,
    /// `close popup`.
    ClosePopup,
    /// `close safety popup`.
    CloseSafetyPopup,
    /// `robotmode`: `Robotmode: <MODE>`.
    RobotMode,
    /// `safetystatus`: `Safetystatus: <STATUS>`.
    SafetyStatus,
    /// `PolyscopeVersion`: `URSoftware <version> (<date>)`.
    PolyscopeVersion,
    /// `get serial number`.
    SerialNumber,
    /// `is in remote control`: `true` or `false`.
    IsInRemoteControl,
    /// `programState`: `<STATE> <program>`.
    ProgramState,
}

impl Command {
    /// Every command.
    pub const ALL: [Command; 12] = [
        Command::PowerOn,
        Command::PowerOff,
        Command::BrakeRelease,
        Command::UnlockProtectiveStop,
        Command::ClosePopup,
        Command::CloseSafetyPopup,
        Command::RobotMode,
        Command::SafetyStatus,
        Command::PolyscopeVersion,
        Command::SerialNumber,
        Command::IsInRemoteControl,
        Command::ProgramState,
    ];

    /// The line, without its `\n`.
    pub fn text(self) -> &'static str {
        match self {
            Command::PowerOn => "power on",
            Command::PowerOff => "power off",
            Command::BrakeRelease => "brake release",
            Command::UnlockProtectiveStop => "unlock protective stop",
            Command::ClosePopup => "close popup",
            Command::CloseSafetyPopup => "close safety popup",
            Command::RobotMode => "robotmode",
            Command::SafetyStatus => "safetystatus",
            Command::PolyscopeVersion => "PolyscopeVersion",
            Command::SerialNumber => "get serial number",
            Command::IsInRemoteControl => "is in remote control",
            Command::ProgramState => "programState",
        }
    }

    /// From a received line (surrounding white space ignored).
    pub fn parse(line: &str) -> Option<Self> {
        let line = line.trim();
        Self::ALL.into_iter().find(|c| c.text() == line)
    }
}

/// A dashboard failure.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DashboardError {
    /// The connection failed or closed.
    #[error("dashboard server: {0}")]
    Io(String),
    /// The server is not a UR dashboard server (its greeting).
    #[error("not a UR dashboard server: it greeted {0:?}")]
    NotDashboard(String),
    /// A reply of another form than the command's.
    #[error("dashboard reply to {command:?}: {reply:?}")]
    Unexpected {
        /// The command.
        command: &'static str,
        /// The reply.
        reply: String,
    },
}

/// A blocking dashboard client.
#[derive(Debug)]
pub struct Client {
    stream: std::io::BufReader<TcpStream>,
}

impl Client {
    /// Connects within `timeout` (which bounds every reply too) and checks the greeting.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, DashboardError> {
        let io = |e: std::io::Error| DashboardError::Io(e.to_string());
        let s = TcpStream::connect_timeout(&addr, timeout).map_err(io)?;
        s.set_read_timeout(Some(timeout)).map_err(io)?;
        let mut c = Self {
            stream: std::io::BufReader::new(s),
        };
        let hello = c.line()?;
        if !hello.starts_with(GREETING) {
            return Err(DashboardError::NotDashboard(hello));
        }
        Ok(c)
    }

    fn line(&mut self) -> Result<String, DashboardError> {
        let mut line = String::new();
        match self.stream.read_line(&mut line) {
            Ok(0) => Err(DashboardError::Io(
                "the server closed the connection".into(),
            )),
            Ok(_) => Ok(line.trim_end().to_string()),
            Err(e) => Err(DashboardError::Io(e.to_string())),
        }
    }

    /// Sends `command` and returns the reply line.
    pub fn send(&mut self, command: Command) -> Result<String, DashboardError> {
        self.stream
            .get_mut()
            .write_all(format!("{}\n", command.text()).as_bytes())
            .map_err(|e| DashboardError::Io(e.to_string()))?;
        self.line()
    }

    /// `robotmode` → the mode's name (`RUNNING`, `IDLE`, `POWER_OFF`, ...).
    pub fn robot_mode(&mut self) -> Result<String, DashboardError> {
        let r = self.send(Command::RobotMode)?;
        value_after(&r, "Robotmode: ", Command::RobotMode)
    }

    /// `safetystatus` → the status's name (`NORMAL`, `PROTECTIVE_STOP`, ...).
    pub fn safety_status(&mut self) -> Result<String, DashboardError> {
        let r = self.send(Command::SafetyStatus)?;
        value_after(&r, "Safetystatus: ", Command::SafetyStatus)
    }
}

fn value_after(reply: &str, prefix: &str, c: Command) -> Result<String, DashboardError> {
    reply
        .strip_prefix(prefix)
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .ok_or_else(|| DashboardError::Unexpected {
            command: c.text(),
            reply: reply.to_string(),
        })
}

/// `robot_mode` (RTDE's integer) as the dashboard names it.
pub fn robot_mode_name(mode: i32) -> &'static str {
    match mode {
        -1 => "NO_CONTROLLER",
        0 => "DISCONNECTED",
        1 => "CONFIRM_SAFETY",
        2 => "BOOTING",
        3 => "POWER_OFF",
        4 => "POWER_ON",
        5 => "IDLE",
        6 => "BACKDRIVE",
        7 => "RUNNING",
        8 => "UPDATING_FIRMWARE",
        _ => "UNKNOWN",
    }
}

/// `safety_mode` (RTDE's integer) as the dashboard names it.
pub fn safety_mode_name(mode: i32) -> &'static str {
    match mode {
        1 => "NORMAL",
        2 => "REDUCED",
        3 => "PROTECTIVE_STOP",
        4 => "RECOVERY",
        5 => "SAFEGUARD_STOP",
        6 => "SYSTEM_EMERGENCY_STOP",
        7 => "ROBOT_EMERGENCY_STOP",
        8 => "VIOLATION",
        9 => "FAULT",
        10 => "VALIDATE_JOINT_ID",
        11 => "UNDEFINED_SAFETY_MODE",
        12 => "AUTOMATIC_MODE_SAFEGUARD_STOP",
        13 => "SYSTEM_THREE_POSITION_ENABLING_STOP",
        _ => "UNKNOWN",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_back_and_replies_are_read() {
        for c in Command::ALL {
            assert_eq!(Command::parse(&format!("{}\n", c.text())), Some(c));
        }
        assert_eq!(Command::parse("make coffee"), None);
        assert_eq!(
            value_after("Robotmode: RUNNING", "Robotmode: ", Command::RobotMode),
            Ok("RUNNING".into())
        );
        assert!(
            value_after(
                "could not understand: 'robotmod'",
                "Robotmode: ",
                Command::RobotMode
            )
            .is_err()
        );
        assert_eq!(robot_mode_name(7), "RUNNING");
        assert_eq!(safety_mode_name(3), "PROTECTIVE_STOP");
    }
}
