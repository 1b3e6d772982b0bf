//! The messages of protocol v2, as types: what a client asks ([`Request`]) and what the
//! controller answers or streams ([`Reply`]). `decode` checks every field and the packet's end;
//! `to_packet` is its inverse.

use crate::rtde::packet::{Packet, kind};
use crate::rtde::{Reader, RtdeError};

/// The severity of a text message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// An exception.
    Exception,
    /// An error.
    Error,
    /// A warning.
    Warning,
    /// Information.
    Info,
}

impl Level {
    fn code(self) -> u8 {
        match self {
            Level::Exception => 0,
            Level::Error => 1,
            Level::Warning => 2,
            Level::Info => 3,
        }
    }

    fn from_code(c: u8) -> Self {
        match c {
            0 => Level::Exception,
            1 => Level::Error,
            2 => Level::Warning,
            _ => Level::Info,
        }
    }
}

/// A text message (`M`, protocol v2): the text, who sent it, how severe.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Text {
    /// The message.
    pub message: String,
    /// Its source.
    pub source: String,
    /// Its severity.
    pub level: Level,
}

/// A client's packet.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// `V`: speak this protocol version.
    ProtocolVersion(u16),
    /// `v`: what controller version is this.
    UrcontrolVersion,
    /// `O`: stream these outputs at this frequency (Hz; 500 on e-Series, 125 on CB3).
    SetupOutputs {
        /// Hz.
        frequency: f64,
        /// Variable names.
        variables: Vec<String>,
    },
    /// `I`: these inputs will be written.
    SetupInputs {
        /// Variable names.
        variables: Vec<String>,
    },
    /// `S`: start streaming.
    Start,
    /// `P`: pause.
    Pause,
    /// `U`: an input data package for an input recipe.
    Data {
        /// The input recipe.
        recipe: u8,
        /// The values, in the recipe's order (see [`crate::rtde::Recipe::decode`]).
        values: Vec<u8>,
    },
    /// `M`: a text message.
    Text(Text),
}

/// A controller's packet.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `V`: the protocol version was accepted or not.
    ProtocolVersion {
        /// Accepted.
        accepted: bool,
    },
    /// `v`: the controller's version.
    UrcontrolVersion {
        /// 3 for CB3, 5 for e-Series.
        major: u32,
        /// Minor.
        minor: u32,
        /// Bugfix.
        bugfix: u32,
        /// Build.
        build: u32,
    },
    /// `O`: the output recipe's id and each variable's type name (`NOT_FOUND` where the
    /// controller has no such variable; the id is then 0).
    OutputSetup {
        /// Recipe id.
        recipe: u8,
        /// One per requested variable.
        types: Vec<String>,
    },
    /// `I`: the input recipe's id and each variable's type name (`NOT_FOUND`, or `IN_USE`
    /// where another client writes it).
    InputSetup {
        /// Recipe id.
        recipe: u8,
        /// One per requested variable.
        types: Vec<String>,
    },
    /// `S`: streaming started or not.
    Started {
        /// Accepted.
        accepted: bool,
    },
    /// `P`: paused or not.
    Paused {
        /// Accepted.
        accepted: bool,
    },
    /// `U`: an output data package.
    Data {
        /// The output recipe.
        recipe: u8,
        /// The values, in the recipe's order.
        values: Vec<u8>,
    },
    /// `M`: a text message.
    Text(Text),
}

fn names(text: &str) -> Vec<String> {
    text.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect()
}

fn unexpected(code: u8) -> RtdeError {
    RtdeError::UnexpectedType {
        kind: char::from(code),
        code,
    }
}

fn decode_text(r: &mut Reader<'_>) -> Result<Text, RtdeError> {
    let message = r.short_text("text message")?.to_string();
    let source = r.short_text("text source")?.to_string();
    let level = Level::from_code(r.u8("text level")?);
    r.end("text message")?;
    Ok(Text {
        message,
        source,
        level,
    })
}

fn encode_text(t: &Text) -> Vec<u8> {
    let mut out = Vec::new();
    for s in [&t.message, &t.source] {
        // Longer texts are cut at 255 bytes, on a character boundary.
        let mut end = s.len().min(255);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        out.push(end as u8);
        out.extend_from_slice(&s.as_bytes()[..end]);
    }
    out.push(t.level.code());
    out
}

impl Request {
    /// Decodes a client's packet.
    pub fn decode(p: &Packet) -> Result<Self, RtdeError> {
        let mut r = Reader::new(&p.payload);
        let req = match p.kind {
            kind::REQUEST_PROTOCOL_VERSION => {
                let v = r.u16("protocol version")?;
                r.end("protocol version request")?;
                Request::ProtocolVersion(v)
            }
            kind::GET_URCONTROL_VERSION => {
                r.end("controller version request")?;
                Request::UrcontrolVersion
            }
            kind::SETUP_OUTPUTS => {
                let frequency = r.f64("output frequency")?;
                Request::SetupOutputs {
                    frequency,
                    variables: names(r.rest_text()?),
                }
            }
            kind::SETUP_INPUTS => Request::SetupInputs {
                variables: names(r.rest_text()?),
            },
            kind::START => {
                r.end("start request")?;
                Request::Start
            }
            kind::PAUSE => {
                r.end("pause request")?;
                Request::Pause
            }
            kind::DATA_PACKAGE => Request::Data {
                recipe: r.u8("recipe id")?,
                values: r.take("values", r.left())?.to_vec(),
            },
            kind::TEXT_MESSAGE => Request::Text(decode_text(&mut r)?),
            other => return Err(unexpected(other)),
        };
        Ok(req)
    }

    /// The packet.
    pub fn to_packet(&self) -> Result<Packet, RtdeError> {
        let (k, payload) = match self {
            Request::ProtocolVersion(v) => {
                (kind::REQUEST_PROTOCOL_VERSION, v.to_be_bytes().to_vec())
            }
            Request::UrcontrolVersion => (kind::GET_URCONTROL_VERSION, Vec::new()),
            Request::SetupOutputs {
                frequency,
                variables,
            } => {
                let mut p = frequency.to_be_bytes().to_vec();
                p.extend_from_slice(variables.join(",").as_bytes());
                (kind::SETUP_OUTPUTS, p)
            }
            Request::SetupInputs { variables } => {
                (kind::SETUP_INPUTS, variables.join(",").into_bytes())
            }
            Request::Start => (kind::START, Vec::new()),
            Request::Pause => (kind::PAUSE, Vec::new()),
            Request::Data { recipe, values } => {
                let mut p = vec![*recipe];
                p.extend_from_slice(values);
                (kind::DATA_PACKAGE, p)
            }
            Request::Text(t) => (kind::TEXT_MESSAGE, encode_text(t)),
        };
        Packet::new(k, payload)
    }
}

impl Reply {
    /// Decodes a controller's packet.
    pub fn decode(p: &Packet) -> Result<Self, RtdeError> {
        let mut r = Reader::new(&p.payload);
        let accepted = |r: &mut Reader<'_>, what: &'static str| -> Result<bool, RtdeError> {
            let a = r.u8(what)? != 0;
            r.end(what)?;
            Ok(a)
        };
        let reply = match p.kind {
            kind::REQUEST_PROTOCOL_VERSION => Reply::ProtocolVersion {
                accepted: accepted(&mut r, "protocol version reply")?,
            },
            kind::GET_URCONTROL_VERSION => {
                let major = r.u32("major version")?;
                let minor = r.u32("minor version")?;
                let bugfix = r.u32("bugfix version")?;
                let build = r.u32("build")?;
                r.end("controller version")?;
                Reply::UrcontrolVersion {
                    major,
                    minor,
                    bugfix,
                    build,
                }
            }
            kind::SETUP_OUTPUTS => Reply::OutputSetup {
                recipe: r.u8("output recipe id")?,
                types: names(r.rest_text()?),
            },
            kind::SETUP_INPUTS => Reply::InputSetup {
                recipe: r.u8("input recipe id")?,
                types: names(r.rest_text()?),
            },
            kind::START => Reply::Started {
                accepted: accepted(&mut r, "start reply")?,
            },
            kind::PAUSE => Reply::Paused {
                accepted: accepted(&mut r, "pause reply")?,
            },
            kind::DATA_PACKAGE => Reply::Data {
                recipe: r.u8("recipe id")?,
                values: r.take("values", r.left())?.to_vec(),
            },
            kind::TEXT_MESSAGE => Reply::Text(decode_text(&mut r)?),
            other => return Err(unexpected(other)),
        };
        Ok(reply)
    }

    /// The packet.
    pub fn to_packet(&self) -> Result<Packet, RtdeError> {
        let (k, payload) = match self {
            Reply::ProtocolVersion { accepted } => {
                (kind::REQUEST_PROTOCOL_VERSION, vec![u8::from(*accepted)])
            }
            Reply::UrcontrolVersion {
                major,
                minor,
                bugfix,
                build,
            } => {
                let mut p = Vec::with_capacity(16);
                for v in [major, minor, bugfix, build] {
                    p.extend_from_slice(&v.to_be_bytes());
                }
                (kind::GET_URCONTROL_VERSION, p)
            }
            Reply::OutputSetup { recipe, types } | Reply::InputSetup { recipe, types } => {
                let mut p = vec![*recipe];
                p.extend_from_slice(types.join(",").as_bytes());
                let k = if matches!(self, Reply::OutputSetup { .. }) {
                    kind::SETUP_OUTPUTS
                } else {
                    kind::SETUP_INPUTS
                };
                (k, p)
            }
            Reply::Started { accepted } => (kind::START, vec![u8::from(*accepted)]),
            Reply::Paused { accepted } => (kind::PAUSE, vec![u8::from(*accepted)]),
            Reply::Data { recipe, values } => {
                let mut p = vec![*recipe];
                p.extend_from_slice(values);
                (kind::DATA_PACKAGE, p)
            }
            Reply::Text(t) => (kind::TEXT_MESSAGE, encode_text(t)),
        };
        Packet::new(k, payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_and_replies_round_trip() {
        let requests = [
            Request::ProtocolVersion(2),
            Request::UrcontrolVersion,
            Request::SetupOutputs {
                frequency: 500.0,
                variables: vec!["timestamp".into(), "actual_TCP_pose".into()],
            },
            Request::SetupInputs {
                variables: vec!["input_int_register_24".into()],
            },
            Request::Start,
            Request::Pause,
            Request::Data {
                recipe: 1,
                values: vec![0, 0, 0, 7],
            },
            Request::Text(Text {
                message: "hello".into(),
                source: "softjig".into(),
                level: Level::Warning,
            }),
        ];
        for r in requests {
            assert_eq!(Request::decode(&r.to_packet().unwrap()), Ok(r.clone()));
        }
        let replies = [
            Reply::ProtocolVersion { accepted: true },
            Reply::UrcontrolVersion {
                major: 5,
                minor: 15,
                bugfix: 0,
                build: 0,
            },
            Reply::OutputSetup {
                recipe: 1,
                types: vec!["DOUBLE".into(), "VECTOR6D".into()],
            },
            Reply::InputSetup {
                recipe: 2,
                types: vec!["IN_USE".into()],
            },
            Reply::Started { accepted: true },
            Reply::Paused { accepted: false },
            Reply::Data {
                recipe: 1,
                values: vec![1, 2, 3],
            },
            Reply::Text(Text {
                message: "é".repeat(200),
                source: "controller".into(),
                level: Level::Error,
            }),
        ];
        for r in replies {
            let back = Reply::decode(&r.to_packet().unwrap()).unwrap();
            match (&r, &back) {
                // A text over 255 bytes is cut on a character boundary.
                (Reply::Text(a), Reply::Text(b)) => {
                    assert!(a.message.starts_with(&b.message) && b.message.len() <= 255);
                    assert_eq!((a.level, &a.source), (b.level, &b.source));
                }
                _ => assert_eq!(back, r),
            }
        }
    }

    #[test]
    fn ur_rtde_s_output_setup_with_its_trailing_comma_decodes() {
        let mut payload = 500f64.to_be_bytes().to_vec();
        payload.extend_from_slice(b"timestamp,actual_q,");
        let r = Request::decode(&Packet::new(kind::SETUP_OUTPUTS, payload).unwrap()).unwrap();
        assert_eq!(
            r,
            Request::SetupOutputs {
                frequency: 500.0,
                variables: vec!["timestamp".into(), "actual_q".into()]
            }
        );
    }

    #[test]
    fn malformed_packets_name_the_field_and_offset() {
        let p = Packet::new(kind::REQUEST_PROTOCOL_VERSION, vec![0]).unwrap();
        assert_eq!(
            Request::decode(&p),
            Err(RtdeError::Truncated {
                what: "protocol version",
                at: 0,
                needed: 2,
                left: 1
            })
        );
        let p = Packet::new(kind::START, vec![1, 9]).unwrap();
        assert_eq!(
            Reply::decode(&p),
            Err(RtdeError::Trailing {
                what: "start reply",
                at: 1,
                extra: 1
            })
        );
        let p = Packet::new(b'X', vec![]).unwrap();
        assert_eq!(
            Request::decode(&p),
            Err(RtdeError::UnexpectedType {
                kind: 'X',
                code: b'X'
            })
        );
        let p = Packet::new(kind::SETUP_INPUTS, vec![0xff, 0xfe]).unwrap();
        assert_eq!(Request::decode(&p), Err(RtdeError::BadText { at: 0 }));
    }
}
