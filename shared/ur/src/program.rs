//! softjig's control program on the UR controller (`program/softjig_servo.script`) and the RTDE
//! registers it shares with the robot bridge: the contract between the bridge, which writes the
//! target and a sequence counter, and the program, which servos to the target and stops the
//! arm itself (`stopl`) when the counter stops advancing for `watchdog_cycles` of its cycles.
//!
//! The twin runs the same contract: its script interface accepts only this program (recognised
//! by [`HEADER`]) and reads its parameters back with [`ServoParams::parse`].

/// The program's first line; the twin's script interface refuses a program without it.
pub const HEADER: &str = "# softjig-servo v1";

/// The program's text, with `{{...}}` fields for [`ServoParams::render`].
pub const TEMPLATE: &str = include_str!("../program/softjig_servo.script");

/// The RTDE registers of the contract.
pub mod regs {
    /// The bridge's sequence counter (input, INT32).
    pub const SEQ: &str = "input_int_register_24";
    /// The bridge's command (input, INT32): [`super::COMMAND_SERVO`] or [`super::COMMAND_STOP`].
    pub const COMMAND: &str = "input_int_register_25";
    /// The target TCP pose, base frame: x, y, z (m), rx, ry, rz (rad) (inputs, DOUBLE).
    pub const TARGET: [&str; 6] = [
        "input_double_register_24",
        "input_double_register_25",
        "input_double_register_26",
        "input_double_register_27",
        "input_double_register_28",
        "input_double_register_29",
    ];
    /// The program's state (output, INT32): a [`super::ProgramState`].
    pub const STATE: &str = "output_int_register_24";
    /// The last sequence number the program saw (output, INT32).
    pub const SEEN: &str = "output_int_register_25";
    /// The register numbers, for the twin (int 24 and 25, double 24 to 29).
    pub const FIRST: usize = 24;
}

/// Command register: servo to the target.
pub const COMMAND_SERVO: i32 = 1;
/// Command register: stop (`stopl`) and end the program.
pub const COMMAND_STOP: i32 = 2;

/// What the program's state register says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgramState {
    /// 0: the program is not running (never started, or another program ran since).
    NotRunning,
    /// 1: servoing to the target.
    Servoing,
    /// 2: stopped by its watchdog (the counter did not advance).
    WatchdogStopped,
    /// 3: stopped on the bridge's command.
    Stopped,
    /// Any other value.
    Unknown(i32),
}

impl ProgramState {
    /// The register's value.
    pub fn code(self) -> i32 {
        match self {
            Self::NotRunning => 0,
            Self::Servoing => 1,
            Self::WatchdogStopped => 2,
            Self::Stopped => 3,
            Self::Unknown(c) => c,
        }
    }

    /// From the register's value.
    pub fn from_code(code: i32) -> Self {
        match code {
            0 => Self::NotRunning,
            1 => Self::Servoing,
            2 => Self::WatchdogStopped,
            3 => Self::Stopped,
            c => Self::Unknown(c),
        }
    }
}

/// The program's parameters (the `global` lines of its header).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// `servoj`'s lookahead time, s (UR: 0.03 to 0.2).
    pub lookahead_time_s: f64,
    /// `servoj`'s proportional gain (UR: 100 to 2000).
    pub gain: f64,
    /// Cycles without a new sequence number before the program stops the arm.
    pub watchdog_cycles: u32,
    /// `stopl`'s deceleration, m/s².
    pub stop_deceleration_m_s2: f64,
    /// One `servoj` step: the controller's cycle, s (0.002 e-Series, 0.008 CB3).
    pub cycle_time_s: f64,
}

/// As a log line says it: the `servoj` parameters with their units.
impl std::fmt::Display for ServoParams {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "servoj every {} s, lookahead {} s, gain {}; stop after {} silent cycles at {} m/s²",
            self.cycle_time_s,
            self.lookahead_time_s,
            self.gain,
            self.watchdog_cycles,
            self.stop_deceleration_m_s2
        )
    }
}

/// A program the twin's script interface refuses, or parameters out of range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProgramError {
    /// Not softjig's program (or another version of it).
    #[error("not softjig's control program: the first line is {0:?}, not {HEADER:?}")]
    Header(String),
    /// A parameter missing or not a number.
    #[error("the control program's `global {name} = ...` is {problem}")]
    Parameter {
        /// Its name.
        name: &'static str,
        /// What is wrong.
        problem: String,
    },
}

const NAMES: [&str; 5] = [
    "lookahead_time",
    "gain",
    "watchdog_cycles",
    "stop_deceleration",
    "cycle_time",
];

impl ServoParams {
    /// Checks the ranges UR documents for `servoj` and what the watchdog needs.
    pub fn check(&self) -> Result<(), ProgramError> {
        let bad =
            |name: &'static str, problem: String| Err(ProgramError::Parameter { name, problem });
        if !(0.03..=0.2).contains(&self.lookahead_time_s) {
            return bad(
                "lookahead_time",
                format!("{} s, outside 0.03 to 0.2", self.lookahead_time_s),
            );
        }
        if !(100.0..=2000.0).contains(&self.gain) {
            return bad("gain", format!("{}, outside 100 to 2000", self.gain));
        }
        if self.watchdog_cycles == 0 {
            return bad("watchdog_cycles", "0: at least one cycle".into());
        }
        if !(self.stop_deceleration_m_s2.is_finite() && self.stop_deceleration_m_s2 > 0.0) {
            return bad(
                "stop_deceleration",
                format!("{} m/s², not positive", self.stop_deceleration_m_s2),
            );
        }
        if !(self.cycle_time_s > 0.0 && self.cycle_time_s <= 0.008) {
            return bad(
                "cycle_time",
                format!("{} s, outside (0, 0.008]", self.cycle_time_s),
            );
        }
        Ok(())
    }

    /// The program's text with these parameters.
    pub fn render(&self) -> String {
        TEMPLATE
            .replace("{{lookahead_time}}", &self.lookahead_time_s.to_string())
            .replace("{{gain}}", &self.gain.to_string())
            .replace("{{watchdog_cycles}}", &self.watchdog_cycles.to_string())
            .replace(
                "{{stop_deceleration}}",
                &self.stop_deceleration_m_s2.to_string(),
            )
            .replace("{{cycle_time}}", &self.cycle_time_s.to_string())
    }

    /// Reads the parameters back from a program's text: what the twin's controller runs.
    pub fn parse(program: &str) -> Result<Self, ProgramError> {
        let first = program.lines().next().unwrap_or("").trim_end();
        if first != HEADER {
            return Err(ProgramError::Header(first.chars().take(80).collect()));
        }
        let mut values = [None; 5];
        for line in program.lines() {
            let Some(rest) = line.trim().strip_prefix("global ") else {
                continue;
            };
            let Some((name, value)) = rest.split_once('=') else {
                continue;
            };
            if let Some(i) = NAMES.iter().position(|n| *n == name.trim()) {
                let v: f64 = value.trim().parse().map_err(|_| ProgramError::Parameter {
                    name: NAMES[i],
                    problem: format!("{:?}, not a number", value.trim()),
                })?;
                values[i] = Some(v);
            }
        }
        let get = |i: usize| {
            values[i].ok_or(ProgramError::Parameter {
                name: NAMES[i],
                problem: "missing".into(),
            })
        };
        let cycles = get(2)?;
        if cycles.fract() != 0.0 || !(0.0..=f64::from(u32::MAX)).contains(&cycles) {
            return Err(ProgramError::Parameter {
                name: "watchdog_cycles",
                problem: format!("{cycles}, not a whole number of cycles"),
            });
        }
        let p = Self {
            lookahead_time_s: get(0)?,
            gain: get(1)?,
            watchdog_cycles: cycles as u32,
            stop_deceleration_m_s2: get(3)?,
            cycle_time_s: get(4)?,
        };
        p.check()?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ServoParams {
        ServoParams {
            lookahead_time_s: 0.05,
            gain: 500.0,
            watchdog_cycles: 10,
            stop_deceleration_m_s2: 2.5,
            cycle_time_s: 0.002,
        }
    }

    #[test]
    fn the_rendered_program_parses_back_to_its_parameters() {
        let text = params().render();
        assert!(text.starts_with(HEADER));
        assert!(!text.contains("{{"), "a field left unfilled");
        assert_eq!(ServoParams::parse(&text), Ok(params()));
        // Every register of the contract appears in the program by number.
        for n in ["24", "25", "26", "27", "28", "29"] {
            assert!(text.contains(&format!("read_input_float_register({n})")));
        }
    }

    #[test]
    fn other_programs_and_bad_parameters_are_refused_by_name() {
        assert!(matches!(
            ServoParams::parse("def prog():\n  movej(p)\nend\n"),
            Err(ProgramError::Header(_))
        ));
        let text = params().render();
        let missing = text.replace("global gain = 500", "");
        assert!(matches!(
            ServoParams::parse(&missing),
            Err(ProgramError::Parameter { name: "gain", .. })
        ));
        let words = text.replace("global gain = 500", "global gain = fast");
        assert!(matches!(
            ServoParams::parse(&words),
            Err(ProgramError::Parameter { name: "gain", .. })
        ));
        let slow = ServoParams {
            lookahead_time_s: 0.5,
            ..params()
        };
        assert!(matches!(
            ServoParams::parse(&slow.render()),
            Err(ProgramError::Parameter {
                name: "lookahead_time",
                ..
            })
        ));
        let half = text.replace(
            "global watchdog_cycles = 10",
            "global watchdog_cycles = 2.5",
        );
        assert!(ServoParams::parse(&half).is_err());
    }
}
