//! The object scene: a composite object (a striped base block, a banded torus lying on it,
//! a checkered ball resting in the torus and a red post), or any mesh given as an
//! [`ObjectMesh`], on a 4 m × 4 m tiled ground, seen from an upper spherical cap of
//! cameras looking at it.
//!
//! World frame: metres, z up, the ground at z = 0, the object centred on the z axis.

use crate::render::{Light, World};
use crate::shapes::{Builder, Cuboid};
use crate::texture::{Albedo, Material};
use crate::{Layout, SynthError};
use geom::rng::Rng;
use geom::{label, Aabb, Intrinsics, Pose, TriMesh};
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Horizontal field of view of the object cameras.
pub const FOV_X_DEG: f64 = 48.0;
/// Half-size of the ground square (metres).
pub const GROUND_HALF: f64 = 2.0;
/// Camera elevation range above the ground plane, in degrees (the default of
/// [`crate::SynthConfig::elevation_deg`]).
pub const ELEVATION_DEG: (f64, f64) = (15.0, 70.0);
/// Camera distance to the object centre (metres, before jitter).
pub const DISTANCE: f64 = 1.6;
/// Largest extent a mesh object may be scaled to (metres): the cameras' frames hold
/// about 1.4 m at [`DISTANCE`].
pub const MAX_MESH_SIZE: f64 = 1.2;

/// Which axis of a mesh file points up (most OBJ files, the Stanford scans among them,
/// are y-up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    X,
    Y,
    Z,
}

impl std::str::FromStr for UpAxis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "x" => Ok(UpAxis::X),
            "y" => Ok(UpAxis::Y),
            "z" => Ok(UpAxis::Z),
            _ => Err(format!("unknown up axis '{s}' (expected x, y or z)")),
        }
    }
}

impl UpAxis {
    /// The rotation taking this axis to +z (proper, so the faces keep their orientation).
    fn to_z(self) -> DMat3 {
        match self {
            UpAxis::X => DMat3::from_rotation_y(-std::f64::consts::FRAC_PI_2),
            UpAxis::Y => DMat3::from_rotation_x(std::f64::consts::FRAC_PI_2),
            UpAxis::Z => DMat3::IDENTITY,
        }
    }
}

/// A mesh photographed in place of the composite object: rotated so `up` is +z, scaled
/// uniformly so its largest extent is `size` metres, centred on the z axis and standing
/// on the ground. Its faces get the label [`label::OBJECT`] and a solid texture.
#[derive(Debug, Clone)]
pub struct ObjectMesh {
    /// Where the mesh came from (recorded in `scene.json`).
    pub source: PathBuf,
    pub up: UpAxis,
    pub size: f64,
    /// The placed mesh in the world frame (only the vertices the faces use).
    vertices: Vec<DVec3>,
    faces: Vec<[u32; 3]>,
}

impl ObjectMesh {
    /// Reads a mesh file (OBJ or PLY) and places it; errors name the file.
    pub fn load(path: &Path, up: UpAxis, size: f64) -> Result<Self, SynthError> {
        let mesh = geom::read_mesh(path)?;
        Self::new(&mesh, path, up, size)
    }

    /// Places a mesh; `source` names it in errors and in `scene.json`.
    pub fn new(mesh: &TriMesh, source: &Path, up: UpAxis, size: f64) -> Result<Self, SynthError> {
        let invalid = |reason: String| SynthError::InvalidMesh { path: source.to_path_buf(), reason };
        if !(size > 0.0 && size <= MAX_MESH_SIZE) {
            return Err(invalid(format!("the object size must be in (0, {MAX_MESH_SIZE}] metres, got {size}")));
        }
        if mesh.faces.is_empty() {
            return Err(invalid("the mesh has no faces".into()));
        }
        // Keep only the vertices faces use, renumbered.
        let mut remap = vec![u32::MAX; mesh.vertices.len()];
        let mut used: Vec<DVec3> = Vec::new();
        let rot = up.to_z();
        let mut faces = Vec::with_capacity(mesh.faces.len());
        for f in &mesh.faces {
            let mut g = [0u32; 3];
            for (k, &i) in f.iter().enumerate() {
                let v = mesh.vertices.get(i as usize).ok_or_else(|| {
                    invalid(format!("a face uses vertex {i}, but the mesh has {} vertices", mesh.vertices.len()))
                })?;
                if remap[i as usize] == u32::MAX {
                    if !v.iter().all(|c| c.is_finite()) {
                        return Err(invalid(format!("vertex {i} is not finite ({:?})", v)));
                    }
                    remap[i as usize] = used.len() as u32;
                    used.push(rot * DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64));
                }
                g[k] = remap[i as usize];
            }
            faces.push(g);
        }
        let b = Aabb::from_points(&used);
        let extent = b.extent().max_element();
        if !(extent > 1e-9) {
            return Err(invalid("the mesh has no extent (all its vertices coincide)".into()));
        }
        let s = size / extent;
        let foot = DVec3::new(b.center().x, b.center().y, b.min.z);
        let vertices = used.into_iter().map(|p| (p - foot) * s).collect();
        Ok(ObjectMesh { source: source.to_path_buf(), up, size, vertices, faces })
    }

    /// The placed vertices (world frame, metres).
    pub fn vertices(&self) -> &[DVec3] {
        &self.vertices
    }

    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
}

fn mat(albedo: Albedo, specular: f32, shininess: f32) -> Material {
    Material { albedo, specular, shininess, seed: 0 }
}

pub(crate) fn build(
    views: usize,
    width: u32,
    height: u32,
    seed: u64,
    elevation_deg: (f64, f64),
    object: Option<&ObjectMesh>,
) -> Layout {
    let mut rng = Rng::from_state(seed ^ 0x4F42_4A45);
    let mut b = Builder::new(seed, 0.1);
    let tiles = b.material(mat(Albedo::Tiles { tile: 0.3, base: [0.40, 0.38, 0.34] }, 0.03, 15.0));
    let g = GROUND_HALF;
    b.quad(DVec3::new(-g, -g, 0.0), DVec3::X * 2.0 * g, DVec3::Y * 2.0 * g, label::FLOOR, tiles);

    let (obstacles, spheres) = match object {
        Some(o) => {
            // Colour features of about a tenth of the object.
            let solid = b.material(mat(Albedo::Solid { feature: 0.1 * o.size }, 0.2, 40.0));
            b.mesh(o.vertices(), o.faces(), label::OBJECT, solid);
            let bb = Aabb::from_points(o.vertices());
            (vec![Cuboid { center: bb.center(), half: 0.5 * bb.extent(), yaw: 0.0 }], Vec::new())
        }
        None => composite(&mut b, &mut rng),
    };

    let lights = vec![
        Light { position: DVec3::new(1.8, -1.2, 2.6), size: 0.4, power: [4.0, 3.8, 3.5], samples: 2, soft: 1.0 },
        Light { position: DVec3::new(-1.6, 1.4, 1.8), size: 0.4, power: [1.2, 1.3, 1.45], samples: 2, soft: 1.0 },
    ];
    let world = World::new(b, lights, [0.16, 0.16, 0.18], [0.62, 0.65, 0.70]);

    // The region of interest: the object's box with a margin, down into the ground a
    // little so the contact is inside.
    let object_box = object_bounds(&world.mesh);
    let bounds = Aabb::new(object_box.min - DVec3::new(0.1, 0.1, 0.05), object_box.max + DVec3::splat(0.1));
    let target = DVec3::new(0.0, 0.0, 0.5 * object_box.max.z);
    let intrinsics = Intrinsics::from_fov_x(FOV_X_DEG.to_radians(), width, height);
    let poses = cameras(views, target, elevation_deg, &mut rng);
    Layout { world, bounds, obstacles, spheres, poses, recorded: None, gains: None, intrinsics, fov_x_deg: FOV_X_DEG }
}

/// The composite object; returns the boxes and spheres cameras must keep out of.
fn composite(b: &mut Builder, rng: &mut Rng) -> (Vec<Cuboid>, Vec<(DVec3, f64)>) {
    // Finer cells on the object so it has a dense vertex sampling of its own.
    b.cell = 0.04;
    let yaw = rng.jitter(0.25);
    let base = Cuboid::standing(0.0, 0.0, 0.0, DVec3::new(0.7, 0.5, 0.25), yaw);
    let stripes =
        b.material(mat(Albedo::Stripes { a: [0.08, 0.22, 0.42], b: [0.62, 0.56, 0.45], period: 0.12 }, 0.1, 30.0));
    b.cuboid(&base, false, label::OBJECT, stripes);

    // Torus on the block; the ball rests on the torus's inner rim:
    // |ball centre − tube centre| = r + R_ball with the tube centre circle at radius `major`.
    let (major, minor) = (0.2, 0.06);
    let torus_c = DVec3::new(0.0, 0.0, base.top() + minor);
    let bands = b.material(mat(
        Albedo::Bands { center: torus_c, a: [0.60, 0.38, 0.05], b: [0.16, 0.05, 0.02], count: 12 },
        0.25,
        30.0,
    ));
    b.torus(torus_c, (major, minor), 96, 32, label::OBJECT, bands);
    let ball_r = 0.2;
    let lift = ((minor + ball_r).powi(2) - major * major).sqrt();
    let ball_c = torus_c + DVec3::Z * lift;
    let checker = b.material(mat(
        Albedo::SphereChecker { center: ball_c, a: [0.70, 0.70, 0.72], b: [0.08, 0.28, 0.10], bands: 16 },
        0.4,
        80.0,
    ));
    b.sphere(ball_c, ball_r, 72, 36, label::OBJECT, checker);

    let post_c = base.center + base.axes() * DVec3::new(0.28, -0.17, 0.0);
    let red = b.material(mat(Albedo::Plain([0.55, 0.07, 0.06]), 0.5, 60.0));
    b.cylinder(DVec3::new(post_c.x, post_c.y, base.top()), 0.045, 0.3, 48, label::OBJECT, red);
    (vec![base], vec![(ball_c, ball_r)])
}

fn object_bounds(mesh: &geom::TriMesh) -> Aabb {
    let labels = mesh.face_labels.as_deref().unwrap_or(&[]);
    let mut b = Aabb::EMPTY;
    for (f, face) in mesh.faces.iter().enumerate() {
        if labels.get(f) == Some(&label::OBJECT) {
            for &v in face {
                b = b.grow(mesh.vertex(v));
            }
        }
    }
    b
}

/// Cameras spread evenly over the cap between the elevations `elevation_deg` by a
/// Fibonacci spiral (uniform in height, golden angle in azimuth), jittered, each looking at
/// the object's centre.
fn cameras(views: usize, target: DVec3, elevation_deg: (f64, f64), rng: &mut Rng) -> Vec<Pose> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let (s0, s1) = (elevation_deg.0.to_radians().sin(), elevation_deg.1.to_radians().sin());
    let az0 = rng.range_f64(0.0, std::f64::consts::TAU);
    (0..views)
        .map(|i| {
            let s = s0 + (s1 - s0) * (i as f64 + 0.5) / views.max(1) as f64;
            let el = s.asin() + rng.jitter(0.03);
            let az = az0 + golden * i as f64 + rng.jitter(0.05);
            let r = DISTANCE + rng.jitter(0.1);
            let eye = target + r * DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let aim = target + DVec3::new(rng.jitter(0.03), rng.jitter(0.03), rng.jitter(0.03));
            let d = aim - eye;
            crate::camera_pose(eye, d.y.atan2(d.x), d.z.atan2(d.truncate().length()))
        })
        .collect()
}
