//! Procedural solid textures (functions of the world-space point), so a surface point has
//! the same albedo in every view and no texture coordinates are needed.
//!
//! Albedos are linear RGB in [0, 1]; the renderer applies lighting and then the display
//! gamma.

use crate::rng::{hash2, hash3};
use glam::{DVec2, DVec3};

pub type Rgb = [f32; 3];

/// Smooth value noise in [0, 1]: trilinear interpolation of lattice hashes with a
/// smoothstep fade, continuous everywhere.
pub fn value_noise(p: DVec3, seed: u64) -> f32 {
    let f = p.floor();
    let (ix, iy, iz) = (f.x as i64, f.y as i64, f.z as i64);
    let t = (p - f).as_vec3();
    let s = t * t * (glam::Vec3::splat(3.0) - 2.0 * t);
    let h = |dx: i64, dy: i64, dz: i64| hash3(ix + dx, iy + dy, iz + dz, seed);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(h(0, 0, 0), h(1, 0, 0), s.x);
    let x10 = lerp(h(0, 1, 0), h(1, 1, 0), s.x);
    let x01 = lerp(h(0, 0, 1), h(1, 0, 1), s.x);
    let x11 = lerp(h(0, 1, 1), h(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// Fractal sum of `octaves` noise layers (each twice the frequency, half the amplitude),
/// normalised to [0, 1].
pub fn fbm(p: DVec3, seed: u64, octaves: u32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 1.0;
    let mut norm = 0.0;
    let mut q = p;
    for o in 0..octaves {
        sum += amp * value_noise(q, seed.wrapping_add(o as u64 * 0x1234_5677));
        norm += amp;
        amp *= 0.5;
        // An irrational-ish offset keeps octaves from sharing lattice points.
        q = q * 2.0 + DVec3::new(0.37, 0.71, 0.13);
    }
    sum / norm
}

fn scale(c: Rgb, s: f32) -> Rgb {
    [c[0] * s, c[1] * s, c[2] * s]
}

fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    (t * t * (3.0 - 2.0 * t)) as f32
}

/// Distance of `x` to the nearest multiple of `period`.
fn dist_to_grid(x: f64, period: f64) -> f64 {
    let f = (x / period).rem_euclid(1.0);
    f.min(1.0 - f) * period
}

/// An axis-aligned rectangle on the floor (world x, y).
#[derive(Debug, Clone, Copy)]
pub struct Rect {
    pub min: DVec2,
    pub max: DVec2,
}

impl Rect {
    pub fn contains(&self, p: DVec2) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
}

/// How a surface's albedo varies over it.
#[derive(Debug, Clone)]
pub enum Albedo {
    /// Constant colour: textureless surfaces.
    Plain(Rgb),
    /// Painted plaster: the base colour with low-contrast noise (`contrast` is the peak
    /// relative variation).
    Plaster { base: Rgb, contrast: f32 },
    /// Wooden floor planks running along x, with a rug drawn on it inside `rug`.
    WoodFloor { rug: Rect },
    /// Table-top wood grain along the direction `along` (unit, horizontal).
    Wood { light: Rgb, dark: Rgb, along: DVec3 },
    /// Cardboard with a tape strip along the box's local x axis through its centre.
    Cardboard { center: DVec3, along: DVec3, tint: f32 },
    /// Latitude-longitude checker about `center` with `bands` divisions of the full turn.
    SphereChecker { center: DVec3, a: Rgb, b: Rgb, bands: u32 },
    /// Bands around the vertical axis through `center`.
    Bands { center: DVec3, a: Rgb, b: Rgb, count: u32 },
    /// Diagonal stripes in the horizontal plane plus faint noise.
    Stripes { a: Rgb, b: Rgb, period: f64 },
    /// Upholstery: a fine weave with slow colour variation.
    Fabric { base: Rgb },
    /// An abstract painting: smooth colourful blobs.
    Painting,
    /// Stone tiles of size `tile` with grout lines, per-tile tint and noise.
    Tiles { tile: f64, base: Rgb },
    /// A solid texture for meshes without texture coordinates: colourful blobs of about
    /// `feature` metres in three dimensions with fine speckle, so photographs of any
    /// shape have something to match between views.
    Solid { feature: f64 },
}

/// A surface's appearance: albedo, Blinn-Phong specular strength and exponent.
#[derive(Debug, Clone)]
pub struct Material {
    pub albedo: Albedo,
    pub specular: f32,
    pub shininess: f32,
    /// Texture seed (from the scene seed and the material's index).
    pub seed: u64,
}

impl Material {
    /// The albedo at world point `p`.
    pub fn albedo_at(&self, p: DVec3) -> Rgb {
        let seed = self.seed;
        match &self.albedo {
            Albedo::Plain(c) => *c,
            Albedo::Plaster { base, contrast } => {
                let coarse = fbm(p * 4.0, seed, 3) - 0.5;
                let fine = value_noise(p * 40.0, seed ^ 0xF1E) - 0.5;
                scale(*base, 1.0 + contrast * (1.4 * coarse + 0.6 * fine))
            }
            Albedo::WoodFloor { rug } => {
                if rug.contains(p.truncate()) {
                    rug_albedo(p, rug, seed)
                } else {
                    wood_floor(p, seed)
                }
            }
            Albedo::Wood { light, dark, along } => {
                let across = DVec3::Z.cross(*along);
                let a = p.dot(*along);
                let c = p.dot(across);
                // Grain: long along the board, fine across it, slightly wavy.
                let warp = fbm(DVec3::new(a * 1.5, c * 4.0, p.z * 4.0), seed, 2) as f64;
                let rings = (c * 55.0 + warp * 6.0).sin() * 0.5 + 0.5;
                let streak = fbm(DVec3::new(a * 0.8, c * 30.0, 0.0), seed ^ 0xAB, 3);
                mix(*light, *dark, (0.55 * rings as f32 + 0.45 * streak).clamp(0.0, 1.0))
            }
            Albedo::Cardboard { center, along, tint } => {
                let across = DVec3::Z.cross(*along);
                let local = (p - *center).dot(across);
                if local.abs() < 0.025 {
                    let n = value_noise(p * 60.0, seed) - 0.5;
                    return scale([0.62, 0.52, 0.34], 1.0 + 0.06 * n);
                }
                let n = fbm(p * 12.0, seed, 3) - 0.5;
                let speck = value_noise(p * 90.0, seed ^ 7) - 0.5;
                scale([0.42 * tint, 0.28 * tint, 0.14 * tint], 1.0 + 0.35 * n + 0.15 * speck)
            }
            Albedo::SphereChecker { center, a, b, bands } => {
                let d = (p - *center).normalize_or_zero();
                let lon = d.y.atan2(d.x) / std::f64::consts::TAU + 0.5;
                let lat = d.z.clamp(-1.0, 1.0).acos() / std::f64::consts::PI;
                let k = (lon * *bands as f64).floor() as i64 + (lat * (*bands as f64 / 2.0)).floor() as i64;
                if k.rem_euclid(2) == 0 {
                    *a
                } else {
                    *b
                }
            }
            Albedo::Bands { center, a, b, count } => {
                let d = p - *center;
                let ang = d.y.atan2(d.x) / std::f64::consts::TAU + 0.5;
                let t = ((ang * *count as f64).fract() * std::f64::consts::TAU).sin() * 0.5 + 0.5;
                mix(*a, *b, smoothstep(0.3, 0.7, t))
            }
            Albedo::Stripes { a, b, period } => {
                let s = ((p.x + p.y + 0.5 * p.z) / period).rem_euclid(1.0);
                let base = if s < 0.5 { *a } else { *b };
                let n = fbm(p * 20.0, seed, 2) - 0.5;
                scale(base, 1.0 + 0.12 * n)
            }
            Albedo::Fabric { base } => {
                let weave = ((p.x * 400.0).sin() * (p.y * 400.0 + p.z * 400.0).sin()) as f32;
                let slow = fbm(p * 3.0, seed, 3) - 0.5;
                scale(*base, 1.0 + 0.08 * weave + 0.5 * slow)
            }
            Albedo::Painting => {
                let a = fbm(p * 3.0, seed, 4);
                let b = fbm(p * 5.0 + DVec3::splat(7.0), seed ^ 0x3, 3);
                let c1: Rgb = [0.60, 0.35, 0.05];
                let c2: Rgb = [0.05, 0.20, 0.45];
                let c3: Rgb = [0.55, 0.52, 0.45];
                mix(mix(c1, c2, smoothstep(0.40, 0.60, a as f64)), c3, smoothstep(0.55, 0.70, b as f64))
            }
            Albedo::Solid { feature } => {
                let q = p / *feature;
                let a = fbm(q, seed, 3);
                let b = fbm(q * 1.7 + DVec3::splat(5.0), seed ^ 0x5, 3);
                let speckle = value_noise(p * (8.0 / *feature), seed ^ 0x9) - 0.5;
                let c1: Rgb = [0.70, 0.42, 0.12];
                let c2: Rgb = [0.10, 0.30, 0.55];
                let c3: Rgb = [0.78, 0.76, 0.70];
                let c = mix(mix(c1, c2, smoothstep(0.35, 0.65, a as f64)), c3, smoothstep(0.50, 0.70, b as f64));
                scale(c, 1.0 + 0.35 * speckle)
            }
            Albedo::Tiles { tile, base } => {
                let grout = dist_to_grid(p.x, *tile).min(dist_to_grid(p.y, *tile));
                let (ix, iy) = ((p.x / tile).floor() as i64, (p.y / tile).floor() as i64);
                let tint = 0.75 + 0.5 * hash2(ix, iy, seed);
                let n = fbm(p * 9.0, seed ^ 0x77, 3) - 0.5;
                let speck = value_noise(p * 70.0, seed ^ 0x78) - 0.5;
                let stone = scale(*base, tint * (1.0 + 0.5 * n + 0.2 * speck));
                mix([0.08, 0.08, 0.08], stone, smoothstep(0.004, 0.010, grout))
            }
        }
    }
}

/// Oak-like planks 16 cm wide along x, in staggered lengths, each with its own tint, grain
/// and dark joints.
fn wood_floor(p: DVec3, seed: u64) -> Rgb {
    const WIDTH: f64 = 0.16;
    const LENGTH: f64 = 1.2;
    let row = (p.y / WIDTH).floor() as i64;
    let offset = hash2(row, 17, seed) as f64 * LENGTH;
    let plank = ((p.x + offset) / LENGTH).floor() as i64;
    let tint = 0.75 + 0.5 * hash2(row, plank, seed ^ 0x9A);
    let grain_warp = fbm(DVec3::new(p.x * 0.6, p.y * 6.0, row as f64), seed ^ 0x31, 2) as f64;
    let grain = ((p.y * 90.0 + grain_warp * 12.0).sin() * 0.5 + 0.5) as f32;
    let streak = fbm(DVec3::new(p.x * 1.5, p.y * 40.0, plank as f64), seed ^ 0x32, 3);
    let light: Rgb = [0.34, 0.20, 0.09];
    let dark: Rgb = [0.20, 0.11, 0.05];
    let wood = scale(mix(light, dark, (0.4 * grain + 0.6 * streak).clamp(0.0, 1.0)), tint);
    let joint = dist_to_grid(p.y, WIDTH).min(dist_to_grid(p.x + offset, LENGTH));
    mix(scale(wood, 0.35), wood, smoothstep(0.002, 0.008, joint))
}

/// A rug: a dark red border, a cream band, and a field of blue and red diamonds, with a
/// faint fibre texture.
fn rug_albedo(p: DVec3, rug: &Rect, seed: u64) -> Rgb {
    let q = p.truncate();
    let edge = (q - rug.min).min(rug.max - q).min_element();
    let fibre = 1.0 + 0.08 * (value_noise(p * 120.0, seed ^ 0x5) - 0.5) + 0.1 * (fbm(p * 8.0, seed ^ 0x6, 2) - 0.5);
    let red: Rgb = [0.40, 0.06, 0.05];
    let cream: Rgb = [0.62, 0.55, 0.40];
    let blue: Rgb = [0.06, 0.10, 0.28];
    let c = if edge < 0.10 {
        red
    } else if edge < 0.16 {
        cream
    } else {
        let local = q - rug.min;
        let cell = 0.22;
        let u = (local.x / cell).rem_euclid(1.0) - 0.5;
        let v = (local.y / cell).rem_euclid(1.0) - 0.5;
        let d = u.abs() + v.abs();
        if d < 0.22 {
            red
        } else if d < 0.32 {
            cream
        } else {
            blue
        }
    };
    scale(c, fibre)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_continuous() {
        let mut prev = value_noise(DVec3::new(0.0, 0.3, 0.7), 5);
        for i in 1..2000 {
            let p = DVec3::new(i as f64 * 0.001, 0.3, 0.7);
            let v = value_noise(p, 5);
            assert!((0.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.02, "jump at {p:?}");
            prev = v;
        }
        let f = fbm(DVec3::new(-3.2, 1.0, 8.5), 1, 4);
        assert!((0.0..=1.0).contains(&f));
    }
}
