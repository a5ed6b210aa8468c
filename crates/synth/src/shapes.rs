//! Primitives meshed into one labelled triangle mesh, each face remembering its material.
//!
//! Every primitive is emitted as triangles counter-clockwise seen from outside (from the
//! inside for the room's walls), flat faces subdivided into cells no larger than
//! [`Builder::cell`] so the ground-truth mesh has a roughly even vertex density (vertex
//! based metrics sample it). Curved primitives carry analytic per-vertex normals used
//! only for smooth shading; depth and normal maps come from the triangles themselves.

use crate::texture::Material;
use geom::TriMesh;
use glam::{DMat3, DVec3};
use std::f64::consts::{PI, TAU};

/// Collects geometry, per-face labels and materials.
#[derive(Debug, Default)]
pub struct Builder {
    pub vertices: Vec<DVec3>,
    pub normals: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    pub labels: Vec<u8>,
    pub face_material: Vec<u16>,
    pub materials: Vec<Material>,
    /// Largest edge of the cells flat faces are split into (metres).
    pub cell: f64,
    /// Scene seed, mixed into each material's texture seed.
    pub seed: u64,
}

/// An oriented box: centre, half extents along its local axes, yaw about +z.
#[derive(Debug, Clone, Copy)]
pub struct Cuboid {
    pub center: DVec3,
    pub half: DVec3,
    pub yaw: f64,
}

impl Cuboid {
    /// A box standing on height `z0` with footprint centre (x, y).
    pub fn standing(x: f64, y: f64, z0: f64, size: DVec3, yaw: f64) -> Self {
        Cuboid { center: DVec3::new(x, y, z0 + 0.5 * size.z), half: 0.5 * size, yaw }
    }

    pub fn axes(&self) -> DMat3 {
        DMat3::from_rotation_z(self.yaw)
    }

    /// True when `p` is inside the box grown by `margin`.
    #[cfg_attr(not(test), allow(dead_code))]
    pub fn contains(&self, p: DVec3, margin: f64) -> bool {
        let local = self.axes().transpose() * (p - self.center);
        local.abs().cmple(self.half + DVec3::splat(margin)).all()
    }

    pub fn top(&self) -> f64 {
        self.center.z + self.half.z
    }
}

impl Builder {
    pub fn new(seed: u64, cell: f64) -> Self {
        Builder { seed, cell, ..Default::default() }
    }

    /// Registers a material (its texture seed derived from the scene seed) and returns
    /// its index.
    pub fn material(&mut self, mut m: Material) -> u16 {
        let index = self.materials.len() as u16;
        m.seed = crate::rng::mix(self.seed ^ crate::rng::mix(index as u64 + 1));
        self.materials.push(m);
        index
    }

    fn vertex(&mut self, p: DVec3, n: DVec3) -> u32 {
        self.vertices.push(p);
        self.normals.push(n);
        (self.vertices.len() - 1) as u32
    }

    fn face(&mut self, f: [u32; 3], label: u8, material: u16) {
        self.faces.push(f);
        self.labels.push(label);
        self.face_material.push(material);
    }

    /// A planar parallelogram `origin + s·u + t·v`, s, t ∈ [0, 1], split into cells; its
    /// normal is along u × v.
    pub fn quad(&mut self, origin: DVec3, u: DVec3, v: DVec3, label: u8, material: u16) {
        let nu = ((u.length() / self.cell).ceil() as u32).max(1);
        let nv = ((v.length() / self.cell).ceil() as u32).max(1);
        let n = u.cross(v).normalize_or_zero();
        let base = self.vertices.len() as u32;
        for j in 0..=nv {
            for i in 0..=nu {
                let p = origin + u * (i as f64 / nu as f64) + v * (j as f64 / nv as f64);
                self.vertex(p, n);
            }
        }
        let idx = |i: u32, j: u32| base + j * (nu + 1) + i;
        for j in 0..nv {
            for i in 0..nu {
                let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                self.face([a, b, c], label, material);
                self.face([a, c, d], label, material);
            }
        }
    }

    /// A box with outward faces; `bottom = false` leaves out the face resting on
    /// something (it can never be seen, and the metrics should not ask for it).
    pub fn cuboid(&mut self, b: &Cuboid, bottom: bool, label: u8, material: u16) {
        let r = b.axes();
        let (ex, ey, ez) = (r.x_axis * b.half.x, r.y_axis * b.half.y, r.z_axis * b.half.z);
        let c = b.center;
        // Each face: a corner and two edges whose cross product points outward.
        let faces = [
            (c + ex - ey - ez, 2.0 * ey, 2.0 * ez), // +x
            (c - ex - ey - ez, 2.0 * ez, 2.0 * ey), // −x
            (c - ex + ey - ez, 2.0 * ez, 2.0 * ex), // +y
            (c - ex - ey - ez, 2.0 * ex, 2.0 * ez), // −y
            (c - ex - ey + ez, 2.0 * ex, 2.0 * ey), // +z
            (c - ex - ey - ez, 2.0 * ey, 2.0 * ex), // −z
        ];
        for (k, (o, u, v)) in faces.into_iter().enumerate() {
            if k == 5 && !bottom {
                continue;
            }
            self.quad(o, u, v, label, material);
        }
    }

    /// A UV sphere with `segments` around and `rings` from pole to pole.
    pub fn sphere(&mut self, center: DVec3, radius: f64, segments: u32, rings: u32, label: u8, material: u16) {
        let base = self.vertices.len() as u32;
        let top = self.vertex(center + DVec3::Z * radius, DVec3::Z);
        for j in 1..rings {
            let phi = PI * j as f64 / rings as f64;
            for i in 0..segments {
                let th = TAU * i as f64 / segments as f64;
                let n = DVec3::new(phi.sin() * th.cos(), phi.sin() * th.sin(), phi.cos());
                self.vertex(center + n * radius, n);
            }
        }
        let bottom = self.vertex(center - DVec3::Z * radius, -DVec3::Z);
        let ring = |j: u32, i: u32| base + 1 + (j - 1) * segments + (i % segments);
        for i in 0..segments {
            self.face([top, ring(1, i), ring(1, i + 1)], label, material);
            self.face([bottom, ring(rings - 1, i + 1), ring(rings - 1, i)], label, material);
        }
        for j in 1..rings - 1 {
            for i in 0..segments {
                let (a, b, c, d) = (ring(j, i), ring(j + 1, i), ring(j + 1, i + 1), ring(j, i + 1));
                self.face([a, b, c], label, material);
                self.face([a, c, d], label, material);
            }
        }
    }

    /// A torus about the vertical axis through `center`: `radii` = (major, minor), a tube
    /// of radius `minor` around a circle of radius `major`.
    pub fn torus(&mut self, center: DVec3, radii: (f64, f64), segments: u32, tube: u32, label: u8, material: u16) {
        let (major, minor) = radii;
        let base = self.vertices.len() as u32;
        for i in 0..segments {
            let th = TAU * i as f64 / segments as f64;
            let radial = DVec3::new(th.cos(), th.sin(), 0.0);
            for j in 0..tube {
                let ph = TAU * j as f64 / tube as f64;
                let n = radial * ph.cos() + DVec3::Z * ph.sin();
                self.vertex(center + radial * major + n * minor, n);
            }
        }
        let idx = |i: u32, j: u32| base + (i % segments) * tube + (j % tube);
        for i in 0..segments {
            for j in 0..tube {
                let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                self.face([a, b, c], label, material);
                self.face([a, c, d], label, material);
            }
        }
    }

    /// A vertical cylinder standing on `base` (its bottom cap left out: it rests on
    /// something) with a top cap.
    pub fn cylinder(&mut self, base: DVec3, radius: f64, height: f64, segments: u32, label: u8, material: u16) {
        let stacks = ((height / self.cell).ceil() as u32).max(1);
        let first = self.vertices.len() as u32;
        for k in 0..=stacks {
            let z = height * k as f64 / stacks as f64;
            for i in 0..segments {
                let th = TAU * i as f64 / segments as f64;
                let n = DVec3::new(th.cos(), th.sin(), 0.0);
                self.vertex(base + n * radius + DVec3::Z * z, n);
            }
        }
        let idx = |k: u32, i: u32| first + k * segments + (i % segments);
        for k in 0..stacks {
            for i in 0..segments {
                let (a, b, c, d) = (idx(k, i), idx(k, i + 1), idx(k + 1, i + 1), idx(k + 1, i));
                self.face([a, b, c], label, material);
                self.face([a, c, d], label, material);
            }
        }
        let cap = self.vertex(base + DVec3::Z * height, DVec3::Z);
        let ring: Vec<u32> = (0..segments)
            .map(|i| {
                let th = TAU * i as f64 / segments as f64;
                self.vertex(base + DVec3::new(th.cos(), th.sin(), 0.0) * radius + DVec3::Z * height, DVec3::Z)
            })
            .collect();
        for i in 0..segments as usize {
            self.face([cap, ring[i], ring[(i + 1) % segments as usize]], label, material);
        }
    }

    /// An arbitrary triangle mesh (vertices already placed in the world frame), shaded
    /// smoothly with area-weighted vertex normals.
    pub fn mesh(&mut self, vertices: &[DVec3], faces: &[[u32; 3]], label: u8, material: u16) {
        let base = self.vertices.len() as u32;
        let mut normals = vec![DVec3::ZERO; vertices.len()];
        for f in faces {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            // |cross| is twice the area: the sum weights each face by its area.
            let n = (b - a).cross(c - a);
            for &i in f {
                normals[i as usize] += n;
            }
        }
        for (&p, n) in vertices.iter().zip(normals) {
            self.vertex(p, n.normalize_or_zero());
        }
        for f in faces {
            self.face(f.map(|i| base + i), label, material);
        }
    }

    /// The labelled triangle mesh (vertex normals are the shading normals).
    pub fn to_mesh(&self) -> TriMesh {
        let f32x3 = |v: &DVec3| [v.x as f32, v.y as f32, v.z as f32];
        TriMesh {
            vertices: self.vertices.iter().map(f32x3).collect(),
            faces: self.faces.clone(),
            normals: Some(self.normals.iter().map(f32x3).collect()),
            colors: None,
            face_labels: Some(self.labels.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texture::Albedo;

    fn builder() -> (Builder, u16) {
        let mut b = Builder::new(1, 0.1);
        let m = b.material(Material { albedo: Albedo::Plain([0.5; 3]), specular: 0.0, shininess: 1.0, seed: 0 });
        (b, m)
    }

    #[test]
    fn closed_primitives_are_outward_and_have_the_right_volume() {
        // Volumes: box 0.3·0.4·0.5 = 0.06; sphere 4/3 π r³ (the tessellation is inscribed,
        // so slightly less); torus 2π² R r².
        let (mut b, m) = builder();
        b.cuboid(
            &Cuboid { center: DVec3::new(1.0, 2.0, 3.0), half: DVec3::new(0.15, 0.2, 0.25), yaw: 0.4 },
            true,
            3,
            m,
        );
        let v = b.to_mesh().signed_volume();
        assert!((v - 0.06).abs() < 1e-6, "{v}");
        let (mut b, m) = builder();
        b.sphere(DVec3::new(0.5, 0.0, 1.0), 0.3, 64, 32, 3, m);
        let v = b.to_mesh().signed_volume();
        let exact = 4.0 / 3.0 * PI * 0.027;
        assert!(v > 0.98 * exact && v < exact, "{v} vs {exact}");
        let (mut b, m) = builder();
        b.torus(DVec3::new(0.0, 1.0, 0.0), (0.2, 0.06), 64, 24, 3, m);
        let v = b.to_mesh().signed_volume();
        let exact = 2.0 * PI * PI * 0.2 * 0.0036;
        assert!(v > 0.97 * exact && v < exact, "{v} vs {exact}");
        // Vertex normals agree with face normals' side.
        let mesh = b.to_mesh();
        for f in 0..mesh.faces.len() {
            let n = mesh.face_normal_scaled(f);
            let vn = mesh.normals.as_ref().unwrap()[mesh.faces[f][0] as usize];
            assert!(n.dot(DVec3::new(vn[0] as f64, vn[1] as f64, vn[2] as f64)) > 0.0);
        }
    }

    #[test]
    fn quads_are_subdivided() {
        let (mut b, m) = builder();
        b.quad(DVec3::ZERO, DVec3::X * 1.0, DVec3::Y * 0.25, 0, m);
        assert_eq!(b.faces.len(), 2 * 10 * 3);
        assert!((b.to_mesh().area() - 0.25).abs() < 1e-9);
    }
}
