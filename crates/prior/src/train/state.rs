//! What a prior trainer shows and keeps: renders of a frame, the frozen prior, and the full
//! training state in a checkpoint (written atomically) that a resumed run continues from
//! exactly.

use super::{Optimizers, TrainError, Trainer};
use crate::config::PriorConfig;
use crate::field::{FieldConfig, FieldWorkspace, RadianceField};
use crate::frozen::Prior;
use engine::checkpoint::{CheckpointError, Tensors};
use rayon::prelude::*;
use render::Rng;
use std::path::Path;

impl Trainer<'_> {
    /// Renders one frame (any index: held-out views too): colour (H·W × 3), z-depth in
    /// world units where the accumulated opacity is above 0.5 (else 0), opacity.
    pub fn render_frame(&self, index: usize) -> Result<FrameRender, TrainError> {
        self.render_frame_at(index, 1)
    }

    /// [`Trainer::render_frame`] at `1/bin` of the frame's size, one ray per block of
    /// `bin`×`bin` pixels, the block's mean colour as the target.
    pub fn render_frame_at(&self, index: usize, bin: u32) -> Result<FrameRender, TrainError> {
        let rays = self.sampler.frame_rays_binned(index, bin)?;
        let mut rng = Rng::new(0);
        let s = self.march(&rays, false, &mut rng)?;
        let w = self.field.mlp.effective_weights();
        let n = rays.len();
        let scale = self.sampler.scene().normalization.scale as f32;
        let chunks: Vec<(usize, usize)> = (0..n).step_by(256).map(|a| (a, (a + 256).min(n))).collect();
        let parts: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = chunks
            .par_iter()
            .map_init(FieldWorkspace::default, |ws, &(ra, rb)| {
                let out = self
                    .chunk(&w, &rays, &s, ra, rb, ws, |_, _| 0.0, None)
                    .out
                    .expect("forward-only chunks return renders");
                let depth: Vec<f32> = (ra..rb)
                    .map(|r| {
                        let o = out.opacity[r - ra];
                        if o > 0.5 {
                            out.depth[r - ra] / o / scale * rays.z_scales[r]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                (out.color, depth, out.opacity)
            })
            .collect();
        let k = &self.sampler.scene().frames[index].intrinsics;
        let bin = bin.max(1);
        let mut fr = FrameRender {
            width: k.width / bin,
            height: k.height / bin,
            color: Vec::with_capacity(n * 3),
            depth: Vec::with_capacity(n),
            opacity: Vec::with_capacity(n),
            target: rays.colors.clone(),
            pixels: rays.pixels.clone(),
        };
        for (c, d, o) in parts {
            fr.color.extend(c);
            fr.depth.extend(d);
            fr.opacity.extend(o);
        }
        Ok(fr)
    }

    /// The frozen prior.
    pub fn prior(&self) -> Prior {
        let scene = self.sampler.scene();
        let mut p = Prior::new(self.field.clone(), self.march_step, scene.normalization);
        p.capture = Some(scene.capture_id());
        p
    }

    /// Writes the full training state atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        let mut t = Tensors::default();
        let f = &self.field;
        f.write_tensors(&mut t);
        t.insert_adam_moments(&self.opt.to_array());
        self.ledger.write(&mut t);
        let meta = [
            ("step", self.step.to_string()),
            ("upsamples_done", self.upsamples_done.to_string()),
            ("masks_done", self.masks_done.to_string()),
            ("rng", self.rng.state().to_string()),
            (
                "adam_steps",
                serde_json::to_string(&self.opt.to_array().iter().map(|o| o.step).collect::<Vec<_>>())
                    .unwrap_or_default(),
            ),
            ("bbox", serde_json::to_string(&f.bbox).unwrap_or_default()),
            ("field_config", serde_json::to_string(&f.config).unwrap_or_default()),
            ("config", self.config.to_toml()),
            ("march_step", self.march_step.to_string()),
            ("scene", self.sampler.scene().fingerprint()),
        ];
        for (k, v) in meta {
            t.metadata.insert(k.into(), v);
        }
        // The mask is a function of the field at the step it was built, so it is stored
        // (not rebuilt) for the resumed run to sample exactly the same points.
        if let Some(g) = &self.occupancy {
            t.metadata.insert("occupancy".into(), serde_json::to_string(g).unwrap_or_default());
        }
        // What the carving spares grows with the rays seen so far; a resumed run goes on
        // from it.
        if let Some(p) = &self.protected {
            t.metadata.insert("protected".into(), serde_json::to_string(p).unwrap_or_default());
        }
        t.save(path)?;
        Ok(())
    }

    /// Restores the state saved by [`Trainer::save_checkpoint`] (same scene, same config).
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), TrainError> {
        let t = Tensors::load(path)?;
        let bad = |m: String| TrainError::Checkpoint(CheckpointError::Invalid { path: path.into(), msg: m });
        let meta = |k: &str| t.metadata.get(k).cloned().ok_or_else(|| bad(format!("metadata has no '{k}'")));
        let num =
            |k: &str| -> Result<u64, TrainError> { meta(k)?.parse::<u64>().map_err(|_| bad(format!("bad '{k}'"))) };
        let cfg = PriorConfig::from_toml(&meta("config")?, "checkpoint config").map_err(|e| bad(e.to_string()))?;
        if !cfg.same_run_as(&self.config, self.sampler.scene()) {
            return Err(TrainError::Invalid(format!(
                "{}: the checkpoint was made with a different configuration; remove it or run with the same options",
                path.display()
            )));
        }
        if let Some(both) = self.sampler.scene().fingerprint_mismatch(t.metadata.get("scene").map(String::as_str)) {
            return Err(TrainError::Invalid(format!(
                "{}: the checkpoint was made on another scene or at another downscale ({both}); remove it or resume on the same data",
                path.display()
            )));
        }
        let fc: FieldConfig = serde_json::from_str(&meta("field_config")?).map_err(|e| bad(e.to_string()))?;
        if fc.environment_degree.is_some() != self.config.learns_background(self.sampler.scene()) {
            // A checkpoint written before the `background` key existed reads as its default.
            let (field, run) = if fc.environment_degree.is_some() {
                ("has a", "does not learn one")
            } else {
                ("has no", "learns one")
            };
            return Err(TrainError::Invalid(format!(
                "{}: the checkpoint's field {field} learned background and this run's configuration {run}; remove it or set `background` to match",
                path.display(),
            )));
        }
        let bbox: geom::Aabb = serde_json::from_str(&meta("bbox")?).map_err(|e| bad(e.to_string()))?;
        let mut field = RadianceField::new(fc, bbox, 0);
        field.read_tensors(&t, path)?;
        self.field = field;
        self.step = num("step")? as usize;
        self.upsamples_done = num("upsamples_done")? as usize;
        self.masks_done = num("masks_done")? as usize;
        self.rng = Rng::from_state(num("rng")?);
        self.march_step = meta("march_step")?.parse().map_err(|_| bad("bad 'march_step'".into()))?;
        let steps: Vec<usize> = serde_json::from_str(&meta("adam_steps")?).map_err(|e| bad(e.to_string()))?;
        let mut opt = Optimizers::new(&self.field, &self.config, 0).to_array();
        t.read_adam_moments(&mut opt, path)?;
        for (i, o) in opt.iter_mut().enumerate() {
            o.step = *steps.get(i).ok_or_else(|| bad("bad 'adam_steps'".into()))?;
        }
        self.opt = Optimizers::from_array(opt);
        self.ledger = engine::checkpoint::RunLedger::read(&t, path)?;
        self.occupancy = match t.metadata.get("occupancy") {
            Some(text) => Some(serde_json::from_str(text).map_err(|e| bad(format!("bad occupancy grid: {e}")))?),
            None => None,
        };
        if let (Some(p), Some(text)) = (&mut self.protected, t.metadata.get("protected")) {
            *p = serde_json::from_str(text).map_err(|e| bad(format!("bad protected cells: {e}")))?;
        }
        Ok(())
    }
}

/// A rendered frame.
#[derive(Debug, Clone)]
pub struct FrameRender {
    /// Size of the render (the frame's, or a `1/bin` of it).
    pub width: u32,
    pub height: u32,
    pub color: Vec<f32>,
    /// z-depth in world units, 0 where the opacity is below 0.5.
    pub depth: Vec<f32>,
    pub opacity: Vec<f32>,
    /// The frame's pixels, for comparison.
    pub target: Vec<f32>,
    /// The frame's pixel (col, row) each render pixel stands for (a block's centre).
    pub pixels: Vec<[u32; 2]>,
}
