//! The Robotiq URCap's gripper socket (TCP port 63352 on the UR controller): one ASCII line
//! per request, `\n`-terminated.
//!
//! * `SET <VAR> <value> [<VAR> <value> ...]` → `ack`
//! * `GET <VAR>` → `<VAR> <value>`
//!
//! The variables of a 2F-85/140: `ACT` (activate, 0/1), `GTO` (go to the requested position,
//! 0/1), `POS` (position request 0 open … 255 closed; read: the actual position), `SPE` and
//! `FOR` (speed and force, 0–255), `OBJ` (object detection: 0 moving, 1 stopped on an object
//! while opening, 2 stopped on an object while closing, 3 at the requested position, no
//! object), `STA` (0 reset, 1 activating, 3 active), `FLT` (fault code, two digits), `PRE`
//! (the position request echo).

use std::fmt;

/// A gripper variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Var {
    /// Activation request.
    Act,
    /// Go to the requested position.
    Gto,
    /// Position: requested (SET) or actual (GET), 0 open … 255 closed.
    Pos,
    /// Speed, 0–255.
    Spe,
    /// Force, 0–255.
    For,
    /// Object detection status.
    Obj,
    /// Activation status.
    Sta,
    /// Fault.
    Flt,
    /// The position request echo.
    Pre,
}

impl Var {
    /// Every variable.
    pub const ALL: [Var; 9] = [
        Var::Act,
        Var::Gto,
        Var::Pos,
        Var::Spe,
        Var::For,
        Var::Obj,
        Var::Sta,
        Var::Flt,
        Var::Pre,
    ];

    /// Its name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            Var::Act => "ACT",
            Var::Gto => "GTO",
            Var::Pos => "POS",
            Var::Spe => "SPE",
            Var::For => "FOR",
            Var::Obj => "OBJ",
            Var::Sta => "STA",
            Var::Flt => "FLT",
            Var::Pre => "PRE",
        }
    }

    /// From its name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }

    /// Whether a client may SET it.
    pub fn settable(self) -> bool {
        matches!(self, Var::Act | Var::Gto | Var::Pos | Var::Spe | Var::For)
    }
}

/// A malformed gripper line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GripperError {
    /// Not `SET …` / `GET …` (server side) or not `<VAR> <value>` / `ack` (client side).
    #[error("gripper line {line:?}: {why}")]
    Malformed {
        /// The line.
        line: String,
        /// What is wrong.
        why: String,
    },
    /// The gripper refused (`?`, a reply for another variable, a value out of range).
    #[error("gripper: {0}")]
    Refused(String),
    /// The connection failed.
    #[error("gripper socket: {0}")]
    Io(String),
}

/// A request line, as the gripper (or the twin) reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// `SET` of these variables, in order.
    Set(Vec<(Var, u8)>),
    /// `GET` of one.
    Get(Var),
}

impl fmt::Display for Request {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Request::Set(vars) => {
                write!(f, "SET")?;
                for (v, x) in vars {
                    write!(f, " {} {x}", v.name())?;
                }
                Ok(())
            }
            Request::Get(v) => write!(f, "GET {}", v.name()),
        }
    }
}

impl Request {
    /// The line on the wire, with its `\n`.
    pub fn line(&self) -> String {
        format!("{self}\n")
    }

    /// Parses a request line (without or with its line end).
    pub fn parse(line: &str) -> Result<Self, GripperError> {
        let bad = |why: &str| GripperError::Malformed {
            line: line.trim_end().to_string(),
            why: why.to_string(),
        };
        let mut words = line.split_whitespace();
        match words.next() {
            Some("GET") => {
                let v = words.next().and_then(Var::from_name).ok_or_else(|| {
                    bad("GET needs a variable (ACT, GTO, POS, SPE, FOR, OBJ, STA, FLT, PRE)")
                })?;
                if words.next().is_some() {
                    return Err(bad("GET takes one variable"));
                }
                Ok(Request::Get(v))
            }
            Some("SET") => {
                let mut vars = Vec::new();
                while let Some(name) = words.next() {
                    let v = Var::from_name(name)
                        .filter(|v| v.settable())
                        .ok_or_else(|| bad("SET takes ACT, GTO, POS, SPE or FOR"))?;
                    let x: u8 = words
                        .next()
                        .and_then(|w| w.parse().ok())
                        .ok_or_else(|| bad("each SET variable needs a value 0-255"))?;
                    vars.push((v, x));
                }
                if vars.is_empty() {
                    return Err(bad("SET needs at least one variable"));
                }
                Ok(Request::Set(vars))
            }
            _ => Err(bad("expected SET or GET")),
        }
    }
}

/// Parses the reply to `GET var`: `<VAR> <value>`.
pub fn parse_get_reply(var: Var, line: &str) -> Result<u8, GripperError> {
    let mut words = line.split_whitespace();
    let bad = |why: &str| GripperError::Malformed {
        line: line.trim_end().to_string(),
        why: why.to_string(),
    };
    match (words.next(), words.next(), words.next()) {
        (Some(name), Some(value), None) if name == var.name() => {
            value.parse().map_err(|_| bad("the value is not 0-255"))
        }
        (Some("?"), ..) => Err(GripperError::Refused(format!(
            "GET {}: the gripper answered ?",
            var.name()
        ))),
        _ => Err(bad(&format!("expected `{} <value>`", var.name()))),
    }
}

/// Parses the reply to a `SET`: `ack`.
pub fn parse_set_reply(line: &str) -> Result<(), GripperError> {
    match line.trim() {
        "ack" => Ok(()),
        other => Err(GripperError::Refused(format!(
            "SET answered {other:?}, not ack"
        ))),
    }
}

/// The gripper's state as `GET` reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// `STA`: 3 once active.
    pub activation: u8,
    /// `POS`: 0 open … 255 closed.
    pub position: u8,
    /// `OBJ`.
    pub object: u8,
    /// `FLT`: 0 without fault.
    pub fault: u8,
}

impl Status {
    /// The fingers stopped on an object (closing or opening).
    pub fn holds_object(&self) -> bool {
        matches!(self.object, 1 | 2)
    }

    /// The fingers reached the requested position without meeting anything.
    pub fn at_position_empty(&self) -> bool {
        self.object == 3
    }
}

/// A blocking client of the gripper socket.
#[derive(Debug)]
pub struct Client {
    stream: std::io::BufReader<std::net::TcpStream>,
}

impl Client {
    /// Connects within `timeout` (which also bounds every reply).
    pub fn connect(
        addr: std::net::SocketAddr,
        timeout: std::time::Duration,
    ) -> Result<Self, GripperError> {
        let io = |e: std::io::Error| GripperError::Io(e.to_string());
        let s = std::net::TcpStream::connect_timeout(&addr, timeout).map_err(io)?;
        s.set_read_timeout(Some(timeout)).map_err(io)?;
        s.set_nodelay(true).map_err(io)?;
        Ok(Self {
            stream: std::io::BufReader::new(s),
        })
    }

    fn ask(&mut self, r: &Request) -> Result<String, GripperError> {
        use std::io::{BufRead, Write};
        let io = |e: std::io::Error| GripperError::Io(e.to_string());
        self.stream
            .get_mut()
            .write_all(r.line().as_bytes())
            .map_err(io)?;
        let mut line = String::new();
        if self.stream.read_line(&mut line).map_err(io)? == 0 {
            return Err(GripperError::Io("the gripper closed the connection".into()));
        }
        Ok(line)
    }

    /// `SET` these variables.
    pub fn set(&mut self, vars: &[(Var, u8)]) -> Result<(), GripperError> {
        let line = self.ask(&Request::Set(vars.to_vec()))?;
        parse_set_reply(&line)
    }

    /// `GET` one variable.
    pub fn get(&mut self, var: Var) -> Result<u8, GripperError> {
        let line = self.ask(&Request::Get(var))?;
        parse_get_reply(var, &line)
    }

    /// Reads activation, position, object detection and fault.
    pub fn status(&mut self) -> Result<Status, GripperError> {
        Ok(Status {
            activation: self.get(Var::Sta)?,
            position: self.get(Var::Pos)?,
            object: self.get(Var::Obj)?,
            fault: self.get(Var::Flt)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_and_bad_lines_are_named() {
        let set = Request::Set(vec![(Var::Pos, 255), (Var::Spe, 128), (Var::For, 50)]);
        assert_eq!(set.line(), "SET POS 255 SPE 128 FOR 50\n");
        assert_eq!(Request::parse(&set.line()), Ok(set));
        assert_eq!(Request::parse("GET OBJ\n"), Ok(Request::Get(Var::Obj)));
        for bad in [
            "",
            "SET",
            "SET POS",
            "SET POS 256",
            "SET OBJ 1",
            "GET",
            "GET XYZ",
            "MOVE 1",
        ] {
            assert!(Request::parse(bad).is_err(), "{bad:?}");
        }
        assert_eq!(parse_get_reply(Var::Pos, "POS 227\n"), Ok(227));
        assert_eq!(parse_get_reply(Var::Flt, "FLT 00"), Ok(0));
        assert!(parse_get_reply(Var::Pos, "OBJ 3\n").is_err());
        assert!(matches!(
            parse_get_reply(Var::Pos, "?\n"),
            Err(GripperError::Refused(_))
        ));
        assert_eq!(parse_set_reply("ack\n"), Ok(()));
        assert!(parse_set_reply("?").is_err());
        let s = Status {
            activation: 3,
            position: 200,
            object: 2,
            fault: 0,
        };
        assert!(s.holds_object() && !s.at_position_empty());
    }
}
