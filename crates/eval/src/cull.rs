//! Culling meshes by cameras: which vertices a set of views observes, with or without an
//! occlusion test against the mesh itself (cast with geom's BVH), and which faces to keep.
//!
//! The protocols differ in details that change numbers, so each is a parameter here:
//! * the frustum test ([`FrustumRule`]): GO-Surf accepts projections with
//!   `0 ≤ u ≤ W − 1`, `0 ≤ v ≤ H − 1`, `z > 0`; NICE-SLAM (and MonoSDF's Replica script)
//!   `0 < u < W`, `0 < v < H`, `z ≥ 0`;
//! * the occlusion test ([`Occlusion`]): GO-Surf renders the mesh's depth from each camera
//!   and calls a vertex observed when its camera z is below the rendered depth at its pixel
//!   plus 2 cm. We cast the ray from the camera to the vertex instead: the vertex is hidden
//!   when the ray hits the mesh at a distance `t < |p − c| − tolerance / cos θ`, where
//!   `cos θ = z / |p − c|` turns the z-depth tolerance into a distance along the ray. This
//!   is the same test on the exact ray through the vertex rather than through the centre
//!   of the pixel it falls in (they differ only where depth jumps inside one pixel). The
//!   BVH's triangles are double-sided, as GO-Surf's two-pass ("double-sided") depth render.
//!   Rays are aimed a micrometre-scale distance off the vertex (see `NUDGE`), so they do
//!   not slip through the shared edges of round-numbered synthetic meshes.
//!
//! Projections use the camera's distortion; for distorted cameras, a point whose ideal
//! (undistorted) projection lies more than half an image outside the image is rejected
//! before distorting, because the distortion polynomial can fold far-away points back
//! into the image.

use geom::{Aabb, Bvh, Intrinsics, Pose, Ray, TriMesh};
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One camera: intrinsics and camera-to-world pose (OpenCV axes, the dataset's world
/// frame, the meshes' units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    pub intrinsics: Intrinsics,
    pub pose: Pose,
}

impl View {
    pub fn new(intrinsics: Intrinsics, pose: Pose) -> Self {
        View { intrinsics, pose }
    }

    /// The point's camera coordinates when it projects inside the image under `rule`.
    pub fn sees(&self, p: DVec3, rule: FrustumRule) -> Option<DVec3> {
        let k = &self.intrinsics;
        let pc = self.pose.world_to_camera(p);
        if pc.z.is_nan() || pc.z <= 0.0 {
            // z = 0 (allowed by NICE-SLAM's `z ≥ 0`) projects to infinity: never inside.
            return None;
        }
        if !k.distortion.is_none() {
            let (w, h) = (k.width as f64, k.height as f64);
            let (u, v) = (k.fx * pc.x / pc.z + k.cx, k.fy * pc.y / pc.z + k.cy);
            if u < -0.5 * w || u > 1.5 * w || v < -0.5 * h || v > 1.5 * h {
                return None;
            }
        }
        let px = k.project(pc)?;
        let (w, h) = (k.width as f64, k.height as f64);
        let inside = match rule {
            FrustumRule::GoSurf => px.x >= 0.0 && px.x <= w - 1.0 && px.y >= 0.0 && px.y <= h - 1.0,
            FrustumRule::NiceSlam => px.x > 0.0 && px.x < w && px.y > 0.0 && px.y < h,
        };
        inside.then_some(pc)
    }
}

/// Which image-range test decides that a point lies in a camera's frustum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrustumRule {
    /// `0 ≤ u ≤ W − 1`, `0 ≤ v ≤ H − 1`, `z > 0` (GO-Surf's `cull_from_one_pose`).
    GoSurf,
    /// `0 < u < W`, `0 < v < H`, `z ≥ 0` (NICE-SLAM's and MonoSDF's `cull_mesh`).
    NiceSlam,
}

/// The occlusion test of a visibility count.
#[derive(Debug, Clone, Copy)]
pub struct Occlusion<'a> {
    /// Ray caster over the surface that may hide points (the mesh being culled).
    pub bvh: &'a Bvh,
    /// How far behind the visible surface, in camera z, a point still counts as seen
    /// (GO-Surf: 2 cm).
    pub tolerance: f64,
    /// Points farther than this in camera z are never seen (GO-Surf renders depth with a
    /// far plane of 10 m and its test fails where nothing was rendered).
    pub far: f64,
}

/// Direction in which occlusion rays are aimed off their vertex, by `NUDGE_SCALE` of the
/// distance (a few micrometres at room scale, far below the 2 cm tolerance). Meshes and
/// cameras with round coordinates (synthetic scenes, grids) otherwise aim rays exactly
/// along the edges shared by two triangles, where the ray–triangle test may miss both and
/// let a hidden vertex be "seen" through the crack; a nudge in a direction with irrational
/// components moves the crossing off the edge: (1, √2, √3)/√6.
const NUDGE: DVec3 = DVec3::new(0.408_248_290_463_863, 0.577_350_269_189_626, std::f64::consts::FRAC_1_SQRT_2);
const NUDGE_SCALE: f64 = 1e-6;

/// For every point, in how many views it is observed (in the frustum and, with an
/// occlusion test, not hidden), counting at most `stop_at` (counting stops there, which
/// spares ray casts when only "at least `stop_at` views" matters).
pub fn count_observations(
    points: &[[f32; 3]],
    views: &[View],
    rule: FrustumRule,
    occlusion: Option<Occlusion<'_>>,
    stop_at: u32,
) -> Vec<u32> {
    points
        .par_iter()
        .with_min_len(512)
        .map(|p| {
            let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let mut seen = 0u32;
            for view in views {
                if seen >= stop_at {
                    break;
                }
                let Some(pc) = view.sees(p, rule) else { continue };
                if let Some(occ) = &occlusion {
                    if pc.z > occ.far {
                        continue;
                    }
                    let c = view.pose.center();
                    let dist = (p - c).length();
                    let cos = pc.z / dist;
                    let t_max = dist - occ.tolerance / cos;
                    if t_max > geom::bvh::T_MIN {
                        let target = p + NUDGE * (NUDGE_SCALE * dist);
                        let ray = Ray { origin: c, direction: (target - c).normalize(), z_scale: cos };
                        if occ.bvh.occluded(&ray, t_max) {
                            continue;
                        }
                    }
                }
                seen += 1;
            }
            seen
        })
        .collect()
}

/// Faces with at least one corner inside `bounds` grown by `margin` on every side
/// (GO-Surf's `cull_by_bounds` with its 2 cm margin, then "any corner inside").
pub fn faces_touching_bounds(mesh: &TriMesh, bounds: &Aabb, margin: f64) -> Vec<bool> {
    let b = bounds.padded(margin);
    let inside: Vec<bool> =
        mesh.vertices.par_iter().map(|v| b.contains(DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64))).collect();
    mesh.faces.par_iter().map(|f| f.iter().any(|&i| inside[i as usize])).collect()
}

/// Faces whose bounding box overlaps `bounds` grown by `margin`: a superset of
/// [`faces_touching_bounds`] that holds for every subdivision of the face, so it may be
/// applied before subdividing without changing the result.
pub fn faces_overlapping_bounds(mesh: &TriMesh, bounds: &Aabb, margin: f64) -> Vec<bool> {
    let b = bounds.padded(margin);
    mesh.faces
        .par_iter()
        .map(|f| {
            let fb = Aabb::from_points(&f.map(|i| mesh.vertex(i)));
            fb.min.cmple(b.max).all() && fb.max.cmpge(b.min).all()
        })
        .collect()
}

/// Faces with at least one corner observed in `min_views` views or more.
pub fn faces_with_observed_corner(mesh: &TriMesh, counts: &[u32], min_views: u32) -> Vec<bool> {
    mesh.faces.par_iter().map(|f| f.iter().any(|&i| counts[i as usize] >= min_views)).collect()
}

/// The mesh restricted to the faces where `keep` is true ([`TriMesh::keep_faces`]).
pub fn keep_faces(mesh: &TriMesh, keep: &[bool]) -> TriMesh {
    mesh.keep_faces(keep)
}

#[cfg(test)]
mod tests {
    use super::*;
    use geom::Distortion;

    fn camera_at_origin_looking_x() -> View {
        let pose = Pose::look_at(DVec3::ZERO, DVec3::X, DVec3::Z).unwrap();
        View::new(Intrinsics::pinhole(100.0, 100.0, 50.0, 50.0, 100, 100), pose)
    }

    /// A square of side 2 in the plane x = `x`, centred on the x axis.
    fn wall(x: f32) -> TriMesh {
        TriMesh {
            vertices: vec![[x, -1.0, -1.0], [x, 1.0, -1.0], [x, 1.0, 1.0], [x, -1.0, 1.0]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        }
    }

    #[test]
    fn frustum_rules_differ_on_the_border() {
        let v = camera_at_origin_looking_x();
        // Pixel u = 99.5 (between W − 1 and W) at depth 1: camera x = (99.5 − 50)/100.
        // World: camera +x is world −y (right-handed, looking along +x with z up).
        let p = v.pose.camera_to_world(DVec3::new(0.495, 0.0, 1.0));
        assert!(v.sees(p, FrustumRule::GoSurf).is_none());
        assert!(v.sees(p, FrustumRule::NiceSlam).is_some());
        let behind = DVec3::new(-1.0, 0.0, 0.0);
        assert!(v.sees(behind, FrustumRule::NiceSlam).is_none());
    }

    #[test]
    fn occlusion_uses_the_z_tolerance() {
        // A wide camera (90° field of view) in front of a large wall at x = 1.
        let mut v = camera_at_origin_looking_x();
        v.intrinsics.fx = 50.0;
        v.intrinsics.fy = 50.0;
        let mut w = wall(1.0);
        for p in &mut w.vertices {
            p[1] *= 4.0;
            p[2] *= 4.0;
        }
        let bvh = Bvh::build(&w);
        let occ = Occlusion { bvh: &bvh, tolerance: 0.02, far: 10.0 };
        // On the axis: 1.5 cm behind the wall is seen, 2.5 cm is hidden.
        let pts = [[1.015, 0.0, 0.0], [1.025, 0.0, 0.0], [0.9, 0.0, 0.0]];
        let c = count_observations(&pts, &[v], FrustumRule::GoSurf, Some(occ), 10);
        assert_eq!(c, vec![1, 0, 1]);
        // At 40° off axis, 1.5 cm behind the wall in z is 1.96 cm along the ray and
        // 1.9 cm in z is 2.48 cm along it: both are seen, because the tolerance is on
        // depth, not on ray length; 2.1 cm in z is hidden.
        let t = 40f64.to_radians().tan();
        let at = |z: f64| {
            let p = v.pose.camera_to_world(DVec3::new(t * z, 0.0, z));
            [p.x as f32, p.y as f32, p.z as f32]
        };
        let pts = [at(1.015), at(1.019), at(1.021)];
        let c = count_observations(&pts, &[v], FrustumRule::GoSurf, Some(occ), 10);
        assert_eq!(c, vec![1, 1, 0]);
        // Beyond the far plane nothing is seen.
        let far = Occlusion { far: 0.5, ..occ };
        assert_eq!(count_observations(&[[0.9, 0.0, 0.0]], &[v], FrustumRule::GoSurf, Some(far), 10), vec![0]);
    }

    #[test]
    fn counts_stop_and_faces_follow_corners() {
        let v = camera_at_origin_looking_x();
        let pts = [[1.0f32, 0.0, 0.0]];
        assert_eq!(count_observations(&pts, &[v; 5], FrustumRule::NiceSlam, None, 3), vec![3]);
        let mut m = wall(2.0);
        m.face_labels = Some(vec![7, 9]);
        let counts = [0, 0, 0, 1];
        let keep = faces_with_observed_corner(&m, &counts, 1);
        assert_eq!(keep, vec![false, true]);
        let k = keep_faces(&m, &keep);
        assert_eq!(k.faces, vec![[0, 1, 2]]);
        assert_eq!(k.vertices, vec![m.vertices[0], m.vertices[2], m.vertices[3]]);
        assert_eq!(k.face_labels, Some(vec![9]));
    }

    #[test]
    fn bounds_tests() {
        let m = wall(1.0);
        let b = Aabb::new(DVec3::new(0.0, -0.5, -0.5), DVec3::new(0.99, 0.5, 0.5));
        assert_eq!(faces_touching_bounds(&m, &b, 0.02), vec![false, false]);
        assert_eq!(faces_overlapping_bounds(&m, &b, 0.02), vec![true, true]);
        let far = Aabb::new(DVec3::splat(5.0), DVec3::splat(6.0));
        assert_eq!(faces_overlapping_bounds(&m, &far, 0.02), vec![false, false]);
    }

    #[test]
    fn strong_distortion_does_not_fold_points_back() {
        let mut v = camera_at_origin_looking_x();
        v.intrinsics.distortion = Distortion { k1: -0.5, ..Distortion::NONE };
        // Far off-axis: the ideal projection is 20 image widths away.
        let p = v.pose.camera_to_world(DVec3::new(10.0, 0.0, 1.0));
        assert!(v.sees(p, FrustumRule::NiceSlam).is_none());
    }
}
