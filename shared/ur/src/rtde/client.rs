//! A blocking RTDE client: connect, negotiate protocol v2, set up the output and input recipes,
//! start, then receive output packages and send input packages. What softjig's robot bridge
//! runs against a UR controller (or the twin).
//!
//! Text messages the controller sends in between are kept ([`Client::take_texts`]); any other
//! unexpected packet is an error. Receiving and sending data packages reuse the client's
//! buffers: nothing is allocated per package once they have grown to one.

use crate::rtde::msg::Text;
use crate::rtde::packet::{HEADER, Packet, kind};
use crate::rtde::value::Value;
use crate::rtde::{PROTOCOL_VERSION, Recipe, Reply, Request, RtdeError};
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// The controller's version (`v`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerVersion {
    /// 3 for CB3, 5 for e-Series.
    pub major: u32,
    /// Minor.
    pub minor: u32,
    /// Bugfix.
    pub bugfix: u32,
    /// Build.
    pub build: u32,
}

/// A connected RTDE client.
#[derive(Debug)]
pub struct Client {
    stream: TcpStream,
    buf: Vec<u8>,
    out: Vec<u8>,
    texts: Vec<Text>,
    /// The controller's version, asked at connect.
    pub version: ControllerVersion,
}

impl Client {
    /// Connects to `addr` within `timeout`, asks for protocol v2 (a refusal is an error) and
    /// for the controller's version. `timeout` also bounds every later read.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, RtdeError> {
        let stream = TcpStream::connect_timeout(&addr, timeout)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(timeout))?;
        let mut c = Self {
            stream,
            buf: Vec::with_capacity(8192),
            out: Vec::with_capacity(1024),
            texts: Vec::new(),
            version: ControllerVersion {
                major: 0,
                minor: 0,
                bugfix: 0,
                build: 0,
            },
        };
        match c.ask(&Request::ProtocolVersion(PROTOCOL_VERSION))? {
            Reply::ProtocolVersion { accepted: true } => {}
            Reply::ProtocolVersion { accepted: false } => {
                return Err(RtdeError::Refused(format!(
                    "RTDE protocol version {PROTOCOL_VERSION}"
                )));
            }
            other => return Err(unexpected(&other)),
        }
        match c.ask(&Request::UrcontrolVersion)? {
            Reply::UrcontrolVersion {
                major,
                minor,
                bugfix,
                build,
            } => {
                c.version = ControllerVersion {
                    major,
                    minor,
                    bugfix,
                    build,
                }
            }
            other => return Err(unexpected(&other)),
        }
        Ok(c)
    }

    /// Sets up the outputs `names` at `frequency` Hz; a variable the controller lacks is an
    /// error naming it.
    pub fn setup_outputs(&mut self, frequency: f64, names: &[&str]) -> Result<Recipe, RtdeError> {
        let variables: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        match self.ask(&Request::SetupOutputs {
            frequency,
            variables: variables.clone(),
        })? {
            Reply::OutputSetup { recipe, types } => {
                let r = Recipe::from_setup(recipe, &variables, &types)?;
                if recipe == 0 {
                    return Err(RtdeError::Refused(format!(
                        "the output recipe at {frequency} Hz"
                    )));
                }
                Ok(r)
            }
            other => Err(unexpected(&other)),
        }
    }

    /// Sets up an input recipe of `names`; a variable the controller lacks or another client
    /// writes is an error naming it.
    pub fn setup_inputs(&mut self, names: &[&str]) -> Result<Recipe, RtdeError> {
        let variables: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        match self.ask(&Request::SetupInputs {
            variables: variables.clone(),
        })? {
            Reply::InputSetup { recipe, types } => Recipe::from_setup(recipe, &variables, &types),
            other => Err(unexpected(&other)),
        }
    }

    /// Starts the stream.
    pub fn start(&mut self) -> Result<(), RtdeError> {
        match self.ask(&Request::Start)? {
            Reply::Started { accepted: true } => Ok(()),
            Reply::Started { accepted: false } => Err(RtdeError::Refused("the start".into())),
            other => Err(unexpected(&other)),
        }
    }

    /// Bounds every later read (after [`start`](Self::start): the silence that counts as a
    /// lost controller).
    pub fn set_read_timeout(&mut self, timeout: Duration) -> Result<(), RtdeError> {
        self.stream.set_read_timeout(Some(timeout))?;
        Ok(())
    }

    /// Waits for the next output package of `recipe` and decodes it into `values` (one per
    /// variable); a read that times out is an error (the controller went silent). A data
    /// package is decoded where it lies in the receive buffer (no allocation).
    pub fn receive_into(&mut self, recipe: &Recipe, values: &mut [Value]) -> Result<(), RtdeError> {
        loop {
            if self.buf.len() >= HEADER {
                let size = usize::from(u16::from_be_bytes([self.buf[0], self.buf[1]]));
                if size > HEADER && self.buf.len() >= size && self.buf[2] == kind::DATA_PACKAGE {
                    let decoded =
                        recipe.decode_into(self.buf[HEADER], &self.buf[HEADER + 1..size], values);
                    self.buf.drain(..size);
                    return decoded;
                }
            }
            if let Some((p, used)) = Packet::parse(&self.buf)? {
                // Anything else: a text message is kept, the rest is an error.
                self.buf.drain(..used);
                match Reply::decode(&p)? {
                    Reply::Text(t) => self.texts.push(t),
                    other => return Err(unexpected(&other)),
                }
                continue;
            }
            self.fill()?;
        }
    }

    /// Sends an input package of `recipe` from the client's reused buffer.
    pub fn send(&mut self, recipe: &Recipe, values: &[Value]) -> Result<(), RtdeError> {
        self.out.clear();
        self.out
            .extend_from_slice(&[0, 0, kind::DATA_PACKAGE, recipe.id]);
        recipe.encode_into(values, &mut self.out)?;
        let size = u16::try_from(self.out.len()).map_err(|_| RtdeError::Oversize {
            len: self.out.len() - HEADER,
        })?;
        self.out[..2].copy_from_slice(&size.to_be_bytes());
        std::io::Write::write_all(&mut self.stream, &self.out)?;
        Ok(())
    }

    /// The text messages the controller sent so far.
    pub fn take_texts(&mut self) -> Vec<Text> {
        std::mem::take(&mut self.texts)
    }

    fn ask(&mut self, request: &Request) -> Result<Reply, RtdeError> {
        request.to_packet()?.write_to(&mut self.stream)?;
        self.next_reply()
    }

    /// The next reply that is not a text message (those are kept).
    fn next_reply(&mut self) -> Result<Reply, RtdeError> {
        loop {
            if let Some((p, used)) = Packet::parse(&self.buf)? {
                self.buf.drain(..used);
                match Reply::decode(&p)? {
                    Reply::Text(t) => self.texts.push(t),
                    r => return Ok(r),
                }
                continue;
            }
            self.fill()?;
        }
    }

    /// Reads what the socket has into the buffer.
    fn fill(&mut self) -> Result<(), RtdeError> {
        let mut chunk = [0u8; 4096];
        loop {
            match std::io::Read::read(&mut self.stream, &mut chunk) {
                Ok(0) => return Err(RtdeError::Io("the controller closed the connection".into())),
                Ok(n) => {
                    self.buf.extend_from_slice(&chunk[..n]);
                    return Ok(());
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Err(RtdeError::Io("no RTDE packet within the timeout".into()));
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}

fn unexpected(r: &Reply) -> RtdeError {
    let code = r.to_packet().map_or(0, |p| p.kind);
    RtdeError::UnexpectedType {
        kind: char::from(code),
        code,
    }
}
