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

/// Per-vertex colours showing each vertex's signed distance to a reference surface (the
/// ground truth): white on it, red in front of it (on the side its normals point to, the
/// room's inside for a room), blue behind it, saturated at `scale` (world units) and
/// beyond. The reference is `gt` sampled at `density` points per unit area (at least
/// 10,000, at most 4 million points); the sign is that of the offset along the nearest
/// sample's face normal, the magnitude the distance to that sample. For `nerfprior view
/// --error-to`: where a mesh misses the truth, and whether it stands in front or behind.
pub fn error_colors(mesh: &TriMesh, gt: &TriMesh, scale: f64, density: f64) -> Vec<[u8; 3]> {
    let area: f64 = (0..gt.faces.len()).map(|f| gt.face_area(f)).filter(|a| a.is_finite()).sum();
    let count = (area * density).clamp(10_000.0, 4.0e6) as usize;
    let s = crate::sample::sample_surface(gt, count, 0);
    let tree = crate::KdTree::build(&s.points);
    tree.nearest_many(&mesh.vertices)
        .iter()
        .zip(&mesh.vertices)
        .map(|(nb, v)| {
            if nb.index == u32::MAX || !nb.distance.is_finite() {
                return [128, 128, 128];
            }
            let (q, n) = (s.points[nb.index as usize], s.normals[nb.index as usize]);
            let along: f64 = (0..3).map(|a| (v[a] as f64 - q[a] as f64) * n[a] as f64).sum();
            signed_error_color(along.signum() * nb.distance as f64, scale)
        })
        .collect()
}

/// The reference density [`error_colors`] needs at saturation `scale`: samples about
/// `scale / 20` apart, so that the colours resolve a twentieth of the scale.
pub fn error_density(scale: f64) -> f64 {
    400.0 / (scale * scale)
}

/// The diverging colour of a signed error `e` at saturation `scale`: white at 0, pure red
/// at `+scale` and beyond, pure blue at `−scale` and beyond.
pub fn signed_error_color(e: f64, scale: f64) -> [u8; 3] {
    let t = (e / scale).clamp(-1.0, 1.0);
    let fade = (255.0 * (1.0 - t.abs())).round() as u8;
    if t >= 0.0 {
        [255, fade, fade]
    } else {
        [fade, fade, 255]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(z: f32) -> TriMesh {
        TriMesh {
            vertices: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        }
    }

    #[test]
    fn error_colors_are_white_on_the_truth_red_in_front_blue_behind() {
        let gt = square(0.0);
        // Vertices on the plane, 2 cm and 10 cm in front (along +z, the faces' normal), 2 cm behind.
        let probe = TriMesh {
            vertices: vec![[0.5, 0.5, 0.0], [0.5, 0.5, 0.02], [0.5, 0.5, 0.1], [0.5, 0.5, -0.02]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        };
        let c = error_colors(&probe, &gt, 0.05, 1.0e6);
        // On the plane: white up to the sample spacing (~1 mm at 10^6 per unit area).
        assert!(c[0].iter().all(|&v| v >= 245), "{:?}", c[0]);
        assert_eq!(c[1][0], 255);
        assert!((c[1][1] as i32 - 153).abs() <= 6, "{:?}", c[1]);
        assert_eq!(c[2], [255, 0, 0]);
        assert_eq!(c[3][2], 255);
        assert!(c[3][0] == c[3][1] && (c[3][0] as i32 - 153).abs() <= 6, "{:?}", c[3]);
    }
}
