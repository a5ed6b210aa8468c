//! Wavefront OBJ meshes: `v` lines (with optional per-vertex colour
//! `v x y z r g b` in [0, 1], as MeshLab writes it) and `f` lines in every index form
//! (`v`, `v/vt`, `v//vn`, `v/vt/vn`, negative = relative to the end), polygons split into
//! triangle fans. Texture coordinates, normals, groups and materials are ignored: the
//! project needs the surface, and per-corner OBJ normals do not map onto per-vertex ones.
//! [`write`] writes what [`read`] reads back: vertices (with colours when the mesh has
//! them, in MeshLab's `v x y z r g b` form) and triangles.
//!
//! ```no_run
//! let mesh = geom::obj::read(std::path::Path::new("mesh.obj"))?;
//! # Ok::<(), geom::MeshIoError>(())
//! ```

use crate::ply::MeshIoError;
use crate::TriMesh;
use std::path::Path;

/// Reads an OBJ mesh.
pub fn read(path: &Path) -> Result<TriMesh, MeshIoError> {
    let bytes = std::fs::read(path).map_err(|e| MeshIoError::io(path, e))?;
    // OBJ files from some tools carry Latin-1 comments; only the numbers matter.
    let text = String::from_utf8_lossy(&bytes);
    parse(&text, path)
}

/// Encodes a mesh as OBJ text (1-based indices, colours as `v x y z r g b` in [0, 1]).
pub fn to_text(mesh: &TriMesh) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(mesh.vertices.len() * 40 + mesh.faces.len() * 24);
    s.push_str("# nerfprior mesh\n");
    for (i, v) in mesh.vertices.iter().enumerate() {
        let _ = write!(s, "v {} {} {}", v[0], v[1], v[2]);
        if let Some(c) = &mesh.colors {
            let [r, g, b] = c[i].map(|x| x as f32 / 255.0);
            let _ = write!(s, " {r:.4} {g:.4} {b:.4}");
        }
        s.push('\n');
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s
}

/// Writes an OBJ atomically (temporary file, then rename).
pub fn write(path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    crate::ply::check_writable(path, mesh)?;
    crate::write_atomic(path, to_text(mesh).as_bytes()).map_err(|e| MeshIoError::io(path, e))
}

/// Parses OBJ text; `path` only names the source in errors.
pub fn parse(text: &str, path: &Path) -> Result<TriMesh, MeshIoError> {
    let mut mesh = TriMesh::default();
    let mut colors: Vec<[u8; 3]> = Vec::new();
    // Colours are kept only when every vertex line has them.
    let mut all_colored = true;
    let mut poly: Vec<u32> = Vec::new();
    for (line_no, line) in text.lines().enumerate() {
        let line_no = line_no + 1;
        let line = line.split('#').next().unwrap_or("");
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let nums: Vec<f64> = words.map(|w| w.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| {
                    MeshIoError::invalid(path, format!("line {line_no}: a vertex coordinate is not a number"))
                })?;
                if nums.len() < 3 {
                    return Err(MeshIoError::invalid(
                        path,
                        format!("line {line_no}: a vertex needs 3 coordinates, found {}", nums.len()),
                    ));
                }
                mesh.vertices.push([nums[0] as f32, nums[1] as f32, nums[2] as f32]);
                if nums.len() == 6 || nums.len() == 7 {
                    let c = &nums[nums.len() - 3..];
                    colors.push([c[0], c[1], c[2]].map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8));
                } else {
                    all_colored = false;
                }
            }
            Some("f") => {
                poly.clear();
                let n = mesh.vertices.len() as i64;
                for w in words {
                    let first = w.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        MeshIoError::invalid(path, format!("line {line_no}: face corner '{w}' is not an index"))
                    })?;
                    // 1-based; negative indices count back from the latest vertex.
                    let idx = if i > 0 { i - 1 } else { n + i };
                    if i == 0 || idx < 0 || idx >= n {
                        return Err(MeshIoError::invalid(
                            path,
                            format!("line {line_no}: vertex index {i} out of range (there are {n} vertices so far)"),
                        ));
                    }
                    poly.push(idx as u32);
                }
                for k in 1..poly.len().saturating_sub(1) {
                    mesh.faces.push([poly[0], poly[k], poly[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if all_colored && !mesh.vertices.is_empty() {
        mesh.colors = Some(colors);
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_index_forms_and_polygons() {
        let text = "# a quad and a triangle\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n\
            vt 0 0\nvn 0 0 1\ng group\nusemtl m\ns off\nf 1/1/1 2/1/1 3/1/1 4/1/1\nv 2 2 2 # a comment\nf -3//1 -2//1 -1//1\nf 1/1 2/1 5/1\n";
        let mesh = parse(text, Path::new("t.obj")).unwrap();
        assert_eq!(mesh.vertices.len(), 5);
        assert_eq!(mesh.faces, vec![[0, 1, 2], [0, 2, 3], [2, 3, 4], [0, 1, 4]]);
        assert!(mesh.colors.is_none() && mesh.face_labels.is_none());
    }

    #[test]
    fn vertex_colours() {
        let mesh = parse("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 0.5\nf 1 2 3\n", Path::new("c.obj")).unwrap();
        assert_eq!(mesh.colors, Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 128]]));
    }

    #[test]
    fn bad_indices_and_numbers_are_errors() {
        for (text, want) in [
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "out of range"),
            ("v 0 0 0\nf 0 1 1\n", "out of range"),
            ("v 0 0 0\nf -2 1 1\n", "out of range"),
            ("v 0 zero 0\n", "not a number"),
            ("v 0 0\n", "3 coordinates"),
            ("v 0 0 0\nf a b c\n", "not an index"),
        ] {
            let e = parse(text, Path::new("bad.obj")).unwrap_err();
            assert!(e.to_string().contains("bad.obj") && e.to_string().contains(want), "{e}");
        }
    }

    #[test]
    fn reads_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.obj");
        std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        assert_eq!(read(&p).unwrap().faces, vec![[0, 1, 2]]);
        assert!(matches!(read(&dir.path().join("none.obj")), Err(MeshIoError::Io { .. })));
        // The extension picks the reader, in any case.
        let upper = dir.path().join("M.OBJ");
        std::fs::copy(&p, &upper).unwrap();
        assert_eq!(crate::read_mesh(&upper).unwrap().faces.len(), 1);
        let ply = dir.path().join("m.ply");
        crate::ply::write(&ply, &read(&p).unwrap()).unwrap();
        assert_eq!(crate::read_mesh(&ply).unwrap().faces.len(), 1);
        let e = crate::read_mesh(&dir.path().join("m.stl")).unwrap_err();
        assert!(matches!(e, MeshIoError::UnknownFormat { .. }) && e.to_string().contains("m.stl"));
    }
}
