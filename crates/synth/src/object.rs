//! The object scene: a composite object (a striped base block, a banded torus lying on it,
//! a checkered ball resting in the torus and a red post) on a 4 m × 4 m tiled ground,
//! seen from an upper spherical cap of cameras looking at it.
//!
//! World frame: metres, z up, the ground at z = 0, the object centred on the z axis.

use crate::render::{Light, World};
use crate::rng::SplitMix64;
use crate::shapes::{Builder, Cuboid};
use crate::texture::{Albedo, Material};
use crate::Layout;
use geom::{label, Aabb, Intrinsics, Pose};
use glam::DVec3;

/// Horizontal field of view of the object cameras.
pub const FOV_X_DEG: f64 = 48.0;
/// Half-size of the ground square (metres).
pub const GROUND_HALF: f64 = 2.0;
/// Camera elevation range above the ground plane, in degrees.
pub const ELEVATION_DEG: (f64, f64) = (15.0, 70.0);
/// Camera distance to the object centre (metres, before jitter).
pub const DISTANCE: f64 = 1.6;

fn mat(albedo: Albedo, specular: f32, shininess: f32) -> Material {
    Material { albedo, specular, shininess, seed: 0 }
}

pub(crate) fn build(views: usize, width: u32, height: u32, seed: u64) -> Layout {
    let mut rng = SplitMix64::new(seed ^ 0x4F42_4A45);
    let mut b = Builder::new(seed, 0.1);
    let tiles = b.material(mat(Albedo::Tiles { tile: 0.3, base: [0.40, 0.38, 0.34] }, 0.03, 15.0));
    let g = GROUND_HALF;
    b.quad(DVec3::new(-g, -g, 0.0), DVec3::X * 2.0 * g, DVec3::Y * 2.0 * g, label::FLOOR, tiles);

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

    let lights = vec![
        Light { position: DVec3::new(1.8, -1.2, 2.6), size: 0.4, power: [4.0, 3.8, 3.5], samples: 2 },
        Light { position: DVec3::new(-1.6, 1.4, 1.8), size: 0.4, power: [1.2, 1.3, 1.45], samples: 2 },
    ];
    let world = World::new(b, lights, [0.16, 0.16, 0.18], [0.62, 0.65, 0.70]);

    // The region of interest: the object's box with a margin, down into the ground a
    // little so the contact is inside.
    let object_box = object_bounds(&world.mesh);
    let bounds = Aabb::new(object_box.min - DVec3::new(0.1, 0.1, 0.05), object_box.max + DVec3::splat(0.1));
    let target = DVec3::new(0.0, 0.0, 0.5 * object_box.max.z);
    let intrinsics = Intrinsics::from_fov_x(FOV_X_DEG.to_radians(), width, height);
    let poses = cameras(views, target, &mut rng);
    Layout {
        world,
        bounds,
        obstacles: vec![base],
        spheres: vec![(ball_c, ball_r)],
        poses,
        intrinsics,
        fov_x_deg: FOV_X_DEG,
    }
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

/// Cameras spread evenly over the cap by a Fibonacci spiral (uniform in height, golden
/// angle in azimuth), jittered, each looking at the object's centre.
fn cameras(views: usize, target: DVec3, rng: &mut SplitMix64) -> Vec<Pose> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let (s0, s1) = (ELEVATION_DEG.0.to_radians().sin(), ELEVATION_DEG.1.to_radians().sin());
    let az0 = rng.range(0.0, std::f64::consts::TAU);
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
