//! Furniture: where each piece goes on the floor or against a wall, and its geometry and
//! materials.

use super::{mat, pick, tint, FREE_MAX_Z};
use crate::shapes::{Builder, Cuboid};
use crate::texture::{Albedo, Rect, Rgb};
use crate::ObjectMesh;
use geom::label;
use geom::rng::Rng;
use glam::{DMat3, DVec2, DVec3};
use std::f64::consts::{FRAC_PI_2, PI};

const WOODS: [(Rgb, Rgb); 3] = [
    ([0.32, 0.17, 0.075], [0.17, 0.075, 0.03]),
    ([0.52, 0.36, 0.20], [0.34, 0.22, 0.11]),
    ([0.20, 0.13, 0.08], [0.10, 0.06, 0.04]),
];
const FABRICS: [Rgb; 5] =
    [[0.10, 0.16, 0.22], [0.30, 0.12, 0.10], [0.22, 0.24, 0.16], [0.35, 0.33, 0.30], [0.12, 0.12, 0.13]];
/// The built-in room's book colours.
const BOOKS: [Rgb; 6] = crate::room::BOOK_COLORS;

/// The four walls: inner point on the floor, direction along the wall, inward normal.
fn walls(size: DVec3) -> [(DVec3, DVec3, DVec3); 4] {
    [
        (DVec3::ZERO, DVec3::X, DVec3::Y),                       // south, y = 0
        (DVec3::new(size.x, size.y, 0.0), -DVec3::X, -DVec3::Y), // north
        (DVec3::new(0.0, size.y, 0.0), -DVec3::Y, DVec3::X),     // west, x = 0
        (DVec3::new(size.x, 0.0, 0.0), DVec3::Y, -DVec3::X),     // east
    ]
}

/// Wall index → the yaw that turns a piece's local +y (its front) into the room.
fn facing_yaw(wall: usize) -> f64 {
    [0.0, PI, -FRAC_PI_2, FRAC_PI_2][wall]
}

/// Footprints already taken on the floor (axis-aligned, grown by a gap).
pub(super) struct Floor {
    pub(super) size: DVec3,
    pub(super) taken: Vec<(DVec2, DVec2)>,
}

impl Floor {
    /// The axis-aligned footprint of a `w` × `d` rectangle at `c` turned by `yaw`.
    fn rect(c: DVec2, w: f64, d: f64, yaw: f64) -> (DVec2, DVec2) {
        let (s, co) = yaw.sin_cos();
        let half = DVec2::new(0.5 * (w * co.abs() + d * s.abs()), 0.5 * (w * s.abs() + d * co.abs()));
        (c - half, c + half)
    }

    /// Takes the footprint if it lies in the room and clear of the others by `gap`.
    fn try_take(&mut self, c: DVec2, w: f64, d: f64, yaw: f64, gap: f64) -> bool {
        let (lo, hi) = Self::rect(c, w, d, yaw);
        let inside = lo.x >= 0.0 && lo.y >= 0.0 && hi.x <= self.size.x && hi.y <= self.size.y;
        let clear = self
            .taken
            .iter()
            .all(|(a, b)| lo.x >= b.x + gap || hi.x + gap <= a.x || lo.y >= b.y + gap || hi.y + gap <= a.y);
        if inside && clear {
            self.taken.push((lo, hi));
        }
        inside && clear
    }

    /// A place for a `w` wide, `d` deep piece against a wall, front into the room.
    fn against_wall(&mut self, rng: &mut Rng, w: f64, d: f64) -> Option<(DVec2, f64, usize)> {
        for _ in 0..40 {
            let k = (rng.next_u64() % 4) as usize;
            let (o, along, normal) = walls(self.size)[k];
            let len = if along.x != 0.0 { self.size.x } else { self.size.y };
            if len < w + 0.2 {
                continue;
            }
            let s = rng.range_f64(0.5 * w + 0.1, len - 0.5 * w - 0.1);
            let c = o + along * s + normal * (0.5 * d + 0.01);
            let yaw = facing_yaw(k);
            if self.try_take(c.truncate(), w, d, yaw, 0.15) {
                return Some((c.truncate(), yaw, k));
            }
        }
        None
    }

    /// A place for a free-standing `w` × `d` piece, at least 0.5 m from the walls.
    fn free(&mut self, rng: &mut Rng, w: f64, d: f64) -> Option<(DVec2, f64)> {
        for _ in 0..40 {
            let yaw = rng.jitter(PI);
            let r = 0.5 * w.hypot(d) + 0.5;
            if self.size.x < 2.0 * r || self.size.y < 2.0 * r {
                return None;
            }
            let c = DVec2::new(rng.range_f64(r, self.size.x - r), rng.range_f64(r, self.size.y - r));
            if self.try_take(c, w, d, yaw, 0.3) {
                return Some((c, yaw));
            }
        }
        None
    }
}

/// The kinds of furniture and how often each is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Piece {
    Table,
    Shelf,
    Sofa,
    Cabinet,
    Boxes,
    Ball,
    Stool,
    Sculpture,
    Picture,
}

pub(super) const PIECES: [Piece; 12] = [
    Piece::Table,
    Piece::Table,
    Piece::Shelf,
    Piece::Sofa,
    Piece::Cabinet,
    Piece::Boxes,
    Piece::Boxes,
    Piece::Ball,
    Piece::Stool,
    Piece::Sculpture,
    Piece::Picture,
    Piece::Picture,
];

/// Furniture placement and geometry.
pub(super) struct Furnish<'a> {
    pub(super) b: &'a mut Builder,
    pub(super) rng: &'a mut Rng,
    pub(super) floor: &'a mut Floor,
    /// Plain walls (no pictures on them).
    pub(super) plain: [bool; 4],
    /// The rug under the first table, drawn on a wooden floor.
    pub(super) rug: Option<Rect>,
}

impl Furnish<'_> {
    /// Places and builds one piece; false when it found no room.
    pub(super) fn piece(&mut self, piece: Piece, meshes: &[ObjectMesh]) -> bool {
        match piece {
            Piece::Table => self.table(),
            Piece::Shelf => self.shelf(),
            Piece::Sofa => self.sofa(),
            Piece::Cabinet => self.cabinet(),
            Piece::Boxes => self.boxes(),
            Piece::Ball => self.ball(),
            Piece::Stool => self.stool(),
            Piece::Sculpture => self.sculpture(meshes),
            Piece::Picture => self.picture(),
        }
    }

    fn wood(&mut self, along: DVec3) -> u16 {
        let (light, dark) = pick(self.rng, &WOODS);
        self.b.material(mat(Albedo::Wood { light, dark, along }, 0.15, 40.0))
    }

    fn table(&mut self) -> bool {
        let (w, d) = (self.rng.range_f64(0.8, 1.6), self.rng.range_f64(0.6, 0.9));
        let Some((c, yaw)) = self.floor.free(self.rng, w, d) else { return false };
        let h = self.rng.range_f64(0.70, 0.76);
        let along = DVec3::new(yaw.cos(), yaw.sin(), 0.0);
        let wood = self.wood(along);
        let legs = self.b.material(mat(
            Albedo::Plain(tint(self.rng, &[[0.07, 0.055, 0.045], [0.5, 0.5, 0.5]], 0.1)),
            0.1,
            20.0,
        ));
        let top = Cuboid::standing(c.x, c.y, h - 0.04, DVec3::new(w, d, 0.04), yaw);
        self.b.cuboid(&top, true, label::OBJECT, wood);
        let rot = top.axes();
        for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
            let o = top.center + rot * DVec3::new(sx * (0.5 * w - 0.06), sy * (0.5 * d - 0.06), 0.0);
            self.b.cuboid(
                &Cuboid::standing(o.x, o.y, 0.0, DVec3::new(0.05, 0.05, h - 0.04), yaw),
                false,
                label::OBJECT,
                legs,
            );
        }
        if self.rng.next_f64() < 0.6 {
            let p = top.center + rot * DVec3::new(self.rng.jitter(0.3 * w), self.rng.jitter(0.25 * d), 0.0);
            let vase = self.b.material(mat(
                Albedo::Bands { center: p, a: tint(self.rng, &BOOKS, 0.1), b: [0.55, 0.52, 0.45], count: 10 },
                0.3,
                50.0,
            ));
            let r = self.rng.range_f64(0.05, 0.09);
            self.b.cylinder(DVec3::new(p.x, p.y, h), r, self.rng.range_f64(0.12, 0.28), 48, label::OBJECT, vase);
        }
        if self.rug.is_none() {
            let half = DVec2::new(0.5 * w + 0.5, 0.5 * d + 0.5);
            self.rug = Some(Rect { min: c - half, max: c + half });
        }
        true
    }

    fn shelf(&mut self) -> bool {
        let (w, d, h) = (self.rng.range_f64(0.8, 1.4), 0.36, self.rng.range_f64(1.6, 2.1));
        let Some((c, yaw, _)) = self.floor.against_wall(self.rng, w, d) else { return false };
        let th = 0.025;
        let paint = tint(self.rng, &[[0.36, 0.26, 0.17], [0.70, 0.68, 0.64], [0.15, 0.15, 0.16]], 0.08);
        let painted = self.b.material(mat(Albedo::Plaster { base: paint, contrast: 0.15 }, 0.05, 15.0));
        let rot = DMat3::from_rotation_z(yaw);
        let at = |local: DVec2| c + (rot * local.extend(0.0)).truncate();
        for s in [-1.0, 1.0] {
            let p = at(DVec2::new(s * (0.5 * w - 0.5 * th), 0.0));
            self.b.cuboid(&Cuboid::standing(p.x, p.y, 0.0, DVec3::new(th, d, h), yaw), false, label::OBJECT, painted);
        }
        self.b.cuboid(&Cuboid::standing(c.x, c.y, h - th, DVec3::new(w, d, th), yaw), true, label::OBJECT, painted);
        let back = at(DVec2::new(0.0, -0.5 * d + 0.005));
        self.b.cuboid(
            &Cuboid::standing(back.x, back.y, 0.0, DVec3::new(w - 2.0 * th, 0.01, h - th), yaw),
            false,
            label::OBJECT,
            painted,
        );
        let rows = ((h - 0.1) / 0.42).floor().max(1.0) as usize;
        let books: Vec<u16> = BOOKS.iter().map(|&col| self.b.material(mat(Albedo::Plain(col), 0.06, 25.0))).collect();
        for r in 0..rows {
            let z = 0.06 + r as f64 * (h - 0.1) / rows as f64;
            let p = at(DVec2::new(0.0, 0.005));
            self.b.cuboid(
                &Cuboid::standing(p.x, p.y, z, DVec3::new(w - 2.0 * th, d - 0.01, th), yaw),
                true,
                label::OBJECT,
                painted,
            );
            // Books along the board, leaving gaps.
            let mut x = -0.5 * w + th + 0.03 + self.rng.range_f64(0.0, 0.1);
            let end = 0.5 * w - th - 0.02 - self.rng.range_f64(0.0, 0.4);
            let top = (h - 0.1) / rows as f64 - th - 0.04;
            loop {
                let bw = self.rng.range_f64(0.03, 0.065);
                if x + bw > end {
                    break;
                }
                let bh = self.rng.range_f64(0.6, 1.0) * top.min(0.32);
                let bd = self.rng.range_f64(0.18, 0.25);
                let p = at(DVec2::new(x + 0.5 * bw, -0.5 * d + 0.02 + 0.5 * bd));
                let m = pick(self.rng, &books);
                self.b.cuboid(
                    &Cuboid::standing(p.x, p.y, z + th, DVec3::new(bw, bd, bh), yaw),
                    false,
                    label::OBJECT,
                    m,
                );
                x += bw + if self.rng.next_f64() < 0.15 { self.rng.range_f64(0.03, 0.1) } else { 0.002 };
            }
        }
        true
    }

    fn sofa(&mut self) -> bool {
        let (w, d) = (self.rng.range_f64(1.4, 2.2), 0.85);
        let Some((c, yaw, _)) = self.floor.against_wall(self.rng, w, d) else { return false };
        let fabric = self.b.material(mat(Albedo::Fabric { base: tint(self.rng, &FABRICS, 0.1) }, 0.0, 1.0));
        let rot = DMat3::from_rotation_z(yaw);
        let at = |local: DVec2| c + (rot * local.extend(0.0)).truncate();
        let seat = at(DVec2::new(0.0, 0.05));
        self.b.cuboid(
            &Cuboid::standing(seat.x, seat.y, 0.0, DVec3::new(w - 0.4, d - 0.1, 0.42), yaw),
            false,
            label::OBJECT,
            fabric,
        );
        let back = at(DVec2::new(0.0, -0.5 * d + 0.1));
        self.b.cuboid(
            &Cuboid::standing(back.x, back.y, 0.0, DVec3::new(w, 0.2, 0.85), yaw),
            false,
            label::OBJECT,
            fabric,
        );
        for s in [-1.0, 1.0] {
            let arm = at(DVec2::new(s * (0.5 * w - 0.1), 0.05));
            self.b.cuboid(
                &Cuboid::standing(arm.x, arm.y, 0.0, DVec3::new(0.2, d - 0.1, 0.62), yaw),
                false,
                label::OBJECT,
                fabric,
            );
        }
        true
    }

    fn cabinet(&mut self) -> bool {
        let (w, d, h) = (self.rng.range_f64(0.7, 1.3), 0.45, self.rng.range_f64(0.75, 1.0));
        let Some((c, yaw, _)) = self.floor.against_wall(self.rng, w, d) else { return false };
        let along = DVec3::new(yaw.cos(), yaw.sin(), 0.0);
        let wood = self.wood(along);
        self.b.cuboid(&Cuboid::standing(c.x, c.y, 0.0, DVec3::new(w, d, h), yaw), false, label::OBJECT, wood);
        // Drawer fronts: thin dark strips on the face into the room.
        let rot = DMat3::from_rotation_z(yaw);
        let handle = self.b.material(mat(Albedo::Plain([0.06, 0.06, 0.06]), 0.3, 60.0));
        for k in 1..=2 {
            let p = c + (rot * DVec3::new(0.0, 0.5 * d + 0.01, 0.0)).truncate();
            let z = h * k as f64 / 3.0;
            self.b.cuboid(
                &Cuboid::standing(p.x, p.y, z - 0.015, DVec3::new(0.3, 0.02, 0.03), yaw),
                false,
                label::OBJECT,
                handle,
            );
        }
        true
    }

    fn boxes(&mut self) -> bool {
        let size =
            DVec3::new(self.rng.range_f64(0.35, 0.6), self.rng.range_f64(0.3, 0.6), self.rng.range_f64(0.25, 0.45));
        let Some((c, yaw)) = self.floor.free(self.rng, size.x, size.y) else { return false };
        let mut base = Cuboid::standing(c.x, c.y, 0.0, size, yaw);
        for k in 0..1 + (self.rng.next_u64() % 3) as usize {
            if base.top() > FREE_MAX_Z - 0.1 {
                break;
            }
            let along = DVec3::new(base.yaw.cos(), base.yaw.sin(), 0.0);
            let tint = self.rng.range_f64(0.85, 1.15) as f32;
            let m = self.b.material(mat(Albedo::Cardboard { center: base.center, along, tint }, 0.02, 10.0));
            self.b.cuboid(&base, false, label::OBJECT, m);
            let next = base.half
                * 2.0
                * DVec3::new(self.rng.range_f64(0.6, 0.9), self.rng.range_f64(0.6, 0.9), self.rng.range_f64(0.7, 1.0));
            let shift = (base.half.truncate() * 2.0 - next.truncate()) * 0.4;
            let o = base.center.truncate() + DVec2::new(self.rng.jitter(shift.x), self.rng.jitter(shift.y));
            base = Cuboid::standing(
                o.x,
                o.y,
                base.top(),
                next,
                base.yaw + self.rng.jitter(0.3) * (k as f64 + 1.0).min(1.0),
            );
        }
        true
    }

    fn ball(&mut self) -> bool {
        let r = self.rng.range_f64(0.15, 0.35);
        let Some((c, _)) = self.floor.free(self.rng, 2.0 * r, 2.0 * r) else { return false };
        let center = c.extend(r);
        let m = self.b.material(mat(
            Albedo::SphereChecker { center, a: tint(self.rng, &BOOKS, 0.1), b: [0.72, 0.68, 0.58], bands: 12 },
            0.4,
            80.0,
        ));
        self.b.sphere(center, r, 64, 32, label::OBJECT, m);
        true
    }

    fn stool(&mut self) -> bool {
        let r = self.rng.range_f64(0.15, 0.25);
        let Some((c, _)) = self.floor.free(self.rng, 2.0 * r, 2.0 * r) else { return false };
        let m = self.b.material(mat(
            Albedo::Stripes { a: tint(self.rng, &FABRICS, 0.1), b: [0.62, 0.56, 0.45], period: 0.1 },
            0.1,
            30.0,
        ));
        self.b.cylinder(c.extend(0.0), r, self.rng.range_f64(0.4, 0.6), 48, label::OBJECT, m);
        true
    }

    /// One of the given meshes on a plinth.
    fn sculpture(&mut self, meshes: &[ObjectMesh]) -> bool {
        let plinth = DVec3::new(0.45, 0.45, self.rng.range_f64(0.35, 0.5));
        let Some((c, yaw)) = self.floor.free(self.rng, 0.7, 0.7) else { return false };
        let stone = self.b.material(mat(Albedo::Plaster { base: [0.55, 0.54, 0.52], contrast: 0.2 }, 0.05, 20.0));
        let base = Cuboid::standing(c.x, c.y, 0.0, plinth, yaw);
        self.b.cuboid(&base, false, label::OBJECT, stone);
        let m = &meshes[(self.rng.next_u64() % meshes.len() as u64) as usize];
        let rot = DMat3::from_rotation_z(self.rng.jitter(PI));
        let lift = base.top();
        let fit = ((FREE_MAX_Z - lift) / m.size).min(1.0);
        let vertices: Vec<DVec3> = m.vertices().iter().map(|&v| rot * v * fit + c.extend(lift)).collect();
        let solid = self.b.material(mat(Albedo::Solid { feature: 0.06 }, 0.1, 30.0));
        self.b.mesh(&vertices, m.faces(), label::OBJECT, solid);
        true
    }

    /// A framed picture on a textured wall.
    fn picture(&mut self) -> bool {
        let (w, h) = (self.rng.range_f64(0.5, 1.1), self.rng.range_f64(0.4, 0.8));
        let Some((c, yaw, k)) = self.floor.against_wall(self.rng, w, 0.04) else { return false };
        if self.plain[k] {
            // Plain walls stay plain: give the footprint back.
            self.floor.taken.pop();
            return false;
        }
        let z = self.rng.range_f64(1.0, 1.5);
        let frame = self.b.material(mat(Albedo::Plain([0.05, 0.04, 0.03]), 0.2, 40.0));
        self.b.cuboid(&Cuboid::standing(c.x, c.y, z, DVec3::new(w, 0.03, h), yaw), false, label::OBJECT, frame);
        let rot = DMat3::from_rotation_z(yaw);
        let (ex, ey) = (rot * DVec3::X, rot * DVec3::Y);
        let canvas = self.b.material(mat(Albedo::Painting, 0.0, 1.0));
        let origin = c.extend(z + 0.04) + ey * 0.016 - ex * (0.5 * w - 0.04);
        self.b.quad(origin, ex * (w - 0.08), DVec3::Z * (h - 0.08), label::OBJECT, canvas);
        true
    }

    /// A floor lamp in a free corner: a thin pole and a shade; returns the bulb's position.
    pub(super) fn floor_lamp(&mut self) -> DVec3 {
        let s = self.floor.size;
        let corners = [
            DVec2::new(0.3, 0.3),
            DVec2::new(s.x - 0.3, 0.3),
            DVec2::new(0.3, s.y - 0.3),
            DVec2::new(s.x - 0.3, s.y - 0.3),
        ];
        let c = pick(self.rng, &corners);
        self.floor.try_take(c, 0.4, 0.4, 0.0, 0.0);
        let metal = self.b.material(mat(Albedo::Plain([0.08, 0.08, 0.08]), 0.4, 60.0));
        self.b.cylinder(c.extend(0.0), 0.15, 0.03, 32, label::OBJECT, metal);
        self.b.cylinder(c.extend(0.03), 0.015, 1.4, 16, label::OBJECT, metal);
        c.extend(1.55)
    }
}
