//! PLY meshes: a reader for the three encodings (ascii, binary little- and big-endian) and a
//! binary little-endian writer, both to and from [`TriMesh`].
//!
//! The reader takes vertex `x y z` (any numeric type), optional `nx ny nz`, optional
//! `red green blue` (8-bit, or 16-bit / float in [0, 1], converted to 8-bit), and a face
//! list `vertex_indices` (or `vertex_index`) with any integer count and index types;
//! polygons are split into triangle fans. A face property `label` (the part labels of
//! [`crate::label`]) is kept. Other elements and properties are skipped.
//!
//! ```no_run
//! let mesh = geom::ply::read(std::path::Path::new("mesh.ply"))?;
//! geom::ply::write(std::path::Path::new("copy.ply"), &mesh)?;
//! # Ok::<(), geom::MeshIoError>(())
//! ```

use crate::TriMesh;
use std::path::{Path, PathBuf};

/// What went wrong reading or writing a mesh file; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshIoError {
    /// The file could not be read or written.
    #[error("{}: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    /// The file was read but its content is wrong (bad header, truncated, bad index).
    #[error("{}: {msg}", path.display())]
    Invalid { path: PathBuf, msg: String },
    /// The extension is not one of the mesh formats the project reads.
    #[error("{}: unknown mesh format (expected a .ply or .obj file)", path.display())]
    UnknownFormat { path: PathBuf },
}

impl MeshIoError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        MeshIoError::Io { path: path.to_path_buf(), cause: source }
    }

    pub fn invalid(path: &Path, msg: impl Into<String>) -> Self {
        MeshIoError::Invalid { path: path.to_path_buf(), msg: msg.into() }
    }

    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            MeshIoError::Io { path, .. } | MeshIoError::Invalid { path, .. } | MeshIoError::UnknownFormat { path } => {
                path
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    LittleEndian,
    BigEndian,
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
    fn parse(s: &str) -> Option<Scalar> {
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

    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    /// `Some(count type)` for a list property.
    list: Option<Scalar>,
    ty: Scalar,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the body.
    body: usize,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, MeshIoError> {
    let bad = |msg: String| MeshIoError::invalid(path, format!("bad PLY header: {msg}"));
    if !bytes.starts_with(b"ply") {
        return Err(bad("the file does not start with 'ply'".into()));
    }
    let mut pos = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut line_no = 0;
    loop {
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(bad("no 'end_header' line (the file is truncated or not a PLY file)".into()));
        };
        let raw = &bytes[pos..pos + len];
        pos += len + 1;
        line_no += 1;
        let line =
            std::str::from_utf8(raw).map_err(|_| bad(format!("line {line_no} is not text")))?.trim_end_matches('\r');
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.first().copied() {
            None => continue,
            Some("ply") if line_no == 1 => {}
            Some("comment") | Some("obj_info") => {}
            Some("format") => {
                encoding = Some(match words.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::LittleEndian,
                    Some("binary_big_endian") => Encoding::BigEndian,
                    other => return Err(bad(format!("line {line_no}: unknown format {other:?}"))),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (words.get(1), words.get(2)) else {
                    return Err(bad(format!("line {line_no}: expected 'element <name> <count>'")));
                };
                let count = count
                    .parse::<usize>()
                    .map_err(|_| bad(format!("line {line_no}: element count '{count}' is not a number")))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let Some(el) = elements.last_mut() else {
                    return Err(bad(format!("line {line_no}: property before any element")));
                };
                let ty = |s: Option<&&str>| {
                    s.and_then(|s| Scalar::parse(s))
                        .ok_or_else(|| bad(format!("line {line_no}: unknown property type in '{line}'")))
                };
                let prop = if words.get(1) == Some(&"list") {
                    let count_ty = ty(words.get(2))?;
                    if count_ty.is_float() {
                        return Err(bad(format!("line {line_no}: a list count must be an integer type")));
                    }
                    let item_ty = ty(words.get(3))?;
                    let name =
                        words.get(4).ok_or_else(|| bad(format!("line {line_no}: list property without a name")))?;
                    Property { name: name.to_string(), list: Some(count_ty), ty: item_ty }
                } else {
                    let t = ty(words.get(1))?;
                    let name = words.get(2).ok_or_else(|| bad(format!("line {line_no}: property without a name")))?;
                    Property { name: name.to_string(), list: None, ty: t }
                };
                el.props.push(prop);
            }
            Some("end_header") => break,
            Some(other) => return Err(bad(format!("line {line_no}: unexpected keyword '{other}'"))),
        }
    }
    let encoding = encoding.ok_or_else(|| bad("no 'format' line".into()))?;
    Ok(Header { encoding, elements, body: pos })
}

/// Reads values from the body in any of the three encodings.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    encoding: Encoding,
}

impl<'a> Body<'a> {
    /// The next value as f64 (ascii tokens are parsed as numbers; binary by type), or
    /// why there is none: "truncated" when the data runs out, "not a number".
    #[inline]
    fn value(&mut self, ty: Scalar) -> Result<f64, &'static str> {
        match self.encoding {
            Encoding::Ascii => {
                let b = self.bytes;
                let mut i = self.pos;
                while i < b.len() && b[i].is_ascii_whitespace() {
                    i += 1;
                }
                let start = i;
                while i < b.len() && !b[i].is_ascii_whitespace() {
                    i += 1;
                }
                self.pos = i;
                if start == i {
                    return Err("truncated");
                }
                // A token with bytes that are not UTF-8 cannot be a number either.
                let tok = std::str::from_utf8(&b[start..i]).map_err(|_| "not a number")?;
                tok.parse::<f64>().map_err(|_| "not a number")
            }
            Encoding::LittleEndian | Encoding::BigEndian => {
                let n = ty.size();
                let Some(chunk) = self.bytes.get(self.pos..self.pos + n) else {
                    return Err("truncated");
                };
                self.pos += n;
                let le = self.encoding == Encoding::LittleEndian;
                macro_rules! num {
                    ($t:ty) => {{
                        let mut a = [0u8; std::mem::size_of::<$t>()];
                        a.copy_from_slice(chunk);
                        (if le { <$t>::from_le_bytes(a) } else { <$t>::from_be_bytes(a) }) as f64
                    }};
                }
                Ok(match ty {
                    Scalar::I8 => chunk[0] as i8 as f64,
                    Scalar::U8 => chunk[0] as f64,
                    Scalar::I16 => num!(i16),
                    Scalar::U16 => num!(u16),
                    Scalar::I32 => num!(i32),
                    Scalar::U32 => num!(u32),
                    Scalar::F32 => num!(f32),
                    Scalar::F64 => num!(f64),
                })
            }
        }
    }
}

/// Where a vertex property goes.
#[derive(Clone, Copy)]
enum VertexSlot {
    Pos(usize),
    Normal(usize),
    Color(usize, Scalar),
    Skip,
}

/// Reads a PLY mesh (ascii or binary).
pub fn read(path: &Path) -> Result<TriMesh, MeshIoError> {
    let bytes = std::fs::read(path).map_err(|e| MeshIoError::io(path, e))?;
    parse(&bytes, path)
}

/// Parses PLY bytes; `path` only names the source in errors.
pub fn parse(bytes: &[u8], path: &Path) -> Result<TriMesh, MeshIoError> {
    let header = parse_header(bytes, path)?;
    let mut body = Body { bytes, pos: header.body, encoding: header.encoding };
    let mut mesh = TriMesh::default();
    let mut have_vertices = false;
    let mut face_labels: Option<Vec<u8>> = None;
    for el in &header.elements {
        let read = ElementReader { el, path, cap: el.count.min(bytes.len()) };
        match el.name.as_str() {
            "vertex" if !have_vertices => {
                have_vertices = true;
                read.vertices(&mut body, &mut mesh)?;
            }
            "face" => {
                if let Some(labels) = read.faces(&mut body, &mut mesh.faces)? {
                    face_labels = Some(labels);
                }
            }
            _ => read.skip(&mut body)?,
        }
    }
    mesh.face_labels = face_labels;
    let nv = mesh.vertices.len() as u32;
    if let Some((i, f)) = mesh.faces.iter().enumerate().find(|(_, f)| f.iter().any(|&v| v >= nv)) {
        return Err(MeshIoError::invalid(
            path,
            format!(
                "triangle {i} refers to vertex {} but the file has {nv} vertices (index out of range)",
                f.iter().max().copied().unwrap_or(0)
            ),
        ));
    }
    Ok(mesh)
}

/// Reads one element of the body. Counts come from the file: reservations are capped by
/// the file's size so that a lying header cannot allocate gigabytes before the truncation
/// is noticed.
struct ElementReader<'a> {
    el: &'a Element,
    path: &'a Path,
    cap: usize,
}

impl ElementReader<'_> {
    fn err(&self, i: usize, what: &str) -> MeshIoError {
        let why = if what == "truncated" { "the file is truncated" } else { "a value is not a number" };
        MeshIoError::invalid(self.path, format!("{why} in element '{}' (item {i} of {})", self.el.name, self.el.count))
    }

    /// Positions, and normals and colours when the element has all three components.
    fn vertices(&self, body: &mut Body, mesh: &mut TriMesh) -> Result<(), MeshIoError> {
        let (el, path) = (self.el, self.path);
        let err = |i: usize, what: &str| self.err(i, what);
        let slot_of = |p: &Property| match p.name.as_str() {
            _ if p.list.is_some() => VertexSlot::Skip,
            "x" => VertexSlot::Pos(0),
            "y" => VertexSlot::Pos(1),
            "z" => VertexSlot::Pos(2),
            "nx" => VertexSlot::Normal(0),
            "ny" => VertexSlot::Normal(1),
            "nz" => VertexSlot::Normal(2),
            "red" | "r" | "diffuse_red" => VertexSlot::Color(0, p.ty),
            "green" | "g" | "diffuse_green" => VertexSlot::Color(1, p.ty),
            "blue" | "b" | "diffuse_blue" => VertexSlot::Color(2, p.ty),
            _ => VertexSlot::Skip,
        };
        let slots: Vec<VertexSlot> = el.props.iter().map(slot_of).collect();
        let has = |f: fn(&VertexSlot) -> Option<usize>| {
            let mut seen = [false; 3];
            for s in &slots {
                if let Some(k) = f(s) {
                    seen[k] = true;
                }
            }
            seen
        };
        if has(|s| if let VertexSlot::Pos(k) = s { Some(*k) } else { None }) != [true; 3] {
            return Err(MeshIoError::invalid(path, "bad PLY header: the vertex element lacks x, y or z"));
        }
        let with_normals = has(|s| if let VertexSlot::Normal(k) = s { Some(*k) } else { None }) == [true; 3];
        let with_colors = has(|s| if let VertexSlot::Color(k, _) = s { Some(*k) } else { None }) == [true; 3];
        let cap = self.cap;
        mesh.vertices.reserve(cap);
        let mut normals = Vec::with_capacity(if with_normals { cap } else { 0 });
        let mut colors = Vec::with_capacity(if with_colors { cap } else { 0 });
        for i in 0..el.count {
            let mut p = [0f32; 3];
            let mut n = [0f32; 3];
            let mut c = [0u8; 3];
            for (prop, slot) in el.props.iter().zip(&slots) {
                if let Some(count_ty) = prop.list {
                    skip_list(body, count_ty, prop.ty).map_err(|e| err(i, e))?;
                    continue;
                }
                let v = body.value(prop.ty).map_err(|e| err(i, e))?;
                match *slot {
                    VertexSlot::Pos(k) => p[k] = v as f32,
                    VertexSlot::Normal(k) => n[k] = v as f32,
                    VertexSlot::Color(k, ty) => c[k] = color_to_u8(v, ty),
                    VertexSlot::Skip => {}
                }
            }
            mesh.vertices.push(p);
            if with_normals {
                normals.push(n);
            }
            if with_colors {
                colors.push(c);
            }
        }
        mesh.normals = with_normals.then_some(normals);
        mesh.colors = with_colors.then_some(colors);
        Ok(())
    }

    /// Triangles (polygons fanned) into `faces`; their labels when the element has a
    /// `label` property.
    fn faces(&self, body: &mut Body, faces: &mut Vec<[u32; 3]>) -> Result<Option<Vec<u8>>, MeshIoError> {
        let (el, path) = (self.el, self.path);
        let err = |i: usize, what: &str| self.err(i, what);
        let index_prop =
            el.props.iter().position(|p| p.list.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index"));
        let Some(index_prop) = index_prop else {
            return Err(MeshIoError::invalid(path, "bad PLY header: the face element has no 'vertex_indices' list"));
        };
        if el.props[index_prop].ty.is_float() {
            return Err(MeshIoError::invalid(path, "bad PLY header: face vertex indices must be integers"));
        }
        let label_prop = el.props.iter().position(|p| p.list.is_none() && p.name == "label");
        let mut labels = Vec::new();
        faces.reserve(self.cap);
        let mut poly: Vec<u32> = Vec::new();
        for i in 0..el.count {
            let mut label = 0u8;
            poly.clear();
            for (j, prop) in el.props.iter().enumerate() {
                match prop.list {
                    Some(count_ty) if j == index_prop => {
                        let n = body.value(count_ty).map_err(|e| err(i, e))?;
                        for _ in 0..n.max(0.0) as usize {
                            let v = body.value(prop.ty).map_err(|e| err(i, e))?;
                            if v < 0.0 || v >= u32::MAX as f64 || v.fract() != 0.0 {
                                return Err(MeshIoError::invalid(
                                    path,
                                    format!("face {i} has an invalid vertex index {v}"),
                                ));
                            }
                            poly.push(v as u32);
                        }
                    }
                    Some(count_ty) => skip_list(body, count_ty, prop.ty).map_err(|e| err(i, e))?,
                    None => {
                        let v = body.value(prop.ty).map_err(|e| err(i, e))?;
                        if Some(j) == label_prop {
                            label = v.clamp(0.0, 255.0) as u8;
                        }
                    }
                }
            }
            // Fan triangulation keeps the polygon's winding.
            for k in 1..poly.len().saturating_sub(1) {
                faces.push([poly[0], poly[k], poly[k + 1]]);
                if label_prop.is_some() {
                    labels.push(label);
                }
            }
        }
        Ok(label_prop.is_some().then_some(labels))
    }

    /// An element this reader does not use.
    fn skip(&self, body: &mut Body) -> Result<(), MeshIoError> {
        let el = self.el;
        let err = |i: usize, what: &str| self.err(i, what);
        for i in 0..el.count {
            for prop in &el.props {
                match prop.list {
                    Some(count_ty) => skip_list(body, count_ty, prop.ty).map_err(|e| err(i, e))?,
                    None => {
                        body.value(prop.ty).map_err(|e| err(i, e))?;
                    }
                }
            }
        }
        Ok(())
    }
}

fn skip_list(body: &mut Body, count_ty: Scalar, ty: Scalar) -> Result<(), &'static str> {
    let n = body.value(count_ty)?;
    for _ in 0..n.max(0.0) as usize {
        body.value(ty)?;
    }
    Ok(())
}

/// Colour components are 8-bit in most files; 16-bit and float ones are rescaled.
fn color_to_u8(v: f64, ty: Scalar) -> u8 {
    let x = match ty {
        Scalar::F32 | Scalar::F64 => v * 255.0,
        Scalar::U16 | Scalar::I16 => v / 257.0,
        _ => v,
    };
    x.round().clamp(0.0, 255.0) as u8
}

fn header_text(mesh: &TriMesh, format: &str) -> String {
    let mut h = format!("ply\nformat {format} 1.0\ncomment written by nerfprior\n");
    h += &format!("element vertex {}\nproperty float x\nproperty float y\nproperty float z\n", mesh.vertices.len());
    if mesh.normals.is_some() {
        h += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if mesh.colors.is_some() {
        h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    h += &format!("element face {}\nproperty list uchar int vertex_indices\n", mesh.faces.len());
    if mesh.face_labels.is_some() {
        h += "property uchar label\n";
    }
    h += "end_header\n";
    h
}

pub(crate) fn check_writable(path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    mesh.validate().map_err(|m| MeshIoError::invalid(path, format!("cannot write an inconsistent mesh: {m}")))?;
    if mesh.vertices.len() > i32::MAX as usize {
        return Err(MeshIoError::invalid(path, "too many vertices for 32-bit PLY indices"));
    }
    Ok(())
}

/// Encodes a mesh as binary little-endian PLY (normals, colours and face labels when the
/// mesh has them).
pub fn to_bytes(mesh: &TriMesh) -> Vec<u8> {
    let header = header_text(mesh, "binary_little_endian");
    let per_vertex = 12 + if mesh.normals.is_some() { 12 } else { 0 } + if mesh.colors.is_some() { 3 } else { 0 };
    let per_face = 13 + mesh.face_labels.is_some() as usize;
    let mut out = Vec::with_capacity(header.len() + mesh.vertices.len() * per_vertex + mesh.faces.len() * per_face);
    out.extend_from_slice(header.as_bytes());
    for (i, v) in mesh.vertices.iter().enumerate() {
        for c in v {
            out.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(n) = &mesh.normals {
            for c in &n[i] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if let Some(c) = &mesh.colors {
            out.extend_from_slice(&c[i]);
        }
    }
    for (i, f) in mesh.faces.iter().enumerate() {
        out.push(3);
        for &v in f {
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
        if let Some(l) = &mesh.face_labels {
            out.push(l[i]);
        }
    }
    out
}

/// Writes a binary little-endian PLY atomically (temporary file, then rename).
pub fn write(path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    check_writable(path, mesh)?;
    crate::write_atomic(path, &to_bytes(mesh)).map_err(|e| MeshIoError::io(path, e))
}

/// Writes an ASCII PLY atomically: larger and slower, but readable in a text editor.
pub fn write_ascii(path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    use std::fmt::Write;
    check_writable(path, mesh)?;
    let mut s = header_text(mesh, "ascii");
    for (i, v) in mesh.vertices.iter().enumerate() {
        let _ = write!(s, "{} {} {}", v[0], v[1], v[2]);
        if let Some(n) = &mesh.normals {
            let _ = write!(s, " {} {} {}", n[i][0], n[i][1], n[i][2]);
        }
        if let Some(c) = &mesh.colors {
            let _ = write!(s, " {} {} {}", c[i][0], c[i][1], c[i][2]);
        }
        s.push('\n');
    }
    for (i, f) in mesh.faces.iter().enumerate() {
        let _ = write!(s, "3 {} {} {}", f[0], f[1], f[2]);
        if let Some(l) = &mesh.face_labels {
            let _ = write!(s, " {}", l[i]);
        }
        s.push('\n');
    }
    crate::write_atomic(path, s.as_bytes()).map_err(|e| MeshIoError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> TriMesh {
        TriMesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.5], [0.0, 1.0, -0.25]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            normals: Some(vec![[0.0, 0.0, 1.0]; 4]),
            colors: Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]]),
            face_labels: Some(vec![crate::label::WALL, crate::label::OBJECT]),
        }
    }

    #[test]
    fn binary_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        let mesh = sample();
        write(&path, &mesh).unwrap();
        assert_eq!(read(&path).unwrap(), mesh);
        // Without optional attributes.
        let bare = TriMesh { vertices: mesh.vertices.clone(), faces: mesh.faces.clone(), ..Default::default() };
        write(&path, &bare).unwrap();
        assert_eq!(read(&path).unwrap(), bare);
        // No temporary file is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn ascii_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        let mesh = sample();
        write_ascii(&path, &mesh).unwrap();
        assert_eq!(read(&path).unwrap(), mesh);
    }

    #[test]
    fn parses_ascii_with_polygons_and_extra_elements() {
        let text = "ply\r\nformat ascii 1.0\r\ncomment a quad and a pentagon\r\n\
            element vertex 6\r\nproperty double x\r\nproperty double y\r\nproperty double z\r\nproperty float confidence\r\n\
            element face 2\r\nproperty list uchar uint vertex_index\r\nproperty uchar label\r\n\
            element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\nend_header\r\n\
            0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n0.5 2 0 1\n2 2 2 0.5\n\
            4 0 1 2 3 2\n5 0 1 5 4 3 1\n0 1\n";
        let mesh = parse(text.as_bytes(), Path::new("t.ply")).unwrap();
        assert_eq!(mesh.vertices.len(), 6);
        assert_eq!(mesh.faces, vec![[0, 1, 2], [0, 2, 3], [0, 1, 5], [0, 5, 4], [0, 4, 3]]);
        assert_eq!(mesh.face_labels, Some(vec![2, 2, 1, 1, 1]));
        assert!(mesh.normals.is_none() && mesh.colors.is_none());
    }

    #[test]
    fn parses_big_endian() {
        let mut bytes = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
            property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
            element face 1\nproperty list int int vertex_indices\nend_header\n"
            .to_vec();
        for (i, v) in [[0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 3.0]].iter().enumerate() {
            for c in v {
                bytes.extend_from_slice(&c.to_be_bytes());
            }
            bytes.extend_from_slice(&[i as u8, 100, 200]);
        }
        for v in [3i32, 0, 1, 2] {
            bytes.extend_from_slice(&v.to_be_bytes());
        }
        let mesh = parse(&bytes, Path::new("be.ply")).unwrap();
        assert_eq!(mesh.vertices[2], [0.0, 2.0, 3.0]);
        assert_eq!(mesh.colors.as_ref().unwrap()[1], [1, 100, 200]);
        assert_eq!(mesh.faces, vec![[0, 1, 2]]);
    }

    #[test]
    fn truncated_and_bad_files_are_errors_naming_the_file() {
        let bytes = to_bytes(&sample());
        for cut in [bytes.len() - 1, bytes.len() - 20, 200] {
            let e = parse(&bytes[..cut], Path::new("cut.ply")).unwrap_err();
            let msg = e.to_string();
            assert!(msg.contains("cut.ply") && msg.contains("truncated"), "{msg}");
        }
        let e = parse(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", Path::new("h.ply")).unwrap_err();
        assert!(e.to_string().contains("end_header"), "{e}");
        let e = parse(b"PLY?", Path::new("h.ply")).unwrap_err();
        assert!(e.to_string().contains("bad PLY header"), "{e}");
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
            element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n";
        let e = parse(text.as_bytes(), Path::new("i.ply")).unwrap_err();
        assert!(e.to_string().contains("out of range"), "{e}");
        let e = read(Path::new("/nonexistent/x.ply")).unwrap_err();
        assert!(matches!(e, MeshIoError::Io { .. }) && e.to_string().contains("x.ply"));
    }

    #[test]
    fn refuses_to_write_inconsistent_meshes() {
        let dir = tempfile::tempdir().unwrap();
        let mut mesh = sample();
        mesh.faces.push([0, 1, 99]);
        let e = write(&dir.path().join("bad.ply"), &mesh).unwrap_err();
        assert!(e.to_string().contains("bad.ply"));
        assert!(!dir.path().join("bad.ply").exists());
    }
}
