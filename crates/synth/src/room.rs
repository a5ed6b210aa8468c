//! The indoor scene: a furnished 5 m × 4 m × 2.6 m room seen from inside, as a hand-held
//! scan would see it.
//!
//! World frame: metres, z up, the floor at z = 0 and the room spanning
//! [0, 5] × [0, 4] × [0, 2.6]. The east wall (x = 5) and the ceiling are plain (no texture
//! at all: the case the depth-consistency loss is for); the other walls are plaster with
//! faint noise; the floor is wooden planks with a patterned rug drawn on it (texture, not
//! geometry: a rug a few millimetres thick is part of the floor for every metric). The
//! furniture occludes: a table with legs and a vase, an open shelf with books, three
//! cardboard boxes (two stacked) and a ball.

use crate::render::{Light, World};
use crate::shapes::{Builder, Cuboid};
use crate::texture::{Albedo, Material, Rect};
use crate::Layout;
use geom::rng::Rng;
use geom::{label, Aabb, Intrinsics, Pose};
use glam::{DVec2, DVec3};

/// Colours of the shelf's books (the procedural rooms' books take the same).
pub(crate) const BOOK_COLORS: [[f32; 3]; 6] = [
    [0.45, 0.06, 0.05],
    [0.05, 0.18, 0.35],
    [0.55, 0.45, 0.10],
    [0.08, 0.28, 0.12],
    [0.50, 0.48, 0.44],
    [0.25, 0.08, 0.25],
];

/// Room size along x, y, z (metres).
pub const SIZE: DVec3 = DVec3::new(5.0, 4.0, 2.6);
/// Horizontal field of view of the room cameras.
pub const FOV_X_DEG: f64 = 70.0;
/// Camera heights stay in this range (a person holding a phone).
pub const CAMERA_HEIGHT: (f64, f64) = (1.3, 1.7);

fn mat(albedo: Albedo, specular: f32, shininess: f32) -> Material {
    Material { albedo, specular, shininess, seed: 0 }
}

pub(crate) fn build(views: usize, width: u32, height: u32, seed: u64) -> Layout {
    let mut rng = Rng::from_state(seed ^ 0x524F_4F4D);
    let mut b = Builder::new(seed, 0.1);
    let mut obstacles = Vec::new();
    let mut spheres = Vec::new();
    // Furniture placement first: the rug follows the table. The draws from `rng` and the
    // order of the builder's materials below fix the scene for a seed.
    let table_c = DVec2::new(2.5 + rng.jitter(0.12), 2.0 + rng.jitter(0.1));
    let table_yaw = rng.jitter(0.12);
    structure(&mut b, table_c);
    table(&mut b, table_c, table_yaw, &mut obstacles);
    shelf(&mut b, &mut rng, &mut obstacles);
    boxes(&mut b, &mut rng, &mut obstacles);
    sofa(&mut b, &mut rng, &mut obstacles);
    picture(&mut b, &mut rng, &mut obstacles);
    spheres.push(ball(&mut b, &mut rng));

    let lights = vec![
        Light { position: DVec3::new(1.7, 1.5, 2.35), size: 0.3, power: [1.9, 1.8, 1.6], samples: 2, soft: 1.0 },
        Light { position: DVec3::new(3.6, 2.6, 2.35), size: 0.3, power: [1.6, 1.6, 1.6], samples: 2, soft: 1.0 },
    ];
    let world = World::new(b, lights, [0.16, 0.16, 0.18], [0.0, 0.0, 0.0]);

    let intrinsics = Intrinsics::from_fov_x(FOV_X_DEG.to_radians(), width, height);
    let poses = cameras(views, &mut rng);
    Layout {
        world,
        bounds: Aabb::new(DVec3::ZERO, SIZE),
        obstacles,
        spheres,
        poses,
        recorded: None,
        gains: None,
        intrinsics,
        fov_x_deg: FOV_X_DEG,
    }
}

/// Floor (planks with a rug around the table), ceiling and four walls; each surface's
/// normal (u × v) points into the room.
fn structure(b: &mut Builder, table_c: DVec2) {
    let (lx, ly, lz) = (SIZE.x, SIZE.y, SIZE.z);
    let rug = Rect { min: table_c - DVec2::new(1.0, 0.75), max: table_c + DVec2::new(1.0, 0.75) };
    let plaster = b.material(mat(Albedo::Plaster { base: [0.62, 0.58, 0.52], contrast: 0.10 }, 0.0, 1.0));
    let plaster_green = b.material(mat(Albedo::Plaster { base: [0.50, 0.56, 0.50], contrast: 0.10 }, 0.0, 1.0));
    let plain_wall = b.material(mat(Albedo::Plain([0.60, 0.60, 0.62]), 0.0, 1.0));
    let ceiling = b.material(mat(Albedo::Plain([0.72, 0.72, 0.72]), 0.0, 1.0));
    let floor = b.material(mat(Albedo::WoodFloor { rug }, 0.04, 20.0));
    b.quad(DVec3::ZERO, DVec3::X * lx, DVec3::Y * ly, label::FLOOR, floor);
    b.quad(DVec3::Z * lz, DVec3::Y * ly, DVec3::X * lx, label::CEILING, ceiling);
    b.quad(DVec3::ZERO, DVec3::Z * lz, DVec3::X * lx, label::WALL, plaster); // south, y = 0
    b.quad(DVec3::Y * ly, DVec3::X * lx, DVec3::Z * lz, label::WALL, plaster); // north, y = 4
    b.quad(DVec3::ZERO, DVec3::Y * ly, DVec3::Z * lz, label::WALL, plaster_green); // west, x = 0
    b.quad(DVec3::X * lx, DVec3::Z * lz, DVec3::Y * ly, label::WALL, plain_wall);
    // east, x = 5
}

/// The table: top, four legs, a vase on it.
fn table(b: &mut Builder, table_c: DVec2, table_yaw: f64, obstacles: &mut Vec<Cuboid>) {
    let along = DVec3::new(table_yaw.cos(), table_yaw.sin(), 0.0);
    let wood =
        b.material(mat(Albedo::Wood { light: [0.32, 0.17, 0.075], dark: [0.17, 0.075, 0.03], along }, 0.18, 40.0));
    let dark = b.material(mat(Albedo::Plain([0.07, 0.055, 0.045]), 0.1, 20.0));
    let top = Cuboid::standing(table_c.x, table_c.y, 0.71, DVec3::new(1.2, 0.7, 0.04), table_yaw);
    b.cuboid(&top, true, label::OBJECT, wood);
    obstacles.push(top);
    let rot = top.axes();
    for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
        let o = top.center + rot * DVec3::new(sx * 0.54, sy * 0.29, 0.0);
        let leg = Cuboid::standing(o.x, o.y, 0.0, DVec3::new(0.05, 0.05, 0.71), table_yaw);
        b.cuboid(&leg, false, label::OBJECT, dark);
        obstacles.push(leg);
    }
    let vase_c = top.center + rot * DVec3::new(0.3, 0.1, 0.0);
    let vase = b.material(mat(
        Albedo::Bands { center: vase_c, a: [0.08, 0.22, 0.40], b: [0.55, 0.52, 0.45], count: 10 },
        0.3,
        50.0,
    ));
    b.cylinder(DVec3::new(vase_c.x, vase_c.y, top.top()), 0.07, 0.22, 48, label::OBJECT, vase);
    obstacles.push(Cuboid::standing(vase_c.x, vase_c.y, top.top(), DVec3::new(0.14, 0.14, 0.22), 0.0));
}

/// An open shelf against the north wall with rows of books.
fn shelf(b: &mut Builder, rng: &mut Rng, obstacles: &mut Vec<Cuboid>) {
    let ly = SIZE.y;
    let shelf_x = 1.0 + rng.jitter(0.1);
    let (y0, y1) = (ly - 0.39, ly - 0.02);
    let yc = 0.5 * (y0 + y1);
    let depth = y1 - y0;
    let (sw, sh, th) = (1.0, 1.8, 0.025);
    let painted = b.material(mat(Albedo::Plaster { base: [0.36, 0.26, 0.17], contrast: 0.18 }, 0.05, 15.0));
    for s in [-1.0, 1.0] {
        b.cuboid(
            &Cuboid::standing(shelf_x + s * (0.5 * sw - 0.5 * th), yc, 0.0, DVec3::new(th, depth, sh), 0.0),
            false,
            label::OBJECT,
            painted,
        );
    }
    b.cuboid(&Cuboid::standing(shelf_x, yc, sh - th, DVec3::new(sw, depth, th), 0.0), true, label::OBJECT, painted);
    b.cuboid(
        &Cuboid::standing(shelf_x, y1 - 0.005, 0.0, DVec3::new(sw - 2.0 * th, 0.01, sh - th), 0.0),
        false,
        label::OBJECT,
        painted,
    );
    let boards = [0.06, 0.50, 0.95, 1.38];
    for &z in &boards {
        b.cuboid(
            &Cuboid::standing(shelf_x, yc - 0.005, z, DVec3::new(sw - 2.0 * th, depth - 0.01, th), 0.0),
            true,
            label::OBJECT,
            painted,
        );
    }
    obstacles.push(Cuboid::standing(shelf_x, yc, 0.0, DVec3::new(sw, depth, sh), 0.0));
    let book_mats: Vec<u16> = BOOK_COLORS.iter().map(|&c| b.material(mat(Albedo::Plain(c), 0.06, 25.0))).collect();
    for (row, &z) in boards[..3].iter().enumerate() {
        let mut x = shelf_x - 0.5 * sw + th + 0.03 + rng.range_f64(0.0, 0.1);
        let end = shelf_x + 0.5 * sw - th - 0.02 - if row == 1 { 0.35 } else { 0.0 };
        loop {
            let w = rng.range_f64(0.03, 0.065);
            if x + w > end {
                break;
            }
            let h = rng.range_f64(0.17, 0.32);
            let d = rng.range_f64(0.18, 0.25);
            let color = book_mats[(rng.next_u64() % book_mats.len() as u64) as usize];
            b.cuboid(
                &Cuboid::standing(x + 0.5 * w, y1 - 0.02 - 0.5 * d, z + th, DVec3::new(w, d, h), 0.0),
                false,
                label::OBJECT,
                color,
            );
            x += w + if rng.next_f64() < 0.15 { rng.range_f64(0.03, 0.1) } else { 0.002 };
        }
    }
}

/// Cardboard boxes: two stacked near the south-east corner, one by the west wall.
fn boxes(b: &mut Builder, rng: &mut Rng, obstacles: &mut Vec<Cuboid>) {
    let a_yaw = 0.2 + rng.jitter(0.1);
    let box_a =
        Cuboid::standing(4.35 + rng.jitter(0.04), 0.55 + rng.jitter(0.04), 0.0, DVec3::new(0.55, 0.42, 0.40), a_yaw);
    let box_b = Cuboid::standing(
        box_a.center.x + rng.jitter(0.03),
        box_a.center.y + rng.jitter(0.03),
        box_a.top(),
        DVec3::new(0.36, 0.30, 0.26),
        a_yaw - 0.3,
    );
    let box_c = Cuboid::standing(
        0.55 + rng.jitter(0.04),
        1.0 + rng.jitter(0.05),
        0.0,
        DVec3::new(0.50, 0.60, 0.32),
        rng.jitter(0.15),
    );
    for (bx, tint) in [(box_a, 1.0), (box_b, 1.12), (box_c, 0.92)] {
        let along = DVec3::new(bx.yaw.cos(), bx.yaw.sin(), 0.0);
        let m = b.material(mat(Albedo::Cardboard { center: bx.center, along, tint }, 0.02, 10.0));
        b.cuboid(&bx, false, label::OBJECT, m);
        obstacles.push(bx);
    }
}

/// A sofa against the south wall: seat, backrest, two armrests.
fn sofa(b: &mut Builder, rng: &mut Rng, obstacles: &mut Vec<Cuboid>) {
    let sofa_x = 2.3 + rng.jitter(0.1);
    let fabric = b.material(mat(Albedo::Fabric { base: [0.10, 0.16, 0.22] }, 0.0, 1.0));
    let seat = Cuboid::standing(sofa_x, 0.45, 0.0, DVec3::new(1.7, 0.8, 0.42), 0.0);
    let back = Cuboid::standing(sofa_x, 0.15, 0.42, DVec3::new(1.7, 0.2, 0.45), 0.0);
    b.cuboid(&seat, false, label::OBJECT, fabric);
    b.cuboid(&back, false, label::OBJECT, fabric);
    for s in [-1.0, 1.0] {
        let arm = Cuboid::standing(sofa_x + s * 0.95, 0.45, 0.0, DVec3::new(0.2, 0.8, 0.62), 0.0);
        b.cuboid(&arm, false, label::OBJECT, fabric);
        obstacles.push(arm);
    }
    obstacles.push(seat);
    obstacles.push(back);
}

/// A framed picture on the west wall: a strongly textured patch on a faint wall.
fn picture(b: &mut Builder, rng: &mut Rng, obstacles: &mut Vec<Cuboid>) {
    let frame = b.material(mat(Albedo::Plain([0.05, 0.04, 0.03]), 0.2, 40.0));
    let picture_y = 2.4 + rng.jitter(0.1);
    let frame_box = Cuboid::standing(0.015, picture_y, 1.15, DVec3::new(0.03, 1.0, 0.7), 0.0);
    b.cuboid(&frame_box, false, label::OBJECT, frame);
    let canvas = b.material(mat(Albedo::Painting, 0.0, 1.0));
    b.quad(DVec3::new(0.031, picture_y - 0.44, 1.19), DVec3::Y * 0.88, DVec3::Z * 0.62, label::OBJECT, canvas);
    obstacles.push(frame_box);
}

/// A glossy ball in the north-east corner; its centre and radius.
fn ball(b: &mut Builder, rng: &mut Rng) -> (DVec3, f64) {
    let ball_r = 0.3;
    let ball_c = DVec3::new(4.15 + rng.jitter(0.05), 3.25 + rng.jitter(0.05), ball_r);
    let ball = b.material(mat(
        Albedo::SphereChecker { center: ball_c, a: [0.55, 0.10, 0.07], b: [0.72, 0.68, 0.58], bands: 12 },
        0.4,
        80.0,
    ));
    b.sphere(ball_c, ball_r, 64, 32, label::OBJECT, ball);
    (ball_c, ball_r)
}

/// A loop around the middle of the room at standing height. The view mostly looks across
/// the room (the far side, the furniture), swinging by up to ±110° so that some views
/// look along or at the nearest wall from about a metre; pitched mostly down a little.
fn cameras(views: usize, rng: &mut Rng) -> Vec<Pose> {
    let center = DVec2::new(0.5 * SIZE.x, 0.5 * SIZE.y);
    let (a, b) = (1.45, 1.05);
    let phase = rng.range_f64(0.0, std::f64::consts::TAU);
    (0..views)
        .map(|i| {
            let th = std::f64::consts::TAU * (i as f64 + rng.jitter(0.2)) / views.max(1) as f64;
            let xy = center + DVec2::new(a * th.cos(), b * th.sin()) + DVec2::new(rng.jitter(0.08), rng.jitter(0.08));
            let z = (1.5 + 0.15 * (3.0 * th + phase).sin() + rng.jitter(0.04)).clamp(CAMERA_HEIGHT.0, CAMERA_HEIGHT.1);
            let out = (xy - center).to_angle();
            let yaw = out + std::f64::consts::PI + 1.9 * (2.3 * th + phase).sin() + rng.jitter(0.25);
            let pitch = -0.33 + 0.18 * (1.7 * th + 2.0 * phase).sin() + rng.jitter(0.08);
            crate::camera_pose(DVec3::new(xy.x, xy.y, z), yaw, pitch)
        })
        .collect()
}
