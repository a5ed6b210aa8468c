//! TSDF fusion of a scene's metric depth maps (KinectFusion-style): the reference surface
//! that `+depth` reconstructions of RGB-D captures are compared with.
//!
//! Each voxel centre is projected into every frame with a metric depth map; where the
//! pixel has a depth `d` and the voxel's camera z-depth is `z`, the signed distance along
//! the optical axis `d − z` (positive in front of the surface) truncated to `[−τ, τ]` and
//! divided by `τ` joins the voxel's running average with weight 1. Voxels more than `τ`
//! behind the measured surface are left alone (they are occluded, not empty). Marching
//! cubes at 0 then gives the surface, keeping only the cells whose eight corners were all
//! observed, so unobserved space never adds a sheet.

use anyhow::{bail, Result};
use geom::TriMesh;
use rayon::prelude::*;

/// Fusion parameters (world units).
#[derive(Debug, Clone, Copy)]
pub struct TsdfOptions {
    /// Voxel edge.
    pub voxel: f64,
    /// Truncation distance τ.
    pub truncation: f64,
}

/// A fused volume: `tsdf[i]` in [−1, 1] where `weight[i] > 0`.
#[derive(Debug, Clone)]
pub struct TsdfVolume {
    /// Centre of voxel (0, 0, 0).
    pub origin: [f64; 3],
    pub voxel: f64,
    pub dims: [usize; 3],
    pub tsdf: Vec<f32>,
    pub weight: Vec<f32>,
}

impl TsdfVolume {
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    /// Fraction of voxels that some depth map observed.
    pub fn observed_fraction(&self) -> f64 {
        self.weight.iter().filter(|w| **w > 0.0).count() as f64 / self.weight.len().max(1) as f64
    }
}

/// Fuses every frame's metric depth (decoded scene, world frame) over the scene's bounds.
pub fn fuse(scene: &data::Scene, opts: &TsdfOptions) -> Result<TsdfVolume> {
    if !(opts.voxel > 0.0 && opts.voxel.is_finite() && opts.truncation > 0.0 && opts.truncation.is_finite()) {
        bail!("TSDF voxel ({}) and truncation ({}) must be positive", opts.voxel, opts.truncation);
    }
    let frames: Vec<usize> = (0..scene.frames.len())
        .filter(|&i| scene.depths.get(i).and_then(|d| d.as_ref()).is_some_and(|d| d.kind == data::DepthKind::Metric))
        .collect();
    if frames.is_empty() {
        bail!("{}: no frame has a metric depth map to fuse", scene.source.display());
    }
    let b = scene.bounds;
    let ext = b.extent();
    // Float to integer casts saturate, so an absurd voxel gives huge sides, not a wrap.
    let sides = [ext.x, ext.y, ext.z].map(|e| ((e / opts.voxel).ceil() as u64).max(2));
    // A signed distance and a weight per voxel, 4 bytes each.
    geom::MemoryBudget::get()
        .and_then(|b| {
            b.check(
                &format!("a {}×{}×{} TSDF volume at voxel {}", sides[0], sides[1], sides[2], opts.voxel),
                geom::memory::checked_product(&[sides[0], sides[1], sides[2], 8]),
            )
        })
        .map_err(|m| anyhow::anyhow!("{m}; use a larger voxel"))?;
    let dims = sides.map(|d| d as usize);
    let count = dims[0] * dims[1] * dims[2];
    let origin = [b.min.x + 0.5 * opts.voxel, b.min.y + 0.5 * opts.voxel, b.min.z + 0.5 * opts.voxel];
    let mut tsdf = vec![0.0f32; count];
    let mut weight = vec![0.0f32; count];
    let slab = dims[0] * dims[1];
    tsdf.par_chunks_mut(slab).zip(weight.par_chunks_mut(slab)).enumerate().for_each(|(k, (ts, ws))| {
        let z = origin[2] + k as f64 * opts.voxel;
        for &f in &frames {
            let frame = &scene.frames[f];
            let depth = scene.depths[f].as_ref().expect("filtered to frames with depth");
            let (k_cam, pose) = (&frame.intrinsics, &frame.pose);
            for j in 0..dims[1] {
                let y = origin[1] + j as f64 * opts.voxel;
                for i in 0..dims[0] {
                    let p = glam::DVec3::new(origin[0] + i as f64 * opts.voxel, y, z);
                    let c = pose.world_to_camera(p);
                    let Some(px) = k_cam.project(c) else { continue };
                    if !k_cam.contains(px) {
                        continue;
                    }
                    let Some(d) = depth.get(px.x as u32, px.y as u32) else { continue };
                    let sdf = d - c.z;
                    if sdf < -opts.truncation {
                        continue;
                    }
                    let v = (sdf / opts.truncation).min(1.0) as f32;
                    let at = j * dims[0] + i;
                    let w = ws[at];
                    ts[at] = (ts[at] * w + v) / (w + 1.0);
                    ws[at] = w + 1.0;
                }
            }
        }
    });
    Ok(TsdfVolume { origin, voxel: opts.voxel, dims, tsdf, weight })
}

/// The zero level set of the volume over the cells whose corners were all observed.
pub fn extract(vol: &TsdfVolume) -> Result<TriMesh> {
    let [nx, ny, nz] = vol.dims;
    let max = [0, 1, 2].map(|a| vol.origin[a] + (vol.dims[a] - 1) as f64 * vol.voxel);
    let grid = mesh::Grid { min: vol.origin, max, res: vol.dims };
    let at = |p: &[f32; 3]| {
        let idx =
            |a: usize| (((p[a] as f64 - vol.origin[a]) / vol.voxel).round().max(0.0) as usize).min(vol.dims[a] - 1);
        vol.index(idx(0), idx(1), idx(2))
    };
    let raw = mesh::extract(&grid, mesh::Options::default(), |pts, out| {
        for (p, o) in pts.iter().zip(out.iter_mut()) {
            let i = at(p);
            // Unobserved points read as free space; the cells they touch are dropped below.
            *o = if vol.weight[i] > 0.0 { vol.tsdf[i] } else { 1.0 };
        }
    })?;
    // Keep a face only when the cell holding its centroid has eight observed corners.
    let observed_cell = |c: [f64; 3]| {
        let base = [0, 1, 2].map(|a| ((c[a] - vol.origin[a]) / vol.voxel).floor().max(0.0) as usize);
        if base[0] + 1 >= nx || base[1] + 1 >= ny || base[2] + 1 >= nz {
            return false;
        }
        (0..8).all(|n| vol.weight[vol.index(base[0] + (n & 1), base[1] + ((n >> 1) & 1), base[2] + (n >> 2))] > 0.0)
    };
    let keep: Vec<[u32; 3]> = raw
        .faces
        .iter()
        .filter(|f| {
            let v = f.map(|i| raw.vertices[i as usize]);
            observed_cell([0, 1, 2].map(|a| (v[0][a] + v[1][a] + v[2][a]) as f64 / 3.0))
        })
        .copied()
        .collect();
    let mut remap = vec![u32::MAX; raw.vertices.len()];
    let mut out = TriMesh::default();
    for f in &keep {
        let mut g = [0u32; 3];
        for (gi, &v) in g.iter_mut().zip(f) {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = out.vertices.len() as u32;
                out.vertices.push(raw.vertices[v as usize]);
            }
            *gi = remap[v as usize];
        }
        out.faces.push(g);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room(views: usize, width: u32, height: u32) -> synth::SynthScene {
        let mut cfg = synth::SynthConfig::room();
        cfg.views = views;
        cfg.width = width;
        cfg.height = height;
        synth::generate(&cfg)
    }

    /// The built-in room's depth fused at 4 cm lies on the true walls: most fused vertices
    /// are within a voxel of the ground-truth mesh.
    #[test]
    fn fusion_of_the_synthetic_room_lies_on_its_walls() {
        let generated = room(12, 64, 48);
        let scene = generated.to_scene();
        let vol = fuse(&scene, &TsdfOptions { voxel: 0.04, truncation: 0.12 }).unwrap();
        assert!(vol.observed_fraction() > 0.05, "{}", vol.observed_fraction());
        let m = extract(&vol).unwrap();
        assert!(m.faces.len() > 1000, "{} faces", m.faces.len());
        let gt = &generated.mesh;
        let tree = eval::KdTree::build(&eval::sample::sample_surface(gt, 200_000, 1).points);
        let near = m.vertices.iter().filter(|v| tree.nearest(**v).is_some_and(|n| n.distance < 0.04)).count();
        let frac = near as f64 / m.vertices.len() as f64;
        assert!(frac > 0.9, "{:.3} of the fused vertices within 4 cm of the true surface", frac);
    }

    #[test]
    fn no_depth_is_an_error() {
        let mut scene = room(2, 16, 12).to_scene();
        for d in &mut scene.depths {
            *d = None;
        }
        let e = fuse(&scene, &TsdfOptions { voxel: 0.1, truncation: 0.3 }).unwrap_err().to_string();
        assert!(e.contains("no frame has a metric depth"), "{e}");
    }
}
