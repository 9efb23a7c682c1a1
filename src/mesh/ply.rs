//! Stanford PLY: ASCII and binary (either endianness), optionally gzip-compressed.
//!
//! The header is parsed in full so that any element or property, lists included,
//! can be skipped correctly; only `vertex` x/y/z and the `face` index list are
//! kept. The body is streamed: ASCII tokens are sliced out of a reused line
//! buffer, never allocated one by one, which keeps the 871K-triangle dragon fast.

use std::io::{self, BufRead, BufReader};
use std::path::Path;

use super::{fan, next_token, parse_num, show, MeshError, TriMesh};

/// Most elements reserved up front, so a lying header cannot exhaust memory.
const MAX_RESERVE: usize = 1 << 24;

#[derive(Clone, Copy, Debug, PartialEq)]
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
    fn from_name(name: &[u8]) -> Option<Self> {
        Some(match name {
            b"char" | b"int8" => Scalar::I8,
            b"uchar" | b"uint8" => Scalar::U8,
            b"short" | b"int16" => Scalar::I16,
            b"ushort" | b"uint16" => Scalar::U16,
            b"int" | b"int32" => Scalar::I32,
            b"uint" | b"uint32" => Scalar::U32,
            b"float" | b"float32" => Scalar::F32,
            b"double" | b"float64" => Scalar::F64,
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
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Property {
    name: Vec<u8>,
    kind: Kind,
}

#[derive(Debug)]
struct Element {
    name: Vec<u8>,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

struct Header {
    format: Format,
    elements: Vec<Element>,
    /// Lines taken by the header, so ASCII body lines are numbered from here.
    lines: usize,
    /// Bytes taken by the header, so binary offsets are file offsets.
    bytes: usize,
}

pub(super) fn load(path: &Path, gzip: bool) -> Result<TriMesh, MeshError> {
    let file = super::open(path)?;
    if gzip {
        let decoder = flate2::bufread::MultiGzDecoder::new(file);
        parse(BufReader::with_capacity(1 << 16, decoder), path)
    } else {
        parse(file, path)
    }
}

fn parse<R: BufRead>(mut reader: R, path: &Path) -> Result<TriMesh, MeshError> {
    let header = read_header(&mut reader, path)?;
    match header.format {
        Format::Ascii => {
            let mut values = Ascii {
                reader,
                line: Vec::new(),
                pos: 0,
                line_no: header.lines,
                starting: true,
            };
            read_body(&header, &mut values, path)
        }
        format => {
            let mut values = Binary {
                reader,
                big_endian: format == Format::BinaryBigEndian,
                offset: header.bytes,
            };
            read_body(&header, &mut values, path)
        }
    }
}

fn read_header(reader: &mut impl BufRead, path: &Path) -> Result<Header, MeshError> {
    let mut line = Vec::new();
    let mut header = Header {
        format: Format::Ascii,
        elements: Vec::new(),
        lines: 0,
        bytes: 0,
    };
    let mut have_format = false;
    loop {
        line.clear();
        let n = reader
            .read_until(b'\n', &mut line)
            .map_err(|e| MeshError::io(path, e))?;
        header.lines += 1;
        header.bytes += n;
        let err = |message: String| MeshError::parse(path, Some(header.lines), message);
        if n == 0 {
            return Err(err("end of file inside the header".into()));
        }
        let mut pos = 0;
        let keyword = next_token(&line, &mut pos).unwrap_or_default();
        if header.lines == 1 {
            if keyword != b"ply" || next_token(&line, &mut pos).is_some() {
                return Err(err("not a PLY file (no \"ply\" magic line)".into()));
            }
            continue;
        }
        let mut word =
            |what: &str| next_token(&line, &mut pos).ok_or_else(|| err(format!("missing {what}")));
        match keyword {
            b"format" => {
                header.format = match word("format")? {
                    b"ascii" => Format::Ascii,
                    b"binary_little_endian" => Format::BinaryLittleEndian,
                    b"binary_big_endian" => Format::BinaryBigEndian,
                    other => return Err(err(format!("unknown format {}", show(other)))),
                };
                have_format = true;
            }
            b"comment" | b"obj_info" => {}
            b"element" => {
                let name = word("element name")?.to_vec();
                let count = word("element count")?;
                let count = parse_num(count)
                    .ok_or_else(|| err(format!("bad element count {}", show(count))))?;
                header.elements.push(Element {
                    name,
                    count,
                    properties: Vec::new(),
                });
            }
            b"property" => {
                let scalar = |name: &[u8]| {
                    Scalar::from_name(name)
                        .ok_or_else(|| err(format!("unknown property type {}", show(name))))
                };
                let ty = word("property type")?;
                let kind = if ty == b"list" {
                    let count = scalar(word("list count type")?)?;
                    let item = scalar(word("list item type")?)?;
                    Kind::List { count, item }
                } else {
                    Kind::Scalar(scalar(ty)?)
                };
                let name = word("property name")?.to_vec();
                let element = header
                    .elements
                    .last_mut()
                    .ok_or_else(|| err("property before any element".into()))?;
                element.properties.push(Property { name, kind });
            }
            b"end_header" => {
                if !have_format {
                    return Err(err("header has no format line".into()));
                }
                return Ok(header);
            }
            other => return Err(err(format!("unknown header line {}", show(other)))),
        }
    }
}

/// A read failure inside the body, given its location by the caller.
enum Fault {
    Io(io::Error),
    Bad(String),
}

impl From<io::Error> for Fault {
    fn from(e: io::Error) -> Self {
        if e.kind() == io::ErrorKind::UnexpectedEof {
            Fault::Bad("unexpected end of file".into())
        } else {
            Fault::Io(e)
        }
    }
}

/// The body's values in either encoding, read one property at a time.
trait Values {
    /// A coordinate, converted to f32.
    fn coord(&mut self, ty: Scalar) -> Result<f32, Fault>;
    /// An integral value (list count or index).
    fn int(&mut self, ty: Scalar) -> Result<i64, Fault>;
    fn skip(&mut self, ty: Scalar) -> Result<(), Fault>;
    /// Ends one element instance (in ASCII, its line must end there).
    fn end_element(&mut self) -> Result<(), Fault> {
        Ok(())
    }
    /// After the last element (in ASCII, only blank lines may follow).
    fn finish(&mut self, _path: &Path) -> Result<(), MeshError> {
        Ok(())
    }
    /// Builds the error for a fault in instance `index` of `element`.
    fn error(&self, path: &Path, element: &str, index: usize, fault: Fault) -> MeshError;
}

fn read_body(header: &Header, values: &mut impl Values, path: &Path) -> Result<TriMesh, MeshError> {
    let err = |message: &str| MeshError::parse(path, None, message);
    let vertex = header
        .elements
        .iter()
        .position(|e| e.name == b"vertex")
        .ok_or_else(|| err("no vertex element"))?;
    let vertex_count = header.elements[vertex].count;
    if vertex_count > u32::MAX as usize {
        return Err(err("more than 2^32 vertices"));
    }
    // For each vertex property, which coordinate it is, if any.
    let mut axes = Vec::new();
    for property in &header.elements[vertex].properties {
        let axis = match property.name.as_slice() {
            b"x" => Some(0),
            b"y" => Some(1),
            b"z" => Some(2),
            _ => None,
        };
        if axis.is_some() && matches!(property.kind, Kind::List { .. }) {
            return Err(err("vertex coordinate is a list property"));
        }
        axes.push(axis);
    }
    for axis in 0..3 {
        if !axes.contains(&Some(axis)) {
            return Err(err(&format!(
                "vertex element lacks {}",
                ["x", "y", "z"][axis]
            )));
        }
    }
    let face = header.elements.iter().position(|e| e.name == b"face");
    let indices = match face {
        Some(face) => Some(
            header.elements[face]
                .properties
                .iter()
                .position(|p| {
                    matches!(p.kind, Kind::List { .. })
                        && (p.name == b"vertex_indices" || p.name == b"vertex_index")
                })
                .ok_or_else(|| err("face element has no vertex_indices list"))?,
        ),
        None => None,
    };

    let mut mesh = TriMesh {
        positions: Vec::with_capacity(vertex_count.min(MAX_RESERVE)),
        triangles: Vec::new(),
    };
    if let Some(face) = face {
        mesh.triangles
            .reserve(header.elements[face].count.min(MAX_RESERVE));
    }
    let mut polygon = Vec::new();
    for (e, element) in header.elements.iter().enumerate() {
        // Nothing to read; also keeps a huge bogus count from spinning.
        if element.properties.is_empty() {
            continue;
        }
        let name = String::from_utf8_lossy(&element.name);
        for i in 0..element.count {
            let result = if e == vertex {
                read_vertex(values, element, &axes).map(|p| mesh.positions.push(p))
            } else if Some(e) == face {
                polygon.clear();
                read_face(values, element, indices, vertex_count, &mut polygon)
                    .map(|()| fan(&polygon, &mut mesh.triangles))
            } else {
                element
                    .properties
                    .iter()
                    .try_for_each(|p| skip(values, p.kind))
            };
            result
                .and_then(|()| values.end_element())
                .map_err(|fault| values.error(path, &name, i, fault))?;
        }
    }
    values.finish(path)?;
    Ok(mesh)
}

fn read_vertex(
    values: &mut impl Values,
    element: &Element,
    axes: &[Option<usize>],
) -> Result<[f32; 3], Fault> {
    let mut p = [0.0; 3];
    for (property, axis) in element.properties.iter().zip(axes) {
        match (property.kind, axis) {
            (Kind::Scalar(ty), Some(axis)) => p[*axis] = values.coord(ty)?,
            (kind, _) => skip(values, kind)?,
        }
    }
    Ok(p)
}

fn read_face(
    values: &mut impl Values,
    element: &Element,
    indices: Option<usize>,
    vertex_count: usize,
    polygon: &mut Vec<u32>,
) -> Result<(), Fault> {
    for (p, property) in element.properties.iter().enumerate() {
        match property.kind {
            Kind::List { count, item } if Some(p) == indices => {
                let n = list_len(values, count)?;
                if n < 3 {
                    return Err(Fault::Bad(format!("{n} vertices (at least 3 needed)")));
                }
                for _ in 0..n {
                    let index = values.int(item)?;
                    if !(0..vertex_count as i64).contains(&index) {
                        return Err(Fault::Bad(format!(
                            "index {index} out of range ({vertex_count} vertices)"
                        )));
                    }
                    polygon.push(index as u32);
                }
            }
            kind => skip(values, kind)?,
        }
    }
    Ok(())
}

fn list_len(values: &mut impl Values, ty: Scalar) -> Result<usize, Fault> {
    let n = values.int(ty)?;
    usize::try_from(n).map_err(|_| Fault::Bad(format!("negative list length {n}")))
}

fn skip(values: &mut impl Values, kind: Kind) -> Result<(), Fault> {
    match kind {
        Kind::Scalar(ty) => values.skip(ty),
        Kind::List { count, item } => {
            for _ in 0..list_len(values, count)? {
                values.skip(item)?;
            }
            Ok(())
        }
    }
}

/// Whitespace-separated ASCII values, one element instance per line (blank
/// lines between them are skipped); errors name the line of the token.
struct Ascii<R> {
    reader: R,
    line: Vec<u8>,
    pos: usize,
    line_no: usize,
    /// No value of the current element is read yet: the next starts a line.
    starting: bool,
}

impl<R: BufRead> Ascii<R> {
    fn token(&mut self) -> Result<&[u8], Fault> {
        loop {
            let mut pos = self.pos;
            if let Some(token) = next_token(&self.line, &mut pos) {
                let start = pos - token.len();
                self.pos = pos;
                self.starting = false;
                return Ok(&self.line[start..pos]);
            }
            if !self.starting {
                return Err(Fault::Bad(
                    "the line ends before the element's values".into(),
                ));
            }
            if !self.next_line()? {
                return Err(Fault::Bad("unexpected end of file".into()));
            }
        }
    }

    /// Reads the next line (`\r` before its `\n` is whitespace); `false`
    /// at the end of the file.
    fn next_line(&mut self) -> Result<bool, Fault> {
        self.line.clear();
        self.pos = 0;
        if self.reader.read_until(b'\n', &mut self.line)? == 0 {
            return Ok(false);
        }
        self.line_no += 1;
        Ok(true)
    }
}

impl<R: BufRead> Values for Ascii<R> {
    fn coord(&mut self, ty: Scalar) -> Result<f32, Fault> {
        if matches!(ty, Scalar::F32 | Scalar::F64) {
            let token = self.token()?;
            parse_num(token).ok_or_else(|| Fault::Bad(format!("bad number {}", show(token))))
        } else {
            Ok(self.int(ty)? as f32)
        }
    }

    fn int(&mut self, _ty: Scalar) -> Result<i64, Fault> {
        let token = self.token()?;
        parse_num(token).ok_or_else(|| Fault::Bad(format!("bad integer {}", show(token))))
    }

    fn skip(&mut self, _ty: Scalar) -> Result<(), Fault> {
        self.token().map(drop)
    }

    fn end_element(&mut self) -> Result<(), Fault> {
        let mut pos = self.pos;
        if let Some(extra) = next_token(&self.line, &mut pos) {
            return Err(Fault::Bad(format!(
                "more values on the line than the element has: {}",
                show(extra)
            )));
        }
        self.pos = self.line.len();
        self.starting = true;
        Ok(())
    }

    fn finish(&mut self, path: &Path) -> Result<(), MeshError> {
        loop {
            // NUL padding and a DOS end-of-file mark (^Z) are no data.
            for b in &mut self.line[self.pos..] {
                if *b == 0 || *b == 0x1a {
                    *b = b' ';
                }
            }
            let mut pos = self.pos;
            if let Some(extra) = next_token(&self.line, &mut pos) {
                return Err(MeshError::parse(
                    path,
                    Some(self.line_no),
                    format!("data after the last element: {}", show(extra)),
                ));
            }
            match self.next_line() {
                Ok(true) => {}
                Ok(false) => return Ok(()),
                Err(Fault::Io(e)) => return Err(MeshError::io(path, e)),
                Err(Fault::Bad(m)) => return Err(MeshError::parse(path, Some(self.line_no), m)),
            }
        }
    }

    fn error(&self, path: &Path, element: &str, index: usize, fault: Fault) -> MeshError {
        match fault {
            Fault::Io(e) => MeshError::io(path, e),
            Fault::Bad(message) => MeshError::parse(
                path,
                Some(self.line_no),
                format!("{element} {index}: {message}"),
            ),
        }
    }
}

/// Packed binary values; errors name the element index and the byte offset.
struct Binary<R> {
    reader: R,
    big_endian: bool,
    offset: usize,
}

impl<R: BufRead> Binary<R> {
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], Fault> {
        let mut buf = [0; N];
        self.reader.read_exact(&mut buf)?;
        self.offset += N;
        Ok(buf)
    }

    fn value(&mut self, ty: Scalar) -> Result<f64, Fault> {
        macro_rules! read {
            ($t:ty) => {{
                let b = self.bytes()?;
                f64::from(if self.big_endian {
                    <$t>::from_be_bytes(b)
                } else {
                    <$t>::from_le_bytes(b)
                })
            }};
        }
        Ok(match ty {
            Scalar::I8 => read!(i8),
            Scalar::U8 => read!(u8),
            Scalar::I16 => read!(i16),
            Scalar::U16 => read!(u16),
            Scalar::I32 => read!(i32),
            Scalar::U32 => read!(u32),
            Scalar::F32 => read!(f32),
            Scalar::F64 => read!(f64),
        })
    }
}

impl<R: BufRead> Values for Binary<R> {
    fn coord(&mut self, ty: Scalar) -> Result<f32, Fault> {
        // Every value except f64 converts to f64 exactly, so this rounds once.
        Ok(self.value(ty)? as f32)
    }

    fn int(&mut self, ty: Scalar) -> Result<i64, Fault> {
        let v = self.value(ty)?;
        if v.fract() == 0.0 && v.abs() < 9.0e15 {
            Ok(v as i64)
        } else {
            Err(Fault::Bad(format!(
                "non-integral value {v} where an integer is needed"
            )))
        }
    }

    fn skip(&mut self, ty: Scalar) -> Result<(), Fault> {
        let n = ty.size();
        let mut buf = [0; 8];
        self.reader.read_exact(&mut buf[..n])?;
        self.offset += n;
        Ok(())
    }

    fn error(&self, path: &Path, element: &str, index: usize, fault: Fault) -> MeshError {
        match fault {
            Fault::Io(e) => MeshError::io(path, e),
            Fault::Bad(message) => MeshError::parse(
                path,
                None,
                format!("{element} {index} (byte offset {}): {message}", self.offset),
            ),
        }
    }
}
