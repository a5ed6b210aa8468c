//! A small reader and writer for NumPy `.npy` arrays and `.npz` archives (C order,
//! little-endian; dtypes f4, f8, u1, b1, i4, i8, u2), enough for every cue and camera file
//! the supported formats use. Truncated or malformed files give an error naming the file.

use crate::error::{DataError, Result};
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

/// The element values of an array, widened where that loses nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    F32(Vec<f32>),
    F64(Vec<f64>),
    U8(Vec<u8>),
    I64(Vec<i64>),
}

/// An n-dimensional array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

impl NpyArray {
    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> Self {
        NpyArray { shape, data: NpyData::F32(data) }
    }

    pub fn f64(shape: Vec<usize>, data: Vec<f64>) -> Self {
        NpyArray { shape, data: NpyData::F64(data) }
    }

    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn to_f64(&self) -> Vec<f64> {
        match &self.data {
            NpyData::F32(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::F64(v) => v.clone(),
            NpyData::U8(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::I64(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    pub fn to_f32(&self) -> Vec<f32> {
        match &self.data {
            NpyData::F32(v) => v.clone(),
            _ => self.to_f64().into_iter().map(|x| x as f32).collect(),
        }
    }

    /// The (H, W) of an image-like array of shape (H, W), (1, H, W) or (H, W, 1) when
    /// `channels == 1`, or (H, W, C) / (C, H, W) for `channels = C`.
    pub fn image_shape(&self, path: &Path, channels: usize) -> Result<(u32, u32)> {
        image_shape(&self.shape, path, channels)
    }

    /// A 4×4 matrix (row-major in the file) as glam's column-major `DMat4`.
    pub fn to_mat4(&self, path: &Path, what: &str) -> Result<glam::DMat4> {
        let ok = matches!(self.shape.as_slice(), [4, 4]) || matches!(self.shape.as_slice(), [3, 4]);
        if !ok {
            return Err(DataError::invalid(
                path,
                format!("{what} must be a 4×4 (or 3×4) matrix, found shape {:?}", self.shape),
            ));
        }
        let v = self.to_f64();
        let mut rows = [[0.0, 0.0, 0.0, 1.0]; 4];
        for (r, row) in rows.iter_mut().enumerate().take(self.shape[0]) {
            row.copy_from_slice(&v[r * 4..r * 4 + 4]);
        }
        if self.shape[0] == 3 {
            rows[3] = [0.0, 0.0, 0.0, 1.0];
        }
        Ok(glam::DMat4::from_cols_array_2d(&rows).transpose())
    }
}

/// [`NpyArray::image_shape`] of a shape (as [`read_npy_shape`] gives it).
pub fn image_shape(shape: &[usize], path: &Path, channels: usize) -> Result<(u32, u32)> {
    let s = shape;
    let hw = match (s, channels) {
        ([h, w], 1) => Some((*h, *w)),
        ([1, h, w], 1) | ([h, w, 1], 1) => Some((*h, *w)),
        ([c, h, w], n) | ([h, w, c], n) if *c == n => Some((*h, *w)),
        _ => None,
    };
    match hw {
        Some((h, w)) if h > 0 && w > 0 => match (u32::try_from(h), u32::try_from(w)) {
            (Ok(h), Ok(w)) => Ok((h, w)),
            _ => Err(DataError::invalid(path, format!("array of shape {s:?} is larger than any image"))),
        },
        Some(_) => Err(DataError::invalid(path, format!("array has zero size (shape {s:?})"))),
        None => Err(DataError::invalid(
            path,
            format!("expected an image-shaped array with {channels} channel(s), found shape {s:?}"),
        )),
    }
}

fn parse_header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!("'{key}':");
    let start = header.find(&pat)? + pat.len();
    Some(header[start..].trim_start())
}

/// What an `.npy` header says: the element type, the shape and where the data start.
#[derive(Debug, Clone, PartialEq)]
struct Header {
    /// `f`, `u` or `i`.
    kind: char,
    /// Bytes per element.
    size: usize,
    shape: Vec<usize>,
    /// Offset of the data: magic, version, header length and header.
    data_start: usize,
}

impl Header {
    /// Bytes of the data (elements × element size), `None` where that overflows.
    fn data_bytes(&self) -> Option<usize> {
        self.shape.iter().try_fold(self.size, |acc, &d| acc.checked_mul(d))
    }

    /// Bytes of the whole file (header and data), `None` where that overflows.
    fn file_bytes(&self) -> Option<usize> {
        self.data_bytes()?.checked_add(self.data_start)
    }
}

/// The longest header read (numpy's are a few hundred bytes; version 2 allows 4 GiB).
const MAX_HEADER: usize = 1 << 20;

/// Bytes before the header text: magic (6), version (2) and the header's length (2 in
/// version 1, 4 in versions 2 and 3); `None` for bytes that do not start an `.npy` file.
fn preamble(bytes: &[u8]) -> std::result::Result<(usize, usize), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("missing the \\x93NUMPY magic (truncated or not an .npy file)".into());
    }
    match bytes[6] {
        1 => Ok((u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)),
        2 | 3 if bytes.len() >= 12 => Ok((u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)),
        2 | 3 => Err("truncated header".into()),
        v => Err(format!("unsupported format version {v}")),
    }
}

/// Parses the header at the start of `bytes` (which must hold all of it).
fn parse_header(bytes: &[u8]) -> std::result::Result<Header, String> {
    let (hlen, hstart) = preamble(bytes)?;
    if hlen > MAX_HEADER {
        return Err(format!("a header of {hlen} bytes (numpy writes a few hundred)"));
    }
    let header = bytes.get(hstart..hstart + hlen).ok_or("truncated header")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    let descr = parse_header_value(header, "descr").ok_or("header has no 'descr'")?;
    let descr = descr.trim_start_matches('\'');
    let descr = &descr[..descr.find('\'').ok_or("malformed 'descr'")?];
    let fortran = parse_header_value(header, "fortran_order").map(|v| v.starts_with("True")).unwrap_or(false);
    if fortran {
        return Err("Fortran-ordered arrays are not supported; save with np.ascontiguousarray".into());
    }
    let shape_s = parse_header_value(header, "shape").ok_or("header has no 'shape'")?;
    let shape_s = shape_s.strip_prefix('(').ok_or("malformed 'shape'")?;
    let shape_s = &shape_s[..shape_s.find(')').ok_or("malformed 'shape'")?];
    let shape: Vec<usize> = shape_s
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| "malformed 'shape'"))
        .collect::<std::result::Result<_, _>>()?;
    let (kind, size) = match descr {
        "<f4" | "=f4" => ('f', 4),
        "<f8" | "=f8" => ('f', 8),
        "|u1" | "<u1" | "|b1" => ('u', 1),
        "<u2" => ('u', 2),
        "<i4" => ('i', 4),
        "<i8" => ('i', 8),
        other => {
            return Err(format!(
                "unsupported dtype '{other}' (use float32, float64, uint8, bool, uint16, int32 or int64, little-endian)"
            ))
        }
    };
    Ok(Header { kind, size, shape, data_start: hstart + hlen })
}

/// Parses one `.npy` file from bytes; `path` is only used in error messages.
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<NpyArray> {
    let bad = |msg: &str| DataError::invalid(path, format!("not a valid .npy file: {msg}"));
    let h = parse_header(bytes).map_err(|m| bad(&m))?;
    let need = h.data_bytes().ok_or_else(|| {
        bad(&format!("shape {} of {}-byte elements is larger than any memory", shape_text(&h.shape), h.size))
    })?;
    let body = &bytes[h.data_start..];
    if body.len() < need {
        return Err(bad(&format!("truncated data: shape {:?} needs {need} bytes, file has {}", h.shape, body.len())));
    }
    let body = &body[..need];
    let data = match (h.kind, h.size) {
        ('f', 4) => NpyData::F32(body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()),
        ('f', 8) => NpyData::F64(body.chunks_exact(8).map(|c| f64::from_le_bytes(eight(c))).collect()),
        ('u', 1) => NpyData::U8(body.to_vec()),
        ('u', 2) => NpyData::I64(body.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as i64).collect()),
        ('i', 4) => {
            NpyData::I64(body.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect())
        }
        _ => NpyData::I64(body.chunks_exact(8).map(|c| i64::from_le_bytes(eight(c))).collect()),
    };
    Ok(NpyArray { shape: h.shape, data })
}

/// A shape as numpy prints it: `(4, 4)`, `(3,)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// The first eight bytes of a chunk of eight.
fn eight(c: &[u8]) -> [u8; 8] {
    [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]
}

/// Serialises an array as a version 1.0 `.npy` file.
pub fn to_npy_bytes(a: &NpyArray) -> Vec<u8> {
    let (descr, body): (&str, Vec<u8>) = match &a.data {
        NpyData::F32(v) => ("<f4", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        NpyData::F64(v) => ("<f8", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        NpyData::U8(v) => ("|u1", v.clone()),
        NpyData::I64(v) => ("<i8", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
    };
    let shape = match a.shape.len() {
        1 => format!("({},)", a.shape[0]),
        _ => format!("({})", a.shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Pad so that magic (6) + version (2) + length (2) + header is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + body.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&body);
    out
}

/// The shape of an `.npy` file, from its header alone.
pub fn read_npy_shape(path: &Path) -> Result<Vec<usize>> {
    let mut head = Vec::new();
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    file.take((MAX_HEADER + 12) as u64).read_to_end(&mut head).map_err(|e| DataError::io(path, e))?;
    let h = parse_header(&head).map_err(|m| DataError::invalid(path, format!("not a valid .npy file: {m}")))?;
    Ok(h.shape)
}

/// Reads an `.npy` file, refusing one larger than the memory budget before reading it.
pub fn read_npy_file(path: &Path) -> Result<NpyArray> {
    let len = std::fs::metadata(path).map_err(|e| DataError::io(path, e))?.len();
    budget(path)?.check("reading this array", Some(len)).map_err(|m| DataError::invalid(path, m))?;
    parse_npy(&crate::error::read_file(path)?, path)
}

fn budget(path: &Path) -> Result<geom::MemoryBudget> {
    geom::MemoryBudget::get().map_err(|m| DataError::invalid(path, m))
}

pub fn write_npy_file(path: &Path, a: &NpyArray) -> Result<()> {
    crate::error::write_file(path, &to_npy_bytes(a))
}

/// Reads every array of an `.npz` archive (stored or deflated), keyed by name without
/// `.npy`, within the memory budget ([`read_npz_within`]).
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>> {
    read_npz_within(path, &budget(path)?)
}

/// [`read_npz`] within `budget`. A member is never inflated beyond what its own header
/// describes: one whose zip entry declares more (a decompression bomb, or data after the
/// array), whose header describes more than the budget (with what is read before it), or
/// which inflates to more than its header describes whatever its entry declares, is refused
/// naming the archive and the member.
pub fn read_npz_within(path: &Path, budget: &geom::MemoryBudget) -> Result<BTreeMap<String, NpyArray>> {
    let bytes = crate::error::read_file(path)?;
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| DataError::invalid(path, format!("not a valid .npz (zip) archive: {e}")))?;
    let mut out = BTreeMap::new();
    let mut total: u64 = 0;
    for i in 0..zip.len() {
        let mut entry =
            zip.by_index(i).map_err(|e| DataError::invalid(path, format!("corrupt .npz entry {i}: {e}")))?;
        let file_name =
            entry.name().map_err(|e| DataError::invalid(path, format!("corrupt .npz entry {i}: {e}")))?.to_string();
        let name = file_name.trim_end_matches(".npy").to_string();
        let member = path.join(&file_name);
        let bad = |msg: String| DataError::invalid(path, format!("member '{file_name}': {msg}"));
        let corrupt = |e: std::io::Error| bad(format!("corrupt: {e}"));
        let declared = entry.size();
        budget.check(&format!("inflating it ({declared} bytes declared)"), total.checked_add(declared)).map_err(bad)?;
        // The header first, read to its own length (bounded), then exactly the data it describes.
        let mut buf = Vec::new();
        (&mut entry).take(12).read_to_end(&mut buf).map_err(corrupt)?;
        let (hlen, hstart) = preamble(&buf).map_err(|m| bad(format!("not a valid .npy file: {m}")))?;
        if hlen > MAX_HEADER {
            return Err(bad(format!("not a valid .npy file: a header of {hlen} bytes (numpy writes a few hundred)")));
        }
        let rest = (hstart + hlen).saturating_sub(buf.len()) as u64;
        (&mut entry).take(rest).read_to_end(&mut buf).map_err(corrupt)?;
        let header = parse_header(&buf).map_err(|m| bad(format!("not a valid .npy file: {m}")))?;
        let need = header.file_bytes().map(|n| n as u64);
        budget
            .check(
                &format!("its shape {} of {}-byte elements", shape_text(&header.shape), header.size),
                need.and_then(|n| total.checked_add(n)),
            )
            .map_err(bad)?;
        let need = need.unwrap_or(u64::MAX);
        if declared > need {
            return Err(bad(format!(
                "declares {declared} bytes inflated but its header describes {need} (an array of shape {}): \
                 not an array numpy wrote (a decompression bomb or a damaged archive)",
                shape_text(&header.shape)
            )));
        }
        buf.reserve_exact((need as usize).saturating_sub(buf.len()));
        let more = need.saturating_sub(buf.len() as u64);
        // One byte more than the header describes tells an entry that inflates past it.
        (&mut entry).take(more + 1).read_to_end(&mut buf).map_err(corrupt)?;
        if buf.len() as u64 > need {
            return Err(bad(format!(
                "inflates to more than the {need} bytes its header describes (an array of shape {})",
                shape_text(&header.shape)
            )));
        }
        let arr = parse_npy(&buf, &member)?;
        total += buf.len() as u64;
        out.insert(name, arr);
    }
    Ok(out)
}

/// Writes arrays into an `.npz` archive (stored, as `np.savez` does), atomically.
pub fn write_npz(path: &Path, arrays: &[(String, NpyArray)]) -> Result<()> {
    let mut cursor = std::io::Cursor::new(Vec::new());
    {
        let mut zip = zip::ZipWriter::new(&mut cursor);
        let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
        for (name, a) in arrays {
            zip.start_file(format!("{name}.npy"), opts).map_err(|e| DataError::invalid(path, e.to_string()))?;
            zip.write_all(&to_npy_bytes(a)).map_err(|e| DataError::io(path, e))?;
        }
        zip.finish().map_err(|e| DataError::invalid(path, e.to_string()))?;
    }
    crate::error::write_file(path, &cursor.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip() {
        let a = NpyArray::f32(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        let b = parse_npy(&to_npy_bytes(&a), Path::new("x.npy")).unwrap();
        assert_eq!(a, b);
        let bytes = to_npy_bytes(&a);
        assert_eq!((bytes.len() - 24) % 64, 0, "data must start on a 64-byte boundary");
        let err = parse_npy(&bytes[..bytes.len() - 3], Path::new("x.npy")).unwrap_err();
        assert!(err.to_string().contains("truncated"), "{err}");
    }

    /// An `.npz` with one deflated member holding `npy` followed by `extra` zero bytes.
    fn deflated_npz(path: &Path, npy: &[u8], extra: usize) {
        let mut cursor = std::io::Cursor::new(Vec::new());
        let mut zip = zip::ZipWriter::new(&mut cursor);
        let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        zip.start_file("world_mat_0.npy", opts).unwrap();
        zip.write_all(npy).unwrap();
        let zeros = vec![0u8; 1 << 20];
        for _ in 0..extra / zeros.len() {
            zip.write_all(&zeros).unwrap();
        }
        zip.finish().unwrap();
        std::fs::write(path, cursor.into_inner()).unwrap();
    }

    fn budget(bytes: u64) -> geom::MemoryBudget {
        geom::MemoryBudget { bytes, source: geom::memory::BudgetSource::Environment }
    }

    /// A 4×4 matrix followed by 64 MiB of zeros (a few hundred kilobytes deflated): the
    /// member is refused from its declared size before it is inflated.
    #[test]
    fn a_member_larger_than_its_header_is_refused_before_inflating() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cameras.npz");
        let m = to_npy_bytes(&NpyArray::f64(vec![4, 4], vec![0.0; 16]));
        deflated_npz(&p, &m, 64 << 20);
        assert!(std::fs::metadata(&p).unwrap().len() < 1 << 20);
        let e = read_npz_within(&p, &budget(8 << 30)).unwrap_err().to_string();
        assert!(e.contains("cameras.npz") && e.contains("world_mat_0.npy") && e.contains("header describes"), "{e}");
        // Within a budget smaller than what it declares, the budget is what refuses it.
        let e = read_npz_within(&p, &budget(1 << 20)).unwrap_err().to_string();
        assert!(e.contains("would need 64.0 MiB") && e.contains("budget of 1.0 MiB"), "{e}");
    }

    /// An entry whose zip headers understate its inflated size (what a bomb written by
    /// hand does) is read no further than its array's header describes.
    #[test]
    fn an_entry_that_understates_its_size_is_read_no_further_than_its_header() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cameras.npz");
        let m = to_npy_bytes(&NpyArray::f64(vec![4, 4], vec![0.0; 16]));
        deflated_npz(&p, &m, 64 << 20);
        let mut bytes = std::fs::read(&p).unwrap();
        let need = (m.len() as u32).to_le_bytes();
        let find = |b: &[u8], sig: &[u8]| b.windows(4).position(|w| w == sig).unwrap();
        let local = find(&bytes, b"PK\x03\x04");
        bytes[local + 22..local + 26].copy_from_slice(&need);
        let central = find(&bytes, b"PK\x01\x02");
        bytes[central + 24..central + 28].copy_from_slice(&need);
        std::fs::write(&p, &bytes).unwrap();
        // Either the zip reader stops at the declared size (and the checksum fails) or
        // the extra bytes are found: an error naming the member, not 64 MiB inflated.
        let e = read_npz_within(&p, &budget(8 << 30)).unwrap_err().to_string();
        assert!(e.contains("world_mat_0.npy"), "{e}");
    }

    /// A header whose shape needs more than the budget (or more than any memory) is
    /// refused from the header alone.
    #[test]
    fn a_header_describing_more_than_the_budget_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cameras.npz");
        let mut header = to_npy_bytes(&NpyArray::f64(vec![4, 4], vec![0.0; 16]));
        let text = String::from_utf8_lossy(&header[10..]).replace("(4, 4)", "(100000, 100000, 100)");
        header.truncate(10);
        header.extend(text.as_bytes());
        deflated_npz(&p, &header, 0);
        let e = read_npz_within(&p, &budget(8 << 30)).unwrap_err().to_string();
        assert!(e.contains("(100000, 100000, 100)") && e.contains("would need 7.3 TiB"), "{e}");
        let huge =
            String::from_utf8_lossy(&header[10..]).replace("(100000, 100000, 100)", "(4294967296, 4294967296, 16)");
        let mut h2 = header[..10].to_vec();
        h2.extend(huge.as_bytes());
        let e = parse_npy(&h2, Path::new("x.npy")).unwrap_err().to_string();
        assert!(e.contains("larger than any memory"), "{e}");
        deflated_npz(&p, &h2, 0);
        let e = read_npz_within(&p, &budget(8 << 30)).unwrap_err().to_string();
        assert!(e.contains("more than 16 EiB"), "{e}");
        // An array that fits is read.
        let small = dir.path().join("small.npz");
        deflated_npz(&small, &to_npy_bytes(&NpyArray::f64(vec![4, 4], vec![1.0; 16])), 0);
        assert_eq!(read_npz_within(&small, &budget(1 << 20)).unwrap()["world_mat_0"].len(), 16);
    }

    #[test]
    fn npz_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.npz");
        let m = NpyArray::f64(vec![4, 4], (0..16).map(|i| i as f64).collect());
        write_npz(&p, &[("world_mat_0".into(), m.clone())]).unwrap();
        let r = read_npz(&p).unwrap();
        assert_eq!(r["world_mat_0"], m);
        let mat = r["world_mat_0"].to_mat4(&p, "m").unwrap();
        assert_eq!(mat.row(1).x, 4.0); // row-major file → row 1 starts with element 4
    }
}
