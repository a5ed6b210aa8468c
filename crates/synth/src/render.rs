//! A small CPU ray tracer over the scene's triangle mesh: one primary ray through each
//! pixel centre (so depth and normals are exact for the ground-truth mesh), procedural
//! albedo, ambient light plus area-ish lights with shadows, and Blinn-Phong highlights.
//!
//! Lights are small squares sampled at a fixed set of points, so shadows have a soft edge
//! that is identical in every view (random per-pixel samples would add noise that no
//! multi-view method can explain).

use crate::shapes::Builder;
use crate::texture::{Material, Rgb};
use data::image::Image8;
use geom::{label, pixel_center_ray, Bvh, Intrinsics, Pose, Ray, TriMesh};
use glam::DVec3;
use rayon::prelude::*;

/// A light: a horizontal square of side `size` facing every direction (a sampled area
/// light; a point light when `samples` is 1), with linear RGB `power`. Irradiance at
/// distance d is `power / (soft² + d²)`: inverse-square far away, bounded near the light.
#[derive(Debug, Clone)]
pub struct Light {
    pub position: DVec3,
    pub size: f64,
    pub power: Rgb,
    /// Sample points per axis (n² shadow rays per pixel).
    pub samples: u32,
    /// Softening distance of the falloff (metres).
    pub soft: f64,
}

impl Light {
    fn sample_points(&self) -> Vec<DVec3> {
        let n = self.samples.max(1);
        let mut pts = Vec::with_capacity((n * n) as usize);
        for j in 0..n {
            for i in 0..n {
                let s = (i as f64 + 0.5) / n as f64 - 0.5;
                let t = (j as f64 + 0.5) / n as f64 - 0.5;
                pts.push(self.position + DVec3::new(s * self.size, t * self.size, 0.0));
            }
        }
        pts
    }
}

/// Everything the renderer needs.
pub struct World {
    pub mesh: TriMesh,
    pub bvh: Bvh,
    /// The faces that can cast shadows: those labelled [`label::OBJECT`]. The room's
    /// structure is a convex box and the object scene's ground a plane under everything,
    /// so neither can block the segment between a surface point and a light on their
    /// inner side; leaving them out gives the same shadows at a fraction of the cost
    /// (a shadow ray inside a closed room otherwise walks the walls' whole tree).
    shadow_bvh: Bvh,
    face_material: Vec<u16>,
    materials: Vec<Material>,
    /// Per-vertex shading normals.
    shading_normals: Vec<DVec3>,
    lights: Vec<(Light, Vec<DVec3>)>,
    pub ambient: Rgb,
    /// Colour of rays that hit nothing (linear).
    pub background: Rgb,
}

/// Everything rendered for one view, row-major.
pub struct ViewRender {
    pub image: Image8,
    /// z-depth in world units, 0 where the ray hits nothing.
    pub depth: Vec<f32>,
    /// Camera-space unit normals (OpenCV axes) facing the camera, zero where nothing is hit.
    pub normal: Vec<[f32; 3]>,
    /// Mesh face hit by the pixel-centre ray, `u32::MAX` for none.
    pub face: Vec<u32>,
}

/// Offset of shadow-ray origins along the normal: well above the `f64` intersection error
/// at room scale, well below any gap between surfaces in the scenes.
const SHADOW_OFFSET: f64 = 2e-4;

impl World {
    pub fn new(builder: Builder, lights: Vec<Light>, ambient: Rgb, background: Rgb) -> Self {
        let mesh = builder.to_mesh();
        let bvh = Bvh::build(&mesh);
        let labels = mesh.face_labels.as_deref().unwrap_or(&[]);
        let occluders = TriMesh {
            vertices: mesh.vertices.clone(),
            faces: mesh.faces.iter().zip(labels).filter(|(_, &l)| l == label::OBJECT).map(|(f, _)| *f).collect(),
            ..Default::default()
        };
        let shadow_bvh = Bvh::build(&occluders);
        let lights = lights.into_iter().map(|l| {
            let pts = l.sample_points();
            (l, pts)
        });
        World {
            mesh,
            bvh,
            shadow_bvh,
            face_material: builder.face_material,
            materials: builder.materials,
            shading_normals: builder.normals,
            lights: lights.collect(),
            ambient,
            background,
        }
    }

    /// Renders one view; `gain` scales the linear radiance per channel before encoding (a
    /// camera's exposure and white balance; 1 for none).
    pub fn render(&self, k: &Intrinsics, pose: &Pose, gain: Rgb) -> ViewRender {
        let (w, h) = (k.width as usize, k.height as usize);
        let w2c = pose.rotation.transpose();
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0f32; w * h];
        let mut normal = vec![[0f32; 3]; w * h];
        let mut face = vec![u32::MAX; w * h];
        rgb.par_chunks_mut(w * 3)
            .zip(depth.par_chunks_mut(w))
            .zip(normal.par_chunks_mut(w))
            .zip(face.par_chunks_mut(w))
            .enumerate()
            .for_each(|(row, (((rgb, depth), normal), face))| {
                for col in 0..w {
                    let ray = pixel_center_ray(k, pose, col as u32, row as u32);
                    let (c, hit) = self.trace(&ray);
                    let c = [c[0] * gain[0], c[1] * gain[1], c[2] * gain[2]];
                    rgb[col * 3..col * 3 + 3].copy_from_slice(&encode(c));
                    if let Some((t, f, n)) = hit {
                        depth[col] = (t * ray.z_scale) as f32;
                        let nc = w2c * n;
                        normal[col] = [nc.x as f32, nc.y as f32, nc.z as f32];
                        face[col] = f;
                    }
                }
            });
        ViewRender { image: Image8 { width: k.width, height: k.height, data: rgb }, depth, normal, face }
    }

    /// Radiance along a ray and, when it hits, (t, face, geometric normal facing the ray).
    fn trace(&self, ray: &Ray) -> (Rgb, Option<(f64, u32, DVec3)>) {
        let Some(hit) = self.bvh.intersect(ray, f64::INFINITY) else {
            return (self.background, None);
        };
        let f = hit.face as usize;
        let mut ng = self.mesh.face_normal_scaled(f).normalize_or_zero();
        if ng.dot(ray.direction) > 0.0 {
            ng = -ng;
        }
        let [a, b, c] = self.mesh.faces[f];
        let w0 = 1.0 - hit.u - hit.v;
        let mut ns = (self.shading_normals[a as usize] * w0
            + self.shading_normals[b as usize] * hit.u
            + self.shading_normals[c as usize] * hit.v)
            .normalize_or_zero();
        if ns.dot(ng) <= 0.0 {
            ns = ng;
        }
        let p = ray.at(hit.t);
        let m = &self.materials[self.face_material[f] as usize];
        let albedo = m.albedo_at(p);
        let view = -ray.direction;
        let origin = p + ng * SHADOW_OFFSET;
        let mut diffuse = self.ambient;
        let mut spec = [0f32; 3];
        for (light, pts) in &self.lights {
            let mut lit = false;
            let mut cos_sum = 0.0f32;
            let mut spec_sum = 0.0f32;
            for &q in pts {
                let to = q - origin;
                let dist = to.length();
                let l = to / dist;
                let cos_g = l.dot(ng);
                let cos_s = l.dot(ns);
                if cos_g <= 0.0 || cos_s <= 0.0 {
                    continue;
                }
                let shadow = Ray { origin, direction: l, z_scale: 1.0 };
                if self.shadow_bvh.occluded(&shadow, dist - SHADOW_OFFSET) {
                    continue;
                }
                lit = true;
                let fall = 1.0 / (light.soft * light.soft + dist * dist) as f32;
                cos_sum += cos_s as f32 * fall;
                if m.specular > 0.0 {
                    let hv = (l + view).normalize_or_zero();
                    spec_sum += (ns.dot(hv).max(0.0) as f32).powf(m.shininess) * fall;
                }
            }
            if !lit {
                continue;
            }
            let n = pts.len() as f32;
            for ch in 0..3 {
                diffuse[ch] += light.power[ch] * cos_sum / n;
                spec[ch] += light.power[ch] * m.specular * spec_sum / n;
            }
        }
        let out =
            [albedo[0] * diffuse[0] + spec[0], albedo[1] * diffuse[1] + spec[1], albedo[2] * diffuse[2] + spec[2]];
        (out, Some((hit.t, hit.face, ng)))
    }
}

/// Linear radiance to 8-bit display values (clamp, then a 2.2 gamma).
fn encode(c: Rgb) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + 0.5) as u8)
}

#[cfg(test)]
mod tests {
    use crate::{layout, SynthConfig};
    use geom::{image_rays, Ray};

    /// Shadow rays tested against the occluders alone agree with the whole mesh (the
    /// structure can never be in the way), for points seen by real views.
    #[test]
    fn occluder_tree_gives_the_same_shadows() {
        for cfg in [SynthConfig::room(), SynthConfig::object()] {
            let lay = layout(&SynthConfig { views: 6, width: 40, height: 30, ..cfg }, None);
            let w = &lay.world;
            let (mut tested, mut shadowed) = (0, 0);
            for pose in &lay.poses {
                for ray in image_rays(&lay.intrinsics, pose) {
                    let Some(hit) = w.bvh.intersect(&ray, f64::INFINITY) else { continue };
                    let mut n = w.mesh.face_normal_scaled(hit.face as usize).normalize();
                    if n.dot(ray.direction) > 0.0 {
                        n = -n;
                    }
                    let origin = ray.at(hit.t) + n * super::SHADOW_OFFSET;
                    for (_, pts) in &w.lights {
                        for &q in pts {
                            let to = q - origin;
                            let dist = to.length();
                            let r = Ray { origin, direction: to / dist, z_scale: 1.0 };
                            let full = w.bvh.occluded(&r, dist - super::SHADOW_OFFSET);
                            assert_eq!(full, w.shadow_bvh.occluded(&r, dist - super::SHADOW_OFFSET));
                            tested += 1;
                            shadowed += full as usize;
                        }
                    }
                }
            }
            assert!(shadowed > 0 && shadowed < tested, "{shadowed} of {tested}");
        }
    }
}
