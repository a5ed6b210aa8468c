//! Area-weighted random sampling of a triangle mesh's surface.
//!
//! As `trimesh.sample.sample_surface` (which GO-Surf, NICE-SLAM and MonoSDF call): a face
//! is drawn with probability proportional to its area (a uniform number scaled to the total
//! area, located in the cumulative areas), then a point uniform in the triangle from two
//! uniform numbers `(u, v)`, reflected to `(1 − u, 1 − v)` when `u + v > 1`. Each point
//! carries its face's unit normal and the face index (for part labels).
//!
//! ```
//! use eval::sample::sample_surface;
//! let mesh = geom::TriMesh {
//!     vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
//!     faces: vec![[0, 1, 2]],
//!     ..Default::default()
//! };
//! let s = sample_surface(&mesh, 1000, 7);
//! assert_eq!(s.points.len(), 1000);
//! assert!(s.points.iter().all(|p| p[0] + p[1] <= 1.0 + 1e-6 && p[2] == 0.0));
//! assert_eq!(s.normals[0], [0.0, 0.0, 1.0]);
//! ```

use geom::rng::Rng;
use geom::TriMesh;
use glam::DVec3;
use rayon::prelude::*;

/// Points on a surface with the unit normal and index of the face each lies on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceSamples {
    pub points: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    /// Index of the face (in the sampled mesh) each point lies on.
    pub faces: Vec<u32>,
}

impl SurfaceSamples {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Samples per chunk with one generator each: results depend on the seed only.
const CHUNK: usize = 4096;

/// `count` points distributed uniformly by area over the mesh's surface. Faces with
/// zero or non-finite area are never drawn; a mesh without area gives no points.
/// The mesh must be valid ([`TriMesh::validate`]).
pub fn sample_surface(mesh: &TriMesh, count: usize, seed: u64) -> SurfaceSamples {
    let areas: Vec<f64> = (0..mesh.faces.len())
        .into_par_iter()
        .map(|f| {
            let a = mesh.face_area(f);
            if a.is_finite() {
                a
            } else {
                0.0
            }
        })
        .collect();
    let mut cumulative = Vec::with_capacity(areas.len());
    let mut total = 0.0;
    for a in &areas {
        total += a;
        cumulative.push(total);
    }
    if count == 0 || total.is_nan() || total <= 0.0 {
        return SurfaceSamples::default();
    }
    let normals: Vec<[f32; 3]> = (0..mesh.faces.len())
        .into_par_iter()
        .map(|f| {
            let n = mesh.face_normal_scaled(f).try_normalize().unwrap_or(DVec3::ZERO);
            [n.x as f32, n.y as f32, n.z as f32]
        })
        .collect();
    let chunks: Vec<(Vec<[f32; 3]>, Vec<u32>)> = (0..count.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut rng = Rng::stream(seed, c as u64);
            let n = CHUNK.min(count - c * CHUNK);
            let mut pts = Vec::with_capacity(n);
            let mut fs = Vec::with_capacity(n);
            for _ in 0..n {
                let r = rng.next_f64() * total;
                // First face whose cumulative area exceeds r: zero-area faces share their
                // predecessor's cumulative value and so are never selected.
                let f = cumulative.partition_point(|&c| c <= r).min(cumulative.len() - 1);
                let (mut u, mut v) = (rng.next_f64(), rng.next_f64());
                if u + v > 1.0 {
                    u = 1.0 - u;
                    v = 1.0 - v;
                }
                let [a, b, c3] = mesh.triangle(f);
                let p = a + (b - a) * u + (c3 - a) * v;
                pts.push([p.x as f32, p.y as f32, p.z as f32]);
                fs.push(f as u32);
            }
            (pts, fs)
        })
        .collect();
    let mut out = SurfaceSamples {
        points: Vec::with_capacity(count),
        normals: Vec::with_capacity(count),
        faces: Vec::with_capacity(count),
    };
    for (pts, fs) in chunks {
        out.points.extend_from_slice(&pts);
        out.normals.extend(fs.iter().map(|&f| normals[f as usize]));
        out.faces.extend_from_slice(&fs);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles: a unit one at z = 0 and one three times larger at z = 1.
    fn two_faces() -> TriMesh {
        let s = 3f32.sqrt();
        TriMesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [s, 0.0, 1.0],
                [0.0, s, 1.0],
            ],
            faces: vec![[0, 1, 2], [3, 4, 5]],
            ..Default::default()
        }
    }

    #[test]
    fn faces_are_drawn_by_area() {
        let s = sample_surface(&two_faces(), 200_000, 1);
        let big = s.faces.iter().filter(|&&f| f == 1).count() as f64 / s.len() as f64;
        // Expected 3/4; the binomial standard error is sqrt(0.75·0.25/2e5) ≈ 0.001.
        assert!((big - 0.75).abs() < 0.005, "{big}");
        for (p, &f) in s.points.iter().zip(&s.faces) {
            assert_eq!(p[2], f as f32);
        }
    }

    #[test]
    fn uniform_inside_the_triangle() {
        let s = sample_surface(&two_faces(), 100_000, 3);
        // The centroid of the unit right triangle is (1/3, 1/3).
        let (mut cx, mut cy, mut n) = (0.0, 0.0, 0.0);
        for (p, &f) in s.points.iter().zip(&s.faces) {
            if f == 0 {
                assert!(p[0] >= 0.0 && p[1] >= 0.0 && p[0] + p[1] <= 1.0 + 1e-6);
                cx += p[0] as f64;
                cy += p[1] as f64;
                n += 1.0;
            }
        }
        assert!((cx / n - 1.0 / 3.0).abs() < 0.01 && (cy / n - 1.0 / 3.0).abs() < 0.01);
    }

    #[test]
    fn deterministic_and_seeded() {
        let m = two_faces();
        assert_eq!(sample_surface(&m, 10_000, 5), sample_surface(&m, 10_000, 5));
        assert_ne!(sample_surface(&m, 10_000, 5).points, sample_surface(&m, 10_000, 6).points);
    }

    #[test]
    fn degenerate_meshes_give_nothing() {
        let m = TriMesh { vertices: vec![[0.0; 3]; 3], faces: vec![[0, 1, 2]], ..Default::default() };
        assert!(sample_surface(&m, 100, 0).is_empty());
        assert!(sample_surface(&TriMesh::default(), 100, 0).is_empty());
    }
}
