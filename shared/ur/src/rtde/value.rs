//! RTDE's data types and values, big-endian on the wire.

use crate::rtde::{Reader, RtdeError};

/// A variable's type, as the controller names it in its setup replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VarType {
    /// 1 byte, 0 or 1.
    Bool,
    /// 1 byte.
    Uint8,
    /// 4 bytes.
    Uint32,
    /// 8 bytes.
    Uint64,
    /// 4 bytes, signed.
    Int32,
    /// IEEE 754 double.
    Double,
    /// Three doubles.
    Vector3d,
    /// Six doubles (a pose `x, y, z, rx, ry, rz`: m and an axis-angle vector, rad; joints).
    Vector6d,
    /// Six signed 32-bit integers.
    Vector6Int32,
    /// Six unsigned 32-bit integers.
    Vector6Uint32,
}

impl VarType {
    /// Every type.
    pub const ALL: [VarType; 10] = [
        VarType::Bool,
        VarType::Uint8,
        VarType::Uint32,
        VarType::Uint64,
        VarType::Int32,
        VarType::Double,
        VarType::Vector3d,
        VarType::Vector6d,
        VarType::Vector6Int32,
        VarType::Vector6Uint32,
    ];

    /// The name in the setup replies.
    pub fn name(self) -> &'static str {
        match self {
            VarType::Bool => "BOOL",
            VarType::Uint8 => "UINT8",
            VarType::Uint32 => "UINT32",
            VarType::Uint64 => "UINT64",
            VarType::Int32 => "INT32",
            VarType::Double => "DOUBLE",
            VarType::Vector3d => "VECTOR3D",
            VarType::Vector6d => "VECTOR6D",
            VarType::Vector6Int32 => "VECTOR6INT32",
            VarType::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// From its name.
    pub fn from_name(name: &str) -> Result<Self, RtdeError> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == name)
            .ok_or_else(|| RtdeError::UnknownType(name.to_string()))
    }

    /// Its size on the wire.
    pub fn size(self) -> usize {
        match self {
            VarType::Bool | VarType::Uint8 => 1,
            VarType::Uint32 | VarType::Int32 => 4,
            VarType::Uint64 | VarType::Double => 8,
            VarType::Vector3d => 24,
            VarType::Vector6d => 48,
            VarType::Vector6Int32 | VarType::Vector6Uint32 => 24,
        }
    }

    /// The zero value of the type.
    pub fn zero(self) -> Value {
        match self {
            VarType::Bool => Value::Bool(false),
            VarType::Uint8 => Value::Uint8(0),
            VarType::Uint32 => Value::Uint32(0),
            VarType::Uint64 => Value::Uint64(0),
            VarType::Int32 => Value::Int32(0),
            VarType::Double => Value::Double(0.0),
            VarType::Vector3d => Value::Vector3d([0.0; 3]),
            VarType::Vector6d => Value::Vector6d([0.0; 6]),
            VarType::Vector6Int32 => Value::Vector6Int32([0; 6]),
            VarType::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }
}

/// One variable's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// `BOOL`.
    Bool(bool),
    /// `UINT8`.
    Uint8(u8),
    /// `UINT32`.
    Uint32(u32),
    /// `UINT64`.
    Uint64(u64),
    /// `INT32`.
    Int32(i32),
    /// `DOUBLE`.
    Double(f64),
    /// `VECTOR3D`.
    Vector3d([f64; 3]),
    /// `VECTOR6D`.
    Vector6d([f64; 6]),
    /// `VECTOR6INT32`.
    Vector6Int32([i32; 6]),
    /// `VECTOR6UINT32`.
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// Its type.
    pub fn var_type(&self) -> VarType {
        match self {
            Value::Bool(_) => VarType::Bool,
            Value::Uint8(_) => VarType::Uint8,
            Value::Uint32(_) => VarType::Uint32,
            Value::Uint64(_) => VarType::Uint64,
            Value::Int32(_) => VarType::Int32,
            Value::Double(_) => VarType::Double,
            Value::Vector3d(_) => VarType::Vector3d,
            Value::Vector6d(_) => VarType::Vector6d,
            Value::Vector6Int32(_) => VarType::Vector6Int32,
            Value::Vector6Uint32(_) => VarType::Vector6Uint32,
        }
    }

    /// Appends it, big-endian.
    pub fn write(&self, out: &mut Vec<u8>) {
        match *self {
            Value::Bool(b) => out.push(u8::from(b)),
            Value::Uint8(v) => out.push(v),
            Value::Uint32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Uint64(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Int32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Double(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Vector3d(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6d(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Int32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Uint32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        }
    }

    /// Reads a value of type `t`.
    pub(crate) fn read(t: VarType, r: &mut Reader<'_>) -> Result<Self, RtdeError> {
        let what = t.name();
        fn doubles<const N: usize>(
            r: &mut Reader<'_>,
            what: &'static str,
        ) -> Result<[f64; N], RtdeError> {
            let mut v = [0.0; N];
            for x in &mut v {
                *x = r.f64(what)?;
            }
            Ok(v)
        }
        Ok(match t {
            VarType::Bool => Value::Bool(r.u8(what)? != 0),
            VarType::Uint8 => Value::Uint8(r.u8(what)?),
            VarType::Uint32 => Value::Uint32(r.u32(what)?),
            VarType::Uint64 => Value::Uint64(u64::from_be_bytes(r.array(what)?)),
            VarType::Int32 => Value::Int32(i32::from_be_bytes(r.array(what)?)),
            VarType::Double => Value::Double(r.f64(what)?),
            VarType::Vector3d => Value::Vector3d(doubles(r, what)?),
            VarType::Vector6d => Value::Vector6d(doubles(r, what)?),
            VarType::Vector6Int32 => {
                let mut v = [0i32; 6];
                for x in &mut v {
                    *x = i32::from_be_bytes(r.array(what)?);
                }
                Value::Vector6Int32(v)
            }
            VarType::Vector6Uint32 => {
                let mut v = [0u32; 6];
                for x in &mut v {
                    *x = r.u32(what)?;
                }
                Value::Vector6Uint32(v)
            }
        })
    }

    /// As a double, for the numeric types (`None` for vectors).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Bool(b) => Some(f64::from(u8::from(b))),
            Value::Uint8(v) => Some(f64::from(v)),
            Value::Uint32(v) => Some(f64::from(v)),
            Value::Uint64(v) => Some(v as f64),
            Value::Int32(v) => Some(f64::from(v)),
            Value::Double(v) => Some(v),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_round_trips_with_its_size_and_name() {
        let samples = [
            Value::Bool(true),
            Value::Uint8(200),
            Value::Uint32(0xDEAD_BEEF),
            Value::Uint64(u64::MAX - 3),
            Value::Int32(-7),
            Value::Double(-0.125),
            Value::Vector3d([1.0, -2.0, 3.5]),
            Value::Vector6d([0.1, 0.2, 0.3, -3.0, 0.0, 1e-9]),
            Value::Vector6Int32([1, -2, 3, -4, 5, i32::MIN]),
            Value::Vector6Uint32([1, 2, 3, 4, 5, u32::MAX]),
        ];
        for v in samples {
            let t = v.var_type();
            assert_eq!(VarType::from_name(t.name()), Ok(t));
            let mut bytes = Vec::new();
            v.write(&mut bytes);
            assert_eq!(bytes.len(), t.size(), "{t:?}");
            let mut r = Reader::new(&bytes);
            assert_eq!(Value::read(t, &mut r), Ok(v));
            assert_eq!(r.left(), 0);
            assert_eq!(t.zero().var_type(), t);
        }
        assert_eq!(
            VarType::from_name("FLOAT"),
            Err(RtdeError::UnknownType("FLOAT".into()))
        );
        let mut r = Reader::new(&[0, 0, 0]);
        assert!(matches!(
            Value::read(VarType::Double, &mut r),
            Err(RtdeError::Truncated {
                at: 0,
                needed: 8,
                left: 3,
                ..
            })
        ));
    }
}
