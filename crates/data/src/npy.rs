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
        let s = self.shape.as_slice();
        let hw = match (s, channels) {
            ([h, w], 1) => Some((*h, *w)),
            ([1, h, w], 1) | ([h, w, 1], 1) => Some((*h, *w)),
            ([c, h, w], n) | ([h, w, c], n) if *c == n => Some((*h, *w)),
            _ => None,
        };
        match hw {
            Some((h, w)) if h > 0 && w > 0 => Ok((h as u32, w as u32)),
            Some(_) => Err(DataError::invalid(path, format!("array has zero size (shape {s:?})"))),
            None => Err(DataError::invalid(
                path,
                format!("expected an image-shaped array with {channels} channel(s), found shape {s:?}"),
            )),
        }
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

fn parse_header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!("'{key}':");
    let start = header.find(&pat)? + pat.len();
    Some(header[start..].trim_start())
}

/// Parses one `.npy` file from bytes; `path` is only used in error messages.
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<NpyArray> {
    let bad = |msg: &str| DataError::invalid(path, format!("not a valid .npy file: {msg}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("missing the \\x93NUMPY magic (truncated or not an .npy file)"));
    }
    let major = bytes[6];
    let (hlen, hstart) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad("truncated header"));
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(bad(&format!("unsupported format version {v}"))),
    };
    let header = bytes.get(hstart..hstart + hlen).ok_or_else(|| bad("truncated header"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text"))?;
    let descr = parse_header_value(header, "descr").ok_or_else(|| bad("header has no 'descr'"))?;
    let descr = descr.trim_start_matches('\'');
    let descr = &descr[..descr.find('\'').ok_or_else(|| bad("malformed 'descr'"))?];
    let fortran = parse_header_value(header, "fortran_order").map(|v| v.starts_with("True")).unwrap_or(false);
    if fortran {
        return Err(bad("Fortran-ordered arrays are not supported; save with np.ascontiguousarray"));
    }
    let shape_s = parse_header_value(header, "shape").ok_or_else(|| bad("header has no 'shape'"))?;
    let shape_s = shape_s.strip_prefix('(').ok_or_else(|| bad("malformed 'shape'"))?;
    let shape_s = &shape_s[..shape_s.find(')').ok_or_else(|| bad("malformed 'shape'"))?];
    let shape: Vec<usize> = shape_s
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| bad("malformed 'shape'")))
        .collect::<Result<_>>()?;
    let n: usize = shape.iter().product();
    let body = &bytes[hstart + hlen..];
    let (kind, size) = match descr {
        "<f4" | "=f4" => ('f', 4),
        "<f8" | "=f8" => ('f', 8),
        "|u1" | "<u1" | "|b1" => ('u', 1),
        "<u2" => ('u', 2),
        "<i4" => ('i', 4),
        "<i8" => ('i', 8),
        other => {
            return Err(bad(&format!(
            "unsupported dtype '{other}' (use float32, float64, uint8, bool, uint16, int32 or int64, little-endian)"
        )))
        }
    };
    if body.len() < n * size {
        return Err(bad(&format!("truncated data: shape {shape:?} needs {} bytes, file has {}", n * size, body.len())));
    }
    let body = &body[..n * size];
    let data = match (kind, size) {
        ('f', 4) => NpyData::F32(body.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()),
        ('f', 8) => NpyData::F64(body.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()),
        ('u', 1) => NpyData::U8(body.to_vec()),
        ('u', 2) => {
            NpyData::I64(body.chunks_exact(2).map(|c| u16::from_le_bytes(c.try_into().unwrap()) as i64).collect())
        }
        ('i', 4) => {
            NpyData::I64(body.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().unwrap()) as i64).collect())
        }
        _ => NpyData::I64(body.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect()),
    };
    Ok(NpyArray { shape, data })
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

pub fn read_npy_file(path: &Path) -> Result<NpyArray> {
    parse_npy(&crate::error::read_file(path)?, path)
}

pub fn write_npy_file(path: &Path, a: &NpyArray) -> Result<()> {
    crate::error::write_file(path, &to_npy_bytes(a))
}

/// Reads every array of an `.npz` archive (stored or deflated), keyed by name without `.npy`.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>> {
    let bytes = crate::error::read_file(path)?;
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| DataError::invalid(path, format!("not a valid .npz (zip) archive: {e}")))?;
    let mut out = BTreeMap::new();
    for i in 0..zip.len() {
        let mut entry =
            zip.by_index(i).map_err(|e| DataError::invalid(path, format!("corrupt .npz entry {i}: {e}")))?;
        let name = entry
            .name()
            .map_err(|e| DataError::invalid(path, format!("corrupt .npz entry {i}: {e}")))?
            .trim_end_matches(".npy")
            .to_string();
        let mut buf = Vec::with_capacity(entry.size() as usize);
        entry
            .read_to_end(&mut buf)
            .map_err(|e| DataError::invalid(path, format!("corrupt .npz entry '{name}': {e}")))?;
        let arr = parse_npy(&buf, &path.join(format!("{name}.npy")))?;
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
