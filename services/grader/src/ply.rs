//! PLY point clouds in and out: ASCII and binary little-endian, vertex `x`, `y`, `z` as
//! float or double (other vertex properties and other elements are skipped by their declared
//! types). Coordinates are metres (REP-103) unless the caller scales them (`--unit mm`).

use nalgebra::Point3;
use std::path::Path;

/// A PLY file that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct PlyError {
    /// The file.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

#[derive(Debug)]
enum Property {
    Scalar(String, Scalar),
    List(Scalar, Scalar),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// Reads the vertices of a PLY file, scaled by `scale` (1 for metres, 0.001 for mm).
pub fn read(path: &Path, scale: f64) -> Result<Vec<Point3<f64>>, PlyError> {
    let file = path.display().to_string();
    let err = |message: String| PlyError {
        file: file.clone(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
    parse(&bytes, scale).map_err(err)
}

/// Parses PLY bytes.
pub fn parse(bytes: &[u8], scale: f64) -> Result<Vec<Point3<f64>>, String> {
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or("no end_header: not a PLY file")?;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| "header is not text")?;
    let mut body_start = end + 10;
    while body_start < bytes.len() && bytes[body_start] != b'\n' {
        body_start += 1;
    }
    body_start += 1;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err("first line must be `ply`".into());
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in lines.enumerate() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, _] => format = Some(f.to_string()),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| format!("header line {}: bad element count {count:?}", n + 2))?,
                properties: Vec::new(),
            }),
            ["property", "list", c, t, _] => {
                let (c, t) = (Scalar::parse(c), Scalar::parse(t));
                let (Some(c), Some(t), Some(e)) = (c, t, elements.last_mut()) else {
                    return Err(format!("header line {}: bad list property {line:?}", n + 2));
                };
                e.properties.push(Property::List(c, t));
            }
            ["property", t, name] => {
                let (Some(t), Some(e)) = (Scalar::parse(t), elements.last_mut()) else {
                    return Err(format!("header line {}: bad property {line:?}", n + 2));
                };
                e.properties.push(Property::Scalar(name.to_string(), t));
            }
            _ => return Err(format!("header line {}: cannot read {line:?}", n + 2)),
        }
    }
    let vertex_index = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or("no vertex element")?;
    let axis = |name: &str| {
        elements[vertex_index]
            .properties
            .iter()
            .position(|p| matches!(p, Property::Scalar(n, _) if n == name))
            .ok_or(format!("vertex has no `{name}` property"))
    };
    let (ix, iy, iz) = (axis("x")?, axis("y")?, axis("z")?);
    let body = &bytes[body_start.min(bytes.len())..];
    let mut points = Vec::with_capacity(elements[vertex_index].count);
    match format.as_deref() {
        Some("ascii") => {
            // One element per line, as the format defines it: a row with more or fewer values
            // than the header declares, or rows beyond its counts, are errors naming the line.
            let text = std::str::from_utf8(body).map_err(|_| "ASCII body is not text")?;
            let first_line = header.lines().count() + 2;
            let mut rows = text
                .lines()
                .enumerate()
                .map(|(i, l)| (first_line + i, l))
                .filter(|(_, l)| !l.trim().is_empty());
            for (ei, e) in elements.iter().enumerate() {
                for row in 0..e.count {
                    let Some((line_no, line)) = rows.next() else {
                        return Err(format!(
                            "the file ends at {} {row} of the {} its header declares",
                            e.name, e.count
                        ));
                    };
                    let mut tokens = line.split_whitespace();
                    let mut next = || -> Result<f64, String> {
                        let t = tokens.next().ok_or(format!(
                            "line {line_no} ({} {row}): fewer values than the header declares",
                            e.name
                        ))?;
                        t.parse::<f64>().map_err(|_| {
                            format!("line {line_no} ({} {row}): {t:?} is not a number", e.name)
                        })
                    };
                    let mut values = Vec::with_capacity(e.properties.len());
                    for p in &e.properties {
                        match p {
                            Property::Scalar(..) => values.push(next()?),
                            Property::List(..) => {
                                let n = next()?;
                                if !(n >= 0.0 && n.fract() == 0.0) {
                                    return Err(format!(
                                        "line {line_no} ({} {row}): list length {n} is not a count",
                                        e.name
                                    ));
                                }
                                for _ in 0..n as usize {
                                    next()?;
                                }
                                values.push(0.0);
                            }
                        }
                    }
                    if tokens.next().is_some() {
                        return Err(format!(
                            "line {line_no} ({} {row}): more values than the header declares ({})",
                            e.name,
                            e.properties.len()
                        ));
                    }
                    if ei == vertex_index {
                        points.push(Point3::new(values[ix], values[iy], values[iz]) * scale);
                    }
                }
            }
            if let Some((line_no, _)) = rows.next() {
                return Err(format!(
                    "line {line_no}: data beyond the element counts the header declares"
                ));
            }
        }
        Some("binary_little_endian") => {
            let mut at = 0usize;
            let take = |at: &mut usize, n: usize| -> Result<&[u8], String> {
                let s = body.get(*at..*at + n).ok_or("binary body ends early")?;
                *at += n;
                Ok(s)
            };
            for (ei, e) in elements.iter().enumerate() {
                for _ in 0..e.count {
                    let mut xyz = [0.0; 3];
                    for (pi, p) in e.properties.iter().enumerate() {
                        match p {
                            Property::Scalar(_, t) => {
                                let v = t.read(take(&mut at, t.size())?);
                                if ei == vertex_index {
                                    if pi == ix {
                                        xyz[0] = v;
                                    } else if pi == iy {
                                        xyz[1] = v;
                                    } else if pi == iz {
                                        xyz[2] = v;
                                    }
                                }
                            }
                            Property::List(c, t) => {
                                let n = c.read(take(&mut at, c.size())?) as usize;
                                take(&mut at, n * t.size())?;
                            }
                        }
                    }
                    if ei == vertex_index {
                        points.push(Point3::new(xyz[0], xyz[1], xyz[2]) * scale);
                    }
                }
            }
            if at < body.len() {
                return Err(format!(
                    "{} bytes beyond the element counts the header declares",
                    body.len() - at
                ));
            }
        }
        Some(other) => {
            return Err(format!(
                "format {other} is not supported (ascii, binary_little_endian)"
            ));
        }
        None => return Err("no format line".into()),
    }
    if let Some(i) = points
        .iter()
        .position(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        return Err(format!("vertex {i} is not finite"));
    }
    Ok(points)
}

/// Writes points as binary little-endian PLY (float x, y, z), in metres.
pub fn write(path: &Path, points: &[Point3<f64>]) -> std::io::Result<()> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment softjig grader\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        points.len()
    )
    .into_bytes();
    for p in points {
        for v in [p.x, p.y, p.z] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
    }
    std::fs::write(path, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";

    #[test]
    fn an_ascii_row_must_hold_what_the_header_declares_and_no_more() {
        let ok = parse(format!("{HEAD}0 0 0\n1 2 3\n").as_bytes(), 1.0).expect("parses");
        assert_eq!(
            ok,
            vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 2.0, 3.0)]
        );
        let cases = [
            (
                format!("{HEAD}0 0 0 1\n1 2 3 1\n"),
                "line 8 (vertex 0): more values",
            ),
            (
                format!("{HEAD}0 0\n1 2 3\n"),
                "line 8 (vertex 0): fewer values",
            ),
            (
                format!("{HEAD}0 0 0\n1 2 3\n4 5 6\n"),
                "line 10: data beyond",
            ),
            (format!("{HEAD}0 0 0\n"), "ends at vertex 1 of the 2"),
            (
                format!("{HEAD}0 0 0\n1 x 3\n"),
                "line 9 (vertex 1): \"x\" is not a number",
            ),
        ];
        for (text, wanted) in cases {
            let err = parse(text.as_bytes(), 1.0).expect_err(&text);
            assert!(err.contains(wanted), "{text:?}: {err}");
        }
    }

    #[test]
    fn a_binary_body_longer_than_the_header_declares_is_an_error() {
        let dir = std::env::temp_dir().join(format!("sj-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("two.ply");
        write(
            &path,
            &[Point3::new(1.0, 2.0, 3.0), Point3::new(4.0, 5.0, 6.0)],
        )
        .unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        assert_eq!(parse(&bytes, 1.0).unwrap().len(), 2);
        bytes.extend_from_slice(&[0u8; 12]);
        let err = parse(&bytes, 1.0).expect_err("extra bytes");
        assert!(err.contains("12 bytes beyond"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
