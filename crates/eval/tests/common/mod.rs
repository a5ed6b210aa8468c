//! Meshes and cameras the tests build: icospheres, planes, rooms with a table, and
//! cameras around or inside them.
#![allow(dead_code)]

use eval::View;
use geom::{label, Intrinsics, Pose, TriMesh};
use glam::DVec3;
use std::collections::HashMap;

/// A unit-radius icosphere subdivided `levels` times (20·4^levels faces), faces
/// counter-clockwise seen from outside, scaled to `radius`.
pub fn icosphere(levels: u32, radius: f64) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<DVec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| DVec3::from_array(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut m = |a: u32, b: u32, v: &mut Vec<DVec3>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                (v.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(f.len() * 4);
        for [a, b, c] in f {
            let (ab, bc, ca) = (m(a, b, &mut v), m(b, c, &mut v), m(c, a, &mut v));
            next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        f = next;
    }
    TriMesh { vertices: v.iter().map(|p| (*p * radius).as_vec3().to_array()).collect(), faces: f, ..Default::default() }
}

/// Appends the parallelogram `origin + s·u + t·v` (s, t ∈ [0, 1]) as a grid of cells no
/// larger than `cell`, facing `u × v`.
pub fn add_quad(mesh: &mut TriMesh, origin: DVec3, u: DVec3, v: DVec3, cell: f64, label: u8) {
    let o = origin;
    let nu = (u.length() / cell).ceil().max(1.0) as u32;
    let nv = (v.length() / cell).ceil().max(1.0) as u32;
    let base = mesh.vertices.len() as u32;
    for j in 0..=nv {
        for i in 0..=nu {
            let p = o + u * (i as f64 / nu as f64) + v * (j as f64 / nv as f64);
            mesh.vertices.push(p.as_vec3().to_array());
        }
    }
    let idx = |i: u32, j: u32| base + j * (nu + 1) + i;
    let labels = mesh.face_labels.get_or_insert_with(Vec::new);
    for j in 0..nv {
        for i in 0..nu {
            mesh.faces.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            mesh.faces.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            labels.extend([label, label]);
        }
    }
}

/// The sides of a box: −x, +x, −y, +y, −z, +z.
pub const SIDES: usize = 6;

/// Appends an axis-aligned box's sides (those for which `label_of(side)` is `Some`),
/// facing outward or inward.
pub fn add_box(
    mesh: &mut TriMesh,
    min: DVec3,
    max: DVec3,
    inward: bool,
    cell: f64,
    label_of: impl Fn(usize) -> Option<u8>,
) {
    let d = max - min;
    let (dx, dy, dz) = (DVec3::X * d.x, DVec3::Y * d.y, DVec3::Z * d.z);
    // (origin, u, v) with u × v pointing out of the box.
    let quads = [
        (min, dz, dy),
        (DVec3::new(max.x, min.y, min.z), dy, dz),
        (min, dx, dz),
        (DVec3::new(min.x, max.y, min.z), dz, dx),
        (min, dy, dx),
        (DVec3::new(min.x, min.y, max.z), dx, dy),
    ];
    for (side, (o, u, v)) in quads.into_iter().enumerate() {
        if let Some(l) = label_of(side) {
            if inward {
                add_quad(mesh, o, v, u, cell, l);
            } else {
                add_quad(mesh, o, u, v, cell, l);
            }
        }
    }
}

pub const ROOM: [f64; 3] = [3.0, 2.5, 2.4];
pub const TABLE_MIN: [f64; 3] = [0.4, 0.3, 0.0];
pub const TABLE_MAX: [f64; 3] = [1.4, 0.9, 0.75];

/// A box room (walls, floor, ceiling facing inward) with a table-like box (no bottom)
/// labelled OBJECT, offset by `offset` along the normals: the room `offset` smaller on
/// every side, the table `offset` larger on its top and sides and standing on the offset
/// floor; then everything shifted by `shift`.
pub fn room(offset: f64, shift: DVec3, with_table: bool) -> TriMesh {
    let mut m = TriMesh { face_labels: Some(Vec::new()), ..Default::default() };
    let room_label = |side: usize| {
        Some(match side {
            4 => label::FLOOR,
            5 => label::CEILING,
            _ => label::WALL,
        })
    };
    let o = DVec3::splat(offset);
    add_box(&mut m, o, DVec3::from_array(ROOM) - o, true, 0.1, room_label);
    if with_table {
        let mut min = DVec3::from_array(TABLE_MIN) - o;
        min.z = offset;
        add_box(&mut m, min, DVec3::from_array(TABLE_MAX) + o, false, 0.05, |s| (s != 4).then_some(label::OBJECT));
    }
    for p in &mut m.vertices {
        for k in 0..3 {
            p[k] += shift[k] as f32;
        }
    }
    m
}

fn camera(eye: DVec3, target: DVec3, up: DVec3, fx: f64) -> View {
    let k = Intrinsics::pinhole(fx, fx, 80.0, 60.0, 160, 120);
    View::new(k, Pose::look_at(eye, target, up).expect("test cameras are not degenerate"))
}

/// 20 cameras inside [`room`]: 16 on a ring looking outward and down, 4 looking at the table.
pub fn room_views() -> Vec<View> {
    let c = DVec3::new(ROOM[0] / 2.0, ROOM[1] / 2.0, 0.0);
    let mut views = Vec::new();
    for i in 0..16 {
        let a = i as f64 / 16.0 * std::f64::consts::TAU;
        let dir = DVec3::new(a.cos(), a.sin(), 0.0);
        let z = if i % 2 == 0 { 1.2 } else { 1.8 };
        let eye = c + dir * 0.5 + DVec3::Z * z;
        let target = c + dir * 1.5 + DVec3::Z * if i % 4 < 2 { 0.3 } else { 2.0 };
        views.push(camera(eye, target, DVec3::Z, 60.0));
    }
    let table = (DVec3::from_array(TABLE_MIN) + DVec3::from_array(TABLE_MAX)) * 0.5;
    for (x, y) in [(1.8, 1.6), (2.4, 0.6), (1.0, 2.0), (2.0, 2.2)] {
        views.push(camera(DVec3::new(x, y, 1.6), table, DVec3::Z, 80.0));
    }
    views
}

/// Ten cameras at distance `d` around the origin: eight on the equator, one above, one below.
pub fn sphere_views(d: f64) -> Vec<View> {
    let mut views: Vec<View> = (0..8)
        .map(|i| {
            let a = i as f64 / 8.0 * std::f64::consts::TAU;
            camera(DVec3::new(a.cos(), a.sin(), 0.0) * d, DVec3::ZERO, DVec3::Z, 100.0)
        })
        .collect();
    views.push(camera(DVec3::Z * d, DVec3::ZERO, DVec3::X, 100.0));
    views.push(camera(-DVec3::Z * d, DVec3::ZERO, DVec3::X, 100.0));
    views
}

/// Area of `mesh`'s faces whose normal is within 1° of ±`axis`, and the total area.
pub fn area_facing(mesh: &TriMesh, axis: DVec3) -> (f64, f64) {
    let mut along = 0.0;
    let mut total = 0.0;
    for f in 0..mesh.faces.len() {
        let a = mesh.face_area(f);
        total += a;
        if let Some(n) = mesh.face_normal_scaled(f).try_normalize() {
            if n.dot(axis).abs() > 1f64.to_radians().cos() {
                along += a;
            }
        }
    }
    (along, total)
}
