//! Universal Robots' RTDE protocol, version 2.
//!
//! RTDE (real-time data exchange, TCP port 30004) is how a PC streams a UR controller's state
//! at up to 500 Hz (e-Series; 125 Hz on CB3) and writes its input registers. softjig's robot
//! bridge is a client; the digital twin serves it, so the sim exercises the same protocol path
//! as the cell. Written from UR's protocol description (no Rust crate exists), checked against
//! PyPI's `ur-rtde` client in the tests.
//!
//! * [`packet`]: the framing, `uint16 size` (header included), `uint8 type`, payload, all
//!   big-endian; reading a packet never trusts its size beyond the 16-bit limit.
//! * [`msg`]: the messages of protocol v2 as types, client requests and controller replies.
//! * [`value`]: RTDE's data types (`BOOL`, `UINT8`, `UINT32`, `UINT64`, `INT32`, `DOUBLE`,
//!   `VECTOR3D`, `VECTOR6D`, `VECTOR6INT32`, `VECTOR6UINT32`) and their values.
//! * [`recipe`]: an agreed list of variables, and the data packages (`U`) built from it.
//! * [`client`]: a blocking client (connect, negotiate, recipes, start, receive, send).
//! * [`vars`]: the controller's variables softjig knows, with their types: everything
//!   `ur-rtde`'s receive interface asks for by default, the registers, the status words.
//!
//! Every malformed input is an [`RtdeError`] that names what was wrong and where (the byte
//! offset, the variable); nothing here panics on input or allocates more than a packet holds.

pub mod client;
pub mod msg;
pub mod packet;
pub mod recipe;
pub mod value;
pub mod vars;

pub use msg::{Reply, Request};
pub use packet::Packet;
pub use recipe::Recipe;
pub use value::{Value, VarType};

/// The protocol version softjig speaks.
pub const PROTOCOL_VERSION: u16 = 2;

/// The controller's RTDE port.
pub const PORT: u16 = 30004;

/// A malformed or refused RTDE exchange.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RtdeError {
    /// Fewer bytes than the field at `at` needs.
    #[error("truncated RTDE packet: {what} at byte {at} needs {needed} byte(s), {left} left")]
    Truncated {
        /// The field.
        what: &'static str,
        /// Its offset in the payload.
        at: usize,
        /// Bytes it needs.
        needed: usize,
        /// Bytes left.
        left: usize,
    },
    /// A packet's size field smaller than its own header.
    #[error("RTDE packet size {size} is smaller than the 3-byte header")]
    BadSize {
        /// The size field.
        size: u16,
    },
    /// A payload too long for one packet.
    #[error("RTDE payload of {len} bytes does not fit one packet (at most 65532)")]
    Oversize {
        /// Its length.
        len: usize,
    },
    /// A packet type this protocol does not have, or not in this direction.
    #[error("unexpected RTDE packet type {kind:?} (0x{code:02x})")]
    UnexpectedType {
        /// The type as a character.
        kind: char,
        /// The code.
        code: u8,
    },
    /// Bytes after a message's last field.
    #[error("{extra} unexpected byte(s) after the {what} at byte {at}")]
    Trailing {
        /// The message.
        what: &'static str,
        /// Where they start.
        at: usize,
        /// How many.
        extra: usize,
    },
    /// Text that is not UTF-8.
    #[error("RTDE text at byte {at} is not UTF-8")]
    BadText {
        /// Its offset.
        at: usize,
    },
    /// A variable type name RTDE does not have.
    #[error("unknown RTDE type {0:?}")]
    UnknownType(String),
    /// A variable the controller does not have (the controller answers `NOT_FOUND`).
    #[error("RTDE variable {0:?} not found")]
    NotFound(String),
    /// An input variable another client writes already (`IN_USE`).
    #[error("RTDE input {0:?} is in use by another client")]
    InUse(String),
    /// The controller refused something (a protocol version, a start).
    #[error("the controller refused {0}")]
    Refused(String),
    /// A data package for a recipe that does not match.
    #[error("data package for recipe {got}, expected recipe {expected}")]
    WrongRecipe {
        /// The recipe id in the package.
        got: u8,
        /// The recipe expected.
        expected: u8,
    },
    /// A value of another type than its recipe entry's.
    #[error("variable {name:?}: a {got:?} where the recipe has {expected:?}")]
    WrongValue {
        /// The variable.
        name: String,
        /// The value's type.
        got: VarType,
        /// The recipe's type.
        expected: VarType,
    },
    /// The connection failed.
    #[error("RTDE connection: {0}")]
    Io(String),
}

impl From<std::io::Error> for RtdeError {
    fn from(e: std::io::Error) -> Self {
        RtdeError::Io(e.to_string())
    }
}

/// A cursor over a payload that names the field that ran short.
#[derive(Debug)]
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, at: 0 }
    }

    pub(crate) fn left(&self) -> usize {
        self.bytes.len() - self.at
    }

    pub(crate) fn take(&mut self, what: &'static str, n: usize) -> Result<&'a [u8], RtdeError> {
        if self.left() < n {
            return Err(RtdeError::Truncated {
                what,
                at: self.at,
                needed: n,
                left: self.left(),
            });
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    pub(crate) fn array<const N: usize>(
        &mut self,
        what: &'static str,
    ) -> Result<[u8; N], RtdeError> {
        let s = self.take(what, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8, RtdeError> {
        Ok(self.array::<1>(what)?[0])
    }

    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, RtdeError> {
        Ok(u16::from_be_bytes(self.array(what)?))
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, RtdeError> {
        Ok(u32::from_be_bytes(self.array(what)?))
    }

    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, RtdeError> {
        Ok(f64::from_be_bytes(self.array(what)?))
    }

    /// The rest as UTF-8 text.
    pub(crate) fn rest_text(&mut self) -> Result<&'a str, RtdeError> {
        let at = self.at;
        let s = self.take("text", self.left())?;
        std::str::from_utf8(s).map_err(|_| RtdeError::BadText { at })
    }

    /// A `uint8 length` + text field.
    pub(crate) fn short_text(&mut self, what: &'static str) -> Result<&'a str, RtdeError> {
        let n = self.u8(what)? as usize;
        let at = self.at;
        let s = self.take(what, n)?;
        std::str::from_utf8(s).map_err(|_| RtdeError::BadText { at })
    }

    /// Fails when bytes are left after `what`.
    pub(crate) fn end(&self, what: &'static str) -> Result<(), RtdeError> {
        match self.left() {
            0 => Ok(()),
            extra => Err(RtdeError::Trailing {
                what,
                at: self.at,
                extra,
            }),
        }
    }
}
