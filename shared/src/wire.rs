//! The wire layout of every message: what a reader with no softjig code needs to decode a
//! sample's bytes.
//!
//! A sample on the wire is the `#[repr(C)]` struct itself, little-endian, as iceoryx2 carries it.
//! `#[derive(WireLayout)]` (crate `softjig-derive`) reads each message type's definition: field
//! names, doc comments (they name the units) and offsets by `offset_of!`. A bag stores this
//! layout as each channel's schema ([`SCHEMA_ENCODING`], JSON), and the samples' bytes as they
//! are, with padding zeroed ([`encode_into`]). [`decode`] turns such bytes back into JSON by the
//! layout alone; the tests check it against serde's view of the same value for every topic.

pub use softjig_derive::WireLayout;

/// The MCAP schema encoding of a [`WireType`] serialized as JSON.
pub const SCHEMA_ENCODING: &str = "softjig.wire-layout.v1+json";
/// The MCAP message encoding: the `#[repr(C)]` bytes, little-endian, padding zeroed. A cloud is
/// its [`CloudHeader`](crate::msg::CloudHeader) followed by its points.
pub const MESSAGE_ENCODING: &str = "softjig.repr-c-le";

/// A type whose wire layout is known.
pub trait WireLayout {
    /// The layout of this type.
    fn wire_type() -> WireType;
}

/// One field of a struct.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WireField {
    /// Its Rust name (the unit is in the name or the doc).
    pub name: String,
    /// Bytes from the start of the struct.
    pub offset: usize,
    /// Its doc comment.
    pub doc: String,
    /// Its type.
    #[serde(rename = "type")]
    pub ty: WireType,
}

/// A type's layout.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WireType {
    /// A number or a bool (`u8`, `u32`, `u64`, `i32`, `i64`, `f32`, `f64`, `bool`).
    Primitive {
        /// Its Rust name.
        name: String,
        /// Its size, bytes.
        size: usize,
    },
    /// `[element; len]`.
    Array {
        /// The element.
        element: Box<WireType>,
        /// How many.
        len: usize,
        /// Bytes (`len` times the element's size).
        size: usize,
    },
    /// Bounded UTF-8 text: a `u32` byte count, then `capacity` bytes.
    Text {
        /// The most bytes it holds.
        capacity: usize,
        /// Bytes on the wire.
        size: usize,
    },
    /// A fieldless `#[repr(C)]` enum: a C `int` holding the variant's value.
    Enum {
        /// Its Rust name.
        name: String,
        /// Its doc comment.
        doc: String,
        /// Its size, bytes.
        size: usize,
        /// Each variant's name and value.
        variants: Vec<(String, i64)>,
    },
    /// A slice sample: its user header, then `len_field` (a `u32` of the header) elements.
    SliceWithHeader {
        /// The header's layout.
        header: Box<WireType>,
        /// The header's field that counts the elements.
        len_field: String,
        /// Each element's layout.
        element: Box<WireType>,
    },
    /// A `#[repr(C)]` struct.
    Struct {
        /// Its Rust name.
        name: String,
        /// Its doc comment.
        doc: String,
        /// Its size with trailing padding, bytes.
        size: usize,
        /// Its fields, in declaration order.
        fields: Vec<WireField>,
    },
}

macro_rules! primitive {
    ($($t:ty),*) => {$(
        impl WireLayout for $t {
            fn wire_type() -> WireType {
                WireType::Primitive { name: stringify!($t).into(), size: core::mem::size_of::<$t>() }
            }
        }
    )*};
}
primitive!(u8, u16, u32, u64, i32, i64, f32, f64, bool);

impl<T: WireLayout, const N: usize> WireLayout for [T; N] {
    fn wire_type() -> WireType {
        let element = T::wire_type();
        let size = element.size() * N;
        WireType::Array {
            element: Box::new(element),
            len: N,
            size,
        }
    }
}

impl WireType {
    /// Bytes on the wire.
    pub fn size(&self) -> usize {
        match self {
            WireType::Primitive { size, .. }
            | WireType::Array { size, .. }
            | WireType::Text { size, .. }
            | WireType::Enum { size, .. }
            | WireType::Struct { size, .. } => *size,
            WireType::SliceWithHeader { header, .. } => header.size(),
        }
    }

    /// The byte ranges `(offset, len)` that hold data, merged where they touch: what
    /// [`encode_into`] copies (the rest is padding).
    pub fn data_ranges(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        self.collect_ranges(0, &mut out);
        let mut merged: Vec<(usize, usize)> = Vec::with_capacity(out.len());
        for (off, len) in out {
            match merged.last_mut() {
                Some((o, l)) if *o + *l == off => *l += len,
                _ => merged.push((off, len)),
            }
        }
        merged
    }

    fn collect_ranges(&self, base: usize, out: &mut Vec<(usize, usize)>) {
        match self {
            WireType::Primitive { size, .. } | WireType::Enum { size, .. } => {
                out.push((base, *size))
            }
            WireType::Text { capacity, .. } => out.push((base, 4 + capacity)),
            WireType::Array { element, len, .. } => {
                for i in 0..*len {
                    element.collect_ranges(base + i * element.size(), out);
                }
            }
            WireType::Struct { fields, .. } => {
                for f in fields {
                    f.ty.collect_ranges(base + f.offset, out);
                }
            }
            WireType::SliceWithHeader { header, .. } => header.collect_ranges(base, out),
        }
    }

    /// The offset of the `u64` field `name` of a struct (for `stamp_ns`, `seq`), if it has one;
    /// of a slice's header.
    pub fn u64_field(&self, name: &str) -> Option<usize> {
        match self {
            WireType::SliceWithHeader { header, .. } => header.u64_field(name),
            WireType::Struct { fields, .. } => fields
                .iter()
                .find(|f| {
                    f.name == name
                        && matches!(&f.ty, WireType::Primitive { name, .. } if name == "u64")
                })
                .map(|f| f.offset),
            _ => None,
        }
    }

    /// The layout as the JSON a bag's schema holds.
    pub fn schema_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// A layout's data ranges, computed once: copies a value's bytes without reading its padding.
#[derive(Debug, Clone)]
pub struct Encoder {
    size: usize,
    ranges: Vec<(usize, usize)>,
}

impl Encoder {
    /// The encoder of `T`.
    pub fn of<T: WireLayout>() -> Self {
        let ty = T::wire_type();
        Self {
            size: ty.size(),
            ranges: ty.data_ranges(),
        }
    }

    /// True when the type has no padding (a slice of it is one copy).
    pub fn is_dense(&self) -> bool {
        self.ranges == [(0, self.size)]
    }

    /// Appends `value`'s wire bytes to `out`, padding as zeros.
    pub fn encode_into<T: WireLayout>(&self, value: &T, out: &mut Vec<u8>) {
        debug_assert_eq!(core::mem::size_of::<T>(), self.size);
        let start = out.len();
        out.resize(start + self.size, 0);
        let src = (value as *const T).cast::<u8>();
        for &(off, len) in &self.ranges {
            // SAFETY: `ranges` lie within `T` (offsets by `offset_of!`, sizes by `size_of`) and
            // cover only fields, which are initialized; padding is never read.
            let bytes = unsafe { core::slice::from_raw_parts(src.add(off), len) };
            out[start + off..start + off + len].copy_from_slice(bytes);
        }
    }

    /// Appends a slice of a dense type's values (a cloud's points) in one copy.
    pub fn encode_slice_into<T: WireLayout>(&self, values: &[T], out: &mut Vec<u8>) {
        if self.is_dense() {
            // SAFETY: a dense type has no padding, so every byte of the slice is initialized.
            let bytes = unsafe {
                core::slice::from_raw_parts(values.as_ptr().cast::<u8>(), size_of_val(values))
            };
            out.extend_from_slice(bytes);
        } else {
            for v in values {
                self.encode_into(v, out);
            }
        }
    }
}

/// The layout of the cloud topic: a [`CloudHeader`](crate::msg::CloudHeader), then its
/// `num_points` [`CloudPoint`](crate::msg::CloudPoint)s.
pub fn cloud_layout() -> WireType {
    WireType::SliceWithHeader {
        header: Box::new(crate::msg::CloudHeader::wire_type()),
        len_field: "num_points".into(),
        element: Box::new(crate::msg::CloudPoint::wire_type()),
    }
}

/// Appends `value`'s wire bytes to `out` (see [`Encoder`] to reuse the layout).
pub fn encode_into<T: WireLayout>(value: &T, out: &mut Vec<u8>) {
    Encoder::of::<T>().encode_into(value, out);
}

/// Why bytes do not decode by a layout.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes than the layout needs.
    #[error("{what}: {have} bytes, the layout needs {need}")]
    Short {
        /// The type.
        what: String,
        /// Bytes given.
        have: usize,
        /// Bytes needed.
        need: usize,
    },
    /// A primitive the decoder does not know.
    #[error("unknown primitive {0}")]
    Primitive(String),
}

/// Decodes one value of layout `ty` from the start of `bytes` into JSON: structs as objects,
/// enums as their variant's name (or the number when it names none), text as a string, arrays
/// as lists. The same view serde gives of the value, but from the bytes and the layout alone.
pub fn decode(ty: &WireType, bytes: &[u8]) -> Result<serde_json::Value, DecodeError> {
    use serde_json::Value;
    if bytes.len() < ty.size() {
        return Err(DecodeError::Short {
            what: match ty {
                WireType::Struct { name, .. }
                | WireType::Enum { name, .. }
                | WireType::Primitive { name, .. } => name.clone(),
                WireType::Array { .. } => "array".into(),
                WireType::Text { .. } => "text".into(),
                WireType::SliceWithHeader { .. } => "slice".into(),
            },
            have: bytes.len(),
            need: ty.size(),
        });
    }
    Ok(match ty {
        WireType::Primitive { name, .. } => match name.as_str() {
            "u8" => Value::from(bytes[0]),
            "bool" => Value::from(bytes[0] != 0),
            "u16" => Value::from(u16::from_le_bytes(take(bytes))),
            "u32" => Value::from(u32::from_le_bytes(take(bytes))),
            "i32" => Value::from(i32::from_le_bytes(take(bytes))),
            "u64" => Value::from(u64::from_le_bytes(take(bytes))),
            "i64" => Value::from(i64::from_le_bytes(take(bytes))),
            "f32" => number(f64::from(f32::from_le_bytes(take(bytes)))),
            "f64" => number(f64::from_le_bytes(take(bytes))),
            other => return Err(DecodeError::Primitive(other.to_string())),
        },
        WireType::Array { element, len, .. } => Value::Array(
            (0..*len)
                .map(|i| decode(element, &bytes[i * element.size()..]))
                .collect::<Result<_, _>>()?,
        ),
        WireType::Text { capacity, .. } => {
            let n = (u32::from_le_bytes(take(bytes)) as usize).min(*capacity);
            Value::from(String::from_utf8_lossy(&bytes[4..4 + n]).into_owned())
        }
        WireType::Enum { variants, size, .. } => {
            // A C enum is an `int`; read its `size` bytes as a signed little-endian number.
            let mut b = [0u8; 8];
            b[..(*size).min(8)].copy_from_slice(&bytes[..(*size).min(8)]);
            let shift = 64 - 8 * (*size).min(8) as u32;
            let v = (i64::from_le_bytes(b) << shift) >> shift;
            variants
                .iter()
                .find(|(_, value)| *value == v)
                .map_or(Value::from(v), |(name, _)| Value::from(name.clone()))
        }
        WireType::SliceWithHeader {
            header,
            len_field,
            element,
        } => {
            let head = decode(header, bytes)?;
            let n = head.get(len_field).and_then(Value::as_u64).unwrap_or(0) as usize;
            let need = header.size() + n * element.size();
            if bytes.len() < need {
                return Err(DecodeError::Short {
                    what: "slice".into(),
                    have: bytes.len(),
                    need,
                });
            }
            let items = (0..n)
                .map(|i| decode(element, &bytes[header.size() + i * element.size()..]))
                .collect::<Result<Vec<_>, _>>()?;
            serde_json::json!({ "header": head, "elements": items })
        }
        WireType::Struct { fields, .. } => Value::Object(
            fields
                .iter()
                .map(|f| Ok((f.name.clone(), decode(&f.ty, &bytes[f.offset..])?)))
                .collect::<Result<_, DecodeError>>()?,
        ),
    })
}

/// The value of type `T` that `bytes` (exactly its size) hold, checked by [`validate`] first:
/// a bag's bytes become a Rust value only when they are a valid one.
pub fn read<T: WireLayout + Copy>(bytes: &[u8]) -> Result<T, String> {
    let ty = T::wire_type();
    if bytes.len() != size_of::<T>() || ty.size() != size_of::<T>() {
        return Err(format!(
            "{} bytes, not the {} of this build's layout",
            bytes.len(),
            size_of::<T>()
        ));
    }
    validate(&ty, bytes)?;
    // SAFETY: `bytes` holds `size_of::<T>()` bytes that `validate` found a valid value of `T`'s
    // layout (enums name variants, bools are 0 or 1, texts fit); the read is unaligned-safe.
    Ok(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast()) })
}

/// Checks that `bytes` hold a valid value of layout `ty` (of a fixed-size type): enough bytes,
/// every enum a variant, every bool 0 or 1, every text within its capacity and UTF-8. What a
/// replay checks before it hands a bag's bytes to iceoryx2 as the Rust type: bytes from a
/// damaged or foreign bag are an error, never an invalid value.
pub fn validate(ty: &WireType, bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < ty.size() {
        return Err(format!(
            "{} bytes, the layout needs {}",
            bytes.len(),
            ty.size()
        ));
    }
    match ty {
        WireType::Primitive { name, .. } if name == "bool" && bytes[0] > 1 => {
            Err(format!("a bool of value {}", bytes[0]))
        }
        WireType::Primitive { .. } => Ok(()),
        WireType::Array { element, len, .. } => {
            (0..*len).try_for_each(|i| validate(element, &bytes[i * element.size()..]))
        }
        WireType::Text { capacity, .. } => {
            let n = u32::from_le_bytes(take(bytes)) as usize;
            if n > *capacity {
                return Err(format!("a text of {n} bytes in a capacity of {capacity}"));
            }
            core::str::from_utf8(&bytes[4..4 + n])
                .map(|_| ())
                .map_err(|e| format!("a text that is not UTF-8: {e}"))
        }
        WireType::Enum {
            name,
            variants,
            size,
            ..
        } => {
            let mut b = [0u8; 8];
            b[..(*size).min(8)].copy_from_slice(&bytes[..(*size).min(8)]);
            let shift = 64 - 8 * (*size).min(8) as u32;
            let v = (i64::from_le_bytes(b) << shift) >> shift;
            if variants.iter().any(|(_, value)| *value == v) {
                Ok(())
            } else {
                Err(format!("{name} of value {v}, which names no variant"))
            }
        }
        WireType::Struct { fields, .. } => fields.iter().try_for_each(|f| {
            validate(&f.ty, &bytes[f.offset..]).map_err(|e| format!("{}: {e}", f.name))
        }),
        WireType::SliceWithHeader { header, .. } => validate(header, bytes),
    }
}

/// The first `N` bytes (the caller checked the length).
fn take<const N: usize>(bytes: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&bytes[..N]);
    a
}

/// A JSON number, or null for NaN and infinities (as serde_json writes them).
fn number(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{CloudHeader, CloudPoint};
    use crate::topics::{FixedTopicVisitor, Topic, visit_fixed};
    use iceoryx2::prelude::ZeroCopySend;

    /// Bytes that are a valid value of `ty` with every field distinct: numbers from a counter,
    /// enums cycling through their variants, bools alternating, text of varying length. The
    /// padding is 0xAA, which `encode_into` must not copy.
    fn arbitrary(ty: &WireType, n: &mut u64, out: &mut [u8]) {
        *n += 1;
        match ty {
            WireType::Primitive { name, size } => {
                let v: [u8; 8] = match name.as_str() {
                    "f64" => (*n as f64 * 1.25 - 3.0).to_le_bytes(),
                    "f32" => {
                        let mut b = [0u8; 8];
                        b[..4].copy_from_slice(&(*n as f32 * 0.5).to_le_bytes());
                        b
                    }
                    "bool" => [(*n % 2) as u8, 0, 0, 0, 0, 0, 0, 0],
                    _ => (*n * 0x0101_0101_0101).to_le_bytes(),
                };
                out[..*size].copy_from_slice(&v[..*size]);
            }
            WireType::Array { element, len, .. } => {
                for i in 0..*len {
                    arbitrary(element, n, &mut out[i * element.size()..]);
                }
            }
            WireType::Text { capacity, .. } => {
                let len = (*n as usize * 7) % (capacity + 1);
                out[..4].copy_from_slice(&(len as u32).to_le_bytes());
                for (i, b) in out[4..4 + capacity].iter_mut().enumerate() {
                    *b = if i < len { b'a' + (i % 26) as u8 } else { 0 };
                }
            }
            WireType::Enum { variants, size, .. } => {
                let v = variants[*n as usize % variants.len()].1;
                out[..*size].copy_from_slice(&v.to_le_bytes()[..*size]);
            }
            WireType::Struct { fields, .. } => {
                for f in fields {
                    arbitrary(&f.ty, n, &mut out[f.offset..]);
                }
            }
            WireType::SliceWithHeader { header, .. } => arbitrary(header, n, out),
        }
    }

    /// A value of `T` built from [`arbitrary`] bytes.
    fn value_of<T: WireLayout + Copy>() -> T {
        let ty = T::wire_type();
        assert_eq!(ty.size(), core::mem::size_of::<T>(), "{ty:?}");
        let mut bytes = vec![0xAAu8; ty.size()];
        arbitrary(&ty, &mut 0, &mut bytes);
        // SAFETY: every field holds a valid value of its type (see `arbitrary`), the padding
        // may hold anything, and the read is unaligned-safe.
        unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
    }

    fn round_trip<T: WireLayout + Copy + serde::Serialize>() {
        let value = value_of::<T>();
        let ty = T::wire_type();
        let mut bytes = Vec::new();
        encode_into(&value, &mut bytes);
        assert_eq!(bytes.len(), core::mem::size_of::<T>());
        // Padding is zeroed, not copied.
        let ranges = ty.data_ranges();
        for (i, b) in bytes.iter().enumerate() {
            if !ranges.iter().any(|&(o, l)| (o..o + l).contains(&i)) {
                assert_eq!(*b, 0, "padding byte {i} of {ty:?}");
            }
        }
        let decoded = decode(&ty, &bytes).expect("decodes");
        assert_eq!(
            decoded,
            serde_json::to_value(value).expect("serde"),
            "{}",
            ty.schema_json()
        );
        validate(&ty, &bytes).expect("valid");
        // The schema reads back as itself.
        let back: WireType = serde_json::from_str(&ty.schema_json()).expect("schema json");
        assert_eq!(back, ty);
    }

    #[test]
    fn every_topics_bytes_decode_by_its_layout_alone_to_what_serde_sees() {
        struct Check(usize);
        impl FixedTopicVisitor for Check {
            fn visit<T: Topic>(&mut self)
            where
                T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
            {
                round_trip::<T::Payload>();
                self.0 += 1;
            }
        }
        let mut check = Check(0);
        visit_fixed(&mut check);
        assert_eq!(check.0, crate::topics::TOPICS.len() - 1);
        round_trip::<CloudHeader>();
        round_trip::<CloudPoint>();
        assert!(Encoder::of::<CloudPoint>().is_dense());
        // A cloud: its header, then its points.
        let mut header = value_of::<CloudHeader>();
        header.num_points = 2;
        let points = [
            CloudPoint {
                xyz_m: [0.5, -1.0, 2.0],
            },
            CloudPoint {
                xyz_m: [f32::NAN, 0.0, 0.25],
            },
        ];
        let mut bytes = Vec::new();
        encode_into(&header, &mut bytes);
        Encoder::of::<CloudPoint>().encode_slice_into(&points, &mut bytes);
        let cloud = decode(&cloud_layout(), &bytes).expect("a cloud");
        assert_eq!(
            cloud["header"],
            serde_json::to_value(header).expect("serde")
        );
        assert_eq!(
            cloud["elements"],
            serde_json::to_value(points).expect("serde")
        );
        assert!(decode(&cloud_layout(), &bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn short_bytes_and_unknown_values_are_errors_or_numbers_not_panics() {
        let ty = CloudHeader::wire_type();
        assert!(matches!(
            decode(&ty, &[0u8; 10]),
            Err(DecodeError::Short { need, .. }) if need == ty.size()
        ));
        // An enum value no variant has decodes as the number.
        let e = crate::msg::FrameId::wire_type();
        assert_eq!(decode(&e, &99i32.to_le_bytes()).expect("decodes"), 99);
        // A text count beyond its capacity is clamped.
        let t = crate::msg::Reason::wire_type();
        let mut b = vec![b'x'; t.size()];
        b[..4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(
            decode(&t, &b).expect("decodes").as_str().map(str::len),
            Some(120)
        );
    }

    #[test]
    fn invalid_bytes_are_named_by_field_not_taken_for_a_value() {
        let ty = crate::msg::SupervisorState::wire_type();
        let mut bytes = Vec::new();
        encode_into(&value_of::<crate::msg::SupervisorState>(), &mut bytes);
        validate(&ty, &bytes).expect("valid");
        let WireType::Struct { fields, .. } = &ty else {
            panic!("a struct")
        };
        let at = |name: &str| fields.iter().find(|f| f.name == name).expect(name).offset;
        let mut bad = bytes.clone();
        bad[at("state")..at("state") + 4].copy_from_slice(&999i32.to_le_bytes());
        let e = validate(&ty, &bad).expect_err("no such state");
        assert!(e.starts_with("state: CellState of value 999"), "{e}");
        let mut bad = bytes.clone();
        bad[at("reason")..at("reason") + 4].copy_from_slice(&500u32.to_le_bytes());
        assert!(
            validate(&ty, &bad)
                .expect_err("too long")
                .starts_with("reason: a text of 500")
        );
        assert!(validate(&ty, &bytes[..10]).is_err());
        let estop = crate::msg::EStop::wire_type();
        let mut b = Vec::new();
        encode_into(&value_of::<crate::msg::EStop>(), &mut b);
        let WireType::Struct { fields, .. } = &estop else {
            panic!("a struct")
        };
        let engaged = fields
            .iter()
            .find(|f| f.name == "engaged")
            .expect("engaged")
            .offset;
        b[engaged] = 2;
        assert!(
            validate(&estop, &b)
                .expect_err("bool")
                .contains("engaged: a bool of value 2")
        );
    }

    #[test]
    fn a_field_says_its_unit_in_its_doc() {
        let WireType::Struct { fields, .. } = crate::msg::CavityGrade::wire_type() else {
            panic!("a struct");
        };
        let rmse = fields
            .iter()
            .find(|f| f.name == "inlier_rmse_m")
            .expect("field");
        assert!(rmse.doc.ends_with(", m."), "{}", rmse.doc);
        assert_eq!(
            rmse.offset,
            core::mem::offset_of!(crate::msg::CavityGrade, inlier_rmse_m)
        );
    }
}
