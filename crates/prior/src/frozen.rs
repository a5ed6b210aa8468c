//! The frozen prior: the trained radiance field in one file, and the queries the surface
//! stage makes of it (paper §3.1–3.3).
//!
//! The file is safetensors (see [`engine::checkpoint`]): the tensors' tables, the basis and
//! the MLP weights, with metadata holding the field's configuration, its box, the ray-march
//! step and the scene normalisation, so the prior is usable without the training run.
//!
//! Queries take positions in the scene's **normalised frame** and are batched and parallel:
//! [`Prior::density`], [`Prior::alpha`], [`Prior::color`], [`Prior::render_segments`] (the
//! local-prior volume rendering of Eq. 5 used by the multi-view visibility check),
//! [`Prior::transmittance_segments`] (whether the prior holds anything along a segment) and
//! [`Prior::density_variance`] (the confidence of the depth-consistency loss, Eq. 8).

use crate::field::{FieldConfig, FieldWorkspace, RadianceField, Samples};
use engine::checkpoint::{CheckpointError, Tensors};
use geom::{Aabb, Normalization};
use rayon::prelude::*;
use std::path::Path;

/// Chunk of samples per task in batched queries.
const CHUNK: usize = 4096;

/// A trained, frozen radiance field and the frame it lives in.
#[derive(Debug, Clone)]
pub struct Prior {
    pub field: RadianceField,
    /// Ray-march step of training, in normalised units (what alphas are calibrated for).
    pub step: f32,
    /// World ↔ normalised frame of the scene the prior was trained on.
    pub normalization: Normalization,
    /// [`data::Scene::capture_id`] of that scene (`None` in files older than it).
    pub capture: Option<String>,
    mlp_weights: Vec<f32>,
}

/// One ray segment to render with the prior: `origin + t·direction` for t in [t0, t1].
#[derive(Debug, Clone, Copy)]
pub struct Segment {
    pub origin: [f32; 3],
    pub direction: [f32; 3],
    pub t0: f32,
    pub t1: f32,
}

const FORMAT: &str = "nerfprior-prior-1";

impl Prior {
    pub fn new(field: RadianceField, step: f32, normalization: Normalization) -> Self {
        let mlp_weights = field.mlp.effective_weights();
        Prior { field, step, normalization, capture: None, mlp_weights }
    }

    /// Refuses a prior trained on another capture, or in another normalised frame than
    /// `scene`'s (its field would answer for the wrong places); the message says which.
    pub fn check_scene(&self, scene: &data::Scene) -> Result<(), String> {
        if let Some(c) = &self.capture {
            let this = scene.capture_id();
            if *c != this {
                return Err(format!(
                    "the prior was trained on another capture ({c}; this one: {this}): train a prior on this dataset"
                ));
            }
        }
        let (a, b) = (&self.normalization, &scene.normalization);
        let same_scale = (a.scale - b.scale).abs() <= 1e-6 * b.scale;
        let same_center = (a.center - b.center).length() * b.scale <= 1e-6;
        if !(same_scale && same_center) {
            return Err(format!(
                "the prior lives in another normalised frame (scale {:.6}, centre {:?}) than this dataset's (scale {:.6}, centre {:?}): it was trained on other data, or with other bounds; train a prior on this dataset as it is loaded now",
                a.scale, a.center, b.scale, b.center
            ));
        }
        Ok(())
    }

    /// Writes the prior to one file, atomically.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let f = &self.field;
        let mut t = Tensors::default();
        f.write_tensors(&mut t);
        t.metadata.insert("format".into(), FORMAT.into());
        t.metadata.insert("config".into(), json(&f.config));
        t.metadata.insert("bbox".into(), json(&f.bbox));
        t.metadata.insert("step".into(), self.step.to_string());
        t.metadata.insert("normalization".into(), json(&self.normalization));
        if let Some(c) = &self.capture {
            t.metadata.insert("capture".into(), c.clone());
        }
        t.save(path)
    }

    /// Reads a prior written by [`Prior::save`]; errors name the file and what is wrong.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let t = Tensors::load(path)?;
        let bad = |msg: String| CheckpointError::Invalid { path: path.into(), msg };
        let meta = |k: &str| t.metadata.get(k).ok_or_else(|| bad(format!("metadata has no '{k}'")));
        if meta("format")? != FORMAT {
            return Err(bad(format!("format is '{}', expected '{FORMAT}'", meta("format")?)));
        }
        let config: FieldConfig = serde_json::from_str(meta("config")?).map_err(|e| bad(format!("bad config: {e}")))?;
        let bbox: Aabb = serde_json::from_str(meta("bbox")?).map_err(|e| bad(format!("bad bbox: {e}")))?;
        let normalization: Normalization =
            serde_json::from_str(meta("normalization")?).map_err(|e| bad(format!("bad normalization: {e}")))?;
        let step: f32 = meta("step")?.parse().map_err(|_| bad("bad step".into()))?;
        if !(step > 0.0 && step.is_finite()) {
            return Err(bad(format!("step {step} must be a finite number above 0")));
        }
        bbox.check_solid().map_err(|m| bad(format!("bbox: {m}")))?;
        normalization.check().map_err(&bad)?;
        let mut field = RadianceField::new(config, bbox, 0);
        field.read_tensors(&t, path)?;
        let mut prior = Prior::new(field, step, normalization);
        prior.capture = t.metadata.get("capture").cloned();
        Ok(prior)
    }

    /// Densities σ at positions (n × 3), parallel.
    pub fn density(&self, positions: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; positions.len() / 3];
        out.par_chunks_mut(CHUNK).zip(positions.par_chunks(CHUNK * 3)).for_each(|(o, p)| self.field.density_at(p, o));
        out
    }

    /// α = 1 − exp(−σ · step · distance_scale) for a step in normalised units.
    pub fn alpha(&self, positions: &[f32], step: f32) -> Vec<f32> {
        let k = step * self.field.config.distance_scale;
        self.density(positions).into_iter().map(|s| 1.0 - (-s * k).exp()).collect()
    }

    /// View-dependent colours at positions seen along unit directions (n × 3 each).
    pub fn color(&self, positions: &[f32], directions: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; positions.len()];
        out.par_chunks_mut(CHUNK * 3)
            .zip(positions.par_chunks(CHUNK * 3).zip(directions.par_chunks(CHUNK * 3)))
            .for_each_init(FieldWorkspace::default, |ws, (o, (p, d))| {
                self.field.forward(&self.mlp_weights, Samples { positions: p, directions: d }, ws);
                o.copy_from_slice(ws.rgb());
            });
        out
    }

    /// Local volume rendering of the prior along each segment (paper Eq. 5): `m` samples at
    /// the centres of equal intervals δ = (t1 − t0)/m, α_k = 1 − exp(−σ_k δ · distance_scale),
    /// colour Σ T_k α_k c_k. Returns the colour and the accumulated opacity per segment.
    pub fn render_segments(&self, segments: &[Segment], m: usize) -> Vec<([f32; 3], f32)> {
        let m = m.max(1);
        segments
            .par_chunks((CHUNK / m).max(1))
            .flat_map_iter(|chunk| {
                let mut pos = Vec::with_capacity(chunk.len() * m * 3);
                let mut dir = Vec::with_capacity(chunk.len() * m * 3);
                for s in chunk {
                    let dt = (s.t1 - s.t0) / m as f32;
                    for k in 0..m {
                        let t = s.t0 + (k as f32 + 0.5) * dt;
                        for a in 0..3 {
                            pos.push(s.origin[a] + t * s.direction[a]);
                        }
                        dir.extend_from_slice(&s.direction);
                    }
                }
                let mut ws = FieldWorkspace::default();
                self.field.forward(&self.mlp_weights, Samples { positions: &pos, directions: &dir }, &mut ws);
                let (sigma, rgb) = (ws.sigma().to_vec(), ws.rgb().to_vec());
                chunk
                    .iter()
                    .enumerate()
                    .map(|(i, s)| {
                        let k = (s.t1 - s.t0) / m as f32 * self.field.config.distance_scale;
                        let (mut c, mut trans) = ([0.0f32; 3], 1.0f32);
                        for j in i * m..(i + 1) * m {
                            let a = 1.0 - (-sigma[j] * k).exp();
                            for ch in 0..3 {
                                c[ch] += trans * a * rgb[j * 3 + ch];
                            }
                            trans *= 1.0 - a;
                        }
                        (c, 1.0 - trans)
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// Transmittance of each segment, exp(−Σ σ δ · distance_scale) marched at the prior's
    /// own step (density only, no colour): how much of what lies beyond the segment's end
    /// the prior lets through to its start. With the segment from a source camera to just
    /// before a surface point, it says whether the prior has anything in between.
    pub fn transmittance_segments(&self, segments: &[Segment]) -> Vec<f32> {
        let scale = self.field.config.distance_scale;
        segments
            .par_iter()
            .map(|s| {
                let (sigma, dt) = self.densities_along(s);
                (-sigma.iter().sum::<f32>() * dt * scale).exp()
            })
            .collect()
    }

    /// The densities at the centres of equal intervals of about the prior's step along a
    /// segment (at most 2^16 of them), and that interval; none for an empty segment.
    pub(crate) fn densities_along(&self, s: &Segment) -> (Vec<f32>, f32) {
        let n = (((s.t1 - s.t0) / self.step).ceil().max(0.0) as usize).min(1 << 16);
        if n == 0 {
            return (Vec::new(), 0.0);
        }
        let dt = (s.t1 - s.t0) / n as f32;
        let mut pos = Vec::with_capacity(n * 3);
        for i in 0..n {
            let t = s.t0 + (i as f32 + 0.5) * dt;
            pos.extend((0..3).map(|a| s.origin[a] + t * s.direction[a]));
        }
        let mut sigma = vec![0.0f32; n];
        self.field.density_at(&pos, &mut sigma);
        (sigma, dt)
    }

    /// Variance of the prior density over `k` points on a circle of `radius` around each
    /// point p in the plane through p orthogonal to its normal n (the tangent plane), plus p
    /// itself: low on flat, confidently reconstructed surfaces (paper Eq. 8, sgn_σ).
    pub fn density_variance(&self, points: &[f32], normals: &[f32], radius: f32, k: usize) -> Vec<f32> {
        let n = points.len() / 3;
        let per = k + 1;
        let mut probe = Vec::with_capacity(n * per * 3);
        for i in 0..n {
            let p = glam::Vec3::from_slice(&points[i * 3..i * 3 + 3]);
            let nn = glam::Vec3::from_slice(&normals[i * 3..i * 3 + 3]).normalize_or(glam::Vec3::Z);
            let (u, v) = nn.any_orthonormal_pair();
            probe.extend_from_slice(&p.to_array());
            for j in 0..k {
                let a = j as f32 / k as f32 * std::f32::consts::TAU;
                probe.extend_from_slice(&(p + radius * (a.cos() * u + a.sin() * v)).to_array());
            }
        }
        let d = self.density(&probe);
        d.chunks_exact(per)
            .map(|c| {
                let mean = c.iter().sum::<f32>() / per as f32;
                c.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / per as f32
            })
            .collect()
    }
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("plain data serialises")
}
