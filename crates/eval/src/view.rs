//! Pictures of a mesh seen from a dataset camera, to look at a reconstruction the way a
//! user would: each pixel is the mesh's face normal (as RGB = (n + 1)/2, or shaded grey)
//! at the first hit of the pixel's ray, traced with the BVH; background black.

use geom::{Bvh, Intrinsics, Pose, TriMesh};
use rayon::prelude::*;

/// How to colour a hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shading {
    /// Face normal as RGB.
    Normals,
    /// Vertex colours where the mesh has them (else grey), lit by the head-on light.
    Colors,
}

/// Renders `mesh` (world frame) through camera `k`, `pose`: RGB8, row-major.
pub fn render(mesh: &TriMesh, bvh: &Bvh, k: &Intrinsics, pose: &Pose, shading: Shading) -> Vec<u8> {
    let rays = geom::image_rays(k, pose);
    rays.par_iter()
        .flat_map_iter(|ray| {
            let px = match bvh.intersect(ray, f64::INFINITY) {
                None => [0u8; 3],
                Some(h) => {
                    let n = mesh.face_normal_scaled(h.face as usize).normalize_or_zero();
                    let lit = n.dot(-ray.direction).abs();
                    match shading {
                        Shading::Normals => [n.x, n.y, n.z].map(|v| ((v + 1.0) * 0.5 * 255.0).round() as u8),
                        Shading::Colors => {
                            let f = mesh.faces[h.face as usize];
                            let c = mesh.colors.as_ref().map(|c| {
                                let s = f.map(|v| c[v as usize]);
                                [0, 1, 2].map(|a| (s[0][a] as f64 + s[1][a] as f64 + s[2][a] as f64) / 3.0)
                            });
                            let base = c.unwrap_or([200.0; 3]);
                            base.map(|v| (v * (0.35 + 0.65 * lit)).round().clamp(0.0, 255.0) as u8)
                        }
                    }
                }
            };
            px
        })
        .collect()
}
