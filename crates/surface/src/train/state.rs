//! What a trainer shows and keeps: renders of a frame, the mesh, and the full training
//! state in a checkpoint (written atomically) that a resumed run continues from exactly.

use super::{Optimizers, TrainError, Trainer, RAY_CHUNK};
use crate::config::SurfaceConfig;
use crate::field::FieldWs;
use crate::neus;
use engine::checkpoint::Tensors;
use rayon::prelude::*;
use render::environment;
use render::volume::render_alpha;
use render::{RenderOptions, Rng};
use std::path::Path;

impl Trainer<'_> {
    /// Renders one frame (any index): colour (H·W × 3), z-depth in world units where the
    /// opacity is above 0.5 (else 0), opacity, and the target colours.
    pub fn render_frame(&self, index: usize) -> Result<crate::FrameRender, TrainError> {
        self.render_frame_at(index, 1)
    }

    /// [`Trainer::render_frame`] at `1/bin` of the frame's size, one ray per block of
    /// `bin`×`bin` pixels, the block's mean colour as the target.
    pub fn render_frame_at(&self, index: usize, bin: u32) -> Result<crate::FrameRender, TrainError> {
        let rays = self.sampler.frame_rays_binned(index, bin)?;
        let n = rays.len();
        let jitter = vec![0.5f32; n];
        let (ends, ts) = self.ray_points(&rays.origins, &rays.directions, &jitter);
        let w_sdf = self.field.sdf_mlp.effective_weights();
        let w_col = self.field.color_mlp.effective_weights();
        let s = self.field.s();
        let opts = RenderOptions::default().with_background(self.background);
        let scale = self.scene().normalization.scale as f32;
        let g_dim = self.field.config.geo_features;
        let od = 1 + g_dim;
        let chunks: Vec<(usize, usize)> = (0..n).step_by(RAY_CHUNK).map(|a| (a, (a + RAY_CHUNK).min(n))).collect();
        let parts: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = chunks
            .par_iter()
            .map_init(FieldWs::default, |ws, &(ra, rb)| {
                let (ea, eb) = (ends[ra] as usize, ends[rb] as usize);
                let mut pos = Vec::with_capacity((eb - ea) * 3);
                let mut firsts = Vec::new();
                let mut sec_local = vec![0u32];
                let mut dirs = Vec::new();
                let mut t_mid = Vec::new();
                for r in ra..rb {
                    let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
                    for e in a..b {
                        for k in 0..3 {
                            pos.push(rays.origins[3 * r + k] + ts[e] * rays.directions[3 * r + k]);
                        }
                        if e + 1 < b {
                            firsts.push(e - ea);
                            dirs.extend_from_slice(&rays.directions[3 * r..3 * r + 3]);
                            t_mid.push(0.5 * (ts[e] + ts[e + 1]));
                        }
                    }
                    sec_local.push(firsts.len() as u32);
                }
                let ray_dirs = &rays.directions[ra * 3..rb * 3];
                if pos.is_empty() {
                    let c: Vec<f32> = match &self.field.environment {
                        Some(e) => e.eval(ray_dirs),
                        None => (ra..rb).flat_map(|_| self.background).collect(),
                    };
                    return (c, vec![0.0; rb - ra], vec![0.0; rb - ra]);
                }
                let out = self.field.sdf_forward(&w_sdf, &pos, ws).to_vec();
                let sdf: Vec<f32> = (0..eb - ea).map(|i| out[i * od]).collect();
                let local_ends: Vec<u32> = ends[ra..=rb].iter().map(|e| e - ea as u32).collect();
                let alpha = neus::alphas(&local_ends, &sdf, s);
                let geo: Vec<f32> =
                    firsts.iter().flat_map(|&i| out[i * od + 1..(i + 1) * od].iter().copied()).collect();
                let p_col: Vec<f32> = firsts.iter().flat_map(|&i| pos[i * 3..i * 3 + 3].iter().copied()).collect();
                let rgb = self.field.color_forward(&w_col, &geo, &dirs, &p_col, ws).to_vec();
                let mut r_out = render_alpha(&sec_local, &t_mid, &alpha, &rgb, &opts);
                if let Some(e) = &self.field.environment {
                    environment::composite(&mut r_out.color, &r_out.opacity, &e.eval(ray_dirs), opts.background);
                }
                let depth = (0..rb - ra)
                    .map(|k| {
                        let o = r_out.opacity[k];
                        if o > 0.5 {
                            r_out.depth[k] / o / scale * rays.z_scales[ra + k]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                (r_out.color, depth, r_out.opacity)
            })
            .collect();
        let k = &self.scene().frames[index].intrinsics;
        let bin = bin.max(1);
        let mut fr = crate::FrameRender {
            width: k.width / bin,
            height: k.height / bin,
            target: rays.colors.clone(),
            ..Default::default()
        };
        for (c, d, o) in parts {
            fr.color.extend(c);
            fr.depth.extend(d);
            fr.opacity.extend(o);
        }
        Ok(fr)
    }

    /// Marching cubes of the SDF over the scene box at `res` points along its longest side;
    /// vertices in the world frame, optionally coloured.
    pub fn mesh(&self, res: usize, colors: bool) -> Result<geom::TriMesh, mesh::MeshError> {
        crate::extract_mesh(&self.field, &self.scene().normalization, res, colors)
    }

    /// Writes the full training state atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let mut t = Tensors::default();
        self.field.write_tensors(&mut t);
        t.insert_adam_moments(&self.opt.to_array());
        t.metadata.insert("step".into(), self.step.to_string());
        t.metadata.insert("rng".into(), self.rng.state().to_string());
        t.metadata.insert("lr_scale".into(), self.lr_scale.to_string());
        t.metadata.insert("config".into(), self.config.to_toml());
        t.metadata.insert("scene".into(), self.scene().fingerprint());
        t.metadata.insert("with_prior".into(), self.prior.is_some().to_string());
        t.metadata.insert("last_step".into(), serde_json::to_string(&self.last).unwrap_or_default());
        self.ledger.write(&mut t);
        t.save(path)?;
        Ok(())
    }

    /// Restores a state written by [`Trainer::save_checkpoint`].
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), TrainError> {
        let t = Tensors::load(path)?;
        let meta = |k: &str| {
            t.metadata
                .get(k)
                .cloned()
                .ok_or_else(|| TrainError::Invalid(format!("{}: checkpoint lacks '{k}'", path.display())))
        };
        let bad = |k: &str| TrainError::Invalid(format!("{}: checkpoint field '{k}' is not a number", path.display()));
        // What the checkpoint was made with must be what this run is asked to do (older
        // checkpoints lack the scene and prior keys and are not checked on those).
        let refuse = |what: String| {
            TrainError::Invalid(format!(
                "{}: the checkpoint was made with {what}; remove it or run with the same options",
                path.display()
            ))
        };
        let cfg = SurfaceConfig::from_toml(&meta("config")?, &format!("{}: checkpoint config", path.display()))
            .map_err(TrainError::Invalid)?;
        if cfg != self.config {
            return Err(refuse("a different configuration".into()));
        }
        if let Some(both) = self.scene().fingerprint_mismatch(t.metadata.get("scene").map(String::as_str)) {
            return Err(refuse(format!("another scene or downscale ({both})")));
        }
        if let Some(w) = t.metadata.get("with_prior") {
            if *w != self.prior.is_some().to_string() {
                return Err(refuse(if self.prior.is_some() { "no prior".into() } else { "a prior".into() }));
            }
        }
        self.field.read_tensors(&t, path)?;
        self.step = meta("step")?.parse().map_err(|_| bad("step"))?;
        self.rng = Rng::from_state(meta("rng")?.parse().map_err(|_| bad("rng"))?);
        self.lr_scale = meta("lr_scale")?.parse().map_err(|_| bad("lr_scale"))?;
        let mut opt = Optimizers::new(&self.field, &self.config, self.step, self.lr_scale).to_array();
        t.read_adam_moments(&mut opt, path)?;
        self.opt = Optimizers::from_array(opt);
        self.ledger = engine::checkpoint::RunLedger::read(&t, path)?;
        // Only reported, never trained on: an unreadable record reads as empty.
        self.last = t.metadata.get("last_step").and_then(|text| serde_json::from_str(text).ok()).unwrap_or_default();
        self.set_active_levels();
        self.good = Some((self.field.clone(), self.opt.clone()));
        Ok(())
    }
}
