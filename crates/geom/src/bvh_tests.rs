/// Rays through the shared edge (and the shared corner) of a quad's two triangles, with
/// the round numbers that make both edge tests round to "outside", still hit.
#[test]
fn shared_edges_are_watertight() {
    let mesh = crate::TriMesh {
        vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        faces: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let bvh = Bvh::build(&mesh);
    for k in 0..200 {
        let a = k as f64 / 199.0;
        let origin = glam::DVec3::new(0.3 + 0.1 * a, -0.7 + 0.05 * a, 2.0 + a);
        for target in [glam::DVec3::new(a, a, 0.0), glam::DVec3::new(0.0, 0.0, 0.0), glam::DVec3::new(1.0, 1.0, 0.0)] {
            let direction = (target - origin).normalize();
            let ray = crate::Ray { origin, direction, z_scale: 1.0 };
            assert!(bvh.intersect(&ray, f64::INFINITY).is_some(), "ray to {target:?} slipped through");
        }
    }
}

use super::*;
use glam::DVec3;

/// The workspace's generator with the draws these tests use.
struct Rng(crate::rng::Rng);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0.next_f64()
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        self.0.range_f64(a, b)
    }
    fn dir(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            if v.length_squared() > 1e-4 && v.length_squared() <= 1.0 {
                return v.normalize();
            }
        }
    }
}

fn ray(o: DVec3, d: DVec3) -> Ray {
    Ray { origin: o, direction: d.normalize(), z_scale: 1.0 }
}

/// The unit cube [0, 1]³ with outward, counter-clockwise faces.
fn cube() -> TriMesh {
    let v = (0..8).map(|i| [(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32]).collect();
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let faces = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    TriMesh { vertices: v, faces, ..Default::default() }
}

fn brute(mesh: &TriMesh, r: &Ray, t_max: f64) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    for (f, face) in mesh.faces.iter().enumerate() {
        let [a, b, c] = face.map(|i| mesh.vertices[i as usize]);
        let tri = [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]];
        let limit = best.map_or(t_max, |h| h.t);
        if let Some((t, u, v)) = intersect_triangle(&tri, r, T_MIN, limit) {
            best = Some(Hit { t, face: f as u32, u, v });
        }
    }
    best
}

#[test]
fn hits_a_triangle_at_known_t() {
    let mesh = TriMesh {
        vertices: vec![[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1.0, 2.0]],
        faces: vec![[0, 1, 2]],
        ..Default::default()
    };
    let bvh = Bvh::build(&mesh);
    let h = bvh.intersect(&ray(DVec3::new(0.25, 0.5, 0.0), DVec3::Z), f64::INFINITY).unwrap();
    assert!((h.t - 2.0).abs() < 1e-12);
    // Barycentrics: p = a + u (b − a) + v (c − a).
    assert!((h.u - 0.25).abs() < 1e-12 && (h.v - 0.5).abs() < 1e-12);
    // Beyond t_max, behind the origin, or outside the triangle: no hit.
    assert!(bvh.intersect(&ray(DVec3::new(0.25, 0.5, 0.0), DVec3::Z), 1.9).is_none());
    assert!(bvh.intersect(&ray(DVec3::new(0.25, 0.5, 3.0), DVec3::Z), f64::INFINITY).is_none());
    assert!(bvh.intersect(&ray(DVec3::new(0.8, 0.8, 0.0), DVec3::Z), f64::INFINITY).is_none());
    // Oblique ray: from (0,0,0) towards (0.2, 0.2, 2), length √(0.08 + 4).
    let d = DVec3::new(0.2, 0.2, 2.0);
    let h = bvh.intersect(&ray(DVec3::ZERO, d), f64::INFINITY).unwrap();
    assert!((h.t - d.length()).abs() < 1e-12);
}

#[test]
fn hits_the_unit_cube() {
    let mesh = cube();
    let bvh = Bvh::build(&mesh);
    // From outside along −x at distance 2 from the face x = 1.
    let h = bvh.intersect(&ray(DVec3::new(3.0, 0.5, 0.5), -DVec3::X), f64::INFINITY).unwrap();
    assert!((h.t - 2.0).abs() < 1e-12);
    let n = mesh.face_normal_scaled(h.face as usize).normalize();
    assert!((n - DVec3::X).length() < 1e-12, "{n:?}");
    // From inside, the far wall.
    let h = bvh.intersect(&ray(DVec3::new(0.5, 0.25, 0.5), DVec3::Y), f64::INFINITY).unwrap();
    assert!((h.t - 0.75).abs() < 1e-12);
    // Along a diagonal through a corner region.
    let h = bvh.intersect(&ray(DVec3::splat(-1.0), DVec3::ONE), f64::INFINITY).unwrap();
    assert!((h.t - 3f64.sqrt()).abs() < 1e-9);
    assert!(bvh.occluded(&ray(DVec3::new(3.0, 0.5, 0.5), -DVec3::X), 2.5));
    assert!(!bvh.occluded(&ray(DVec3::new(3.0, 0.5, 0.5), -DVec3::X), 1.5));
    assert!(!bvh.occluded(&ray(DVec3::new(3.0, 0.5, 0.5), DVec3::X), f64::INFINITY));
    // A ray in the plane of a face, parallel to it, grazing: must not panic.
    let _ = bvh.intersect(&ray(DVec3::new(-1.0, 0.0, 0.5), DVec3::X), f64::INFINITY);
}

#[test]
fn empty_and_invalid_meshes() {
    let bvh = Bvh::build(&TriMesh::default());
    assert!(bvh.is_empty());
    assert!(bvh.intersect(&ray(DVec3::ZERO, DVec3::Z), f64::INFINITY).is_none());
    let mesh = TriMesh {
        vertices: vec![[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [f32::NAN, 1.0, 1.0]],
        faces: vec![[0, 1, 2], [0, 1, 7]],
        ..Default::default()
    };
    assert!(Bvh::build(&mesh).is_empty());
}

/// A triangle soup of many sizes plus a closed box: deep trees, overlapping boxes,
/// shared edges.
fn random_mesh(rng: &mut Rng, n: usize) -> TriMesh {
    let mut mesh = cube();
    for _ in 0..n {
        let c = DVec3::new(rng.range(-2.0, 3.0), rng.range(-2.0, 3.0), rng.range(-2.0, 3.0));
        let s = if rng.next() < 0.1 { 1.5 } else { 0.15 };
        let base = mesh.vertices.len() as u32;
        for _ in 0..3 {
            let p = c + rng.dir() * s * rng.next();
            mesh.vertices.push([p.x as f32, p.y as f32, p.z as f32]);
        }
        mesh.faces.push([base, base + 1, base + 2]);
    }
    // A fan sharing one vertex and edges, where rays through shared edges land.
    let hub = mesh.vertices.len() as u32;
    mesh.vertices.push([0.5, 0.5, 4.0]);
    for k in 0..=32 {
        let a = k as f64 / 32.0 * std::f64::consts::TAU;
        mesh.vertices.push([0.5 + a.cos() as f32, 0.5 + a.sin() as f32, 4.0]);
    }
    for k in 0..32 {
        mesh.faces.push([hub, hub + 1 + k, hub + 2 + k]);
    }
    mesh
}

#[test]
fn agrees_with_brute_force() {
    let mut rng = Rng(crate::rng::Rng::from_state(7));
    let mesh = random_mesh(&mut rng, 3000);
    let bvh = Bvh::build(&mesh);
    assert_eq!(bvh.len(), mesh.faces.len());
    let mut hits = 0;
    for i in 0..4000 {
        let o = if i % 4 == 0 {
            DVec3::new(0.5, 0.5, 0.5)
        } else {
            DVec3::new(rng.range(-4.0, 5.0), rng.range(-4.0, 5.0), rng.range(-4.0, 6.0))
        };
        // Aim at the scene so most rays hit something; some axis-aligned directions.
        let d = if i % 7 == 0 {
            [DVec3::X, DVec3::NEG_Y, DVec3::Z][i % 3]
        } else {
            (DVec3::new(rng.range(-2.0, 3.0), rng.range(-2.0, 3.0), rng.range(-2.0, 4.5)) - o).normalize()
        };
        let r = ray(o, d);
        let t_max = if i % 5 == 0 { rng.range(0.5, 4.0) } else { f64::INFINITY };
        let a = bvh.intersect(&r, t_max);
        let b = brute(&mesh, &r, t_max);
        match (a, b) {
            (Some(a), Some(b)) => {
                hits += 1;
                assert!((a.t - b.t).abs() < 1e-12, "ray {i}: {a:?} vs {b:?}");
                // Same face unless two faces are hit at the same distance (shared edge).
                if a.face != b.face {
                    assert!((a.t - b.t).abs() < 1e-12);
                }
            }
            (None, None) => {}
            other => panic!("ray {i}: bvh and brute force disagree: {other:?}"),
        }
        assert_eq!(bvh.occluded(&r, t_max), b.is_some(), "ray {i}");
    }
    assert!(hits > 2000, "too few hits ({hits}) to test anything");
    // The batch helpers agree with single queries.
    let rays: Vec<Ray> = (0..100).map(|_| ray(DVec3::new(0.5, 0.5, 0.5), rng.dir())).collect();
    let batch = bvh.intersect_many(&rays, f64::INFINITY);
    for (r, h) in rays.iter().zip(&batch) {
        assert_eq!(*h, bvh.intersect(r, f64::INFINITY));
    }
    let with_t: Vec<(Ray, f64)> = rays.iter().map(|r| (*r, 0.3)).collect();
    let occ = bvh.occluded_many(&with_t);
    for ((r, t), o) in with_t.iter().zip(&occ) {
        assert_eq!(*o, bvh.occluded(r, *t));
    }
}

#[test]
fn large_mesh_builds_in_parallel_and_agrees() {
    // Above the parallel threshold, so the concatenated subtrees are exercised.
    let mut rng = Rng(crate::rng::Rng::from_state(11));
    let mesh = random_mesh(&mut rng, 3 * PARALLEL_THRESHOLD);
    let bvh = Bvh::build(&mesh);
    for _ in 0..500 {
        let o = DVec3::new(rng.range(-3.0, 4.0), rng.range(-3.0, 4.0), rng.range(-3.0, 4.0));
        let r = ray(o, rng.dir());
        let a = bvh.intersect(&r, f64::INFINITY).map(|h| h.t);
        let b = brute(&mesh, &r, f64::INFINITY).map(|h| h.t);
        assert_eq!(a.is_some(), b.is_some());
        if let (Some(a), Some(b)) = (a, b) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
