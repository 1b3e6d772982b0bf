//! The framing: `uint16 size` (the whole packet, header included), `uint8 type`, then the
//! payload; big-endian. A size field can claim at most 65535 bytes, so reading one never
//! allocates more than that, whatever the peer sends.

use crate::rtde::RtdeError;
use std::io::{Read, Write};

/// The 3-byte header: size and type.
pub const HEADER: usize = 3;

/// The largest payload of one packet.
pub const MAX_PAYLOAD: usize = u16::MAX as usize - HEADER;

/// The packet types of protocol v2 (their ASCII letters).
pub mod kind {
    /// `V`: request the protocol version / the controller's answer.
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    /// `v`: the controller's (URControl) version.
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    /// `M`: a text message.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// `U`: a data package (outputs from the controller, inputs to it).
    pub const DATA_PACKAGE: u8 = b'U';
    /// `O`: set up the output recipe.
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// `I`: set up an input recipe.
    pub const SETUP_INPUTS: u8 = b'I';
    /// `S`: start the data synchronisation.
    pub const START: u8 = b'S';
    /// `P`: pause it.
    pub const PAUSE: u8 = b'P';
}

/// One packet: its type and its payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// The type (see [`kind`]).
    pub kind: u8,
    /// The payload.
    pub payload: Vec<u8>,
}

impl Packet {
    /// A packet of `kind` with `payload`.
    pub fn new(kind: u8, payload: Vec<u8>) -> Result<Self, RtdeError> {
        if payload.len() > MAX_PAYLOAD {
            return Err(RtdeError::Oversize { len: payload.len() });
        }
        Ok(Self { kind, payload })
    }

    /// The packet on the wire.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER + self.payload.len());
        // `new` bounds the payload, so the size fits its field.
        out.extend_from_slice(&((HEADER + self.payload.len()) as u16).to_be_bytes());
        out.push(self.kind);
        out.extend_from_slice(&self.payload);
        out
    }

    /// Writes it (one `write_all`, so a packet is never interleaved with another writer's).
    pub fn write_to(&self, w: &mut impl Write) -> Result<(), RtdeError> {
        w.write_all(&self.to_bytes())?;
        Ok(())
    }

    /// Reads one packet from a stream.
    pub fn read_from(r: &mut impl Read) -> Result<Self, RtdeError> {
        let mut header = [0u8; HEADER];
        r.read_exact(&mut header)?;
        let size = u16::from_be_bytes([header[0], header[1]]);
        if (size as usize) < HEADER {
            return Err(RtdeError::BadSize { size });
        }
        let mut payload = vec![0u8; size as usize - HEADER];
        r.read_exact(&mut payload)?;
        Ok(Self {
            kind: header[2],
            payload,
        })
    }

    /// The first packet of `bytes` and the bytes it took; `Ok(None)` while incomplete.
    pub fn parse(bytes: &[u8]) -> Result<Option<(Self, usize)>, RtdeError> {
        if bytes.len() < HEADER {
            return Ok(None);
        }
        let size = u16::from_be_bytes([bytes[0], bytes[1]]) as usize;
        if size < HEADER {
            return Err(RtdeError::BadSize { size: size as u16 });
        }
        if bytes.len() < size {
            return Ok(None);
        }
        Ok(Some((
            Self {
                kind: bytes[2],
                payload: bytes[HEADER..size].to_vec(),
            },
            size,
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_protocol_version_request_is_the_bytes_ur_rtde_sends() {
        let p = Packet::new(kind::REQUEST_PROTOCOL_VERSION, vec![0, 2]).unwrap();
        assert_eq!(p.to_bytes(), [0x00, 0x05, 0x56, 0x00, 0x02]);
        let (back, used) = Packet::parse(&p.to_bytes()).unwrap().unwrap();
        assert_eq!((back, used), (p.clone(), 5));
        let mut r: &[u8] = &p.to_bytes();
        assert_eq!(Packet::read_from(&mut r).unwrap(), p);
    }

    #[test]
    fn a_size_below_the_header_and_a_short_stream_are_errors() {
        assert_eq!(
            Packet::parse(&[0, 2, b'V']),
            Err(RtdeError::BadSize { size: 2 })
        );
        assert_eq!(Packet::parse(&[0, 9, b'V', 1]), Ok(None));
        let mut r: &[u8] = &[0, 9, b'V', 1];
        assert!(matches!(Packet::read_from(&mut r), Err(RtdeError::Io(_))));
        assert!(matches!(
            Packet::new(b'U', vec![0; MAX_PAYLOAD + 1]),
            Err(RtdeError::Oversize { .. })
        ));
    }
}
