//! Procedural rooms: furnished boxes of any size, lit and photographed in several ways, so
//! that a measurement stands for the captures users bring rather than for one room.
//!
//! A [`RoomSpec`] says what to draw (size, lighting, camera path, views, plain surfaces,
//! camera imperfections); [`build`] turns it into geometry, lights and cameras, a pure
//! function of the spec and its seed. World frame as the built-in room: metres, z up, the
//! room spanning [0, size.x] × [0, size.y] × [0, size.z].
//!
//! Furniture is placed by rejection sampling of footprints: pieces that stand against a
//! wall (shelves, sofas, cabinets, pictures) face into the room, the others stand free.
//! Every piece is lower than [`CAMERA_MIN_Z`] except those against a wall, which are
//! shallower than [`WALL_MARGIN`]: the cameras, which stay that far from the walls and that
//! high, never enter furniture.

use crate::render::{Light, World};
use crate::rng::mix;
use crate::shapes::Builder;
use crate::texture::{Albedo, Material, Rect, Rgb};
use crate::{camera_pose, Layout, ObjectMesh};
use geom::rng::Rng;
use geom::{label, Aabb, Intrinsics, Pose};
use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

mod furnish;
use furnish::{Floor, Furnish, Piece, PIECES};

/// How a room is lit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Lighting {
    /// Two small ceiling lights and strong ambient light: nearly even, as the built-in room.
    Even,
    /// One or two bare bulbs: hard shadows and an inverse-square falloff, so every plain
    /// wall carries a smooth shading gradient.
    Point,
    /// A large ceiling panel: soft shadows, gentle gradients.
    Area,
    /// A warm floor lamp in a corner and a cool ceiling panel.
    Mixed,
}

/// How the camera moves through the room.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraPath {
    /// A loop around the middle of the room looking outward at the walls.
    Loop,
    /// A ring near the walls looking inward across the room.
    Ring,
    /// A hand-held random walk with a wandering gaze.
    Walk,
    /// A short sweep along one side, panning, like a phone video: dense frames that see
    /// part of the room.
    Sweep,
}

impl Lighting {
    pub const ALL: [Lighting; 4] = [Lighting::Point, Lighting::Area, Lighting::Mixed, Lighting::Even];
    pub fn name(self) -> &'static str {
        match self {
            Lighting::Even => "even",
            Lighting::Point => "point",
            Lighting::Area => "area",
            Lighting::Mixed => "mixed",
        }
    }
}

impl CameraPath {
    pub const ALL: [CameraPath; 4] = [CameraPath::Loop, CameraPath::Ring, CameraPath::Walk, CameraPath::Sweep];
    pub fn name(self) -> &'static str {
        match self {
            CameraPath::Loop => "loop",
            CameraPath::Ring => "ring",
            CameraPath::Walk => "walk",
            CameraPath::Sweep => "sweep",
        }
    }
}

/// What a procedural room is: everything [`build`] needs besides the optional meshes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoomSpec {
    pub seed: u64,
    /// Room size along x, y, z (metres).
    pub size: [f64; 3],
    pub lighting: Lighting,
    pub path: CameraPath,
    pub views: usize,
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view (degrees).
    pub fov_x_deg: f64,
    /// Walls with no texture at all (0–2; the ceiling is always plain).
    pub plain_walls: usize,
    /// A floor with no texture.
    pub plain_floor: bool,
    /// Pieces of furniture asked for (a small room may hold fewer).
    pub furniture: usize,
    /// Per-frame exposure changes: standard deviation in stops (0: none).
    pub exposure_stops: f64,
    /// Per-frame white-balance changes: standard deviation of the red and blue gains.
    pub white_balance: f64,
    /// Error left in the recorded poses, as structure from motion leaves it: standard
    /// deviation of the rotation (degrees) and of the camera centre (metres).
    pub pose_noise_deg: f64,
    pub pose_noise_m: f64,
}

/// Cameras stay at least this far from every wall (metres).
pub const WALL_MARGIN: f64 = 0.55;
/// Cameras stay at least this high above the floor (metres).
pub const CAMERA_MIN_Z: f64 = 1.2;
/// Free-standing furniture stays lower than this (metres).
const FREE_MAX_Z: f64 = 1.1;

impl RoomSpec {
    /// A room drawn from the suite's ranges: 3–8 m × 3–6 m × 2.4–3.2 m, 60–300 views of
    /// 320×240, 4–9 pieces of furniture, 0–2 plain walls, a plain floor one time in four.
    pub fn random(seed: u64, lighting: Lighting, path: CameraPath) -> Self {
        let mut rng = Rng::from_state(mix(seed ^ 0x5350_4543));
        let lx = rng.range_f64(3.0, 8.0);
        let ly = rng.range_f64(3.0, 6.0_f64.min(lx + 1.0));
        let lz = rng.range_f64(2.4, 3.2);
        let views = rng.range_f64(60.0, 300.0).round() as usize;
        RoomSpec {
            seed,
            size: [lx, ly, lz],
            lighting,
            path,
            views,
            width: 320,
            height: 240,
            fov_x_deg: rng.range_f64(60.0, 75.0),
            plain_walls: (rng.next_u64() % 3) as usize,
            plain_floor: rng.next_f64() < 0.25,
            furniture: 4 + (rng.next_u64() % 6) as usize,
            exposure_stops: 0.0,
            white_balance: 0.0,
            pose_noise_deg: 0.0,
            pose_noise_m: 0.0,
        }
    }
}

fn mat(albedo: Albedo, specular: f32, shininess: f32) -> Material {
    Material { albedo, specular, shininess, seed: 0 }
}

/// Picks one of `items` uniformly.
fn pick<T: Copy>(rng: &mut Rng, items: &[T]) -> T {
    items[(rng.next_u64() % items.len() as u64) as usize]
}

/// A palette colour with a small random change of each channel.
fn tint(rng: &mut Rng, palette: &[Rgb], spread: f64) -> Rgb {
    let c = pick(rng, palette);
    c.map(|v| (v as f64 * (1.0 + rng.jitter(spread))).clamp(0.0, 1.0) as f32)
}

const WALL_PAINTS: [Rgb; 6] = [
    [0.62, 0.58, 0.52],
    [0.50, 0.56, 0.50],
    [0.55, 0.58, 0.64],
    [0.66, 0.60, 0.48],
    [0.58, 0.50, 0.50],
    [0.64, 0.64, 0.62],
];
/// Builds the room's geometry, lights and cameras.
pub(crate) fn build(spec: &RoomSpec, meshes: &[ObjectMesh]) -> Layout {
    let mut rng = Rng::from_state(mix(spec.seed ^ 0x524F_4F4D_5052));
    let mut b = Builder::new(spec.seed, 0.1);
    let size = DVec3::from(spec.size);
    let mut floor = Floor { size, taken: Vec::new() };
    let mut furnish = Furnish { b: &mut b, rng: &mut rng, floor: &mut floor, plain: [false; 4], rug: None };

    // Which walls are plain: decided first, so pictures go on textured walls only.
    let mut order = [0usize, 1, 2, 3];
    for i in (1..4).rev() {
        order.swap(i, (furnish.rng.next_u64() % (i as u64 + 1)) as usize);
    }
    for &k in &order[..spec.plain_walls.min(4)] {
        furnish.plain[k] = true;
    }
    let lamp = (spec.lighting == Lighting::Mixed).then(|| furnish.floor_lamp());
    let mut placed = 0;
    for _ in 0..spec.furniture * 3 {
        if placed == spec.furniture {
            break;
        }
        let piece = pick(furnish.rng, &PIECES);
        let piece = if piece == Piece::Sculpture && meshes.is_empty() { Piece::Boxes } else { piece };
        placed += furnish.piece(piece, meshes) as usize;
    }
    let rug = furnish.rug;
    let plain = furnish.plain;
    structure(&mut b, &mut rng, spec, size, plain, rug);

    let (lights, ambient) = lights(&mut rng, spec.lighting, size, lamp);
    let world = World::new(b, lights, ambient, [0.0; 3]);
    let intrinsics = Intrinsics::from_fov_x(spec.fov_x_deg.to_radians(), spec.width.max(1), spec.height.max(1));
    let poses = cameras(&mut rng, spec.path, spec.views, size);
    let recorded = poses.iter().map(|p| perturbed(&mut rng, p, spec.pose_noise_deg, spec.pose_noise_m)).collect();
    let gains = (0..spec.views).map(|_| frame_gain(&mut rng, spec.exposure_stops, spec.white_balance)).collect();
    Layout {
        world,
        bounds: Aabb::new(DVec3::ZERO, size),
        obstacles: Vec::new(),
        spheres: Vec::new(),
        poses,
        recorded: Some(recorded),
        gains: Some(gains),
        intrinsics,
        fov_x_deg: spec.fov_x_deg,
    }
}

/// The floor, ceiling and walls; each surface's normal points into the room.
fn structure(b: &mut Builder, rng: &mut Rng, spec: &RoomSpec, size: DVec3, plain: [bool; 4], rug: Option<Rect>) {
    let ceiling = b.material(mat(Albedo::Plain(tint(rng, &[[0.74, 0.73, 0.71]], 0.04)), 0.0, 1.0));
    let floor = if spec.plain_floor {
        mat(Albedo::Plain(tint(rng, &[[0.45, 0.43, 0.40], [0.30, 0.30, 0.32]], 0.1)), 0.02, 10.0)
    } else if rng.next_f64() < 0.6 {
        let none = Rect { min: DVec2::splat(-2.0), max: DVec2::splat(-1.0) };
        mat(Albedo::WoodFloor { rug: rug.unwrap_or(none) }, 0.04, 20.0)
    } else {
        mat(
            Albedo::Tiles {
                tile: rng.range_f64(0.3, 0.6),
                base: tint(rng, &[[0.40, 0.38, 0.34], [0.55, 0.55, 0.52]], 0.1),
            },
            0.05,
            30.0,
        )
    };
    let floor = b.material(floor);
    let (lx, ly, lz) = (size.x, size.y, size.z);
    b.quad(DVec3::ZERO, DVec3::X * lx, DVec3::Y * ly, label::FLOOR, floor);
    b.quad(DVec3::Z * lz, DVec3::Y * ly, DVec3::X * lx, label::CEILING, ceiling);
    let quads = [
        (DVec3::ZERO, DVec3::Z * lz, DVec3::X * lx),
        (DVec3::Y * ly, DVec3::X * lx, DVec3::Z * lz),
        (DVec3::ZERO, DVec3::Y * ly, DVec3::Z * lz),
        (DVec3::X * lx, DVec3::Z * lz, DVec3::Y * ly),
    ];
    // `walls()` order: south, north, west, east.
    for (k, (o, u, v)) in quads.into_iter().enumerate() {
        let albedo = if plain[k] {
            Albedo::Plain(tint(rng, &[[0.62, 0.62, 0.63], [0.66, 0.63, 0.58]], 0.05))
        } else {
            Albedo::Plaster { base: tint(rng, &WALL_PAINTS, 0.05), contrast: rng.range_f64(0.06, 0.14) as f32 }
        };
        let m = b.material(mat(albedo, 0.0, 1.0));
        b.quad(o, u, v, label::WALL, m);
    }
}

/// The lights of a lighting kind and the ambient light. Powers scale with the room so that
/// a wall at half the room's diagonal from a light receives about the same irradiance in
/// every room.
fn lights(rng: &mut Rng, kind: Lighting, size: DVec3, lamp: Option<DVec3>) -> (Vec<Light>, Rgb) {
    let reach = 0.5 * size.truncate().length();
    let power = |target: f32, soft: f64, rgb: Rgb| rgb.map(|c| c * target * (soft * soft + reach * reach) as f32);
    let ceiling = |rng: &mut Rng, fx: f64, fy: f64| {
        DVec3::new(size.x * (fx + rng.jitter(0.08)), size.y * (fy + rng.jitter(0.08)), size.z - 0.05)
    };
    match kind {
        Lighting::Even => {
            let lights = [(0.33, 0.4), (0.7, 0.62)].map(|(fx, fy)| Light {
                position: ceiling(rng, fx, fy),
                size: 0.3,
                power: power(0.16, 1.0, [1.0, 0.97, 0.9]),
                samples: 2,
                soft: 1.0,
            });
            (lights.to_vec(), [0.16, 0.16, 0.18])
        }
        Lighting::Point => {
            let n = 1 + (size.x * size.y > 20.0) as usize;
            let lights = (0..n)
                .map(|i| {
                    let fx = if n == 1 { 0.5 } else { 0.3 + 0.4 * i as f64 };
                    let mut p = ceiling(rng, fx, 0.5);
                    p.z = rng.range_f64(1.9, size.z - 0.4);
                    Light {
                        position: p,
                        size: 0.0,
                        power: power(0.5 / n as f32, 0.3, [1.0, 0.92, 0.8]),
                        samples: 1,
                        soft: 0.3,
                    }
                })
                .collect();
            (lights, [0.03, 0.03, 0.035])
        }
        Lighting::Area => {
            let l = Light {
                position: ceiling(rng, 0.5, 0.5),
                size: rng.range_f64(0.8, 1.2),
                power: power(0.45, 0.5, [1.0, 1.0, 0.98]),
                samples: 4,
                soft: 0.5,
            };
            (vec![l], [0.05, 0.05, 0.055])
        }
        Lighting::Mixed => {
            let bulb = lamp.unwrap_or(DVec3::new(0.3, 0.3, 1.55));
            let lamp =
                Light { position: bulb, size: 0.0, power: power(0.3, 0.3, [1.0, 0.78, 0.5]), samples: 1, soft: 0.3 };
            let panel = Light {
                position: ceiling(rng, 0.55, 0.5),
                size: 0.8,
                power: power(0.25, 0.5, [0.82, 0.9, 1.0]),
                samples: 3,
                soft: 0.5,
            };
            (vec![lamp, panel], [0.04, 0.04, 0.045])
        }
    }
}

/// Camera poses along a path; every camera at least [`WALL_MARGIN`] from the walls and
/// between [`CAMERA_MIN_Z`] and 1.8 m high.
fn cameras(rng: &mut Rng, path: CameraPath, views: usize, size: DVec3) -> Vec<Pose> {
    let n = views.max(1) as f64;
    let lo = DVec2::splat(WALL_MARGIN);
    let hi = size.truncate() - DVec2::splat(WALL_MARGIN);
    let mid = 0.5 * size.truncate();
    let z_of = |rng: &mut Rng, t: f64, phase: f64| {
        (1.5 + 0.15 * (3.0 * t + phase).sin() + rng.jitter(0.04)).clamp(CAMERA_MIN_Z, 1.8)
    };
    let phase = rng.range_f64(0.0, TAU);
    let pose = |xy: DVec2, z: f64, yaw: f64, pitch: f64| camera_pose(xy.clamp(lo, hi).extend(z), yaw, pitch);
    match path {
        CameraPath::Loop => {
            let half = ((hi - lo) * 0.5 * 0.55).max(DVec2::splat(0.2));
            (0..views)
                .map(|i| {
                    let th = TAU * (i as f64 + rng.jitter(0.2)) / n;
                    let xy = mid
                        + DVec2::new(half.x * th.cos(), half.y * th.sin())
                        + DVec2::new(rng.jitter(0.06), rng.jitter(0.06));
                    let yaw = th + 0.8 * (2.0 * th + phase).sin() + rng.jitter(0.2);
                    let pitch = -0.15 + 0.15 * (1.7 * th + phase).sin() + rng.jitter(0.06);
                    pose(xy, z_of(rng, th, phase), yaw, pitch)
                })
                .collect()
        }
        CameraPath::Ring => {
            let half = (hi - lo) * 0.5;
            (0..views)
                .map(|i| {
                    let th = TAU * (i as f64 + rng.jitter(0.2)) / n;
                    // A rounded rectangle: the ellipse pushed towards the corners.
                    let (c, s) = (th.cos(), th.sin());
                    let r = DVec2::new(c.signum() * c.abs().powf(0.5), s.signum() * s.abs().powf(0.5));
                    let xy = mid + half * r * 0.95;
                    let to_mid = (mid - xy).to_angle();
                    let yaw = to_mid + 0.45 * (1.3 * th + phase).sin() + rng.jitter(0.15);
                    let pitch = -0.3 + 0.12 * (2.1 * th + phase).sin() + rng.jitter(0.05);
                    pose(xy, z_of(rng, th, phase), yaw, pitch)
                })
                .collect()
        }
        CameraPath::Walk => {
            let mut xy = DVec2::new(rng.range_f64(lo.x, hi.x), rng.range_f64(lo.y, hi.y));
            let mut heading = rng.range_f64(0.0, TAU);
            let mut gaze = heading;
            let step = (2.5 * size.truncate().length() / n).clamp(0.03, 0.25);
            (0..views)
                .map(|i| {
                    heading += rng.jitter(0.5);
                    let mut next = xy + step * DVec2::from_angle(heading);
                    if next.x < lo.x || next.x > hi.x {
                        heading = PI - heading;
                        next.x = next.x.clamp(lo.x, hi.x);
                    }
                    if next.y < lo.y || next.y > hi.y {
                        heading = -heading;
                        next.y = next.y.clamp(lo.y, hi.y);
                    }
                    xy = next;
                    // The gaze wanders, pulled back towards the direction of travel.
                    let lag = (heading - gaze + PI).rem_euclid(TAU) - PI;
                    gaze += 0.15 * lag + rng.jitter(0.25);
                    let t = TAU * i as f64 / n;
                    let pitch = -0.22 + 0.15 * (5.0 * t + phase).sin() + rng.jitter(0.06);
                    pose(xy, z_of(rng, 4.0 * t, phase), gaze, pitch)
                })
                .collect()
        }
        CameraPath::Sweep => {
            // Along one long wall, about a third of the way across the room, looking across.
            let long_x = size.x >= size.y;
            let span = if long_x { hi.x - lo.x } else { hi.y - lo.y };
            let len = span.min(2.5);
            let start = rng.range_f64(0.0, span - len);
            let depth = if long_x { size.y } else { size.x };
            let off = (0.33 * depth).clamp(WALL_MARGIN, depth - WALL_MARGIN);
            let across = if long_x { FRAC_PI_2 } else { 0.0 };
            (0..views)
                .map(|i| {
                    let t = i as f64 / (n - 1.0).max(1.0);
                    let s = (if long_x { lo.x } else { lo.y }) + start + len * t;
                    let xy = if long_x { DVec2::new(s, off) } else { DVec2::new(off, s) };
                    let yaw = across + 0.9 * (TAU * t + phase).sin() + rng.jitter(0.03);
                    let pitch = -0.2 + 0.2 * (2.0 * TAU * t).sin() + rng.jitter(0.02);
                    pose(
                        xy + DVec2::new(rng.jitter(0.01), rng.jitter(0.01)),
                        (1.5 + rng.jitter(0.02)).clamp(CAMERA_MIN_Z, 1.8),
                        yaw,
                        pitch,
                    )
                })
                .collect()
        }
    }
}

/// A pose as structure from motion would record it: rotated by a small random angle about
/// a random axis and moved by a small random offset (standard deviations `deg` and `m`).
fn perturbed(rng: &mut Rng, p: &Pose, deg: f64, m: f64) -> Pose {
    if deg == 0.0 && m == 0.0 {
        return *p;
    }
    let w = DVec3::new(rng.normal_f64(), rng.normal_f64(), rng.normal_f64()) * (deg.to_radians() / 3f64.sqrt());
    let t = DVec3::new(rng.normal_f64(), rng.normal_f64(), rng.normal_f64()) * (m / 3f64.sqrt());
    let angle = w.length();
    let r = if angle > 0.0 { DMat3::from_axis_angle(w / angle, angle) } else { DMat3::IDENTITY };
    Pose::new(r * p.rotation, p.translation + t)
}

/// A frame's exposure and white balance: linear gains per channel.
fn frame_gain(rng: &mut Rng, stops: f64, wb: f64) -> Rgb {
    if stops == 0.0 && wb == 0.0 {
        return [1.0; 3];
    }
    let e = 2f64.powf(stops * rng.normal_f64());
    let (r, b) = (1.0 + wb * rng.normal_f64(), 1.0 + wb * rng.normal_f64());
    [(e * r.max(0.2)) as f32, e as f32, (e * b.max(0.2)) as f32]
}
