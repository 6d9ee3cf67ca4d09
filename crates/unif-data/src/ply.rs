//! PLY reading and writing: ASCII, binary little-endian (and, for reading,
//! big-endian); vertices with optional normals (`nx ny nz`) and RGB colours
//! (`red green blue`: integer types as 0–255, `float`/`double` as 0–1,
//! scaled by 255, unless some value passes 1: then as 0–255), optional
//! faces (polygons are fan-triangulated). Other elements and properties are
//! read and ignored. Data after the declared elements is an error (the
//! counts or the columns are wrong); only whitespace may follow in ASCII,
//! and at most one newline (`\n` or `\r\n`) in binary.

use std::io::Write;
use std::path::Path;

use glam::Vec3;

use crate::error::DataError;
use crate::input::limits::{MAX_PLY_ELEMENT_COUNT, MAX_PLY_LIST_LEN};
use unif_mesh::Mesh;
use unif_mesh::mesh::InvalidMesh;

/// Encoding of a PLY file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// `format ascii 1.0`.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
    /// `format binary_big_endian 1.0`.
    BinaryBigEndian,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// Reads a PLY file.
pub fn read_ply(path: &Path) -> Result<Mesh, DataError> {
    let bytes =
        crate::input::read_bytes(path, crate::input::limits::MAX_MESH_FILE_BYTES, "PLY file")?;
    parse_ply(&bytes, path)
}

/// Parses PLY bytes; `path` only names the source in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<Mesh, DataError> {
    let bad = |m: String| DataError::malformed(path, "PLY", m);
    // Header: lines up to "end_header\n".
    let marker = b"end_header";
    let end = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .ok_or_else(|| bad("no end_header (truncated or not a PLY file)".into()))?;
    let mut body_start = end + marker.len();
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) != Some(&b'\n') {
        return Err(bad("end_header is not followed by a newline".into()));
    }
    body_start += 1;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("header is not UTF-8".into()))?;
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(bad("does not start with 'ply'".into()));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let tok: Vec<&str> = line.split_whitespace().collect();
        match tok.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                format = Some(match tok.get(1).copied() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::BinaryLittleEndian,
                    Some("binary_big_endian") => PlyFormat::BinaryBigEndian,
                    other => return Err(bad(format!("unknown format {other:?}"))),
                })
            }
            Some("element") => {
                if tok.len() != 3 {
                    return Err(bad(format!("bad element line '{line}'")));
                }
                let count = tok[2]
                    .parse::<usize>()
                    .map_err(|_| bad(format!("bad element count in '{line}'")))?;
                elements.push(Element {
                    name: tok[1].to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad(format!("property before any element: '{line}'")))?;
                let prop = if tok.get(1) == Some(&"list") {
                    if tok.len() != 5 {
                        return Err(bad(format!("bad list property '{line}'")));
                    }
                    let c = Scalar::parse(tok[2])
                        .ok_or_else(|| bad(format!("unknown type in '{line}'")))?;
                    let i = Scalar::parse(tok[3])
                        .ok_or_else(|| bad(format!("unknown type in '{line}'")))?;
                    if !c.is_integer() {
                        return Err(bad(format!("list count type must be an integer: '{line}'")));
                    }
                    Property::List(tok[4].to_string(), c, i)
                } else {
                    if tok.len() != 3 {
                        return Err(bad(format!("bad property '{line}'")));
                    }
                    let t = Scalar::parse(tok[1])
                        .ok_or_else(|| bad(format!("unknown type in '{line}'")))?;
                    Property::Scalar(tok[2].to_string(), t)
                };
                let name = match &prop {
                    Property::Scalar(n, _) | Property::List(n, _, _) => n,
                };
                let repeated = el.properties.iter().any(
                    |p| matches!(p, Property::Scalar(n, _) | Property::List(n, _, _) if n == name),
                );
                if repeated {
                    return Err(bad(format!(
                        "element '{}' has two properties named '{name}'",
                        el.name
                    )));
                }
                el.properties.push(prop);
            }
            Some(other) => return Err(bad(format!("unknown header keyword '{other}'"))),
        }
    }
    let format = format.ok_or_else(|| bad("no format line".into()))?;
    let body = &bytes[body_start..];
    let mut reader: Box<dyn ValueReader> = match format {
        PlyFormat::Ascii => Box::new(AsciiReader::new(body)),
        PlyFormat::BinaryLittleEndian => Box::new(BinaryReader {
            data: body,
            pos: 0,
            little: true,
        }),
        PlyFormat::BinaryBigEndian => Box::new(BinaryReader {
            data: body,
            pos: 0,
            little: false,
        }),
    };

    for el in &elements {
        // Every item of an element with properties takes at least one byte
        // of the body (binary) or two (ASCII: a token and a separator), so a
        // count above the body size is false; refuse it before looping.
        // (as u64: on 32-bit targets the limit is usize::MAX itself)
        if el.count as u64 > MAX_PLY_ELEMENT_COUNT as u64 {
            return Err(bad(format!(
                "element '{}' declares {} items, more than the limit of \
                 {MAX_PLY_ELEMENT_COUNT} (see docs/limits.md)",
                el.name, el.count
            )));
        }
        if !el.properties.is_empty() && el.count > body.len() {
            return Err(bad(format!(
                "element '{}' declares {} items but the body has only {} bytes (truncated?)",
                el.name,
                el.count,
                body.len()
            )));
        }
    }
    // A second vertex (or face) element would be read as more of the first:
    // face indices could not tell which block they name.
    for name in ["vertex", "face"] {
        let n = elements.iter().filter(|e| e.name == name).count();
        if n > 1 {
            return Err(bad(format!(
                "{n} 'element {name}' blocks in the header (one is read; merge them)"
            )));
        }
    }
    let mut mesh = Mesh::default();
    let mut saw_vertex = false;
    for el in &elements {
        if el.properties.is_empty() && el.name != "vertex" {
            // Nothing to read, whatever the count.
            continue;
        }
        let prop_index = |n: &str| {
            el.properties
                .iter()
                .position(|p| matches!(p, Property::Scalar(name, _) if name == n))
        };
        // Do not trust the count for preallocation (a fuzzed header may claim 2^60).
        let cap = el.count.min(body.len() + 1);
        match el.name.as_str() {
            "vertex" => {
                saw_vertex = true;
                let xyz = ["x", "y", "z"].map(prop_index);
                let [Some(ix), Some(iy), Some(iz)] = xyz else {
                    return Err(bad("vertex element lacks x, y or z".into()));
                };
                let nrm = ["nx", "ny", "nz"].map(prop_index);
                let rgb = ["red", "green", "blue"].map(prop_index);
                let has_n = nrm.iter().all(Option::is_some);
                let has_c = rgb.iter().all(Option::is_some);
                // Part of a triple would be dropped without a word.
                for (names, found) in [
                    ("nx, ny, nz", nrm.iter().filter(|i| i.is_some()).count()),
                    (
                        "red, green, blue",
                        rgb.iter().filter(|i| i.is_some()).count(),
                    ),
                ] {
                    if found != 0 && found != 3 {
                        return Err(bad(format!(
                            "vertex element has {found} of the properties {names}: all three or none"
                        )));
                    }
                }
                // PLY convention: float colours are in [0, 1]; some writers
                // put 0–255 in floats, so they are scaled only when every
                // float colour value is at most 1 (decided after the rows).
                let float_colour = rgb.map(|i| {
                    matches!(i.map(|i| &el.properties[i]), Some(Property::Scalar(_, t)) if !t.is_integer())
                });
                let mut raw_colours: Vec<[f64; 3]> =
                    Vec::with_capacity(if has_c { cap } else { 0 });
                let mut normals = Vec::with_capacity(if has_n { cap } else { 0 });
                mesh.positions.reserve(cap);
                let mut row = vec![0f64; el.properties.len()];
                for v in 0..el.count {
                    for (k, p) in el.properties.iter().enumerate() {
                        row[k] = match p {
                            Property::Scalar(_, t) => reader.value(*t),
                            Property::List(_, c, t) => reader.count(*c).and_then(|n| {
                                (0..n).try_for_each(|_| reader.value(*t).map(|_| ()))?;
                                Ok(0.0)
                            }),
                        }
                        .map_err(|m| bad(format!("vertex {v}: {m}")))?;
                    }
                    mesh.positions
                        .push(Vec3::new(row[ix] as f32, row[iy] as f32, row[iz] as f32));
                    if has_n {
                        let [a, b, c] =
                            nrm.map(|i| row[i.expect("all three normal columns exist")] as f32);
                        normals.push(Vec3::new(a, b, c));
                    }
                    if has_c {
                        raw_colours
                            .push(rgb.map(|i| row[i.expect("all three colour columns exist")]));
                    }
                }
                if has_c {
                    let unit = raw_colours
                        .iter()
                        .flat_map(|c| (0..3).filter(|&k| float_colour[k]).map(move |k| c[k]))
                        .all(|v| v <= 1.0);
                    let scale = float_colour.map(|f| if f && unit { 255.0 } else { 1.0 });
                    mesh.colors = Some(
                        raw_colours
                            .iter()
                            .map(|c| {
                                [0, 1, 2].map(|k| (c[k] * scale[k]).round().clamp(0.0, 255.0) as u8)
                            })
                            .collect(),
                    );
                }
                if has_n {
                    mesh.normals = Some(normals);
                }
            }
            "face" => {
                let list = el.properties.iter().position(|p| {
                    matches!(p, Property::List(name, _, _) if name == "vertex_indices" || name == "vertex_index")
                });
                let Some(list) = list else {
                    return Err(bad("face element lacks a vertex_indices list".into()));
                };
                mesh.triangles.reserve(cap);
                let mut poly = Vec::new();
                for f in 0..el.count {
                    for (k, p) in el.properties.iter().enumerate() {
                        match p {
                            Property::Scalar(_, t) => {
                                reader
                                    .value(*t)
                                    .map_err(|m| bad(format!("face {f}: {m}")))?;
                            }
                            Property::List(_, c, t) => {
                                let n = reader
                                    .count(*c)
                                    .map_err(|m| bad(format!("face {f}: {m}")))?;
                                poly.clear();
                                for _ in 0..n {
                                    let i = reader
                                        .value(*t)
                                        .map_err(|m| bad(format!("face {f}: {m}")))?;
                                    if k == list {
                                        if i < 0.0 || i.fract() != 0.0 || i > u32::MAX as f64 {
                                            return Err(bad(format!(
                                                "face {f}: bad vertex index {i}"
                                            )));
                                        }
                                        poly.push(i as u32);
                                    }
                                }
                                if k == list {
                                    if poly.len() < 3 {
                                        return Err(bad(format!(
                                            "face {f} has {} vertices",
                                            poly.len()
                                        )));
                                    }
                                    for w in 1..poly.len() - 1 {
                                        mesh.triangles.push([poly[0], poly[w], poly[w + 1]]);
                                    }
                                }
                            }
                        }
                    }
                }
            }
            _ => {
                for i in 0..el.count {
                    for p in &el.properties {
                        let r = match p {
                            Property::Scalar(_, t) => reader.value(*t).map(|_| ()),
                            Property::List(_, c, t) => reader.count(*c).and_then(|n| {
                                (0..n).try_for_each(|_| reader.value(*t).map(|_| ()))
                            }),
                        };
                        r.map_err(|m| bad(format!("{} {i}: {m}", el.name)))?;
                    }
                }
            }
        }
    }
    if !saw_vertex {
        return Err(bad("no vertex element".into()));
    }
    if let Some(left) = reader.leftover() {
        let counts: Vec<String> = elements
            .iter()
            .map(|e| format!("{} {}", e.name, e.count))
            .collect();
        return Err(bad(format!(
            "{left} after the declared elements ({}): the header's counts or \
             properties do not match the data",
            counts.join(", ")
        )));
    }
    mesh.validate().map_err(|m| bad(m.0))?;
    Ok(mesh)
}

trait ValueReader {
    fn value(&mut self, t: Scalar) -> Result<f64, String>;
    /// What is left after the last value read, in words; `None` when only
    /// what the format allows at the end (see the module docs) is left.
    fn leftover(&mut self) -> Option<String>;
    fn count(&mut self, t: Scalar) -> Result<usize, String> {
        let n = self.value(t)?;
        if n < 0.0 || n.fract() != 0.0 {
            return Err(format!("bad list length {n}"));
        }
        if n > MAX_PLY_LIST_LEN as f64 {
            return Err(format!(
                "list length {n} is more than the limit of {MAX_PLY_LIST_LEN} (see docs/limits.md)"
            ));
        }
        Ok(n as usize)
    }
}

struct AsciiReader<'a> {
    tokens: std::str::SplitAsciiWhitespace<'a>,
    ok: bool,
}

impl<'a> AsciiReader<'a> {
    fn new(body: &'a [u8]) -> Self {
        match std::str::from_utf8(body) {
            Ok(s) => Self {
                tokens: s.split_ascii_whitespace(),
                ok: true,
            },
            Err(_) => Self {
                tokens: "".split_ascii_whitespace(),
                ok: false,
            },
        }
    }
}

impl ValueReader for AsciiReader<'_> {
    fn value(&mut self, t: Scalar) -> Result<f64, String> {
        if !self.ok {
            return Err("ASCII body is not UTF-8".into());
        }
        let tok = self
            .tokens
            .next()
            .ok_or("unexpected end of data (truncated)")?;
        let v: f64 = tok
            .parse()
            .map_err(|_| format!("cannot parse '{tok}' as a number"))?;
        if t.is_integer() && v.fract() != 0.0 {
            return Err(format!("'{tok}' is not an integer"));
        }
        Ok(v)
    }

    fn leftover(&mut self) -> Option<String> {
        if !self.ok {
            return Some("a body that is not UTF-8 text".into());
        }
        let first = self.tokens.next()?;
        let more = self.tokens.by_ref().count();
        Some(format!(
            "{} more value{} ('{}'{})",
            more + 1,
            if more == 0 { "" } else { "s" },
            first.chars().take(40).collect::<String>(),
            if more == 0 { "" } else { ", ..." }
        ))
    }
}

struct BinaryReader<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl ValueReader for BinaryReader<'_> {
    fn value(&mut self, t: Scalar) -> Result<f64, String> {
        let n = t.size();
        let b = self
            .data
            .get(self.pos..self.pos + n)
            .ok_or("unexpected end of data (truncated)")?;
        self.pos += n;
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(b);
        if !self.little {
            a[..n].reverse();
        }
        Ok(match t {
            Scalar::I8 => a[0] as i8 as f64,
            Scalar::U8 => a[0] as f64,
            Scalar::I16 => i16::from_le_bytes([a[0], a[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([a[0], a[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(a),
        })
    }

    fn leftover(&mut self) -> Option<String> {
        let rest = self.data.get(self.pos..).unwrap_or_default();
        if matches!(rest, b"" | b"\n" | b"\r\n") {
            return None;
        }
        Some(format!("{} more bytes", rest.len()))
    }
}

/// Writes a mesh as PLY: vertices as float x y z, then `nx ny nz` (float)
/// when it has normals, `red green blue` (uchar) when it has colours, and a
/// `face` element (`list uchar int vertex_indices`) when it has faces.
pub fn write_ply(path: &Path, mesh: &Mesh, format: PlyFormat) -> Result<(), DataError> {
    let bytes = encode_ply(mesh, format).map_err(|source| DataError::InvalidMesh {
        path: path.to_path_buf(),
        source,
    })?;
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

/// Encodes a mesh as PLY bytes (see [`write_ply`]).
pub fn encode_ply(mesh: &Mesh, format: PlyFormat) -> Result<Vec<u8>, InvalidMesh> {
    mesh.validate()?;
    let mut out = Vec::new();
    let fmt = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::BinaryBigEndian => "binary_big_endian",
    };
    let w = |out: &mut Vec<u8>, s: &str| out.extend_from_slice(s.as_bytes());
    w(
        &mut out,
        &format!("ply\nformat {fmt} 1.0\ncomment written by unif-data\n"),
    );
    w(
        &mut out,
        &format!("element vertex {}\n", mesh.positions.len()),
    );
    w(
        &mut out,
        "property float x\nproperty float y\nproperty float z\n",
    );
    if mesh.normals.is_some() {
        w(
            &mut out,
            "property float nx\nproperty float ny\nproperty float nz\n",
        );
    }
    if mesh.colors.is_some() {
        w(
            &mut out,
            "property uchar red\nproperty uchar green\nproperty uchar blue\n",
        );
    }
    if !mesh.triangles.is_empty() {
        w(
            &mut out,
            &format!("element face {}\n", mesh.triangles.len()),
        );
        w(&mut out, "property list uchar int vertex_indices\n");
    }
    w(&mut out, "end_header\n");
    let f32b = |out: &mut Vec<u8>, x: f32| match format {
        PlyFormat::BinaryBigEndian => out.extend_from_slice(&x.to_be_bytes()),
        _ => out.extend_from_slice(&x.to_le_bytes()),
    };
    let i32b = |out: &mut Vec<u8>, x: i32| match format {
        PlyFormat::BinaryBigEndian => out.extend_from_slice(&x.to_be_bytes()),
        _ => out.extend_from_slice(&x.to_le_bytes()),
    };
    for (i, v) in mesh.positions.iter().enumerate() {
        let n = mesh.normals.as_ref().map(|n| n[i]);
        let c = mesh.colors.as_ref().map(|c| c[i]);
        if format == PlyFormat::Ascii {
            // `{}` on f32 prints the shortest string that parses back exactly.
            let mut line = format!("{} {} {}", v.x, v.y, v.z);
            if let Some(n) = n {
                line += &format!(" {} {} {}", n.x, n.y, n.z);
            }
            if let Some(c) = c {
                line += &format!(" {} {} {}", c[0], c[1], c[2]);
            }
            line.push('\n');
            w(&mut out, &line);
        } else {
            for x in v.to_array() {
                f32b(&mut out, x);
            }
            if let Some(n) = n {
                for x in n.to_array() {
                    f32b(&mut out, x);
                }
            }
            if let Some(c) = c {
                out.extend_from_slice(&c);
            }
        }
    }
    for f in &mesh.triangles {
        if format == PlyFormat::Ascii {
            w(&mut out, &format!("3 {} {} {}\n", f[0], f[1], f[2]));
        } else {
            out.push(3);
            for &i in f {
                i32b(&mut out, i as i32);
            }
        }
    }
    Ok(out)
}

/// Writes PLY to any writer (for callers that stream, e.g. the GPU mesher).
pub fn write_ply_to(mut writer: impl Write, mesh: &Mesh, format: PlyFormat) -> std::io::Result<()> {
    let bytes = encode_ply(mesh, format).map_err(std::io::Error::other)?;
    writer.write_all(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_mesh::mesh::test_meshes::centred_cube as cube;

    fn p() -> &'static Path {
        Path::new("test.ply")
    }

    fn full_cube() -> Mesh {
        let mut m = cube();
        m.normals = Some(m.vertex_normals());
        m.colors = Some((0..8).map(|i| [i as u8 * 30, 255 - i as u8, 7]).collect());
        m
    }

    #[test]
    fn round_trips_in_every_format_and_combination() {
        for format in [
            PlyFormat::Ascii,
            PlyFormat::BinaryLittleEndian,
            PlyFormat::BinaryBigEndian,
        ] {
            for (normals, colors, faces) in [
                (true, true, true),
                (false, false, false),
                (true, false, true),
                (false, true, false),
            ] {
                let mut m = full_cube();
                if !normals {
                    m.normals = None;
                }
                if !colors {
                    m.colors = None;
                }
                if !faces {
                    m.triangles.clear();
                }
                let bytes = encode_ply(&m, format).unwrap();
                let back = parse_ply(&bytes, p()).unwrap();
                assert_eq!(back, m, "{format:?} n={normals} c={colors} f={faces}");
            }
        }
    }

    #[test]
    fn ascii_round_trip_is_bit_exact_for_awkward_floats() {
        let m = Mesh::new(
            vec![
                Vec3::new(0.1, -1.0e-7, 123456.79),
                Vec3::new(f32::MIN_POSITIVE, 1.0 / 3.0, -0.0),
            ],
            vec![],
        );
        let back = parse_ply(&encode_ply(&m, PlyFormat::Ascii).unwrap(), p()).unwrap();
        assert_eq!(back.positions, m.positions);
    }

    #[test]
    fn reads_quads_doubles_and_extra_elements() {
        let text = "ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nproperty float confidence\nelement face 1\nproperty uchar flags\nproperty list uchar uint vertex_index\nelement edge 1\nproperty int a\nproperty int b\nend_header\n0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n9 4 0 1 2 3\n0 1\n";
        let m = parse_ply(text.as_bytes(), p()).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert!(m.normals.is_none());
    }

    #[test]
    fn bad_input_is_an_error_naming_the_problem() {
        let good = encode_ply(&full_cube(), PlyFormat::BinaryLittleEndian).unwrap();
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (good[..good.len() - 5].to_vec(), "truncated"),
            (b"plx\nformat ascii 1.0\nend_header\n".to_vec(), "does not start"),
            (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n".to_vec(), "end_header"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n".to_vec(), "lacks x, y or z"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 5 2 3\n".to_vec(), "two properties named 'x'"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nend_header\n1 2 3 1\n".to_vec(), "1 of the properties nx, ny, nz"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 abc\n".to_vec(), "cannot parse"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n1 2 3\n3 0 0 5\n".to_vec(), "vertex 5"),
            (b"ply\nformat binary_middle_endian 1.0\nend_header\n".to_vec(), "unknown format"),
            (b"ply\nformat ascii 1.0\nelement vertex 99999999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n".to_vec(), "more than the limit"),
            (b"ply\nformat ascii 1.0\nelement vertex 99999\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n".to_vec(), "truncated"),
        ];
        for (bytes, want) in cases {
            let err = parse_ply(&bytes, Path::new("scan_7.ply"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("scan_7.ply") && err.contains(want),
                "{err} (wanted '{want}')"
            );
        }
    }

    #[test]
    fn data_after_the_declared_elements_is_an_error() {
        let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
        let rows = "0 0 0\n1 0 0\n0 1 0\n";
        // Trailing whitespace is fine.
        let m = parse_ply(format!("{head}{rows} \n\n\t").as_bytes(), p()).unwrap();
        assert_eq!(m.positions.len(), 3);
        for (body, want) in [
            (format!("{rows}0 0 1\n1 1 1\n"), "6 more values ('0', ...)"),
            // An extra column: rows read misaligned, three values left over.
            ("0 0 0 9\n1 0 0 9\n0 1 0 9\n".to_string(), "3 more values"),
            (format!("{rows}x"), "1 more value ('x')"),
        ] {
            let err = parse_ply(format!("{head}{body}").as_bytes(), Path::new("scan_7.ply"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("scan_7.ply") && err.contains(want) && err.contains("vertex 3"),
                "{err} (wanted '{want}')"
            );
        }
        let mut bad_utf8 = format!("{head}{rows}").into_bytes();
        bad_utf8.extend_from_slice(&[0xff, 0xfe]);
        let err = parse_ply(&bad_utf8, p()).unwrap_err().to_string();
        assert!(err.contains("not UTF-8"), "{err}");
        for format in [PlyFormat::BinaryLittleEndian, PlyFormat::BinaryBigEndian] {
            let good = encode_ply(&full_cube(), format).unwrap();
            for tail in [&b"\n"[..], b"\r\n"] {
                let bytes = [&good[..], tail].concat();
                assert_eq!(parse_ply(&bytes, p()).unwrap(), full_cube(), "{format:?}");
            }
            for (tail, want) in [
                (&b"\n\n"[..], "2 more bytes"),
                (&[0u8; 15][..], "15 more bytes"),
            ] {
                let bytes = [&good[..], tail].concat();
                let err = parse_ply(&bytes, Path::new("scan_7.ply"))
                    .unwrap_err()
                    .to_string();
                assert!(
                    err.contains("scan_7.ply") && err.contains(want) && err.contains("face 12"),
                    "{err} (wanted '{want}')"
                );
            }
        }
    }

    #[test]
    fn float_colours_are_scaled_from_0_1_and_integer_colours_kept() {
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty float red\nproperty double green\nproperty uchar blue\nend_header\n0 0 0 0.5 0.9 200\n1 1 1 1.0 0.0 7\n";
        let m = parse_ply(text.as_bytes(), p()).unwrap();
        assert_eq!(m.colors, Some(vec![[128, 230, 200], [255, 0, 7]]));
        // Float colours that pass 1 were written as 0–255: kept as they are.
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty float red\nproperty float green\nproperty float blue\nend_header\n0 0 0 128 0.5 255\n1 1 1 1 30 7\n";
        let m = parse_ply(text.as_bytes(), p()).unwrap();
        assert_eq!(m.colors, Some(vec![[128, 1, 255], [1, 30, 7]]));
    }

    #[test]
    fn a_second_vertex_or_face_element_is_refused() {
        for (el, body) in [
            (
                "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n",
                "1 1 1\n",
            ),
            (
                "element face 0\nproperty list uchar int vertex_indices\n",
                "",
            ),
        ] {
            let text = format!(
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                 property float z\nelement face 0\nproperty list uchar int vertex_indices\n{el}\
                 end_header\n0 0 0\n{body}"
            );
            let e = parse_ply(text.as_bytes(), p()).unwrap_err().to_string();
            assert!(e.contains("2 'element"), "{e}");
        }
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = read_ply(Path::new("/nonexistent/dir/x.ply"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/dir/x.ply"), "{err}");
    }
}
