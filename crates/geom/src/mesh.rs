//! Indexed triangle meshes with optional per-vertex normals and colours and per-face labels.

use crate::Aabb;
use glam::DVec3;

/// Per-face part label of the built-in scenes' ground truth (PLY face property `label`).
pub mod label {
    /// A wall of a room (structure).
    pub const WALL: u8 = 0;
    /// The floor (structure); for object scenes, the ground plane.
    pub const FLOOR: u8 = 1;
    /// The ceiling (structure).
    pub const CEILING: u8 = 2;
    /// Furniture and objects: what a room's walls must not hide in the metrics.
    pub const OBJECT: u8 = 3;

    /// True for the room's structure (walls, floor, ceiling).
    pub fn is_structure(l: u8) -> bool {
        l < OBJECT
    }

    /// The part's name as the metrics print it (`walls`, `floor`, `ceiling`, `objects`).
    pub fn name(l: u8) -> &'static str {
        match l {
            WALL => "walls",
            FLOOR => "floor",
            CEILING => "ceiling",
            OBJECT => "objects",
            _ => "unlabelled",
        }
    }
}

/// The largest coordinate magnitude [`TriMesh::validate`] accepts. Beyond it neighbouring
/// `f32` values are 64 units or more apart and squared distances soon overflow: such a
/// mesh is a unit or export error, not a surface.
pub const MAX_COORDINATE: f32 = 1e9;

/// An indexed triangle mesh. Faces are counter-clockwise seen from the side their normal
/// points to.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<[f32; 3]>,
    pub faces: Vec<[u32; 3]>,
    /// Per-vertex unit normals, when known.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Per-vertex 8-bit RGB colours, when known.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Per-face labels (see [`label`]), when known.
    pub face_labels: Option<Vec<u8>>,
}

impl TriMesh {
    pub fn vertex(&self, i: u32) -> DVec3 {
        let v = self.vertices[i as usize];
        DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
    }

    /// The three corners of face `f`.
    pub fn triangle(&self, f: usize) -> [DVec3; 3] {
        let [a, b, c] = self.faces[f];
        [self.vertex(a), self.vertex(b), self.vertex(c)]
    }

    /// Unnormalised face normal (its length is twice the face's area).
    pub fn face_normal_scaled(&self, f: usize) -> DVec3 {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(c - a)
    }

    pub fn face_area(&self, f: usize) -> f64 {
        0.5 * self.face_normal_scaled(f).length()
    }

    pub fn area(&self) -> f64 {
        (0..self.faces.len()).map(|f| self.face_area(f)).sum()
    }

    /// Signed enclosed volume (divergence theorem); positive for a closed mesh whose
    /// faces are counter-clockwise seen from outside.
    pub fn signed_volume(&self) -> f64 {
        (0..self.faces.len())
            .map(|f| {
                let [a, b, c] = self.triangle(f);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    pub fn bounds(&self) -> Aabb {
        self.vertices.iter().fold(Aabb::EMPTY, |b, v| b.grow(DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)))
    }

    /// Appends another mesh (attributes present in both are kept, others dropped; labels
    /// are kept when both meshes have them).
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.vertices.len() as u32;
        let was_empty = self.vertices.is_empty() && self.faces.is_empty();
        self.vertices.extend_from_slice(&other.vertices);
        self.faces.extend(other.faces.iter().map(|f| [f[0] + base, f[1] + base, f[2] + base]));
        fn merge<T: Clone>(a: &mut Option<Vec<T>>, b: &Option<Vec<T>>, first: bool) {
            match (a.as_mut(), b) {
                (Some(x), Some(y)) => x.extend_from_slice(y),
                (None, Some(y)) if first => *a = Some(y.clone()),
                _ => *a = None,
            }
        }
        merge(&mut self.normals, &other.normals, was_empty);
        merge(&mut self.colors, &other.colors, was_empty);
        merge(&mut self.face_labels, &other.face_labels, was_empty);
    }

    /// Checks indices, finiteness and the size of the coordinates (at most
    /// [`MAX_COORDINATE`]); returns a description of the first problem.
    /// The mesh restricted to the faces where `keep` is true, without unused vertices;
    /// normals, colours and labels are carried along.
    pub fn keep_faces(&self, keep: &[bool]) -> TriMesh {
        let mut remap = vec![u32::MAX; self.vertices.len()];
        let mut vertices = Vec::new();
        let mut faces = Vec::new();
        let mut labels = Vec::new();
        let mut used = Vec::new();
        for (fi, f) in self.faces.iter().enumerate() {
            if !keep.get(fi).copied().unwrap_or(false) {
                continue;
            }
            let g = f.map(|i| {
                let slot = &mut remap[i as usize];
                if *slot == u32::MAX {
                    *slot = vertices.len() as u32;
                    vertices.push(self.vertices[i as usize]);
                    used.push(i);
                }
                *slot
            });
            faces.push(g);
            if let Some(l) = &self.face_labels {
                labels.push(l[fi]);
            }
        }
        TriMesh {
            vertices,
            faces,
            normals: self.normals.as_ref().map(|n| used.iter().map(|&i| n[i as usize]).collect()),
            colors: self.colors.as_ref().map(|c| used.iter().map(|&i| c[i as usize]).collect()),
            face_labels: self.face_labels.as_ref().map(|_| labels),
        }
    }

    /// The faces whose three corners lie inside `bounds` (borders included).
    pub fn cropped(&self, bounds: &Aabb) -> TriMesh {
        let inside = |i: u32| {
            let v = self.vertices[i as usize];
            (0..3).all(|a| (bounds.min[a]..=bounds.max[a]).contains(&(v[a] as f64)))
        };
        let keep: Vec<bool> = self.faces.iter().map(|f| f.iter().all(|&i| inside(i))).collect();
        self.keep_faces(&keep)
    }

    pub fn validate(&self) -> Result<(), String> {
        let n = self.vertices.len() as u32;
        if let Some((i, f)) = self.faces.iter().enumerate().find(|(_, f)| f.iter().any(|&v| v >= n)) {
            return Err(format!("face {i} refers to vertex {:?} but the mesh has {n} vertices", f));
        }
        if let Some(i) = self.vertices.iter().position(|v| v.iter().any(|c| !c.is_finite())) {
            return Err(format!("vertex {i} is not finite"));
        }
        if let Some(i) = self.vertices.iter().position(|v| v.iter().any(|c| c.abs() > MAX_COORDINATE)) {
            let show = |c: f32| if c.abs() >= 1e6 { format!("{c:e}") } else { format!("{c}") };
            let [x, y, z] = self.vertices[i].map(show);
            return Err(format!(
                "vertex {i} is at ({x}, {y}, {z}), beyond ±{MAX_COORDINATE:e}: no mesh in any unit is that large \
                 (single-precision coordinates there are 64 units or more apart); check the file's units and export"
            ));
        }
        let check = |len: Option<usize>, want: usize, what: &str| match len {
            Some(l) if l != want => Err(format!("{what} has {l} entries, expected {want}")),
            _ => Ok(()),
        };
        check(self.normals.as_ref().map(|v| v.len()), self.vertices.len(), "vertex normals")?;
        check(self.colors.as_ref().map(|v| v.len()), self.vertices.len(), "vertex colours")?;
        check(self.face_labels.as_ref().map(|v| v.len()), self.faces.len(), "face labels")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle(scale: f32) -> TriMesh {
        TriMesh {
            vertices: vec![[0.0, 0.0, 0.0], [scale, 0.0, 0.0], [0.0, scale, 0.0]],
            faces: vec![[0, 1, 2]],
            ..Default::default()
        }
    }

    #[test]
    fn validate_refuses_absurd_and_non_finite_coordinates() {
        assert!(triangle(1e6).validate().is_ok());
        for scale in [1e20, 1e30, -1e10] {
            let e = triangle(scale).validate().unwrap_err();
            assert!(e.contains("vertex 1") && e.contains("beyond"), "{e}");
        }
        let e = triangle(f32::NAN).validate().unwrap_err();
        assert!(e.contains("not finite"), "{e}");
        let mut m = triangle(1.0);
        m.faces[0][2] = 3;
        assert!(m.validate().unwrap_err().contains("refers to vertex"));
    }
}
